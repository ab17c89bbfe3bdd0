//! The gains the tuner searches, per loop: their grid around the controller's own
//! gains, their neighbours for the pattern search, and their bounds.
//!
//! The MPC's closed form depends on `R_0/Q_0` only (eq 24 scales with `Q_0`), so
//! `q0` is kept and `r0` is searched. A gain of 0 stays 0 (a PI without its
//! proportional part stays one), and the parts the file has (integral, shaper,
//! Smith predictor, compensator, the bounds of eq 25) are kept as they are: tuning
//! never widens a bound.

use std::fmt;

use crate::controller::MAX_NP;
use crate::controller_config::ControllerSpec;

/// The tunable gains of one controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gains {
    /// 000's MPC [+ integral] (eqs 21-29).
    Mpc {
        /// `N_p` of eq 21.
        np: usize,
        /// `N_c` of eq 21.
        nc: usize,
        /// `Q_0` of eq 22 (kept).
        q0: f64,
        /// `R_0` of eq 22.
        r0: f64,
        /// `K_i` of eq 28, 1/s, when the file has the integral.
        ki: Option<f64>,
    },
    /// 001's PI (Table 1).
    Pi {
        /// `K_p`.
        kp: f64,
        /// `K_i`, 1/s.
        ki: f64,
    },
}

/// Longest horizon the tuner tries: each step's work grows with `N_p`, and beyond a
/// few hundred milliseconds of preview at the loop rates here nothing is gained.
const NP_MAX: usize = if MAX_NP < 80 { MAX_NP } else { 80 };

/// Longest control horizon tried (000 uses 3).
const NC_MAX: usize = 10;

/// Bounds of the continuous gains, relative to the file's (factors either way).
const SPAN: f64 = 1e4;

/// Smallest `R_0` tried when the file has `R_0 = 0`, as a fraction of `Q_0`.
const R0_FROM_ZERO: f64 = 1e-3;

impl Gains {
    /// The gains of `spec`, or `None` for the open loop (no gains to tune).
    pub fn of(spec: &ControllerSpec) -> Option<Self> {
        match spec {
            ControllerSpec::OpenLoop { .. } => None,
            ControllerSpec::Mpc {
                np,
                nc,
                q0,
                r0,
                integral,
                ..
            } => Some(Self::Mpc {
                np: *np,
                nc: *nc,
                q0: *q0,
                r0: *r0,
                ki: integral.as_ref().map(|i| i.ki),
            }),
            ControllerSpec::Pi { kp, ki, .. } => Some(Self::Pi { kp: *kp, ki: *ki }),
        }
    }

    /// `spec` with these gains in place of its own (everything else kept).
    pub fn apply(&self, spec: &ControllerSpec) -> ControllerSpec {
        let mut out = spec.clone();
        match (self, &mut out) {
            (
                Self::Mpc {
                    np: g_np,
                    nc: g_nc,
                    r0: g_r0,
                    ki: g_ki,
                    ..
                },
                ControllerSpec::Mpc {
                    np,
                    nc,
                    r0,
                    integral,
                    ..
                },
            ) => {
                (*np, *nc, *r0) = (*g_np, *g_nc, *g_r0);
                if let (Some(i), Some(k)) = (integral, g_ki) {
                    i.ki = *k;
                }
            }
            (Self::Pi { kp: g_kp, ki: g_ki }, ControllerSpec::Pi { kp, ki, .. }) => {
                (*kp, *ki) = (*g_kp, *g_ki);
            }
            _ => {}
        }
        out
    }

