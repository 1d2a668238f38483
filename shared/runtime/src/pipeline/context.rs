//! A pipeline process's run context: its scenario, node, real-time setup, status heartbeats,
//! and the launcher's start and shutdown commands. Private to the runners: a process sees
//! only the narrow [`super::runner::StageSetup`].

use super::ProcessArgs;
use super::credits::CreditGrant;
use super::fault_hub::{FaultHub, FaultyPublisher};
use super::setup::SetupReport;
use crate::faults::{FaultPayload, Findings, InputMonitor};
use crate::forensics::{HopRecord, HopRing, NO_CORE, forensics_dir, records_path, write_records};
use crate::graph::{ProcessId, Topic, TopicId, check_port, control_topic};
use crate::ipc::{
    BoxError, IpcNode, Message, ServiceNames, TopicPublisher, TopicQos, TopicSubscriber,
    WaitOutcome, Waiter, WakeMode, WakeSource, monotonic_now_ns,
};
use crate::latency::{StageLatency, StageTimes};
use crate::messages::{ControlMsg, StatusMsg, control, process_state};
use crate::rt::{RtRequest, apply};
use dimu_core::scenario::{ProcessConfig, Scenario};
use dimu_core::timing::SampleTiming;
use std::cell::RefCell;
use std::path::PathBuf;
use std::process::ExitCode;
use std::rc::Rc;
use std::time::Duration;

/// Heartbeats go out at most this often.
const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;
/// After finishing, a process waits this long for the launcher's shutdown before leaving.
const LINGER: Duration = Duration::from_secs(10);

/// One QoS for every topic of the pipeline (every participant must agree on it): a flight
/// process's queue of 256 samples absorbs a quarter second of stall at 1 kHz before the
/// oldest are dropped; the recorder, which runs off the real-time priorities, may queue
/// [`RECORDER_BUFFER`].
/// Every topic allows the subscribers the graph gives it ([`crate::graph::SUBSCRIBER_BUDGET`]).
pub fn pipeline_qos() -> TopicQos {
    TopicQos {
        subscriber_buffer: 256,
        max_subscriber_buffer: RECORDER_BUFFER,
        max_subscribers: crate::graph::SUBSCRIBER_BUDGET,
        ..TopicQos::default()
    }
}

/// The pipeline's QoS with the recorder's long queue ([`RECORDER_BUFFER`]).
pub fn lagging_qos() -> TopicQos {
    TopicQos {
        subscriber_buffer: RECORDER_BUFFER,
        ..pipeline_qos()
    }
}

/// The recorder's queue per topic: a second at 1 kHz (200 ms at 5x) of being starved by the
/// real-time processes on its core before it loses anything.
pub const RECORDER_BUFFER: usize = 1024;

/// What a process's counters report in its heartbeats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    pub samples: u64,
    pub last_sample_index: u64,
    pub lost: u64,
    pub deadline_misses: u64,
}

impl Progress {
    /// One more sample handled, `sample_index` the latest, `lost` inputs in all so far.
    pub fn next(self, sample_index: u64, lost: u64) -> Progress {
        Progress {
            samples: self.samples + 1,
            last_sample_index: sample_index,
            lost,
            ..self
        }
    }
}

pub(crate) struct ProcessContext {
    pub process: ProcessId,
    /// The process's name (from the graph), for log lines.
    pub name: &'static str,
    pub args: ProcessArgs,
    pub scenario: Scenario,
    pub placement: ProcessConfig,
    pub timing: SampleTiming,
    pub node: Rc<IpcNode>,
    status: TopicPublisher<StatusMsg>,
    control: TopicSubscriber<ControlMsg>,
    last_heartbeat_ns: u64,
    start_time_ns: Option<u64>,
    shutdown_requested: bool,
    /// The launcher's END_RUN came: the clock's next sample is the run's last.
    end_requested: bool,
    faults: Rc<RefCell<FaultHub>>,
    /// The last progress accounted, for heartbeats while idle.
    progress: Progress,
    /// This process's per-sample hop records.
    forensics: HopRing,
    /// When the event loop last woke (the wake-up of the samples taken since), monotonic ns.
    woke_ns: u64,
    /// In lockstep, where this process grants the clock its credits.
    credit: Option<CreditGrant>,
}

