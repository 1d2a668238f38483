//! `pipeline.probe`: the wake-up probe of `dimu jitter` on the scenario's real-time cores
//! for the length of the run, at `SCHED_FIFO` 1 (below every flight process: it never
//! delays one), so that each miss can be set against the bare platform's lateness then.

use dimu_core::scenario::Scenario;
use dimu_runtime::ipc::monotonic_now_ns;
use dimu_runtime::placement::placements;
use dimu_runtime::probe::{ProbeCore, ProbeSpec, probe_core};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// Below every flight process's priority.
const PROBE_FIFO_PRIORITY: i32 = 1;
/// Late wake-ups kept per core (all are counted).
const MAX_KEPT: usize = 200_000;

/// The probe threads while the run goes on.
pub struct RunProbe {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<ProbeCore>>,
}

/// What the probe measured while the run went on.
#[derive(Debug, Default)]
pub struct ProbeOutcome {
    pub cores: Vec<ProbeCore>,
    pub period_ns: u64,
}

impl RunProbe {
    /// Starts one probe per core the flight processes are pinned to, at the run's period,
    /// keeping the wake-ups later than a tenth of it; `None` unless the scenario asks.
    pub fn start(scenario: &Scenario) -> Option<RunProbe> {
        if !scenario.pipeline.probe {
            return None;
        }
        let mut cores: Vec<usize> = placements(scenario)
            .into_iter()
            .filter(|(p, _)| p.spec().flight)
            .filter_map(|(_, c)| c.core)
            .collect();
        cores.sort_unstable();
        cores.dedup();
        let period_ns = scenario.timing().wall_period_ns;
        let stop = Arc::new(AtomicBool::new(false));
        let start_ns = monotonic_now_ns() + 10_000_000;
        let threads = cores
            .into_iter()
            .map(|core| {
                let spec = ProbeSpec {
                    core,
                    fifo_priority: Some(PROBE_FIFO_PRIORITY),
                    start_ns,
                    period_ns,
                    count: u64::MAX,
                    keep_late_above_ns: period_ns / dimu_core::forensics::MARGIN_DIVISOR,
                    max_kept: MAX_KEPT,
                };
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || probe_core(&spec, &stop))
            })
            .collect();
        Some(RunProbe { stop, threads })
    }

    /// Stops the probes and returns what they measured.
    pub fn stop(self, period_ns: u64) -> ProbeOutcome {
        self.stop.store(true, Ordering::Relaxed);
        let cores = self
            .threads
            .into_iter()
            .filter_map(|t| t.join().ok())
            .collect();
        ProbeOutcome { cores, period_ns }
    }
}

impl ProbeOutcome {
    /// The worst kept lateness on `core` of a wake-up due in `from_ns..=to_ns`, ns.
    pub fn worst_late_ns(&self, core: usize, from_ns: u64, to_ns: u64) -> Option<u64> {
        self.cores
            .iter()
            .find(|c| c.core == core)?
            .worst_late_ns(from_ns, to_ns)
    }

    /// Wake-ups later than one period, all cores: the bare platform's floor.
    pub fn late_by_more_than_one_period(&self) -> u64 {
        self.cores.iter().map(|c| c.latency.deadline_misses()).sum()
    }

    /// The `summary.json` entry.
    pub fn to_json(&self) -> Value {
        let cores: Vec<Value> = self
            .cores
            .iter()
            .map(|c| {
                let s = c.latency.summary().end_to_end;
                json!({"core": c.core, "wakeups": s.count, "p50_us": s.p50_ns as f64 / 1e3,
                       "p99_us": s.p99_ns as f64 / 1e3, "max_us": s.exact_max_ns as f64 / 1e3,
                       "late_by_more_than_one_period": c.latency.deadline_misses(),
                       "warnings": c.warnings})
            })
            .collect();
        json!({"fifo_priority": PROBE_FIFO_PRIORITY, "period_ns": self.period_ns,
               "late_by_more_than_one_period": self.late_by_more_than_one_period(), "cores": cores})
    }
}
