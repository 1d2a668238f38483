//! The attitude process's core: pair each sensor sample with the estimate the filter made
//! from it, and integrate IMU B compensated with that estimate (and raw). Pairing by sample
//! index makes the result independent of arrival order, hence equal to the offline run's.
//! When the filter is away, or its estimate was rejected, the sample is integrated with the
//! last good estimate instead and flagged degraded; a sample whose values are unusable is
//! integrated with the last good sample's values (the rate held), also flagged degraded; a
//! sample that never comes is skipped once a later one is overdue.

use crate::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg, flags};
use crate::pipeline::convert::message_to_sample;
use dimu_core::health::spare::AttitudeSource;
use dimu_core::offline::AttitudeTracks;
use dimu_core::scenario::Scenario;
use dimu_core::state::{GyroErrors, StateVector};
use dimu_core::units::RAD_PER_DEG;
use nalgebra::UnitQuaternion;

const RING: usize = 256;
/// Longest run of missing samples bridged by holding the next sample's rate over it.
const MAX_BRIDGED_SAMPLES: u64 = RING as u64;

/// A sample index, its estimate's errors (None if the estimate was rejected), and whether
/// the filter's spare logic put the attitude on IMU A for it.
type EstimateSlot = (u64, Option<GyroErrors>, AttitudeSource);

pub struct AttitudeTask {
    samples: Box<[Option<SensorSampleMsg>; RING]>,
    estimates: Box<[Option<EstimateSlot>; RING]>,
    last_usable_sample: Option<SensorSampleMsg>,
    /// The highest sample index seen.
    newest_index: u64,
    next: u64,
    previous: Option<SensorSampleMsg>,
    tracks: AttitudeTracks,
    last_good: GyroErrors,
    last_good_index: u64,
}

impl AttitudeTask {
    pub fn new(scenario: &Scenario) -> AttitudeTask {
        let [x, y, z] = scenario
            .motion
            .initial_attitude_xyz_deg
            .map(|d| d * RAD_PER_DEG);
        AttitudeTask {
            samples: Box::new([None; RING]),
            estimates: Box::new([None; RING]),
            last_usable_sample: None,
            newest_index: 0,
            next: 0,
            previous: None,
            tracks: AttitudeTracks::new(
                UnitQuaternion::from_euler_angles(x, y, z),
                scenario.sample_period_s(),
            ),
            last_good: GyroErrors::ZERO,
            last_good_index: 0,
        }
    }

    pub fn on_sample(&mut self, sample: &SensorSampleMsg) {
        self.newest_index = self.newest_index.max(sample.sample_index);
        self.last_usable_sample = Some(*sample);
        self.samples[sample.sample_index as usize % RING] = Some(*sample);
    }

    /// A sample whose values must not be used: it is integrated with the last usable
    /// sample's rates and encoder angles, flagged degraded.
    pub fn on_unusable_sample(&mut self, sample: &SensorSampleMsg) {
        let mut held = *sample;
        match &self.last_usable_sample {
            Some(good) => {
                held.gyro_a_rad_s = good.gyro_a_rad_s;
                held.gyro_b_rad_s = good.gyro_b_rad_s;
                held.encoder_a_rad = good.encoder_a_rad;
                held.encoder_b_rad = good.encoder_b_rad;
            }
            None => {
                held.gyro_a_rad_s = [0.0; 3];
                held.gyro_b_rad_s = [0.0; 3];
                held.encoder_a_rad = 0.0;
                held.encoder_b_rad = 0.0;
            }
        }
        held.flags |= flags::DEGRADED;
        self.newest_index = self.newest_index.max(sample.sample_index);
        self.samples[sample.sample_index as usize % RING] = Some(held);
    }

    pub fn on_estimate(&mut self, estimate: &EstimateMsg) {
        let errors = GyroErrors::from_state(&StateVector::from_column_slice(&estimate.state));
        let source = if estimate.flags & flags::ATTITUDE_FROM_A != 0 {
            AttitudeSource::ImuA
        } else if estimate.flags & flags::ATTITUDE_HELD != 0 {
            AttitudeSource::Hold
        } else {
            AttitudeSource::ImuB
        };
        self.estimates[estimate.sample_index as usize % RING] =
            Some((estimate.sample_index, Some(errors), source));
    }

    /// The estimate of `sample_index` was rejected: its sample goes on with the last good
    /// one, at once rather than after the patience.
    pub fn on_rejected_estimate(&mut self, sample_index: u64) {
        self.estimates[sample_index as usize % RING] =
            Some((sample_index, None, AttitudeSource::ImuB));
    }

