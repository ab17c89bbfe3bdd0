//! `piezolab run`: a headless closed-loop run on the simulator or a device, recorded
//! to a `t,r,u,y` file as it goes, with the papers' metrics and the loop telemetry
//! printed at the end.

use std::fs::File;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use api::run::{OsGrants, RUN_REPORT_FORMAT, RunReport};
use clap::Args;
use control::controller_config::{ConfiguredController, ControllerConfig};
use control::reference::Reference;
use realtime::rings::flags;
use realtime::select::AnyBackend;
use realtime::{Backend as _, Engine, LoopOptions, LoopThread, Sample};
use server::recording::csv::RowWriter;
use server::run_metrics::{bandwidth, delay_shifted, step, telemetry, tracking};
use server::run_setup::{self, BackendKind, RunPlan};

use crate::cli_common::read_model;
use crate::emulate_cmd::read_extra_physics;

/// Arguments of `piezolab run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Where the stage is: `sim` (the model, plus `--extra-physics`), `udp://HOST:PORT`
    /// (a device speaking docs/daq-udp.md), `replay:FILE.csv` (readings from a
    /// recording with columns t,u,y), or `comedi:/dev/comediN`.
    #[arg(long, default_value = "sim")]
    backend: String,
    /// The model file (`piezolab.model/1`): the controller's model, the input range and
    /// the sample rate.
    #[arg(long)]
    model: PathBuf,
    /// The controller file (`piezolab.controller/1`, docs/controller-config.md).
    #[arg(long)]
    controller: PathBuf,
    /// The reference, e.g. `sine:amp_um=25,freq_hz=1` (values in the model's output unit).
    #[arg(long)]
    reference: String,
    /// How long to follow the reference, s.
    #[arg(long)]
    duration_s: f64,
    /// Record `t,r,u,y` (s, output unit, V, output unit) to this CSV file as the run goes.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Physics the simulated stage has beyond the model (sim only), e.g.
    /// `creep:tau_s=2,gain=0.05;sensor_noise:rms=0.01,seed=1`, or a JSON file.
    #[arg(long)]
    extra_physics: Option<String>,
    /// The model the simulated stage plays (sim only; default: `--model`): a
    /// controller built on one model (e.g. `diagnose`'s augmented model) against
    /// another stage (the nominal one, plus `--extra-physics`).
    #[arg(long)]
    stage_model: Option<PathBuf>,
    /// Slew limit of the output, V/s (default: the input range per millisecond; never
    /// above the stage's hard limit).
    #[arg(long)]
    slew_v_per_s: Option<f64>,
    /// The lab server's data directory, to read the hard limits of `--stage` from.
    #[arg(long)]
    data: Option<PathBuf>,
    /// The stage whose hard limits (`piezolab stage limits`) clamp this run.
    #[arg(long)]
    stage: Option<i64>,
    /// The output a finished or aborted run leaves the stage at, V (default: 0 V if
    /// inside the input range, else its minimum).
    #[arg(long)]
    safe_output_v: Option<f64>,
    /// Consecutive ticks without a reading that abort the run.
    #[arg(long, default_value_t = 20)]
    watchdog_ticks: u32,
    /// Consecutive missed deadlines that abort the run.
    #[arg(long, default_value_t = 10)]
    max_overruns: u32,
    /// How long a tick waits for a device reply, µs (udp only; default: a third of the period).
    #[arg(long)]
    reply_wait_us: Option<u64>,
    /// Sample periods without a command after which the device goes to the safe output
    /// by itself (udp only; default 20; docs/daq-udp.md).
    #[arg(long)]
    device_watchdog_periods: Option<u32>,
    #[command(flatten)]
    rt: crate::cli_common::RtArgs,
    /// Print the report as JSON (`piezolab.run-report/1`) instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `run`; the process fails (after writing the recording) when the run aborted.
