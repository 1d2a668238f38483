//! The recorder's files in a run folder, fed one record at a time: the log, the CSVs and, at
//! the end, the summary. Owned by the writer thread, so the receiving thread does no file I/O.

use super::csv::{
    CsvWriter, MOTOR_COMMANDS_HEADER, SENSOR_SAMPLES_HEADER, estimate_line, estimates_header,
    is_recorded, motor_command_line, sensor_sample_line,
};
use super::disk::{DiskGuard, RecordingStopped};
use super::error::RecorderError;
use super::join::{DEFAULT_WINDOW, Row, SampleJoin};
use super::log::LogWriter;
use super::mcap::{
    MCAP_FILE, McapCounts, McapRecorder, RecordingInfo, close_cut_recording, scan_recording,
};
use super::record::{PerTopic, Record};
use super::summary::{InputStats, OutputCounts, RunSummary, SummaryBuilder};
use dimu_core::recording::RecordingConfig;
use dimu_runtime::graph::TopicId;
use std::path::{Path, PathBuf};

/// The binary log. Not `recorder.log`: the launcher writes each process's stderr to
/// `<process>.log` in the same folder.
pub const LOG_FILE: &str = "recorder_log.bin";
pub const ESTIMATES_CSV: &str = "estimates.csv";
pub const SENSOR_SAMPLES_CSV: &str = "sensor_samples.csv";
pub const MOTOR_COMMANDS_CSV: &str = "motor_commands.csv";
pub const SUMMARY_FILE: &str = "recorder_summary.json";

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderOptions {
    /// `estimates.csv` gets every `decimation`-th sample (and the last); see
    /// [`decimation`](super::csv::decimation).
    pub decimation: u64,
    /// Samples the truth/estimate/attitude join holds at most.
    pub window: usize,
    /// The scenario's `[recording]` limits: reached, the recording stops and the run goes on.
    pub disk: RecordingConfig,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            decimation: 10,
            window: DEFAULT_WINDOW,
            disk: RecordingConfig::default(),
        }
    }
}

/// The files the recorder writes during the run (the summary comes at its end).
const RECORDED_FILES: [&str; 5] = [
    LOG_FILE,
    MCAP_FILE,
    ESTIMATES_CSV,
    SENSOR_SAMPLES_CSV,
    MOTOR_COMMANDS_CSV,
];

/// Everything the recorder writes into one run folder.
#[derive(Debug)]
pub struct RunRecorder {
    dir: PathBuf,
    options: RecorderOptions,
    log: LogWriter,
    estimates: CsvWriter,
    sensor_samples: CsvWriter,
    motor_commands: CsvWriter,
    join: SampleJoin,
    summary: SummaryBuilder,
    /// The same run as MCAP, when asked for ([`RunRecorder::with_mcap`]).
    mcap: Option<McapRecorder>,
    /// What the MCAP held when it was completed early (the recording stopped).
    mcap_counts: Option<McapCounts>,
    disk: DiskGuard,
    /// The MCAP parts of the earlier recorders of this run (this one was restarted).
    earlier_parts: Vec<PathBuf>,
    /// Set once the recording stopped (a limit, a failed write): nothing is written after.
    stopped: Option<RecordingStopped>,
}

impl RunRecorder {
    /// Creates (or truncates) the log and the CSV files in `dir`.
    pub fn create(
        dir: impl AsRef<Path>,
        options: RecorderOptions,
    ) -> Result<RunRecorder, RecorderError> {
        let dir = dir.as_ref();
        let earlier_parts = keep_earlier_files(dir)?;
        Ok(RunRecorder {
            earlier_parts,
            dir: dir.to_owned(),
            options,
            log: LogWriter::create(dir.join(LOG_FILE))?,
            estimates: CsvWriter::create(dir.join(ESTIMATES_CSV), &estimates_header())?,
            sensor_samples: CsvWriter::create(dir.join(SENSOR_SAMPLES_CSV), SENSOR_SAMPLES_HEADER)?,
            motor_commands: CsvWriter::create(dir.join(MOTOR_COMMANDS_CSV), MOTOR_COMMANDS_HEADER)?,
            join: SampleJoin::new(options.window),
            summary: SummaryBuilder::new(),
            mcap: None,
            mcap_counts: None,
            disk: DiskGuard::new(
                options.disk,
                dir,
                RECORDED_FILES.iter().map(|f| dir.join(f)).collect(),
            ),
            stopped: None,
        })
    }

