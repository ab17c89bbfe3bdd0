//! What a fitted candidate must satisfy to be named as physics: each parameter has
//! a documented physical range (`docs/diagnosis-format.md`, "Physical ranges"), and a
//! parameter that the search left at the edge of its range did not find a minimum.
//! A candidate that fails either is reported as rejected, with the reason, and is
//! never named.

use std::fmt;

/// One parameter's check.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Check {
    /// The parameter, as in the finding's parameters.
    pub parameter: &'static str,
    /// Its fitted value.
    pub value: f64,
    /// What a real stage can do, inclusive.
    pub physical: (f64, f64),
    /// The same in words, with the unit.
    pub allowed: &'static str,
    /// The range the search covered, if the parameter was searched (not solved).
    pub searched: Option<(f64, f64)>,
}

impl Check {
    /// A parameter solved in closed form (least squares): only its physical range.
    pub fn solved(
        parameter: &'static str,
        value: f64,
        physical: (f64, f64),
        allowed: &'static str,
    ) -> Self {
        Self {
            parameter,
            value,
            physical,
            allowed,
            searched: None,
        }
    }

    /// A searched parameter: its physical range and the search's.
    pub fn searched(
        parameter: &'static str,
        value: f64,
        physical: (f64, f64),
        allowed: &'static str,
        searched: (f64, f64),
    ) -> Self {
        Self {
            searched: Some(searched),
            ..Self::solved(parameter, value, physical, allowed)
        }
    }
}

/// Why a candidate is not named.
#[derive(Debug, Clone, PartialEq)]
pub enum RejectReason {
    /// A parameter is outside what a real stage can do.
    Unphysical {
        /// The parameter.
        parameter: &'static str,
        /// Its fitted value.
        value: f64,
        /// The physical range, in words.
        allowed: &'static str,
    },
    /// A parameter sits at the edge of the range searched: no minimum was found.
    AtSearchBound {
        /// The parameter.
        parameter: &'static str,
        /// Its fitted value.
        value: f64,
        /// The bound it sits at.
        bound: f64,
    },
    /// Refitted with the other kept effects, it no longer cuts the held-out RMSE by
    /// the significance threshold.
    NoLongerSignificant {
        /// The cut it still gives, % of the held-out RMSE without it.
        cut_pct: f64,
        /// The threshold, %.
        min_pct: f64,
    },
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unphysical {
                parameter,
                value,
                allowed,
            } => write!(
                f,
                "its {parameter} of {value:.4} is outside what a real stage can do (allowed: {allowed})"
            ),
            Self::AtSearchBound {
                parameter,
                value,
                bound,
            } => write!(
                f,
                "its {parameter} of {value:.4} sits at the edge of the range searched ({bound:.4}): the fit found no minimum"
            ),
            Self::NoLongerSignificant { cut_pct, min_pct } => write!(
                f,
                "refitted together with the other effects it cuts the held-out RMSE by {cut_pct:.1} % only (needed: {min_pct:.0} %), so it was dropped"
            ),
        }
    }
}

/// Relative closeness to a search bound that counts as "at" it.
const AT_BOUND: f64 = 0.01;

/// The first failed check, if any.
pub(crate) fn verdict(checks: &[Check]) -> Option<RejectReason> {
    for c in checks {
        if !(c.value >= c.physical.0 && c.value <= c.physical.1) {
            return Some(RejectReason::Unphysical {
                parameter: c.parameter,
                value: c.value,
                allowed: c.allowed,
            });
        }
        if let Some((lo, hi)) = c.searched {
            let near =
                |b: f64| (c.value - b).abs() <= AT_BOUND * b.abs().max((hi - lo).abs() * 1e-3);
            for b in [lo, hi] {
                if near(b) {
                    return Some(RejectReason::AtSearchBound {
                        parameter: c.parameter,
                        value: c.value,
                        bound: b,
                    });
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_outside_its_range_or_at_the_search_edge_is_rejected() {
        let ok = Check::searched(
            "tau_s",
            2.0,
            (0.005, 1000.0),
            "5 ms to 1000 s",
            (0.1, 100.0),
        );
        assert_eq!(verdict(std::slice::from_ref(&ok)), None);
        let edge = Check {
            value: 100.0,
            ..ok.clone()
        };
        assert!(
            matches!(verdict(&[edge]), Some(RejectReason::AtSearchBound { bound, .. }) if bound == 100.0)
        );
        let neg = Check::solved("fraction", -0.98, (0.0, 0.5), "0 to 50 %");
        assert!(matches!(
            verdict(&[ok, neg]),
            Some(RejectReason::Unphysical {
                parameter: "fraction",
                ..
            })
        ));
        let nan = Check::solved("factor", f64::NAN, (0.5, 2.0), "0.5 to 2");
        assert!(verdict(&[nan]).is_some());
    }
}
