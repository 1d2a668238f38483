//! One recorded message of any topic, and the kind byte that tags it in the log.

use super::codec::Encoded;
use dimu_runtime::graph::TopicId;
use dimu_runtime::ipc::{Header, Message};
use dimu_runtime::messages::{DataMessage, flags};

/// One value per topic, indexed by [`TopicId`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PerTopic<T>(pub [T; TopicId::COUNT]);

impl<T> std::ops::Index<TopicId> for PerTopic<T> {
    type Output = T;
    fn index(&self, kind: TopicId) -> &T {
        &self.0[kind.index()]
    }
}

impl<T> std::ops::IndexMut<TopicId> for PerTopic<T> {
    fn index_mut(&mut self, kind: TopicId) -> &mut T {
        &mut self.0[kind.index()]
    }
}

/// A message the log can hold: encoded, with the topic it is recorded as.
pub trait LogMessage: Encoded + DataMessage {
    /// The record kind this type is stored as.
    const KIND: TopicId;
}

/// Makes [`Record`] (one variant per row of the topic table, named as its [`TopicId`]),
/// its accessors and codec dispatch, and `From` and [`LogMessage`] for every message.
macro_rules! declare_records {
    ($( $(#[$doc:meta])* $konst:ident, $id:ident, $name:literal, $msg:ident, $publisher:ident, $faultable:literal; )*) => {
        /// A message of any recorded topic. Boxed, so that a record stays small in the
        /// recorder's queue (the estimate is 6 KB); the recorder runs off the real-time path.
        #[derive(Debug, Clone, PartialEq)]
        pub enum Record {
            $( $(#[$doc])* $id(Box<dimu_runtime::messages::$msg>), )*
        }

        impl Record {
            pub fn kind(&self) -> TopicId {
                match self { $( Record::$id(_) => TopicId::$id, )* }
            }

            pub fn header(&self) -> &Header {
                match self { $( Record::$id(m) => m.header(), )* }
            }

            /// The message's [`flags`] bits.
            pub fn flags(&self) -> u32 {
                match self { $( Record::$id(m) => m.flags(), )* }
            }

            pub fn set_flags(&mut self, flags: u32) {
                match self { $( Record::$id(m) => m.set_flags(flags), )* }
            }

            /// The sample the message belongs to (a motor command's `from_sample`).
            pub fn sample_index(&self) -> u64 {
                match self { $( Record::$id(m) => m.sample_index(), )* }
            }

            /// Appends the message's encoding (its `#[repr(C)]` bytes) to `out`.
            pub fn encode(&self, out: &mut Vec<u8>) {
                match self { $( Record::$id(m) => m.encode(out), )* }
            }

            /// The record of `kind` encoded in `bytes`; `None` if `bytes` has the wrong
            /// length.
            pub fn decode(kind: TopicId, bytes: &[u8]) -> Option<Record> {
                match kind {
                    $( TopicId::$id => dimu_runtime::messages::$msg::decode(bytes).map(Record::from), )*
                }
            }
        }

        /// A message of any recorded topic, borrowed where it is (in shared memory, for a
        /// sidecar reading a topic in place, or in a [`Record`]).
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub enum RecordView<'a> {
            $( $(#[$doc])* $id(&'a dimu_runtime::messages::$msg), )*
        }

        impl RecordView<'_> {
            pub fn kind(&self) -> TopicId {
                match self { $( RecordView::$id(_) => TopicId::$id, )* }
            }

            pub fn header(&self) -> &Header {
                match self { $( RecordView::$id(m) => m.header(), )* }
            }

            /// The message's [`flags`] bits.
            pub fn flags(&self) -> u32 {
                match self { $( RecordView::$id(m) => m.flags(), )* }
            }

            /// The sample the message belongs to (a motor command's `from_sample`).
            pub fn sample_index(&self) -> u64 {
                match self { $( RecordView::$id(m) => m.sample_index(), )* }
            }
        }

        impl Record {
            /// The record, borrowed.
            pub fn view(&self) -> RecordView<'_> {
                match self { $( Record::$id(m) => RecordView::$id(m), )* }
            }
        }

        $(
            impl<'a> From<&'a dimu_runtime::messages::$msg> for RecordView<'a> {
                fn from(m: &'a dimu_runtime::messages::$msg) -> RecordView<'a> {
                    RecordView::$id(m)
                }
            }

            impl From<dimu_runtime::messages::$msg> for Record {
                fn from(m: dimu_runtime::messages::$msg) -> Record {
                    Record::$id(Box::new(m))
                }
            }

            impl LogMessage for dimu_runtime::messages::$msg {
                const KIND: TopicId = TopicId::$id;
            }
        )*
    };
}

dimu_runtime::topic_table!(declare_records);

impl Record {
    pub fn is_end_of_run(&self) -> bool {
        self.flags() & flags::END_OF_RUN != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::messages::{EstimateMsg, MotorCommandMsg};

    #[test]
    fn codes_index_and_topics_agree() {
        for (i, kind) in TopicId::ALL.into_iter().enumerate() {
            assert_eq!(kind.index(), i);
            assert!(kind.type_name().starts_with("dimu_"));
        }
        assert_eq!(
            TopicId::Estimate.size(),
            core::mem::size_of::<EstimateMsg>()
        );
    }

    #[test]
    fn a_record_reports_its_message() {
        let r = Record::from(MotorCommandMsg {
            from_sample: 12,
            flags: flags::END_OF_RUN,
            ..Default::default()
        });
        assert_eq!(
            (r.kind(), r.sample_index(), r.is_end_of_run()),
            (TopicId::MotorCommand, 12, true)
        );
        let mut bytes = Vec::new();
        r.encode(&mut bytes);
        assert_eq!(Record::decode(TopicId::MotorCommand, &bytes), Some(r));
    }
}
