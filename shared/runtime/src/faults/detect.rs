//! Detection in the flight processes: what each input's monitor checks, sample by sample.
//!
//! Every subscriber of a flight process runs its messages through an [`InputMonitor`]:
//! sequence gaps and reordering by sample index, timestamps that disagree with the index,
//! stale data, non-finite and out-of-range values, stuck (bit-identical) data, and silence.
//! The filter adds innovation checks ([`dimu_core::guard`]), the attitude process an estimate-jump
//! check ([`estimate_jumped`]), the launcher heartbeats and exits.

use super::payload::{DataLimits, DataProblem, FaultPayload};
use crate::messages::EstimateMsg;
use dimu_core::state::STATE_COUNT;

/// What a detector found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum Detection {
    /// Sample indices skipped.
    SequenceGap = 0,
    /// A sample index at or below one already seen.
    OutOfOrder = 1,
    /// The sample time disagrees with the sample index.
    TimeJump = 2,
    /// The sample arrived long after its sample time.
    Stale = 3,
    NonFinite = 4,
    OutOfRange = 5,
    /// The data repeated bit for bit.
    Stuck = 6,
    /// No input for many periods.
    Silence = 7,
    /// The filter's innovation beyond its gate.
    Gated = 8,
    /// The filter's mean NIS over a window beyond its band.
    InnovationBias = 9,
    /// An estimate moved more than its covariance allows.
    EstimateJump = 10,
    /// A process's heartbeats stopped.
    HeartbeatLost = 11,
    /// A process ended before the run did.
    ProcessExit = 12,
    /// The filter missed its sample deadline.
    DeadlineMiss = 13,
    /// A device's reading had not arrived when the acquisition made its sample.
    DeviceMissing = 14,
    /// A device reading stamped later than it arrived.
    FutureTimestamp = 15,
    /// A device reading stamped off its device's fitted clock.
    ImplausibleTimestamp = 16,
}

impl Detection {
    pub const COUNT: usize = 17;
    pub const ALL: [Detection; Detection::COUNT] = [
        Detection::SequenceGap,
        Detection::OutOfOrder,
        Detection::TimeJump,
        Detection::Stale,
        Detection::NonFinite,
        Detection::OutOfRange,
        Detection::Stuck,
        Detection::Silence,
        Detection::Gated,
        Detection::InnovationBias,
        Detection::EstimateJump,
        Detection::HeartbeatLost,
        Detection::ProcessExit,
        Detection::DeadlineMiss,
        Detection::DeviceMissing,
        Detection::FutureTimestamp,
        Detection::ImplausibleTimestamp,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Detection> {
        Detection::ALL.get(code as usize).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Detection::SequenceGap => "sequence_gap",
            Detection::OutOfOrder => "out_of_order",
            Detection::TimeJump => "time_jump",
            Detection::Stale => "stale",
            Detection::NonFinite => "non_finite",
            Detection::OutOfRange => "out_of_range",
            Detection::Stuck => "stuck",
            Detection::Silence => "silence",
            Detection::Gated => "gated",
            Detection::InnovationBias => "innovation_bias",
            Detection::EstimateJump => "estimate_jump",
            Detection::HeartbeatLost => "heartbeat_lost",
            Detection::ProcessExit => "process_exit",
            Detection::DeadlineMiss => "deadline_miss",
            Detection::DeviceMissing => "device_missing",
            Detection::FutureTimestamp => "future_timestamp",
            Detection::ImplausibleTimestamp => "implausible_timestamp",
        }
    }

    /// Whether a sample with this finding must not be used.
    pub fn makes_unusable(self) -> bool {
        matches!(
            self,
            Detection::OutOfOrder
                | Detection::TimeJump
                | Detection::NonFinite
                | Detection::OutOfRange
                | Detection::Stuck
        )
    }
}

/// The findings on one sample: a set of [`Detection`]s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Findings(u32);

impl Findings {
    pub fn insert(&mut self, d: Detection) {
        self.0 |= 1 << d.code();
    }