    /// Also records the run into `run.mcap` in the same folder, with `info`'s metadata.
    pub fn with_mcap(mut self, info: &RecordingInfo) -> Result<RunRecorder, RecorderError> {
        self.mcap = Some(McapRecorder::create(self.dir.join(MCAP_FILE), info)?);
        Ok(self)
    }

    /// Counts `record` in the summary and, while the recording goes on, writes it to the log,
    /// the MCAP and the CSVs. A `[recording]` limit reached or a failed write stops the
    /// recording, not the recorder: the files are closed as they stand and every later
    /// record is counted as not recorded ([`RecordingStopped`] in the summary).
    pub fn record(&mut self, record: &Record) {
        self.summary.observe(record);
        let row = match record {
            Record::Truth(m) => self.join.insert_truth(m),
            Record::Estimate(m) => self.join.insert_estimate(m),
            Record::Attitude(m) => self.join.insert_attitude(m),
            _ => None,
        };
        if self.stopped.is_none()
            && let Some(stopped) = self.disk.before_record()
        {
            self.stop(record.sample_index(), stopped);
        }
        if self.stopped.is_some() {
            self.summary.not_recorded(record.kind());
            return;
        }
        if let Err(e) = self.write(record, row) {
            self.stop(record.sample_index(), RecordingStopped::write_failed(e));
            self.summary.not_recorded(record.kind());
        }
    }

    /// Why and from which sample the recording stopped, if it did.
    pub fn stopped(&self) -> Option<&RecordingStopped> {
        self.stopped.as_ref()
    }

    fn write(&mut self, record: &Record, row: Option<Row>) -> Result<(), RecorderError> {
        self.log.write(record)?;
        if let Some(mcap) = &mut self.mcap {
            mcap.record(record)?;
        }
        match record {
            Record::SensorSample(m) => self
                .sensor_samples
                .write(|line| sensor_sample_line(line, m))?,
            Record::MotorCommand(m) => self
                .motor_commands
                .write(|line| motor_command_line(line, m))?,
            _ => {}
        }
        if let Some(row) = row
            && is_recorded(&row, self.options.decimation)
        {
            self.estimates.write(|line| estimate_line(line, &row))?;
        }
        Ok(())
    }

    /// Stops the recording from `from_sample`: flushes and closes what can be (a failure
    /// here only adds to the detail; the log's reader stops at its last whole record).
    fn stop(&mut self, from_sample: u64, mut stopped: RecordingStopped) {
        stopped.from_sample = from_sample;
        if let Err(e) = self.close_files() {
            stopped.detail = format!("{}; closing the files: {e}", stopped.detail);
        }
        dimu_runtime::log_line!(
            "recorder: recording stopped at sample {from_sample}: {}; the run goes on, \
             its messages are counted and not recorded",
            stopped.detail
        );
        self.stopped = Some(stopped);
    }

    /// Flushes every file and completes the MCAP (its summary and footer), so that each file
    /// is whole to its last record.
    fn close_files(&mut self) -> Result<(), RecorderError> {
        let flushed = self.flush().and_then(|()| Ok(self.log.sync()?));
        let mcap = match self.mcap.take() {
            Some(mcap) => mcap.finish().map(|counts| self.mcap_counts = Some(counts)),
            None => Ok(()),
        };
        flushed.and(mcap)
    }

    /// The writer's periodic flush: a failure stops the recording as a failed write does.
    pub fn flush_or_stop(&mut self) {
        if self.stopped.is_some() {
            return;
        }
        if let Err(e) = self.flush() {
            let from_sample = self.summary.last_sample_index().map_or(0, |i| i + 1);
            self.stop(from_sample, RecordingStopped::write_failed(e));
        }
    }

