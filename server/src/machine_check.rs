//! The machine check shared by `piezolab check-machine` and the server's
//! `check_machine` job: the probe options from a rate and a duration, and the result
//! as one JSON document (`realtime::machine` does the measuring).

use realtime::RtRequest;
use realtime::machine::{GapReport, ProbeError, ProbeOptions, THRESHOLDS_NS, period_ns};
use serde_json::{Value, json};

/// A refused check request: the field, the message and the allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}`: {value} is not allowed (allowed: {allowed})")]
pub struct CheckError {
    /// The request's field (`rate_hz`, `seconds`, `width_s`, `window_s`).
    pub field: &'static str,
    /// The value given.
    pub value: f64,
    /// The allowed range.
    pub allowed: &'static str,
}

/// The probe of a loop at `rate_hz`: spinning `width_s` of every `window_s` for
/// `seconds`, sleeping to deadlines one period apart in between, with `rt`.
pub fn options(
    rate_hz: f64,
    seconds: f64,
    width_s: f64,
    window_s: f64,
    rt: RtRequest,
) -> Result<ProbeOptions, CheckError> {
    if !(rate_hz.is_finite() && (1.0..=1e6).contains(&rate_hz)) {
        return Err(CheckError {
            field: "rate_hz",
            value: rate_hz,
            allowed: "1 <= rate_hz <= 1000000",
        });
    }
    let opts = ProbeOptions {
        seconds,
        width_s,
        window_s,
        rt,
        wake_period_ns: Some(period_ns(rate_hz)),
    };
    match opts.validate() {
        Ok(()) => Ok(opts),
        Err(ProbeError::OutOfRange {
            field,
            value,
            allowed,
        }) => Err(CheckError {
            field,
            value,
            allowed,
        }),
        Err(ProbeError::Thread(_)) => unreachable!("validate only checks ranges"),
    }
}

/// The result as JSON: the verdict for `rate_hz`, the gaps over each threshold and
/// the period, and the probe's report.
pub fn report_json(report: &GapReport, rate_hz: f64) -> Value {
    let period = period_ns(rate_hz);
    let gaps: Vec<Value> = THRESHOLDS_NS
        .iter()
        .chain(std::iter::once(&period))
        .map(|&ns| {
            json!({
                "over_us": ns as f64 / 1000.0,
                "count": report.gaps_over(ns),
                "per_s": report.rate_over_per_s(ns),
                "total_ms": report.gap_time_over_ns(ns) as f64 / 1e6,
            })
        })
        .collect();
    json!({
        "rate_hz": rate_hz,
        "period_us": period as f64 / 1000.0,
        "holds_rate": report.holds_rate(rate_hz),
        "gaps_over_period": report.gaps_over(period),
        "verdict": report.verdict(rate_hz),
        "gaps": gaps,
        "probe": report,
    })
}

/// What a machine check found for one rate, kept on this machine so that a later run
/// on a device can be warned (`piezolab run` and the lab server read it).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verdict {
    /// The loop rate probed, Hz.
    pub rate_hz: f64,
    /// Whether the machine held it.
    pub holds_rate: bool,
    /// The verdict in words.
    pub verdict: String,
    /// When, s since the Unix epoch.
    pub at_unix_s: u64,
}

impl Verdict {
    /// The verdict of `report` for `rate_hz`, now.
    pub fn of(report: &GapReport, rate_hz: f64) -> Self {
        Self {
            rate_hz,
            holds_rate: report.holds_rate(rate_hz),
            verdict: report.verdict(rate_hz),
            at_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        }
    }
}

/// The file of this machine's verdicts: `$PIEZOLAB_STATE_DIR/machine-checks.json`,
/// else under `$XDG_STATE_HOME/piezolab/`, else `~/.local/state/piezolab/`.
pub fn verdict_file() -> Option<std::path::PathBuf> {
    let dir = std::env::var_os("PIEZOLAB_STATE_DIR")
        .map(std::path::PathBuf::from)
        .or_else(|| {
            std::env::var_os("XDG_STATE_HOME").map(|d| std::path::Path::new(&d).join("piezolab"))
        })
        .or_else(|| {
            std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".local/state/piezolab"))
        })?;
    Some(dir.join("machine-checks.json"))
}

/// The verdicts kept, newest last (none if the file is missing or unreadable).
pub fn verdicts() -> Vec<Verdict> {
    verdict_file()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default()
}

/// Keeps `v` (replacing an earlier verdict for the same rate). Best effort: a machine
/// whose state folder cannot be written keeps nothing.
pub fn remember(v: &Verdict) -> std::io::Result<()> {
    let Some(path) = verdict_file() else {
        return Ok(());
    };
    let mut all = verdicts();
    all.retain(|o| (o.rate_hz - v.rate_hz).abs() > 1e-9 * v.rate_hz);
    all.push(v.clone());
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(&all).unwrap_or_default())?;
    std::fs::rename(tmp, path)
}

/// A warning for a run on a device at `rate_hz` when a machine check found this
/// machine unable to hold that rate or a slower one, and no later check found it able
/// to hold this rate or a faster one.
pub fn warning_for(rate_hz: f64, kept: &[Verdict]) -> Option<String> {
    let failed = kept
        .iter()
        .filter(|v| !v.holds_rate && v.rate_hz <= rate_hz * (1.0 + 1e-9))
        .max_by_key(|v| v.at_unix_s)?;
    let passed_later = kept.iter().any(|v| {
        v.holds_rate && v.rate_hz >= rate_hz * (1.0 - 1e-9) && v.at_unix_s > failed.at_unix_s
    });
    (!passed_later).then(|| {
        format!(
            "this machine's check at {} Hz found: {} A run on a device at {rate_hz} Hz may miss deadlines (piezolab check-machine; docs/realtime-setup.md)",
            failed.rate_hz, failed.verdict
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_check_warns_runs_at_its_rate_and_above_until_a_later_pass() {
        let v = |rate_hz: f64, holds_rate: bool, at_unix_s: u64| Verdict {
            rate_hz,
            holds_rate,
            verdict: "gaps over the period.".to_owned(),
            at_unix_s,
        };
        let kept = [v(20_000.0, false, 10)];
        assert!(warning_for(20_000.0, &kept).is_some());
        assert!(warning_for(40_000.0, &kept).is_some(), "faster is harder");
        assert!(warning_for(5_000.0, &kept).is_none(), "slower may hold");
        let kept = [v(20_000.0, false, 10), v(20_000.0, true, 11)];
        assert!(
            warning_for(20_000.0, &kept).is_none(),
            "a later pass clears it"
        );
        let kept = [v(20_000.0, true, 9), v(5_000.0, false, 10)];
        assert!(warning_for(20_000.0, &kept).is_some());
    }

    #[test]
    fn refusals_name_the_field_and_the_range() {
        let rt = RtRequest::default();
        let e = options(0.0, 10.0, 0.5, 1.0, rt).unwrap_err();
        assert_eq!((e.field, e.allowed), ("rate_hz", "1 <= rate_hz <= 1000000"));
        let e = options(20_000.0, 7200.0, 0.5, 1.0, rt).unwrap_err();
        assert_eq!(e.field, "seconds");
        let e = options(20_000.0, 10.0, 2.0, 1.0, rt).unwrap_err();
        assert_eq!(e.field, "width_s");
        let o = options(20_000.0, 10.0, 0.5, 1.0, rt).unwrap();
        assert_eq!(o.wake_period_ns, Some(50_000));
    }
}
