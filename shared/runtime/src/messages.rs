//! The pipeline's messages: fixed-size `#[repr(C)]` samples with a [`Header`], zero-copy
//! through iceoryx2 shared memory. Type names are versioned: change a layout, bump its name.
//! Which topic carries which message is declared in [`crate::graph`].

use crate::ipc::{Header, Message, ZeroCopySend};
use dimu_core::state::STATE_COUNT;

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
pub trait DataMessage: Message + Copy {
    /// The sample it belongs to (a motor command: the sample it answers).
    fn sample_index(&self) -> u64;
    /// Its [`flags`] bits.
    fn flags(&self) -> u32;
    fn set_flags(&mut self, flags: u32);
}

macro_rules! data_message {
    ($($t:ty),*) => {$(
        impl DataMessage for $t {
            fn sample_index(&self) -> u64 { self.sample_index }
            fn flags(&self) -> u32 { self.flags }
            fn set_flags(&mut self, flags: u32) { self.flags = flags }
        }
    )*};
}

data_message!(
    DeviceFrame,
    SensorSampleMsg,
    TruthMsg,
    EstimateMsg,
    AttitudeMsg
);

impl DataMessage for MotorCommandMsg {
    fn sample_index(&self) -> u64 {
        self.from_sample
    }
    fn flags(&self) -> u32 {
        self.flags
    }
    fn set_flags(&mut self, flags: u32) {
        self.flags = flags;
    }
}

macro_rules! impl_message {
    ($($t:ty),*) => {$(
        impl Message for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}

/// The most readings one device frame carries (the simulator's transport capacity per tick).
pub const FRAME_READINGS: usize = dimu_core::simulator::MAX_READINGS_PER_TICK;

/// One device reading as it travels (`dimu_core::devices::DeviceReading`, flattened).
#[repr(C)]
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

/// What the devices delivered during one period of IMU B (the master), in order of
/// arrival: each reading with its device, its own counter and its timestamp.
#[repr(C)]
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

impl DeviceFrame {
    /// The readings in use.
    pub fn used(&self) -> &[DeviceReadingRecord] {
        &self.readings[..(self.count as usize).min(FRAME_READINGS)]
    }
}

/// The filter's sample as the acquisition aligned it: both triads' mean rates over one
/// interval of IMU B and both encoder angles at its end, on IMU B's fitted clock.
#[repr(C)]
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

/// The truth of one sample time; only the recorder and the report read it.
#[repr(C)]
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

#[repr(C)]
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

/// The filter's full estimate: state and covariance, so that a consumer or a restarted
/// filter has everything.
#[repr(C)]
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

#[repr(C)]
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

/// Launcher to processes.
#[repr(C)]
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

/// Control commands.
pub mod control {
    pub const START: u32 = 1;
    pub const SHUTDOWN: u32 = 2;
}

/// A fault to inject, as [`crate::faults::FaultSpec`] says it (see
/// [`crate::faults::wire`] for the encoding).
#[repr(C)]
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

/// Something a process did or saw about faults: injected, cleared, detected.
#[repr(C)]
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

pub mod fault_event {
    pub const INJECTED: u32 = 1;
    pub const CLEARED: u32 = 2;
    pub const DETECTED: u32 = 3;
}

/// A lockstep credit: the process has taken every sample up to `sample_index`
/// ([`crate::pipeline::credits`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("dimu_credit_v1")]
pub struct CreditMsg {
    pub header: Header,
    pub sample_index: u64,
}

/// A process's heartbeat: its state and counters.
#[repr(C)]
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

pub mod process_state {
    pub const STARTING: u32 = 0;
    pub const READY: u32 = 1;
    pub const RUNNING: u32 = 2;
    pub const FINISHED: u32 = 3;
    pub const FAILED: u32 = 4;
}

impl_message!(
    DeviceFrame,
    SensorSampleMsg,
    TruthMsg,
    MotorCommandMsg,
    EstimateMsg,
    AttitudeMsg,
    ControlMsg,
    StatusMsg,
    CreditMsg,
    FaultCommandMsg,
    FaultEventMsg
);
