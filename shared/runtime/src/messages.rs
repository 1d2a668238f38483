//! The pipeline's messages: fixed-size `#[repr(C)]` samples with a [`Header`], zero-copy
//! through iceoryx2 shared memory. Type names are versioned: change a layout, bump its name.
//! Which topic carries which message is declared in [`crate::graph`].
//!
//! Each message is written once, in a `message!` declaration here: the struct as it is (doc
//! comments, derives, `#[type_name]`, fields in order), preceded by its kind (`plain`,
//! `message`, or `data(index = ..., time = ...)` naming its sample index and time fields).
//! From that one field list come its `#[repr(C)]`, [`Message`](crate::ipc::Message) and
//! [`DataMessage`], its byte encoding in the recorder's log ([`crate::plain::Encoded`],
//! checked at compile time to cover the struct without padding) and its layout in the MCAP
//! schemas. Only a `Default` that is not all zeros is written by hand beside it.
//!
//! To add a message: write its declaration here (a data topic's is `data(...)`, and derives
//! `ZeroCopySend` with a new versioned `#[type_name]`). To carry it on a new data topic, also:
//!
//! * append its row to [`crate::topic_table!`] in [`crate::graph`] (never reorder: the order
//!   is the recorder's kind codes), which gives the topic its [`crate::graph::TopicId`], its
//!   handle, the recorder's `Record` variant, subscription and decoding, and its MCAP
//!   channel and schema;
//! * name the topic in its publisher's `outputs` (and its readers' `inputs`) in
//!   [`crate::graph::PROCESSES`];
//! * if the row says faults may be injected there: an `impl FaultPayload` in
//!   [`crate::faults::payload`], the message's fault semantics (which values faults act
//!   on, what a plausible-but-wrong one is, its range checks);
//! * the README's topic table, regenerated from `dimu graph`.

use crate::ipc::{Header, ZeroCopySend};
use dimu_core::state::STATE_COUNT;

pub(crate) mod declare;

use declare::message;

/// Flag bits shared by the sample messages.
pub mod flags {
    /// The last sample of the run: downstream processes finish after it.
    pub const END_OF_RUN: u32 = 1;
    /// The filter refused this sample (the estimate is the previous one, unchanged).
    pub const REFUSED: u32 = 2;
    /// The attitude process integrated with a stale estimate (the filter was away).
    pub const DEGRADED: u32 = 4;
    /// The acquisition's checks found this sample unusable (see
    /// [`crate::faults::Detection::makes_unusable`]); it is passed on so that every consumer
    /// answers for its sample time, and no consumer uses its values.
    pub const SUSPECT: u32 = 8;
    /// On an estimate: IMU B is out or re-converging (the filter's spare logic), so the
    /// attitude integrates IMU A for this sample.
    pub const ATTITUDE_FROM_A: u32 = 16;
    /// On an estimate: neither unit can carry the attitude; the body rate is held.
    pub const ATTITUDE_HELD: u32 = 32;
    /// On an estimate: the filter's spare logic has IMU A in, so the attitude may bridge
    /// samples whose IMU B parts are missing or unusable with IMU A.
    pub const IMU_A_IN: u32 = 64;
}

/// A message of a data topic: it belongs to one sample and carries the [`flags`] bits.
/// Its `message!` declaration names the index and time fields.
pub trait DataMessage: crate::ipc::Message + Copy {
    /// The sample it belongs to (a motor command: the sample it answers).
    fn sample_index(&self) -> u64;
    /// The sample's time, s; `None` for a message without a time of its own (a motor
    /// command: its time is the sample it answers).
    fn time_s(&self) -> Option<f64>;
    /// Sets the sample's time, s (nothing for a message without one).
    fn set_time_s(&mut self, time_s: f64);
    /// Its [`flags`] bits.
    fn flags(&self) -> u32;
    fn set_flags(&mut self, flags: u32);
}

/// The most readings one device frame carries (the simulator's transport capacity per tick).
pub const FRAME_READINGS: usize = dimu_core::simulator::MAX_READINGS_PER_TICK;

