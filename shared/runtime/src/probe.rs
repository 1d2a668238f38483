//! The wake-up probe: a thread pinned to one core, at a `SCHED_FIFO` priority, sleeping to
//! absolute deadlines (as the sim does) and recording how late it wakes, like `cyclictest`.
//! `dimu jitter` runs one per core on its own; `dimu run` with `pipeline.probe` runs one per
//! real-time core alongside the pipeline, below its priorities, so that each miss can be set
//! against what the bare platform did at that instant.

use crate::ipc::monotonic_now_ns;
use crate::latency::{StageLatency, StageTimes};
use crate::platform::LateWakeup;
use crate::rt::{RtRequest, apply, sleep_until_ns};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How one core's probe runs.
#[derive(Debug, Clone, Copy)]
pub struct ProbeSpec {
    pub core: usize,
    /// `SCHED_FIFO` priority (None: the normal scheduler).
    pub fifo_priority: Option<i32>,
    /// The first deadline, monotonic ns.
    pub start_ns: u64,
    pub period_ns: u64,
    /// Wake-ups at most (the probe also ends when its stop flag is set).
    pub count: u64,
    /// Wake-ups later than this are kept (at most `max_kept`); all are counted.
    pub keep_late_above_ns: u64,
    pub max_kept: usize,
}

/// What one core's probe measured.
#[derive(Debug)]
pub struct ProbeCore {
    pub core: usize,
    /// Lateness as end-to-end (deadline: one period); its misses are the wake-ups later
    /// than a period.
    pub latency: StageLatency,
    /// The wake-ups later than `keep_late_above_ns`, in order.
    pub late: Vec<LateWakeup>,
    /// The real-time setup's warnings (not pinned, no FIFO).
    pub warnings: Vec<String>,
}

/// Runs the probe of `spec` on the calling thread (it pins and prioritises the thread)
/// until `count` wake-ups or `stop` is set.
pub fn probe_core(spec: &ProbeSpec, stop: &AtomicBool) -> ProbeCore {
    let outcome = apply(&RtRequest {
        core: Some(spec.core),
        fifo_priority: spec.fifo_priority,
        lock_memory: true,
    });
    let mut latency = StageLatency::new(Some(spec.period_ns), Duration::from_secs(1));
    let mut late = Vec::with_capacity(spec.max_kept.min(spec.count as usize));
    for k in 0..spec.count {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let due = spec.start_ns + k * spec.period_ns;
        sleep_until_ns(due);
        let woke = monotonic_now_ns();
        latency.record(StageTimes {
            input_publish_ns: None,
            receive_ns: woke,
            work_done_ns: woke,
            sample_time_ns: due,
            output_publish_ns: woke,
        });
        if woke.saturating_sub(due) > spec.keep_late_above_ns && late.len() < late.capacity() {
            late.push(LateWakeup {
                core: spec.core,
                due_ns: due,
                woke_ns: woke,
            });
        }
    }
    ProbeCore {
        core: spec.core,
        latency,
        late,
        warnings: outcome.warnings,
    }
}

impl ProbeCore {
    /// The worst lateness of a kept wake-up due between `from_ns` and `to_ns`, ns.
    pub fn worst_late_ns(&self, from_ns: u64, to_ns: u64) -> Option<u64> {
        let first = self.late.partition_point(|w| w.due_ns < from_ns);
        self.late[first..]
            .iter()
            .take_while(|w| w.due_ns <= to_ns)
            .map(|w| w.woke_ns - w.due_ns)
            .max()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_every_wake_up_and_stops_when_told() {
        let spec = ProbeSpec {
            core: crate::rt::current_affinity().unwrap()[0],
            fifo_priority: None,
            start_ns: monotonic_now_ns(),
            period_ns: 100_000,
            count: 20,
            keep_late_above_ns: 0,
            max_kept: 5,
        };
        let stop = AtomicBool::new(false);
        let p = probe_core(&spec, &stop);
        assert_eq!(p.latency.samples(), 20);
        assert!(p.late.len() <= 5);
        stop.store(true, Ordering::Relaxed);
        assert_eq!(probe_core(&spec, &stop).latency.samples(), 0);
    }

    #[test]
    fn the_worst_lateness_is_looked_up_by_due_time() {
        let mut p = ProbeCore {
            core: 0,
            latency: StageLatency::new(None, Duration::from_secs(1)),
            late: Vec::new(),
            warnings: Vec::new(),
        };
        for (due, late) in [(1_000, 5), (2_000, 50), (3_000, 7)] {
            p.late.push(LateWakeup {
                core: 0,
                due_ns: due,
                woke_ns: due + late,
            });
        }
        assert_eq!(p.worst_late_ns(1_500, 3_000), Some(50));
        assert_eq!(p.worst_late_ns(2_500, 3_500), Some(7));
        assert_eq!(p.worst_late_ns(4_000, 5_000), None);
    }
}
