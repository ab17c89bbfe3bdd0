//! The report of one closed-loop run (`piezolab.run-report/1`): how it ended, the
//! papers' metrics of the tracking, and the loop's timing telemetry.

use serde::{Deserialize, Serialize};

/// The `format` value of a run report.
pub const RUN_REPORT_FORMAT: &str = "piezolab.run-report/1";

/// One run, as `piezolab run --json` prints it and the server stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Always [`RUN_REPORT_FORMAT`].
    pub format: String,
    /// The backend, e.g. `sim` or `udp://127.0.0.1:9000`.
    pub backend: String,
    /// The controller, as its configuration names it.
    pub controller: String,
    /// The reference in its text form.
    pub reference: String,
    /// Loop rate, Hz.
    pub sample_rate_hz: f64,
    /// Samples recorded (including the ramp to the safe output at the end).
    pub samples: u64,
    /// Samples that followed the reference (the metrics use these).
    pub tracked_samples: u64,
    /// How the run ended, in words (`completed`, `aborted: DAQ timeout (...)`).
    pub end: String,
    /// Whether the run ended abnormally (anything but completed or stopped).
    pub aborted: bool,
    /// RMSE and MAXE of the tracking, if any sample was tracked.
    pub tracking: Option<Tracking>,
    /// 001 eqs 21-23 for a periodic reference with enough periods.
    pub delay_shifted: Option<DelayShifted>,
    /// Step metrics for a step reference.
    pub step: Option<Step>,
    /// −3 dB closed-loop bandwidth from r to y, Hz, for a sweep or noise reference.
    #[serde(default)]
    pub bandwidth_hz: Option<f64>,
    /// Timing and counters of the loop.
    pub telemetry: LoopTelemetry,
    /// What the OS granted the loop thread.
    pub os: OsGrants,
    /// The recording written, if any.
    pub recording: Option<String>,
    /// What of the model the controller's internal model holds (MPC and Smith
    /// predictor; `None` for a controller without one).
    #[serde(default)]
    pub internal_model: Option<InternalModel>,
    /// What of the stage's front the controller compensates besides the P-I (`None`
    /// for a controller that compensates none of it).
    #[serde(default)]
    pub front: Option<FrontCompensation>,
}

/// What of the stage's front (docs/model-format.md: amplifier, rate-dependent and
/// asymmetric hysteresis, output asymmetry) a controller compensates besides the P-I
/// (docs/controller-config.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrontCompensation {
    /// The feedforward widens its model's thresholds with the rate.
    pub rate: bool,
    /// The feedforward's model holds the asymmetry polynomial.
    pub asymmetry: bool,
    /// The feedforward's model holds the output asymmetry.
    pub output_asymmetry: bool,
    /// The largest `c` of the feedforward's eq 6, `u(k) = v(k)/c + u(k−1) − H[u](k−1)/c`,
    /// over the input range (1 as in 000; more where the augmented model's slope
    /// reaches 2, chosen at each sample from the slope there).
    pub command_gain: f64,
    /// The command is kept within the amplifier's rails `[min, max]`, input unit.
    pub rails: Option<[f64; 2]>,
    /// The command is kept within the amplifier's slew limit, input unit per second.
    pub slew_per_s: Option<f64>,
    /// Where the command is limited, the MPC's moves take what the stage got and its
    /// integral holds, or the PI's integral holds (anti-windup).
    pub anti_windup: bool,
}

impl std::fmt::Display for FrontCompensation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        for (on, what) in [
            (self.rate, "rate-dependent hysteresis"),
            (self.asymmetry, "asymmetric hysteresis"),
            (self.output_asymmetry, "output asymmetry"),
        ] {
            if on {
                parts.push(format!("inverts the {what}"));
            }
        }
        if self.command_gain != 1.0 {
            parts.push(format!("eq 6 with c = {:.3}", self.command_gain));
        }
        if let Some([lo, hi]) = self.rails {
            parts.push(format!("keeps the command within the rails {lo}..{hi}"));
        }
        if let Some(s) = self.slew_per_s {
            parts.push(format!("within the slew limit {s}/s"));
        }
        if self.anti_windup {
            parts.push("holds the integral and the MPC's moves where it is limited".to_owned());
        }
        write!(f, "{}", parts.join("; "))
    }
}

