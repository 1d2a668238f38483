//! Which unit is healthy: per-device checks on each sample ([`checks`]), and, for the faults
//! no single device reveals (a bias or scale-factor step that stays plausible), a parity
//! test between the two triads' body rotations that tells IMU A from IMU B by how each
//! one's errors reach the difference ([`parity`]).

pub mod boundary;
pub mod checks;
pub mod parity;
pub mod spare;

/// One of the two gyro triads (with its encoder: the attitude from a unit needs both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    ImuA,
    ImuB,
}

impl Unit {
    pub fn name(self) -> &'static str {
        match self {
            Unit::ImuA => "imu_a",
            Unit::ImuB => "imu_b",
        }
    }

    pub fn other(self) -> Unit {
        match self {
            Unit::ImuA => Unit::ImuB,
            Unit::ImuB => Unit::ImuA,
        }
    }
}
