//! Waiting for data on several topics at once.
//!
//! In [`WakeMode::Event`] the thread sleeps in an iceoryx2 [`WaitSet`] (epoll on Linux) on the
//! event listeners of the attached subscribers and costs no CPU while idle. In
//! [`WakeMode::BusyPoll`] it spins on the subscribers' queues instead, trading a whole core for
//! the lowest wake-up latency. Both modes report SIGINT/SIGTERM as [`WaitOutcome::Terminate`].
//!
//! ```no_run
//! # use core::time::Duration;
//! # use dimu_runtime::ipc::*;
//! # #[repr(C)] #[derive(Debug, Clone, Copy, ZeroCopySend)] #[type_name("doc_imu_v1")]
//! # struct Imu { header: Header }
//! # impl Message for Imu {
//! #     fn header(&self) -> &Header { &self.header }
//! #     fn header_mut(&mut self) -> &mut Header { &mut self.header }
//! # }
//! # fn main() -> Result<(), IpcError> {
//! let node = IpcNode::new("filter", ServiceNames::new("dimu/run-1")?)?;
//! let imu_a = TopicSubscriber::<Imu>::new(&node, "imu_a", &TopicQos::default())?;
//! let imu_b = TopicSubscriber::<Imu>::new(&node, "imu_b", &TopicQos::default())?;
//!
//! let waiter = Waiter::new(&node, WakeMode::Event)?;
//! let inputs = waiter.attach(&[&imu_a, &imu_b])?;
//! loop {
//!     match inputs.wait(Duration::from_millis(100))? {
//!         WaitOutcome::Ready => {
//!             while let Some(sample) = imu_a.take()? { /* … */ }
//!             while let Some(sample) = imu_b.take()? { /* … */ }
//!         }
//!         WaitOutcome::Timeout => { /* no input for 100 ms */ }
//!         WaitOutcome::Terminate => break,
//!     }
//! }
//! # Ok(())
//! # }
//! ```

use core::fmt;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, WaitSet, WaitSetBuilder, WaitSetGuard};
use iceoryx2::waitset::WaitSetRunResult;

use super::{IpcError, IpcNode, Message, Svc, TopicSubscriber, termination};

/// How a [`Waiter`] waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WakeMode {
    /// Sleep until a publisher's event wakes the thread (no CPU while idle).
    #[default]
    Event,
    /// Spin on the subscriber queues (lowest latency, one busy core).
    BusyPoll,
}

/// Why [`Attached::wait`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub enum WaitOutcome {
    /// At least one attached subscriber has a sample: drain them with `take`.
    Ready,
    /// The timeout passed without data.
    Timeout,
    /// SIGINT or SIGTERM was received: shut down. Every later wait reports this too.
    Terminate,
}

/// Something a [`Waiter`] can wait on; implemented by every [`TopicSubscriber`].
///
/// Sealed: the methods are internal to this crate.
pub trait WakeSource: sealed::WakeSourceImpl {}

impl<T: Message> WakeSource for TopicSubscriber<T> {}

mod sealed {
    use super::*;

    pub trait WakeSourceImpl {
        fn listener(&self) -> &Listener<Svc>;
        fn has_pending(&self) -> Result<bool, IpcError>;
        fn drain_wakeups(&self) -> Result<(), IpcError>;
        fn service_name(&self) -> &str;
    }

    impl<T: Message> WakeSourceImpl for TopicSubscriber<T> {
        fn listener(&self) -> &Listener<Svc> {
            TopicSubscriber::listener(self)
        }
        fn has_pending(&self) -> Result<bool, IpcError> {
            TopicSubscriber::has_pending(self)
        }
        fn drain_wakeups(&self) -> Result<(), IpcError> {
            TopicSubscriber::drain_wakeups(self)
        }
        fn service_name(&self) -> &str {
            TopicSubscriber::service_name(self)
        }
    }
}

/// Owns the iceoryx2 [`WaitSet`] of one thread.
///
/// Waiting happens through the [`Attached`] set returned by [`attach`](Self::attach); the split
/// exists because iceoryx2's attachment guards borrow both the wait set and the subscribers.
#[derive(Debug)]
pub struct Waiter<'n> {
    node: &'n IpcNode,
    mode: WakeMode,
    waitset: WaitSet<Svc>,
}

impl<'n> Waiter<'n> {
    /// A waiter for `node`'s subscribers.
    pub fn new(node: &'n IpcNode, mode: WakeMode) -> Result<Self, IpcError> {
        let waitset = WaitSetBuilder::new()
            .create::<Svc>()
            .map_err(|e| IpcError::Wait {
                action: "create",
                source: Box::new(e),
            })?;
        Ok(Self {
            node,
            mode,
            waitset,
        })
    }

    /// The mode chosen at creation.
    pub fn mode(&self) -> WakeMode {
        self.mode
    }

