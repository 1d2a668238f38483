//! The recorder's CSV files: `estimates.csv` with the columns of the offline `simulate`
//! command (decimated), and full-rate `sensor_samples.csv` and `motor_commands.csv`. Every
//! column name ends in its unit; values are written with Rust's shortest round-trip format.

use super::error::RecorderError;
use super::join::Row;
use dimu_core::state::STATES;
use dimu_runtime::messages::{MotorCommandMsg, SensorSampleMsg};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// `estimates.csv` rows per second of run, as in `simulate`.
pub const ESTIMATE_RATE_HZ: f64 = 100.0;

/// Write every `n`-th sample so that `sample_rate_hz` becomes `rate_hz` (at least 1).
pub fn decimation(sample_rate_hz: f64, rate_hz: f64) -> u64 {
    ((sample_rate_hz / rate_hz).round() as u64).max(1)
}

/// True if `row` belongs in a file decimated by `every`: each `every`-th sample and the last.
pub fn is_recorded(row: &Row, every: u64) -> bool {
    row.sample_index.is_multiple_of(every.max(1)) || row.end_of_run
}

/// `time_s`, then `<name>,<name>_sigma,<name>_true` for every state, then the attitude errors
/// and the NIS: the header `simulate` writes.
pub fn estimates_header() -> String {
    let mut header = String::from("time_s");
    for s in &STATES {
        write!(header, ",{0},{0}_sigma,{0}_true", s.name).expect("write to String");
    }
    header.push_str(",attitude_error_compensated_mrad,attitude_error_raw_mrad,nis");
    header
}

/// Appends the CSV line of `row` (no newline) to `out`.
pub fn estimate_line(out: &mut String, row: &Row) {
    write!(out, "{}", row.time_s).expect("write to String");
    for i in 0..STATES.len() {
        write!(
            out,
            ",{},{},{}",
            row.estimate[i], row.sigma[i], row.truth[i]
        )
        .expect("write to String");
    }
    write!(
        out,
        ",{},{},{}",
        row.attitude_error_compensated_mrad, row.attitude_error_raw_mrad, row.nis
    )
    .expect("write to String");
}

pub const SENSOR_SAMPLES_HEADER: &str = "sample_index,time_s,\
gyro_a_x_rad_s,gyro_a_y_rad_s,gyro_a_z_rad_s,gyro_b_x_rad_s,gyro_b_y_rad_s,gyro_b_z_rad_s,\
encoder_a_rad,encoder_b_rad,sample_time_ns,publish_time_ns,flags";

pub fn sensor_sample_line(out: &mut String, m: &SensorSampleMsg) {
    let [ax, ay, az] = m.gyro_a_rad_s;
    let [bx, by, bz] = m.gyro_b_rad_s;
    write!(
        out,
        "{},{},{ax},{ay},{az},{bx},{by},{bz},{},{},{},{},{}",
        m.sample_index,
        m.time_s,
        m.encoder_a_rad,
        m.encoder_b_rad,
        m.header.sample_time_ns,
        m.header.publish_time_ns,
        m.flags
    )
    .expect("write to String");
}

pub const MOTOR_COMMANDS_HEADER: &str =
    "from_sample,accel_a_rad_s2,accel_b_rad_s2,sample_time_ns,publish_time_ns,flags";

pub fn motor_command_line(out: &mut String, m: &MotorCommandMsg) {
    write!(
        out,
        "{},{},{},{},{},{}",
        m.from_sample,
        m.accel_a_rad_s2,
        m.accel_b_rad_s2,
        m.header.sample_time_ns,
        m.header.publish_time_ns,
        m.flags
    )
    .expect("write to String");
}

/// A buffered CSV file: a header line, then one line per [`write`](Self::write).
#[derive(Debug)]
pub struct CsvWriter<W: Write = BufWriter<File>> {
    out: W,
    path: PathBuf,
    line: String,
    rows: u64,
}

impl CsvWriter {
    /// Creates (or truncates) `path` and writes `header`.
    pub fn create(path: impl AsRef<Path>, header: &str) -> Result<CsvWriter, RecorderError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|e| RecorderError::io("creating", path, e))?;
        CsvWriter::new(
            BufWriter::with_capacity(super::WRITE_CHUNK_BYTES, file),
            path,
            header,
        )
    }
}

