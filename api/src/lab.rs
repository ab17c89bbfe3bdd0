//! The REST API's request and response bodies (`/api/...`): stages, models,
//! controller configurations, runs, recordings, share links and the error body.
//!
//! Model and controller documents travel as JSON values (`piezolab.model/1`,
//! `piezolab.controller/1`); the server validates them with `control` and stores
//! them as given.

use serde::{Deserialize, Serialize};
use serde_json::Value;

#[cfg(feature = "openapi")]
use utoipa::ToSchema;

// Names (`name` of stages, models, configurations, recordings) are 1-100 characters
// and not only white space: their schemas say so with `min_length`, `max_length` and a
// pattern that asks for one character outside Rust's `char::is_whitespace` (the set
// `str::trim` removes), spelled out so that every regex engine reads it alike.

/// The body of every error response.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ErrorBody {
    /// What went wrong, in words.
    pub error: String,
    /// The field at fault, e.g. `config.controller.np` (absent when none is).
    pub field: Option<String>,
    /// What the field allows, e.g. `1 <= np <= 64`.
    pub allowed: Option<String>,
}

/// One page of a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct Page<T> {
    /// The items of this page, oldest first.
    pub items: Vec<T>,
    /// Items in the whole list.
    pub total: i64,
    /// Items per page asked for.
    pub limit: i64,
    /// Items skipped before this page.
    pub offset: i64,
}

/// Creates or replaces a stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StageIn {
    /// Unique name, 1-100 characters.
    #[cfg_attr(
        feature = "openapi",
        schema(
            min_length = 1,
            max_length = 100,
            pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
        )
    )]
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
}

/// A stage (a setup: stage, amplifier, sensor; or a simulated one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct Stage {
    /// Id.
    pub id: i64,
    /// Unique name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// The stage's hard limits, set on the lab machine (`piezolab stage limits`); the
    /// API reads them and cannot change them. Absent: none set (then runs on a device
    /// are refused, and simulated runs clamp to the model's input range).
    #[serde(default)]
    pub limits: Option<HardLimits>,
}

/// A stage's hard limits: every run on it clamps to these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct HardLimits {
    /// Lowest output, V.
    pub u_min_v: f64,
    /// Highest output, V.
    pub u_max_v: f64,
    /// Fastest change of the output, V/s.
    pub slew_v_per_s: f64,
    /// The output a run leaves the stage at, V; absent: 0 V if inside the range, else
    /// the bound nearest to it.
    #[serde(default)]
    pub safe_output_v: Option<f64>,
    /// The sensor's lowest reading, output unit (a reading outside ends the run).
    #[serde(default)]
    pub y_min: Option<f64>,
    /// The sensor's highest reading, output unit.
    #[serde(default)]
    pub y_max: Option<f64>,
}

/// Stores a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ModelIn {
    /// Name, 1-100 characters.
    #[cfg_attr(
        feature = "openapi",
        schema(
            min_length = 1,
            max_length = 100,
            pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
        )
    )]
    pub name: String,
    /// The stage it models, if any.
    #[serde(default)]
    pub stage_id: Option<i64>,
    /// The `piezolab.model/1` document.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub model: Value,
    /// Where it came from, e.g. `{"procedure": "identify hysteresis", "recording_id": 3}`.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub provenance: Option<serde_json::Map<String, Value>>,
}

/// A stored model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ModelOut {
    /// Id.
    pub id: i64,
    /// Name.
    pub name: String,
    /// The stage it models, if any.
    pub stage_id: Option<i64>,
    /// Its loop rate, Hz.
    pub sample_rate_hz: f64,
    /// The `piezolab.model/1` document.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub model: Value,
    /// Where it came from.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub provenance: Value,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// Stores a controller configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ConfigIn {
    /// Name, 1-100 characters.
    #[cfg_attr(
        feature = "openapi",
        schema(
            min_length = 1,
            max_length = 100,
            pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
        )
    )]
    pub name: String,
    /// The `piezolab.controller/1` document.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub config: Value,
}

