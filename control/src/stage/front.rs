//! The static parts of the stage's front, shared by the simulated stage and by the
//! feedforward that inverts it: the amplifier's rails and slew limit, and the shapes
//! on the hysteresis output (the asymmetry polynomial in `v`, the output asymmetry of
//! `w`).
//!
//! `docs/model-format.md` gives the order: `u → saturation → slew limit → v →
//! hysteresis (widened by the rate) → asymmetry → output asymmetry → w`.

use crate::hysteresis::PrandtlIshlinskii;
use crate::model::{Asymmetry, Extensions, Shape};

/// The amplifier's rails and slew limit: `u(k) → v(k)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Amplifier {
    /// Rails `(min, max)`, input unit.
    pub saturation: Option<(f64, f64)>,
    /// Largest change of the output per sample, input unit.
    pub slew_step: Option<f64>,
}

impl Amplifier {
    /// The amplifier of `x` at the sample time `ts_s`.
    pub fn of(x: &Extensions, ts_s: f64) -> Self {
        Self {
            saturation: x.saturation,
            slew_step: x.slew_v_per_s.map(|r| r * ts_s),
        }
    }

    /// Whether the amplifier passes every input as it is.
    pub fn is_ideal(&self) -> bool {
        self.saturation.is_none() && self.slew_step.is_none()
    }

    /// `v(k)` for `u(k)` after `v(k−1) = v_last`: clamped to the rails, then moved at
    /// most one slew step from `v_last`. An input the amplifier passes keeps its bits.
    #[inline]
    pub fn output(&self, u: f64, v_last: f64) -> f64 {
        let mut v = u;
        if let Some((lo, hi)) = self.saturation {
            v = v.clamp(lo, hi);
        }
        if let Some(step) = self.slew_step {
            // Compared rather than clamped, so an unlimited change keeps v's bits.
            if v > v_last + step {
                v = v_last + step;
            } else if v < v_last - step {
                v = v_last - step;
            }
        }
        v
    }
}

/// The static shapes on the hysteresis output `w` for the amplifier output `v`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Shapes {
    /// `asymmetric_hysteresis`: a polynomial in `v` added to `w`.
    pub asymmetry: Option<Asymmetry>,
    /// `output_asymmetry`: a shape of `w`, after the asymmetry.
    pub output_asymmetry: Option<Shape>,
}

impl Shapes {
    /// The shapes of `x`.
    pub fn of(x: &Extensions) -> Self {
        Self {
            asymmetry: x.asymmetry,
            output_asymmetry: x.output_asymmetry,
        }
    }

    /// Whether `w` passes unshaped.
    pub fn is_identity(&self) -> bool {
        self.asymmetry.is_none() && self.output_asymmetry.is_none()
    }

    /// The shaped hysteresis output for `v` and the play operators' sum `w`.
    #[inline]
    pub fn apply(&self, v: f64, mut w: f64) -> f64 {
        if let Some(a) = &self.asymmetry {
            let x = v - a.centre_v;
            w += x * x * (a.quadratic + a.cubic * x);
        }
        if let Some(s) = &self.output_asymmetry {
            w = s.apply(w);
        }
        w
    }

    /// `∂(shaped)/∂v` at `v` for the slope `h_slope = ∂w/∂v` of the operators' sum
    /// there, at the operators' output `w`.
    pub fn slope(&self, v: f64, w: f64, h_slope: f64) -> f64 {
        let mut inner = h_slope;
        let mut w_in = w;
        if let Some(a) = &self.asymmetry {
            let x = v - a.centre_v;
            inner += x * (2.0 * a.quadratic + 3.0 * a.cubic * x);
            w_in += x * x * (a.quadratic + a.cubic * x);
        }
        match &self.output_asymmetry {
            Some(s) => {
                let d = w_in - s.centre;
                inner * (1.0 + d * (2.0 * s.quadratic + 3.0 * s.cubic * d))
            }
            None => inner,
        }
    }

    /// The smallest and largest slope `∂(shaped)/∂v` on `model`'s branches over the
    /// input range `(lo, hi)`.
    ///
    /// Bounded on a grid of inputs and of operator sums over the range, for every
    /// branch slope of the P-I (its partial sums of weights in threshold order): the
    /// slope right after a reversal is the first weight's, on the loading curve the
    /// whole sum. A real stage's output rises with its input, so a minimum at or below
    /// 0 is a shape no stage has (and eq 6 of 000 cannot invert it).
    pub fn slope_range(&self, model: &PrandtlIshlinskii, (lo, hi): (f64, f64)) -> (f64, f64) {
        let mut partial = 0.0;
        let slopes: Vec<f64> = model
            .weights()
            .iter()
            .map(|q| {
                partial += q;
                partial
            })
            .collect();
        let total = partial;
        // Operator sums over the range: from the loading curve's foot to its top.
        let spread: f64 = model
            .thresholds()
            .iter()
            .zip(model.weights())
            .map(|(r, q)| r * q.abs())
            .sum();
        let (w_lo, w_hi) = (total * lo - spread, total * hi + spread);
        let at = |a: f64, b: f64, i: usize| a + (b - a) * i as f64 / (SLOPE_GRID - 1) as f64;
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..SLOPE_GRID {
            let v = at(lo, hi, i);
            for j in 0..SLOPE_GRID {
                let w = at(w_lo, w_hi, j);
                for &s in &slopes {
                    let d = self.slope(v, w, s);
                    min = min.min(d);
                    max = max.max(d);
                }
            }
        }
        (min, max)
    }
}

/// Points per axis of the grid [`Shapes::slope_range`] checks.
const SLOPE_GRID: usize = 41;

#[cfg(test)]
mod tests {
    use super::*;

    /// The slope matches a central difference of `apply` on a branch of slope 0.7.
    #[test]
    fn slope_is_the_derivative_of_the_shapes() {
        let s = Shapes {
            asymmetry: Some(Asymmetry {
                centre_v: 1.0,
                quadratic: 0.03,
                cubic: -0.002,
            }),
            output_asymmetry: Some(Shape {
                centre: 2.0,
                quadratic: 0.02,
                cubic: 0.001,
            }),
        };
        for v in [-3.0, 0.0, 2.5, 7.0] {
            let w = |v: f64| 0.7 * v + 0.3;
            let h = 1e-6;
            let numeric = (s.apply(v + h, w(v + h)) - s.apply(v - h, w(v - h))) / (2.0 * h);
            let exact = s.slope(v, w(v), 0.7);
            assert!(
                (numeric - exact).abs() < 1e-6,
                "v={v}: {numeric} vs {exact}"
            );
        }
    }

    /// Rails clamp, the slew step limits the change, an ideal amplifier keeps bits.
    #[test]
    fn amplifier_clamps_then_limits_the_step() {
        let a = Amplifier {
            saturation: Some((0.0, 4.5)),
            slew_step: Some(0.1),
        };
        assert_eq!(a.output(9.0, 4.45), 4.5);
        assert_eq!(a.output(9.0, 4.0), 4.1);
        assert_eq!(a.output(-1.0, 0.05), 0.0);
        assert_eq!(Amplifier::default().output(0.1 + 0.2, 7.0), 0.1 + 0.2);
    }
}
