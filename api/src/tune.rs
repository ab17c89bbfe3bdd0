//! The report of a gain search (`piezolab.tune-report/1`), as `piezolab tune --report`
//! writes it and the lab server's tune jobs store it: the controller's own gains, the
//! best candidates with their tracking and margins, and what was asked.

use serde::{Deserialize, Serialize};

#[cfg(feature = "openapi")]
use utoipa::ToSchema;

/// The `format` value of a tune report.
pub const TUNE_REPORT_FORMAT: &str = "piezolab.tune-report/1";

/// What the search minimised (the mean over the references).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TuneMetric {
    /// The papers' RMSE (000 eq 30).
    #[default]
    Rmse,
    /// The largest error (000 eq 31).
    Maxe,
}

impl std::str::FromStr for TuneMetric {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "rmse" => Ok(Self::Rmse),
            "maxe" => Ok(Self::Maxe),
            _ => Err(format!("`{s}` is not allowed (allowed: rmse, maxe)")),
        }
    }
}

/// The gains of one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TunedGains {
    /// 000's MPC [+ integral].
    Mpc {
        /// `N_p` (000 eq 21).
        np: usize,
        /// `N_c` (000 eq 21).
        nc: usize,
        /// `Q_0` (000 eq 22).
        q0: f64,
        /// `R_0` (000 eq 22).
        r0: f64,
        /// `K_i` (000 eq 28), 1/s, when the controller has the integral.
        ki: Option<f64>,
    },
    /// 001's PI.
    Pi {
        /// `K_p` (001 Table 1).
        kp: f64,
        /// `K_i` (001 Table 1), 1/s.
        ki: f64,
    },
}

/// One candidate and how it did on the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct TuneCandidate {
    /// Its gains.
    pub gains: TunedGains,
    /// The mean metric over the references, output unit (null when not simulated).
    pub cost: Option<f64>,
    /// RMSE per reference, output unit (empty when not simulated).
    pub rmse: Vec<f64>,
    /// MAXE per reference, output unit.
    pub maxe: Vec<f64>,
    /// Gain margin on the model's linear chain, dB (null: no phase crossover).
    pub gm_db: Option<f64>,
    /// Phase margin, degrees (null: no gain crossover).
    pub pm_deg: Option<f64>,
    /// Whether it met the margins and was simulated.
    pub eligible: bool,
    /// Why not, when it is not.
    pub reason: Option<String>,
}

/// A gain search's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct TuneReport {
    /// Always [`TUNE_REPORT_FORMAT`].
    pub format: String,
    /// The figure minimised.
    pub metric: TuneMetric,
    /// Smallest gain margin allowed, dB.
    pub min_gm_db: f64,
    /// Smallest phase margin allowed, degrees.
    pub min_pm_deg: f64,
    /// The references, in their text form.
    pub references: Vec<String>,
    /// The output's unit.
    pub unit: String,
    /// The controller's own gains on the model.
    pub base: TuneCandidate,
    /// The pick: the eligible candidate with the lowest cost (null if none was eligible).
    pub best: Option<TuneCandidate>,
    /// The best eligible candidates, lowest cost first.
    pub ranked: Vec<TuneCandidate>,
    /// Candidates evaluated.
    pub evaluated: usize,
}
