//! Colour maps for the pictures: a sequential map for magnitudes and a diverging map for
//! signed fields (Δρ, ρ*, displacement components), both piecewise linear in RGB between
//! stops chosen for this project.

/// How values map to colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourMap {
    /// Dark blue through teal and green to pale yellow, for values ≥ 0.
    #[default]
    Sequential,
    /// Blue below zero, white at zero, red above; the range is made symmetric about 0.
    Diverging,
}

const SEQUENTIAL: [[f64; 3]; 6] = [
    [0.10, 0.05, 0.30],
    [0.15, 0.25, 0.55],
    [0.10, 0.50, 0.60],
    [0.25, 0.70, 0.45],
    [0.70, 0.85, 0.25],
    [0.99, 0.95, 0.55],
];

const DIVERGING: [[f64; 3]; 5] =
    [[0.10, 0.20, 0.60], [0.45, 0.65, 0.90], [0.97, 0.97, 0.97], [0.95, 0.60, 0.45], [0.65, 0.05, 0.10]];

fn ramp(stops: &[[f64; 3]], t: f64) -> [u8; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let w = x - i as f64;
    let c = |k: usize| ((stops[i][k] * (1.0 - w) + stops[i + 1][k] * w) * 255.0).round() as u8;
    [c(0), c(1), c(2)]
}

impl ColourMap {
    /// Colour of `t` in 0..1 (clamped; non-finite values take the low end).
    pub fn at(self, t: f64) -> [u8; 3] {
        match self {
            ColourMap::Sequential => ramp(&SEQUENTIAL, t),
            ColourMap::Diverging => ramp(&DIVERGING, t),
        }
    }

    /// `steps` (≥ 2) colours at `t = k / (steps − 1)`, for pictures that colour many pixels.
    pub fn table(self, steps: usize) -> Vec<[u8; 3]> {
        let last = steps.max(2) - 1;
        (0..=last).map(|k| self.at(k as f64 / last as f64)).collect()
    }

    /// The value range shown for data in `lo..hi`: symmetric about 0 for the diverging map,
    /// and never empty.
    pub fn range(self, lo: f64, hi: f64) -> (f64, f64) {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        if self == ColourMap::Diverging {
            let m = lo.abs().max(hi.abs());
            (lo, hi) = (-m, m);
        }
        if !(hi > lo) {
            let d = if lo == 0.0 { 1.0 } else { 0.5 * lo.abs() };
            (lo, hi) = (lo - d, hi + d);
        }
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_middle() {
        assert_eq!(ColourMap::Diverging.at(0.5), [247, 247, 247]);
        assert_eq!(ColourMap::Sequential.at(-3.0), ColourMap::Sequential.at(0.0));
        assert_eq!(ColourMap::Sequential.at(f64::NAN), ColourMap::Sequential.at(0.0));
        assert_eq!(ColourMap::Diverging.range(-0.1, 0.6), (-0.6, 0.6));
        assert_eq!(ColourMap::Sequential.range(0.0, 0.0), (-1.0, 1.0));
        let (lo, hi) = ColourMap::Sequential.range(2.0, 2.0);
        assert!(lo < 2.0 && hi > 2.0);
        let t = ColourMap::Diverging.table(5);
        assert_eq!(t.len(), 5);
        assert_eq!(
            (t[0], t[2], t[4]),
            (ColourMap::Diverging.at(0.0), [247, 247, 247], ColourMap::Diverging.at(1.0))
        );
    }
}