    /// Attaches `sources` (at least one); wait on them with [`Attached::wait`].
    ///
    /// In busy-poll mode nothing is registered with the wait set: the subscribers' wake-up
    /// events are then never drained, which keeps the publishers' notify to a flag flip.
    pub fn attach<'w, 's>(
        &'w self,
        sources: &[&'s dyn WakeSource],
    ) -> Result<Attached<'w, 's>, IpcError> {
        if sources.is_empty() {
            return Err(IpcError::Wait {
                action: "attach to",
                source: "no subscriber given".into(),
            });
        }
        let mut guards = Vec::new();
        if self.mode == WakeMode::Event {
            for source in sources {
                let guard = self
                    .waitset
                    .attach_notification(source.listener())
                    .map_err(|e| IpcError::Wait {
                        action: "attach to",
                        source: Box::new(e),
                    })?;
                guards.push(guard);
            }
        }
        Ok(Attached {
            waiter: self,
            sources: sources.to_vec(),
            guards,
        })
    }
}

/// Subscribers attached to a [`Waiter`]; detached again when dropped.
pub struct Attached<'w, 's> {
    waiter: &'w Waiter<'w>,
    sources: Vec<&'s dyn WakeSource>,
    /// One per source in event mode, none in busy-poll mode.
    guards: Vec<WaitSetGuard<'w, 's, Svc>>,
}

impl fmt::Debug for Attached<'_, '_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Attached")
            .field("mode", &self.waiter.mode)
            .field(
                "sources",
                &self
                    .sources
                    .iter()
                    .map(|s| s.service_name())
                    .collect::<Vec<_>>(),
            )
            .finish()
    }
}

/// Busy-poll mode checks the clock and the signal state once per this many spins.
const SPINS_PER_CHECK: u32 = 64;

impl Attached<'_, '_> {
    /// Blocks until an attached subscriber has a sample, `timeout` passed, or termination was
    /// requested. `Duration::MAX` waits forever (but see below).
    ///
    /// Returns [`WaitOutcome::Ready`] at once if a sample is already queued, so draining only
    /// part of the queues before waiting again loses nothing.
    ///
    /// A signal that arrives in the instant between iceoryx2's signal check and the start of the
    /// sleep is only noticed when the sleep ends, so use finite timeouts (e.g. 100 ms) to bound
    /// the shutdown delay.
    pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        match self.waiter.mode {
            WakeMode::Event => self.wait_for_event(timeout),
            WakeMode::BusyPoll => self.spin(timeout),
        }
    }

    fn wait_for_event(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        let deadline = Instant::now().checked_add(timeout);
        let mut slept = false;
        loop {
            if termination::is_latched() {
                return Ok(WaitOutcome::Terminate);
            }
            if self.any_pending()? {
                return Ok(WaitOutcome::Ready);
            }
            let remaining = deadline.map_or(Duration::MAX, |d| {
                d.saturating_duration_since(Instant::now())
            });
            if slept && remaining.is_zero() {
                return Ok(WaitOutcome::Timeout);
            }
            slept = true;

            let mut drain_error = None;
            let result = self.waiter.waitset.wait_and_process_once_with_timeout(
                |id| {
                    for (guard, source) in self.guards.iter().zip(&self.sources) {
                        if id.has_event_from(guard)
                            && let Err(e) = source.drain_wakeups()
                        {
                            drain_error.get_or_insert(e);
                        }
                    }
                    CallbackProgression::Continue
                },
                remaining,
            );
            if let Some(e) = drain_error {
                return Err(e);
            }
            match result {
                Ok(WaitSetRunResult::TerminationRequest) => {
                    termination::latch();
                    return Ok(WaitOutcome::Terminate);
                }
                // EINTR from some signal: go round again. If it was SIGINT/SIGTERM, the wait
                // set's own signal check at the start of the next call reports it.
                Ok(WaitSetRunResult::Interrupt)
                | Ok(WaitSetRunResult::AllEventsHandled)
                | Ok(WaitSetRunResult::StopRequest) => {}
                Err(e) => {
                    return Err(IpcError::Wait {
                        action: "wait on",
                        source: Box::new(e),
                    });
                }
            }
        }
    }

    fn spin(&self, timeout: Duration) -> Result<WaitOutcome, IpcError> {
        let start = Instant::now();
        let mut spins: u32 = 0;
        loop {
            if self.any_pending()? {
                return Ok(WaitOutcome::Ready);
            }
            if spins.is_multiple_of(SPINS_PER_CHECK) {
                if termination::poll(self.waiter.node.inner()) {
                    return Ok(WaitOutcome::Terminate);
                }
                if start.elapsed() >= timeout {
                    return Ok(WaitOutcome::Timeout);
                }
            }
            spins = spins.wrapping_add(1);
            core::hint::spin_loop();
        }
    }

    fn any_pending(&self) -> Result<bool, IpcError> {
        for source in &self.sources {
            if source.has_pending()? {
                return Ok(true);
            }
        }
        Ok(false)
    }
}
