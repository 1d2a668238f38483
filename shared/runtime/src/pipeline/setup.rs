//! What each process's real-time setup came to (pinned, FIFO, memory locked, and every
//! warning: not pinned, no FIFO, no mlock, RT throttling), as one JSON line per start in
//! the run folder's `setup/<process>.jsonl`, so that the launcher puts them in the run's
//! report and `summary.json` rather than only in `logs/<process>.log`.

use crate::rt::RtOutcome;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One process start's real-time setup.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SetupReport {
    pub process: String,
    pub pid: u32,
    /// What the scenario asked for.
    pub requested_core: Option<usize>,
    pub requested_fifo_priority: i32,
    pub requested_lock_memory: bool,
    /// What it got.
    pub pinned_core: Option<usize>,
    pub fifo_priority: Option<i32>,
    pub memory_locked: bool,
    /// One line per step that was not applied, or that the kernel will undo (throttling).
    pub warnings: Vec<String>,
}

impl SetupReport {
    /// The report of `outcome` for `process` as placed.
    pub fn new(
        process: &str,
        requested: &crate::rt::RtRequest,
        outcome: &RtOutcome,
        extra_warnings: Vec<String>,
    ) -> SetupReport {
        SetupReport {
            process: process.to_string(),
            pid: std::process::id(),
            requested_core: requested.core,
            requested_fifo_priority: requested.fifo_priority.unwrap_or(0),
            requested_lock_memory: requested.lock_memory,
            pinned_core: outcome.pinned_core,
            fifo_priority: outcome.fifo_priority,
            memory_locked: outcome.memory_locked,
            warnings: outcome
                .warnings
                .iter()
                .cloned()
                .chain(extra_warnings)
                .collect(),
        }
    }

    /// Appends this report to `run_dir/setup/<process>.jsonl`.
    pub fn append(&self, run_dir: &Path) -> std::io::Result<()> {
        let dir = setup_dir(run_dir);
        std::fs::create_dir_all(&dir)?;
        let line = serde_json::to_string(self).map_err(std::io::Error::other)?;
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.join(format!("{}.jsonl", self.process)))?;
        // One write per line: a restarted process's line does not interleave.
        file.write_all(format!("{line}\n").as_bytes())
    }
}

/// `run_dir/setup`.
pub fn setup_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("setup")
}

/// `run_dir/setup/devices.txt`: one line per device as the process that opened it set it
/// up (which device was selected, its trigger, the rate it took, the scale used).
pub fn devices_file(run_dir: &Path) -> PathBuf {
    setup_dir(run_dir).join("devices.txt")
}

/// Appends `lines` to [`devices_file`] (a restarted acquisition appends its own).
pub fn append_device_lines(run_dir: &Path, lines: &[String]) -> std::io::Result<()> {
    std::fs::create_dir_all(setup_dir(run_dir))?;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(devices_file(run_dir))?;
    let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
    file.write_all(text.as_bytes())
}

/// The device lines of the run, each once (none without devices).
pub fn read_device_lines(run_dir: &Path) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for line in std::fs::read_to_string(devices_file(run_dir))
        .unwrap_or_default()
        .lines()
    {
        if !line.trim().is_empty() && !out.iter().any(|l| l == line) {
            out.push(line.to_string());
        }
    }
    out
}

/// Every setup report of the run, by process file then start order; a line that does not
/// parse is returned as a problem naming the file and line (a process killed mid-write).
pub fn read_setup_reports(run_dir: &Path) -> (Vec<SetupReport>, Vec<String>) {
    let mut reports = Vec::new();
    let mut problems = Vec::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(setup_dir(run_dir))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    files.sort();
    for path in files {
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) => {
                problems.push(format!("{}: {e}", path.display()));
                continue;
            }
        };
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            match serde_json::from_str(line) {
                Ok(report) => reports.push(report),
                Err(e) => problems.push(format!("{} line {}: {e}", path.display(), i + 1)),
            }
        }
    }
    (reports, problems)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::RtRequest;

    #[test]
    fn reports_round_trip_one_line_per_start() {
        let dir = std::env::temp_dir().join(format!("dimu-setup-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let request = RtRequest {
            core: Some(1),
            fifo_priority: Some(70),
            lock_memory: true,
        };
        let outcome = RtOutcome {
            pinned_core: Some(1),
            fifo_priority: None,
            memory_locked: true,
            warnings: vec!["SCHED_FIFO priority 70 not permitted (EPERM)".into()],
        };
        let first = SetupReport::new("filter", &request, &outcome, vec!["throttled".into()]);
        first.append(&dir).unwrap();
        let second = SetupReport::new("filter", &request, &RtOutcome::default(), vec![]);
        second.append(&dir).unwrap();
        std::fs::write(setup_dir(&dir).join("motor.jsonl"), "{not json\n").unwrap();
        let (reports, problems) = read_setup_reports(&dir);
        assert_eq!(reports, vec![first.clone(), second]);
        assert_eq!(first.warnings.len(), 2);
        assert_eq!(problems.len(), 1);
        assert!(problems[0].contains("motor.jsonl line 1"), "{problems:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
