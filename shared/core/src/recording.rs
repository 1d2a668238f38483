//! The scenario's `[recording]` table: how much disk the recorder may take on a flight, and
//! the rule that stops it. The flight never waits for the disk and never stops for it: when
//! a limit is reached the recorder closes its files (each readable to its last record) and
//! from then on only counts what it did not record; the report and the summaries say from
//! which sample.
//!
//! Two limits, either one stops the recording:
//! * `max_disk_mb`: the recorder's own files (absent: no budget of its own);
//! * `keep_free_mb`: the free space the run folder's file system keeps, so that the end of
//!   the run (the report, `summary.json`, plots, latency files, the processes' logs) still
//!   finds room on a small or shared disk.
//!
//! Megabytes are 10^6 bytes, as a disk's size is sold.

use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

/// Bytes in the table's megabyte.
pub const BYTES_PER_MB: f64 = 1e6;

/// `[recording]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// The most the recorder's files may take, MB; absent, no budget of their own.
    pub max_disk_mb: Option<f64>,
    /// Recording stops when the run folder's file system has less free than this, MB.
    pub keep_free_mb: f64,
}

/// The room kept free by default: a report, its plots and the latency files of a long run.
pub const DEFAULT_KEEP_FREE_MB: f64 = 16.0;

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            max_disk_mb: None,
            keep_free_mb: DEFAULT_KEEP_FREE_MB,
        }
    }
}

/// Which limit stopped the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiskLimit {
    /// The recorder's files reached `max_disk_mb`.
    Budget,
    /// The file system's free space fell below `keep_free_mb`.
    FreeSpace,
}

impl RecordingConfig {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |field, reason: &str| ScenarioError::Invalid {
            field,
            reason: reason.to_string(),
        };
        if let Some(max) = self.max_disk_mb
            && !(max.is_finite() && max > 0.0)
        {
            return Err(bad(
                "recording.max_disk_mb",
                "must be a positive number of megabytes (omit it for no budget)",
            ));
        }
        if !(self.keep_free_mb.is_finite() && self.keep_free_mb >= 0.0) {
            return Err(bad(
                "recording.keep_free_mb",
                "must be zero or a positive number of megabytes",
            ));
        }
        Ok(())
    }

    /// The limit reached with the recorder's files at `recorded_bytes` and `free_bytes` free
    /// on their file system (`None` where it could not be read), if any.
    pub fn limit_reached(&self, recorded_bytes: u64, free_bytes: Option<u64>) -> Option<DiskLimit> {
        if let Some(max) = self.max_disk_mb
            && recorded_bytes as f64 >= max * BYTES_PER_MB
        {
            return Some(DiskLimit::Budget);
        }
        match free_bytes {
            Some(free) if (free as f64) < self.keep_free_mb * BYTES_PER_MB => {
                Some(DiskLimit::FreeSpace)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_limit_stops_the_recording_on_its_own() {
        let config = RecordingConfig {
            max_disk_mb: Some(2.0),
            keep_free_mb: 16.0,
        };
        let plenty = Some(1 << 40);
        assert_eq!(config.limit_reached(1_999_999, plenty), None);
        assert_eq!(
            config.limit_reached(2_000_000, plenty),
            Some(DiskLimit::Budget)
        );
        assert_eq!(
            config.limit_reached(0, Some(15_999_999)),
            Some(DiskLimit::FreeSpace)
        );
        assert_eq!(config.limit_reached(0, Some(16_000_000)), None);
        // Free space unreadable: only the budget applies.
        assert_eq!(config.limit_reached(0, None), None);
        let unbounded = RecordingConfig::default();
        assert_eq!(unbounded.limit_reached(u64::MAX, plenty), None);
    }

    #[test]
    fn a_budget_must_be_positive() {
        for max in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let config = RecordingConfig {
                max_disk_mb: Some(max),
                ..Default::default()
            };
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains("recording.max_disk_mb"), "{max}: {err}");
        }
        let negative = RecordingConfig {
            keep_free_mb: -1.0,
            ..Default::default()
        };
        assert!(
            negative
                .validate()
                .unwrap_err()
                .to_string()
                .contains("recording.keep_free_mb")
        );
        assert!(RecordingConfig::default().validate().is_ok());
    }
}
