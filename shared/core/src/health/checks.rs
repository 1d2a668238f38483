//! Per-device plausibility checks on each aligned sample: what one device's own stream
//! reveals. A gyro axis repeating its reading exactly (real noise never does), pegged at its
//! range, or jumping further from one sample to the next than the motion and the noise
//! allow; an encoder repeating while its platform should move, or jumping; a platform
//! falling behind its modulation profile (a stalled or weak motor).

use crate::devices::faults::DEFAULT_GYRO_RANGE_DEG_S;
use crate::filter::FilterSettings;
use crate::frames::Vec3;
use crate::motion::ModulationProfile;
use crate::sample::SensorSample;
use crate::scenario::Scenario;
use crate::units::RAD_PER_DEG;

/// What a check found on one part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Findings(pub u8);

impl Findings {
    pub const STUCK: Findings = Findings(1);
    pub const SATURATED: Findings = Findings(2);
    /// A jump between consecutive readings beyond motion and noise (spikes, noise bursts,
    /// missed counts).
    pub const JUMP: Findings = Findings(4);
    /// A platform off its modulation profile.
    pub const TRACKING: Findings = Findings(8);

    const NAMES: [(Findings, &'static str); 4] = [
        (Findings::STUCK, "stuck"),
        (Findings::SATURATED, "saturated"),
        (Findings::JUMP, "jump"),
        (Findings::TRACKING, "off its profile"),
    ];

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    pub fn contains(self, other: Findings) -> bool {
        self.0 & other.0 == other.0
    }

    fn insert(&mut self, other: Findings) {
        self.0 |= other.0;
    }

    /// "stuck, jump".
    pub fn describe(self) -> String {
        let names: Vec<_> = Findings::NAMES
            .iter()
            .filter(|(f, _)| self.contains(*f))
            .map(|(_, n)| *n)
            .collect();
        names.join(", ")
    }
}

/// One sample's findings, per part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SampleFindings {
    pub imu_a: Findings,
    pub imu_b: Findings,
    pub encoder_a: Findings,
    pub encoder_b: Findings,
    pub motor_a: Findings,
    pub motor_b: Findings,
}

/// Thresholds, derived once from the scenario's noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckSettings {
    /// A reading at or beyond this is saturated, rad/s.
    pub gyro_saturation_rad_s: f64,
    /// Largest plausible change of a gyro axis between samples, rad/s.
    pub gyro_jump_rad_s: f64,
    /// Exact repeats of a gyro axis that make it stuck.
    pub gyro_stuck_repeats: u32,
    /// Largest plausible second difference of an encoder angle, rad.
    pub encoder_jump_rad: f64,
    /// Exact repeats of an encoder reading, while its platform should turn, that make it
    /// stuck.
    pub encoder_stuck_repeats: u32,
    /// A platform further than this from its profile is off it, rad.
    pub tracking_limit_rad: f64,
}