    pub fn remove(&mut self, d: Detection) {
        self.0 &= !(1 << d.code());
    }

    pub fn contains(self, d: Detection) -> bool {
        self.0 & (1 << d.code()) != 0
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The sample may be used: nothing found that makes it unusable.
    pub fn usable(self) -> bool {
        !self.iter().any(Detection::makes_unusable)
    }

    /// The values may be used, whatever the index and time say (for a consumer that pairs
    /// by index and integrates over the nominal period).
    pub fn values_usable(self) -> bool {
        !(self.contains(Detection::NonFinite)
            || self.contains(Detection::OutOfRange)
            || self.contains(Detection::Stuck))
    }

    pub fn iter(self) -> impl Iterator<Item = Detection> {
        Detection::ALL
            .into_iter()
            .filter(move |d| self.contains(*d))
    }
}

/// Thresholds of an [`InputMonitor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorConfig {
    /// Sample period, s of sample time.
    pub period_s: f64,
    /// Check `time_s` against `sample_index * period_s` (messages that carry a time), allowing
    /// for a clock that drifts slowly from nominal.
    pub check_time: bool,
    /// Data older than this on arrival is stale, ns of wall-clock time.
    pub stale_after_ns: u64,
    /// This many bit-identical repetitions in a row make the data stuck (0: no check).
    pub stuck_after: u32,
    /// No input for this long is silence, ns of wall-clock time.
    pub silence_after_ns: u64,
    pub limits: DataLimits,
}

impl MonitorConfig {
    /// Thresholds for a pipeline whose samples come every `wall_period_ns`: stale after 25
    /// periods (the filter's queue holds 256) but at least 5 ms, silent after 20 periods but
    /// at least 20 ms, stuck after 3 repetitions.
    /// The thresholds for a run's sample clock.
    pub fn for_timing(
        timing: dimu_core::timing::SampleTiming,
        limits: DataLimits,
    ) -> MonitorConfig {
        MonitorConfig::for_period(timing.sample_period_s, timing.wall_period_ns, limits)
    }

    pub fn for_period(period_s: f64, wall_period_ns: u64, limits: DataLimits) -> MonitorConfig {
        MonitorConfig {
            period_s,
            check_time: true,
            stale_after_ns: (25 * wall_period_ns).max(5_000_000),
            stuck_after: 3,
            silence_after_ns: (20 * wall_period_ns).max(20_000_000),
            limits,
        }
    }
}

/// The checks on one input topic, with counts of what they found.
#[derive(Debug, Clone)]
pub struct InputMonitor {
    config: MonitorConfig,
    last_index: Option<u64>,
    last_signature: u64,
    repeats: u32,
    last_receive_ns: u64,
    silent: bool,
    /// The sample clock's offset from `index * period`, followed slowly (s).
    clock_offset_s: f64,
    counts: [u64; Detection::COUNT],
}

/// How fast the monitor follows a drifting sample clock: a fraction of each sample's offset
/// (a 100 ppm drift is followed within a few microseconds at any rate; a jump of half a
/// period is not followed at all).
const CLOCK_FOLLOWING: f64 = 0.01;

impl InputMonitor {
    pub fn new(config: MonitorConfig) -> InputMonitor {
        InputMonitor {
            config,
            last_index: None,
            last_signature: 0,
            repeats: 0,
            last_receive_ns: 0,
            silent: false,
            clock_offset_s: 0.0,
            counts: [0; Detection::COUNT],
        }
    }

    /// The same checks with data counted stale only after `stale_after_ns` (for a reader
    /// off the hot path, whose own lag is no fault).
    pub fn with_stale_after(mut self, stale_after_ns: u64) -> InputMonitor {
        self.config.stale_after_ns = stale_after_ns;
        self
    }

    /// How long an input may stay silent before it is reported, ns.
    pub fn silence_after_ns(&self) -> u64 {
        self.config.silence_after_ns
    }

