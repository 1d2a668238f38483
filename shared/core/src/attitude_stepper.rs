//! Which unit integrates the attitude over each sample, decided once for the offline run and
//! the pipeline's attitude process alike: [`AttitudeStepper`] owns the attitude tracks and
//! the memory of the samples before, and takes per sample what the acquisition and the
//! filter's spare logic say about it ([`AttitudeInput`]).
//!
//! * IMU B and encoder B usable, after a sample that was usable too: the spare's
//!   [`AttitudeSource`] (IMU B, IMU A, or the body rate held).
//! * IMU B's parts unusable (missing in transport, or values the checks refused), or usable
//!   again after held values (whose encoder angle is stale): IMU A over the interval if A
//!   is in with the spare logic and A's parts were usable in this sample and the one before,
//!   else the body rate held.
//! * A gap of samples that never came (the pipeline only) is integrated over the measured
//!   interval, or held once per missing interval where nothing can be integrated; a gap
//!   beyond [`MAX_BRIDGED_SAMPLES`] restarts the integration's sequence.

use crate::attitude::{
    AttitudeIntegrator, attitude_error_rad, body_increment_from_a, body_increment_from_b,
};
use crate::health::spare::AttitudeSource;
use crate::sample::SensorSample;
use crate::simulator::TruthSample;
use crate::state::GyroErrors;
use nalgebra::UnitQuaternion;

/// Longest run of missing samples bridged (integrated over, or held over); a longer gap
/// restarts the integration's sequence.
pub const MAX_BRIDGED_SAMPLES: u64 = 256;

/// Attitude integrated with the compensated and with the raw rate of IMU B.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeTracks {
    /// The nominal sample period, s.
    pub nominal_period_s: f64,
    pub compensated: AttitudeIntegrator,
    pub raw: AttitudeIntegrator,
    pub compensated_error_rad: f64,
    pub raw_error_rad: f64,
}

impl AttitudeTracks {
    pub fn new(initial: UnitQuaternion<f64>, nominal_period_s: f64) -> AttitudeTracks {
        AttitudeTracks {
            nominal_period_s,
            compensated: AttitudeIntegrator::new(initial),
            raw: AttitudeIntegrator::new(initial),
            compensated_error_rad: 0.0,
            raw_error_rad: 0.0,
        }
    }

    /// The acquisition's interval, unless a time fault moved a sample's time: then the
    /// nominal one for the samples between.
    fn interval_s(&self, previous: &SensorSample, sample: &SensorSample) -> f64 {
        let nominal_s = self.nominal_period_s * sample.index.saturating_sub(previous.index) as f64;
        let measured_s = sample.time_s - previous.time_s;
        if (measured_s - nominal_s).abs() <= 0.5 * self.nominal_period_s {
            measured_s
        } else {
            nominal_s
        }
    }

    /// Integrates one interval, ending at `sample`, that started at `previous` (over the
    /// interval between their times, which the acquisition measured).
    pub fn step(&mut self, previous: &SensorSample, sample: &SensorSample, estimate: &GyroErrors) {
        let dt_s = self.interval_s(previous, sample);
        let (start, end) = (previous.encoder_b_rad, sample.encoder_b_rad);
        match body_increment_from_b(&sample.gyro_b_rad_s, start, end, dt_s, estimate) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.compensated.step(&inc),
            _ => self.compensated.break_sequence(),
        }
        match body_increment_from_b(&sample.gyro_b_rad_s, start, end, dt_s, &GyroErrors::ZERO) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.raw.step(&inc),
            _ => self.raw.break_sequence(),
        }
    }

    /// Integrates one interval with IMU A, the spare, on the compensated track (IMU B is
    /// out); the raw track holds the body rate, having no raw B reading to integrate.
    pub fn step_from_a(
        &mut self,
        previous: &SensorSample,
        sample: &SensorSample,
        estimate: &GyroErrors,
    ) {
        let dt_s = self.interval_s(previous, sample);
        let (start, end) = (previous.encoder_a_rad, sample.encoder_a_rad);
        match body_increment_from_a(&sample.gyro_a_rad_s, start, end, dt_s, estimate) {
            Some(inc) if inc.iter().all(|v| v.is_finite()) => self.compensated.step(&inc),
            _ => self.compensated.break_sequence(),
        }
        self.raw.hold_body_rate();
    }

    /// Holds the body rate on both tracks over an interval whose readings cannot be used
    /// ([`AttitudeIntegrator::hold_body_rate`]).
    pub fn hold_last_increment(&mut self) {
        self.compensated.hold_body_rate();
        self.raw.hold_body_rate();
    }

    /// Forgets the previous increment on both tracks (after a gap too long to bridge).
    pub fn break_sequence(&mut self) {
        self.compensated.break_sequence();
        self.raw.break_sequence();
    }

    pub fn measure_against(&mut self, truth: &TruthSample) {
        self.compensated_error_rad =
            attitude_error_rad(&self.compensated.attitude(), &truth.attitude);
        self.raw_error_rad = attitude_error_rad(&self.raw.attitude(), &truth.attitude);
    }
}

