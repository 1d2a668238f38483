//! The recorder's disk guard: applies the scenario's `[recording]` limits
//! ([`RecordingConfig`]) to the run folder while the recorder writes, and says why the
//! recording stopped. The rule itself is the core's ([`RecordingConfig::limit_reached`]);
//! this module reads the file sizes and the file system's free space.

use dimu_core::recording::{BYTES_PER_MB, DiskLimit, RecordingConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Records written between two looks at the disk: at 1 kHz the pipeline's topics make about
/// 6000 a second, so a look every 40 ms, or 0.6 MB of files at 13.9 MB/s (at 5x, every 8 ms).
pub const RECORDS_PER_CHECK: u64 = 256;

/// Why the recording stopped before the run did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopCause {
    /// A `[recording]` limit was reached: the files are closed, whole.
    Limit(DiskLimit),
    /// A write failed (a full disk that the free-space check did not foresee, an I/O error):
    /// the files end at their last whole record.
    WriteFailed,
}

/// When and why the recording stopped: every message received from then on was counted and
/// not written.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordingStopped {
    /// The sample index of the first message not recorded.
    pub from_sample: u64,
    pub cause: StopCause,
    /// What a person reads: the limit and the figures, or the error.
    pub detail: String,
}

impl RecordingStopped {
    /// A failed write, whose sample [`RunRecorder`](crate::RunRecorder) sets as it stops.
    pub fn write_failed(error: impl std::fmt::Display) -> RecordingStopped {
        RecordingStopped {
            from_sample: 0,
            cause: StopCause::WriteFailed,
            detail: error.to_string(),
        }
    }
}

/// Watches the recorder's files against the scenario's limits.
#[derive(Debug, Clone)]
pub struct DiskGuard {
    config: RecordingConfig,
    dir: PathBuf,
    files: Vec<PathBuf>,
    records: u64,
}

impl DiskGuard {
    /// Guards `files` (paths inside `dir`, existing or not yet) under `config`.
    pub fn new(config: RecordingConfig, dir: &Path, files: Vec<PathBuf>) -> DiskGuard {
        DiskGuard {
            config,
            dir: dir.to_owned(),
            files,
            records: 0,
        }
    }

    /// Called before each record is written: every [`RECORDS_PER_CHECK`] records, looks at
    /// the disk; `Some` with the reason once a limit is reached.
    pub fn before_record(&mut self) -> Option<RecordingStopped> {
        self.records += 1;
        if self.records % RECORDS_PER_CHECK != 1 {
            return None;
        }
        self.check()
    }

    /// Looks at the disk now.
    pub fn check(&self) -> Option<RecordingStopped> {
        let recorded = self.recorded_bytes();
        let free = free_bytes(&self.dir).ok();
        let limit = self.config.limit_reached(recorded, free)?;
        let mb = |bytes: u64| bytes as f64 / BYTES_PER_MB;
        let detail = match limit {
            DiskLimit::Budget => format!(
                "the recording reached {:.1} MB, its budget (recording.max_disk_mb = {})",
                mb(recorded),
                self.config.max_disk_mb.unwrap_or(0.0)
            ),
            DiskLimit::FreeSpace => format!(
                "{} had {:.1} MB free, less than the {} MB kept for the end of the run \
                 (recording.keep_free_mb)",
                self.dir.display(),
                mb(free.unwrap_or(0)),
                self.config.keep_free_mb
            ),
        };
        Some(RecordingStopped {
            from_sample: 0,
            cause: StopCause::Limit(limit),
            detail,
        })
    }

    /// Bytes of the guarded files on disk (what their writers have handed to the OS).
    pub fn recorded_bytes(&self) -> u64 {
        self.files
            .iter()
            .filter_map(|f| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum()
    }
}

/// Bytes an unprivileged writer may still put on `dir`'s file system (`statvfs(3)`:
/// `f_bavail * f_frsize`).
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::other("a path with a NUL byte"))?;
    let mut stat = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: statvfs(3) fills `stat` from a NUL-terminated path; read only on success.
    let rc = unsafe { libc::statvfs(path.as_ptr(), stat.as_mut_ptr()) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: statvfs returned 0, so `stat` is filled.
    let stat = unsafe { stat.assume_init() };
    // The casts are no-ops on 64-bit Linux, not on 32-bit targets.
    #[allow(clippy::unnecessary_cast)]
    Ok((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_free_space_of_a_real_folder_is_read() {
        let free = free_bytes(&std::env::temp_dir()).unwrap();
        assert!(free > 0);
        let err = free_bytes(Path::new("/no/such/folder/dimu")).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::NotFound);
    }

    #[test]
    fn the_budget_counts_the_guarded_files_as_they_grow() {
        let dir = std::env::temp_dir().join(format!("dimu-disk-guard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("a.bin");
        let guard = DiskGuard::new(
            RecordingConfig {
                max_disk_mb: Some(0.001),
                keep_free_mb: 0.0,
            },
            &dir,
            vec![file.clone(), dir.join("not-yet.bin")],
        );
        assert_eq!(guard.check(), None, "no file yet");
        std::fs::write(&file, vec![0u8; 999]).unwrap();
        assert_eq!(guard.check(), None);
        std::fs::write(&file, vec![0u8; 1000]).unwrap();
        let stopped = guard.check().expect("1000 bytes reach a 0.001 MB budget");
        assert_eq!(stopped.cause, StopCause::Limit(DiskLimit::Budget));
        assert!(
            stopped.detail.contains("recording.max_disk_mb"),
            "{stopped:?}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
