//! Random-dot BOS background rendered analytically: Gaussian dots integrated exactly over each
//! pixel's area, so the picture can be evaluated at any sub-pixel position without image
//! interpolation (the flow image is the background seen through displaced rays).

use ndarray::Array2;
use rayon::prelude::*;

use super::rng::Rng;
use super::special::erf;

/// Parameters of the dot pattern and of the sensor that records it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DotPattern {
    /// Mean number of dots per pixel² (default 0.12).
    pub density_per_px2: f64,
    /// Standard deviation of a dot's Gaussian profile, px (default 0.9).
    pub dot_sigma_px: f64,
    /// Intensity between dots, fraction of full scale (default 0.1).
    pub background: f64,
    /// Peak intensity added by one dot, fraction of full scale (default 0.3).
    pub contrast: f64,
    /// Extra Gaussian optical blur, px (default 0): adds in quadrature to the dot size, exactly.
    pub blur_px: f64,
    /// Sensor noise, rms counts of the stored image (default 0).
    pub noise_rms_counts: f64,
    /// Bits per stored pixel: 8 or 16 (default 16).
    pub bits: u32,
}

impl Default for DotPattern {
    fn default() -> Self {
        DotPattern {
            density_per_px2: 0.12,
            dot_sigma_px: 0.9,
            background: 0.1,
            contrast: 0.3,
            blur_px: 0.0,
            noise_rms_counts: 0.0,
            bits: 16,
        }
    }
}

impl DotPattern {
    /// Full-scale count of the stored images.
    pub fn full_scale(&self) -> f64 {
        if self.bits <= 8 {
            255.0
        } else {
            65535.0
        }
    }
}

/// A fixed random dot pattern over an image plane with a margin, so displaced look-ups near
/// the border still see texture.
#[derive(Debug, Clone)]
pub struct DotBackground {
    dots: Vec<[f64; 2]>,
    cell_start: Vec<u32>,
    cells_u: usize,
    cells_v: usize,
    cell_px: f64,
    origin: [f64; 2],
    sigma_px: f64,
    reach_px: f64,
    background: f64,
    contrast: f64,
}

impl DotBackground {
    /// Draws the dots of `pattern` over a `width × height` image plus `margin_px` each side.
    pub fn new(width: usize, height: usize, margin_px: f64, pattern: &DotPattern, seed: u64) -> Self {
        let origin = [-margin_px - 0.5, -margin_px - 0.5];
        let span = [width as f64 + 2.0 * margin_px, height as f64 + 2.0 * margin_px];
        let mut rng = Rng::new(seed);
        let count = (pattern.density_per_px2 * span[0] * span[1]).round() as usize;
        let raw: Vec<[f64; 2]> = (0..count)
            .map(|_| [origin[0] + rng.uniform() * span[0], origin[1] + rng.uniform() * span[1]])
            .collect();
        Self::from_dots(raw, width, height, margin_px, pattern)
    }

