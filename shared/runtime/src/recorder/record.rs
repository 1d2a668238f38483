//! One recorded message of any topic, and the kind byte that tags it in the log.

use super::codec::{LogMessage, registered_type_name};
use crate::ipc::Header;
use crate::messages::{
    AttitudeMsg, DeviceFrame, EstimateMsg, MotorCommandMsg, SensorSampleMsg, TruthMsg, flags, topic,
};

/// The topics the recorder records, with the byte that tags their records in the log.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RecordKind {
    DeviceFrame = 1,
    Truth = 2,
    SensorSample = 3,
    MotorCommand = 4,
    Estimate = 5,
    Attitude = 6,
}

impl RecordKind {
    /// Every kind, in code order.
    pub const ALL: [RecordKind; 6] = [
        RecordKind::DeviceFrame,
        RecordKind::Truth,
        RecordKind::SensorSample,
        RecordKind::MotorCommand,
        RecordKind::Estimate,
        RecordKind::Attitude,
    ];

    /// The byte stored in the log.
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(code: u8) -> Option<RecordKind> {
        Self::ALL.into_iter().find(|k| k.code() == code)
    }

    /// Position in [`ALL`](Self::ALL), for per-topic arrays.
    pub fn index(self) -> usize {
        self as usize - 1
    }

    /// The topic this kind is received on (one of [`crate::messages::topic`]).
    pub fn topic(self) -> &'static str {
        match self {
            RecordKind::DeviceFrame => topic::DEVICE_FRAME,
            RecordKind::Truth => topic::TRUTH,
            RecordKind::SensorSample => topic::SENSOR_SAMPLE,
            RecordKind::MotorCommand => topic::MOTOR_COMMAND,
            RecordKind::Estimate => topic::ESTIMATE,
            RecordKind::Attitude => topic::ATTITUDE,
        }
    }

    /// The message type's versioned iceoryx2 name, e.g. `dimu_estimate_v1`.
    pub fn type_name(self) -> &'static str {
        match self {
            RecordKind::DeviceFrame => registered_type_name::<DeviceFrame>(),
            RecordKind::Truth => registered_type_name::<TruthMsg>(),
            RecordKind::SensorSample => registered_type_name::<SensorSampleMsg>(),
            RecordKind::MotorCommand => registered_type_name::<MotorCommandMsg>(),
            RecordKind::Estimate => registered_type_name::<EstimateMsg>(),
            RecordKind::Attitude => registered_type_name::<AttitudeMsg>(),
        }
    }

    /// Bytes of one encoded message of this kind.
    pub fn size(self) -> usize {
        match self {
            RecordKind::DeviceFrame => DeviceFrame::ENCODED_SIZE,
            RecordKind::Truth => TruthMsg::ENCODED_SIZE,
            RecordKind::SensorSample => SensorSampleMsg::ENCODED_SIZE,
            RecordKind::MotorCommand => MotorCommandMsg::ENCODED_SIZE,
            RecordKind::Estimate => EstimateMsg::ENCODED_SIZE,
            RecordKind::Attitude => AttitudeMsg::ENCODED_SIZE,
        }
    }
}

/// One value per topic, indexed by [`RecordKind`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PerTopic<T>(pub [T; 6]);

impl<T> std::ops::Index<RecordKind> for PerTopic<T> {
    type Output = T;
    fn index(&self, kind: RecordKind) -> &T {
        &self.0[kind.index()]
    }
}

impl<T> std::ops::IndexMut<RecordKind> for PerTopic<T> {
    fn index_mut(&mut self, kind: RecordKind) -> &mut T {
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
    pub fn kind(&self) -> RecordKind {
        match self {
            Record::DeviceFrame(_) => RecordKind::DeviceFrame,
            Record::Truth(_) => RecordKind::Truth,
            Record::SensorSample(_) => RecordKind::SensorSample,
            Record::MotorCommand(_) => RecordKind::MotorCommand,
            Record::Estimate(_) => RecordKind::Estimate,
            Record::Attitude(_) => RecordKind::Attitude,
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
    pub fn decode(kind: RecordKind, bytes: &[u8]) -> Option<Record> {
        fn get<T: LogMessage>(bytes: &[u8]) -> Option<Record> {
            T::decode(bytes).map(T::into_record)
        }
        match kind {
            RecordKind::DeviceFrame => get::<DeviceFrame>(bytes),
            RecordKind::Truth => get::<TruthMsg>(bytes),
            RecordKind::SensorSample => get::<SensorSampleMsg>(bytes),
            RecordKind::MotorCommand => get::<MotorCommandMsg>(bytes),
            RecordKind::Estimate => get::<EstimateMsg>(bytes),
            RecordKind::Attitude => get::<AttitudeMsg>(bytes),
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
        for (i, kind) in RecordKind::ALL.into_iter().enumerate() {
            assert_eq!(kind.index(), i);
            assert_eq!(RecordKind::from_code(kind.code()), Some(kind));
            assert!(kind.type_name().starts_with("dimu_"));
        }
        assert_eq!(RecordKind::from_code(0), None);
        assert_eq!(RecordKind::from_code(7), None);
        assert_eq!(
            RecordKind::Estimate.size(),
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
            (RecordKind::MotorCommand, 12, true)
        );
        let mut bytes = Vec::new();
        r.encode(&mut bytes);
        assert_eq!(Record::decode(RecordKind::MotorCommand, &bytes), Some(r));
    }
}
