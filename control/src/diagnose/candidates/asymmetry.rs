//! The shapes of the hysteresis output: `asymmetric_hysteresis`, a polynomial
//! `quadratic·(v − c)² + cubic·(v − c)³` of the command added to it, and
//! `output_asymmetry`, the same polynomial of the output itself. The centre `c` is
//! searched around the range the argument covers and the coefficients come from
//! least squares.
//!
//! The centre is not fixed at the middle of the range: an asymmetry about 5 V seen on
//! a command of 0-5 V has, about the command's middle, a linear part as large as its
//! curvature, which a polynomial without a linear term fixed there cannot follow (and
//! a cubic fitted to it turns the output over above the command). The centre stays
//! near the range the data covers ([`ASYMMETRY_REACH`], [`OUTPUT_REACH`]): further out
//! the polynomial is mostly a slope over the data, which is a gain error, and a centre
//! at the search's edge is not a finding. The response is
//! close to linear in what the shape adds, so four runs give the responses to
//! `d⁰ … d³` (`d` the argument's offset from the range's middle), and the bases for
//! any centre are their binomial combinations: the search costs no run.

use super::richer::{HYSTERESIS_RISES, rises};
use super::{Candidate, Ctx, Fitted};
use crate::diagnose::bounds::Check;
use crate::diagnose::search::golden;
use crate::model::ExtensionSpec;

/// The extension with a centre and the two coefficients.
type Make<'a> = &'a dyn Fn(f64, f64, f64) -> ExtensionSpec;

/// Points of the centre's grid before the golden section.
const CENTRE_GRID: usize = 41;

/// How far from the middle of the command's range the asymmetry's centre is searched,
/// in half spans: 1.5 reaches a quarter span beyond either end. A vertex there still
/// bends the polynomial visibly over the data (observed: an asymmetry about 5 V under
/// a command of 0-4.85 V, 1.06 half spans out); further out the polynomial is mostly
/// a slope over the data, a gain error (observed: a 3 % gain error of an independent
/// stage was fitted as a vertex 1.6 half spans out, which with a reach of 2 was named).
const ASYMMETRY_REACH: f64 = 1.5;

/// The same for the output asymmetry, whose vertex must lie inside the hysteresis
/// output's range: a quarter span out, it took that gain error for an output bow
/// (vertex 1.5 half spans out). A bow about the output's own middle is what a stage's
/// output envelope does.
const OUTPUT_REACH: f64 = 1.0;

/// The responses to `t⁰ … t³`, `t = (a − c0)/h` for the shape's argument `a`, from
/// the quadratic unit at three centres and the cubic unit at `c0`:
/// `R[(t − δ)²] = R[t²] − 2δ R[t] + δ² R[1]`.
struct Powers {
    r: [Vec<f64>; 4],
}

impl Powers {
    fn of(x: &Ctx, make: Make, c0: f64, h: f64) -> Option<Self> {
        let q_at = |delta: f64| x.basis(&make(c0 + delta * h, 1.0 / (h * h), 0.0));
        let (qm, q0, qp) = (q_at(-1.0)?, q_at(0.0)?, q_at(1.0)?);
        let cubic = x.basis(&make(c0, 0.0, 1.0 / (h * h * h)))?;
        let r1: Vec<f64> = qm.iter().zip(&qp).map(|(m, p)| 0.25 * (m - p)).collect();
        let r0: Vec<f64> = qm
            .iter()
            .zip(&qp)
            .zip(&q0)
            .map(|((m, p), z)| 0.5 * (m + p) - z)
            .collect();
        Some(Self {
            r: [r0, r1, q0, cubic],
        })
    }

    /// The responses to `(t − δ)²` and `(t − δ)³`.
    fn at(&self, delta: f64) -> (Vec<f64>, Vec<f64>) {
        let [r0, r1, r2, r3] = &self.r;
        let d = delta;
        let q = (0..r0.len())
            .map(|k| r2[k] - 2.0 * d * r1[k] + d * d * r0[k])
            .collect();
        let c = (0..r0.len())
            .map(|k| r3[k] - 3.0 * d * r2[k] + 3.0 * d * d * r1[k] - d * d * d * r0[k])
            .collect();
        (q, c)
    }
}

/// The coefficients per unit of `(t − δ)` and the RMSE left on the fitting blocks.
struct AtCentre {
    k: (f64, f64),
    rmse: f64,
}

/// The polynomial at `delta` by least squares: quadratic and cubic, or the quadratic
/// alone where `keeps(q, c)` says the cubic turns the output over.
fn fit_at(x: &Ctx, p: &Powers, delta: f64, keeps: impl Fn(f64, f64) -> bool) -> Option<AtCentre> {
    let (q, c) = p.at(delta);
    let k = x.data.ls(&x.e, &[&q, &c])?;
    let k = if keeps(k[0], k[1]) {
        (k[0], k[1])
    } else {
        (x.data.ls(&x.e, &[&q])?[0], 0.0)
    };
    let r: Vec<f64> =
        x.e.iter()
            .zip(q.iter().zip(&c))
            .map(|(e, (q, c))| e - k.0 * q - k.1 * c)
            .collect();
    Some(AtCentre {
        k,
        rmse: x.data.rmse(&r, false),
    })
}

/// A fitted centred polynomial.
struct Centred {
    spec: ExtensionSpec,
    centre: f64,
    quadratic: f64,
    cubic: f64,
    least_slope: Option<f64>,
}

