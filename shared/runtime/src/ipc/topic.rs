//! A typed topic: publisher and subscriber ends of one message stream.
//!
//! A topic is two iceoryx2 services under the same name: a publish-subscribe service that
//! carries the samples through shared memory, and an event service whose only job is to wake
//! subscribers that wait in a [`Waiter`](super::Waiter) instead of polling.

use core::cell::Cell;
use core::ops::{Deref, DerefMut};
use core::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::BackpressureStrategy;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::{IpcError, IpcNode, Message, Svc, TopicQos, monotonic_now_ns};

/// Sending end of a topic.
///
/// A producer [`loan`](Self::loan)s a slot in shared memory, writes its message there and
/// [`send`](Self::send)s it, which notifies the waiting subscribers; that never blocks on a
/// slow or dead subscriber and, after setup, never allocates.
#[derive(Debug)]
pub struct TopicPublisher<T: Message> {
    service: String,
    publisher: Publisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
    next_sequence: u64,
}

impl<T: Message> TopicPublisher<T> {
    /// Opens (or creates) `topic` of `node`'s run and adds a publisher to it.
    pub fn new(node: &IpcNode, topic: &str, qos: &TopicQos) -> Result<Self, IpcError> {
        let services = TopicServices::<T>::open(node, topic, qos)?;
        let service = services.name;
        let publisher = services
            .pubsub
            .publisher_builder()
            // Only matters if a service ever ran without safe overflow: drop, never block.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        let notifier = services
            .event
            .notifier_builder()
            .create()
            .map_err(|e| port_error(&service, "notifier", e))?;
        Ok(Self {
            service,
            publisher,
            notifier,
            next_sequence: 0,
        })
    }

    /// Loans a slot in the topic's shared memory, set to the message's default, for the
    /// producer to write its message in place and hand to [`send`](Self::send): nothing is
    /// copied on the way to the subscribers.
    pub fn loan(&self) -> Result<Loan<T>, IpcError>
    where
        T: Default,
    {
        let sample = self.publisher.loan().map_err(|e| IpcError::Loan {
            service: self.service.clone(),
            source: Box::new(e),
        })?;
        Ok(Loan { sample })
    }

    /// Sends a loaned slot to every subscriber and wakes the ones waiting; returns the
    /// `publish_time_ns` it stamped, for latency accounting.
    ///
    /// Stamps the message's [`Header`](super::Header): `sequence` (0, 1, 2, … per
    /// publisher) and `publish_time_ns`; `sample_time_ns` is left as given. A sequence
    /// number is used up even if sending fails, so a failed send shows up as a lost sample
    /// downstream.
    pub fn send(&mut self, mut loan: Loan<T>) -> Result<u64, IpcError> {
        let header = loan.header_mut();
        header.sequence = self.next_sequence;
        self.next_sequence += 1;
        let publish_time_ns = monotonic_now_ns();
        header.publish_time_ns = publish_time_ns;
        loan.sample.send().map_err(|e| IpcError::Send {
            service: self.service.clone(),
            source: Box::new(e),
        })?;
        // Cheap when the subscribers have not drained their last wake-up yet: iceoryx2 then
        // only flips a flag in shared memory instead of writing to the socket.
        self.notifier.notify().map_err(|e| IpcError::Notify {
            service: self.service.clone(),
            source: Box::new(e),
        })?;
        Ok(publish_time_ns)
    }

    /// Publishes a copy of `value` (loans a slot, copies `value` into it, sends it), as
    /// [`send`](Self::send) does: for the control plane's small messages and for samples a
    /// fault held back. The copy is counted in [`copied_bytes`].
    pub fn send_copy(&mut self, value: T) -> Result<u64, IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| IpcError::Loan {
            service: self.service.clone(),
            source: Box::new(e),
        })?;
        COPIED_IN.fetch_add(size_of::<T>() as u64, Ordering::Relaxed);
        self.send(Loan {
            sample: sample.write_payload(value),
        })
    }

    /// Number of messages sent so far (the next sequence number).
    pub fn published(&self) -> u64 {
        self.next_sequence
    }

    /// Full service name (`"{prefix}/{topic}"`).
    pub fn service_name(&self) -> &str {
        &self.service
    }
}

