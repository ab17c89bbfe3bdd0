//! Loop timing on this machine: the loop thread at 20 kHz with the unconstrained
//! controllers and at 5 kHz with the constrained MPC, each against the simulated
//! stage for `PIEZOLAB_BENCH_SECONDS` (default 60) seconds. Prints wake-up lateness
//! p50/p99/p99.9/max, compute time and missed deadlines, and what the OS permitted.
//!
//! `cargo bench -p realtime --bench loop_latency`

use control::controller::{
    Controller, DelayMode, IntegralCompensator, IntegralConfig, InverseMultiplicativeFf, Mpc,
    MpcConfig, MpcConstraints, MpcLoop, Pi, PiConfig, PiLoop, SmithPredictor, ZvShaper,
    ZvShaperDesign,
};
use control::hysteresis::PrandtlIshlinskii;
use control::papers::ming2018::{KI, NC, NP, Q0, R0};
use control::scenario::HammersteinPlant;
use realtime::{
    Engine, EngineConfig, LoopController, LoopOptions, LoopThread, RtRequest, SafetyLimits,
    SimBackend,
};

/// Any controller in the loop (no swap happens here).
struct Plain<C>(C);

impl<C: Controller> Controller for Plain<C> {
    fn preview(&self) -> usize {
        self.0.preview()
    }
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        self.0.step(r, y)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

impl<C: Controller + Send> LoopController for Plain<C> {
    fn adopt_state(&mut self, _old: &Self) {}
}

fn stage_000() -> HammersteinPlant {
    HammersteinPlant::new(
        Some(PrandtlIshlinskii::ming2018_table1()),
        control::plants::ming2018_repaired(),
    )
}

fn ff_mpc_i(ts_s: f64, constrained: bool) -> MpcLoop {
    let cfg = MpcConfig::new(NP, NC, Q0, R0).expect("gains");
    let constraints =
        constrained.then(|| MpcConstraints::new(0.0, 10.0, -0.1, 0.1).expect("bounds"));
    let mpc = Mpc::new(&control::plants::ming2018_repaired(), cfg, constraints).expect("mpc");
    let i = IntegralCompensator::new(IntegralConfig::new(KI, ts_s).expect("ki"));
    let ff = InverseMultiplicativeFf::new(PrandtlIshlinskii::ming2018_table1()).expect("ff");
    MpcLoop::new(mpc, Some(i), Some(ff.into())).expect("loop")
}

fn pi_is_sp(ts_s: f64) -> PiLoop {
    let pm = control::plants::yang2014_pm_discrete();
    let mode = control::plants::yang2014_pm()
        .modes()
        .expect("modes")
        .into_iter()
        .min_by(|a, b| a.zeta.total_cmp(&b.zeta))
        .expect("a mode");
    let design = ZvShaperDesign::from_mode(mode.freq_hz, mode.zeta).expect("zv");
    let shaper = ZvShaper::new(design, ts_s, DelayMode::Interpolate).expect("shaper");
    let pi = Pi::new(PiConfig::new(1.2, 3500.0, ts_s).expect("gains"));
    PiLoop::new(pi, None, Some(shaper), Some(SmithPredictor::new(pm))).expect("loop")
}

fn run<C: LoopController + 'static>(
    label: &str,
    stage: HammersteinPlant,
    controller: C,
    fs_hz: f64,
    u_max_v: f64,
    reference: f64,
    seconds: f64,
    rt: RtRequest,
) {
    let ts_s = 1.0 / fs_hz;
    let n = (seconds * fs_hz) as usize;
    let limits = SafetyLimits::new(0.0, u_max_v, u_max_v * 1000.0, 0.0).expect("limits");
    let r: Vec<f64> = (0..n)
        .map(|k| reference * (0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 * ts_s).cos()))
        .collect();
    let mut cfg = EngineConfig::new(ts_s, limits);
    cfg.sample_ring = 1 << 16;
    let (engine, mut links) =
        Engine::new(SimBackend::new(stage), controller, &r, cfg).expect("engine");
    let mut options = LoopOptions {
        rt,
        max_consecutive_overruns: u32::MAX,
        ..LoopOptions::default()
    };
    if let Some(spin_us) = std::env::var("PIEZOLAB_SPIN_US")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
    {
        options.spin_ns = spin_us * 1000;
    }
    let thread = LoopThread::spawn(engine, options).expect("loop thread");
    let os = thread.os.clone();
    // Drain the rings as a recorder would, so that none overflows.
    while !thread.is_finished() {
        while links.samples.pop().is_ok() {}
        while links.buckets.pop().is_ok() {}
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let out = thread.join();
    let l = links.telemetry.lateness.summary();
    let c = links.telemetry.compute.summary();
    let k = links.telemetry.counters();
    let us = |ns: u64| ns as f64 / 1000.0;
    println!(
        "| {label} | {:.0} kHz | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} / {:.1} | {} | {} |",
        fs_hz / 1000.0,
        l.count,
        us(l.p50_ns),
        us(l.p99_ns),
        us(l.p999_ns),
        us(l.max_ns),
        us(c.p50_ns),
        us(c.max_ns),
        k.missed_deadlines,
        k.qp_fallbacks,
    );
    eprintln!("  {label}: {} ({}); OS: {os}", out.reason, k.ticks);
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is read from the command line.
    let seconds: f64 = std::env::var("PIEZOLAB_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let rt = RtRequest {
        priority: Some(80),
        cpu: Some(1),
        lock_memory: true,
    };
    println!(
        "| loop | rate | ticks | lateness p50 µs | p99 µs | p99.9 µs | max µs | compute p50 / max µs | missed deadlines | QP fallbacks |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let pm_stage = || HammersteinPlant::new(None, control::plants::yang2014_pm_discrete());
    run(
        "001 PI+IS+SP (Kp 1.2, Ki 3500)",
        pm_stage(),
        Plain(pi_is_sp(1.0 / 20_000.0)),
        20_000.0,
        150.0,
        10.0,
        seconds,
        rt,
    );
    run(
        "000 FF+MPC+I, unconstrained",
        stage_000(),
        Plain(ff_mpc_i(1.0 / 5_000.0, false)),
        5_000.0,
        10.0,
        5.0,
        seconds,
        rt,
    );
    // 000's controller is designed at 5 kHz; ticking it at 20 kHz measures the timing
    // of its work at the faster rate (the tracking is not meaningful).
    run(
        "000 FF+MPC+I, the 5 kHz design ticked at 20 kHz (timing only)",
        stage_000(),
        Plain(ff_mpc_i(1.0 / 5_000.0, false)),
        20_000.0,
        10.0,
        5.0,
        seconds,
        rt,
    );
    run(
        "000 FF+MPC+I, constrained (active set)",
        stage_000(),
        Plain(ff_mpc_i(1.0 / 5_000.0, true)),
        5_000.0,
        10.0,
        5.0,
        seconds,
        rt,
    );
}