/// The polynomial of an argument spanning `(lo, hi)`: its centre on a grid over
/// `reach` half spans about its middle, then golden section; the hysteresis must keep rising over the stage's input
/// range ([`Ctx::least_slope`]).
fn centred(x: &Ctx, make: Make, (lo, hi): (f64, f64), reach: f64) -> Option<Centred> {
    let (c0, h) = (0.5 * (lo + hi), 0.5 * (hi - lo));
    if h.is_nan() || h <= 0.0 {
        return None;
    }
    let p = Powers::of(x, make, c0, h)?;
    let ext = |delta: f64, (q, c): (f64, f64)| make(c0 + delta * h, q / (h * h), c / (h * h * h));
    let rising = |delta: f64| {
        move |q: f64, c: f64| x.least_slope(&ext(delta, (q, c))).is_none_or(|s| s > 0.0)
    };
    let cost = |delta: f64| fit_at(x, &p, delta, rising(delta)).map_or(f64::INFINITY, |f| f.rmse);
    let grid: Vec<f64> = (0..CENTRE_GRID)
        .map(|i| reach * (2.0 * i as f64 / (CENTRE_GRID - 1) as f64 - 1.0))
        .collect();
    let costs: Vec<f64> = grid.iter().map(|&d| cost(d)).collect();
    let best = (0..CENTRE_GRID).min_by(|&i, &j| costs[i].total_cmp(&costs[j]))?;
    let delta = if best == 0 || best == CENTRE_GRID - 1 {
        grid[best]
    } else {
        golden(cost, grid[best - 1], grid[best + 1], 30)
    };
    let fit = fit_at(x, &p, delta, rising(delta))?;
    let spec = ext(delta, fit.k);
    Some(Centred {
        least_slope: x.least_slope(&spec),
        spec,
        centre: c0 + delta * h,
        quadratic: fit.k.0 / (h * h),
        cubic: fit.k.1 / (h * h * h),
    })
}

/// Which shape, with the name of its centre and how far it is searched.
struct Kind {
    candidate: Candidate,
    centre_name: &'static str,
    reach: f64,
    /// The centre's range in words.
    allowed: &'static str,
}

/// The candidate's finding from `f`: its swing over `(lo, hi)` times `scale`, as a
/// share of the output's range, and the checks.
fn finding(x: &Ctx, k: &Kind, f: Centred, (lo, hi): (f64, f64), scale: f64) -> Fitted {
    let centre_name = k.centre_name;
    let poly = |a: f64| {
        let d = a - f.centre;
        d * d * (f.quadratic + f.cubic * d)
    };
    let (p_lo, p_hi) = (0..=20)
        .map(|i| poly(lo + (hi - lo) * i as f64 / 20.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let share = (p_hi - p_lo) * scale / x.y_range;
    let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
    let around = (mid - k.reach * half, mid + k.reach * half);
    let checks = [
        Check::searched(centre_name, f.centre, around, k.allowed, around),
        Check::solved(
            "share_of_range",
            share,
            (0.0, 0.5),
            "at most 50 % of the output's range",
        ),
    ]
    .into_iter()
    .chain(rises(f.least_slope, HYSTERESIS_RISES));
    x.fitted(
        k.candidate,
        f.spec,
        [
            (centre_name, f.centre),
            ("quadratic", f.quadratic),
            ("cubic", f.cubic),
            ("share_of_range", share),
        ]
        .into_iter()
        .chain(f.least_slope.map(|s| ("least_slope", s)))
        .collect(),
        checks.collect(),
    )
}

/// `asymmetric_hysteresis`: a polynomial of the command, centred inside its range.
pub(super) fn asymmetric(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().asymmetry.is_some() || x.u_hi <= x.u_lo {
        return None;
    }
    let make = |centre_v, quadratic, cubic| ExtensionSpec::AsymmetricHysteresis {
        centre_v,
        quadratic,
        cubic,
    };
    let kind = Kind {
        candidate: Candidate::AsymmetricHysteresis,
        centre_name: "centre_v",
        reach: ASYMMETRY_REACH,
        allowed: "within a quarter of the command's span of its range",
    };
    let range = (x.u_lo, x.u_hi);
    let f = centred(x, &make, range, kind.reach)?;
    let scale = x.g1.unwrap_or(1.0).abs();
    Some(finding(x, &kind, f, range, scale))
}

/// `output_asymmetry`: a polynomial of the hysteresis output, centred inside the
/// range the model's output over `G(1)` covers.
pub(super) fn output_asymmetry(x: &Ctx) -> Option<Fitted> {
    if x.model.extensions().output_asymmetry.is_some() || x.model.hysteresis().is_none() {
        return None;
    }
    let g1 = x.g1?;
    let (lo, hi) = x
        .base
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let off = x.model.output_offset();
    let (w_a, w_b) = ((lo - off) / g1, (hi - off) / g1);
    let range = (w_a.min(w_b), w_a.max(w_b));
    let make = |centre, quadratic, cubic| ExtensionSpec::OutputAsymmetry {
        centre,
        quadratic,
        cubic,
    };
    let kind = Kind {
        candidate: Candidate::OutputAsymmetry,
        centre_name: "centre",
        reach: OUTPUT_REACH,
        allowed: "inside the hysteresis output's range",
    };
    let f = centred(x, &make, range, kind.reach)?;
    Some(finding(x, &kind, f, range, g1.abs()))
}
