//! Gain and phase margins of a general SISO loop `L`, continuous (`L(jω)`) or
//! discrete (`L(e^{jωTs})` up to Nyquist), given as a closure so that loops with
//! pure delays and input shapers (not rational) are covered.
//!
//! Crossings are bracketed on a dense logarithmic grid, which finds every crossing
//! the grid resolves however many there are, then refined by bisection.

use std::f64::consts::PI;

use nalgebra::Complex;
use thiserror::Error;

/// Why a margin computation was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MarginError {
    /// A grid bound is not a positive finite frequency.
    #[error("field `{field}`: {value} Hz is not allowed (allowed: finite and > 0)")]
    Bound {
        /// `f_min_hz` or `f_max_hz`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// The grid bounds are not increasing.
    #[error("field `f_max_hz`: {f_max_hz} Hz is not allowed (allowed: > f_min_hz = {f_min_hz} Hz)")]
    Order {
        /// Lower bound given.
        f_min_hz: f64,
        /// Upper bound given.
        f_max_hz: f64,
    },
    /// Too few grid points per decade.
    #[error(
        "field `points_per_decade`: {0} is not allowed (allowed: 10 <= points_per_decade <= 100000)"
    )]
    Density(usize),
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// The grid starts at or above the Nyquist frequency of a discrete loop.
    #[error(
        "field `f_min_hz`: {f_min_hz} Hz is not allowed (allowed: < Nyquist = {nyquist_hz} Hz)"
    )]
    AboveNyquist {
        /// Lower bound given.
        f_min_hz: f64,
        /// `1 / (2 ts_s)`.
        nyquist_hz: f64,
    },
}

/// A logarithmic frequency grid on which crossings are bracketed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreqGrid {
    f_min_hz: f64,
    f_max_hz: f64,
    points_per_decade: usize,
}

impl FreqGrid {
    /// A grid from `f_min_hz` to `f_max_hz` with `points_per_decade` points per decade.
    pub fn new(
        f_min_hz: f64,
        f_max_hz: f64,
        points_per_decade: usize,
    ) -> Result<Self, MarginError> {
        for (field, value) in [("f_min_hz", f_min_hz), ("f_max_hz", f_max_hz)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(MarginError::Bound { field, value });
            }
        }
        if f_max_hz <= f_min_hz {
            return Err(MarginError::Order { f_min_hz, f_max_hz });
        }
        if !(10..=100_000).contains(&points_per_decade) {
            return Err(MarginError::Density(points_per_decade));
        }
        Ok(Self {
            f_min_hz,
            f_max_hz,
            points_per_decade,
        })
    }

    /// Lower bound in Hz.
    pub fn f_min_hz(&self) -> f64 {
        self.f_min_hz
    }

    /// Upper bound in Hz.
    pub fn f_max_hz(&self) -> f64 {
        self.f_max_hz
    }

    /// Grid density.
    pub fn points_per_decade(&self) -> usize {
        self.points_per_decade
    }

    /// The grid frequencies in rad/s, both bounds included.
    fn omegas_rad_s(&self, f_max_hz: f64) -> Vec<f64> {
        let decades = (f_max_hz / self.f_min_hz).log10();
        let n = ((decades * self.points_per_decade as f64).ceil() as usize).max(1) + 1;
        let (l0, l1) = ((2.0 * PI * self.f_min_hz).ln(), (2.0 * PI * f_max_hz).ln());
        (0..n)
            .map(|i| {
                if i == 0 {
                    2.0 * PI * self.f_min_hz
                } else if i + 1 == n {
                    2.0 * PI * f_max_hz
                } else {
                    (l0 + (l1 - l0) * i as f64 / (n - 1) as f64).exp()
                }
            })
            .collect()
    }
}

/// One crossover of a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Crossover frequency in Hz.
    pub freq_hz: f64,
    /// The margin there: `-20 log10 |L|` in dB at a phase crossover, `180° + ∠L`
    /// wrapped to (-180°, 180°] at a gain crossover.
    pub value: f64,
}