message! {
    plain
    /// One device reading as it travels (`dimu_core::devices::DeviceReading`, flattened).
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_device_reading_v1")]
    pub struct DeviceReadingRecord {
        /// `dimu_core::devices::Device` code: 0 IMU A, 1 IMU B, 2 encoder A, 3 encoder B.
        pub device: u32,
        /// `dimu_core::devices::Quantity` code: 0 rate, 1 delta angle, 2 angle.
        pub quantity: u32,
        /// The device's own sample counter.
        pub seq: u64,
        /// The sample instant on the machine's monotonic clock, ns.
        pub timestamp_ns: i64,
        /// Counts per axis; the SI value is `(raw + offset) * scale`.
        pub raw: [f64; 3],
        pub scale: f64,
        pub offset: f64,
    }
}

message! {
    data(index = sample_index, time = time_s)
    /// What the devices delivered during one period of IMU B (the master), in order of
    /// arrival: each reading with its device, its own counter and its timestamp.
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_device_frame_v2")]
    pub struct DeviceFrame {
        pub header: Header,
        /// The master period (tick) this frame closes.
        pub sample_index: u64,
        /// The instant the frame was handed over on the machine's clock, s: what the
        /// acquisition takes as now.
        pub time_s: f64,
        /// Readings in use, from the front of `readings`.
        pub count: u32,
        pub flags: u32,
        pub readings: [DeviceReadingRecord; FRAME_READINGS],
    }
}

impl DeviceFrame {
    /// The readings in use.
    pub fn used(&self) -> &[DeviceReadingRecord] {
        &self.readings[..(self.count as usize).min(FRAME_READINGS)]
    }
}

message! {
    data(index = sample_index, time = time_s)
    /// The filter's sample as the acquisition aligned it: both triads' mean rates over one
    /// interval of IMU B and both encoder angles at its end, on IMU B's fitted clock.
    #[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
    #[type_name("dimu_sensor_sample_v2")]
    pub struct SensorSampleMsg {
        pub header: Header,
        pub sample_index: u64,
        pub time_s: f64,
        pub gyro_a_rad_s: [f64; 3],
        pub gyro_b_rad_s: [f64; 3],
        pub encoder_a_rad: f64,
        pub encoder_b_rad: f64,
        /// Each encoder angle's noise variance in units of one reading's (1: a reading taken
        /// at `time_s`; less when interpolated).
        pub encoder_variance_scale: [f64; 2],
        /// How long after the interval's end the acquisition made the sample, s.
        pub alignment_age_s: f64,
        pub flags: u32,
        /// Devices whose readings had not arrived (bit `1 << device code`); such a sample is
        /// flagged [`flags::SUSPECT`].
        pub missing_devices: u32,
    }
}

impl Default for SensorSampleMsg {
    fn default() -> Self {
        SensorSampleMsg {
            header: Header::default(),
            sample_index: 0,
            time_s: 0.0,
            gyro_a_rad_s: [0.0; 3],
            gyro_b_rad_s: [0.0; 3],
            encoder_a_rad: 0.0,
            encoder_b_rad: 0.0,
            encoder_variance_scale: [1.0; 2],
            alignment_age_s: 0.0,
            flags: 0,
            missing_devices: 0,
        }
    }
}

message! {
    data(index = sample_index, time = time_s)
    /// The truth of one sample time; only the recorder and the report read it.
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_truth_v1")]
    pub struct TruthMsg {
        pub header: Header,
        pub sample_index: u64,
        pub time_s: f64,
        /// Body to reference, `[w, x, y, z]`.
        pub attitude_wxyz: [f64; 4],
        /// The true state in the filter's order and units (SI).
        pub state: [f64; STATE_COUNT],
        pub late_motor_commands: u64,
        pub flags: u32,
        pub _pad: u32,
    }
}

message! {
    data(index = from_sample)
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_motor_command_v1")]
    pub struct MotorCommandMsg {
        pub header: Header,
        /// The sample whose encoder angles produced this command.
        pub from_sample: u64,
        pub accel_a_rad_s2: f64,
        pub accel_b_rad_s2: f64,
        pub flags: u32,
        pub _pad: u32,
    }
}

