//! The scenario's `[verdict]` table and the rule that names a run `completed`, `degraded`
//! or `failed` from what it delivered, not from how its processes ended: a run whose
//! processes all finished but whose filter published nothing for ten seconds did not fly.
//!
//! Defaults: estimates for 95 % of the samples (a restart of the filter costs about 300 of a
//! run's samples at 1 kHz), no flight topic silent for more than 1 s.
//!
//! * **failed**: the run did not reach its end (a process died, a timeout), left files in
//!   shared memory, published estimates for less than `min_estimate_share` of its samples,
//!   or one of its flight topics was silent for longer than `max_silence_s` of sample time
//!   (from the run's start, between two messages, or before its end);
//! * **degraded**: it flew, but something beside the flight failed: a sidecar (the live
//!   view, the telemetry) that did not serve the whole run, a recorder that left or whose
//!   disk failed;
//! * **completed**: neither.
//!
//! A silence is measured in sample time from the messages' own `sample_time_ns`
//! ([`SilenceTracker`]), so a loaded machine that slows a lockstep run is not a silence;
//! messages the judge's own queue lost (gaps in the publisher's sequence) are counted apart
//! (`not_heard`) and never taken for a silence.

use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

/// `[verdict]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VerdictConfig {
    /// The least share of the run's samples the filter must publish an estimate for.
    pub min_estimate_share: f64,
    /// The longest a flight topic may go without a message, s of sample time.
    pub max_silence_s: f64,
}

impl Default for VerdictConfig {
    fn default() -> Self {
        VerdictConfig {
            min_estimate_share: 0.95,
            max_silence_s: 1.0,
        }
    }
}

impl VerdictConfig {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if !(0.0..=1.0).contains(&self.min_estimate_share) {
            return Err(ScenarioError::Invalid {
                field: "verdict.min_estimate_share",
                reason: format!("{} is not a share in 0..=1", self.min_estimate_share),
            });
        }
        if !(self.max_silence_s.is_finite() && self.max_silence_s > 0.0) {
            return Err(ScenarioError::Invalid {
                field: "verdict.max_silence_s",
                reason: format!("{} is not a positive number of seconds", self.max_silence_s),
            });
        }
        Ok(())
    }
}

/// What one flight topic delivered to the judge over the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TopicDelivery {
    pub topic: String,
    /// Messages its publisher sent (the judge's own plus those its queue lost).
    pub published: u64,
    /// Published, but lost in the judge's own queue (it was starved): not a silence.
    pub not_heard: u64,
    /// The longest stretch of sample time without a message, s, and where it began (s of
    /// sample time from the run's start).
    pub longest_silence_s: f64,
    pub longest_silence_from_s: f64,
}

/// Follows one topic's messages: how many, and the longest silence between them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SilenceTracker {
    published: u64,
    not_heard: u64,
    first_ns: Option<u64>,
    /// The last message's sequence and sample time.
    last: Option<(u64, u64)>,
    longest_ns: u64,
    longest_from_ns: u64,
}

impl SilenceTracker {
    /// One message: its publisher's `sequence` and its `sample_time_ns`.
    pub fn observe(&mut self, sequence: u64, sample_time_ns: u64) {
        self.published += 1;
        self.first_ns.get_or_insert(sample_time_ns);
        if let Some((last_sequence, last_ns)) = self.last {
            // A sequence gap is the judge's queue losing messages: the publisher spoke.
            // Going back is a restarted publisher, whose silence counts.
            let missed = sequence.saturating_sub(last_sequence.saturating_add(1));
            if missed > 0 {
                self.published += missed;
                self.not_heard += missed;
            } else {
                self.gap(last_ns, sample_time_ns);
            }
        }
        self.last = Some((sequence, sample_time_ns));
    }

    /// The last message's sample time, ns.
    pub fn last_sample_time_ns(&self) -> Option<u64> {
        self.last.map(|(_, time_ns)| time_ns)
    }

    fn gap(&mut self, from_ns: u64, to_ns: u64) {
        let gap = to_ns.saturating_sub(from_ns);
        if gap > self.longest_ns {
            self.longest_ns = gap;
            self.longest_from_ns = from_ns;
        }
    }

