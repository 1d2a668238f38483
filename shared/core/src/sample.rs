//! The filter's input: one sample interval of the master triad (IMU B), both triads' mean
//! rates over it and both encoder angles at its end, on one time base. The acquisition
//! makes it from the devices' own streams (`devices::align`).

use crate::frames::Vec3;

/// Both triads' mean rates over the interval that ends at `time_s`, and both encoder angles
/// at `time_s`. Sample 0 carries encoder angles only (no interval has elapsed); its gyro
/// fields are zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    pub index: u64,
    pub time_s: f64,
    pub gyro_a_rad_s: Vec3,
    pub gyro_b_rad_s: Vec3,
    pub encoder_a_rad: f64,
    pub encoder_b_rad: f64,
    /// Each encoder angle's noise variance in units of one reading's: 1 for a reading taken
    /// at `time_s`, less for one interpolated between two readings (`devices::interpolate`).
    pub encoder_variance_scale: [f64; 2],
}

impl Default for SensorSample {
    fn default() -> Self {
        SensorSample {
            index: 0,
            time_s: 0.0,
            gyro_a_rad_s: Vec3::zeros(),
            gyro_b_rad_s: Vec3::zeros(),
            encoder_a_rad: 0.0,
            encoder_b_rad: 0.0,
            encoder_variance_scale: [1.0; 2],
        }
    }
}