message! {
    data(index = sample_index, time = time_s)
    /// The filter's full estimate: state and covariance, so that a consumer or a restarted
    /// filter has everything.
    #[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
    #[type_name("dimu_estimate_v1")]
    pub struct EstimateMsg {
        pub header: Header,
        pub sample_index: u64,
        pub time_s: f64,
        pub state: [f64; STATE_COUNT],
        /// Row-major `P`.
        pub covariance: [f64; STATE_COUNT * STATE_COUNT],
        pub nis: f64,
        /// `StepOutcome` as a number: 0 initialised, 1 updated, 2 gated, 3 re-anchored, 4 refused.
        pub outcome: u32,
        pub flags: u32,
        pub updated: u64,
        pub gated: u64,
        pub reanchored: u64,
        pub refused: u64,
    }
}

impl Default for EstimateMsg {
    fn default() -> Self {
        EstimateMsg {
            header: Header::default(),
            sample_index: 0,
            time_s: 0.0,
            state: [0.0; STATE_COUNT],
            covariance: [0.0; STATE_COUNT * STATE_COUNT],
            nis: 0.0,
            outcome: 0,
            flags: 0,
            updated: 0,
            gated: 0,
            reanchored: 0,
            refused: 0,
        }
    }
}

message! {
    data(index = sample_index, time = time_s)
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_attitude_v1")]
    pub struct AttitudeMsg {
        pub header: Header,
        pub sample_index: u64,
        pub time_s: f64,
        /// Integrated with the compensated IMU B rate, body to reference `[w, x, y, z]`.
        pub compensated_wxyz: [f64; 4],
        /// Integrated with the raw IMU B rate.
        pub raw_wxyz: [f64; 4],
        /// The estimate that compensated this sample.
        pub estimate_index: u64,
        pub flags: u32,
        pub _pad: u32,
    }
}

message! {
    message
    /// Launcher to processes.
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_control_v1")]
    pub struct ControlMsg {
        pub header: Header,
        /// One of [`control`].
        pub command: u32,
        pub _pad: u32,
        /// For `START`: monotonic ns of sample 0.
        pub start_time_ns: u64,
    }
}

/// Control commands.
pub mod control {
    /// The run starts: sample 0 is at `start_time_ns`.
    pub const START: u32 = 1;
    /// Leave now (after the run's end, or when the run cannot go on).
    pub const SHUTDOWN: u32 = 2;
    /// End the run as a timed run ends: the clock (the sim, or the device-paced
    /// acquisition) flags its next sample the run's last, and every process finishes on it.
    /// What the launcher sends when a run is stopped (SIGTERM, SIGINT).
    pub const END_RUN: u32 = 3;
}

message! {
    message
    /// A fault to inject, as [`crate::faults::FaultSpec`] says it (see
    /// [`crate::faults::wire`] for the encoding).
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_fault_command_v1")]
    pub struct FaultCommandMsg {
        pub header: Header,
        /// The launcher's number for the fault (requests carry 0).
        pub fault_id: u32,
        /// [`crate::graph::TopicId::fault_code`], or `u32::MAX` for a process fault.
        pub topic: u32,
        /// [`crate::graph::ProcessId::code`], or `u32::MAX` for a topic fault.
        pub process: u32,
        /// [`crate::faults::FaultKind::code`].
        pub kind: u32,
        /// Sample time the fault begins, s; NaN: at once.
        pub start_s: f64,
        pub duration_s: f64,
        /// The optional parameters in [`crate::faults::wire::PARAMETERS`] order, NaN when not given.
        pub params: [f64; 8],
    }
}

message! {
    message
    /// Something a process did or saw about faults: injected, cleared, detected.
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_fault_event_v1")]
    pub struct FaultEventMsg {
        pub header: Header,
        /// One of [`fault_event`].
        pub event: u32,
        /// The fault, for injected and cleared; `u32::MAX` for detections.
        pub fault_id: u32,
        /// [`crate::graph::ProcessId::code`] of the process that reports (the launcher:
        /// `u32::MAX`).
        pub process: u32,
        /// The topic (a detection's input topic), or `u32::MAX`.
        pub topic: u32,
        /// [`crate::faults::FaultKind::code`] for injected and cleared,
        /// [`crate::faults::Detection::code`] for detected.
        pub code: u32,
        pub _pad: u32,
        pub sample_index: u64,
        pub time_s: f64,
        /// Detections of this kind on this topic by this process so far.
        pub count: u64,
        /// Monotonic ns of the event.
        pub at_ns: u64,
    }
}