/// Receiving end of a topic.
///
/// Poll it with [`take`](Self::take), either after a [`Waiter`](super::Waiter) woke up
/// or in a busy loop. It counts samples that never arrived (overwritten in a full queue, or
/// failed sends) from gaps in [`Header::sequence`](super::Header::sequence); this assumes one
/// publisher per topic, which is how the pipeline is built.
#[derive(Debug)]
pub struct TopicSubscriber<T: Message> {
    service: String,
    subscriber: Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
    sequence: Cell<SequenceTracker>,
}

impl<T: Message> TopicSubscriber<T> {
    /// Opens (or creates) `topic` of `node`'s run and adds a subscriber with a queue of
    /// `qos.subscriber_buffer` samples to it.
    ///
    /// The subscriber only receives samples published after it was created (plus up to
    /// `qos.history` older ones).
    pub fn new(node: &IpcNode, topic: &str, qos: &TopicQos) -> Result<Self, IpcError> {
        let services = TopicServices::<T>::open(node, topic, qos)?;
        let service = services.name;
        let subscriber = services
            .pubsub
            .subscriber_builder()
            .buffer_size(qos.subscriber_buffer)
            .history_request(qos.history)
            .create()
            .map_err(|e| port_error(&service, "subscriber", e))?;
        let listener = services
            .event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&service, "listener", e))?;
        Ok(Self {
            service,
            subscriber,
            listener,
            sequence: Cell::new(SequenceTracker::default()),
        })
    }

    /// Takes the oldest queued sample, if any, in place: the consumer reads it in shared
    /// memory, and the slot goes back to the publisher when the [`Received`] is dropped.
    pub fn take(&self) -> Result<Option<Received<T>>, IpcError> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| self.receive_error(e))?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let mut sequence = self.sequence.get();
        sequence.observe(sample.payload().header().sequence);
        self.sequence.set(sequence);
        Ok(Some(Received { sample }))
    }

    /// Takes the oldest queued sample, if any, as a copy (the slot is released at once): for
    /// the control plane's small messages. The copy is counted in [`copied_bytes`].
    pub fn take_copy(&self) -> Result<Option<T>, IpcError> {
        Ok(self.take()?.map(|received| received.to_owned_copy()))
    }

    /// Samples taken so far.
    pub fn received_samples(&self) -> u64 {
        self.sequence.get().received
    }

    /// Samples that were published after the first one this subscriber took but never reached
    /// it. A publisher restart (sequence going back) is not counted as loss.
    pub fn lost_samples(&self) -> u64 {
        self.sequence.get().lost
    }

    /// Full service name (`"{prefix}/{topic}"`).
    pub fn service_name(&self) -> &str {
        &self.service
    }

    /// True if [`take`](Self::take) would return a sample.
    pub(crate) fn has_pending(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| self.receive_error(e))
    }

    /// Consumes the pending wake-up notifications so the listener stops being ready.
    pub(crate) fn drain_wakeups(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| self.receive_error(e))
    }

    pub(crate) fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }

    fn receive_error(&self, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
        IpcError::Receive {
            service: self.service.clone(),
            source: Box::new(e),
        }
    }
}

/// A slot loaned from a topic's shared memory ([`TopicPublisher::loan`]): the message,
/// written in place. Dropped unsent, the slot goes back to the publisher.
#[derive(Debug)]
pub struct Loan<T: Message> {
    sample: SampleMut<Svc, T, ()>,
}

impl<T: Message> Deref for Loan<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Message> DerefMut for Loan<T> {
    fn deref_mut(&mut self) -> &mut T {
        self.sample.payload_mut()
    }
}

impl<T: Message> Loan<T> {
    /// A copy of the message (counted in [`copied_bytes`]); the slot stays loaned.
    pub fn to_owned_copy(&self) -> T {
        COPIED_OUT.fetch_add(size_of::<T>() as u64, Ordering::Relaxed);
        **self
    }
}