    /// The delivery over a run whose samples ran from `start_ns` to `end_ns` (the sample
    /// times of its first and last sample): a topic that began late or ended early was
    /// silent for that long. The sample times are wall-clock times of a run at
    /// `time_scale` sample seconds per wall second.
    pub fn delivery(
        &self,
        topic: &str,
        start_ns: u64,
        end_ns: u64,
        time_scale: f64,
    ) -> TopicDelivery {
        let mut t = *self;
        match (t.first_ns, t.last) {
            (Some(first_ns), Some((_, last_ns))) => {
                t.gap(start_ns, first_ns);
                t.gap(last_ns, end_ns);
            }
            _ => t.gap(start_ns, end_ns),
        }
        let to_s = |ns: u64| ns as f64 * 1e-9 * time_scale;
        TopicDelivery {
            topic: topic.to_string(),
            published: t.published,
            not_heard: t.not_heard,
            longest_silence_s: to_s(t.longest_ns),
            longest_silence_from_s: to_s(t.longest_from_ns.saturating_sub(start_ns)),
        }
    }
}

/// How a run is named ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunVerdict {
    Completed,
    Degraded,
    Failed,
}

impl RunVerdict {
    /// The exit status of `dimu run`: 0 completed, 1 failed, 3 degraded (2 is taken by a
    /// command line that could not be parsed).
    pub fn exit_status(self) -> u8 {
        match self {
            RunVerdict::Completed => 0,
            RunVerdict::Failed => 1,
            RunVerdict::Degraded => 3,
        }
    }
}

/// What the judge was told beside the deliveries: why the run failed or was degraded on
/// other grounds (its ending, leftovers; a sidecar, the recorder), each a sentence.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OtherFindings {
    pub failures: Vec<String>,
    pub degradations: Vec<String>,
}

/// The run's verdict and every reason for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub verdict: RunVerdict,
    /// Why it failed (empty if it did not).
    pub failures: Vec<String>,
    /// Why it was degraded.
    pub degradations: Vec<String>,
}