    /// Checks one received message (`receive_ns` on `CLOCK_MONOTONIC`).
    pub fn observe<T: FaultPayload>(&mut self, message: &T, receive_ns: u64) -> Findings {
        let mut found = Findings::default();
        match message.check_data(&self.config.limits) {
            Err(DataProblem::NonFinite) => found.insert(Detection::NonFinite),
            Err(DataProblem::OutOfRange) => found.insert(Detection::OutOfRange),
            Ok(()) => {}
        }
        let index = message.sample_index();
        match self.last_index {
            Some(last) if index <= last => found.insert(Detection::OutOfOrder),
            Some(last) if index > last + 1 => found.insert(Detection::SequenceGap),
            _ => {}
        }
        if self.last_index.is_none_or(|last| index > last) {
            self.last_index = Some(index);
        }
        if self.config.check_time
            && let Some(time_s) = message.time_s()
        {
            let expected_s = index as f64 * self.config.period_s + self.clock_offset_s;
            if time_s.is_finite() {
                let off_s = time_s - expected_s;
                if off_s.abs() > 0.5 * self.config.period_s {
                    found.insert(Detection::TimeJump);
                } else {
                    self.clock_offset_s += CLOCK_FOLLOWING * off_s;
                }
            }
        }
        let sample_time_ns = message.header().sample_time_ns;
        if sample_time_ns > 0
            && receive_ns.saturating_sub(sample_time_ns) > self.config.stale_after_ns
        {
            found.insert(Detection::Stale);
        }
        if self.config.stuck_after > 0 {
            let signature = message.data_signature();
            if signature == self.last_signature {
                self.repeats += 1;
                if self.repeats >= self.config.stuck_after {
                    found.insert(Detection::Stuck);
                }
            } else {
                self.repeats = 0;
                self.last_signature = signature;
            }
        }
        self.last_receive_ns = receive_ns;
        // After the run's last sample, silence is expected.
        self.silent = message.flags() & crate::messages::flags::END_OF_RUN != 0;
        self.count(found);
        found
    }

    /// Checks for silence at `now_ns`: found once per silent stretch, never after the run's
    /// last sample.
    pub fn check_silence(&mut self, now_ns: u64) -> Findings {
        let mut found = Findings::default();
        if self.last_receive_ns > 0
            && !self.silent
            && now_ns.saturating_sub(self.last_receive_ns) > self.config.silence_after_ns
        {
            self.silent = true;
            found.insert(Detection::Silence);
            self.count(found);
        }
        found
    }

    fn count(&mut self, found: Findings) {
        for d in found.iter() {
            self.counts[d.code() as usize] += 1;
        }
    }

    /// How often each detection fired.
    pub fn count_of(&self, d: Detection) -> u64 {
        self.counts[d.code() as usize]
    }
}

/// What of an accepted estimate the next one is checked against for a jump: its state and
/// the diagonal of its covariance (432 B, where the estimate is 6 KB).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JumpReference {
    state: [f64; STATE_COUNT],
    variance: [f64; STATE_COUNT],
}

impl JumpReference {
    pub fn of(accepted: &EstimateMsg) -> JumpReference {
        JumpReference {
            state: accepted.state,
            variance: std::array::from_fn(|i| accepted.covariance[i * STATE_COUNT + i]),
        }
    }

    /// True if any error state of `next` differs from the accepted one's by more than
    /// `sigmas` of its one-sigma (the error states are constants: a step that large is not
    /// the filter's doing). The platform angles are not compared: they move.
    pub fn jumped(&self, next: &EstimateMsg, sigmas: f64) -> bool {
        (2..STATE_COUNT).any(|i| {
            let sigma = self.variance[i].max(0.0).sqrt();
            let step = (next.state[i] - self.state[i]).abs();
            step.is_nan() || step > sigmas * sigma
        })
    }
}

