//! Random-dot test pairs with analytic truth (translations, rotations, BOS plume fields) and
//! the error measures of the displacement benchmarks, from the project's own background renderer.

use ndarray::{Array2, Array3, ArrayView3};

use crate::simulate::background::{to_counts, DotBackground, DotPattern};

/// An analytic displacement field, given as the ray displacement `w_ray(p)` (pixels) that the
/// flow image is rendered with: `I_flow(p) = I_ref(p − w_ray(p))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Field {
    /// Uniform shift `(du, dv)`, pixels.
    Translation {
        /// Along u.
        du_px: f64,
        /// Along v.
        dv_px: f64,
    },
    /// The texture turned by `deg` about the image centre (positive turns +u toward +v).
    Rotation {
        /// Angle, degrees.
        deg: f64,
    },
    /// A jet along u: `ρ*` a Gaussian across v (σ `sigma_px`) at the centre row, `w_ray = −∇ρ*`
    /// scaled so its largest magnitude is `peak_px` (a denser-than-ambient plume: magnifying).
    Jet {
        /// Largest |w_ray|, pixels.
        peak_px: f64,
        /// Gaussian σ of ρ* across v, pixels.
        sigma_px: f64,
    },
    /// A round blob: `ρ*` a 2-D Gaussian (σ `sigma_px`) at the centre, `w_ray = −∇ρ*` scaled
    /// to the largest magnitude `peak_px`.
    Blob {
        /// Largest |w_ray|, pixels.
        peak_px: f64,
        /// Gaussian σ of ρ*, pixels.
        sigma_px: f64,
    },
}

impl Field {
    /// `w_ray` at pixel position `(u, v)` of a `width × height` image, pixels.
    pub fn w_ray(&self, u: f64, v: f64, width: usize, height: usize) -> [f64; 2] {
        let (cu, cv) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        let (x, y) = (u - cu, v - cv);
        match *self {
            Field::Translation { du_px, dv_px } => [du_px, dv_px],
            Field::Rotation { deg } => {
                // Flow image I_ref(R(−θ)(p − c) + c): w_ray(p) = (p − c) − R(−θ)(p − c).
                let (s, c) = deg.to_radians().sin_cos();
                [x - (c * x + s * y), y - (-s * x + c * y)]
            }
            Field::Jet { peak_px, sigma_px } => {
                let t = y / sigma_px;
                [0.0, peak_px * 0.5f64.exp() * t * (-0.5 * t * t).exp()]
            }
            Field::Blob { peak_px, sigma_px } => {
                let (tx, ty) = (x / sigma_px, y / sigma_px);
                let g = peak_px * 0.5f64.exp() * (-0.5 * (tx * tx + ty * ty)).exp();
                [g * tx, g * ty]
            }
        }
    }

    /// The measured `w(q)` on the reference grid: the fixed point of `w = w_ray(q + w)`.
    pub fn w(&self, u: f64, v: f64, width: usize, height: usize) -> [f64; 2] {
        let mut w = self.w_ray(u, v, width, height);
        for _ in 0..200 {
            let n = self.w_ray(u + w[0], v + w[1], width, height);
            let done = (n[0] - w[0]).abs() + (n[1] - w[1]).abs() < 1e-13;
            w = n;
            if done {
                break;
            }
        }
        w
    }

    /// Largest |w_ray| the field reaches inside a `width × height` image (for the margin).
    fn reach_px(&self, width: usize, height: usize) -> f64 {
        match *self {
            Field::Translation { du_px, dv_px } => du_px.hypot(dv_px),
            Field::Rotation { deg } => {
                2.0 * (deg.to_radians() / 2.0).sin().abs() * (width as f64).hypot(height as f64) / 2.0
            }
            Field::Jet { peak_px, .. } | Field::Blob { peak_px, .. } => peak_px,
        }
    }
}

