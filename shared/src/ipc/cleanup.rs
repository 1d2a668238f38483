//! Removing what crashed processes left behind.
//!
//! A process that exits normally drops its ports and node, and iceoryx2 removes their files and
//! shared memory (a service disappears with its last user). A process that is killed leaves
//! them behind: its node is then *dead* (iceoryx2 notices that the node's monitor lock is no
//! longer held) and another process must remove the stale resources. iceoryx2 already does this
//! whenever a node is created or dropped; [`cleanup_dead_nodes`] does it explicitly, without
//! creating a node, for the launcher to call before and after a run.

use core::time::Duration;

use iceoryx2::prelude::{CallbackProgression, Config, Node, NodeState};

use super::{IpcError, Svc};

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

/// Removes the stale resources of every dead iceoryx2 node on the machine (in the
/// process-global iceoryx2 config: default root `/tmp/iceoryx2`, shared memory `/dev/shm/iox2_*`).
///
/// Safe to call while other runs are active: only nodes whose process is gone are touched.
pub fn cleanup_dead_nodes() -> Result<CleanupReport, IpcError> {
    let mut report = CleanupReport::default();
    Node::<Svc>::list(Config::global_config(), |state| {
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
