//! Per-sample forensics: each flight process keeps, for every sample it handles, a small
//! fixed-size [`HopRecord`] (its times for the sample, its wake-up, and what the scheduler
//! did to it since the previous sample) in a preallocated [`HopRing`], and writes them at
//! the end (`forensics/<process>.bin`). The launcher joins them by sample index and
//! classifies each missed deadline with [`dimu_core::forensics::classify`].

mod counters;
mod record;
mod ring;

pub use counters::{ThreadCounters, ThreadCounts};
pub use record::{HopRecord, NO_CORE, read_records, write_records};
pub use ring::HopRing;

use std::path::{Path, PathBuf};

/// Where a run's hop records go: `<run>/forensics/`.
pub fn forensics_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("forensics")
}

/// A process's record file in `dir`: `<process>.bin`.
pub fn records_path(dir: &Path, process: &str) -> PathBuf {
    dir.join(format!("{process}.bin"))
}
