//! `dimu jitter`: the platform's own wake-up latency, the floor under every deadline. One
//! thread per core, pinned at a `SCHED_FIFO` priority, sleeps to the same absolute deadlines
//! (as `sim` does) and records how late it wakes, like `cyclictest -a`. Measuring every core
//! at once tells a stall of the whole machine (the hypervisor) from one core's.

use crate::common::table;
use anyhow::{Result, bail};
use clap::Args;
use dimu_runtime::idle::CpuDmaLatencyHold;
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::latency::StageLatency;
use dimu_runtime::platform::{LateWakeup, StallSummary, StealReading, summarize_stalls};
use dimu_runtime::probe::{ProbeSpec, probe_core};
use serde_json::json;
use std::sync::atomic::AtomicBool;

/// At most this many late wake-ups per core are kept for the stall analysis (all are counted).
const MAX_KEPT_LATE: usize = 100_000;

#[derive(Debug, Clone, Args)]
pub struct JitterArgs {
    /// Cores to measure at once, one thread each (default: every core this process may use).
    #[arg(long = "cores", alias = "core", value_delimiter = ',')]
    pub cores: Vec<usize>,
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
    /// Hold `/dev/cpu_dma_latency` at 0 us while measuring (idle cores poll instead of
    /// sleeping), as `[pipeline] hold_cpu_dma_latency` makes a run do.
    #[arg(long)]
    pub hold_cpu_dma_latency: bool,
}

/// What one core's thread measured.
pub struct CoreResult {
    pub core: usize,
    pub latency: StageLatency,
    late: Vec<LateWakeup>,
    pub warnings: Vec<String>,
    pub steal_ms: Option<f64>,
}

pub fn run(args: &JitterArgs) -> Result<()> {
    if !(args.seconds > 0.0 && args.period_us > 0) {
        bail!("--seconds and --period-us must be positive");
    }
    let cores = if args.cores.is_empty() {
        dimu_runtime::rt::current_affinity()?
    } else {
        args.cores.clone()
    };
    // Held (or not) for the whole measurement; dropped at the end of this function.
    let hold = args
        .hold_cpu_dma_latency
        .then(|| CpuDmaLatencyHold::system(0));
    let held = match &hold {
        Some(Ok(_)) => Some(true),
        Some(Err(e)) => {
            eprintln!("warning: {e}: measuring without it");
            Some(false)
        }
        None => None,
    };
    let period_ns = args.period_us * 1000;
    let count = (args.seconds * 1e9 / period_ns as f64) as u64;
    let results = measure(&cores, args.fifo_priority, period_ns, count)?;
    let late: Vec<LateWakeup> = results
        .iter()
        .flat_map(|r| r.late.iter().copied())
        .collect();
    let stalls = summarize_stalls(&cores, &late);
    if args.json {
        print_json(args, held, &results, &stalls)
    } else {
        print_text(args, held, &results, &stalls);
        Ok(())
    }
}

/// Wakes one thread per core in `cores` (pinned, at `fifo_priority` where permitted; 0 for
/// the normal scheduler) `count` times every `period_ns`, all at the same absolute
/// deadlines, and returns what each measured, with the hypervisor's steal meanwhile.
pub fn measure(
    cores: &[usize],
    fifo_priority: i32,
    period_ns: u64,
    count: u64,
) -> Result<Vec<CoreResult>> {
    // Every thread wakes at the same deadlines, starting once all are set up.
    let start_ns = monotonic_now_ns() + 100_000_000;
    let steal_before = StealReading::now();
    let threads: Vec<_> = cores
        .iter()
        .map(|&core| {
            let fifo_priority = (fifo_priority > 0).then_some(fifo_priority);
            // A thread of its own, so that the RT setting does not stay on the main thread.
            std::thread::spawn(move || {
                measure_core(core, fifo_priority, start_ns, period_ns, count)
            })
        })
        .collect();
    let mut results = Vec::with_capacity(threads.len());
    for thread in threads {
        results.push(
            thread
                .join()
                .map_err(|_| anyhow::anyhow!("a measuring thread panicked"))?,
        );
    }
    if let (Some(before), Some(after)) = (steal_before, StealReading::now()) {
        for r in &mut results {
            r.steal_ms = after.core_ms_since(&before, r.core);
        }
    }
    Ok(results)
}

