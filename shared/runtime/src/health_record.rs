//! The filter's health events (the spare logic's [`HealthEvent`]s: a unit out and back in,
//! isolated, re-estimated, a platform off its profile), handed to the run's report off the
//! real-time path, as the forensics rings are: the spare keeps them in a preallocated list
//! while the run goes on, and the filter process writes them to `health.json` in the run
//! folder once it has left real time. The launcher's report reads the file; a filter that
//! did not finish (killed) leaves none, and the report says so.
//!
//! A restarted filter starts a fresh spare: its record holds the events from its start on
//! (those of the instance that was killed are lost with it).

use dimu_core::health::spare::{EVENT_CAPACITY, HealthEvent, Spare};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The record's file name in the run folder.
pub const HEALTH_FILE: &str = "health.json";

/// One health event as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthEventRecord {
    /// Sample time, s.
    pub time_s: f64,
    /// `imu_a` or `imu_b`.
    pub unit: String,
    /// What happened, as a key: `out`, `back`, `isolated`, `reconverged`, `not_isolated`,
    /// `modulation_lost`, `modulation_back`.
    pub kind: String,
    /// What happened, in words ([`HealthEvent::describe`]).
    pub what: String,
}

impl HealthEventRecord {
    pub fn of(event: &HealthEvent) -> HealthEventRecord {
        HealthEventRecord {
            time_s: event.time_s,
            unit: event.unit.name().to_string(),
            kind: event.what.kind().to_string(),
            what: event.describe(),
        }
    }
}

/// What the filter's spare logic found over its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthRecord {
    /// Whether the spare logic ran (`filter.redundancy`); without it there are no events.
    pub spare: bool,
    pub events: Vec<HealthEventRecord>,
    /// Events kept at most; later ones are counted in `beyond_capacity`.
    pub capacity: usize,
    pub beyond_capacity: u64,
}

impl HealthRecord {
    /// The record of `spare` (None: the spare logic was off).
    pub fn of(spare: Option<&Spare>) -> HealthRecord {
        HealthRecord {
            spare: spare.is_some(),
            events: spare
                .map(|s| s.events().iter().map(HealthEventRecord::of).collect())
                .unwrap_or_default(),
            capacity: EVENT_CAPACITY,
            beyond_capacity: spare.map_or(0, Spare::events_dropped),
        }
    }

    pub fn path(run_dir: &Path) -> PathBuf {
        run_dir.join(HEALTH_FILE)
    }

    /// Writes the record to `health.json` in `run_dir` (off the real-time path).
    pub fn write(&self, run_dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(Self::path(run_dir), text)
    }

    /// The record in `run_dir`; None if there is none (the filter did not finish).
    pub fn read(run_dir: &Path) -> Result<Option<HealthRecord>, String> {
        let path = Self::path(run_dir);
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| format!("{}: {e}", path.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("{}: {e}", path.display())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::devices::faults::{DeviceFaultKind, DeviceFaultSpec, FaultedPart};
    use dimu_core::offline::OfflineRun;
    use dimu_core::scenario::Scenario;

    fn scratch_dir(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dimu-health-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// IMU B stuck for 1 s: the record written and read back says B went out and came back
    /// in, when, and in words.
    #[test]
    fn a_unit_out_and_back_is_written_and_read_back() {
        let mut scenario = Scenario::load(None, &["run.duration_s=4".into()]).unwrap();
        let stuck = DeviceFaultSpec::new(FaultedPart::ImuB, DeviceFaultKind::Stuck, 2.0, 1.0);
        scenario.schedule(stuck.clone());
        let mut run = OfflineRun::new(&scenario);
        while run.next_step().is_some() {}
        let record = HealthRecord::of(run.spare());
        let dir = scratch_dir("out_and_back");
        record.write(&dir).unwrap();
        let read = HealthRecord::read(&dir).unwrap().expect("a record");
        std::fs::remove_dir_all(&dir).unwrap();
        // JSON keeps the times to within an ulp or so (serde_json's default float parsing).
        assert_eq!(read.events.len(), record.events.len());
        for (r, e) in read.events.iter().zip(&record.events) {
            assert!((r.time_s - e.time_s).abs() < 1e-12, "{r:?} {e:?}");
            assert_eq!((&r.unit, &r.kind, &r.what), (&e.unit, &e.kind, &e.what));
        }
        assert!(read.spare);
        assert_eq!(read.beyond_capacity, 0);
        let kinds: Vec<(&str, &str)> = read
            .events
            .iter()
            .map(|e| (e.unit.as_str(), e.kind.as_str()))
            .collect();
        assert_eq!(kinds, [("imu_b", "out"), ("imu_b", "back")], "{read:?}");
        assert!((2.0..2.01).contains(&read.events[0].time_s), "{read:?}");
        assert!((3.0..3.5).contains(&read.events[1].time_s), "{read:?}");
        assert!(
            read.events[0].what.starts_with("imu_b out: imu_b"),
            "{read:?}"
        );
    }

    /// No file is no record (the filter did not finish); a file that is not a record is an
    /// error, not a record of nothing.
    #[test]
    fn a_missing_record_is_none_and_a_broken_one_an_error() {
        let dir = scratch_dir("missing");
        assert_eq!(HealthRecord::read(&dir), Ok(None));
        std::fs::write(HealthRecord::path(&dir), "{\"spare\": tru").unwrap();
        let read = HealthRecord::read(&dir);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(read.is_err(), "{read:?}");
    }
}
