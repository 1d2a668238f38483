//! Attitude from IMU B (model.md section 8): compensate with the current estimates, express
//! each interval's rotation in the body frame, and integrate a quaternion with the exact
//! rotation-vector step plus a two-sample coning correction.

use crate::frames::{Vec3, body_to_platform_a, mounting_delta, rotation_x};
use crate::state::GyroErrors;
use nalgebra::UnitQuaternion;

/// The body's rotation over one sample interval, from IMU B's mean rate over it and the
/// encoder B angles at both ends. `errors` compensates the reading; `GyroErrors::ZERO`
/// gives the raw, uncompensated increment. None if the estimated model is singular.
pub fn body_increment_from_b(
    gyro_b_rad_s: &Vec3,
    encoder_b_start_rad: f64,
    encoder_b_end_rad: f64,
    dt_s: f64,
    errors: &GyroErrors,
) -> Option<Vec3> {
    let platform_rate = errors.b.compensate(gyro_b_rad_s)?;
    let mid = 0.5 * (encoder_b_start_rad + encoder_b_end_rad);
    // In the delta-turned frame: C_delta w + phid_B e_x; the encoder gives the platform's
    // own turn over the interval exactly, without differentiating its noise.
    let mut increment = rotation_x(mid).transpose() * platform_rate * dt_s;
    increment.x -= encoder_b_end_rad - encoder_b_start_rad;
    Some(mounting_delta(errors.delta_rad).transpose() * increment)
}

/// The body's rotation over one sample interval from IMU A, the spare: its compensated
/// platform rate `C_b^pA(phi_A) (w + phid_A e_y)` (model.md, equation 1) turned back to the
/// body with the interval's mid angle, less platform A's own turn about body y. IMU A's
/// axis is the body's y axis, so no mounting angle enters. None if the model is singular.
pub fn body_increment_from_a(
    gyro_a_rad_s: &Vec3,
    encoder_a_start_rad: f64,
    encoder_a_end_rad: f64,
    dt_s: f64,
    errors: &GyroErrors,
) -> Option<Vec3> {
    let platform_rate = errors.a.compensate(gyro_a_rad_s)?;
    let mid = 0.5 * (encoder_a_start_rad + encoder_a_end_rad);
    let mut increment = body_to_platform_a(mid).transpose() * platform_rate * dt_s;
    increment.y -= encoder_a_end_rad - encoder_a_start_rad;
    Some(increment)
}

/// Increments kept for the body rate held over unusable intervals.
const RECENT_INCREMENTS: usize = 64;

/// The newest increments left out of the held body rate: data that went stuck is found only
/// after three repeats (the pipeline's input checks), and increments made with a frozen
/// encoder angle carry the platform's own rate.
const HOLD_SKIPS_NEWEST: usize = 4;

/// Quaternion integrator (body to reference frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeIntegrator {
    attitude: UnitQuaternion<f64>,
    previous_increment: Option<Vec3>,
    /// The last increments stepped (a ring, `recent_count` of them valid).
    recent: [Vec3; RECENT_INCREMENTS],
    recent_next: usize,
    recent_count: usize,
    /// The increment being held over unusable intervals.
    held: Option<Vec3>,
}

