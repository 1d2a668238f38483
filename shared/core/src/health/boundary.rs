//! The encoder angles at a parity window's boundary, smoothed.
//!
//! A window's difference of the two triads' body rotations holds each platform's turn over
//! the window, which the encoders give as their end angle minus their start angle: the
//! encoder noise of two single readings (20 arcsec each in the default scenario, against a
//! gyro noise of about 13 arcsec per triad over 0.5 s). The platforms turn smoothly (a
//! sinusoidal profile, tens of seconds long, held by the motor loop), so a quadratic in
//! time fitted to the readings around the boundary gives its angle with the noise of many:
//! a Savitzky-Golay estimate, `sigma^2 [(X^T X)^-1]_00` in variance, about a twentieth of a
//! reading's over 25 samples each side.

use nalgebra::{Matrix3, Vector3};

/// The most samples either side of a boundary the fit uses.
pub const MAX_HALF_WIDTH: usize = 64;
const RING: usize = 2 * MAX_HALF_WIDTH + 1;

/// The fit at the middle of the ring: each encoder's smoothed angle less its own reading
/// there, and the smoothed angle's variance as a fraction of one reading's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothedBoundary {
    pub correction_a_rad: f64,
    pub correction_b_rad: f64,
    pub variance_factor: f64,
}

/// The last `2 half_width + 1` samples' times and encoder angles.
#[derive(Debug, Clone)]
pub struct BoundarySmoother {
    half_width: usize,
    /// (time s, encoder A rad, encoder B rad), oldest first once full.
    ring: [(f64, f64, f64); RING],
    next: usize,
    len: usize,
}

impl BoundarySmoother {
    /// `half_width` samples either side (at most [`MAX_HALF_WIDTH`]; zero smooths nothing).
    pub fn new(half_width: usize) -> BoundarySmoother {
        BoundarySmoother {
            half_width: half_width.min(MAX_HALF_WIDTH),
            ring: [(0.0, 0.0, 0.0); RING],
            next: 0,
            len: 0,
        }
    }

    pub fn half_width(&self) -> usize {
        self.half_width
    }

    /// Forgets the samples (after a gap: the fit must not span it).
    pub fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
    }

    pub fn push(&mut self, time_s: f64, encoder_a_rad: f64, encoder_b_rad: f64) {
        let span = 2 * self.half_width + 1;
        self.ring[self.next] = (time_s, encoder_a_rad, encoder_b_rad);
        self.next = (self.next + 1) % span;
        self.len = (self.len + 1).min(span);
    }

    /// The fit at the sample `half_width` before the newest; None until that many samples
    /// either side of it are here, or if their times do not fix a quadratic.
    pub fn middle(&self) -> Option<SmoothedBoundary> {
        let span = 2 * self.half_width + 1;
        if self.len < span {
            return None;
        }
        if self.half_width == 0 {
            return Some(SmoothedBoundary {
                correction_a_rad: 0.0,
                correction_b_rad: 0.0,
                variance_factor: 1.0,
            });
        }
        let at = |k: usize| self.ring[(self.next + k) % span];
        let (t_mid, a_mid, b_mid) = at(self.half_width);
        // Times relative to the middle, in units of the half span, for a well-conditioned
        // normal matrix.
        let scale_s = (at(span - 1).0 - at(0).0) / 2.0;
        if scale_s.is_nan() || scale_s <= 0.0 {
            return None;
        }
        let mut normal = Matrix3::<f64>::zeros();
        let mut rhs_a = Vector3::<f64>::zeros();
        let mut rhs_b = Vector3::<f64>::zeros();
        for k in 0..span {
            let (t, a, b) = at(k);
            let tau = (t - t_mid) / scale_s;
            let x = Vector3::new(1.0, tau, tau * tau);
            normal += x * x.transpose();
            // Angles relative to the middle reading: small numbers, exact differences.
            rhs_a += x * (a - a_mid);
            rhs_b += x * (b - b_mid);
        }
        let inverse = normal.try_inverse()?;
        Some(SmoothedBoundary {
            correction_a_rad: (inverse * rhs_a)[0],
            correction_b_rad: (inverse * rhs_b)[0],
            variance_factor: inverse[(0, 0)],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quadratic is fitted exactly: the correction is the middle reading's own error.
    #[test]
    fn a_quadratic_track_gives_the_middle_readings_error() {
        let mut s = BoundarySmoother::new(5);
        for k in 0..11 {
            let t = 0.001 * k as f64;
            let angle = 0.3 + 0.5 * t - 2.0 * t * t;
            let error = if k == 5 { 1e-4 } else { 0.0 };
            s.push(t, angle + error, -angle);
        }
        let m = s.middle().unwrap();
        // The middle reading's 1e-4 enters the fit with its own weight, so the correction
        // is -1e-4 (1 - w0), w0 being the variance factor.
        assert!((m.correction_a_rad + 1e-4 * (1.0 - m.variance_factor)).abs() < 1e-12);
        assert!(m.correction_b_rad.abs() < 1e-12);
        // 11 points: 3 (3 m^2 + 3 m - 1) / ((2m - 1)(2m + 1)(2m + 3)) with m = 5.
        assert!((m.variance_factor - 3.0 * 89.0 / (9.0 * 11.0 * 13.0)).abs() < 1e-12);
    }

    #[test]
    fn nothing_until_both_sides_are_here() {
        let mut s = BoundarySmoother::new(3);
        for k in 0..6 {
            s.push(k as f64, 0.0, 0.0);
            assert!(s.middle().is_none());
        }
        s.push(6.0, 0.0, 0.0);
        assert!(s.middle().is_some());
        s.clear();
        assert!(s.middle().is_none());
    }
}