/// What one sample brings to the attitude.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeInput<'a> {
    /// The sample's values (those of a part that is not usable are not read).
    pub sample: &'a SensorSample,
    /// IMU B's rate and encoder B's angle are in the sample and may be used.
    pub b_usable: bool,
    /// IMU A's rate and encoder A's angle are in the sample and may be used.
    pub a_usable: bool,
    /// The estimate that compensates the readings.
    pub estimate: &'a GyroErrors,
    /// The spare logic's choice for a sample whose IMU B parts are usable.
    pub source: AttitudeSource,
    /// Whether the spare logic has IMU A in (it may then bridge IMU B's unusable samples).
    pub imu_a_in: bool,
}

/// How the stepper integrated a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integration {
    /// The first sample: the start of the interval that follows.
    First,
    ImuB,
    /// IMU A, the spare: by the spare's choice, or bridging IMU B's unusable sample.
    ImuA,
    /// The body rate held (once per interval the sample ends).
    Held,
    /// A gap too long to bridge: nothing integrated, the sequence restarted.
    Restarted,
}

/// The attitude tracks and what the next sample's interval starts from.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeStepper {
    tracks: AttitudeTracks,
    /// The last sample stepped (a sample whose IMU B parts were unusable: the last usable
    /// sample's values, with its own index and time).
    previous: Option<SensorSample>,
    /// Whether `previous` holds the last usable values rather than its own.
    previous_held: bool,
    last_usable: Option<SensorSample>,
    /// The last sample, if IMU A and its encoder were usable in it.
    previous_a: Option<SensorSample>,
}

impl AttitudeStepper {
    pub fn new(initial: UnitQuaternion<f64>, nominal_period_s: f64) -> AttitudeStepper {
        AttitudeStepper {
            tracks: AttitudeTracks::new(initial, nominal_period_s),
            previous: None,
            previous_held: false,
            last_usable: None,
            previous_a: None,
        }
    }

    pub fn tracks(&self) -> &AttitudeTracks {
        &self.tracks
    }

    /// Measures both tracks against the truth of the last sample stepped.
    pub fn measure_against(&mut self, truth: &TruthSample) {
        self.tracks.measure_against(truth);
    }