/// One rendered pair with its truth.
#[derive(Debug, Clone)]
pub struct Pair {
    /// Reference image, stored counts.
    pub reference: Array2<f32>,
    /// Flow image, stored counts.
    pub flow: Array2<f32>,
    /// Truth `w` on the reference grid, `(H, W, 2)`.
    pub w: Array3<f32>,
    /// Truth `w_ray` on the flow-image grid, `(H, W, 2)`.
    pub w_ray: Array3<f32>,
}

/// Renders the pair of `field` over the dot background of `pattern` (noise drawn independently
/// for the two images from `seed`).
pub fn render_pair(field: Field, width: usize, height: usize, pattern: &DotPattern, seed: u64) -> Pair {
    let margin = field.reach_px(width, height) + 16.0;
    let bg = DotBackground::new(width, height, margin, pattern, seed);
    let reference = to_counts(&bg.render(width, height, |_, _| [0.0, 0.0]), pattern, seed.wrapping_add(1));
    let flow = to_counts(
        &bg.render(width, height, |u, v| field.w_ray(u as f64, v as f64, width, height)),
        pattern,
        seed.wrapping_add(2),
    );
    let mut w = Array3::<f32>::zeros((height, width, 2));
    let mut w_ray = Array3::<f32>::zeros((height, width, 2));
    for v in 0..height {
        for u in 0..width {
            let a = field.w(u as f64, v as f64, width, height);
            let b = field.w_ray(u as f64, v as f64, width, height);
            for c in 0..2 {
                w[[v, u, c]] = a[c] as f32;
                w_ray[[v, u, c]] = b[c] as f32;
            }
        }
    }
    Pair { reference, flow, w, w_ray }
}

/// Error measures of an estimate against the truth over the interior (border excluded).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Errors {
    /// Mean over pixels with |w| ≥ `min_mag_px` of ||w_est| − |w|| / |w|.
    pub mean_rel_mag: f64,
    /// |mean |w_est| − mean |w|| / mean |w| over the same pixels (the paper's kind of figure).
    pub rel_mean_mag: f64,
    /// Root-mean-square endpoint error |w_est − w| over all interior pixels, pixels.
    pub rms_epe_px: f64,
    /// Largest endpoint error over the interior, pixels.
    pub max_epe_px: f64,
    /// Interior pixels with |w| ≥ `min_mag_px`.
    pub count: usize,
}

/// Compares `est` with `truth` (both `(H, W, 2)`) inside a `border_px` frame.
pub fn errors(est: ArrayView3<f32>, truth: ArrayView3<f32>, border_px: usize, min_mag_px: f64) -> Errors {
    let (h, w, _) = truth.dim();
    let (mut rel, mut n, mut se, mut ne, mut max) = (0.0, 0usize, 0.0, 0usize, 0.0f64);
    let (mut sum_e, mut sum_t) = (0.0, 0.0);
    for v in border_px..h.saturating_sub(border_px) {
        for u in border_px..w.saturating_sub(border_px) {
            let (eu, ev) = (est[[v, u, 0]] as f64, est[[v, u, 1]] as f64);
            let (tu, tv) = (truth[[v, u, 0]] as f64, truth[[v, u, 1]] as f64);
            let epe = (eu - tu).hypot(ev - tv);
            se += epe * epe;
            ne += 1;
            max = max.max(epe);
            let mt = tu.hypot(tv);
            if mt >= min_mag_px {
                let me = eu.hypot(ev);
                rel += (me - mt).abs() / mt;
                sum_e += me;
                sum_t += mt;
                n += 1;
            }
        }
    }
    Errors {
        mean_rel_mag: if n > 0 { rel / n as f64 } else { f64::NAN },
        rel_mean_mag: if n > 0 { (sum_e - sum_t).abs() / sum_t } else { f64::NAN },
        rms_epe_px: (se / ne.max(1) as f64).sqrt(),
        max_epe_px: max,
        count: n,
    }
}
