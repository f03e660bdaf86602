//! Colour maps for the pictures: perceptual maps from `colorous` (the d3/ColorBrewer and
//! matplotlib ones). Magnitudes take viridis, whose lightness rises evenly; signed fields (Δρ,
//! ρ*) take ColorBrewer's RdBu, whose two ends are equally dark (CIE L* 22 and 20) so neither
//! sign looks stronger, white at zero.

/// How values map to colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourMap {
    /// Viridis, dark purple through teal to yellow, for values ≥ 0.
    #[default]
    Sequential,
    /// Blue below zero, white at zero, red above (RdBu); the range is made symmetric about 0.
    Diverging,
}

fn rgb(c: colorous::Color) -> [u8; 3] {
    [c.r, c.g, c.b]
}

impl ColourMap {
    /// Colour of `t` in 0..1 (clamped; non-finite values take the low end).
    pub fn at(self, t: f64) -> [u8; 3] {
        let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
        match self {
            ColourMap::Sequential => rgb(colorous::VIRIDIS.eval_continuous(t)),
            // RdBu runs red to blue: blue is the low end here.
            ColourMap::Diverging => rgb(colorous::RED_BLUE.eval_continuous(1.0 - t)),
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

    /// CIE L* of an sRGB colour (D65), from the standard formulas.
    fn lightness(c: [u8; 3]) -> f64 {
        let lin = |u: u8| {
            let v = u as f64 / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        let y = 0.2126 * lin(c[0]) + 0.7152 * lin(c[1]) + 0.0722 * lin(c[2]);
        if y > 216.0 / 24389.0 {
            116.0 * y.cbrt() - 16.0
        } else {
            y * 24389.0 / 27.0
        }
    }

    #[test]
    fn ends_and_middle() {
        // The diverging map: its ends as dark as each other (the old map's were L* 26 and 35),
        // blue low and red high, near white at zero.
        let (lo, mid, hi) =
            (ColourMap::Diverging.at(0.0), ColourMap::Diverging.at(0.5), ColourMap::Diverging.at(1.0));
        assert!((lightness(lo) - lightness(hi)).abs() < 3.0, "L* {} vs {}", lightness(lo), lightness(hi));
        assert!(lo[2] > lo[0] && hi[0] > hi[2], "{lo:?} {hi:?}");
        assert!(lightness(mid) > 93.0, "{mid:?}");
        // Lightness rises from each end to zero: a larger |value| is always darker.
        let side = |from: f64, to: f64| -> Vec<f64> {
            (0..=10)
                .map(|k| lightness(ColourMap::Diverging.at(from + (to - from) * k as f64 / 10.0)))
                .collect()
        };
        for l in [side(0.0, 0.5), side(1.0, 0.5)] {
            assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        }
        // The sequential map's lightness rises with the value.
        let l: Vec<f64> = (0..=10).map(|k| lightness(ColourMap::Sequential.at(k as f64 / 10.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(ColourMap::Sequential.at(-3.0), ColourMap::Sequential.at(0.0));
        assert_eq!(ColourMap::Sequential.at(f64::NAN), ColourMap::Sequential.at(0.0));
        assert_eq!(ColourMap::Diverging.range(-0.1, 0.6), (-0.6, 0.6));
        assert_eq!(ColourMap::Sequential.range(0.0, 0.0), (-1.0, 1.0));
        let (lo, hi) = ColourMap::Sequential.range(2.0, 2.0);
        assert!(lo < 2.0 && hi > 2.0);
        let t = ColourMap::Diverging.table(5);
        assert_eq!(t.len(), 5);
        assert_eq!((t[0], t[2], t[4]), (ColourMap::Diverging.at(0.0), mid, ColourMap::Diverging.at(1.0)));
    }
}