    /// Integrates the interval that `input.sample` ends.
    pub fn step(&mut self, input: &AttitudeInput) -> Integration {
        let sample = input.sample;
        let tracks = &mut self.tracks;
        let how = match &self.previous {
            None => Integration::First,
            Some(previous) => {
                let gap = sample.index.saturating_sub(previous.index);
                // IMU A over this interval, if it was usable at both its ends.
                let previous_a = self
                    .previous_a
                    .filter(|p| input.imu_a_in && input.a_usable && p.index + 1 == sample.index);
                let mut hold = || {
                    for _ in 0..gap {
                        tracks.hold_last_increment();
                    }
                    Integration::Held
                };
                if !(1..=MAX_BRIDGED_SAMPLES).contains(&gap) {
                    tracks.break_sequence();
                    Integration::Restarted
                } else if input.b_usable && !self.previous_held {
                    match input.source {
                        AttitudeSource::ImuB => {
                            tracks.step(previous, sample, input.estimate);
                            Integration::ImuB
                        }
                        AttitudeSource::ImuA => {
                            tracks.step_from_a(previous, sample, input.estimate);
                            Integration::ImuA
                        }
                        AttitudeSource::Hold => hold(),
                    }
                } else {
                    // IMU B's parts unusable, or back after held values whose encoder
                    // angle is stale (the platform's turn since then, up to 0.66 rad/s,
                    // cannot be taken out of this interval's reading).
                    match previous_a {
                        Some(previous_a) => {
                            tracks.step_from_a(&previous_a, sample, input.estimate);
                            Integration::ImuA
                        }
                        None => hold(),
                    }
                }
            }
        };
        let stepped = if input.b_usable {
            self.last_usable = Some(*sample);
            *sample
        } else {
            // The last usable sample's values held over this interval.
            let mut held = self.last_usable.unwrap_or_default();
            held.index = sample.index;
            held.time_s = sample.time_s;
            held
        };
        self.previous_a = input.a_usable.then_some(*sample);
        self.previous_held = !input.b_usable;
        self.previous = Some(stepped);
        how
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::Vec3;

    /// A still body and still platforms, each triad reading `rate` about its own z axis
    /// (body z for IMU B at zero platform angle; for IMU A, see `body_to_platform_a`).
    fn sample(index: u64, rate_a: f64, rate_b: f64) -> SensorSample {
        SensorSample {
            index,
            time_s: index as f64 * 1e-3,
            gyro_a_rad_s: Vec3::new(0.0, 0.0, rate_a),
            gyro_b_rad_s: Vec3::new(0.0, 0.0, rate_b),
            ..Default::default()
        }
    }

    fn input(s: &SensorSample, b_usable: bool, imu_a_in: bool) -> AttitudeInput<'_> {
        AttitudeInput {
            sample: s,
            b_usable,
            a_usable: true,
            estimate: &GyroErrors::ZERO,
            source: AttitudeSource::ImuB,
            imu_a_in,
        }
    }

    /// Over samples whose IMU B parts are unusable, IMU A carries the attitude if it is in,
    /// else the rate is held; B's readings there (a wild value) are never read.
    #[test]
    fn imu_b_unusable_is_bridged_with_a_only_when_a_is_in() {
        let ran = |imu_a_in: bool| {
            let mut stepper = AttitudeStepper::new(UnitQuaternion::identity(), 1e-3);
            let mut how = Vec::new();
            for k in 0..20 {
                let b_usable = !(5..10).contains(&k);
                let s = sample(k, 0.5, if b_usable { 0.1 } else { 1e3 });
                how.push(stepper.step(&input(&s, b_usable, imu_a_in)));
            }
            (stepper.tracks().compensated.attitude(), how)
        };
        let (bridged, how) = ran(true);
        assert_eq!(how[0], Integration::First);
        assert!(how[1..5].iter().all(|h| *h == Integration::ImuB));
        // The gap, and the sample after it (its interval starts at held values).
        assert!(
            how[5..11].iter().all(|h| *h == Integration::ImuA),
            "{how:?}"
        );
        assert!(how[11..].iter().all(|h| *h == Integration::ImuB));
        let (held, how) = ran(false);
        assert!(
            how[5..11].iter().all(|h| *h == Integration::Held),
            "{how:?}"
        );
        // Both never read B's wild value; the bridged one turned with A's larger rate.
        assert!(held.angle() < 20.0 * 0.1 * 1e-3 + 1e-12, "{}", held.angle());
        assert!(
            bridged.angle() > held.angle() + 5.0 * 0.3e-3,
            "{}",
            bridged.angle()
        );
    }

    /// A gap of samples that never came is held once per missing interval where it cannot
    /// be integrated, and restarts the sequence beyond what may be bridged.
    #[test]
    fn gaps_are_held_per_interval_or_restarted() {
        let mut stepper = AttitudeStepper::new(UnitQuaternion::identity(), 1e-3);
        for k in 0..10 {
            stepper.step(&input(&sample(k, 0.0, 0.1), true, false));
        }
        let before = stepper.tracks().compensated.attitude().angle();
        // B unusable at 13, after 10..12 never came: held over the 4 intervals from 9.
        let s = sample(13, 0.0, 0.0);
        assert_eq!(
            stepper.step(&input(&s, false, true)),
            Integration::Held,
            "A's previous sample is not the one before"
        );
        let turned = stepper.tracks().compensated.attitude().angle() - before;
        assert!((turned - 4.0 * 0.1e-3).abs() < 1e-9, "{turned}");
        let far = sample(13 + MAX_BRIDGED_SAMPLES + 1, 0.0, 0.1);
        assert_eq!(
            stepper.step(&input(&far, true, true)),
            Integration::Restarted
        );
    }
}