fn measure_core(
    core: usize,
    fifo_priority: Option<i32>,
    start_ns: u64,
    period_ns: u64,
    count: u64,
) -> CoreResult {
    let spec = ProbeSpec {
        core,
        fifo_priority,
        start_ns,
        period_ns,
        count,
        keep_late_above_ns: period_ns,
        max_kept: MAX_KEPT_LATE,
    };
    let p = probe_core(&spec, &AtomicBool::new(false));
    CoreResult {
        core,
        latency: p.latency,
        late: p.late,
        warnings: p.warnings,
        steal_ms: None,
    }
}

pub fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn spacing(stalls: &StallSummary, core: usize) -> Option<f64> {
    stalls
        .median_spacing_s
        .iter()
        .find(|(c, _)| *c == core)
        .and_then(|(_, s)| *s)
}

fn print_json(
    args: &JitterArgs,
    held: Option<bool>,
    results: &[CoreResult],
    stalls: &StallSummary,
) -> Result<()> {
    let per_core: Vec<_> = results
        .iter()
        .map(|r| {
            let s = r.latency.summary().end_to_end;
            json!({
                "core": r.core, "wakeups": s.count, "p50_us": us(s.p50_ns), "p99_us": us(s.p99_ns),
                "p999_us": us(s.p999_ns), "p9999_us": us(s.p9999_ns), "max_us": us(s.exact_max_ns),
                "late_by_more_than_one_period": r.latency.deadline_misses(),
                "median_spacing_of_late_s": spacing(stalls, r.core),
                "steal_ms": r.steal_ms, "warnings": r.warnings,
            })
        })
        .collect();
    let out = json!({
        "command": "jitter", "fifo_priority": args.fifo_priority, "period_us": args.period_us,
        "seconds": args.seconds, "cpu_dma_latency_held": held, "cores": per_core,
        "stalls_on_every_core": stalls.on_every_core, "stalls_on_some_cores": stalls.on_some_cores,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

fn print_text(
    args: &JitterArgs,
    held: Option<bool>,
    results: &[CoreResult],
    stalls: &StallSummary,
) {
    for w in results.iter().flat_map(|r| &r.warnings) {
        eprintln!("warning: {w}");
    }
    let count = results.first().map_or(0, |r| r.latency.samples());
    let idle = match held {
        Some(true) => ", /dev/cpu_dma_latency held at 0 us",
        Some(false) => ", /dev/cpu_dma_latency NOT held (see the warning)",
        None => "",
    };
    println!(
        "Wake-up lateness (SCHED_FIFO {}{idle}), {count} wake-ups every {} us on each core:",
        args.fifo_priority, args.period_us
    );
    let header = [
        "core",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "p99.99 us",
        "max us",
        "later than one period",
        "median spacing s",
        "steal ms",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = vec![header];
    for r in results {
        let s = r.latency.summary().end_to_end;
        let optional = |v: Option<f64>, digits: usize| {
            v.map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
        };
        rows.push(vec![
            r.core.to_string(),
            format!("{:.1}", us(s.p50_ns)),
            format!("{:.1}", us(s.p99_ns)),
            format!("{:.1}", us(s.p999_ns)),
            format!("{:.1}", us(s.p9999_ns)),
            format!("{:.1}", us(s.exact_max_ns)),
            r.latency.deadline_misses().to_string(),
            optional(spacing(stalls, r.core), 2),
            optional(r.steal_ms, 0),
        ]);
    }
    print!("{}", table(&rows));
    if results.len() > 1 {
        println!(
            "Stalls (late stretches merged where they overlap): {} on every core at once (the \
             whole machine stopped), {} on some cores only.",
            stalls.on_every_core, stalls.on_some_cores
        );
    }
}
