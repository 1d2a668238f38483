//! `recorder_summary.json`: what a run delivered, per topic and at its end.
//!
//! * per topic: messages recorded, lost upstream (gaps in `header.sequence`, as the subscriber
//!   counts them), dropped by the recorder itself (its queue was full), END_OF_RUN seen;
//! * the final estimate (the last [`EstimateMsg`] to arrive) of every state with its sigma and
//!   its truth (the [`TruthMsg`] of the same `sample_index`), in display units, keyed by
//!   [`STATES`]`[i].name` (`final_states`, shaped like the `final` object of `simulate --json`);
//! * the final attitude errors, compensated and raw, in mrad: the newest [`AttitudeMsg`](dimu_runtime::messages::AttitudeMsg) whose
//!   sample's truth was recorded;
//! * the estimate fingerprint: [`chain_fingerprint`] over every estimate's state in order of
//!   arrival from [`FINGERPRINT_SEED`], the number the offline run must reproduce bit for bit;
//! * the largest late-motor-command count the truth reported (`late_motor_commands`).

use super::join::{EstimatePart, JoinCounts, SampleJoin};
use super::record::{PerTopic, Record};
use dimu_core::analysis::chi_square::mean_band_95;
use dimu_core::fingerprint::{FINGERPRINT_SEED, chain_fingerprint};
use dimu_core::state::{MEASUREMENT_COUNT, STATES};
use dimu_runtime::graph::TopicId;
use dimu_runtime::messages::{EstimateMsg, TruthMsg};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Why the recorder stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The attitude topic and every other topic delivered END_OF_RUN.
    EndOfRun,
    /// The attitude topic delivered END_OF_RUN; some other topic's did not come within the
    /// grace time.
    EndOfRunTimeout,
    /// SIGINT or SIGTERM.
    Terminate,
    /// The launcher's shutdown command.
    Shutdown,
    /// The writer thread failed (the error is reported separately).
    WriterFailed,
    /// The receiving side ended without finishing the recording (it failed).
    Aborted,
}

impl From<dimu_runtime::pipeline::sink::RunEnd> for StopReason {
    fn from(end: dimu_runtime::pipeline::sink::RunEnd) -> StopReason {
        match end {
            dimu_runtime::pipeline::sink::RunEnd::Terminated => StopReason::Terminate,
            dimu_runtime::pipeline::sink::RunEnd::ShutDown => StopReason::Shutdown,
        }
    }
}

/// What the receiving side knows about one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicInput {
    /// Published but never received: the sequence gaps the subscriber counts, and the
    /// messages before the first one received (see [`TopicInput::first_sequence`]).
    pub lost: u64,
    /// Received but dropped because the recorder's queue was full.
    pub dropped: u64,
    pub end_of_run: bool,
    /// The sequence number of the first message received. A publisher counts from 0 and the
    /// recorder subscribes before the run starts, so the messages before it were lost, unless
    /// an earlier recorder of the run recorded them (a restarted recorder: the writer
    /// subtracts what its predecessor's part holds, [`crate::sink::RunRecorder::finish`]).
    pub first_sequence: Option<u64>,
}

/// The receiving side's contribution to the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputStats {
    pub stop_reason: StopReason,
    pub topics: PerTopic<TopicInput>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicSummary {
    /// Messages written to the log.
    pub recorded: u64,
    /// Messages lost before the recorder (sequence gaps).
    pub lost: u64,
    /// Messages the recorder dropped itself (queue full).
    pub dropped: u64,
    /// Messages received after the recording stopped (`recording_stopped`): counted, not
    /// written.
    #[serde(default)]
    pub not_recorded: u64,
    /// A restarted recorder: the messages its predecessors' parts (`run.mcap.part<N>`) hold
    /// from before its first, not counted as lost.
    #[serde(default)]
    pub in_earlier_parts: u64,
    pub end_of_run: bool,
}

/// One state at the end of the run, display units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateFinal {
    #[serde(with = "nan_as_null")]
    pub estimate: f64,
    #[serde(with = "nan_as_null")]
    pub sigma: f64,
    /// `None` if the truth of that sample was not recorded.
    pub truth: Option<f64>,
}

/// The filter's counters in the last estimate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FilterCounts {
    pub updated: u64,
    pub gated: u64,
    pub reanchored: u64,
    pub refused: u64,
}