/// A controller document checked without storing it (`POST /api/configs/validate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ValidatedConfig {
    /// The controller's kind, e.g. `mpc`.
    pub kind: String,
    /// The canonical `piezolab.controller/1` document.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub config: Value,
}

/// A stored controller configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ConfigOut {
    /// Id.
    pub id: i64,
    /// Name.
    pub name: String,
    /// The controller's kind, e.g. `mpc`.
    pub kind: String,
    /// The `piezolab.controller/1` document.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub config: Value,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// Starts a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RunIn {
    /// The stage; one run at a time per stage.
    pub stage_id: i64,
    /// The controller's model (its rate is the loop's rate).
    pub model_id: i64,
    /// The controller configuration.
    pub config_id: i64,
    /// The reference, e.g. `sine:amp_um=25,freq_hz=1`.
    pub reference: String,
    /// How long to follow the reference, s (0 < d <= 3600).
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
    pub duration_s: f64,
    /// `sim` (default) or `udp://HOST:PORT`.
    #[serde(default)]
    pub backend: Option<String>,
    /// Physics of the simulated stage beyond the model (sim only), e.g. `creep:tau_s=2,gain=0.05`.
    #[serde(default)]
    pub extra_physics: Option<String>,
    /// A label for tables (default: the controller's kind).
    #[serde(default)]
    pub label: Option<String>,
}

/// The metrics of a finished run: the papers' (000 Table 2, 001 Tables 2-3) and the
/// loop's timing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct RunMetricsOut {
    /// RMSE, MAXE, J_m/J_e, step metrics, bandwidth (the comparison table's rows).
    #[serde(flatten)]
    pub paper: crate::table::RunMetrics,
    /// Loop lateness, 99.9th percentile, µs.
    pub lateness_p999_us: Option<f64>,
    /// Missed deadlines.
    pub missed_deadlines: Option<i64>,
}

/// A run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct RunOut {
    /// Id.
    pub id: i64,
    /// The stage.
    pub stage_id: i64,
    /// The model it started from (its snapshot is kept).
    pub model_id: Option<i64>,
    /// The configuration it started from (its snapshot is kept).
    pub config_id: Option<i64>,
    /// Label for tables.
    pub label: String,
    /// The reference.
    pub reference: String,
    /// Asked duration, s.
    pub duration_s: f64,
    /// The backend.
    pub backend: String,
    /// Extra physics of the simulated stage.
    pub extra_physics: Option<String>,
    /// The piezolab version that ran it.
    pub software_version: String,
    /// Loop rate, Hz.
    pub sample_rate_hz: f64,
    /// The model's output unit.
    pub output_unit: String,
    /// `running`, `completed`, `stopped`, `aborted`, `failed` or `interrupted`.
    pub status: String,
    /// Why it ended, in words.
    pub end_reason: Option<String>,
    /// Samples recorded so far.
    pub samples: i64,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// RFC 3339 UTC.
    pub started_at: Option<String>,
    /// RFC 3339 UTC.
    pub ended_at: Option<String>,
    /// Metrics, once it ended.
    pub metrics: Option<RunMetricsOut>,
    /// What the operator should know before trusting the run (in the answer to its
    /// start only), e.g. that this machine's check found it unable to hold the rate.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

/// A stored recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct RecordingOut {
    /// Id.
    pub id: i64,
    /// The stage it was recorded on, if given.
    pub stage_id: Option<i64>,
    /// Name.
    pub name: String,
    /// `csv` or `mat`.
    pub source_format: String,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Time of the first sample, s.
    pub t0_s: f64,
    /// Samples per column.
    pub n_samples: i64,
    /// Columns, in order.
    pub columns: Vec<ColumnOut>,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// A recording's column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ColumnOut {
    /// Name, e.g. `u`.
    pub name: String,
    /// Unit, e.g. `V`.
    pub unit: String,
}

/// Makes a share link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShareIn {
    /// One run.
    Run {
        /// The run.
        run_id: i64,
    },
    /// A comparison of runs.
    Comparison {
        /// The runs, 1-20.
        #[cfg_attr(feature = "openapi", schema(min_items = 1, max_items = 20))]
        run_ids: Vec<i64>,
    },
}