    /// The starting grid around `self` (which it contains), for a model whose input
    /// delay is `delay` samples: the MPC's horizon also tries `N_p` lengthened by
    /// the delay, which the first predictions cannot act on.
    pub(super) fn grid(&self, delay: usize) -> Vec<Gains> {
        let mut out = vec![*self];
        match *self {
            Self::Mpc { np, nc, q0, r0, ki } => {
                let r0_base = if r0 > 0.0 { r0 } else { R0_FROM_ZERO * q0 };
                let nps = dedup([np / 2, np, np + delay, 2 * np + delay]);
                let ncs = dedup([1, nc]);
                let kis: Vec<Option<f64>> = match ki {
                    Some(k) => [0.25, 0.5, 1.0, 2.0, 4.0].map(|f| Some(f * k)).to_vec(),
                    None => vec![None],
                };
                for &np in &nps {
                    for &nc in &ncs {
                        for f in [0.01, 0.1, 1.0, 10.0, 100.0] {
                            for &ki in &kis {
                                let g = Self::Mpc {
                                    np,
                                    nc,
                                    q0,
                                    r0: f * r0_base,
                                    ki,
                                };
                                out.push(g);
                            }
                        }
                    }
                }
            }
            Self::Pi { kp, ki } => {
                for fp in [0.25, 0.5, 1.0, 2.0, 4.0] {
                    for fi in [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0] {
                        out.push(Self::Pi {
                            kp: fp * kp,
                            ki: fi * ki,
                        });
                    }
                }
            }
        }
        let mut kept: Vec<Gains> = Vec::with_capacity(out.len());
        for g in out.into_iter().filter_map(|g| g.bounded(self)) {
            if !kept.contains(&g) {
                kept.push(g);
            }
        }
        kept
    }

    /// The pattern search's neighbours: each continuous gain times and divided by
    /// `factor`, each horizon one up and one down, inside the bounds around `base`.
    pub(super) fn neighbours(&self, factor: f64, base: &Gains) -> Vec<Gains> {
        let mut out = Vec::new();
        match *self {
            Self::Mpc { np, nc, q0, r0, ki } => {
                let at = |np: usize, nc: usize, r0: f64, ki: Option<f64>| Self::Mpc {
                    np,
                    nc,
                    q0,
                    r0,
                    ki,
                };
                out.push(at(np + 1, nc, r0, ki));
                out.push(at(np.saturating_sub(1), nc, r0, ki));
                out.push(at(np, nc + 1, r0, ki));
                out.push(at(np, nc.saturating_sub(1), r0, ki));
                out.push(at(np, nc, r0 * factor, ki));
                out.push(at(np, nc, r0 / factor, ki));
                if let Some(k) = ki {
                    out.push(at(np, nc, r0, Some(k * factor)));
                    out.push(at(np, nc, r0, Some(k / factor)));
                }
            }
            Self::Pi { kp, ki } => {
                for (p, i) in [(factor, 1.0), (1.0 / factor, 1.0), (1.0, factor)] {
                    out.push(Self::Pi {
                        kp: kp * p,
                        ki: ki * i,
                    });
                }
                out.push(Self::Pi {
                    kp,
                    ki: ki / factor,
                });
            }
        }
        out.into_iter()
            .filter_map(|g| g.bounded(base))
            .filter(|g| g != self)
            .collect()
    }

    /// `self` if it lies inside the bounds around `base`: horizons `1 ≤ N_c ≤ N_p ≤
    /// NP_MAX` and `N_c ≤ NC_MAX`, continuous gains within [`SPAN`] of `base`'s.
    fn bounded(self, base: &Gains) -> Option<Gains> {
        let within = |v: f64, b: f64| {
            v.is_finite() && (b == 0.0 && v == 0.0 || b > 0.0 && v >= b / SPAN && v <= b * SPAN)
        };
        let ok = match (self, *base) {
            (
                Self::Mpc { np, nc, q0, r0, ki },
                Self::Mpc {
                    r0: b_r0, ki: b_ki, ..
                },
            ) => {
                let r0_base = if b_r0 > 0.0 { b_r0 } else { R0_FROM_ZERO * q0 };
                (1..=NP_MAX).contains(&np)
                    && (1..=np.min(NC_MAX)).contains(&nc)
                    && (within(r0, r0_base) || r0 == b_r0)
                    && match (ki, b_ki) {
                        (Some(k), Some(b)) => within(k, b),
                        (None, None) => true,
                        _ => false,
                    }
            }
            (Self::Pi { kp, ki }, Self::Pi { kp: b_kp, ki: b_ki }) => {
                within(kp, b_kp) && within(ki, b_ki)
            }
            _ => false,
        };
        ok.then_some(self)
    }
}

fn dedup<const N: usize>(v: [usize; N]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::with_capacity(N);
    for x in v {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

impl fmt::Display for Gains {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Mpc { np, nc, q0, r0, ki } => {
                write!(f, "np {np}, nc {nc}, q0 {q0:.4}, r0 {r0:.4e}")?;
                match ki {
                    Some(k) => write!(f, ", ki {k:.4}"),
                    None => Ok(()),
                }
            }
            Self::Pi { kp, ki } => write!(f, "kp {kp:.4e}, ki {ki:.4}"),
        }
    }
}