/// The verdict on a run of `samples` samples whose flight topics delivered `deliveries`
/// (`estimate` among them, by its topic name), with `other` findings.
pub fn judge(
    config: &VerdictConfig,
    samples: u64,
    estimate: &str,
    deliveries: &[TopicDelivery],
    other: OtherFindings,
) -> Verdict {
    let OtherFindings {
        mut failures,
        degradations,
    } = other;
    if samples > 0 {
        let published = deliveries
            .iter()
            .find(|d| d.topic == estimate)
            .map_or(0, |d| d.published);
        let share = published as f64 / samples as f64;
        if share < config.min_estimate_share {
            failures.push(format!(
                "the filter published estimates for {:.1} % of the run's samples ({published} \
                 of {samples}; verdict.min_estimate_share = {})",
                100.0 * share,
                config.min_estimate_share
            ));
        }
    }
    for d in deliveries {
        if d.longest_silence_s > config.max_silence_s {
            failures.push(format!(
                "{} was silent for {:.3} s from {:.3} s (verdict.max_silence_s = {})",
                d.topic, d.longest_silence_s, d.longest_silence_from_s, config.max_silence_s
            ));
        }
    }
    let verdict = if !failures.is_empty() {
        RunVerdict::Failed
    } else if !degradations.is_empty() {
        RunVerdict::Degraded
    } else {
        RunVerdict::Completed
    };
    Verdict {
        verdict,
        failures,
        degradations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn tracked(messages: &[(u64, u64)]) -> SilenceTracker {
        let mut t = SilenceTracker::default();
        for &(sequence, time_ms) in messages {
            t.observe(sequence, time_ms * MS);
        }
        t
    }

    #[test]
    fn a_steady_topic_is_never_silent_longer_than_its_period() {
        let messages: Vec<(u64, u64)> = (0..1000).map(|i| (i, i)).collect();
        let d = tracked(&messages).delivery("estimate", 0, 999 * MS, 1.0);
        assert_eq!((d.published, d.not_heard), (1000, 0));
        assert!((d.longest_silence_s - 0.001).abs() < 1e-12, "{d:?}");
    }

    /// A restarted publisher (its sequence back to 0) after 300 ms without a message.
    #[test]
    fn a_restart_is_a_silence_and_the_time_scale_makes_it_sample_time() {
        let d = tracked(&[(0, 0), (1, 1), (2, 2), (0, 302), (1, 303)]).delivery(
            "estimate",
            0,
            303 * MS,
            5.0,
        );
        assert_eq!(d.published, 5);
        assert!((d.longest_silence_s - 1.5).abs() < 1e-9, "{d:?}");
        assert!((d.longest_silence_from_s - 0.01).abs() < 1e-9, "{d:?}");
    }

    /// The judge's own queue losing messages (a sequence gap) is no silence.
    #[test]
    fn messages_the_judge_lost_are_counted_and_not_a_silence() {
        let d = tracked(&[(0, 0), (1, 1), (500, 500), (501, 501)]).delivery("x", 0, 501 * MS, 1.0);
        assert_eq!((d.published, d.not_heard), (502, 498));
        assert!(d.longest_silence_s < 0.002, "{d:?}");
    }

    /// A late first message and an early last one are silences from the run's start and
    /// to its end; a topic that never spoke was silent for the whole run.
    #[test]
    fn head_tail_and_nothing() {
        let late = tracked(&[(0, 2000), (1, 2001)]).delivery("x", 0, 2001 * MS, 1.0);
        assert!((late.longest_silence_s - 2.0).abs() < 1e-9);
        assert_eq!(late.longest_silence_from_s, 0.0);
        let early = tracked(&[(0, 0), (1, 1)]).delivery("x", 0, 5000 * MS, 1.0);
        assert!((early.longest_silence_s - 4.999).abs() < 1e-9);
        let none = SilenceTracker::default().delivery("x", 10 * MS, 5010 * MS, 1.0);
        assert_eq!(none.published, 0);
        assert!((none.longest_silence_s - 5.0).abs() < 1e-9);
    }

    fn delivery(topic: &str, published: u64, silence_s: f64) -> TopicDelivery {
        TopicDelivery {
            topic: topic.into(),
            published,
            not_heard: 0,
            longest_silence_s: silence_s,
            longest_silence_from_s: 5.03,
        }
    }

    #[test]
    fn the_verdict_follows_the_deliveries_then_the_other_findings() {
        let config = VerdictConfig::default();
        let clean = [delivery("estimate", 15_000, 0.001)];
        let judged = |d: &[TopicDelivery], other| judge(&config, 15_000, "estimate", d, other);
        assert_eq!(
            judged(&clean, OtherFindings::default()).verdict,
            RunVerdict::Completed
        );
        // The cut-off filter of issue 28: 9974 samples without an estimate.
        let cut_off = [delivery("estimate", 5026, 9.974)];
        let v = judged(&cut_off, OtherFindings::default());
        assert_eq!(v.verdict, RunVerdict::Failed);
        assert_eq!(v.failures.len(), 2, "{v:?}");
        assert!(v.failures[0].contains("33.5 %"), "{v:?}");
        assert!(
            v.failures[1].contains("estimate was silent for 9.974 s from 5.030 s"),
            "{v:?}"
        );
        let sidecar = OtherFindings {
            degradations: vec!["the live view ended during the run".into()],
            ..OtherFindings::default()
        };
        assert_eq!(
            judged(&clean, sidecar.clone()).verdict,
            RunVerdict::Degraded
        );
        // A failure outranks a degradation, and both are kept.
        let v = judged(&cut_off, sidecar);
        assert_eq!(v.verdict, RunVerdict::Failed);
        assert_eq!(v.degradations.len(), 1);
        assert_eq!(
            [
                RunVerdict::Completed,
                RunVerdict::Failed,
                RunVerdict::Degraded
            ]
            .map(RunVerdict::exit_status),
            [0, 1, 3]
        );
    }

    #[test]
    fn settings_out_of_range_are_refused_by_name() {
        let bad = VerdictConfig {
            min_estimate_share: 1.5,
            ..VerdictConfig::default()
        };
        assert!(format!("{:?}", bad.validate()).contains("min_estimate_share"));
        let bad = VerdictConfig {
            max_silence_s: 0.0,
            ..VerdictConfig::default()
        };
        assert!(format!("{:?}", bad.validate()).contains("max_silence_s"));
        assert!(VerdictConfig::default().validate().is_ok());
    }
}
