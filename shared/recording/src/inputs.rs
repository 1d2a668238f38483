//! The recorder's subscriptions: one per row of the topic table, behind one type-erased
//! interface, so that a new topic is recorded without a line here.

use super::record::{LogMessage, Record, RecordView};
use dimu_runtime::graph::TopicId;
use dimu_runtime::ipc::{IpcError, IpcNode, TopicQos, TopicSubscriber, WakeSource};

/// One recorded topic's subscriber.
pub trait RecordSource {
    fn topic(&self) -> TopicId;
    /// Takes every queued message and hands each over as a record (a copy, to keep);
    /// returns how many.
    fn take_all(&self, each: &mut dyn FnMut(Record)) -> Result<u64, IpcError>;
    /// Takes every queued message and shows each where it is, in shared memory (for a
    /// reader that keeps little of it); returns how many.
    fn view_all(&self, each: &mut dyn FnMut(RecordView<'_>)) -> Result<u64, IpcError>;
    /// Gaps in the topic's sequence numbers, as the subscriber counts them.
    fn lost_samples(&self) -> u64;
    /// What the recorder's waiter sleeps on.
    fn wake_source(&self) -> &dyn WakeSource;
}

struct Source<T: LogMessage> {
    subscriber: TopicSubscriber<T>,
}

impl<T: LogMessage> RecordSource for Source<T>
where
    Record: From<T>,
    for<'a> RecordView<'a>: From<&'a T>,
{
    fn topic(&self) -> TopicId {
        T::KIND
    }

    fn take_all(&self, each: &mut dyn FnMut(Record)) -> Result<u64, IpcError> {
        let mut taken = 0;
        while let Some(message) = self.subscriber.take()? {
            each(Record::from(message.to_owned_copy()));
            taken += 1;
        }
        Ok(taken)
    }

    fn view_all(&self, each: &mut dyn FnMut(RecordView<'_>)) -> Result<u64, IpcError> {
        let mut taken = 0;
        while let Some(message) = self.subscriber.take()? {
            each(RecordView::from(&*message));
            taken += 1;
        }
        Ok(taken)
    }

    fn lost_samples(&self) -> u64 {
        self.subscriber.lost_samples()
    }

    fn wake_source(&self) -> &dyn WakeSource {
        &self.subscriber
    }
}

/// A subscriber of every topic of the graph, in table order, with `qos`.
pub fn subscribe_all(
    node: &IpcNode,
    qos: &TopicQos,
) -> Result<Vec<Box<dyn RecordSource>>, IpcError> {
    macro_rules! subscribe {
        ($( $(#[$doc:meta])* $konst:ident, $id:ident, $name:literal, $msg:ident, $publisher:ident, $faultable:literal; )*) => {
            vec![$(
                Box::new(Source::<dimu_runtime::messages::$msg> {
                    subscriber: TopicSubscriber::new(node, TopicId::$id.name(), qos)?,
                }) as Box<dyn RecordSource>,
            )*]
        };
    }
    Ok(dimu_runtime::topic_table!(subscribe))
}