pub mod fault_event {
    pub const INJECTED: u32 = 1;
    pub const CLEARED: u32 = 2;
    pub const DETECTED: u32 = 3;
}

message! {
    message
    /// A lockstep credit: the process has taken every sample up to `sample_index`
    /// ([`crate::pipeline::credits`]).
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_credit_v1")]
    pub struct CreditMsg {
        pub header: Header,
        pub sample_index: u64,
    }
}

message! {
    message
    /// A process's heartbeat: its state and counters.
    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[type_name("dimu_status_v1")]
    pub struct StatusMsg {
        pub header: Header,
        /// One of [`process_state`].
        pub state: u32,
        pub _pad: u32,
        pub pid: u64,
        pub samples: u64,
        pub last_sample_index: u64,
        /// Input samples that never arrived (sequence gaps) or came late.
        pub lost: u64,
        pub deadline_misses: u64,
    }
}

pub mod process_state {
    pub const STARTING: u32 = 0;
    pub const READY: u32 = 1;
    pub const RUNNING: u32 = 2;
    pub const FINISHED: u32 = 3;
    pub const FAILED: u32 = 4;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{Message, registered_type_name};
    use crate::plain::Encoded;

    /// Decoding then encoding again gives the same bytes (NaN payloads included).
    fn round_trip<T: Encoded>(value: T) {
        let mut bytes = Vec::new();
        value.encode(&mut bytes);
        assert_eq!(bytes.len(), core::mem::size_of::<T>());
        let mut again = Vec::new();
        T::decode(&bytes).expect("decodes").encode(&mut again);
        assert_eq!(again, bytes);
        assert!(T::decode(&bytes[1..]).is_none());
    }

    #[test]
    fn every_message_round_trips_bit_for_bit() {
        let header = Header {
            sequence: 7,
            sample_time_ns: 8,
            publish_time_ns: 9,
        };
        let mut frame = DeviceFrame {
            header,
            sample_index: 3,
            time_s: 0.003,
            count: 2,
            flags: 1,
            ..Default::default()
        };
        frame.readings[1] = DeviceReadingRecord {
            device: 2,
            quantity: 2,
            seq: u64::MAX,
            timestamp_ns: -5,
            raw: [1.0, -2.0, f64::NAN],
            scale: 1e-6,
            offset: 0.5,
        };
        round_trip(frame);
        round_trip(SensorSampleMsg {
            header,
            encoder_b_rad: -0.5,
            encoder_variance_scale: [0.5, 0.75],
            missing_devices: 0xdead,
            ..Default::default()
        });
        round_trip(TruthMsg {
            header,
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            state: std::array::from_fn(|i| i as f64),
            late_motor_commands: 4,
            ..Default::default()
        });
        round_trip(MotorCommandMsg {
            header,
            from_sample: 11,
            accel_a_rad_s2: 1e-300,
            ..Default::default()
        });
        let mut estimate = EstimateMsg {
            header,
            nis: 2.5,
            outcome: 1,
            refused: 3,
            ..Default::default()
        };
        estimate.covariance[728] = 42.0;
        round_trip(estimate);
        round_trip(AttitudeMsg {
            header,
            compensated_wxyz: [0.5; 4],
            estimate_index: 99,
            ..Default::default()
        });
        round_trip(ControlMsg {
            header,
            command: control::START,
            start_time_ns: 5,
            ..Default::default()
        });
        round_trip(FaultCommandMsg {
            header,
            params: [f64::NAN; 8],
            ..Default::default()
        });
        round_trip(FaultEventMsg {
            header,
            at_ns: 1,
            ..Default::default()
        });
        round_trip(CreditMsg {
            header,
            sample_index: 2,
        });
        round_trip(StatusMsg {
            header,
            lost: 3,
            ..Default::default()
        });
    }