pub fn run(a: &RunArgs) -> Result<()> {
    let model = read_model(&a.model)?;
    let text = std::fs::read_to_string(&a.controller)
        .with_context(|| format!("reading the controller file {}", a.controller.display()))?;
    let config = ControllerConfig::from_json(&text)
        .with_context(|| format!("in the controller file {}", a.controller.display()))?;
    let controller = config
        .build(&model)
        .with_context(|| format!("building the controller of {}", a.controller.display()))?;
    let label = controller.kind().to_owned();
    let internal_model = server::run_setup::internal_model(&model, &controller);
    let front = server::run_setup::front_compensation(&model, &controller);

    let fs_hz = model.sample_rate_hz();
    let ts_s = 1.0 / fs_hz;
    if !(a.duration_s.is_finite() && a.duration_s > 0.0 && a.duration_s <= 86_400.0) {
        bail!(
            "option `--duration-s`: {} is not allowed (allowed: > 0 and <= 86400)",
            a.duration_s
        );
    }
    let n = run_setup::samples_of(&model, a.duration_s)?;
    let reference: Reference = a
        .reference
        .parse()
        .map_err(|e| anyhow::anyhow!("option `--reference`: {e}"))?;
    let r = reference
        .try_samples(ts_s, n)
        .map_err(|e| anyhow::anyhow!("option `--reference`: {e}"))?;

    let setup = plan(a, &model, &controller)?;
    let cfg = setup.engine;
    let spec = setup.spec;
    let backend = AnyBackend::open(spec).context("opening the backend")?;
    let backend_name = backend.describe();
    let (engine, mut links) =
        Engine::new(backend, controller, &r, cfg).context("setting up the loop")?;

    let writer = match &a.out {
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("creating the recording {}", path.display()))?;
            Some(RowWriter::new(file, &["t", "r", "u", "y"])?)
        }
        None => None,
    };
    let options = LoopOptions {
        max_consecutive_overruns: a.max_overruns,
        rt: a.rt.request(),
        ..LoopOptions::default()
    };
    let thread = LoopThread::spawn(engine, options).context("starting the loop")?;
    let os = thread.os.clone();
    let (outcome, samples) = record(thread, &mut links, writer, n, fs_hz)?;
    let link = outcome.engine.backend().link_counters();

    let tracked: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.flags & flags::ENDING == 0)
        .collect();
    let report = RunReport {
        format: RUN_REPORT_FORMAT.to_owned(),
        backend: backend_name,
        controller: label,
        reference: reference.to_string(),
        sample_rate_hz: fs_hz,
        samples: samples.len() as u64,
        tracked_samples: tracked.len() as u64,
        end: outcome.reason.to_string(),
        aborted: !outcome.reason.is_normal(),
        tracking: tracking(&tracked),
        delay_shifted: delay_shifted(&reference, &tracked, ts_s),
        step: step(&reference, &tracked, ts_s),
        bandwidth_hz: bandwidth(&reference, &tracked, ts_s),
        telemetry: telemetry(&links.telemetry, link),
        os: OsGrants {
            priority: os.priority,
            affinity: os.affinity,
            memory_lock: os.memory_lock,
            timer_slack: os.timer_slack,
        },
        recording: a.out.as_ref().map(|p| p.display().to_string()),
        internal_model,
        front,
    };
    if a.json {
        say!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report, model.file().output.unit.as_str());
    }
    if report.aborted {
        if matches!(outcome.reason, realtime::EndReason::Overruns { .. }) {
            bail!(
                "the run {}: the loop thread was not scheduled in time (ask for --rt-priority 80 --cpu 1, or allow more with --max-overruns; `piezolab check-machine --rate-hz {:.0}` says whether this machine can hold the rate, docs/realtime-setup.md what helps)",
                report.end,
                fs_hz
            );
        }
        bail!("the run {}", report.end);
    }
    Ok(())
}