/// True if any error state of `next` differs from `accepted`'s by more than `sigmas` of
/// `accepted`'s one-sigma ([`JumpReference::jumped`]).
pub fn estimate_jumped(accepted: &EstimateMsg, next: &EstimateMsg, sigmas: f64) -> bool {
    JumpReference::of(accepted).jumped(next, sigmas)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::SensorSampleMsg;
    use dimu_core::state::ERROR_STATE_COUNT;

    fn limits() -> DataLimits {
        DataLimits {
            max_rate_rad_s: 10.0,
            max_angle_rad: 10.0,
            max_accel_rad_s2: 1e3,
            prior_sigma: [1.0; ERROR_STATE_COUNT],
            estimate_sigmas: 20.0,
        }
    }

    fn sample(index: u64, value: f64) -> SensorSampleMsg {
        let mut s = SensorSampleMsg {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            gyro_a_rad_s: [value, 0.1, 0.2],
            gyro_b_rad_s: [0.3, value, 0.2],
            encoder_a_rad: 0.5,
            encoder_b_rad: value,
            ..Default::default()
        };
        s.header.sample_time_ns = 1_000_000 + index * 1_000_000;
        s
    }

    fn monitor() -> InputMonitor {
        InputMonitor::new(MonitorConfig::for_period(1e-3, 1_000_000, limits()))
    }

    fn receive(s: &SensorSampleMsg) -> u64 {
        s.header.sample_time_ns + 100_000
    }

    #[test]
    fn clean_samples_find_nothing() {
        let mut m = monitor();
        for i in 0..100 {
            let s = sample(i, i as f64 * 1e-3);
            assert!(m.observe(&s, receive(&s)).is_empty(), "sample {i}");
        }
    }

    #[test]
    fn each_check_fires_on_its_fault() {
        let mut m = monitor();
        let s = sample(0, 0.0);
        m.observe(&s, receive(&s));
        let gap = sample(3, 0.003);
        assert!(
            m.observe(&gap, receive(&gap))
                .contains(Detection::SequenceGap)
        );
        let back = sample(2, 0.002);
        let found = m.observe(&back, receive(&back));
        assert!(found.contains(Detection::OutOfOrder) && !found.usable());
        let mut jumped = sample(4, 0.004);
        jumped.time_s += 0.1;
        assert!(
            m.observe(&jumped, receive(&jumped))
                .contains(Detection::TimeJump)
        );
        let late = sample(5, 0.005);
        assert!(
            m.observe(&late, receive(&late) + 50_000_000)
                .contains(Detection::Stale)
        );
        let mut nan = sample(6, 0.006);
        nan.gyro_b_rad_s[2] = f64::NAN;
        assert!(
            m.observe(&nan, receive(&nan))
                .contains(Detection::NonFinite)
        );
        let far = sample(7, 100.0);
        assert!(
            m.observe(&far, receive(&far))
                .contains(Detection::OutOfRange)
        );
        let mut found = Findings::default();
        for i in 8..12 {
            let mut frozen = sample(i, 0.5);
            frozen.time_s = i as f64 * 1e-3;
            found = m.observe(&frozen, receive(&frozen));
        }
        assert!(found.contains(Detection::Stuck) && !found.usable());
        let silence_at = receive(&sample(11, 0.0)) + 30_000_000;
        assert!(m.check_silence(silence_at).contains(Detection::Silence));
        assert!(
            m.check_silence(silence_at + 1).is_empty(),
            "once per stretch"
        );
        assert_eq!(
            m.count_of(Detection::Stuck),
            1,
            "the fourth identical value"
        );
    }

    #[test]
    fn estimate_jump_is_measured_in_sigmas() {
        let mut a = EstimateMsg::default();
        for i in 0..STATE_COUNT {
            a.covariance[i * STATE_COUNT + i] = 1e-6;
        }
        let mut b = a;
        b.state[5] = 5e-3;
        assert!(!estimate_jumped(&a, &b, 10.0));
        b.state[5] = 2e-2;
        assert!(estimate_jumped(&a, &b, 10.0));
        b.state[5] = f64::NAN;
        assert!(estimate_jumped(&a, &b, 10.0));
    }
}
