//! One recorded message of any topic, and the kind byte that tags it in the log.

use super::codec::LogMessage;
use crate::graph::TopicId;
use crate::ipc::Header;
use crate::messages::{
    AttitudeMsg, DeviceFrame, EstimateMsg, MotorCommandMsg, SensorSampleMsg, TruthMsg, flags,
};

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

/// A message of any recorded topic. The estimate (6 KB) is boxed so that a record stays small
/// in the recorder's queue.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    DeviceFrame(DeviceFrame),
    Truth(TruthMsg),
    SensorSample(SensorSampleMsg),
    MotorCommand(MotorCommandMsg),
    Estimate(Box<EstimateMsg>),
    Attitude(AttitudeMsg),
}

impl Record {
    pub fn kind(&self) -> TopicId {
        match self {
            Record::DeviceFrame(_) => TopicId::DeviceFrame,
            Record::Truth(_) => TopicId::Truth,
            Record::SensorSample(_) => TopicId::SensorSample,
            Record::MotorCommand(_) => TopicId::MotorCommand,
            Record::Estimate(_) => TopicId::Estimate,
            Record::Attitude(_) => TopicId::Attitude,
        }
    }

    pub fn header(&self) -> &Header {
        match self {
            Record::DeviceFrame(m) => &m.header,
            Record::Truth(m) => &m.header,
            Record::SensorSample(m) => &m.header,
            Record::MotorCommand(m) => &m.header,
            Record::Estimate(m) => &m.header,
            Record::Attitude(m) => &m.header,
        }
    }

    /// The message's [`flags`] bits.
    pub fn flags(&self) -> u32 {
        match self {
            Record::DeviceFrame(m) => m.flags,
            Record::Truth(m) => m.flags,
            Record::SensorSample(m) => m.flags,
            Record::MotorCommand(m) => m.flags,
            Record::Estimate(m) => m.flags,
            Record::Attitude(m) => m.flags,
        }
    }

    pub fn is_end_of_run(&self) -> bool {
        self.flags() & flags::END_OF_RUN != 0
    }

    /// The sample the message belongs to (a motor command's `from_sample`).
    pub fn sample_index(&self) -> u64 {
        match self {
            Record::DeviceFrame(m) => m.sample_index,
            Record::Truth(m) => m.sample_index,
            Record::SensorSample(m) => m.sample_index,
            Record::MotorCommand(m) => m.from_sample,
            Record::Estimate(m) => m.sample_index,
            Record::Attitude(m) => m.sample_index,
        }
    }

    /// Appends the message's encoding (its `#[repr(C)]` bytes) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Record::DeviceFrame(m) => m.encode(out),
            Record::Truth(m) => m.encode(out),
            Record::SensorSample(m) => m.encode(out),
            Record::MotorCommand(m) => m.encode(out),
            Record::Estimate(m) => m.encode(out),
            Record::Attitude(m) => m.encode(out),
        }
    }

    /// The record of `kind` encoded in `bytes`; `None` if `bytes` has the wrong length.
    pub fn decode(kind: TopicId, bytes: &[u8]) -> Option<Record> {
        fn get<T: LogMessage>(bytes: &[u8]) -> Option<Record> {
            T::decode(bytes).map(T::into_record)
        }
        match kind {
            TopicId::DeviceFrame => get::<DeviceFrame>(bytes),
            TopicId::Truth => get::<TruthMsg>(bytes),
            TopicId::SensorSample => get::<SensorSampleMsg>(bytes),
            TopicId::MotorCommand => get::<MotorCommandMsg>(bytes),
            TopicId::Estimate => get::<EstimateMsg>(bytes),
            TopicId::Attitude => get::<AttitudeMsg>(bytes),
        }
    }
}

macro_rules! record_from {
    ($($t:ty),*) => {$(
        impl From<$t> for Record {
            fn from(m: $t) -> Record {
                m.into_record()
            }
        }
    )*};
}

record_from!(
    DeviceFrame,
    TruthMsg,
    SensorSampleMsg,
    MotorCommandMsg,
    EstimateMsg,
    AttitudeMsg
);

#[cfg(test)]
mod tests {
    use super::*;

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