impl CheckSettings {
    pub fn from_scenario(s: &Scenario) -> CheckSettings {
        let f = FilterSettings::from_scenario(s);
        let encoder_sigma_rad = f.encoder_variance_rad2.sqrt();
        CheckSettings {
            gyro_saturation_rad_s: 0.999 * DEFAULT_GYRO_RANGE_DEG_S * RAD_PER_DEG,
            // Eight sigmas of the difference of two readings' noise, and never less than
            // 1 deg/s: the body's and the platforms' accelerations change a reading by a
            // small part of that per sample.
            gyro_jump_rad_s: (8.0 * std::f64::consts::SQRT_2 * f.gyro_sigma_rad_s).max(RAD_PER_DEG),
            gyro_stuck_repeats: 3,
            // Ten sigmas of a second difference of white noise (sqrt(6) sigma), and at
            // least 50 arcsec.
            encoder_jump_rad: (10.0 * 6f64.sqrt() * encoder_sigma_rad).max(2.5e-4),
            encoder_stuck_repeats: 5,
            tracking_limit_rad: 0.05,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct GyroTrack {
    previous: Option<Vec3>,
    repeats: [u32; 3],
}

impl GyroTrack {
    fn check(&mut self, rate: &Vec3, c: &CheckSettings) -> Findings {
        let mut found = Findings::default();
        for i in 0..3 {
            if rate[i].abs() >= c.gyro_saturation_rad_s {
                found.insert(Findings::SATURATED);
            }
        }
        if let Some(previous) = self.previous {
            for i in 0..3 {
                self.repeats[i] = if rate[i] == previous[i] {
                    self.repeats[i] + 1
                } else {
                    0
                };
                if self.repeats[i] + 1 >= c.gyro_stuck_repeats {
                    found.insert(Findings::STUCK);
                }
                if (rate[i] - previous[i]).abs() > c.gyro_jump_rad_s {
                    found.insert(Findings::JUMP);
                }
            }
        }
        self.previous = Some(*rate);
        found
    }
}

/// Whether a platform on its profile at `profile_rate_rad_s` turns enough that its encoder
/// must not repeat a reading: below one count per ten samples it may rightly read the same
/// count.
pub fn platform_should_turn(profile_rate_rad_s: f64) -> bool {
    profile_rate_rad_s.abs() > 1e-2
}

/// One encoder's checks: repeating while its platform should turn, or jumping (its second
/// difference beyond motion and noise). The motor loop runs them on its own too.
#[derive(Debug, Clone, Copy, Default)]
pub struct EncoderCheck {
    previous: [Option<f64>; 2],
    repeats: u32,
}

impl EncoderCheck {
    /// Checks the next reading (call on every sample, in order).
    pub fn check(&mut self, angle_rad: f64, should_turn: bool, c: &CheckSettings) -> Findings {
        let mut found = Findings::default();
        if let Some(p) = self.previous[0] {
            self.repeats = if angle_rad == p { self.repeats + 1 } else { 0 };
            if should_turn && self.repeats + 1 >= c.encoder_stuck_repeats {
                found.insert(Findings::STUCK);
            }
            if let Some(pp) = self.previous[1]
                && (angle_rad - 2.0 * p + pp).abs() > c.encoder_jump_rad
            {
                found.insert(Findings::JUMP);
            }
        }
        self.previous = [Some(angle_rad), self.previous[0]];
        found
    }
}

/// The checks' memory between samples.
#[derive(Debug, Clone)]
pub struct DeviceChecks {
    settings: CheckSettings,
    profile: ModulationProfile,
    gyro_a: GyroTrack,
    gyro_b: GyroTrack,
    encoder_a: EncoderCheck,
    encoder_b: EncoderCheck,
}

impl DeviceChecks {
    pub fn new(scenario: &Scenario) -> DeviceChecks {
        DeviceChecks {
            settings: CheckSettings::from_scenario(scenario),
            profile: ModulationProfile::from_scenario(scenario),
            gyro_a: GyroTrack::default(),
            gyro_b: GyroTrack::default(),
            encoder_a: EncoderCheck::default(),
            encoder_b: EncoderCheck::default(),
        }
    }

    pub fn settings(&self) -> &CheckSettings {
        &self.settings
    }

    /// Forgets the previous readings (after a gap in the samples).
    pub fn gap(&mut self) {
        self.gyro_a = GyroTrack::default();
        self.gyro_b = GyroTrack::default();
        self.encoder_a = EncoderCheck::default();
        self.encoder_b = EncoderCheck::default();
    }

    /// Checks one sample (call on every sample, in order).
    pub fn check(&mut self, s: &SensorSample) -> SampleFindings {
        let c = self.settings;
        let reference = self.profile.at(s.time_s);
        let should_turn = platform_should_turn(reference.rate_rad_s);
        let off_profile = |angle_rad: f64| {
            if (angle_rad - reference.angle_rad).abs() > c.tracking_limit_rad {
                Findings::TRACKING
            } else {
                Findings::default()
            }
        };
        // Sample 0 holds the encoders only.
        let (imu_a, imu_b) = if s.index == 0 {
            Default::default()
        } else {
            (
                self.gyro_a.check(&s.gyro_a_rad_s, &c),
                self.gyro_b.check(&s.gyro_b_rad_s, &c),
            )
        };
        SampleFindings {
            imu_a,
            imu_b,
            encoder_a: self.encoder_a.check(s.encoder_a_rad, should_turn, &c),
            encoder_b: self.encoder_b.check(s.encoder_b_rad, should_turn, &c),
            motor_a: off_profile(s.encoder_a_rad),
            motor_b: off_profile(s.encoder_b_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::faults::{DeviceFaultKind, DeviceFaultSpec, FaultedPart};
    use crate::offline::OfflineRun;

    /// Runs the checks over 3 s with `fault` from 1 s to 2 s and counts the samples each
    /// part was flagged, before, during and after.
    fn flagged(fault: Option<DeviceFaultSpec>) -> [[u32; 3]; 6] {
        let mut s = Scenario::load(None, &["run.duration_s=3".into()]).unwrap();
        if let Some(f) = &fault {
            s.schedule(f.clone());
        }
        // The whole chain, so that the motor loop drives the platforms.
        let mut run = OfflineRun::new(&s);
        let mut checks = DeviceChecks::new(&s);
        let mut counts = [[0u32; 3]; 6];
        while let Some(step) = run.next_step() {
            let t = step.sample.time_s;
            let phase = if t < 1.0 {
                0
            } else if t < 2.0 {
                1
            } else {
                2
            };
            let f = checks.check(step.sample);
            for (part, found) in [
                f.imu_a,
                f.imu_b,
                f.encoder_a,
                f.encoder_b,
                f.motor_a,
                f.motor_b,
            ]
            .into_iter()
            .enumerate()
            {
                counts[part][phase] += u32::from(!found.is_empty());
            }
        }
        counts
    }

    #[test]
    fn a_clean_run_raises_nothing() {
        assert_eq!(flagged(None), [[0; 3]; 6]);
    }

    #[test]
    fn each_revealing_fault_is_found_on_its_part_only() {
        use DeviceFaultKind::*;
        use FaultedPart::*;
        // (part, kind, index of the part flagged, least samples flagged during the fault)
        for (part, kind, index, least) in [
            (ImuA, Stuck, 0, 990),
            (ImuB, Stuck, 1, 990),
            (ImuB, Saturated, 1, 1000),
            (ImuA, NoiseBurst, 0, 500),
            (ImuB, Spikes, 1, 20),
            (EncoderA, Stuck, 2, 900),
            (EncoderB, MissedCounts, 3, 1),
            (EncoderB, Noisy, 3, 300),
            (MotorA, Stalled, 4, 500),
        ] {
            let counts = flagged(Some(DeviceFaultSpec::new(part, kind, 1.0, 1.0)));
            let label = format!("{} {}", part.name(), kind.name());
            assert!(counts[index][1] >= least, "{label}: {counts:?}");
            assert_eq!(counts[index][0], 0, "{label}: nothing before: {counts:?}");
            // What a part's fault does downstream (a stuck encoder misleads its motor
            // loop, which shakes its gyro) stays on its own unit's side: parts 0, 2, 4
            // are A's, 1, 3, 5 are B's.
            for (other, c) in counts.iter().enumerate() {
                if other % 2 != index % 2 {
                    assert_eq!(c[1], 0, "{label}: part {other} flagged: {counts:?}");
                }
            }
        }
    }
}
