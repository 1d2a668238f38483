//! Removing what crashed processes left behind.
//!
//! A process that exits normally drops its ports and node, and iceoryx2 removes their files and
//! shared memory (a service disappears with its last user). A process that is killed leaves
//! them behind: its node is then *dead* (iceoryx2 notices that the node's monitor lock is no
//! longer held) and another process must remove the stale resources. iceoryx2 already does this
//! whenever a node is created or dropped; [`cleanup_dead_nodes`] does it explicitly, without
//! creating a node, for the launcher to call before and after a run.

use core::time::Duration;
use std::path::{Path, PathBuf};

use iceoryx2::prelude::{CallbackProgression, FileName, Node, NodeState, SemanticString};

use super::naming::owner_of_file;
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
    for dir in run_file_dirs(&root) {
        removed += remove_prefixed(&dir, &prefix)?;
    }
    Ok(removed)
}

/// Where iceoryx2 puts a run's files: `/dev/shm` and its root folder (`root`, with `nodes/`
/// and `services/`).
fn run_file_dirs(root: &Path) -> [PathBuf; 4] {
    [
        PathBuf::from("/dev/shm"),
        root.join("nodes"),
        root.join("services"),
        root.to_path_buf(),
    ]
}

/// What [`remove_stale_runs`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StaleSweep {
    /// `(file prefix, owner pid)` of every dead run whose files were removed.
    pub removed_runs: Vec<(String, u32)>,
    /// Files and folders removed.
    pub removed_files: usize,
    /// Runs whose owner is gone but one of whose processes still runs: left alone.
    pub still_in_use: Vec<(String, u32)>,
    /// What could not be removed, with the reason.
    pub problems: Vec<String>,
}

/// Removes what the runs of killed launchers left (the 16-byte node counter that iceoryx2
/// never deletes, and whatever a killed process could not): every file of an owned run
/// ([`ServiceNames::owner_pid`]) whose owner pid is no longer running and none of whose
/// iceoryx2 nodes is alive. A run without an owner in its name is never touched.
pub fn remove_stale_runs() -> StaleSweep {
    let ipc_dir = super::private_dir::default_ipc_dir();
    if let Err(e) = super::private_dir::ensure_private_dir(&ipc_dir) {
        return StaleSweep {
            problems: vec![e.to_string()],
            ..StaleSweep::default()
        };
    }
    let root = PathBuf::from(super::private_dir::iceoryx_root(&ipc_dir));
    let dirs = run_file_dirs(&root);
    sweep_stale_runs(&dirs, &pid_running, &|prefix| {
        live_nodes_of(prefix).unwrap_or(true)
    })
}

/// [`remove_stale_runs`] over `dirs`, with the pid check and the live-node check given
/// (so that a test can feed a folder of fake files).
pub fn sweep_stale_runs(
    dirs: &[PathBuf],
    running: &dyn Fn(u32) -> bool,
    has_live_nodes: &dyn Fn(&str) -> bool,
) -> StaleSweep {
    let mut owners: Vec<(String, u32)> = dirs
        .iter()
        .filter_map(|dir| std::fs::read_dir(dir).ok())
        .flatten()
        .flatten()
        .filter_map(|e| owner_of_file(&e.file_name().to_string_lossy()))
        .collect();
    owners.sort();
    owners.dedup();
    let mut sweep = StaleSweep::default();
    for (prefix, pid) in owners {
        if running(pid) {
            continue;
        }
        if has_live_nodes(&prefix) {
            sweep.still_in_use.push((prefix, pid));
            continue;
        }
        let mut removed = 0;
        for dir in dirs {
            match remove_prefixed(dir, &prefix) {
                Ok(n) => removed += n,
                Err(e) => sweep
                    .problems
                    .push(format!("removing {prefix}* in {}: {e}", dir.display())),
            }
        }
        sweep.removed_files += removed;
        sweep.removed_runs.push((prefix, pid));
    }
    sweep
}

