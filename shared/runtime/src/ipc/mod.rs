//! Shared-memory IPC helpers over iceoryx2.
//!
//! The pipeline processes exchange fixed-size `#[repr(C)]` messages, each starting with a
//! [`Header`], through iceoryx2 shared memory:
//!
//! * [`IpcNode`]: a process's (or thread's) membership, with the run's [`ServiceNames`]
//!   (every service is `"{prefix}/{topic}"`, so runs and tests never see each other).
//! * [`TopicPublisher`] / [`TopicSubscriber`]: the two ends of one typed topic, with the
//!   [`TopicQos`] every participant of the topic shares. Zero copy: a producer writes its
//!   message into a [`Loan`]ed slot and sends it; a consumer reads the [`Received`] sample in
//!   place. The copying calls (`send_copy`, `take_copy`, `to_owned_copy`) are for the control
//!   plane and for consumers that keep a message, and [`copied_bytes`] counts what they copy.
//! * [`Waiter`]: sleeps until any of several subscribers has data ([`WakeMode::Event`]) or spins
//!   on them ([`WakeMode::BusyPoll`]), and reports SIGINT/SIGTERM as [`WaitOutcome::Terminate`].
//! * [`cleanup_dead_nodes`]: removes what killed processes left in `/dev/shm` and
//!   the run's private IPC folder ([`default_ipc_dir`]).
//!
//! Messages implement [`Message`]; derive [`ZeroCopySend`] (re-exported here, so processes need
//! no direct iceoryx2 dependency) with `#[repr(C)]` and a versioned `#[type_name("...")]`.

mod cleanup;
mod error;
mod header;
mod message;
mod naming;
mod node;
mod private_dir;
mod qos;
mod termination;
mod tool_config;
mod topic;
mod wait;

pub use cleanup::{
    CleanupReport, RunFiles, StaleSweep, cleanup_dead_nodes, leftover_run_files, pid_running,
    remove_run_files, remove_stale_runs, restrict_run_files, sweep_stale_runs,
};
pub use error::{BoxError, IpcError};
pub use header::{Header, monotonic_now_ns};
pub use message::{Message, registered_type_name};
pub use naming::{ServiceNames, owner_of_file};
pub use node::IpcNode;
pub use private_dir::{IPC_DIR_ENV, default_ipc_dir, ensure_private_dir};
pub use qos::TopicQos;
pub use tool_config::{TOOL_CONFIG_FILE, services_seen_through, write_tool_config};
pub use topic::{CopiedBytes, Loan, Received, TopicPublisher, TopicSubscriber, copied_bytes};
pub use wait::{Attached, WaitOutcome, Waiter, WakeMode, WakeSource};

/// Derive macro and trait for types that may live in shared memory.
pub use iceoryx2::prelude::ZeroCopySend;

/// The iceoryx2 service flavour used throughout: inter-process, single-threaded ports.
type Svc = iceoryx2::service::ipc::Service;
