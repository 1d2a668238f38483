//! The true motion: the vehicle's body rate and the platforms' modulation profile.

use crate::frames::Vec3;
use crate::scenario::Scenario;
use crate::units::RAD_PER_DEG;
use std::f64::consts::TAU;

/// Body rate `w_b(t) = A sin(2 pi f t + phase)`, per axis (the paper's simulation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyMotion {
    pub amplitude_rad_s: Vec3,
    pub frequency_hz: Vec3,
    pub phase_rad: Vec3,
}

impl BodyMotion {
    pub fn from_scenario(s: &Scenario) -> BodyMotion {
        BodyMotion {
            amplitude_rad_s: Vec3::from(s.motion.body_rate_amplitude_rad_s),
            frequency_hz: Vec3::from(s.motion.body_rate_frequency_hz),
            phase_rad: Vec3::from(s.motion.body_rate_phase_deg) * RAD_PER_DEG,
        }
    }

    pub fn body_rate_rad_s(&self, t_s: f64) -> Vec3 {
        Vec3::from_fn(|i, _| {
            self.amplitude_rad_s[i] * (TAU * self.frequency_hz[i] * t_s + self.phase_rad[i]).sin()
        })
    }
}

/// The modulation profile both platforms track: `phi(t) = A sin(2 pi t / T)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModulationProfile {
    pub amplitude_rad: f64,
    pub period_s: f64,
}

/// Angle, rate and acceleration of a platform at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlatformKinematics {
    pub angle_rad: f64,
    pub rate_rad_s: f64,
    pub acceleration_rad_s2: f64,
}

impl ModulationProfile {
    pub fn from_scenario(s: &Scenario) -> ModulationProfile {
        ModulationProfile {
            amplitude_rad: s.platform.amplitude_deg * RAD_PER_DEG,
            period_s: s.platform.period_s,
        }
    }

    pub fn at(&self, t_s: f64) -> PlatformKinematics {
        let w = TAU / self.period_s;
        let (s, c) = (w * t_s).sin_cos();
        PlatformKinematics {
            angle_rad: self.amplitude_rad * s,
            rate_rad_s: self.amplitude_rad * w * c,
            acceleration_rad_s2: -self.amplitude_rad * w * w * s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_motion() {
        let s = Scenario::default();
        let m = BodyMotion::from_scenario(&s);
        let w = m.body_rate_rad_s(0.0);
        assert!(w.x.abs() < 1e-15 && w.y.abs() < 1e-15 && (w.z - 0.2).abs() < 1e-15);
        let p = ModulationProfile::from_scenario(&s).at(15.0 / 4.0);
        assert!((p.angle_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(p.rate_rad_s.abs() < 1e-12);
    }
}