/// A share link, as listed (the token itself is shown only once, at creation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ShareOut {
    /// Id (revoke with `DELETE /api/shares/{id}`).
    pub id: i64,
    /// `run` or `comparison`.
    pub kind: String,
    /// The runs it shows.
    pub run_ids: Vec<i64>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// RFC 3339 UTC, if revoked.
    pub revoked_at: Option<String>,
    /// The token (only in the answer to its creation).
    pub token: Option<String>,
    /// The page's path, `/share/{token}` (only in the answer to its creation).
    pub url: Option<String>,
}

/// What `GET /api/status` says of the server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct ServerStatus {
    /// The piezolab version.
    pub version: String,
    /// Whether changes need `Authorization: Bearer <token>`.
    pub token_required: bool,
    /// Runs going on now.
    pub running: Vec<i64>,
}

/// How the linear dynamics are fitted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum DynamicsMethod {
    /// A rational model of the chosen order fitted to the H1 estimate, one per path
    /// (the input delay estimated).
    #[default]
    Frequency,
    /// An ARX model in the time domain: one denominator of the chosen order shared by
    /// every path (the modes of one structure), for high orders and many inputs.
    Arx,
}

impl std::str::FromStr for DynamicsMethod {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "frequency" => Ok(Self::Frequency),
            "arx" => Ok(Self::Arx),
            _ => Err(format!("`{s}` is not allowed (allowed: frequency, arx)")),
        }
    }
}

