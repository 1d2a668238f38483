//! Removing what crashed processes left behind.
//!
//! A process that exits normally drops its ports and node, and iceoryx2 removes their files and
//! shared memory (a service disappears with its last user). A process that is killed leaves
//! them behind: its node is then *dead* (iceoryx2 notices that the node's monitor lock is no
//! longer held) and another process must remove the stale resources. iceoryx2 already does this
//! whenever a node is created or dropped; [`cleanup_dead_nodes`] does it explicitly, without
//! creating a node, for the launcher to call before and after a run.

use core::time::Duration;

use iceoryx2::prelude::{CallbackProgression, Node, NodeState};

use super::{IpcError, ServiceNames, Svc};

/// How long to wait for another process that is cleaning up the same dead node.
const CLEANUP_TIMEOUT: Duration = Duration::from_millis(500);

/// What [`cleanup_dead_nodes`] found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Nodes whose processes are still running (of any run on this machine).
    pub alive: usize,
    /// Dead nodes whose resources were removed.
    pub cleaned: usize,
    /// Dead nodes whose resources could not be removed (e.g. another user's, or an iceoryx2
    /// version mismatch).
    pub failed: usize,
    /// Nodes that could not be inspected (missing permissions or inconsistent state).
    pub inaccessible: usize,
}

/// Removes the stale resources of every dead iceoryx2 node of the run `names`.
///
/// Safe to call while the run is active: only nodes whose process is gone are touched.
pub fn cleanup_dead_nodes(names: &ServiceNames) -> Result<CleanupReport, IpcError> {
    let mut report = CleanupReport::default();
    let config = names.iceoryx_config()?;
    Node::<Svc>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => report.alive += 1,
            NodeState::Dead(node) => match node.blocking_remove_stale_resources(CLEANUP_TIMEOUT) {
                Ok(()) => report.cleaned += 1,
                Err(_) => report.failed += 1,
            },
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => report.inaccessible += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Cleanup {
        source: Box::new(e),
    })?;
    Ok(report)
}

/// Removes every file the run `names` left in `/dev/shm` and under iceoryx2's root folder,
/// and returns how many there were. Call it only when no process of the run is left.
pub fn remove_run_files(names: &ServiceNames) -> std::io::Result<usize> {
    let prefix = names.file_prefix();
    let config = names.iceoryx_config().map_err(std::io::Error::other)?;
    let root = std::path::PathBuf::from(config.global.root_path().to_string());
    let mut removed = 0;
    for dir in [
        std::path::PathBuf::from("/dev/shm"),
        root.join("nodes"),
        root.join("services"),
        root,
    ] {
        removed += remove_prefixed(&dir, &prefix)?;
    }
    Ok(removed)
}

/// Files (and folders) directly in `dir` whose names start with `prefix`, recursively removed.
pub fn leftover_run_files(names: &ServiceNames) -> Vec<std::path::PathBuf> {
    let prefix = names.file_prefix();
    let root = names
        .iceoryx_config()
        .map(|c| std::path::PathBuf::from(c.global.root_path().to_string()))
        .unwrap_or_else(|_| "/tmp/iceoryx2".into());
    [
        std::path::PathBuf::from("/dev/shm"),
        root.join("nodes"),
        root.join("services"),
        root,
    ]
    .iter()
    .filter_map(|dir| std::fs::read_dir(dir).ok())
    .flatten()
    .flatten()
    .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
    .map(|e| e.path())
    .collect()
}

fn remove_prefixed(dir: &std::path::Path, prefix: &str) -> std::io::Result<usize> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        if !entry.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let path = entry.path();
        if path.is_dir() {
            std::fs::remove_dir_all(&path)?
        } else {
            std::fs::remove_file(&path)?
        }
        removed += 1;
    }
    Ok(removed)
}

/// Removes the run's files when dropped: hold one for the lifetime of a run (or a test) and
/// declare it before the run's nodes, so that it is dropped after them.
#[derive(Debug)]
pub struct RunFiles {
    names: ServiceNames,
}

impl RunFiles {
    pub fn new(names: &ServiceNames) -> RunFiles {
        RunFiles {
            names: names.clone(),
        }
    }
}

impl Drop for RunFiles {
    fn drop(&mut self) {
        let _ = cleanup_dead_nodes(&self.names);
        let _ = remove_run_files(&self.names);
    }
}
