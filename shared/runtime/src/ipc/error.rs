//! The one error type of the IPC layer.
//!
//! iceoryx2 has a separate error enum for almost every call. Callers of this layer only need to
//! know *what* failed and *on which service*, so every variant carries that context and keeps the
//! original iceoryx2 error as its [`source`](std::error::Error::source) for the details.
//! Errors are built only on the failure path, so the allocations they make never touch the
//! steady-state publish/receive path.

/// The boxed iceoryx2 error kept as the source of an [`IpcError`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Everything that can go wrong in the IPC layer.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// A prefix, topic or node name is not usable as an iceoryx2 name.
    #[error("invalid IPC name {name:?}: {reason}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// Why it was rejected.
        reason: String,
    },

    /// The requested quality of service is inconsistent.
    #[error("invalid QoS for service {service:?}: {reason}")]
    InvalidQos {
        /// Full service name.
        service: String,
        /// What is inconsistent.
        reason: &'static str,
    },

    /// The iceoryx2 node of this process could not be created.
    #[error("failed to create iceoryx2 node {node:?}")]
    Node {
        /// Node name.
        node: String,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// A service could not be opened or created (often: the other side uses another QoS or
    /// message type under the same name).
    #[error("failed to open or create {pattern} service {service:?}")]
    Service {
        /// Full service name.
        service: String,
        /// `"publish-subscribe"` or `"event"`.
        pattern: &'static str,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// A publisher, subscriber, notifier or listener port could not be created.
    #[error("failed to create {port} on service {service:?}")]
    Port {
        /// Full service name.
        service: String,
        /// `"publisher"`, `"subscriber"`, `"notifier"` or `"listener"`.
        port: &'static str,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// No shared-memory sample could be loaned for publishing.
    #[error("failed to loan a sample on service {service:?}")]
    Loan {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// A loaned sample could not be delivered.
    #[error("failed to send a sample on service {service:?}")]
    Send {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// The wake-up event after a send could not be emitted.
    #[error("failed to notify the listeners of service {service:?}")]
    Notify {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// Receiving a sample or draining wake-up events failed.
    #[error("failed to receive on service {service:?}")]
    Receive {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// The WaitSet could not be created, attached to or waited on.
    #[error("failed to {action} the wait set")]
    Wait {
        /// `"create"`, `"attach to"` or `"wait on"`.
        action: &'static str,
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// Listing nodes or removing the stale resources of dead nodes failed.
    #[error("failed to clean up the resources of dead iceoryx2 nodes")]
    Cleanup {
        /// The iceoryx2 error.
        #[source]
        source: BoxError,
    },

    /// The folder of the run's iceoryx2 files is not private to this user
    /// ([`super::ensure_private_dir`]).
    #[error("the IPC folder {} {reason}", path.display())]
    UnsafeIpcDir {
        path: std::path::PathBuf,
        reason: String,
    },

    /// The run's iceoryx2 configuration file for iceoryx2's tools could not be written or read.
    #[error("the iceoryx2 configuration file {}: {reason}", path.display())]
    ToolConfig {
        path: std::path::PathBuf,
        reason: String,
    },
}

impl IpcError {
    /// The full service name the error happened on, if it happened on one.
    pub fn service(&self) -> Option<&str> {
        match self {
            IpcError::InvalidQos { service, .. }
            | IpcError::Service { service, .. }
            | IpcError::Port { service, .. }
            | IpcError::Loan { service, .. }
            | IpcError::Send { service, .. }
            | IpcError::Notify { service, .. }
            | IpcError::Receive { service, .. } => Some(service),
            IpcError::InvalidName { .. }
            | IpcError::Node { .. }
            | IpcError::Wait { .. }
            | IpcError::Cleanup { .. }
            | IpcError::UnsafeIpcDir { .. }
            | IpcError::ToolConfig { .. } => None,
        }
    }
}