/// Starts a background job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum JobIn {
    /// P-I weights by least squares from a stored recording (000 §2.3.2); the model is stored.
    IdentifyHysteresis {
        /// The recording.
        recording_id: i64,
        /// Name of the stored model, 1-100 characters.
        #[cfg_attr(
            feature = "openapi",
            schema(
                min_length = 1,
                max_length = 100,
                pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
            )
        )]
        name: String,
        /// The input column (default `u`).
        #[serde(default)]
        input: Option<String>,
        /// The output column (default `y`).
        #[serde(default)]
        output: Option<String>,
        /// Play operators, 1-200 (default 10).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 200))]
        operators: Option<usize>,
        /// `auto`, `fit` or a number (default `auto`).
        #[serde(default)]
        output_offset: Option<String>,
        /// How the weights are found: `auto` (default: plain least squares unless its
        /// weights oscillate, then monotone), `plain`, `monotone` (q_i >= 0 beyond the
        /// first) or `regularised` (Tikhonov, lambda by generalized cross-validation).
        #[serde(default)]
        #[cfg_attr(
            feature = "openapi",
            schema(pattern = "^(auto|plain|monotone|regularised)$")
        )]
        weights: Option<String>,
        /// The same as `weights: monotone`.
        #[serde(default)]
        nonneg: bool,
        /// Fit from this time, s (default: the start).
        #[serde(default)]
        fit_from_s: Option<f64>,
        /// Fit up to this time, s (default: the end; the rest validates).
        #[serde(default)]
        fit_to_s: Option<f64>,
        /// Keep this stored model's dynamics and extensions.
        #[serde(default)]
        base_model_id: Option<i64>,
        /// The stage the model is for.
        #[serde(default)]
        stage_id: Option<i64>,
    },
    /// Linear dynamics from a stored sweep or noise recording (000 §2.3.1): H1
    /// estimate, then a discrete model of the chosen order; the model is stored.
    IdentifyDynamics {
        /// The recording.
        recording_id: i64,
        /// Name of the stored model, 1-100 characters.
        #[cfg_attr(
            feature = "openapi",
            schema(
                min_length = 1,
                max_length = 100,
                pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
            )
        )]
        name: String,
        /// The input column (default `u`).
        #[serde(default)]
        input: Option<String>,
        /// The output column (default `y`).
        #[serde(default)]
        output: Option<String>,
        /// Poles of the model, 1-20 (default 6).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 20))]
        order: Option<usize>,
        /// Poles minus zeros, 0 or 1 (default 1).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 0, maximum = 1))]
        relative_degree: Option<usize>,
        /// Input delay in samples (default: estimated up to 20).
        #[serde(default)]
        delay_samples: Option<usize>,
        /// Points with lower coherence are left out (default 0.9).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, exclusive_maximum = 1.0))]
        min_coherence: Option<f64>,
        /// Fit from this time, s.
        #[serde(default)]
        fit_from_s: Option<f64>,
        /// Fit up to this time, s.
        #[serde(default)]
        fit_to_s: Option<f64>,
        /// Keep this stored model's hysteresis and extensions.
        #[serde(default)]
        base_model_id: Option<i64>,
        /// The stage the model is for.
        #[serde(default)]
        stage_id: Option<i64>,
        /// Other actuators' command columns driven at the same time, channel 1 first
        /// (default none): each becomes a `cross_coupling_state_space` path, fitted
        /// with the dynamics.
        #[serde(default)]
        other_inputs: Vec<String>,
        /// How the dynamics are fitted (default `frequency`).
        #[serde(default)]
        method: DynamicsMethod,
    },
    /// The mismatch finder (`docs/diagnosis-format.md`): a stored model against a stored
    /// recording or a finished run's recording; the report is stored as a diagnosis.
    Diagnose {
        /// The model as given.
        model_id: i64,
        /// The recording (or give `run_id`).
        #[serde(default)]
        recording_id: Option<i64>,
        /// A finished run whose recording (`r`, `u`, `y`) to use instead.
        #[serde(default)]
        run_id: Option<i64>,
        /// The input column (default `u`).
        #[serde(default)]
        input: Option<String>,
        /// The output column (default `y`).
        #[serde(default)]
        output: Option<String>,
        /// Other actuators' command columns, channel 1 first (default none): the
        /// finder names the part of the output that follows one (`cross_coupling`).
        #[serde(default)]
        other_inputs: Vec<String>,
    },
    /// Gain tuning (`piezolab tune`): a stored controller's gains searched on the
    /// closed-loop simulation of a stored model (grid, then pattern search, on all
    /// cores) within margins on its linear chain. The pick is stored as a new
    /// configuration; the job's result holds its id and the report
    /// (`piezolab.tune-report/1`).
    Tune {
        /// The model the gains are tuned on (e.g. one accepted from a diagnosis).
        model_id: i64,
        /// The controller whose gains are searched; its parts and bounds are kept.
        config_id: i64,
        /// References in their text form, in the model's output unit (default:
        /// sines at 1, 10 and 20 Hz over the middle 60 % of the model's output).
        #[serde(default)]
        references: Vec<String>,
        /// Length of each reference's run, s (default: per reference).
        #[serde(default)]
        duration_s: Option<f64>,
        /// Settling left out of the metric, s.
        #[serde(default)]
        settle_s: Option<f64>,
        /// What is minimised (default `rmse`).
        #[serde(default)]
        metric: crate::tune::TuneMetric,
        /// Smallest gain margin, dB, 0-90 (default 6).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 90.0))]
        min_gm_db: Option<f64>,
        /// Smallest phase margin, degrees, 0-90 (default 45).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 90.0))]
        min_pm_deg: Option<f64>,
        /// The sensor's noise, output unit RMS, added to the simulated readings (default
        /// 0; "Accept and retune" passes the diagnosis's estimate).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
        sensor_noise_rms: Option<f64>,
        /// Keep the controller's own gains eligible below the margins: they are kept
        /// unless a candidate within the margins does better, and the loop's limiter
        /// takes the model's input range as rails too (a retune; default false).
        #[serde(default)]
        keep_own: bool,
        /// Name of the stored configuration, 1-100 characters (default: the
        /// controller's name + " (tuned)").
        #[serde(default)]
        #[cfg_attr(
            feature = "openapi",
            schema(
                min_length = 1,
                max_length = 100,
                pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
            )
        )]
        name: Option<String>,
    },
    /// Whether this machine can hold a loop rate (`piezolab check-machine`): a thread
    /// with the loops' priority, CPU and memory lock spins half of each second and
    /// counts the times its CPU was taken; the other half it sleeps to deadlines one
    /// period apart. No run may go on meanwhile, and none starts until it ends.
    CheckMachine {
        /// The loop rate to judge, Hz, 1 to 10^6 (default 20000).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = 1.0, maximum = 1000000.0))]
        rate_hz: Option<f64>,
        /// How long to probe, s (default 10, at most 60).
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 60.0))]
        seconds: Option<f64>,
    },
}

