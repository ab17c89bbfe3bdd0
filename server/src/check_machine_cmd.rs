//! `piezolab check-machine`: whether this machine can hold a loop rate at all. A
//! thread with the loop's priority, CPU and memory lock spins reading the clock and
//! records every time the CPU was taken from it (`realtime::machine`); a gap longer
//! than a period is a missed deadline whatever the controller does. It prints the
//! gaps by length, the interrupts the CPU took and the hypervisor's steal time. In
//! the sleeping half of each second it sleeps to deadlines one period apart and
//! reports how late it woke. It fails when it saw a gap, or a wake-up, longer than
//! the period.

use anyhow::{Result, bail};
use clap::Args;
use realtime::machine::{GapReport, THRESHOLDS_NS, probe};
use server::machine_check::{options, report_json};

/// Arguments of `piezolab check-machine`.
#[derive(Debug, Args)]
pub struct CheckMachineArgs {
    /// The loop rate to judge the machine for, Hz (5000 and 20000 are the presets).
    #[arg(long, default_value_t = 20_000.0)]
    rate_hz: f64,
    /// How long to probe, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Spinning time in each window, s (the rest is sleep to deadlines one period
    /// apart, which keeps a SCHED_FIFO thread under the kernel's real-time throttling).
    #[arg(long, default_value_t = 0.5)]
    width_s: f64,
    /// Length of a window, s.
    #[arg(long, default_value_t = 1.0)]
    window_s: f64,
    #[command(flatten)]
    rt: crate::cli_common::RtArgs,
    /// Print the result as JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `check-machine`; fails when a gap or a wake-up longer than the period was seen.
pub fn run(a: &CheckMachineArgs) -> Result<()> {
    let opts =
        options(a.rate_hz, a.seconds, a.width_s, a.window_s, a.rt.request()).map_err(|e| {
            anyhow::anyhow!(
                "option `--{}`: {} is not allowed (allowed: {})",
                e.field.replace('_', "-"),
                e.value,
                e.allowed
            )
        })?;
    if !a.json {
        say!(
            "probing for {:.1} s ({:.2} s spinning in every {:.2} s) ...",
            a.seconds,
            a.width_s,
            a.window_s
        );
    }
    let report = probe(&opts)?;
    if let Err(e) =
        server::machine_check::remember(&server::machine_check::Verdict::of(&report, a.rate_hz))
    {
        eprintln!("piezolab check-machine: keeping the verdict: {e}");
    }
    if a.json {
        say!(
            "{}",
            serde_json::to_string_pretty(&report_json(&report, a.rate_hz))?
        );
    } else {
        print_text(&report);
    }
    if !report.holds_rate(a.rate_hz) {
        bail!("{}", report.verdict(a.rate_hz));
    }
    if !a.json {
        say!("{}", report.verdict(a.rate_hz));
    }
    Ok(())
}

fn print_text(r: &GapReport) {
    let cpu = r.cpu.map_or("unknown".to_owned(), |c| c.to_string());
    say!(
        "CPU {cpu}: {:.1} s spinning of {:.1} s, {} clock readings",
        r.spun_s,
        r.wall_s,
        r.readings
    );
    say!("OS: {}", r.os);
    say!("gaps (the CPU was taken from the thread):");
    for ns in THRESHOLDS_NS {
        say!(
            "  over {:>8}: {:>7} ({:>8.1} per s, {:>8.1} ms in all)",
            human_us(ns),
            r.gaps_over(ns),
            r.rate_over_per_s(ns),
            r.gap_time_over_ns(ns) as f64 / 1e6
        );
    }
    say!("  longest: {}", human_us(r.max_gap_ns));
    if r.gaps_not_kept > 0 {
        say!("  {} more gaps were counted but not kept", r.gaps_not_kept);
    }
    if !r.interrupts.is_empty() {
        say!("interrupts on CPU {cpu} during the probe (most first):");
        for i in r.interrupts.iter().take(6) {
            say!(
                "  {:>6} {:>9} ({:>7.1} per s)  {}",
                i.irq,
                i.count,
                i.count as f64 / r.wall_s.max(1e-9),
                i.description
            );
        }
    }
    if let Some(ms) = r.steal_ms {
        say!("steal time the hypervisor reported for CPU {cpu}: {ms:.0} ms");
    }
    if let Some(w) = &r.wake {
        say!(
            "wake-ups from sleep to a deadline: {} late by p50 {}, p99 {}, p99.9 {}, max {}; {} later than a period",
            w.count,
            human_us(w.p50_ns),
            human_us(w.p99_ns),
            human_us(w.p999_ns),
            human_us(w.max_ns),
            r.wakes_over_period
        );
    }
}

/// A duration in ns as µs or ms.
fn human_us(ns: u64) -> String {
    if ns >= 1_000_000 {
        format!("{:.1} ms", ns as f64 / 1e6)
    } else {
        format!("{:.1} µs", ns as f64 / 1e3)
    }
}