/// Rows and bytes of the recorder's files.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputCounts {
    pub log_records: u64,
    pub log_bytes: u64,
    pub estimates_rows: u64,
    pub sensor_samples_rows: u64,
    pub motor_commands_rows: u64,
    /// What `run.mcap` holds (absent when the run was not recorded as MCAP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mcap: Option<super::mcap::McapCounts>,
}

/// How the joining of truth, estimate and attitude by sample went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct JoinSummary {
    /// Samples with all three parts.
    pub complete: u64,
    /// Samples that left the window, or were still in it at the end, with a part missing.
    pub incomplete: u64,
    /// Parts that came after their sample had left the window.
    pub too_old: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub stop_reason: StopReason,
    /// Keyed by topic name.
    pub topics: BTreeMap<String, TopicSummary>,
    /// Sum of the topics' `dropped`.
    pub dropped_by_recorder: u64,
    pub estimates: u64,
    pub estimate_fingerprint: u64,
    /// The same, as 16 hex digits.
    pub estimate_fingerprint_hex: String,
    pub final_sample_index: Option<u64>,
    pub final_time_s: Option<f64>,
    /// Keyed by state name; empty if no estimate arrived.
    pub final_states: BTreeMap<String, StateFinal>,
    pub filter_counts: Option<FilterCounts>,
    /// The sample the attitude errors are of.
    pub attitude_sample_index: Option<u64>,
    pub attitude_error_compensated_mrad: Option<f64>,
    pub attitude_error_raw_mrad: Option<f64>,
    /// The largest count of late motor commands a truth message reported (the count is
    /// cumulative, so this is the run's total so far).
    pub late_motor_commands: u64,
    pub join: JoinSummary,
    pub files: OutputCounts,
    /// Set when the recording stopped before the run (a `[recording]` limit, a failed
    /// write): from which sample, and why. The counts, the fingerprint and the final states
    /// above still cover every message received.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_stopped: Option<super::disk::RecordingStopped>,
    /// The mean NIS over the run: what can be known of the filter's consistency without a
    /// truth (on real devices); absent when no estimate had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nis: Option<NisSummary>,
}

/// The mean normalised innovation squared over the run, and the band a consistent filter's
/// mean falls in. Each sample's NIS is chi-square with [`MEASUREMENT_COUNT`] degrees of
/// freedom (the innovation of the difference of the two triads); the mean of `samples` of
/// them, if independent, is chi-square with `3 samples` degrees over `samples`
/// ([`mean_band_95`], Wilson-Hilferty).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NisSummary {
    pub mean: f64,
    pub samples: u64,
    /// The two-sided 95 % band of the mean of a consistent filter.
    pub band_95: [f64; 2],
    /// The mean is inside the band.
    pub inside: bool,
}

impl NisSummary {
    fn of(sum: f64, samples: u64) -> Option<NisSummary> {
        if samples == 0 {
            return None;
        }
        let mean = sum / samples as f64;
        let (lo, hi) = mean_band_95(MEASUREMENT_COUNT, samples as usize);
        Some(NisSummary {
            mean,
            samples,
            band_95: [lo, hi],
            inside: (lo..=hi).contains(&mean),
        })
    }
}

/// Builds a [`RunSummary`] from every record, in order of arrival.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    /// Messages received (recorded or not).
    received: PerTopic<u64>,
    not_recorded: PerTopic<u64>,
    last_sample_index: Option<u64>,
    end_of_run: PerTopic<bool>,
    fingerprint: u64,
    estimates: u64,
    last_estimate: Option<LastEstimate>,
    max_late_motor_commands: u64,
    /// Sum and count of the finite NIS of the estimates (each sample's innovation).
    nis_sum: f64,
    nis_count: u64,
}

#[derive(Debug, Clone, Copy)]
struct LastEstimate {
    sample_index: u64,
    part: EstimatePart,
    counts: FilterCounts,
}

impl Default for SummaryBuilder {
    fn default() -> Self {
        SummaryBuilder::new()
    }
}

impl SummaryBuilder {
    pub fn new() -> SummaryBuilder {
        SummaryBuilder {
            received: PerTopic::default(),
            not_recorded: PerTopic::default(),
            last_sample_index: None,
            end_of_run: PerTopic::default(),
            fingerprint: FINGERPRINT_SEED,
            estimates: 0,
            last_estimate: None,
            max_late_motor_commands: 0,
            nis_sum: 0.0,
            nis_count: 0,
        }
    }

