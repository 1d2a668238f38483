//! `dimu-recorder`: records every data topic of a run into its folder: `recorder_log.bin`
//! and `run.mcap` (every message; the MCAP also with channels Foxglove draws), `estimates.csv`, `sensor_samples.csv`, `motor_commands.csv` and
//! `recorder_summary.json`.
//!
//! This thread only receives: each message is copied into a bounded queue (a full queue drops
//! it and counts the drop, it never blocks; in lockstep it waits, so that nothing is lost and
//! the recorder grants the clock its credits) and a writer thread owns every file. The run ends
//! when the attitude topic delivered END_OF_RUN and the other topics did too (or 2 s passed),
//! on SIGINT/SIGTERM, or on the launcher's shutdown; in every case what is queued is written and
//! the summary completed before the process reports FINISHED.

use dimu_recording::csv::{ESTIMATE_RATE_HZ, decimation};
use dimu_recording::mcap::RecordingInfo;
use dimu_recording::{
    EndOfRun, InputStats, PerTopic, Record, RecordQueue, RecordSource, RecorderOptions,
    RunRecorder, StopReason, TopicInput, subscribe_all,
};
use dimu_runtime::faults::InputMonitor;
use dimu_runtime::graph::{ProcessId, TopicId};
use dimu_runtime::ipc::{BoxError, WakeSource, monotonic_now_ns};
use dimu_runtime::pipeline::credits::LOCKSTEP_PATIENCE;
use dimu_runtime::pipeline::sink::{Drain, Report, Sink};
use dimu_runtime::pipeline::{Progress, StageSetup, lagging_qos, run_sink};
use std::process::ExitCode;
use std::time::Instant;

/// Records the writer may lag behind (about 11 s of the pipeline's six topics at 1 kHz).
const QUEUE_CAPACITY: usize = 65_536;
/// The recorder runs off the real-time priorities: its own lag of up to this is no fault.
const RECORDER_STALE_AFTER_NS: u64 = 2_000_000_000;

/// The process body; `main` of the `dimu-recorder` binary and of `dimu process recorder`.
pub fn run() -> ExitCode {
    run_sink(|setup: &StageSetup| {
        let node = setup.ports.node_reading(&TopicId::ALL)?;
        let inputs = Inputs(subscribe_all(node, &lagging_qos())?);
        let options = RecorderOptions {
            decimation: decimation(setup.scenario.run.sample_rate_hz, ESTIMATE_RATE_HZ),
            disk: setup.scenario.recording,
            ..Default::default()
        };
        let recorder = RunRecorder::create(&setup.args.run_dir, options)?
            .with_mcap(&RecordingInfo::new("pipeline", setup.scenario))?;
        let intake = Intake::new(
            RecordQueue::start(recorder, QUEUE_CAPACITY)?,
            setup
                .input_monitor()
                .with_stale_after(RECORDER_STALE_AFTER_NS),
            setup.scenario.pipeline.lockstep,
        );
        Ok((inputs, intake))
    })
}

/// The recorded topics: every topic of the graph.
pub struct Inputs(Vec<Box<dyn RecordSource>>);

impl Inputs {
    /// Gaps in each topic's sequence numbers, as the subscribers count them.
    fn sequence_gaps(&self) -> PerTopic<u64> {
        let mut gaps = PerTopic::default();
        for source in &self.0 {
            gaps[source.topic()] = source.lost_samples();
        }
        gaps
    }
}

impl Sink for Intake {
    const PROCESS: ProcessId = ProcessId::Recorder;
    type Inputs = Inputs;
    type Stop = StopReason;

    fn wake_sources(inputs: &Inputs) -> Vec<&dyn WakeSource> {
        inputs.0.iter().map(|s| s.wake_source()).collect()
    }

    /// Takes every queued message of every topic. The attitude topic, which no flight
    /// process reads, is checked here.
    fn drain(&mut self, inputs: &Inputs, drain: &mut Drain<'_>) -> Result<(), BoxError> {
        for source in &inputs.0 {
            source.take_all(&mut |record| {
                if let Record::Attitude(attitude) = &record {
                    let findings = self
                        .attitude_monitor
                        .observe(&**attitude, monotonic_now_ns());
                    drain.report(Some(TopicId::Attitude), findings, attitude.sample_index);
                }
                self.take(record, &mut || drain.beat());
            })?;
        }
        Ok(())
    }

