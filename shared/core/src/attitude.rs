//! Attitude from IMU B (model.md section 8): compensate with the current estimates, express
//! each interval's rotation in the body frame, and integrate a quaternion with the exact
//! rotation-vector step plus a two-sample coning correction.

use crate::frames::{Vec3, mounting_delta, rotation_x};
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

/// Quaternion integrator (body to reference frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeIntegrator {
    attitude: UnitQuaternion<f64>,
    previous_increment: Option<Vec3>,
}

impl AttitudeIntegrator {
    pub fn new(initial: UnitQuaternion<f64>) -> AttitudeIntegrator {
        AttitudeIntegrator {
            attitude: initial,
            previous_increment: None,
        }
    }

    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.attitude
    }

    /// Applies one interval's body increment `dtheta` (rad). The rotation vector is
    /// `dtheta + dtheta_prev x dtheta / 12`; the quaternion is renormalised every step.
    pub fn step(&mut self, dtheta: &Vec3) {
        let rotation_vector = match self.previous_increment {
            Some(prev) => dtheta + prev.cross(dtheta) / 12.0,
            None => *dtheta,
        };
        self.attitude = UnitQuaternion::new_normalize(
            *(self.attitude * UnitQuaternion::from_scaled_axis(rotation_vector)).quaternion(),
        );
        self.previous_increment = Some(*dtheta);
    }

    /// Applies the previous increment once more (nothing, if there is none).
    pub fn repeat_last_increment(&mut self) {
        if let Some(previous) = self.previous_increment {
            self.step(&previous);
        }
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
