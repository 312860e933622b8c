//! Axis ranges and tick labels: round steps (1, 2 or 5 x 10^k) and just
//! enough decimals to tell the ticks apart.

use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;

/// (min, max) of the values, widened when they are all equal so an axis has a span;
/// (0, 1) when there are none.
fn bounds(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + lo.abs()) {
        let pad = (lo.abs() * 0.1).max(0.5);
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

/// The smallest step of the form 1, 2 or 5 x 10^k that is at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let fits = |m: &f64| m * mag >= raw * (1.0 - 1e-9);
    [1.0, 2.0, 5.0].into_iter().find(fits).unwrap_or(10.0) * mag
}

/// The range an axis shows, how many ticks plotters may place on it, and
/// how many decimals tell those ticks apart.
pub(crate) struct Axis {
    pub lo: f64,
    pub hi: f64,
    /// The most ticks plotters may place.
    pub labels: usize,
    decimals: usize,
}

impl Axis {
    pub fn new(lo: f64, hi: f64, labels: usize) -> Axis {
        let ticks = RangedCoordf64::from(lo..hi).key_points(labels);
        let step = ticks.windows(2).map(|w| w[1] - w[0]).fold(hi - lo, f64::min);
        let decimals = (-(step.log10() + 1e-9).floor()).clamp(0.0, 12.0) as usize;
        Axis {
            lo,
            hi,
            labels,
            decimals,
        }
    }

    /// An x axis spanning exactly the data; whole numbers (cycles) get
    /// whole steps, as no more ticks than there are integers.
    pub fn x(xs: impl Iterator<Item = f64> + Clone) -> Axis {
        let (lo, hi) = bounds(xs.clone());
        let mut xs = xs;
        let integer = xs.all(|v| (v - v.round()).abs() < 1e-9);
        let ticks = if integer {
            10.min((hi - lo).round() as usize + 1)
        } else {
            10
        };
        Axis::new(lo, hi, ticks)
    }

    /// A y axis over `range` where it is a range, else fitted to the data
    /// and rounded out to whole steps, so its ends carry labels.
    pub fn y(range: Option<(f64, f64)>, ys: impl Iterator<Item = f64>) -> Axis {
        let (lo, hi, step) = match range {
            Some((lo, hi)) if lo.is_finite() && hi.is_finite() && lo < hi => (lo, hi, nice_step((hi - lo) / 5.0)),
            _ => {
                let (lo, hi) = bounds(ys);
                let step = nice_step((hi - lo) / 5.0);
                ((lo / step).floor() * step, (hi / step).ceil() * step, step)
            }
        };
        let ticks = ((hi - lo) / step).round() as usize + 1;
        Axis::new(lo, hi, ticks)
    }

    /// A tick's text; no "-0.0".
    pub fn label(&self, v: f64) -> String {
        let v = if v.abs() < 0.5 * 10f64.powi(-(self.decimals as i32)) {
            0.0
        } else {
            v
        };
        format!("{v:.*}", self.decimals)
    }

    /// The texts of the ticks plotters will place.
    pub fn tick_labels(&self) -> Vec<String> {
        let ticks = RangedCoordf64::from(self.lo..self.hi).key_points(self.labels);
        ticks.into_iter().map(|v| self.label(v)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_labelled_briefly() {
        assert_eq!([0.17, 3.0, 60.0].map(nice_step), [0.2, 5.0, 100.0]);
        assert_eq!(
            Axis::new(0.0, 1.0, 6).tick_labels(),
            ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]
        );
        assert_eq!(Axis::new(0.0, 100.0, 10).tick_labels().len(), 6);
        assert_eq!(Axis::new(1.0, 4.0, 4).tick_labels(), ["1", "2", "3", "4"]);
        assert_eq!(Axis::new(-0.1, 0.5, 7).tick_labels()[..2], ["-0.1", "0.0"]);
        assert_eq!(bounds([2.0, 2.0].into_iter()), (1.5, 2.5));
        let fitted = Axis::y(None, [-0.03, 0.42].into_iter());
        assert_eq!(
            (fitted.lo, fitted.hi, fitted.tick_labels()[1].as_str()),
            (-0.1, 0.5, "0.0")
        );
        assert_eq!(Axis::y(Some((1.0, 1.0)), [0.0, 2.0].into_iter()).hi, 2.0);
        assert_eq!(Axis::x([0.0, 3.0].into_iter()).tick_labels(), ["0", "1", "2", "3"]);
        assert_eq!(Axis::x([0.0, 100.0].into_iter()).tick_labels()[1], "20");
        assert_eq!(bounds(std::iter::empty()), (0.0, 1.0));
    }
}