    /// A background of the given dot centres `(u, v)` px (dots outside the image plus margin
    /// are dropped); the pattern's density is ignored.
    pub(crate) fn from_dots(
        dots: Vec<[f64; 2]>,
        width: usize,
        height: usize,
        margin_px: f64,
        pattern: &DotPattern,
    ) -> Self {
        let sigma_px = (pattern.dot_sigma_px.powi(2) + pattern.blur_px.powi(2)).sqrt().max(0.2);
        let reach_px = 5.0 * sigma_px + 0.5;
        let origin = [-margin_px - 0.5, -margin_px - 0.5];
        let span = [width as f64 + 2.0 * margin_px, height as f64 + 2.0 * margin_px];
        let cell_px = reach_px.max(2.0);
        let cells_u = (span[0] / cell_px).ceil() as usize + 1;
        let cells_v = (span[1] / cell_px).ceil() as usize + 1;
        // Beyond 5σ (+ half a pixel) a dot adds less than 4e-6 of its peak.
        let raw: Vec<[f64; 2]> = dots
            .into_iter()
            .filter(|d| {
                d[0] >= origin[0]
                    && d[1] >= origin[1]
                    && d[0] < origin[0] + span[0]
                    && d[1] < origin[1] + span[1]
            })
            .collect();
        // Bucket the dots by cell (counting sort) for constant-time neighbourhood look-ups.
        let cell_of = |d: &[f64; 2]| {
            let cu = (((d[0] - origin[0]) / cell_px) as usize).min(cells_u - 1);
            let cv = (((d[1] - origin[1]) / cell_px) as usize).min(cells_v - 1);
            cv * cells_u + cu
        };
        let mut counts = vec![0u32; cells_u * cells_v + 1];
        for d in &raw {
            counts[cell_of(d) + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut dots = vec![[0.0; 2]; raw.len()];
        for d in &raw {
            let c = cell_of(d);
            dots[fill[c] as usize] = *d;
            fill[c] += 1;
        }
        DotBackground {
            dots,
            cell_start: counts,
            cells_u,
            cells_v,
            cell_px,
            origin,
            sigma_px,
            reach_px,
            background: pattern.background,
            contrast: pattern.contrast,
        }
    }

    /// Mean intensity (fraction of full scale) over the unit pixel square centred at `(u, v)`:
    /// each dot's Gaussian integrated exactly, `∫∫ g = ¼·Δerf_u·Δerf_v` scaled to peak `contrast`.
    pub(crate) fn pixel_value(&self, u: f64, v: f64) -> f64 {
        let k = 1.0 / (std::f64::consts::SQRT_2 * self.sigma_px);
        // Peak-normalised Gaussian integrates to 2πσ²; ¼·Δerf·Δerf is the fraction in the pixel.
        let amp = self.contrast * 2.0 * std::f64::consts::PI * self.sigma_px * self.sigma_px * 0.25;
        let cu0 = ((u - self.reach_px - self.origin[0]) / self.cell_px).floor().max(0.0) as usize;
        let cu1 = (((u + self.reach_px - self.origin[0]) / self.cell_px).floor().max(0.0) as usize)
            .min(self.cells_u - 1);
        let cv0 = ((v - self.reach_px - self.origin[1]) / self.cell_px).floor().max(0.0) as usize;
        let cv1 = (((v + self.reach_px - self.origin[1]) / self.cell_px).floor().max(0.0) as usize)
            .min(self.cells_v - 1);
        let mut acc = 0.0;
        for cv in cv0..=cv1 {
            let row = cv * self.cells_u;
            let (a, b) = (self.cell_start[row + cu0] as usize, self.cell_start[row + cu1 + 1] as usize);
            for d in &self.dots[a..b] {
                let (du, dv) = (u - d[0], v - d[1]);
                if du.abs() > self.reach_px || dv.abs() > self.reach_px {
                    continue;
                }
                let fu = erf((du + 0.5) * k) - erf((du - 0.5) * k);
                let fv = erf((dv + 0.5) * k) - erf((dv - 0.5) * k);
                acc += fu * fv;
            }
        }
        self.background + amp * acc
    }

    /// Renders `height × width` pixels seeing the background at `p − shift(u, v)` (section 2:
    /// `I_flow(p) = I_ref(p − w_ray(p))`); `shift = 0` gives the reference. Fraction of full scale.
    pub fn render(
        &self,
        width: usize,
        height: usize,
        shift: impl Fn(usize, usize) -> [f64; 2] + Sync,
    ) -> Array2<f64> {
        let mut out = Array2::<f64>::zeros((height, width));
        out.as_slice_mut().expect("contiguous").par_chunks_mut(width).enumerate().for_each(|(v, row)| {
            for (u, px) in row.iter_mut().enumerate() {
                let [su, sv] = shift(u, v);
                *px = self.pixel_value(u as f64 - su, v as f64 - sv);
            }
        });
        out
    }
}

/// Turns an intensity picture (fraction of full scale) into stored counts: scales, adds
/// Gaussian sensor noise of `noise_rms_counts`, rounds and clamps to the bit depth.
pub fn to_counts(intensity: &Array2<f64>, pattern: &DotPattern, seed: u64) -> Array2<f32> {
    let full = pattern.full_scale();
    let mut rng = Rng::new(seed ^ 0x05EE_D0F4_01CE);
    intensity.mapv(|x| {
        let noisy = x * full
            + if pattern.noise_rms_counts > 0.0 { pattern.noise_rms_counts * rng.normal() } else { 0.0 };
        noisy.round().clamp(0.0, full) as f32
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_integral_conserves_dot_mass() {
        // One isolated dot: the pixel values of its neighbourhood sum to its analytic integral.
        let p = DotPattern { density_per_px2: 0.0, ..Default::default() };
        let mut bg = DotBackground::new(40, 40, 0.0, &p, 1);
        bg.dots = vec![[20.3, 19.6]];
        bg.cell_start = vec![0; bg.cells_u * bg.cells_v + 1];
        let c = ((19.6 - bg.origin[1]) / bg.cell_px) as usize * bg.cells_u
            + ((20.3 - bg.origin[0]) / bg.cell_px) as usize;
        for s in bg.cell_start.iter_mut().skip(c + 1) {
            *s = 1;
        }
        let img = bg.render(40, 40, |_, _| [0.0, 0.0]);
        let mass: f64 = img.iter().map(|x| x - p.background).sum();
        let want = p.contrast * 2.0 * std::f64::consts::PI * p.dot_sigma_px.powi(2);
        assert!((mass / want - 1.0).abs() < 1e-5, "{mass} vs {want}");
    }

    #[test]
    fn shifted_render_is_exact_translation() {
        // Rendering with a constant shift equals evaluating the reference at shifted points.
        let p = DotPattern::default();
        let bg = DotBackground::new(64, 48, 8.0, &p, 3);
        let shifted = bg.render(64, 48, |_, _| [0.37, -1.25]);
        for (v, u) in [(10, 10), (20, 33), (40, 60)] {
            let want = bg.pixel_value(u as f64 - 0.37, v as f64 + 1.25);
            assert!((shifted[[v, u]] - want).abs() < 1e-15);
        }
        // And integer shifts move the picture by whole pixels.
        let a = bg.render(64, 48, |_, _| [0.0, 0.0]);
        let b = bg.render(64, 48, |_, _| [2.0, 1.0]);
        assert!((b[[21, 32]] - a[[20, 30]]).abs() < 1e-12);
    }

    #[test]
    fn texture_has_contrast_everywhere() {
        let p = DotPattern::default();
        let bg = DotBackground::new(128, 128, 4.0, &p, 9);
        let img = bg.render(128, 128, |_, _| [0.0, 0.0]);
        let mean = img.mean().unwrap();
        let var = img.mapv(|x| (x - mean).powi(2)).mean().unwrap();
        assert!(var.sqrt() > 0.05, "rms contrast {}", var.sqrt());
        let saturated = img.iter().filter(|&&x| x > 1.0).count() as f64 / img.len() as f64;
        assert!(saturated < 1e-3, "saturated fraction {saturated}");
    }
}