/// Every crossover found on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopCrossings {
    /// Where the phase is -180° (mod 360°): `L` crosses the negative real axis.
    pub phase_crossovers: Vec<Crossing>,
    /// Where `|L| = 1`.
    pub gain_crossovers: Vec<Crossing>,
}

/// The classical stability margins of a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// Smallest gain margin over all phase crossovers in dB (`+∞` when there is none).
    pub gm_db: f64,
    /// Frequency of that phase crossover in Hz.
    pub gm_freq_hz: Option<f64>,
    /// Smallest phase margin over all gain crossovers in degrees (`+∞` when there is none).
    pub pm_deg: f64,
    /// Frequency of that gain crossover in Hz.
    pub pm_freq_hz: Option<f64>,
}

impl LoopCrossings {
    /// The smallest margins of each kind.
    pub fn margins(&self) -> Margins {
        let min = |v: &[Crossing]| v.iter().copied().min_by(|a, b| a.value.total_cmp(&b.value));
        let gm = min(&self.phase_crossovers);
        let pm = min(&self.gain_crossovers);
        Margins {
            gm_db: gm.map_or(f64::INFINITY, |c| c.value),
            gm_freq_hz: gm.map(|c| c.freq_hz),
            pm_deg: pm.map_or(f64::INFINITY, |c| c.value),
            pm_freq_hz: pm.map(|c| c.freq_hz),
        }
    }
}

/// Bisection steps on ln ω: 2^-60 of the bracket is below f64 resolution.
const BISECTION_STEPS: usize = 60;

