//! The runner's deadline rule with a simulated clock, and a short run on the real
//! monotonic clock and a real thread.

use realtime::{
    Clock, EndReason, Engine, EngineConfig, LoopOptions, LoopThread, SafetyLimits, SimBackend,
    run_on,
};

use crate::common::{Plain, drain, ff_mpc_i, stage_000};
use control::papers::ming2018::TS_S;

/// A clock on which every reading of the time costs `cost_ns`: a tick's work takes
/// one reading, so its compute time is `cost_ns`.
struct CostlyClock {
    now_ns: u64,
    cost_ns: u64,
}

impl Clock for CostlyClock {
    fn now_ns(&mut self) -> u64 {
        self.now_ns += self.cost_ns;
        self.now_ns
    }
    fn wait_until(&mut self, deadline_ns: u64) {
        self.now_ns = self.now_ns.max(deadline_ns);
    }
}

type Loop = Plain<control::controller::MpcLoop>;
type SimEngine = Engine<SimBackend<control::scenario::HammersteinPlant>, Loop>;

fn engine() -> (SimEngine, realtime::EngineLinks<Loop>) {
    let limits = SafetyLimits::new(0.0, 10.0, 1e4, 0.0).expect("limits");
    Engine::new(
        SimBackend::new(stage_000()),
        Plain(ff_mpc_i(false)),
        &vec![2.5; 1000],
        EngineConfig::new(TS_S, limits),
    )
    .expect("engine")
}

#[test]
fn consecutive_missed_deadlines_end_the_run() {
    let (mut e, links) = engine();
    // Each tick takes 1.5 periods: every deadline is missed.
    let mut clock = CostlyClock {
        now_ns: 0,
        cost_ns: 300_000,
    };
    let reason = run_on(&mut e, &mut clock, 10);
    assert_eq!(reason, EndReason::Overruns { consecutive: 10 });
    assert!(links.telemetry.counters().missed_deadlines >= 10);
}

#[test]
fn work_inside_the_period_misses_no_deadline() {
    let (mut e, links) = engine();
    let mut clock = CostlyClock {
        now_ns: 0,
        cost_ns: 20_000,
    };
    assert_eq!(run_on(&mut e, &mut clock, 10), EndReason::Completed);
    let c = links.telemetry.counters();
    assert_eq!(c.missed_deadlines, 0);
    // Lateness is the cost of reading the clock once after the wait: 20 µs each tick.
    let l = links.telemetry.lateness.summary();
    assert_eq!((l.p50_ns, l.max_ns), (20_000, 20_000));
    assert_eq!(c.ticks, l.count);
}

#[test]
fn a_loop_thread_runs_to_completion_on_the_monotonic_clock() {
    let (e, mut links) = engine();
    // Timing is measured by the benchmark; a loaded test machine may miss deadlines,
    // so the overrun rule is off here.
    let options = LoopOptions {
        max_consecutive_overruns: u32::MAX,
        ..LoopOptions::default()
    };
    let t = LoopThread::spawn(e, options).expect("spawn");
    assert!(t.os.priority.starts_with("not requested"), "{}", t.os);
    let out = t.join();
    assert_eq!(out.reason, EndReason::Completed);
    let s = drain(&mut links);
    assert!(s.len() >= 1000);
    assert_eq!(links.telemetry.lateness.count(), s.len() as u64);
}
