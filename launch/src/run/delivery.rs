//! What the flight delivered, as the launcher hears it: one subscriber on every flight topic
//! ([`graph::FLIGHT_TOPICS`]), each message's sequence and sample time followed by a
//! [`SilenceTracker`], for the run's verdict ([`dimu_core::verdict`]). The launcher reads
//! them in place (zero copy) and keeps nothing but the newest estimate, which a restarted
//! filter resumes from. Its queues are the recorder's long ones, so that a launcher starved
//! for a while loses nothing it judges by; what it loses all the same is counted, not taken
//! for a silence.

use dimu_core::verdict::{SilenceTracker, TopicDelivery};
use dimu_runtime::graph::{self, TopicId};
use dimu_runtime::ipc::{IpcError, IpcNode, Message, Received, TopicSubscriber};
use dimu_runtime::messages::EstimateMsg;
use dimu_runtime::pipeline::lagging_qos;

/// One flight topic's subscriber and what it heard.
struct Watch<T: Message> {
    topic: TopicId,
    subscriber: TopicSubscriber<T>,
    tracker: SilenceTracker,
}

impl<T: Message> Watch<T> {
    fn new(node: &IpcNode, topic: TopicId) -> Result<Watch<T>, IpcError> {
        Ok(Watch {
            topic,
            subscriber: TopicSubscriber::new(node, topic.name(), &lagging_qos())?,
            tracker: SilenceTracker::default(),
        })
    }

    /// Takes every queued message, calling `newest` on the last of them.
    fn drain(&mut self, newest_one: impl FnOnce(&Received<T>)) -> Result<(), IpcError> {
        let mut newest = None;
        while let Some(message) = self.subscriber.take()? {
            let header = message.header();
            self.tracker.observe(header.sequence, header.sample_time_ns);
            newest = Some(message);
        }
        if let Some(message) = newest {
            newest_one(&message);
        }
        Ok(())
    }
}

/// A [`Watch`] of any message type.
trait Watched {
    fn drain(&mut self) -> Result<(), IpcError>;
    fn topic(&self) -> TopicId;
    fn tracker(&self) -> &SilenceTracker;
}

impl<T: Message> Watched for Watch<T> {
    fn drain(&mut self) -> Result<(), IpcError> {
        Watch::drain(self, |_| {})
    }
    fn topic(&self) -> TopicId {
        self.topic
    }
    fn tracker(&self) -> &SilenceTracker {
        &self.tracker
    }
}

/// Every flight topic's delivery.
pub struct DeliveryWatch {
    estimate: Watch<EstimateMsg>,
    others: Vec<Box<dyn Watched>>,
    /// The newest estimate heard (a restarted filter resumes from it).
    newest_estimate: Option<Box<EstimateMsg>>,
}

impl DeliveryWatch {
    /// Subscribes to every flight topic of `node`'s run.
    pub fn new(node: &IpcNode) -> Result<DeliveryWatch, IpcError> {
        macro_rules! others {
            ($( $(#[$doc:meta])* $konst:ident, $id:ident, $name:literal, $msg:ident, $publisher:ident, $faultable:literal; )*) => {{
                let mut others: Vec<Box<dyn Watched>> = Vec::new();
                $(
                    if TopicId::$id != TopicId::Estimate && graph::FLIGHT_TOPICS.contains(&TopicId::$id) {
                        others.push(Box::new(Watch::<dimu_runtime::messages::$msg>::new(node, TopicId::$id)?));
                    }
                )*
                others
            }};
        }
        Ok(DeliveryWatch {
            estimate: Watch::new(node, TopicId::Estimate)?,
            others: dimu_runtime::topic_table!(others),
            newest_estimate: None,
        })
    }

    /// Takes what every topic delivered since the last call.
    pub fn poll(&mut self) -> Result<(), IpcError> {
        let newest = &mut self.newest_estimate;
        self.estimate.drain(|estimate| {
            **newest.get_or_insert_with(Box::default) = estimate.to_owned_copy();
        })?;
        for watch in &mut self.others {
            watch.drain()?;
        }
        Ok(())
    }

    /// The newest estimate heard.
    pub fn newest_estimate(&self) -> Option<&EstimateMsg> {
        self.newest_estimate.as_deref()
    }

    fn all(&self) -> Vec<&dyn Watched> {
        let estimate: &dyn Watched = &self.estimate;
        let mut all: Vec<&dyn Watched> = self.others.iter().map(|w| w.as_ref()).collect();
        all.push(estimate);
        all
    }

    /// The latest sample time any flight topic carried, ns.
    pub fn last_sample_time_ns(&self) -> Option<u64> {
        self.all()
            .iter()
            .filter_map(|w| w.tracker().last_sample_time_ns())
            .max()
    }

    /// A flight topic silent now for longer than `max_silence_s` of sample time, behind the
    /// latest sample any flight topic carried (for systemd's watchdog: a flight that
    /// stopped delivering is not fed).
    pub fn silent_now(&self, max_silence_s: f64, time_scale: f64) -> Option<TopicId> {
        let latest_ns = self.last_sample_time_ns()?;
        self.all().into_iter().find_map(|w| {
            let last_ns = w.tracker().last_sample_time_ns().unwrap_or(0);
            let silent_s = latest_ns.saturating_sub(last_ns) as f64 * 1e-9 * time_scale;
            (silent_s > max_silence_s).then(|| w.topic())
        })
    }

    /// Each flight topic's delivery over a run whose samples ran from `start_ns` to
    /// `end_ns` (sample times), at `time_scale`; in the order of [`graph::FLIGHT_TOPICS`].
    pub fn deliveries(&self, start_ns: u64, end_ns: u64, time_scale: f64) -> Vec<TopicDelivery> {
        let all = self.all();
        graph::FLIGHT_TOPICS
            .iter()
            .filter_map(|&topic| all.iter().find(|w| w.topic() == topic))
            .map(|w| {
                w.tracker()
                    .delivery(w.topic().name(), start_ns, end_ns, time_scale)
            })
            .collect()
    }
}