/// `180° + ∠L` wrapped to (-180°, 180°].
fn phase_margin_deg(l: Complex<f64>) -> f64 {
    let arg_deg = l.arg().to_degrees();
    if arg_deg <= 0.0 {
        180.0 + arg_deg
    } else {
        arg_deg - 180.0
    }
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Root of `f(L(ω))` between `lo` and `hi` (where its signs differ) by bisection on ln ω.
fn bisect(
    l: &impl Fn(f64) -> Complex<f64>,
    f: impl Fn(Complex<f64>) -> f64,
    mut lo: f64,
    mut hi: f64,
) -> f64 {
    let s_lo = sign(f(l(lo)));
    for _ in 0..BISECTION_STEPS {
        let mid = (lo * hi).sqrt();
        let s = sign(f(l(mid)));
        if s == 0 {
            return mid;
        }
        if s == s_lo {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi <= lo * (1.0 + 4.0 * f64::EPSILON) {
            break;
        }
    }
    (lo * hi).sqrt()
}

/// Every crossover of `l(ω)` (ω in rad/s) found on `omegas`.
///
/// `nyquist_last` says that the last grid point is the Nyquist frequency of a
/// discrete loop, where a real-coefficient `L` is real: its rounding-level
/// imaginary part is taken as zero there so that a crossing at Nyquist counts once.
fn crossings_on(
    l: &impl Fn(f64) -> Complex<f64>,
    omegas: &[f64],
    nyquist_last: bool,
) -> LoopCrossings {
    let mut vals: Vec<Complex<f64>> = omegas.iter().map(|&w| l(w)).collect();
    if nyquist_last
        && let Some(v) = vals.last_mut()
        && v.im.abs() <= 1e-9 * v.norm()
    {
        v.im = 0.0;
    }
    let im = |v: Complex<f64>| v.im;
    let log_mag = |v: Complex<f64>| v.norm().ln();
    let mut phase = Vec::new();
    let mut gain = Vec::new();
    let to_hz = |w: f64| w / (2.0 * PI);
    for i in 0..vals.len() {
        let v = vals[i];
        if !(v.re.is_finite() && v.im.is_finite()) {
            continue;
        }
        // A crossing exactly on a grid point.
        if v.im == 0.0 && v.re < 0.0 {
            phase.push(Crossing {
                freq_hz: to_hz(omegas[i]),
                value: -20.0 * v.norm().log10(),
            });
        }
        if v.norm() == 1.0 {
            gain.push(Crossing {
                freq_hz: to_hz(omegas[i]),
                value: phase_margin_deg(v),
            });
        }
        let Some(&u) = vals.get(i + 1) else { continue };
        if !(u.re.is_finite() && u.im.is_finite()) {
            continue;
        }
        if sign(v.im) * sign(u.im) < 0 {
            let w = bisect(l, im, omegas[i], omegas[i + 1]);
            let x = l(w);
            if x.re < 0.0 {
                phase.push(Crossing {
                    freq_hz: to_hz(w),
                    value: -20.0 * x.norm().log10(),
                });
            }
        }
        if sign(log_mag(v)) * sign(log_mag(u)) < 0 {
            let w = bisect(l, log_mag, omegas[i], omegas[i + 1]);
            gain.push(Crossing {
                freq_hz: to_hz(w),
                value: phase_margin_deg(l(w)),
            });
        }
    }
    LoopCrossings {
        phase_crossovers: phase,
        gain_crossovers: gain,
    }
}

/// Every crossover of a continuous loop; `l` maps ω in rad/s to `L(jω)`.
pub fn loop_crossings(l: impl Fn(f64) -> Complex<f64>, grid: &FreqGrid) -> LoopCrossings {
    crossings_on(&l, &grid.omegas_rad_s(grid.f_max_hz), false)
}

/// Gain and phase margins of a continuous loop; `l` maps ω in rad/s to `L(jω)`.
pub fn loop_margins(l: impl Fn(f64) -> Complex<f64>, grid: &FreqGrid) -> Margins {
    loop_crossings(l, grid).margins()
}

/// Every crossover of a discrete loop; `l` maps `z` to `L(z)`, evaluated at
/// `z = e^{jωTs}` on the grid cut at the Nyquist frequency `1 / (2 ts_s)`.
pub fn discrete_loop_crossings(
    l: impl Fn(Complex<f64>) -> Complex<f64>,
    ts_s: f64,
    grid: &FreqGrid,
) -> Result<LoopCrossings, MarginError> {
    if !(ts_s.is_finite() && ts_s > 0.0) {
        return Err(MarginError::SampleTime(ts_s));
    }
    let nyquist_hz = 0.5 / ts_s;
    if grid.f_min_hz >= nyquist_hz {
        return Err(MarginError::AboveNyquist {
            f_min_hz: grid.f_min_hz,
            nyquist_hz,
        });
    }
    let at_nyquist = grid.f_max_hz >= nyquist_hz;
    let omegas = grid.omegas_rad_s(grid.f_max_hz.min(nyquist_hz));
    let lw = |w: f64| l(Complex::from_polar(1.0, w * ts_s));
    Ok(crossings_on(&lw, &omegas, at_nyquist))
}

/// Gain and phase margins of a discrete loop; `l` maps `z` to `L(z)` (see
/// [`discrete_loop_crossings`]).
pub fn discrete_loop_margins(
    l: impl Fn(Complex<f64>) -> Complex<f64>,
    ts_s: f64,
    grid: &FreqGrid,
) -> Result<Margins, MarginError> {
    Ok(discrete_loop_crossings(l, ts_s, grid)?.margins())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_with_delay_has_closed_form_margins() {
        // L = k e^{-jωτ} / (jω): |L| = 1 at ω = k, PM = 90° - kτ;
        // phase -180° at ω = π/(2τ), GM = -20 log10(2kτ/π).
        let (k, tau) = (100.0_f64, 1e-3_f64);
        let l = |w: f64| {
            let s = Complex::new(0.0, w);
            (-s * tau).exp() * k / s
        };
        let grid = FreqGrid::new(0.1, 1e4, 100).unwrap();
        let m = loop_margins(l, &grid);
        assert!((m.pm_deg - (90.0 - (k * tau).to_degrees())).abs() < 1e-9);
        assert!((m.pm_freq_hz.unwrap() - k / (2.0 * PI)).abs() < 1e-9);
        let gm = -20.0 * (2.0 * k * tau / PI).log10();
        assert!((m.gm_db - gm).abs() < 1e-9, "{} vs {gm}", m.gm_db);
        assert!((m.gm_freq_hz.unwrap() - 1.0 / (4.0 * tau)).abs() < 1e-9);
        // Further phase crossovers at (4k+1)π/(2τ) all have larger margins.
        assert!(loop_crossings(l, &grid).phase_crossovers.len() >= 10);
    }
}
