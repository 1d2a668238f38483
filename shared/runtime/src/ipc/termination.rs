//! Process-wide memory of a termination request (SIGINT / SIGTERM).
//!
//! iceoryx2 installs its own handlers for SIGINT, SIGTERM and a few other non-fatal signals the
//! first time anything asks it whether termination was requested. The handler only records the
//! *last* signal, and asking iceoryx2 about it *consumes* it: only the first caller in the
//! process is told. A process may wait in several places (or threads), so once any of them sees
//! the request it is latched here and every later wait in the process reports it too.

use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::Node;

use super::Svc;

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Records that termination was requested.
pub(crate) fn latch() {
    REQUESTED.store(true, Ordering::Release);
}

/// True once termination was latched in this process.
pub(crate) fn is_latched() -> bool {
    REQUESTED.load(Ordering::Acquire)
}

/// Asks iceoryx2 whether SIGINT/SIGTERM arrived (latching the answer) without sleeping.
///
/// `Node::wait(Duration::ZERO)` checks iceoryx2's signal state and returns without a system call
/// for a zero duration. The first call also installs iceoryx2's signal handlers.
pub(crate) fn poll(node: &Node<Svc>) -> bool {
    if is_latched() {
        return true;
    }
    match node.wait(core::time::Duration::ZERO) {
        Err(NodeWaitFailure::TerminationRequest) => {
            latch();
            true
        }
        // `Interrupt` means "a system call saw EINTR" (any signal); it cannot even happen for a
        // zero sleep. A real SIGINT/SIGTERM is reported as `TerminationRequest`.
        Ok(()) | Err(NodeWaitFailure::Interrupt) => false,
    }
}