/// The run `a` asks for, set up by [`run_setup::plan`] with every backend offered;
/// warns when this machine's check failed at the rate, or a device run has no hard
/// limits.
fn plan(
    a: &RunArgs,
    model: &control::model::Model,
    controller: &ConfiguredController,
) -> Result<run_setup::RunSetup> {
    let stage = stage_limits(a)?;
    let stage_model = a.stage_model.as_deref().map(read_model).transpose()?;
    let setup = run_setup::plan(RunPlan {
        stage_model: stage_model.as_ref(),
        backend: &a.backend,
        offered: &[
            BackendKind::Sim,
            BackendKind::Udp,
            BackendKind::Replay,
            BackendKind::Comedi,
        ],
        model,
        controller,
        extra_physics: a
            .extra_physics
            .as_deref()
            .map(read_extra_physics)
            .transpose()?,
        stage,
        // On the lab machine itself the model's range stands in for missing limits.
        device_needs_limits: false,
        slew_v_per_s: a.slew_v_per_s,
        safe_output_v: a.safe_output_v,
        reply_wait_us: a.reply_wait_us,
        watchdog_ticks: a.watchdog_ticks,
        device_watchdog_periods: a.device_watchdog_periods,
    })
    .with_context(|| format!("option `--backend {}`", a.backend))?;
    let device = BackendKind::of(&a.backend).is_some_and(BackendKind::is_device);
    if device
        && let Some(w) = server::machine_check::warning_for(
            model.sample_rate_hz(),
            &server::machine_check::verdicts(),
        )
    {
        eprintln!("piezolab run: warning: {w}");
    }
    if stage.is_none() && device {
        eprintln!(
            "piezolab run: warning: no hard limits given (--data DIR --stage ID); the output is clamped to the model's input range only"
        );
    }
    Ok(setup)
}

/// The recorder: drains the loop's rings every few milliseconds into `writer` (flushed
/// about twice a second, so a crash loses at most the last half second) until the
/// loop ends. Ctrl-C or SIGTERM asks the loop to stop: the output ramps to the safe
/// value and the samples are kept, instead of the process dying with the stage driven.
fn record(
    thread: LoopThread<AnyBackend, ConfiguredController>,
    links: &mut realtime::EngineLinks<ConfiguredController>,
    mut writer: Option<RowWriter<File>>,
    n: usize,
    fs_hz: f64,
) -> Result<(
    realtime::RunOutcome<AnyBackend, ConfiguredController>,
    Vec<Sample>,
)> {
    let ts_s = 1.0 / fs_hz;
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let flag = std::sync::Arc::clone(&interrupted);
        // A second handler cannot be installed (e.g. in tests that call `run` twice);
        // the loop then simply runs without one.
        let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed));
    }
    let mut samples: Vec<Sample> = Vec::with_capacity(n + 1024);
    let mut since_flush = 0usize;
    let flush_every = (fs_hz / 2.0) as usize + 1;
    let mut drain = |links: &mut realtime::EngineLinks<ConfiguredController>,
                     writer: &mut Option<RowWriter<File>>|
     -> Result<()> {
        while let Ok(s) = links.samples.pop() {
            if let Some(w) = writer.as_mut() {
                w.write_row(&[s.k as f64 * ts_s, s.r, s.u_v, s.y])?;
            }
            samples.push(s);
            since_flush += 1;
        }
        while links.buckets.pop().is_ok() {}
        while links.retired.pop().is_ok() {}
        if since_flush >= flush_every {
            if let Some(w) = writer.as_mut() {
                w.flush()?;
            }
            since_flush = 0;
        }
        Ok(())
    };
    let mut stop_sent = false;
    while !thread.is_finished() {
        if !stop_sent && interrupted.load(std::sync::atomic::Ordering::Relaxed) {
            stop_sent = links.commands.push(realtime::Command::Stop).is_ok();
        }
        drain(links, &mut writer)?;
        std::thread::sleep(Duration::from_millis(5));
    }
    let outcome = thread.join();
    drain(links, &mut writer)?;
    if let Some(w) = writer.as_mut() {
        w.flush()?;
    }
    Ok((outcome, samples))
}