    /// Counts a record received (written to the log or not: see
    /// [`not_recorded`](Self::not_recorded)).
    pub fn observe(&mut self, record: &Record) {
        self.received[record.kind()] += 1;
        self.last_sample_index = self.last_sample_index.max(Some(record.sample_index()));
        self.end_of_run[record.kind()] |= record.is_end_of_run();
        match record {
            Record::Estimate(m) => self.observe_estimate(m),
            Record::Truth(m) => self.observe_truth(m),
            _ => {}
        }
    }

    fn observe_estimate(&mut self, m: &EstimateMsg) {
        self.fingerprint = chain_fingerprint(self.fingerprint, &m.state);
        self.estimates += 1;
        if m.nis.is_finite() {
            self.nis_sum += m.nis;
            self.nis_count += 1;
        }
        let counts = FilterCounts {
            updated: m.updated,
            gated: m.gated,
            reanchored: m.reanchored,
            refused: m.refused,
        };
        self.last_estimate = Some(LastEstimate {
            sample_index: m.sample_index,
            part: m.into(),
            counts,
        });
    }

    fn observe_truth(&mut self, m: &TruthMsg) {
        self.max_late_motor_commands = self.max_late_motor_commands.max(m.late_motor_commands);
    }

    /// Counts an observed record of `topic` that was not written (the recording stopped).
    pub fn not_recorded(&mut self, topic: TopicId) {
        self.not_recorded[topic] += 1;
    }

    /// The highest sample index received so far.
    pub fn last_sample_index(&self) -> Option<u64> {
        self.last_sample_index
    }

    /// The fingerprint of the estimates so far.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// The summary, with the truths and attitudes still in `join`'s window.
    pub fn finish(&self, join: &SampleJoin, input: &InputStats, files: OutputCounts) -> RunSummary {
        let topics: BTreeMap<String, TopicSummary> = TopicId::ALL
            .into_iter()
            .map(|k| {
                let i = input.topics[k];
                let t = TopicSummary {
                    recorded: self.received[k] - self.not_recorded[k],
                    lost: i.lost,
                    dropped: i.dropped,
                    not_recorded: self.not_recorded[k],
                    in_earlier_parts: 0,
                    end_of_run: i.end_of_run || self.end_of_run[k],
                };
                (k.name().to_owned(), t)
            })
            .collect();
        let final_states = self
            .last_estimate
            .as_ref()
            .map(|last| {
                let truth = join.truth(last.sample_index);
                STATES
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        let k = s.to_display;
                        let state = StateFinal {
                            estimate: last.part.state[i] * k,
                            sigma: last.part.sigma[i] * k.abs(),
                            truth: truth.map(|t| t.state[i] * k),
                        };
                        (s.name.to_owned(), state)
                    })
                    .collect()
            })
            .unwrap_or_default();
        let attitude = join.latest_attitude_errors();
        let counts: JoinCounts = join.counts();
        RunSummary {
            stop_reason: input.stop_reason,
            dropped_by_recorder: topics.values().map(|t| t.dropped).sum(),
            topics,
            estimates: self.estimates,
            estimate_fingerprint: self.fingerprint,
            estimate_fingerprint_hex: format!("{:016x}", self.fingerprint),
            final_sample_index: self.last_estimate.map(|l| l.sample_index),
            final_time_s: self.last_estimate.map(|l| l.part.time_s),
            final_states,
            filter_counts: self.last_estimate.map(|l| l.counts),
            attitude_sample_index: attitude.map(|a| a.sample_index),
            attitude_error_compensated_mrad: attitude.map(|a| a.compensated_mrad),
            attitude_error_raw_mrad: attitude.map(|a| a.raw_mrad),
            late_motor_commands: self.max_late_motor_commands,
            join: JoinSummary {
                complete: counts.rows,
                incomplete: counts.incomplete + join.pending(),
                too_old: counts.too_old,
            },
            files,
            recording_stopped: None,
            nis: NisSummary::of(self.nis_sum, self.nis_count),
        }
    }
}