/// The model's linear chain as a controller's internal model holds it: the dynamics
/// and the linear extensions folded in (docs/controller-config.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InternalModel {
    /// States in all.
    pub order: usize,
    /// States of the model's `dynamics`.
    pub dynamics_order: usize,
    /// Input delay, samples (as many delay states).
    pub delay_samples: usize,
    /// Structural modes in series (two states each).
    pub structural_modes: usize,
    /// Extra modes (`unmodeled_resonance`, two states each).
    pub extra_modes: usize,
    /// Creep and log-creep lags (one state each).
    pub creep_lags: usize,
    /// The gain error folded in (1 without).
    pub gain: f64,
    /// Creep lags inverted in the command path instead (the MPC's creep compensator).
    #[serde(default)]
    pub creep_inverted: usize,
}

impl std::fmt::Display for InternalModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "order {}: the dynamics ({})",
            self.order, self.dynamics_order
        )?;
        if self.delay_samples > 0 {
            write!(f, ", a {}-sample input delay", self.delay_samples)?;
        }
        for (n, what) in [
            (self.structural_modes, "structural mode(s)"),
            (self.extra_modes, "extra mode(s)"),
            (self.creep_lags, "creep lag(s)"),
        ] {
            if n > 0 {
                write!(f, ", {n} {what}")?;
            }
        }
        if self.gain != 1.0 {
            write!(f, ", gain error x{}", self.gain)?;
        }
        if self.creep_inverted > 0 {
            write!(
                f,
                "; {} creep lag(s) inverted in the command path",
                self.creep_inverted
            )?;
        }
        Ok(())
    }
}

/// 000 eqs 30-31 over the tracked samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    /// RMSE of r − y, output unit.
    pub rmse: f64,
    /// MAXE of r − y, output unit.
    pub maxe: f64,
    /// Peak-to-peak of the reference, output unit (the % base).
    pub reference_range: f64,
    /// RMSE as % of the reference range.
    pub rmse_pct: f64,
    /// MAXE as % of the reference range.
    pub maxe_pct: f64,
}

/// 001's delay-shifted errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DelayShifted {
    /// The shift k* in samples.
    pub k_star: usize,
    /// Eq. (21): J_m, output unit.
    pub j_m: f64,
    /// Eq. (22): J_e, output unit.
    pub j_e: f64,
}

/// 001's step metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// t_r, s.
    pub rise_time_s: Option<f64>,
    /// t_s (±2 %), s.
    pub settling_time_s: Option<f64>,
    /// M_p, %.
    pub overshoot_pct: f64,
    /// N_v.
    pub n_v: f64,
}

/// Quantiles of a duration, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Maximum.
    pub max_us: f64,
}

/// The loop's timing and counters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopTelemetry {
    /// Wake-up lateness after each deadline.
    pub lateness: Quantiles,
    /// Work per tick.
    pub compute: Quantiles,
    /// Ticks whose work ended after the next deadline.
    pub missed_deadlines: u64,
    /// Commands cut to the range.
    pub clamped: u64,
    /// Commands cut to the slew limit.
    pub slew_limited: u64,
    /// Ticks without a reading.
    pub missing_readings: u64,
    /// Constrained-MPC fallbacks to the clamped unconstrained law.
    pub qp_fallbacks: u64,
    /// Samples the recorder ring had no room for.
    pub samples_dropped: u64,
    /// Replies that never arrived (device links).
    pub link_lost: u64,
    /// Replies for an older sequence number (device links).
    pub link_stale: u64,
    /// Datagrams that did not decode (device links).
    pub link_malformed: u64,
    /// How long before each deadline the loop spun instead of sleeping at the end,
    /// µs: the clock adapts it to how late the machine's sleeps end.
    #[serde(default)]
    pub spin_us: f64,
}

/// What the OS granted the loop thread, in words.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OsGrants {
    /// Real-time priority.
    pub priority: String,
    /// CPU affinity.
    pub affinity: String,
    /// Memory locking.
    pub memory_lock: String,
    /// Timer slack of the loop thread's sleeps.
    pub timer_slack: String,
}
