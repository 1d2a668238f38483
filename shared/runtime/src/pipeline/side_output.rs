//! A topic a stage publishes beside its shape's output (the graph names the process its
//! publisher): the stage owns the port, made by [`Ports::side_output`](super::Ports::side_output),
//! and fills each message in its loaned slot.

use crate::graph::TopicId;
use crate::ipc::{Message, TopicPublisher};

/// One more output of a stage, written in place in shared memory.
pub struct SideOutput<T: Message> {
    topic: TopicId,
    publisher: TopicPublisher<T>,
    failures: u64,
}

impl<T: Message + Default> SideOutput<T> {
    pub(crate) fn new(topic: TopicId, publisher: TopicPublisher<T>) -> SideOutput<T> {
        SideOutput {
            topic,
            publisher,
            failures: 0,
        }
    }

    /// Loans a slot (holding the message's default), lets `fill` write the message there and
    /// sends it. A side output never ends the stage: a failure is counted, and the first
    /// one logged, naming the topic.
    pub fn publish(&mut self, fill: impl FnOnce(&mut T)) {
        let sent = self.publisher.loan().and_then(|mut slot| {
            fill(&mut slot);
            self.publisher.send(slot)
        });
        if let Err(e) = sent {
            if self.failures == 0 {
                crate::log_line!(
                    "warning: side output {} not sent (further failures only counted): {e}",
                    self.topic.name()
                );
            }
            self.failures += 1;
        }
    }

    /// Messages that could not be sent so far.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// Messages sent so far.
    pub fn published(&self) -> u64 {
        self.publisher.published()
    }
}
