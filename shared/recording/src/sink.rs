//! The recorder's files in a run folder, fed one record at a time: the log, the CSVs and, at
//! the end, the summary. Owned by the writer thread, so the receiving thread does no file I/O.

use super::csv::{
    CsvWriter, MOTOR_COMMANDS_HEADER, SENSOR_SAMPLES_HEADER, estimate_line, estimates_header,
    is_recorded, motor_command_line, sensor_sample_line,
};
use super::error::RecorderError;
use super::join::{DEFAULT_WINDOW, SampleJoin};
use super::log::LogWriter;
use super::mcap::{MCAP_FILE, McapRecorder, RecordingInfo};
use super::record::Record;
use super::summary::{InputStats, OutputCounts, RunSummary, SummaryBuilder};
use std::path::{Path, PathBuf};

/// The binary log. Not `recorder.log`: the launcher writes each process's stderr to
/// `<process>.log` in the same folder.
pub const LOG_FILE: &str = "recorder_log.bin";
pub const ESTIMATES_CSV: &str = "estimates.csv";
pub const SENSOR_SAMPLES_CSV: &str = "sensor_samples.csv";
pub const MOTOR_COMMANDS_CSV: &str = "motor_commands.csv";
pub const SUMMARY_FILE: &str = "recorder_summary.json";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// `estimates.csv` gets every `decimation`-th sample (and the last); see
    /// [`decimation`](super::csv::decimation).
    pub decimation: u64,
    /// Samples the truth/estimate/attitude join holds at most.
    pub window: usize,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            decimation: 10,
            window: DEFAULT_WINDOW,
        }
    }
}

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
}

impl RunRecorder {
    /// Creates (or truncates) the log and the CSV files in `dir`.
    pub fn create(
        dir: impl AsRef<Path>,
        options: RecorderOptions,
    ) -> Result<RunRecorder, RecorderError> {
        let dir = dir.as_ref();
        keep_earlier_files(dir)?;
        Ok(RunRecorder {
            dir: dir.to_owned(),
            options,
            log: LogWriter::create(dir.join(LOG_FILE))?,
            estimates: CsvWriter::create(dir.join(ESTIMATES_CSV), &estimates_header())?,
            sensor_samples: CsvWriter::create(dir.join(SENSOR_SAMPLES_CSV), SENSOR_SAMPLES_HEADER)?,
            motor_commands: CsvWriter::create(dir.join(MOTOR_COMMANDS_CSV), MOTOR_COMMANDS_HEADER)?,
            join: SampleJoin::new(options.window),
            summary: SummaryBuilder::new(),
            mcap: None,
        })
    }

    /// Also records the run into `run.mcap` in the same folder, with `info`'s metadata.
    pub fn with_mcap(mut self, info: &RecordingInfo) -> Result<RunRecorder, RecorderError> {
        self.mcap = Some(McapRecorder::create(self.dir.join(MCAP_FILE), info)?);
        Ok(self)
    }

    /// Logs `record` and adds it to the CSVs and the summary.
    pub fn record(&mut self, record: &Record) -> Result<(), RecorderError> {
        self.log.write(record)?;
        if let Some(mcap) = &mut self.mcap {
            mcap.record(record)?;
        }
        self.summary.observe(record);
        let row = match record {
            Record::Truth(m) => self.join.insert_truth(m),
            Record::Estimate(m) => self.join.insert_estimate(m),
            Record::Attitude(m) => self.join.insert_attitude(m),
            Record::SensorSample(m) => {
                self.sensor_samples
                    .write(|line| sensor_sample_line(line, m))?;
                None
            }
            Record::MotorCommand(m) => {
                self.motor_commands
                    .write(|line| motor_command_line(line, m))?;
                None
            }
            // Recorded in the log only: no CSV of their own.
            _ => None,
        };
        if let Some(row) = row
            && is_recorded(&row, self.options.decimation)
        {
            self.estimates.write(|line| estimate_line(line, &row))?;
        }
        Ok(())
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
            mcap: self.mcap.as_ref().map(McapRecorder::counts),
        };
        self.summary.finish(&self.join, input, files)
    }

    /// Flushes every file, syncs the log and writes `recorder_summary.json`.
    pub fn finish(mut self, input: &InputStats) -> Result<RunSummary, RecorderError> {
        self.flush()?;
        self.log.sync()?;
        let mut summary = self.summary(input);
        if let Some(mcap) = self.mcap.take() {
            summary.files.mcap = Some(mcap.finish()?);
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
fn keep_earlier_files(dir: &Path) -> Result<(), RecorderError> {
    if !dir.join(LOG_FILE).exists() {
        return Ok(());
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
        }
    }
    Ok(())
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
        };
        for _ in 0..2 {
            let mut rec = RunRecorder::create(&dir, options).unwrap();
            rec.record(&Record::from(SensorSampleMsg::default()))
                .unwrap();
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
                rec.record(r).unwrap();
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
}
