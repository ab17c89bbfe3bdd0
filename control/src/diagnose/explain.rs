//! The plain words of a finding: what the effect does, its size in the physical
//! terms it names (a fraction of what, in which unit), the uncertainty of the
//! numbers, and how much it cuts the held-out RMSE.

use crate::model::ExtensionSpec;

/// A parameter's value in `params`, NaN when absent.
fn get(params: &[(&str, f64)], name: &str) -> f64 {
    params
        .iter()
        .find(|(n, _)| *n == name)
        .map_or(f64::NAN, |p| p.1)
}

/// ` ± s` for the parameter, when its spread is known.
fn pm(spread: &[(&str, f64)], name: &str, scale: f64, digits: usize) -> String {
    match spread.iter().find(|(n, _)| *n == name) {
        Some((_, s)) if s.is_finite() => format!(" ± {:.*}", digits, s * scale),
        _ => String::new(),
    }
}

/// What the effect of `ext` is, with its numbers.
fn what(ext: &ExtensionSpec, p: &[(&str, f64)], s: &[(&str, f64)], unit: &str) -> String {
    match *ext {
        ExtensionSpec::InputDelay { samples } => format!(
            "the stage responds {samples} sample(s){} later than the model ({:.3} ms more delay)",
            pm(s, "samples", 1.0, 1),
            get(p, "seconds") * 1e3
        ),
        ExtensionSpec::GainError { factor } => format!(
            "the output is {:.2} %{} {} than the model's (a static gain of {factor:.4}: load, sensor or stroke calibration)",
            (factor - 1.0).abs() * 100.0,
            pm(s, "factor", 100.0, 2),
            if factor > 1.0 { "larger" } else { "smaller" }
        ),
        ExtensionSpec::SensorDrift {
            um_per_s,
            initial_um,
        } => format!(
            "the sensor's offset drifts by {um_per_s:.4}{} {unit}/s, {:.4} {unit} over the recording (from {initial_um:.4} {unit} at the start), whether the stage moves or not",
            pm(s, "um_per_s", 1.0, 4),
            get(p, "over_recording")
        ),
        ExtensionSpec::Creep { tau_s, gain } => format!(
            "after each change of level the output keeps creeping the same way, with a time constant of {tau_s:.2}{} s, by {:.2} %{} of the displacement the dynamics give (gain {gain:.4} {unit} per unit of the hysteresis output)",
            pm(s, "tau_s", 1.0, 2),
            get(p, "fraction") * 100.0,
            pm(s, "fraction", 100.0, 2)
        ),
        ExtensionSpec::UnmodeledResonance {
            freq_hz,
            zeta,
            gain,
        } => format!(
            "a lightly damped mode the model lacks, at {freq_hz:.1}{} Hz (damping {zeta:.4}{}), with {:.2} % of the dynamics' DC gain (gain {gain:.4})",
            pm(s, "freq_hz", 1.0, 1),
            pm(s, "zeta", 1.0, 4),
            get(p, "relative_gain") * 100.0
        ),
        ExtensionSpec::RateDependentHysteresis { rate_s } => format!(
            "the hysteresis loop widens as the input moves faster: each play threshold grows by {rate_s:.3e}{} s × the input's rate (the loop is rate dependent)",
            pm(s, "rate_s", 1.0, 1)
        ),
        ExtensionSpec::AsymmetricHysteresis {
            centre_v,
            quadratic,
            cubic,
        } => format!(
            "the loop is asymmetric in a way the symmetric P-I cannot follow: a term {quadratic:.3e}·(v − {centre_v:.3})² + {cubic:.3e}·(v − {centre_v:.3})³ adds to its output, a swing of {:.1} % of the output's range",
            get(p, "share_of_range") * 100.0
        ),
        ExtensionSpec::InputSaturation { min, max } => format!(
            "the amplifier clips the command to {min:.3}..{max:.3} (inside the model's nominal input range)"
        ),
        ExtensionSpec::SlewRateLimit { v_per_s } => format!(
            "the amplifier cannot follow the command faster than {v_per_s:.4e}{} per second (slew-rate limit)",
            pm(s, "v_per_s", 1.0, 1)
        ),
        _ => String::new(),
    }
}

/// The explanation of a finding that cuts the held-out RMSE from `before` to `after`.
pub(crate) fn explain(
    ext: &ExtensionSpec,
    params: &[(&str, f64)],
    spread: &[(&str, f64)],
    before: f64,
    after: f64,
    unit: &str,
) -> String {
    let cut = 100.0 * (1.0 - after / before);
    format!(
        "{}; adding it cuts the held-out RMSE from {before:.4} to {after:.4} {unit} ({cut:.0} %)",
        what(ext, params, spread, unit)
    )
}
