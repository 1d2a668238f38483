//! One iceoryx2 node per process (or per thread that owns ports).

use iceoryx2::prelude::{Node, NodeBuilder, NodeName};

use super::{IpcError, ServiceNames, Svc, termination};

/// A process's membership in the IPC system: an iceoryx2 [`Node`] plus the run's
/// [`ServiceNames`].
///
/// The node owns the bookkeeping files that let other processes detect this one as dead and
/// clean up after it (see [`cleanup_dead_nodes`](super::cleanup_dead_nodes)); with the default
/// iceoryx2 config, creating and dropping a node also cleans up after dead nodes.
///
/// Ports ([`TopicPublisher`](super::TopicPublisher), [`TopicSubscriber`](super::TopicSubscriber))
/// keep what they need of the node alive themselves, so they may outlive this value.
/// They use the single-threaded `ipc::Service` flavour: create them on the thread that uses them.
#[derive(Debug)]
pub struct IpcNode {
    node: Node<Svc>,
    names: ServiceNames,
}

impl IpcNode {
    /// Creates the node `name` (shown by iceoryx2 tools; need not be unique) for the run
    /// described by `names`.
    ///
    /// Also installs iceoryx2's SIGINT/SIGTERM handlers right away, so that from here on a
    /// Ctrl-C or `kill` is reported by [`Waiter`](super::Waiter) and
    /// [`IpcNode::termination_requested`] instead of killing the process before it could drop
    /// its ports.
    pub fn new(name: &str, names: ServiceNames) -> Result<Self, IpcError> {
        let node_name = NodeName::new(name).map_err(|e| IpcError::InvalidName {
            name: name.to_owned(),
            reason: e.to_string(),
        })?;
        let config = names.iceoryx_config()?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<Svc>()
            .map_err(|e| IpcError::Node {
                node: name.to_owned(),
                source: Box::new(e),
            })?;
        termination::poll(&node);
        Ok(Self { node, names })
    }

    /// The run's service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// True once SIGINT or SIGTERM was received by this process (sticky).
    ///
    /// Cheap (no system call): a loop that does not wait through a
    /// [`Waiter`](super::Waiter) can call it every iteration.
    pub fn termination_requested(&self) -> bool {
        termination::poll(&self.node)
    }

    pub(crate) fn inner(&self) -> &Node<Svc> {
        &self.node
    }
}
