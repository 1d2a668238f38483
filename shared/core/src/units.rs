//! Unit conversions, done once at the edge.
//!
//! Inside the library every quantity is SI (rad, rad/s, s, dimensionless ratios). Scenario
//! files and reports use datasheet units; the names of the functions here say which.

use std::f64::consts::PI;

/// Radians per degree.
pub const RAD_PER_DEG: f64 = PI / 180.0;
/// Radians per arcsecond.
pub const RAD_PER_ARCSEC: f64 = PI / (180.0 * 3600.0);
/// Rad/s per deg/h.
pub const RAD_S_PER_DEG_H: f64 = RAD_PER_DEG / 3600.0;
/// Dimensionless ratio per ppm.
pub const PER_PPM: f64 = 1e-6;
/// Radians per milliradian.
pub const RAD_PER_MRAD: f64 = 1e-3;

pub fn deg_h_to_rad_s(deg_h: f64) -> f64 {
    deg_h * RAD_S_PER_DEG_H
}

pub fn rad_s_to_deg_h(rad_s: f64) -> f64 {
    rad_s / RAD_S_PER_DEG_H
}

pub fn ppm_to_ratio(ppm: f64) -> f64 {
    ppm * PER_PPM
}

pub fn ratio_to_ppm(ratio: f64) -> f64 {
    ratio / PER_PPM
}

pub fn mrad_to_rad(mrad: f64) -> f64 {
    mrad * RAD_PER_MRAD
}

pub fn rad_to_mrad(rad: f64) -> f64 {
    rad / RAD_PER_MRAD
}

pub fn arcsec_to_rad(arcsec: f64) -> f64 {
    arcsec * RAD_PER_ARCSEC
}

pub fn rad_to_arcsec(rad: f64) -> f64 {
    rad / RAD_PER_ARCSEC
}

/// Per-sample standard deviation (rad/s) of a gyro whose output is the mean rate over each
/// sample interval, from the datasheet angle random walk:
/// `sigma = ARW[deg/sqrt(h)] * (pi/180) / 60 * sqrt(f_sample)` (model.md section 5).
pub fn arw_to_sample_sigma_rad_s(arw_deg_sqrt_h: f64, sample_rate_hz: f64) -> f64 {
    arw_deg_sqrt_h * RAD_PER_DEG / 60.0 * sample_rate_hz.sqrt()
}

/// One least significant bit of an encoder with `bits` of resolution over a full turn.
pub fn encoder_lsb_rad(bits: u32) -> f64 {
    2.0 * PI / 2f64.powi(bits as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        assert!((rad_s_to_deg_h(deg_h_to_rad_s(100.0)) - 100.0).abs() < 1e-12);
        assert!((ratio_to_ppm(ppm_to_ratio(1000.0)) - 1000.0).abs() < 1e-9);
        assert!((rad_to_arcsec(arcsec_to_rad(20.0)) - 20.0).abs() < 1e-12);
        assert!((rad_to_mrad(mrad_to_rad(1.0)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn known_values() {
        // 1 deg/h is 4.848 microradian per second.
        assert!((deg_h_to_rad_s(1.0) - 4.848_136_811e-6).abs() < 1e-14);
        // 0.3 deg/sqrt(h) at 1 kHz: 8.73e-5 rad/sqrt(s) * sqrt(1000).
        let sigma = arw_to_sample_sigma_rad_s(0.3, 1000.0);
        assert!((sigma - 2.7596e-3).abs() < 1e-6, "{sigma}");
        assert!((encoder_lsb_rad(16) - 9.5874e-5).abs() < 1e-8);
    }
}