/// A float that JSON cannot hold (NaN, infinite) is written as `null` and read back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            s.serialize_f64(*value)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::state::{STATE_COUNT, state_index};
    use dimu_runtime::messages::{AttitudeMsg, flags};

    fn estimate(index: u64, value: f64) -> EstimateMsg {
        let mut m = EstimateMsg {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            refused: 2,
            ..Default::default()
        };
        m.state = [value; STATE_COUNT];
        m.covariance[0] = 0.01;
        m
    }

    fn truth(index: u64) -> TruthMsg {
        TruthMsg {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            state: [0.5; STATE_COUNT],
            ..Default::default()
        }
    }

    fn stats() -> InputStats {
        InputStats {
            stop_reason: StopReason::EndOfRun,
            topics: PerTopic::default(),
        }
    }

    /// Feeds records the way the recorder does: summary and join see every one.
    fn feed(builder: &mut SummaryBuilder, join: &mut SampleJoin, record: Record) {
        builder.observe(&record);
        match &record {
            Record::Truth(m) => _ = join.insert_truth(m),
            Record::Estimate(m) => _ = join.insert_estimate(m),
            Record::Attitude(m) => _ = join.insert_attitude(m),
            _ => {}
        }
    }

    /// The mean NIS over the run, with the band of a consistent filter: a filter whose
    /// innovations are twice what it predicts falls outside; refused samples (NaN) are left
    /// out.
    #[test]
    fn the_mean_nis_is_checked_against_its_chi_square_band() {
        let mean_nis = |nis: &dyn Fn(u64) -> f64| {
            let mut b = SummaryBuilder::new();
            let mut join = SampleJoin::new(16);
            for i in 0..2000 {
                let mut m = estimate(i, 0.0);
                m.nis = nis(i);
                feed(&mut b, &mut join, m.into());
            }
            b.finish(&join, &stats(), OutputCounts::default())
                .nis
                .unwrap()
        };
        // 3 on average (chi-square with 3 degrees), one in ten refused.
        let consistent = mean_nis(&|i| {
            if i % 10 == 0 {
                f64::NAN
            } else {
                [1.0, 3.0, 5.0][i as usize % 3]
            }
        });
        assert_eq!(consistent.samples, 1800);
        assert!((consistent.mean - 3.0).abs() < 0.01, "{consistent:?}");
        assert!(consistent.inside, "{consistent:?}");
        let [lo, hi] = consistent.band_95;
        assert!(lo < 3.0 && hi > 3.0 && hi - lo < 0.3, "{lo}..{hi}");
        let overconfident = mean_nis(&|_| 6.0);
        assert!(!overconfident.inside, "{overconfident:?}");
        let none =
            SummaryBuilder::new().finish(&SampleJoin::new(4), &stats(), OutputCounts::default());
        assert_eq!(none.nis, None);
    }

    #[test]
    fn fingerprint_chains_every_estimate_in_order_of_arrival() {
        let mut b = SummaryBuilder::new();
        let mut join = SampleJoin::new(8);
        let estimates = [estimate(1, 0.1), estimate(2, -0.2), estimate(3, 1e-9)];
        for e in estimates {
            feed(&mut b, &mut join, e.into());
        }
        let expected = estimates
            .iter()
            .fold(FINGERPRINT_SEED, |h, e| chain_fingerprint(h, &e.state));
        let s = b.finish(&join, &stats(), OutputCounts::default());
        assert_eq!((s.estimate_fingerprint, s.estimates), (expected, 3));
        assert_eq!(s.estimate_fingerprint_hex, format!("{expected:016x}"));
        let mut other = SummaryBuilder::new();
        for e in [estimates[1], estimates[0], estimates[2]] {
            other.observe(&e.into());
        }
        assert_ne!(other.fingerprint(), expected, "order matters");
    }

    #[test]
    fn final_estimate_pairs_with_the_truth_of_its_sample_even_if_it_comes_later() {
        let mut b = SummaryBuilder::new();
        let mut join = SampleJoin::new(8);
        feed(&mut b, &mut join, truth(1).into());
        feed(&mut b, &mut join, estimate(1, 0.0).into());
        feed(&mut b, &mut join, estimate(2, 1e-3).into());
        let s = b.finish(&join, &stats(), OutputCounts::default());
        assert_eq!(s.final_sample_index, Some(2));
        assert_eq!(
            s.final_states["delta_mrad"].truth, None,
            "truth of sample 2 not recorded yet"
        );
        feed(&mut b, &mut join, truth(2).into());
        let s = b.finish(&join, &stats(), OutputCounts::default());
        let bias = &s.final_states["bias_a_x_deg_h"];
        let k = STATES[state_index("bias_a_x_deg_h").unwrap()].to_display;
        assert_eq!((bias.estimate, bias.truth), (1e-3 * k, Some(0.5 * k)));
        assert_eq!(s.final_states["phi_a_rad"].sigma, 0.1);
        assert_eq!(s.filter_counts.unwrap().refused, 2);
        assert_eq!(s.final_states.len(), STATE_COUNT);
    }

    #[test]
    fn attitude_error_uses_the_truth_of_the_same_sample() {
        let mut b = SummaryBuilder::new();
        let mut join = SampleJoin::new(8);
        let half = 0.003_f64 / 2.0;
        let rotated = [half.cos(), 0.0, half.sin(), 0.0];
        feed(&mut b, &mut join, truth(4).into());
        feed(&mut b, &mut join, truth(5).into());
        // Sample 4's attitude is off by 3 mrad (compensated), sample 5's by nothing.
        feed(
            &mut b,
            &mut join,
            AttitudeMsg {
                sample_index: 4,
                compensated_wxyz: rotated,
                raw_wxyz: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            }
            .into(),
        );
        let s = b.finish(&join, &stats(), OutputCounts::default());
        assert_eq!(s.attitude_sample_index, Some(4));
        assert!((s.attitude_error_compensated_mrad.unwrap() - 3.0).abs() < 1e-9);
        assert_eq!(s.attitude_error_raw_mrad, Some(0.0));
        feed(
            &mut b,
            &mut join,
            AttitudeMsg {
                sample_index: 5,
                compensated_wxyz: [1.0, 0.0, 0.0, 0.0],
                raw_wxyz: rotated,
                flags: flags::END_OF_RUN,
                ..Default::default()
            }
            .into(),
        );
        let s = b.finish(&join, &stats(), OutputCounts::default());
        assert_eq!(s.attitude_sample_index, Some(5));
        assert_eq!(s.attitude_error_compensated_mrad, Some(0.0));
        assert!(s.topics["attitude"].end_of_run && !s.topics["truth"].end_of_run);
    }

    #[test]
    fn counts_per_topic_and_json_round_trip() {
        let mut b = SummaryBuilder::new();
        let mut join = SampleJoin::new(8);
        feed(
            &mut b,
            &mut join,
            TruthMsg {
                late_motor_commands: 7,
                ..truth(1)
            }
            .into(),
        );
        feed(
            &mut b,
            &mut join,
            TruthMsg {
                late_motor_commands: 3,
                ..truth(2)
            }
            .into(),
        );
        let mut e = estimate(1, f64::NAN);
        e.covariance[0] = -1.0;
        feed(&mut b, &mut join, e.into());
        let mut input = stats();
        input.topics[TopicId::Truth] = TopicInput {
            lost: 4,
            dropped: 1,
            end_of_run: true,
            first_sequence: Some(0),
        };
        input.topics[TopicId::Estimate].dropped = 2;
        let s = b.finish(&join, &input, OutputCounts::default());
        assert_eq!(s.late_motor_commands, 7);
        assert_eq!(
            s.topics["truth"],
            TopicSummary {
                recorded: 2,
                lost: 4,
                dropped: 1,
                not_recorded: 0,
                in_earlier_parts: 0,
                end_of_run: true
            }
        );
        assert_eq!(s.dropped_by_recorder, 3);
        assert_eq!(s.join.incomplete, 2);
        let json = serde_json::to_string_pretty(&s).unwrap();
        assert!(
            json.contains("\"final_states\"") && json.contains("\"stop_reason\": \"end_of_run\""),
            "{json}"
        );
        let back: RunSummary = serde_json::from_str(&json).unwrap();
        assert!(
            back.final_states["phi_a_rad"].estimate.is_nan()
                && back.final_states["phi_a_rad"].sigma.is_nan()
        );
        assert_eq!(back.topics, s.topics);
        assert_eq!(back.estimate_fingerprint, s.estimate_fingerprint);
    }
}