    /// Pushes everything buffered to the OS.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.log.flush()?;
        self.estimates.flush()?;
        self.sensor_samples.flush()?;
        self.motor_commands.flush()
    }

    /// The summary of what was recorded so far.
    pub fn summary(&self, input: &InputStats) -> RunSummary {
        let files = OutputCounts {
            log_records: self.log.records_written(),
            log_bytes: self.log.bytes_written(),
            estimates_rows: self.estimates.rows(),
            sensor_samples_rows: self.sensor_samples.rows(),
            motor_commands_rows: self.motor_commands.rows(),
            mcap: self
                .mcap
                .as_ref()
                .map(McapRecorder::counts)
                .or(self.mcap_counts),
        };
        let mut summary = self.summary.finish(&self.join, input, files);
        summary.recording_stopped = self.stopped.clone();
        summary
    }

    /// Completes every file (flushed, the log synced, the MCAP's summary and footer written)
    /// and writes `recorder_summary.json`. A file that cannot be completed is reported in the
    /// summary's `recording_stopped`, and the summary is written all the same.
    pub fn finish(mut self, input: &InputStats) -> Result<RunSummary, RecorderError> {
        if self.stopped.is_none()
            && let Err(e) = self.close_files()
        {
            let mut stopped = RecordingStopped::write_failed(format!(
                "completing the files at the end of the run: {e}"
            ));
            stopped.from_sample = self.summary.last_sample_index().map_or(0, |i| i + 1);
            self.stopped = Some(stopped);
        }
        let (input, in_earlier_parts) = credit_earlier_parts(&self.earlier_parts, input);
        let mut summary = self.summary(&input);
        for kind in TopicId::ALL {
            if let Some(t) = summary.topics.get_mut(kind.name()) {
                t.in_earlier_parts = in_earlier_parts[kind];
            }
        }
        write_summary(&self.dir.join(SUMMARY_FILE), &summary)?;
        Ok(summary)
    }
}

/// Writes `summary` as pretty JSON, through a temporary file renamed into place (a reader
/// never sees half a summary).
pub fn write_summary(path: &Path, summary: &RunSummary) -> Result<(), RecorderError> {
    let json = serde_json::to_string_pretty(summary).map_err(|error| RecorderError::Summary {
        path: path.to_owned(),
        error,
    })?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, json + "\n").map_err(|e| RecorderError::io("writing", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| RecorderError::io("renaming into", path, e))
}

/// Reads a summary written by [`write_summary`].
pub fn read_summary(path: &Path) -> Result<RunSummary, RecorderError> {
    let text = std::fs::read_to_string(path).map_err(|e| RecorderError::io("reading", path, e))?;
    serde_json::from_str(&text).map_err(|error| RecorderError::Summary {
        path: path.to_owned(),
        error,
    })
}

/// A restarted recorder must not overwrite what its predecessor recorded: the files of an
/// earlier recorder in `dir` are renamed `<name>.part<N>` (N = 1, 2, ...) first.
/// Returns the MCAP parts of the earlier recorders, oldest first.
fn keep_earlier_files(dir: &Path) -> Result<Vec<PathBuf>, RecorderError> {
    if !dir.join(LOG_FILE).exists() {
        return Ok(Vec::new());
    }
    let part = (1..)
        .find(|n| !dir.join(format!("{LOG_FILE}.part{n}")).exists())
        .unwrap_or(1);
    for name in [
        LOG_FILE,
        ESTIMATES_CSV,
        SENSOR_SAMPLES_CSV,
        MOTOR_COMMANDS_CSV,
        SUMMARY_FILE,
        MCAP_FILE,
    ] {
        let from = dir.join(name);
        if from.exists() {
            let to = dir.join(format!("{name}.part{part}"));
            std::fs::rename(&from, &to)
                .map_err(|e| RecorderError::io("keeping the earlier recorder's file", &from, e))?;
            if name == MCAP_FILE {
                close_earlier_mcap(&to);
            }
        }
    }
    Ok((1..=part)
        .map(|n| dir.join(format!("{MCAP_FILE}.part{n}")))
        .filter(|p| p.exists())
        .collect())
}

/// A restarted recorder's input with the messages before its first that its predecessors
/// recorded taken out of `lost` (the messages of its earlier parts with a lower sequence
/// number); and those counts. Off the flight path, at the end of the run: each part is
/// streamed once. A part that cannot be read leaves the count as it was, and says so.
fn credit_earlier_parts(parts: &[PathBuf], input: &InputStats) -> (InputStats, PerTopic<u64>) {
    let mut input = *input;
    let mut recorded = PerTopic::<u64>::default();
    for part in parts {
        let first = input.topics.0.map(|t| t.first_sequence);
        let scanned = scan_recording(part, &mut |record| {
            let kind = record.kind();
            if first[kind.index()].is_none_or(|f| record.header().sequence < f) {
                recorded[kind] += 1;
            }
        });
        if let Err(e) = scanned {
            dimu_runtime::log_line!(
                "recorder: warning: the earlier part {} is unreadable ({e}): its messages count as lost",
                part.display()
            );
        }
    }
    for kind in TopicId::ALL {
        let t = &mut input.topics[kind];
        t.lost = t.lost.saturating_sub(recorded[kind]);
    }
    (input, recorded)
}