impl<W: Write> CsvWriter<W> {
    /// Writes `header` to `out`; `path` is the name errors report.
    pub fn new(
        mut out: W,
        path: impl Into<PathBuf>,
        header: &str,
    ) -> Result<CsvWriter<W>, RecorderError> {
        let path = path.into();
        writeln!(out, "{header}").map_err(|e| RecorderError::io("writing", &path, e))?;
        Ok(CsvWriter {
            out,
            path,
            line: String::with_capacity(4096),
            rows: 0,
        })
    }

    /// Writes one line that `fill` appends to an empty string (reused, so no allocation).
    pub fn write(&mut self, fill: impl FnOnce(&mut String)) -> Result<(), RecorderError> {
        self.line.clear();
        fill(&mut self.line);
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| RecorderError::io("writing", &self.path, e))?;
        self.rows += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.out
            .flush()
            .map_err(|e| RecorderError::io("flushing", &self.path, e))
    }

    /// Lines written after the header.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes and returns the output.
    pub fn into_inner(mut self) -> Result<W, RecorderError> {
        self.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::state::STATE_COUNT;

    fn row(index: u64) -> Row {
        Row {
            sample_index: index,
            time_s: index as f64 / 1000.0,
            estimate: [1.5; STATE_COUNT],
            sigma: [0.25; STATE_COUNT],
            truth: [-2.0; STATE_COUNT],
            attitude_error_compensated_mrad: 3.5,
            attitude_error_raw_mrad: 20.0,
            nis: f64::NAN,
            end_of_run: false,
        }
    }

    #[test]
    fn header_matches_simulate_and_lines_match_the_header() {
        let header = estimates_header();
        assert!(header.starts_with("time_s,phi_a_rad,phi_a_rad_sigma,phi_a_rad_true,phi_b_rad,"));
        assert!(header.ends_with(
            ",delta_mrad_true,attitude_error_compensated_mrad,attitude_error_raw_mrad,nis"
        ));
        let mut line = String::new();
        estimate_line(&mut line, &row(20));
        assert_eq!(line.split(',').count(), header.split(',').count());
        assert!(line.starts_with("0.02,1.5,0.25,-2,1.5,"), "{line}");
        assert!(line.ends_with(",3.5,20,NaN"), "{line}");
    }

    #[test]
    fn decimation_keeps_every_nth_and_the_last_row() {
        assert_eq!(decimation(1000.0, ESTIMATE_RATE_HZ), 10);
        assert_eq!(decimation(50.0, ESTIMATE_RATE_HZ), 1);
        let kept: Vec<u64> = (0..35).filter(|&i| is_recorded(&row(i), 10)).collect();
        assert_eq!(kept, [0, 10, 20, 30]);
        assert!(is_recorded(
            &Row {
                end_of_run: true,
                ..row(33)
            },
            10
        ));
    }

    #[test]
    fn full_rate_files_have_one_value_per_column() {
        let mut csv =
            CsvWriter::new(Vec::new(), "sensor_samples.csv", SENSOR_SAMPLES_HEADER).unwrap();
        csv.write(|l| {
            sensor_sample_line(
                l,
                &SensorSampleMsg {
                    sample_index: 4,
                    gyro_b_rad_s: [0.0, 0.0, -1e-9],
                    ..Default::default()
                },
            )
        })
        .unwrap();
        let text = String::from_utf8(csv.into_inner().unwrap()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(
            lines[1].split(',').count(),
            SENSOR_SAMPLES_HEADER.split(',').count()
        );
        assert!(
            lines[1].starts_with("4,0,0,0,0,0,0,-0.000000001,"),
            "{}",
            lines[1]
        );
        let mut line = String::new();
        motor_command_line(
            &mut line,
            &MotorCommandMsg {
                from_sample: 9,
                accel_a_rad_s2: 0.5,
                ..Default::default()
            },
        );
        assert_eq!(
            line.split(',').count(),
            MOTOR_COMMANDS_HEADER.split(',').count()
        );
    }
}