/// A sample received in place ([`TopicSubscriber::take`]): the message as the publisher
/// wrote it, in shared memory, until this is dropped.
#[derive(Debug)]
pub struct Received<T: Message> {
    sample: Sample<Svc, T, ()>,
}

impl<T: Message> Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Message> Received<T> {
    /// A copy of the message, for a consumer that keeps it (counted in [`copied_bytes`]).
    pub fn to_owned_copy(&self) -> T {
        COPIED_OUT.fetch_add(size_of::<T>() as u64, Ordering::Relaxed);
        **self
    }
}

static COPIED_IN: AtomicU64 = AtomicU64::new(0);
static COPIED_OUT: AtomicU64 = AtomicU64::new(0);

/// Bytes this process copied into shared memory ([`TopicPublisher::send_copy`]) and out of
/// it (`to_owned_copy`, [`TopicSubscriber::take_copy`]) so far, every topic's ports
/// together: what zero copy is measured by. Writing a message in place into a
/// [`Loan`] and reading a [`Received`] in place copy nothing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CopiedBytes {
    pub into_shared_memory: u64,
    pub out_of_shared_memory: u64,
}

/// This process's [`CopiedBytes`] so far.
pub fn copied_bytes() -> CopiedBytes {
    CopiedBytes {
        into_shared_memory: COPIED_IN.load(Ordering::Relaxed),
        out_of_shared_memory: COPIED_OUT.load(Ordering::Relaxed),
    }
}

/// The two iceoryx2 services behind one topic.
struct TopicServices<T: Message> {
    name: String,
    pubsub: PubSubFactory<Svc, T, ()>,
    event: EventFactory<Svc>,
}

impl<T: Message> TopicServices<T> {
    /// Opens the services of `topic`, creating them with `qos` if this is the first participant.
    ///
    /// Opening checks that the existing services use the same message type (name, size,
    /// alignment), the same overflow behaviour and limits at least as large as `qos`.
    fn open(node: &IpcNode, topic: &str, qos: &TopicQos) -> Result<Self, IpcError> {
        let service_name = node.names().service_name(topic)?;
        let name = service_name.as_str().to_owned();
        if let Some(reason) = qos.problem() {
            return Err(IpcError::InvalidQos {
                service: name,
                reason,
            });
        }
        let pubsub = node
            .inner()
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(qos.max_subscriber_buffer)
            .history_size(qos.history)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| service_error(&name, "publish-subscribe", e))?;
        let event = node
            .inner()
            .service_builder(&service_name)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| service_error(&name, "event", e))?;
        Ok(Self {
            name,
            pubsub,
            event,
        })
    }
}

fn service_error(
    service: &str,
    pattern: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Service {
        service: service.to_owned(),
        pattern,
        source: Box::new(e),
    }
}

fn port_error(
    service: &str,
    port: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Port {
        service: service.to_owned(),
        port,
        source: Box::new(e),
    }
}

/// Counts received and lost samples from the sequence numbers a subscriber sees.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct SequenceTracker {
    last: Option<u64>,
    received: u64,
    lost: u64,
}

impl SequenceTracker {
    fn observe(&mut self, sequence: u64) {
        self.received += 1;
        if let Some(last) = self.last
            && sequence > last
        {
            self.lost += sequence - last - 1;
        }
        self.last = Some(sequence);
    }
}

#[cfg(test)]
mod tests {
    use super::SequenceTracker;

    fn track(sequences: &[u64]) -> SequenceTracker {
        let mut t = SequenceTracker::default();
        sequences.iter().for_each(|&s| t.observe(s));
        t
    }

    #[test]
    fn counts_gaps_after_the_first_sample() {
        let t = track(&[5, 6, 9, 10]);
        assert_eq!((t.received, t.lost), (4, 2));
    }

    #[test]
    fn publisher_restart_is_not_loss() {
        let t = track(&[7, 8, 0, 1]);
        assert_eq!((t.received, t.lost), (4, 0));
    }
}