    /// If the next sample never came but a later one has waited longer than `patience_ns`
    /// (at monotonic `now_ns`), moves on to the earliest later one. True if it skipped.
    pub fn skip_missing(&mut self, now_ns: u64, patience_ns: u64) -> bool {
        if self.waiting_sample().is_some() || self.newest_index <= self.next {
            return false;
        }
        let later = self
            .samples
            .iter()
            .flatten()
            .filter(|s| s.sample_index > self.next)
            .min_by_key(|s| s.sample_index);
        match later {
            Some(s) if now_ns.saturating_sub(s.header.sample_time_ns) > patience_ns => {
                self.next = s.sample_index;
                true
            }
            _ => false,
        }
    }

    /// The sample waiting for its estimate, if any.
    pub fn waiting_sample(&self) -> Option<&SensorSampleMsg> {
        self.samples[self.next as usize % RING]
            .as_ref()
            .filter(|s| s.sample_index == self.next)
    }

    /// Integrates the next sample if both it and its estimate are here.
    pub fn next_output(&mut self) -> Option<AttitudeMsg> {
        let sample = *self.waiting_sample()?;
        let (index, errors, source) = self.estimates[self.next as usize % RING]?;
        if index != self.next {
            return None;
        }
        let Some(errors) = errors else {
            let degraded = flags::DEGRADED;
            return Some(self.integrate(sample, self.last_good, degraded, AttitudeSource::ImuB));
        };
        self.last_good = errors;
        self.last_good_index = index;
        Some(self.integrate(sample, errors, 0, source))
    }

    /// Integrates the next sample with the last good estimate (the filter is late or away).
    pub fn next_output_degraded(&mut self) -> Option<AttitudeMsg> {
        let sample = *self.waiting_sample()?;
        let degraded = flags::DEGRADED;
        Some(self.integrate(sample, self.last_good, degraded, AttitudeSource::ImuB))
    }

    fn integrate(
        &mut self,
        sample: SensorSampleMsg,
        errors: GyroErrors,
        flag_bits: u32,
        source: AttitudeSource,
    ) -> AttitudeMsg {
        if let Some(previous) = &self.previous {
            let gap = sample.sample_index.saturating_sub(previous.sample_index);
            let previous_held = previous.flags & flags::DEGRADED != 0;
            if sample.flags & flags::DEGRADED != 0 && gap == 1 {
                // Unusable values: the body rate of the last good interval is held.
                self.tracks.hold_last_increment();
            } else if previous_held && (1..=MAX_BRIDGED_SAMPLES).contains(&gap) {
                // After held values the previous encoder angle is the last usable one: the
                // platform's turn since then cannot be taken out of this interval's reading
                // (up to 0.66 rad/s, far more than the body's). The body rate stays held
                // over this interval too, and integration resumes from this sample.
                for _ in 0..gap {
                    self.tracks.hold_last_increment();
                }
            } else if (1..=MAX_BRIDGED_SAMPLES).contains(&gap) {
                // A gap of missing samples is bridged with this sample's rate held over it;
                // the filter's spare logic says which unit carries it.
                let (previous, sample) = (message_to_sample(previous), message_to_sample(&sample));
                match source {
                    AttitudeSource::ImuB => self.tracks.step(&previous, &sample, &errors),
                    AttitudeSource::ImuA => self.tracks.step_from_a(&previous, &sample, &errors),
                    AttitudeSource::Hold => self.tracks.hold_last_increment(),
                }
            } else {
                self.tracks.compensated.break_sequence();
                self.tracks.raw.break_sequence();
            }
        }
        self.samples[self.next as usize % RING] = None;
        self.previous = Some(sample);
        self.next = sample.sample_index + 1;
        let q = |u: UnitQuaternion<f64>| {
            let q = u.quaternion();
            [q.w, q.i, q.j, q.k]
        };
        let mut out = AttitudeMsg {
            sample_index: sample.sample_index,
            time_s: sample.time_s,
            compensated_wxyz: q(self.tracks.compensated.attitude()),
            raw_wxyz: q(self.tracks.raw.attitude()),
            estimate_index: self.last_good_index,
            flags: flag_bits | (sample.flags & (flags::END_OF_RUN | flags::DEGRADED)),
            ..Default::default()
        };
        out.header.sample_time_ns = sample.header.sample_time_ns;
        out
    }
}
