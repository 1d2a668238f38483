//! The devices as the computer sees them: each gyro triad and each encoder samples on its
//! own clock, the machine stamps each reading with its monotonic clock, and the reading
//! arrives later (or never). This module holds the readings' form, the device clocks and
//! their fits, the simulator's per-device streams and transport, and the acquisition's
//! alignment of the streams into the filter's samples. `docs/timing.md` is the timing
//! model and what each timing error does to the estimate.

pub mod align;
pub mod clock;
pub mod config;
pub mod faults;
pub mod hardware;
pub mod interpolate;
pub mod transport;

/// One of the four sensing devices (in scenario files by its [`Device::name`]).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Device {
    ImuA = 0,
    /// The master: its sample intervals are the filter's.
    #[default]
    ImuB = 1,
    EncoderA = 2,
    EncoderB = 3,
}

impl Device {
    pub const ALL: [Device; 4] = [
        Device::ImuA,
        Device::ImuB,
        Device::EncoderA,
        Device::EncoderB,
    ];

    pub fn is_encoder(self) -> bool {
        matches!(self, Device::EncoderA | Device::EncoderB)
    }

    pub fn name(self) -> &'static str {
        match self {
            Device::ImuA => "imu_a",
            Device::ImuB => "imu_b",
            Device::EncoderA => "encoder_a",
            Device::EncoderB => "encoder_b",
        }
    }

    pub fn from_code(code: u8) -> Option<Device> {
        Device::ALL.get(code as usize).copied()
    }
}

/// What a reading's value is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Quantity {
    /// Mean angular rate over the device's sample interval, per axis.
    #[default]
    Rate = 0,
    /// Angle increment over the device's sample interval, per axis.
    DeltaAngle = 1,
    /// Platform angle at the sample instant (an encoder; axis 0 only).
    Angle = 2,
}

impl Quantity {
    pub fn from_code(code: u8) -> Option<Quantity> {
        [Quantity::Rate, Quantity::DeltaAngle, Quantity::Angle]
            .get(code as usize)
            .copied()
    }
}

/// One reading in the device's native form, as a driver delivers it (the Linux IIO
/// convention: the value in SI units is `(raw + offset) * scale`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceReading {
    pub device: Device,
    /// The device's own sample counter: consecutive readings differ by one, so a gap is a
    /// lost reading. Gyro reading `n` covers the interval from sample `n - 1` to `n`.
    pub seq: u64,
    /// The sample instant on the machine's monotonic clock (the data-ready interrupt's
    /// timestamp, with its jitter), ns.
    pub timestamp_ns: i64,
    pub quantity: Quantity,
    /// Counts per axis (an encoder uses axis 0); integral for a quantising device, the
    /// value itself for an ideal one (`scale` 1, `offset` 0).
    pub raw: [f64; 3],
    /// SI units per count: rad/s, rad.
    pub scale: f64,
    /// Counts added before scaling.
    pub offset: f64,
}

impl DeviceReading {
    /// The value of `axis` in SI units (rad/s or rad).
    pub fn value(&self, axis: usize) -> f64 {
        if self.offset == 0.0 {
            self.raw[axis] * self.scale
        } else {
            (self.raw[axis] + self.offset) * self.scale
        }
    }

    /// The three axes' values in SI units.
    pub fn values(&self) -> crate::frames::Vec3 {
        crate::frames::Vec3::new(self.value(0), self.value(1), self.value(2))
    }
}