/// The hard limits of `--stage` in the lab database of `--data`, if both are given.
fn stage_limits(a: &RunArgs) -> Result<Option<realtime::StageLimits>> {
    let (Some(data), Some(stage)) = (&a.data, a.stage) else {
        if a.stage.is_some() {
            bail!("option `--stage` needs `--data DIR`, the lab server's data directory");
        }
        return Ok(None);
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(async {
        let pool = server::serve::db::open(data)
            .await
            .with_context(|| format!("opening the lab database in {}", data.display()))?;
        let limits = server::serve::limits::load(&pool, stage).await?;
        pool.close().await;
        match limits {
            Some(l) => Ok(Some(l)),
            None => bail!(
                "stage {stage} has no hard limits (set them: piezolab stage limits --data {} --stage {stage} --u-min V --u-max V --slew-v-per-s X)",
                data.display()
            ),
        }
    })
}

fn print_text(r: &RunReport, unit: &str) {
    say!(
        "run: {} on {}, {} at {} Hz: {}",
        r.controller,
        r.backend,
        r.reference,
        r.sample_rate_hz,
        r.end
    );
    if let Some(m) = &r.internal_model {
        say!("  controller's internal model: {m}");
    }
    if let Some(c) = &r.front {
        say!("  controller's front: {c}");
    }
    say!(
        "  samples: {} tracked, {} recorded{}",
        r.tracked_samples,
        r.samples,
        r.recording
            .as_ref()
            .map(|p| format!(" (written to {p})"))
            .unwrap_or_default()
    );
    if let Some(t) = &r.tracking {
        say!(
            "  RMSE {:.6} {unit} ({:.4} % of the reference range), MAXE {:.6} {unit} ({:.4} %)",
            t.rmse,
            t.rmse_pct,
            t.maxe,
            t.maxe_pct
        );
    }
    if let Some(d) = &r.delay_shifted {
        say!(
            "  delay-shifted (001 eqs 21-23): k* = {}, J_m {:.6} {unit}, J_e {:.6} {unit}",
            d.k_star,
            d.j_m,
            d.j_e
        );
    }
    if let Some(s) = &r.step {
        let t =
            |v: Option<f64>| v.map_or("not reached".to_owned(), |v| format!("{:.3} ms", v * 1e3));
        say!(
            "  step: rise {}, settling {}, overshoot {:.2} %, N_v {}",
            t(s.rise_time_s),
            t(s.settling_time_s),
            s.overshoot_pct,
            s.n_v
        );
    }
    if let Some(b) = r.bandwidth_hz {
        say!("  -3 dB closed-loop bandwidth (H1 from r to y): {b:.1} Hz");
    }
    let l = &r.telemetry.lateness;
    let c = &r.telemetry.compute;
    say!(
        "  lateness p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs; compute p50 {:.2} µs, max {:.1} µs; spin {:.1} µs before each deadline",
        l.p50_us,
        l.p99_us,
        l.p999_us,
        l.max_us,
        c.p50_us,
        c.max_us,
        r.telemetry.spin_us
    );
    let t = &r.telemetry;
    say!(
        "  missed deadlines {}, clamped {}, slew-limited {}, missing readings {}, QP fallbacks {}, dropped samples {}",
        t.missed_deadlines,
        t.clamped,
        t.slew_limited,
        t.missing_readings,
        t.qp_fallbacks,
        t.samples_dropped
    );
    if t.link_lost + t.link_stale + t.link_malformed > 0 {
        say!(
            "  link: {} lost, {} stale, {} malformed replies",
            t.link_lost,
            t.link_stale,
            t.link_malformed
        );
    }
    say!(
        "  OS: priority {}; affinity {}; memory lock {}; timer slack {}",
        r.os.priority,
        r.os.affinity,
        r.os.memory_lock,
        r.os.timer_slack
    );
}