/// Whether process `pid` exists (`kill(pid, 0)`: no such process is `ESRCH`; another
/// user's process answers `EPERM` and counts as running).
pub fn pid_running(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists; nothing is delivered.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// Whether the run with iceoryx2 file prefix `prefix` has a live node; the dead ones are
/// cleaned up by iceoryx2 on the way.
fn live_nodes_of(prefix: &str) -> Result<bool, IpcError> {
    // A run of this user's folder with the file prefix `prefix`.
    let mut config = ServiceNames::new("dimu/sweep")?.iceoryx_config()?;
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| IpcError::InvalidName {
        name: prefix.to_owned(),
        reason: format!("{e:?}"),
    })?;
    let mut alive = false;
    Node::<Svc>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => alive = true,
            NodeState::Dead(node) => {
                let _ = node.blocking_remove_stale_resources(CLEANUP_TIMEOUT);
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Cleanup {
        source: Box::new(e),
    })?;
    Ok(alive)
}

/// Takes group and other permissions off the run's files in `/dev/shm` (iceoryx2 creates
/// its node counter with mode 0666, whatever the umask, and has no setting for it); every
/// process of a run is the same user, so owner access is all they need. Returns the files
/// changed.
pub fn restrict_run_files(names: &ServiceNames) -> std::io::Result<Vec<PathBuf>> {
    use std::os::unix::fs::PermissionsExt;
    let prefix = names.file_prefix();
    let mut changed = Vec::new();
    for entry in std::fs::read_dir("/dev/shm")?.flatten() {
        if !entry.file_name().to_string_lossy().starts_with(&prefix) {
            continue;
        }
        let path = entry.path();
        let Ok(metadata) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let mode = metadata.permissions().mode();
        if metadata.is_file() && mode & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & 0o700))?;
            changed.push(path);
        }
    }
    Ok(changed)
}

/// Files (and folders) directly in `dir` whose names start with `prefix`, recursively removed.
pub fn leftover_run_files(names: &ServiceNames) -> Vec<std::path::PathBuf> {
    let prefix = names.file_prefix();
    let root = std::path::PathBuf::from(super::private_dir::iceoryx_root(names.ipc_dir()));
    run_file_dirs(&root)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder standing in for `/dev/shm`: the leftovers of a dead run (owner pid gone),
    /// a live run's files, a dead owner whose child still has a live node, and files of no
    /// run. Only the dead run's go.
    #[test]
    fn only_dead_runs_are_swept() {
        let dir = std::env::temp_dir().join(format!("dimu-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("services")).unwrap();
        let dead = "dimu0123456789abp4000000001_";
        let live = "dimu0123456789abp4000000002_";
        let orphan = "dimuabcdef012345p4000000003_";
        let files = [
            format!("{dead}9204dd18_node.0_10_0.global_mgmt"),
            format!("{dead}0354a209_1029966.data"),
            format!("{live}9204dd18_node.0_10_0.global_mgmt"),
            format!("{orphan}9204dd18_node.0_10_0.global_mgmt"),
            "dimu0123456789ab_legacy.global_mgmt".to_string(),
            "sem.other".to_string(),
        ];
        for f in &files {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        std::fs::write(dir.join("services").join(format!("{dead}svc")), b"x").unwrap();
        let dirs = [dir.clone(), dir.join("services")];
        let sweep = sweep_stale_runs(&dirs, &|pid| pid == 4_000_000_002, &|prefix| {
            prefix == orphan
        });
        assert_eq!(sweep.removed_runs, vec![(dead.to_string(), 4_000_000_001)]);
        assert_eq!(sweep.removed_files, 3);
        assert_eq!(
            sweep.still_in_use,
            vec![(orphan.to_string(), 4_000_000_003)]
        );
        assert!(sweep.problems.is_empty(), "{:?}", sweep.problems);
        let mut left: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n != "services")
            .collect();
        left.sort();
        let mut expected: Vec<String> = files[2..].to_vec();
        expected.sort();
        assert_eq!(left, expected);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn this_process_runs_and_an_impossible_pid_does_not() {
        assert!(pid_running(std::process::id()));
        assert!(!pid_running(0));
        assert!(!pid_running(u32::MAX));
    }
}