/// Runs a process body with its context; any error ends the process with a message naming
/// it and exit status 1.
pub(crate) fn run_process(
    process: ProcessId,
    body: impl FnOnce(&mut ProcessContext) -> Result<(), BoxError>,
) -> ExitCode {
    let name = process.name();
    let result = ProcessContext::new(process).and_then(|mut ctx| {
        let outcome = body(&mut ctx);
        if outcome.is_err() {
            ctx.publish_state(process_state::FAILED, Progress::default());
        }
        outcome
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            crate::log_line!("{name}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

impl ProcessContext {
    fn new(process: ProcessId) -> Result<ProcessContext, BoxError> {
        let name = process.name();
        // Skip the program name and, under `dimu process <name>`, the subcommand words.
        let args = ProcessArgs::parse(
            std::env::args()
                .skip(1)
                .skip_while(|a| !a.starts_with("--")),
        )?;
        let scenario = Scenario::load(Some(&args.run_dir.join("scenario.toml")), &[])?;
        let placement = crate::placement::placement(&scenario, process);
        let timing = scenario.timing();
        let request = RtRequest {
            core: placement.core,
            fifo_priority: (placement.fifo_priority > 0).then_some(placement.fifo_priority),
            lock_memory: scenario.pipeline.lock_memory && placement.fifo_priority > 0,
        };
        let rt = apply(&request);
        let mut throttling = Vec::new();
        if placement.busy_poll
            && placement.fifo_priority > 0
            && let Some(ms) = crate::rt::rt_throttling_ms_per_s()
        {
            throttling.push(format!(
                "busy-polling at SCHED_FIFO: the kernel's RT throttling stops this process for \
                 {ms:.0} ms every second (set /proc/sys/kernel/sched_rt_runtime_us to -1, or give \
                 it fifo_priority = 0)"
            ));
        }
        let setup = SetupReport::new(name, &request, &rt, throttling);
        for warning in &setup.warnings {
            crate::log_line!("{name}: warning: {warning}");
        }
        // For the launcher's report and summary.json (the log has the same lines).
        if let Err(e) = setup.append(&args.run_dir) {
            crate::log_line!(
                "{name}: warning: setup report not written to {}: {e}",
                super::setup::setup_dir(&args.run_dir).display()
            );
        }
        let mut names = ServiceNames::new(&args.prefix)?;
        if let Some(dir) = &args.ipc_dir {
            names = names.in_dir(dir);
        }
        let node = Rc::new(IpcNode::new(name, names)?);
        // After the real-time setup: the ring's pages are locked as they are touched.
        let scenario_forensics_samples = scenario.pipeline.forensics_samples;
        let qos = pipeline_qos();
        let control = TopicSubscriber::new(&node, control_topic::CONTROL, &qos)?;
        let status = TopicPublisher::new(&node, &status_topic(process), &qos)?;
        let faults = Rc::new(RefCell::new(FaultHub::new(
            &node, process, &scenario, timing,
        )?));
        let credit = if scenario.pipeline.lockstep && !process.spec().clock {
            Some(CreditGrant::new(&node, process)?)
        } else {
            None
        };
        Ok(ProcessContext {
            process,
            name,
            timing,
            args,
            scenario,
            placement,
            node,
            status,
            control,
            last_heartbeat_ns: 0,
            start_time_ns: None,
            shutdown_requested: false,
            end_requested: false,
            faults,
            progress: Progress::default(),
            forensics: HopRing::new(scenario_forensics_samples),
            woke_ns: 0,
            credit,
        })
    }

    /// A publisher of `topic` that applies the faults the launcher sends for it; refused
    /// if the process's row of the graph does not list `topic` among its outputs.
    pub fn fault_publisher<T: FaultPayload>(
        &self,
        topic: Topic<T>,
    ) -> Result<FaultyPublisher<T>, BoxError> {
        let inner = self.publisher(topic)?;
        Ok(FaultyPublisher::new(
            inner,
            topic.id,
            Rc::clone(&self.faults),
        ))
    }

    /// A monitor for one input; `check_time` where the messages carry a sample time.
    pub fn monitor(&self, check_time: bool) -> InputMonitor {
        self.faults.borrow().monitor(check_time)
    }

    /// Counts findings on `input` (None: the process's own checks) and reports new episodes.
    pub fn report(&self, input: Option<TopicId>, findings: Findings, sample_index: u64) {
        self.faults
            .borrow_mut()
            .report(input, findings, sample_index);
    }

    /// Checks `monitor` for silence now and reports it.
    pub fn check_silence(&self, input: TopicId, monitor: &mut InputMonitor) {
        let found = monitor.check_silence(monotonic_now_ns());
        self.report(Some(input), found, self.progress.last_sample_index);
    }

    /// A plain publisher (no faults are injected there: the truth); refused if the
    /// process's row of the graph does not list `topic` among its outputs.
    pub fn publisher<T: Message>(&self, topic: Topic<T>) -> Result<TopicPublisher<T>, BoxError> {
        check_port(self.process, topic.id, false)?;
        Ok(TopicPublisher::new(
            &self.node,
            topic.name(),
            &pipeline_qos(),
        )?)
    }

    /// A subscriber of `topic`; refused if the process's row of the graph does not list
    /// `topic` among its inputs.
    pub fn subscriber<T: Message>(&self, topic: Topic<T>) -> Result<TopicSubscriber<T>, BoxError> {
        check_port(self.process, topic.id, true)?;
        Ok(TopicSubscriber::new(
            &self.node,
            topic.name(),
            &pipeline_qos(),
        )?)
    }

    pub fn wake_mode(&self) -> WakeMode {
        if self.placement.busy_poll {
            WakeMode::BusyPoll
        } else {
            WakeMode::Event
        }
    }

    /// Where latency files go.
    pub fn latency_dir(&self) -> PathBuf {
        self.args.run_dir.join("latency")
    }

    /// The latency recorder of this process's stage, with 1 s intervals and, where the
    /// graph gives the stage a deadline, one sample period of wall-clock time. Its interval
    /// logs are written as the run goes (memory flat over a run of any length); if their
    /// files cannot be made, it keeps the intervals instead (the first hour) and says why.
    pub fn stage_latency(&self) -> StageLatency {
        let deadline_ns = self
            .process
            .spec()
            .has_deadline
            .then(|| self.timing.deadline_ns());
        let mut latency = StageLatency::new(deadline_ns, Duration::from_secs(1));
        let stage = self.process.spec().stage.unwrap_or("stage");
        if let Err(e) = latency.stream_intervals_to(&self.latency_dir(), self.name, stage) {
            crate::log_line!(
                "{}: warning: interval logs not written as the run goes ({e}); kept in memory",
                self.name
            );
        }
        latency
    }

    /// Writes a stage's histograms (`.hgrm`, interval `.hlog`, `.json`) into the run folder,
    /// after leaving the real-time scheduler: this is end-of-run work of several
    /// milliseconds, and at this process's priority it would delay the run's last samples in
    /// the processes below it on the same core (measured: the final frame reached
    /// acquisition 15.7 ms late while the sim wrote its files at FIFO 80).
    fn write_latency(&self, mut latency: StageLatency) {
        let stage = self.process.spec().stage.unwrap_or("stage");
        if let Err(e) = crate::rt::leave_real_time() {
            crate::log_line!("{}: warning: still real-time at the end: {e}", self.name);
        }
        let dir = self.latency_dir();
        if let Err(e) =
            std::fs::create_dir_all(&dir).and_then(|_| latency.write_files(&dir, self.name, stage))
        {
            crate::log_line!(
                "{}: warning: latency files for stage {stage} not written to {}: {e}",
                self.name,
                dir.display()
            );
        }
    }

    /// The end of one sample's work, in order: its times go into `latency` (closing the
    /// interval when due) and its hop record is kept, then the
    /// [`runner_step`](Self::runner_step) takes `progress` with the deadline misses from
    /// `latency`. Returns that progress.
    pub fn end_sample(
        &mut self,
        latency: &mut StageLatency,
        times: StageTimes,
        progress: Progress,
    ) -> Progress {
        let missed = latency.record(times);
        self.record_hop(HopRecord {
            sample_index: progress.last_sample_index,
            sample_time_ns: times.sample_time_ns,
            due_ns: times.input_publish_ns.unwrap_or(times.sample_time_ns),
            // Taken before the wake-up that led here: a sample drained in the same wake-up.
            wake_ns: self.woke_ns.min(times.receive_ns),
            receive_ns: times.receive_ns,
            work_start_ns: times.receive_ns,
            work_end_ns: times.work_done_ns,
            publish_ns: times.output_publish_ns,
            missed: u64::from(missed),
            ..HopRecord::default()
        });
        latency.end_interval_if_due(times.output_publish_ns);
        let progress = Progress {
            deadline_misses: latency.deadline_misses(),
            ..progress
        };
        self.runner_step(progress);
        progress
    }

    /// Keeps one sample's hop record, with this process's core and what the scheduler did
    /// to it since the previous one (after publishing: it reads two counters).
    pub fn record_hop(&mut self, record: HopRecord) {
        let core = self.placement.core.map_or(NO_CORE, |c| c as u64);
        self.forensics.push(HopRecord { core, ..record });
    }

    /// The end of a run every runner shares, in order: latency files (leaving real time),
    /// hop records, `after` on the run folder (a stage's own files), then FINISHED and the
    /// wait for the launcher's shutdown ([`finish`](Self::finish)).
    pub fn end_run(
        &mut self,
        latency: StageLatency,
        progress: Progress,
        after: impl FnOnce(&std::path::Path),
    ) {
        self.write_latency(latency);
        self.write_forensics();
        after(&self.args.run_dir);
        self.finish(progress);
    }

    /// Writes this process's hop records to `forensics/<process>.bin` (appended: a restarted
    /// process adds a block); end-of-run work, after [`write_latency`](Self::write_latency)
    /// has left the real-time scheduler.
    fn write_forensics(&self) {
        if !self.forensics.enabled() {
            return;
        }
        let dir = forensics_dir(&self.args.run_dir);
        let path = records_path(&dir, self.name);
        let written = std::fs::create_dir_all(&dir)
            .and_then(|()| write_records(&path, &self.forensics.records()));
        if let Err(e) = written {
            crate::log_line!(
                "{}: warning: hop records not written to {}: {e}",
                self.name,
                path.display()
            );
        }
        if self.forensics.missed_dropped() > 0 {
            crate::log_line!(
                "{}: warning: {} missed samples' hop records not kept (the first are)",
                self.name,
                self.forensics.missed_dropped()
            );
        }
    }

    /// In lockstep, tells the clock that every sample up to `sample_index` has been taken
    /// ([`super::credits`]); nothing otherwise.
    pub fn grant_credit(&mut self, sample_index: u64) {
        if let Some(credit) = &mut self.credit
            && let Err(e) = credit.grant(sample_index)
        {
            crate::log_line!("{}: warning: lockstep credit not granted: {e}", self.name);
        }
    }

    /// Whether the run is in lockstep (`pipeline.lockstep`).
    pub fn lockstep(&self) -> bool {
        self.scenario.pipeline.lockstep
    }

    /// Tells the launcher that every port exists: the run may start.
    pub fn ready(&mut self) {
        self.publish_state(process_state::READY, Progress::default());
    }

    /// The runner's step, taken after every sample and every wake-up, in this order: a
    /// sample not seen before spends this process's slowed-loop faults (the one place they
    /// are spent), then, when the last heartbeat is older than 100 ms, a RUNNING heartbeat
    /// with `progress` goes out and the control and fault commands are read. Cheap to take
    /// every sample.
    pub fn runner_step(&mut self, progress: Progress) {
        let new_sample = progress.samples > 0
            && (self.progress.samples == 0
                || progress.last_sample_index != self.progress.last_sample_index);
        if new_sample {
            self.faults
                .borrow_mut()
                .slow_loop(progress.last_sample_index);
        }
        self.progress = progress;
        let now = monotonic_now_ns();
        if now.saturating_sub(self.last_heartbeat_ns) >= HEARTBEAT_PERIOD_NS {
            self.last_heartbeat_ns = now;
            self.publish_state(process_state::RUNNING, progress);
            self.poll_control();
        }
    }

    /// Reads pending control commands.
    pub fn poll_control(&mut self) {
        self.faults.borrow_mut().poll();
        while let Ok(Some(command)) = self.control.take_copy() {
            match command.command {
                control::START => self.start_time_ns = Some(command.start_time_ns),
                control::SHUTDOWN => self.shutdown_requested = true,
                control::END_RUN => self.end_requested = true,
                _ => {}
            }
        }
    }

    /// Whether the launcher asked for the run to end at the next sample ([`control::END_RUN`]):
    /// for the clock, which then flags that sample the run's last.
    pub fn end_requested(&self) -> bool {
        self.end_requested
    }

    pub fn shutdown_requested(&self) -> bool {
        self.shutdown_requested || self.node.termination_requested()
    }

    /// Blocks until the launcher's START (returns the monotonic time of sample 0) or a
    /// termination request (returns None).
    pub fn wait_for_start(&mut self) -> Option<u64> {
        self.wait_for_control(u64::MAX, |ctx| ctx.start_time_ns.is_some());
        self.start_time_ns.filter(|_| !self.shutdown_requested())
    }

    /// Sleeps on the control topic's event until `done(self)`, a shutdown or termination
    /// request, or the monotonic `deadline_ns`.
    fn wait_for_control(&mut self, deadline_ns: u64, done: impl Fn(&ProcessContext) -> bool) {
        let node = Rc::clone(&self.node);
        let waiter = Waiter::new(&node, WakeMode::Event);
        loop {
            self.poll_control();
            let now = monotonic_now_ns();
            if done(self) || self.shutdown_requested() || now >= deadline_ns {
                return;
            }
            let timeout =
                Duration::from_nanos((deadline_ns - now).min(IDLE_TIMEOUT.as_nanos() as u64));
            let waited = waiter
                .as_ref()
                .ok()
                .and_then(|w| w.attach(&[&self.control]).ok())
                .map(|a| a.wait(timeout));
            if !matches!(waited, Some(Ok(_))) {
                // No event to sleep on: fall back to a short sleep rather than spin.
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// Publishes FINISHED and waits (bounded) for the launcher's shutdown, so that nothing
    /// downstream loses samples still in shared memory when this process's ports go away.
    pub fn finish(&mut self, progress: Progress) {
        let copied = crate::ipc::copied_bytes();
        let per_sample = |bytes: u64| bytes / progress.samples.max(1);
        crate::log_line!(
            "{}: copied {} B into and {} B out of shared memory over {} samples ({} and {} B per sample)",
            self.name,
            copied.into_shared_memory,
            copied.out_of_shared_memory,
            progress.samples,
            per_sample(copied.into_shared_memory),
            per_sample(copied.out_of_shared_memory)
        );
        self.publish_state(process_state::FINISHED, progress);
        let deadline = monotonic_now_ns() + LINGER.as_nanos() as u64;
        self.wait_for_control(deadline, |_| false);
    }

    fn publish_state(&mut self, state: u32, p: Progress) {
        let status = StatusMsg {
            state,
            pid: std::process::id() as u64,
            samples: p.samples,
            last_sample_index: p.last_sample_index,
            lost: p.lost,
            deadline_misses: p.deadline_misses,
            ..Default::default()
        };
        if let Err(e) = self.status.send_copy(status) {
            crate::log_line!("{}: warning: status not published: {e}", self.name);
        }
    }
}

/// The topic a process's heartbeats go out on: `status/<process>`.
pub fn status_topic(process: ProcessId) -> String {
    format!("{}/{}", control_topic::STATUS, process.name())
}

/// What a process's handler says after a wake-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// The run's last sample went through: leave the loop.
    Finished,
}

/// The event loop every flight process shares: wait on `inputs` (event-driven or
/// busy-polling, as placed), call `on_ready` whenever one has data and after every idle
/// timeout, read the launcher's control commands when idle, and return on the end of the
/// run, a shutdown command, or SIGINT/SIGTERM.
pub(crate) fn serve(
    ctx: &mut ProcessContext,
    inputs: &[&dyn WakeSource],
    mut on_ready: impl FnMut(&mut ProcessContext) -> Result<Flow, BoxError>,
) -> Result<(), BoxError> {
    let node = Rc::clone(&ctx.node);
    let waiter = Waiter::new(&node, ctx.wake_mode())?;
    let attached = waiter.attach(inputs)?;
    loop {
        let outcome = attached.wait(IDLE_TIMEOUT)?;
        ctx.woke_ns = monotonic_now_ns();
        match outcome {
            WaitOutcome::Terminate => return Ok(()),
            WaitOutcome::Timeout => {
                // Heartbeats go on while the inputs are silent: idle is not hung.
                ctx.runner_step(ctx.progress);
                ctx.poll_control();
                // Handlers also run when idle, so time-based decisions (a late input) are
                // taken even when nothing arrives any more.
                if ctx.shutdown_requested() || on_ready(ctx)? == Flow::Finished {
                    return Ok(());
                }
            }
            WaitOutcome::Ready => {
                if on_ready(ctx)? == Flow::Finished || ctx.shutdown_requested() {
                    return Ok(());
                }
                // Inputs that produce no output (a process waiting out a gap) still beat.
                ctx.runner_step(ctx.progress);
            }
        }
    }
}

/// How long a process waits for input before it reads control commands and checks its
/// inputs for silence.
const IDLE_TIMEOUT: Duration = Duration::from_millis(20);

#[cfg(test)]
mod tests {
    use super::*;

    /// Every topic's readers in the graph (processes, sidecars, the launcher) and a restart
    /// fit within the QoS every participant shares.
    #[test]
    fn every_topic_has_room_for_its_readers_and_a_restart() {
        let max = pipeline_qos().max_subscribers;
        for topic in TopicId::ALL {
            assert!(crate::graph::readers_of(topic) < max, "{}", topic.name());
        }
        assert_eq!(
            lagging_qos().max_subscribers,
            max,
            "one limit for every participant"
        );
    }
}
