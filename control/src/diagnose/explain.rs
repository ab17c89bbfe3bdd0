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

/// ` ± s` for the parameter, when its spread is known: at least `digits` decimals,
/// more when needed for two significant digits.
fn pm(spread: &[(&str, f64)], name: &str, scale: f64, digits: usize) -> String {
    match spread.iter().find(|(n, _)| *n == name) {
        Some((_, s)) if s.is_finite() => {
            let v = s * scale;
            let sig = if v > 0.0 {
                (1.0 - v.log10().floor()).max(0.0) as usize
            } else {
                0
            };
            format!(" ± {:.*}", digits.max(sig).min(9), v)
        }
        _ => String::new(),
    }
}

/// What the effect of `ext` is, with its numbers.
fn what(ext: &ExtensionSpec, p: &[(&str, f64)], s: &[(&str, f64)], unit: &str) -> String {
    match ext {
        &ExtensionSpec::InputDelay { samples } => format!(
            "the stage responds {samples} sample(s){} later than the model ({:.3} ms more delay)",
            pm(s, "samples", 1.0, 1),
            get(p, "seconds") * 1e3
        ),
        &ExtensionSpec::GainError { factor } => format!(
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
        &ExtensionSpec::Creep { tau_s, gain } => format!(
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
        &ExtensionSpec::RateDependentHysteresis { rate_s } => format!(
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
        &ExtensionSpec::InputSaturation { min, max } => format!(
            "the amplifier clips the command to {min:.3}..{max:.3} (inside the model's nominal input range)"
        ),
        &ExtensionSpec::SlewRateLimit { v_per_s } => format!(
            "the amplifier cannot follow the command faster than {v_per_s:.4e}{} per second (slew-rate limit)",
            pm(s, "v_per_s", 1.0, 1)
        ),
        &ExtensionSpec::StructuralMode {
            freq_hz,
            zeta,
            zero_freq_hz,
            zero_zeta,
        } => format!(
            "a structural mode the model lacks, at {freq_hz:.1}{} Hz (damping {zeta:.4}{}), with its zero pair at {zero_freq_hz:.1}{} Hz (damping {zero_zeta:.4}): {} below the resonance",
            pm(s, "freq_hz", 1.0, 1),
            pm(s, "zeta", 1.0, 4),
            pm(s, "zero_freq_hz", 1.0, 1),
            if zero_freq_hz < freq_hz {
                "an anti-resonance"
            } else {
                "no anti-resonance"
            }
        ),
        ExtensionSpec::OutputAsymmetry { .. } => format!(
            "the loop's shape is asymmetric in its output (the envelope of a generalized P-I): a quadratic and cubic term on the hysteresis output, a swing of {:.1} %{} of the output's range",
            get(p, "share_of_range") * 100.0,
            pm(s, "share_of_range", 100.0, 1)
        ),
        ExtensionSpec::LogCreep {
            tau_min_s,
            tau_max_s,
            ..
        } => format!(
            "the output creeps close to logarithmically in time after each change of level, by {:.2} %{} of the displacement in all ({:.2} % per decade of time, lags from {tau_min_s:.3} s to {tau_max_s:.0} s)",
            get(p, "fraction") * 100.0,
            pm(s, "fraction", 100.0, 2),
            get(p, "fraction_per_decade") * 100.0
        ),
        &ExtensionSpec::InitialHysteresisState { rest_v } => format!(
            "the recording does not start from the model's rest state: the stage had rested at {rest_v:.3}{} (input unit) before it, and the hysteresis remembers that",
            pm(s, "rest_v", 1.0, 3)
        ),
        ExtensionSpec::SensorNonlinearity { .. } => format!(
            "the sensor reads the displacement through a static nonlinearity: a quadratic and cubic term on its reading, {:.2} %{} of the output's range",
            get(p, "share_of_range") * 100.0,
            pm(s, "share_of_range", 100.0, 2)
        ),
        &ExtensionSpec::CrossCoupling { channel, .. } => format!(
            "part of the output follows another actuator's command (other input {channel}): a linear path through the stage's own modes, DC gain {:.4}{} {unit} per input unit, {:.1} % of the output's RMS",
            get(p, "dc_gain"),
            pm(s, "dc_gain", 1.0, 4),
            get(p, "share_of_output") * 100.0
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