    fn check_silence(&mut self, now_ns: u64, report: Report<'_>) {
        let found = self.attitude_monitor.check_silence(now_ns);
        report(Some(TopicId::Attitude), found, self.last_sample_index);
    }

    /// The sample every topic has been received up to, if every topic has delivered.
    fn taken_up_to(&self) -> Option<u64> {
        self.last_index
            .0
            .iter()
            .try_fold(u64::MAX, |min, last| last.map(|l| min.min(l)))
    }

    fn progress(&self, inputs: &Inputs) -> Progress {
        let dropped: u64 = self.queue.dropped().0.iter().sum();
        Progress {
            samples: self.received,
            last_sample_index: self.last_sample_index,
            lost: self.lost(inputs).0.iter().sum::<u64>() + dropped,
            deadline_misses: 0,
        }
    }

    /// The attitude topic delivered END_OF_RUN and the others did too (or 2 s passed), or
    /// the writer failed.
    fn done(&mut self) -> Option<StopReason> {
        if let Some(stop) = self.end.complete(Instant::now()) {
            return Some(stop);
        }
        self.queue.is_closed().then_some(StopReason::WriterFailed)
    }

    /// Everything queued for the writer is written and the summary completed.
    fn finish(
        self,
        inputs: &Inputs,
        stop: StopReason,
        beat: &mut dyn FnMut(),
    ) -> Result<Progress, BoxError> {
        let progress = self.progress(inputs);
        let stats = self.stats(inputs, stop);
        let summary = self.queue.finish_beating(stats, beat)?;
        dimu_runtime::log_line!(
            "recorder: {:?}: {} records, {} estimates (fingerprint {}), {} dropped by the recorder",
            summary.stop_reason,
            summary.files.log_records,
            summary.estimates,
            summary.estimate_fingerprint_hex,
            summary.dropped_by_recorder
        );
        Ok(progress)
    }
}

/// The receiving side: the queue to the writer and what the heartbeat and the stop need.
pub struct Intake {
    queue: RecordQueue,
    end: EndOfRun,
    received: u64,
    last_sample_index: u64,
    /// Per topic, the sequence number of the first message received.
    first_sequence: PerTopic<Option<u64>>,
    /// Per topic, the highest sample index received.
    last_index: PerTopic<Option<u64>>,
    attitude_monitor: InputMonitor,
    /// In lockstep the writer sets the pace: a full queue is waited on, not dropped into.
    lockstep: bool,
}

impl Intake {
    fn new(queue: RecordQueue, attitude_monitor: InputMonitor, lockstep: bool) -> Intake {
        Intake {
            queue,
            attitude_monitor,
            end: EndOfRun::default(),
            received: 0,
            last_sample_index: 0,
            first_sequence: PerTopic::default(),
            last_index: PerTopic::default(),
            lockstep,
        }
    }

    /// Counts `record` and queues it for the writer (in lockstep waiting for room, calling
    /// `beat` meanwhile).
    fn take(&mut self, record: Record, beat: &mut dyn FnMut()) {
        self.end.observe(&record, Instant::now());
        self.received += 1;
        self.last_sample_index = self.last_sample_index.max(record.sample_index());
        self.first_sequence[record.kind()].get_or_insert(record.header().sequence);
        let last = &mut self.last_index[record.kind()];
        *last = Some(last.map_or(record.sample_index(), |l| l.max(record.sample_index())));
        if self.lockstep {
            self.queue.push_waiting(record, LOCKSTEP_PATIENCE, beat);
        } else {
            self.queue.push(record);
        }
    }

    /// Messages published but never received, per topic: the subscriber's sequence gaps, plus
    /// the messages before the first one received (a publisher counts from 0, and this
    /// process subscribes before the run starts, so those were lost too).
    fn lost(&self, inputs: &Inputs) -> PerTopic<u64> {
        let mut lost = inputs.sequence_gaps();
        for kind in TopicId::ALL {
            lost[kind] += self.first_sequence[kind].unwrap_or(0);
        }
        lost
    }

    fn stats(&self, inputs: &Inputs, stop_reason: StopReason) -> InputStats {
        let lost = self.lost(inputs);
        let mut topics = PerTopic::<TopicInput>::default();
        for kind in TopicId::ALL {
            topics[kind] = TopicInput {
                lost: lost[kind],
                dropped: 0,
                end_of_run: self.end.seen(kind),
                first_sequence: self.first_sequence[kind],
            };
        }
        InputStats {
            stop_reason,
            topics,
        }
    }
}