/// A stored diagnosis as listed: what it compared and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct DiagnosisSummary {
    /// Id.
    pub id: i64,
    /// The model as given (null once that model is deleted).
    pub model_id: Option<i64>,
    /// The recording (null for a run's, or once deleted).
    pub recording_id: Option<i64>,
    /// The run whose recording was used, if any.
    pub run_id: Option<i64>,
    /// Whether anything significant is missing from the model.
    pub mismatch: bool,
    /// The findings' effects, most important first.
    pub effects: Vec<String>,
    /// Held-out RMSE of the model as given, output unit.
    pub rmse_before_um: f64,
    /// Held-out RMSE with every finding added, output unit.
    pub rmse_after_um: f64,
    /// The output's unit.
    pub unit: String,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// A stored diagnosis: the report (`piezolab.diagnosis/1`) and the augmented model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct DiagnosisOut {
    /// Id.
    pub id: i64,
    /// The model as given (null once that model is deleted).
    pub model_id: Option<i64>,
    /// The recording (null for a run's, or once deleted).
    pub recording_id: Option<i64>,
    /// The run whose recording was used, if any.
    pub run_id: Option<i64>,
    /// The recording's input column.
    pub input: String,
    /// The recording's output column.
    pub output: String,
    /// The report (`piezolab.diagnosis/1`, [`crate::diagnosis::DiagnosisReport`]), as
    /// stored when it was made.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::diagnosis::DiagnosisReport))]
    pub report: Value,
    /// The model with the findings' extensions appended (`piezolab.model/1`).
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub augmented_model: Value,
    /// RFC 3339 UTC.
    pub created_at: String,
}

/// Saves a diagnosis's augmented model as a new model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct AcceptIn {
    /// Name of the new model, 1-100 characters.
    #[cfg_attr(
        feature = "openapi",
        schema(
            min_length = 1,
            max_length = 100,
            pattern = "[^\\t\\n\\x0B\\f\\r \\u0085\\u00A0\\u1680\\u2000-\\u200A\\u2028\\u2029\\u202F\\u205F\\u3000]"
        )
    )]
    pub name: String,
    /// The stage it models (default: the base model's stage).
    #[serde(default)]
    pub stage_id: Option<i64>,
}

/// A background job and how far it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct JobOut {
    /// Id.
    pub id: i64,
    /// E.g. `identify_hysteresis`.
    pub kind: String,
    /// `queued`, `running`, `done` or `failed`.
    pub status: String,
    /// 0 to 1.
    pub progress: f64,
    /// What was asked.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub request: Value,
    /// What it produced (e.g. the stored model's id and the fit's figures), once done.
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub result: Option<Value>,
    /// Why it failed.
    pub error: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// RFC 3339 UTC.
    pub finished_at: Option<String>,
}

/// Changes a running run's gains at the next sample boundary (bumpless: the integral,
/// the MPC's state and u(k−1) are kept). Give a stored configuration or a document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SwapIn {
    /// A stored configuration.
    #[serde(default)]
    pub config_id: Option<i64>,
    /// Or a `piezolab.controller/1` document.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub config: Option<Value>,
}

/// Something that happened during a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(ToSchema))]
pub struct RunEvent {
    /// RFC 3339 UTC.
    pub at: String,
    /// `swap`, `stop`, `estop` (its detail holds `latency_us`, request to first safe
    /// command) or `storage` (a recording chunk could not be stored; the run ended).
    pub kind: String,
    /// For a swap, the new configuration.
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub detail: Value,
}