/// The earlier recorder was killed or crashed: its MCAP ends inside a chunk. Closed after its
/// last whole chunk, every reader opens it ([`close_cut_recording`]); a failure is only
/// logged (the recording that starts now matters more).
fn close_earlier_mcap(path: &Path) {
    match close_cut_recording(path) {
        Ok(None) => {}
        Ok(Some(closed)) => dimu_runtime::log_line!(
            "recorder: the earlier recorder's {} was cut short: closed after its last whole \
             chunk, at byte {} ({} bytes of the cut chunk dropped)",
            path.display(),
            closed.kept_bytes,
            closed.dropped_bytes()
        ),
        Err(e) => dimu_runtime::log_line!(
            "recorder: warning: the earlier recorder's {} could not be closed: {e}",
            path.display()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::read_log;
    use crate::record::PerTopic;
    use crate::summary::StopReason;
    use dimu_runtime::messages::{
        AttitudeMsg, EstimateMsg, MotorCommandMsg, SensorSampleMsg, TruthMsg, flags,
    };

    #[test]
    fn a_restarted_recorder_keeps_what_the_first_one_wrote() {
        let dir =
            std::env::temp_dir().join(format!("dimu-recorder-restart-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let options = RecorderOptions {
            decimation: 10,
            window: 64,
            ..Default::default()
        };
        for _ in 0..2 {
            let mut rec = RunRecorder::create(&dir, options).unwrap();
            rec.record(&Record::from(SensorSampleMsg::default()));
            rec.flush().unwrap();
        }
        RunRecorder::create(&dir, options).unwrap();
        for part in [1, 2] {
            let log = read_log(dir.join(format!("{LOG_FILE}.part{part}")));
            assert_eq!(log.records.len(), 1, "part {part}: {:?}", log.error);
            assert!(dir.join(format!("{ESTIMATES_CSV}.part{part}")).exists());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn records_a_small_run_into_every_file() {
        let dir = std::env::temp_dir().join(format!("dimu-recorder-sink-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut rec = RunRecorder::create(
            &dir,
            RecorderOptions {
                decimation: 10,
                window: 64,
                ..Default::default()
            },
        )
        .unwrap();
        let last = 25;
        for i in 0..=last {
            let end = if i == last { flags::END_OF_RUN } else { 0 };
            let q = [1.0, 0.0, 0.0, 0.0];
            let records: [Record; 5] = [
                SensorSampleMsg {
                    sample_index: i,
                    flags: end,
                    ..Default::default()
                }
                .into(),
                TruthMsg {
                    sample_index: i,
                    attitude_wxyz: q,
                    flags: end,
                    ..Default::default()
                }
                .into(),
                MotorCommandMsg {
                    from_sample: i,
                    flags: end,
                    ..Default::default()
                }
                .into(),
                // The attitude comes before the estimate now and then: rows still complete.
                AttitudeMsg {
                    sample_index: i,
                    compensated_wxyz: q,
                    raw_wxyz: q,
                    flags: end,
                    ..Default::default()
                }
                .into(),
                EstimateMsg {
                    sample_index: i,
                    time_s: i as f64,
                    flags: end,
                    ..Default::default()
                }
                .into(),
            ];
            for r in &records {
                rec.record(r);
            }
        }
        let input = InputStats {
            stop_reason: StopReason::EndOfRun,
            topics: PerTopic::default(),
        };
        let summary = rec.finish(&input).unwrap();
        assert_eq!(
            summary.files.estimates_rows, 4,
            "samples 0, 10, 20 and the last"
        );
        assert_eq!(summary.files.sensor_samples_rows, 26);
        assert_eq!(summary.join.complete, 26);
        assert_eq!(read_summary(&dir.join(SUMMARY_FILE)).unwrap(), summary);
        let csv = std::fs::read_to_string(dir.join(ESTIMATES_CSV)).unwrap();
        let times: Vec<&str> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(times, ["0", "10", "20", "25"]);
        let log = read_log(dir.join(LOG_FILE));
        assert!(log.error.is_none());
        assert_eq!(log.records.len(), 26 * 5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A budget reached mid-run stops the recording and not the recorder: every file is
    /// whole to its last record, the summary counts what was not recorded from the sample
    /// it stopped at, and its fingerprint still covers every estimate received.
    #[test]
    fn a_budget_reached_stops_the_recording_and_keeps_the_files_whole() {
        use crate::disk::StopCause;
        use crate::mcap::read_recording;
        use dimu_core::recording::DiskLimit;
        let dir = std::env::temp_dir().join(format!("dimu-recorder-budget-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let scenario = dimu_core::scenario::Scenario::default();
        let options = RecorderOptions {
            disk: RecordingConfig {
                max_disk_mb: Some(0.5),
                keep_free_mb: 0.0,
            },
            ..Default::default()
        };
        let mut rec = RunRecorder::create(&dir, options)
            .unwrap()
            .with_mcap(&RecordingInfo::new("test", &scenario))
            .unwrap();
        let mut unbounded = SummaryBuilder::new();
        let samples = 400;
        for i in 0..samples {
            let estimate = Record::from(EstimateMsg {
                sample_index: i,
                time_s: i as f64,
                state: [i as f64; dimu_core::state::STATE_COUNT],
                ..Default::default()
            });
            unbounded.observe(&estimate);
            rec.record(&estimate);
            rec.record(&Record::from(SensorSampleMsg {
                sample_index: i,
                ..Default::default()
            }));
        }
        let stopped = rec.stopped().cloned().expect("6 KB estimates pass 0.5 MB");
        assert_eq!(stopped.cause, StopCause::Limit(DiskLimit::Budget));
        assert!(stopped.from_sample > 0 && stopped.from_sample < samples);
        let summary = rec
            .finish(&InputStats {
                stop_reason: StopReason::EndOfRun,
                topics: PerTopic::default(),
            })
            .unwrap();
        assert_eq!(summary.recording_stopped.as_ref(), Some(&stopped));
        let estimates = summary.topics["estimate"];
        assert_eq!(estimates.recorded + estimates.not_recorded, samples);
        assert_eq!(estimates.recorded, stopped.from_sample);
        assert_eq!(summary.estimates, samples);
        assert_eq!(summary.estimate_fingerprint, unbounded.fingerprint());
        // The files end at the stop, whole: the log reads to its end, the MCAP has its footer.
        let log = read_log(dir.join(LOG_FILE));
        assert!(log.error.is_none(), "{:?}", log.error);
        assert_eq!(log.records.len() as u64, 2 * stopped.from_sample);
        let mcap = read_recording(dir.join(MCAP_FILE)).unwrap();
        assert!(mcap.damage.is_none(), "{:?}", mcap.damage);
        assert_eq!(mcap.records.len() as u64, 2 * stopped.from_sample);
        assert_eq!(read_summary(&dir.join(SUMMARY_FILE)).unwrap(), summary);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A restarted recorder does not count as lost what its predecessor recorded: the
    /// messages of the earlier part from before its first are taken out of `lost`.
    #[test]
    fn a_restarted_recorder_counts_its_predecessor_s_messages_as_recorded() {
        let dir = std::env::temp_dir().join(format!("dimu-recorder-credit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let info = RecordingInfo::new("test", &dimu_core::scenario::Scenario::default());
        let sample = |sequence: u64| {
            let mut m = SensorSampleMsg {
                sample_index: sequence,
                ..Default::default()
            };
            m.header.sequence = sequence;
            Record::from(m)
        };
        let input = |first: Option<u64>, lost: u64| {
            let mut input = InputStats {
                stop_reason: StopReason::EndOfRun,
                topics: PerTopic::default(),
            };
            input.topics[TopicId::SensorSample].first_sequence = first;
            input.topics[TopicId::SensorSample].lost = lost;
            input
        };
        let mut first = RunRecorder::create(&dir, RecorderOptions::default())
            .unwrap()
            .with_mcap(&info)
            .unwrap();
        (0..100).for_each(|i| first.record(&sample(i)));
        first.finish(&input(Some(0), 0)).unwrap();
        // Messages 100..150 went while the recorder restarted; the new one begins at 150 and
        // its subscriber counts the 150 before as lost.
        let mut second = RunRecorder::create(&dir, RecorderOptions::default())
            .unwrap()
            .with_mcap(&info)
            .unwrap();
        (150..200).for_each(|i| second.record(&sample(i)));
        let summary = second.finish(&input(Some(150), 150)).unwrap();
        let samples = summary.topics["sensor_sample"];
        assert_eq!(
            (samples.recorded, samples.in_earlier_parts, samples.lost),
            (50, 100, 50)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
