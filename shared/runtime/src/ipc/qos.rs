//! Quality of service of one topic.
//!
//! iceoryx2 fixes a service's limits when the first participant creates it; everyone who opens
//! it later must ask for no more than that. The limits (`max_*`, `history`,
//! `max_subscriber_buffer`) must therefore be the same in every process of a run: use
//! [`TopicQos::default`] (or one shared constant) everywhere, and vary only
//! [`subscriber_buffer`](TopicQos::subscriber_buffer) per subscriber.

/// Limits and buffering of one topic (a publish-subscribe service plus its companion event
/// service).
///
/// The pipeline never blocks a publisher: the services use iceoryx2's *safe overflow*, so when a
/// subscriber's queue is full the **oldest** queued sample is dropped in favour of the new one
/// (the estimator wants fresh data), and the subscriber sees the drop as a gap in
/// [`Header::sequence`](super::Header::sequence) (see
/// [`TopicSubscriber::lost_samples`](super::TopicSubscriber::lost_samples)).
///
/// Shared memory per publisher is roughly
/// `max_subscribers * (max_subscriber_buffer + 2) * (size_of::<T>() + ~64 B)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicQos {
    /// Queue length of a subscriber created with this QoS: how many samples it can fall behind
    /// before the oldest are overwritten. At most `max_subscriber_buffer`.
    pub subscriber_buffer: usize,
    /// Largest queue any subscriber of the topic may ask for (service limit).
    pub max_subscriber_buffer: usize,
    /// Samples a publisher keeps for subscribers that connect late (0: none; a late subscriber
    /// starts with the next sample).
    pub history: usize,
    /// Publishers the topic supports at once (service limit).
    pub max_publishers: usize,
    /// Subscribers the topic supports at once (service limit).
    pub max_subscribers: usize,
    /// Nodes (processes) that may have the topic open at once (service limit).
    pub max_nodes: usize,
}

impl Default for TopicQos {
    /// Sized for the pipeline: about 8 processes, one publisher per topic and up to 6
    /// subscribers (the sensor sample's: filter, attitude, motor, recorder, the live view
    /// and the telemetry), with headroom for a restarted process whose dead predecessor is not cleaned up
    /// yet and for diagnostic tools (the pipeline sets its own from `graph::SUBSCRIBER_BUDGET`).
    fn default() -> Self {
        Self {
            subscriber_buffer: 64,
            max_subscriber_buffer: 256,
            history: 0,
            max_publishers: 2,
            max_subscribers: 8,
            max_nodes: 16,
        }
    }
}

impl TopicQos {
    /// Returns why the QoS is inconsistent, if it is.
    pub(crate) fn problem(&self) -> Option<&'static str> {
        if self.subscriber_buffer == 0 {
            Some("subscriber_buffer must be at least 1")
        } else if self.subscriber_buffer > self.max_subscriber_buffer {
            Some("subscriber_buffer exceeds max_subscriber_buffer")
        } else if self.max_publishers == 0 || self.max_subscribers == 0 || self.max_nodes == 0 {
            Some("max_publishers, max_subscribers and max_nodes must be at least 1")
        } else {
            None
        }
    }
}
