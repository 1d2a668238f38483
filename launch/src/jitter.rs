//! `dimu jitter`: the platform's own wake-up latency, the floor under every deadline. A
//! thread pinned to one core at a `SCHED_FIFO` priority sleeps to absolute deadlines (as
//! `sim` does) and records how late it wakes, like `cyclictest`.

use crate::common::table;
use anyhow::{Result, bail};
use clap::Args;
use dual_imu::ipc::monotonic_now_ns;
use dual_imu::latency::{StageLatency, StageTimes};
use dual_imu::rt::{RtRequest, apply, sleep_until_ns};
use serde_json::json;
use std::time::Duration;

#[derive(Debug, Clone, Args)]
pub struct JitterArgs {
    /// Core to pin the measuring thread to.
    #[arg(long, default_value_t = 0)]
    pub core: usize,
    /// SCHED_FIFO priority (0: the normal scheduler).
    #[arg(long, default_value_t = 80)]
    pub fifo_priority: i32,
    /// Wake-up period, microseconds.
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Length of the measurement, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &JitterArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.period_us > 0) {
        bail!("--seconds and --period-us must be positive");
    }
    let period_ns = args.period_us * 1000;
    let deadline_ns = period_ns;
    let worker_args = args.clone();
    // A thread of its own, so that the RT setting does not stay on the main thread.
    let (latency, warnings) = std::thread::spawn(move || {
        let outcome = apply(&RtRequest {
            core: Some(worker_args.core),
            fifo_priority: (worker_args.fifo_priority > 0).then_some(worker_args.fifo_priority),
            lock_memory: true,
        });
        let mut latency = StageLatency::new(Some(deadline_ns), Duration::from_secs(1));
        let count = (worker_args.seconds * 1e9 / period_ns as f64) as u64;
        let start = monotonic_now_ns() + period_ns;
        for k in 0..count {
            let due = start + k * period_ns;
            sleep_until_ns(due);
            let woke = monotonic_now_ns();
            let times = StageTimes {
                input_publish_ns: None,
                receive_ns: woke,
                work_done_ns: woke,
                sample_time_ns: due,
                output_publish_ns: woke,
            };
            latency.record(times);
        }
        (latency, outcome.warnings)
    })
    .join()
    .map_err(|_| anyhow::anyhow!("the measuring thread panicked"))?;
    let s = latency.summary().end_to_end;
    let us = |ns: u64| ns as f64 / 1e3;
    if args.json {
        let out = json!({
            "command": "jitter", "core": args.core, "fifo_priority": args.fifo_priority, "period_us": args.period_us,
            "wakeups": s.count, "p50_us": us(s.p50_ns), "p99_us": us(s.p99_ns), "p999_us": us(s.p999_ns), "p9999_us": us(s.p9999_ns),
            "max_us": us(s.exact_max_ns), "late_by_more_than_one_period": latency.deadline_misses(), "warnings": warnings,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "Wake-up lateness on core {} (SCHED_FIFO {}), {} wake-ups every {} us:",
        args.core, args.fifo_priority, s.count, args.period_us
    );
    let header = [
        "p50 us",
        "p99 us",
        "p99.9 us",
        "p99.99 us",
        "max us",
        "later than one period",
    ]
    .map(String::from)
    .to_vec();
    let row = vec![
        format!("{:.1}", us(s.p50_ns)),
        format!("{:.1}", us(s.p99_ns)),
        format!("{:.1}", us(s.p999_ns)),
        format!("{:.1}", us(s.p9999_ns)),
        format!("{:.1}", us(s.exact_max_ns)),
        latency.deadline_misses().to_string(),
    ];
    print!("{}", table(&[header, row]));
    Ok(())
}