    #[test]
    fn encoding_is_little_endian_field_order() {
        let m = MotorCommandMsg {
            header: Header {
                sequence: 0x0102,
                ..Default::default()
            },
            flags: 0xAABBCCDD,
            ..Default::default()
        };
        let mut bytes = Vec::new();
        m.encode(&mut bytes);
        assert_eq!(&bytes[..2], &[0x02, 0x01]);
        assert_eq!(&bytes[48..52], &[0xDD, 0xCC, 0xBB, 0xAA]);
    }

    /// Header, device reading, device frame, sensor sample, truth, motor command, estimate,
    /// attitude.
    const GOLDEN_DIGESTS: [(usize, u64); 8] = [
        (24, 0xd0276c0cc359b354),
        (64, 0x13af0ad0466b1bd6),
        (2096, 0x2048f021b319c4a3),
        (136, 0x853f0658355f85b1),
        (304, 0x7a0f8b198799e8d3),
        (56, 0xe854d39fb42ff591),
        (6136, 0x7fb0ebea76ae833b),
        (120, 0xb5b4a3ac7aaaad04),
    ];

    fn fnv1a(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// Decodes a fixed byte pattern of the message's size and hashes what it decoded to
    /// (field names and values, in `Debug`): a field moved, resized or renamed changes it.
    fn pattern_digest<T: Encoded + core::fmt::Debug>() -> (usize, u64) {
        let bytes: Vec<u8> = (0..T::ENCODED_SIZE).map(|i| (i * 31 + 7) as u8).collect();
        let value = T::decode(&bytes).expect("decodes");
        let mut again = Vec::new();
        value.encode(&mut again);
        assert_eq!(again, bytes);
        (T::ENCODED_SIZE, fnv1a(format!("{value:?}").as_bytes()))
    }

    /// The encoding of the recorded messages is the one recordings were written with before
    /// the messages were declared with `message!` (digests taken from `plain_fields!` in
    /// the recorder's codec then). A layout change must bump the type name, and then
    /// these digests.
    #[test]
    fn recorded_encodings_are_the_ones_recordings_hold() {
        let digests = [
            pattern_digest::<Header>(),
            pattern_digest::<DeviceReadingRecord>(),
            pattern_digest::<DeviceFrame>(),
            pattern_digest::<SensorSampleMsg>(),
            pattern_digest::<TruthMsg>(),
            pattern_digest::<MotorCommandMsg>(),
            pattern_digest::<EstimateMsg>(),
            pattern_digest::<AttitudeMsg>(),
        ];
        assert_eq!(digests, GOLDEN_DIGESTS);
    }

    #[test]
    fn the_declared_index_and_time_are_the_fields_named() {
        let mut motor = MotorCommandMsg {
            from_sample: 12,
            ..Default::default()
        };
        assert_eq!(motor.sample_index(), 12);
        assert_eq!(motor.time_s(), None);
        motor.set_time_s(1.0);
        assert_eq!(
            motor,
            MotorCommandMsg {
                from_sample: 12,
                ..Default::default()
            }
        );
        let mut attitude = AttitudeMsg {
            sample_index: 4,
            time_s: 0.004,
            ..Default::default()
        };
        assert_eq!(
            (attitude.sample_index(), attitude.time_s()),
            (4, Some(0.004))
        );
        attitude.set_time_s(0.5);
        attitude.set_flags(flags::DEGRADED);
        attitude.header_mut().sequence = 3;
        assert_eq!(attitude.time_s, 0.5);
        assert_eq!(attitude.flags(), flags::DEGRADED);
        assert_eq!(attitude.header().sequence, 3);
    }

    #[test]
    fn type_names_are_the_versioned_ones() {
        assert_eq!(registered_type_name::<EstimateMsg>(), "dimu_estimate_v1");
        assert_eq!(
            registered_type_name::<DeviceFrame>(),
            "dimu_device_frame_v2"
        );
        assert_eq!(
            registered_type_name::<SensorSampleMsg>(),
            "dimu_sensor_sample_v2"
        );
    }
}