impl AttitudeIntegrator {
    pub fn new(initial: UnitQuaternion<f64>) -> AttitudeIntegrator {
        AttitudeIntegrator {
            attitude: initial,
            previous_increment: None,
            recent: [Vec3::zeros(); RECENT_INCREMENTS],
            recent_next: 0,
            recent_count: 0,
            held: None,
        }
    }

    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.attitude
    }

    /// Applies one interval's body increment `dtheta` (rad). The rotation vector is
    /// `dtheta + dtheta_prev x dtheta / 12`; the quaternion is renormalised every step.
    pub fn step(&mut self, dtheta: &Vec3) {
        self.held = None;
        self.recent[self.recent_next] = *dtheta;
        self.recent_next = (self.recent_next + 1) % RECENT_INCREMENTS;
        self.recent_count = (self.recent_count + 1).min(RECENT_INCREMENTS);
        self.advance(dtheta);
    }

    /// Holds the body rate over an interval whose readings cannot be used. One interval's
    /// increment is as noisy as two encoder readings' difference (20 arcsec each: about a
    /// 0.14 rad/s rate at 1 kHz, which held for 2 s would cost 0.3 rad), so the rate held is
    /// the mean of the last increments, less the newest few (see `HOLD_SKIPS_NEWEST`),
    /// taken when the hold begins and kept while it lasts.
    pub fn hold_body_rate(&mut self) {
        if self.held.is_none() && self.recent_count > 0 {
            let skip = HOLD_SKIPS_NEWEST.min(self.recent_count - 1);
            let used = self.recent_count - skip;
            let sum: Vec3 = (skip..self.recent_count)
                .map(|back| {
                    self.recent
                        [(self.recent_next + RECENT_INCREMENTS - 1 - back) % RECENT_INCREMENTS]
                })
                .sum();
            self.held = Some(sum / used as f64);
        }
        if let Some(h) = self.held {
            self.advance(&h);
        }
    }

    fn advance(&mut self, dtheta: &Vec3) {
        let rotation_vector = match self.previous_increment {
            Some(prev) => dtheta + prev.cross(dtheta) / 12.0,
            None => *dtheta,
        };
        self.attitude = UnitQuaternion::new_normalize(
            *(self.attitude * UnitQuaternion::from_scaled_axis(rotation_vector)).quaternion(),
        );
        self.previous_increment = Some(*dtheta);
    }

    /// Forgets the previous increment (after a gap, the coning term has no partner).
    pub fn break_sequence(&mut self) {
        self.previous_increment = None;
    }
}

/// Angle of the rotation between two attitudes, rad.
pub fn attitude_error_rad(estimate: &UnitQuaternion<f64>, truth: &UnitQuaternion<f64>) -> f64 {
    estimate.angle_to(truth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_rate_about_one_axis_is_exact() {
        let mut integrator = AttitudeIntegrator::new(UnitQuaternion::identity());
        let dtheta = Vec3::new(0.0, 0.0, 1e-3);
        for _ in 0..1000 {
            integrator.step(&dtheta);
        }
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0);
        assert!(attitude_error_rad(&integrator.attitude(), &expected) < 1e-12);
    }

    /// Both triads read the same body motion: an error-free A and B give the same body
    /// increment, their platforms turning about different axes.
    #[test]
    fn the_spare_sees_the_same_body_rotation() {
        let w = Vec3::new(0.1, -0.2, 0.3);
        let (phi_a, phid_a, phi_b, phid_b, dt) = (0.3, 0.5, -0.4, 0.2, 1e-3);
        let (a0, a1) = (phi_a - phid_a * dt / 2.0, phi_a + phid_a * dt / 2.0);
        let (b0, b1) = (phi_b - phid_b * dt / 2.0, phi_b + phid_b * dt / 2.0);
        let reading_a = body_to_platform_a(phi_a) * (w + Vec3::new(0.0, phid_a, 0.0));
        let reading_b = rotation_x(phi_b) * (w + Vec3::new(phid_b, 0.0, 0.0));
        let from_a = body_increment_from_a(&reading_a, a0, a1, dt, &GyroErrors::ZERO).unwrap();
        let from_b = body_increment_from_b(&reading_b, b0, b1, dt, &GyroErrors::ZERO).unwrap();
        assert!((from_a - w * dt).norm() < 1e-15, "{from_a}");
        assert!((from_b - w * dt).norm() < 1e-15, "{from_b}");
    }

    #[test]
    fn platform_turn_is_removed() {
        // A still body, platform B turning: the body increment is zero.
        let phi0: f64 = 0.2;
        let phi1: f64 = 0.2005;
        let rate = Vec3::new((phi1 - phi0) / 1e-3, 0.0, 0.0);
        let inc = body_increment_from_b(&rate, phi0, phi1, 1e-3, &GyroErrors::ZERO).unwrap();
        assert!(inc.norm() < 1e-15);
    }
}
