//! The runner of a process paced by its own devices (the acquisition on Linux devices): no
//! input topic wakes it; it waits on the device whose readings close each sample, reads
//! everything the devices delivered, and sends every sample that became complete.

use super::context::{ProcessContext, Progress};
use crate::faults::{Detection, FaultPayload, Findings};
use crate::graph::{self, ProcessId, Topic};
use crate::ipc::{BoxError, monotonic_now_ns};
use crate::latency::StageTimes;
use crate::messages::{DataMessage, flags};
use std::time::Duration;

/// How long one wait on the pacing device lasts before the runner looks after its
/// heartbeat, its control commands and the devices' silence.
const WAIT: Duration = Duration::from_millis(10);

/// One sample a [`DevicePacedSource`] completed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompletedSample {
    /// Its sample index.
    pub index: u64,
    /// Its deadline (and sample time stamp), monotonic ns.
    pub deadline_ns: u64,
    /// The sample the reading that completed it belongs to: in lockstep, the clock may go
    /// on up to there ([`super::credits`]).
    pub credit_index: u64,
    /// What the source itself found on it.
    pub findings: Findings,
}

/// A process paced by its devices.
pub trait DevicePacedSource {
    type Output: FaultPayload + Default;
    const PROCESS: ProcessId;
    const OUTPUT: Topic<Self::Output>;

    /// The run has started: sample 0 is at `start_ns` (monotonic).
    fn start(&mut self, start_ns: u64);
    /// Waits at most `timeout` for the pacing device to deliver.
    fn wait(&mut self, timeout: Duration) -> Result<(), BoxError>;
    /// Reads everything the devices delivered by `now_ns`; returns whether the pacing device
    /// delivered, and what the source found on the readings (refused ones).
    fn read(&mut self, now_ns: u64) -> Result<(bool, Findings), BoxError>;
    /// Writes the next sample the readings completed into `output` (a slot loaned in shared
    /// memory, holding the message's default); None when no more is complete.
    fn next_sample(&mut self, output: &mut Self::Output) -> Option<CompletedSample>;
    /// The pacing device, for the log line of its silence.
    fn pacing_device(&self) -> String;
}

/// Runs `source` in a process already set up: ready, START, then every sample the devices
/// complete, until the run's last or a shutdown.
pub(crate) fn serve_device_source<S: DevicePacedSource>(
    ctx: &mut ProcessContext,
    mut source: S,
) -> Result<(), BoxError> {
    const {
        assert!(
            graph::writes(S::PROCESS, S::OUTPUT.id),
            "a device-paced source's output must be in its process's row of graph::PROCESSES"
        )
    };
    let mut outputs = ctx.fault_publisher(S::OUTPUT)?;
    let mut latency = ctx.stage_latency();
    let silence_after_ns = ctx.monitor(false).silence_after_ns();
    ctx.ready();
    let Some(start_ns) = ctx.wait_for_start() else {
        return Ok(());
    };
    source.start(start_ns);
    let mut progress = Progress::default();
    let mut next_index = 0;
    // Silence is counted from the run's start (which START may set a little ahead).
    let mut last_delivery_ns = monotonic_now_ns().max(start_ns);
    let mut silent = false;
    'run: loop {
        source.wait(WAIT)?;
        let now_ns = monotonic_now_ns();
        let (delivered, refused) = source.read(now_ns)?;
        ctx.report(None, refused, next_index);
        if !delivered {
            if !silent && now_ns.saturating_sub(last_delivery_ns) > silence_after_ns {
                silent = true;
                let mut found = Findings::default();
                found.insert(Detection::Silence);
                ctx.report(None, found, next_index);
                crate::log_line!(
                    "{}: {} delivered nothing for {} ms",
                    ctx.name,
                    source.pacing_device(),
                    (now_ns - last_delivery_ns) / 1_000_000
                );
            }
            ctx.runner_step(progress);
            if ctx.shutdown_requested() {
                break;
            }
            continue;
        }
        if silent {
            // The length of the stall, which the episode's report cannot say.
            crate::log_line!(
                "{}: {} delivered again after {} ms",
                ctx.name,
                source.pacing_device(),
                (now_ns - last_delivery_ns) / 1_000_000
            );
            silent = false;
        }
        last_delivery_ns = now_ns;
        loop {
            let mut message = outputs.loan()?;
            let Some(done) = source.next_sample(&mut message) else {
                break;
            };
            next_index = done.index + 1;
            ctx.report(None, done.findings, done.index);
            // A run is stopped (END_RUN) as it ends by itself: on a sample flagged its last.
            if ctx.end_requested() {
                let ended = message.flags() | flags::END_OF_RUN;
                message.set_flags(ended);
            }
            let end = message.flags() & flags::END_OF_RUN != 0;
            let work_done_ns = monotonic_now_ns();
            let published_ns = outputs.send(message)?;
            let times = StageTimes {
                input_publish_ns: None,
                receive_ns: now_ns,
                work_done_ns,
                sample_time_ns: done.deadline_ns,
                output_publish_ns: published_ns,
            };
            progress = ctx.end_sample(&mut latency, times, progress.next(done.index, 0));
            ctx.grant_credit(done.credit_index);
            if end {
                break 'run;
            }
        }
    }
    ctx.end_run(latency, progress, |_| {});
    Ok(())
}
