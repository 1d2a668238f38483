//! When the recording is complete: the attitude topic (the end of the pipeline) delivered
//! END_OF_RUN, and every other topic did too or a grace time passed since.

use super::record::{PerTopic, Record};
use super::summary::StopReason;
use dimu_runtime::graph::TopicId;
use std::time::{Duration, Instant};

/// How long the other topics get after the attitude topic's END_OF_RUN.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(2);

#[derive(Debug, Clone)]
pub struct EndOfRun {
    seen: PerTopic<bool>,
    attitude_end: Option<Instant>,
    grace: Duration,
}

impl Default for EndOfRun {
    fn default() -> Self {
        EndOfRun::new(DEFAULT_GRACE)
    }
}

impl EndOfRun {
    pub fn new(grace: Duration) -> EndOfRun {
        EndOfRun {
            seen: PerTopic::default(),
            attitude_end: None,
            grace,
        }
    }

    /// Notes `record`'s END_OF_RUN flag; `now` is when it was received.
    pub fn observe(&mut self, record: &Record, now: Instant) {
        if !record.is_end_of_run() {
            return;
        }
        let kind = record.kind();
        self.seen[kind] = true;
        if kind == TopicId::Attitude && self.attitude_end.is_none() {
            self.attitude_end = Some(now);
        }
    }

    pub fn seen(&self, kind: TopicId) -> bool {
        self.seen[kind]
    }

    /// `Some` once the recording is complete: [`StopReason::EndOfRun`] if every topic ended,
    /// [`StopReason::EndOfRunTimeout`] if the grace time ran out first.
    pub fn complete(&self, now: Instant) -> Option<StopReason> {
        let attitude_end = self.attitude_end?;
        if self.seen.0.iter().all(|&s| s) {
            Some(StopReason::EndOfRun)
        } else if now.saturating_duration_since(attitude_end) >= self.grace {
            Some(StopReason::EndOfRunTimeout)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::messages::{AttitudeMsg, flags::END_OF_RUN};

    #[test]
    fn needs_the_attitude_end_then_all_topics_or_the_grace_time() {
        let t0 = Instant::now();
        let mut end = EndOfRun::new(Duration::from_secs(2));
        // Every topic but the attitude, each with its end-of-run flag (zeroed messages).
        let others: Vec<Record> = TopicId::ALL
            .into_iter()
            .filter(|k| *k != TopicId::Attitude)
            .map(|k| {
                let mut r = Record::decode(k, &vec![0; k.size()]).expect("a zeroed message");
                r.set_flags(END_OF_RUN);
                r
            })
            .collect();
        let (last, first) = others.split_last().expect("topics besides the attitude");
        for r in first {
            end.observe(r, t0);
        }
        assert_eq!(
            end.complete(t0 + Duration::from_secs(60)),
            None,
            "no attitude end yet"
        );
        end.observe(&AttitudeMsg::default().into(), t0);
        assert_eq!(
            end.complete(t0),
            None,
            "a sample without the flag changes nothing"
        );
        end.observe(
            &AttitudeMsg {
                flags: END_OF_RUN,
                ..Default::default()
            }
            .into(),
            t0,
        );
        assert!(end.seen(TopicId::Attitude) && !end.seen(last.kind()));
        assert_eq!(end.complete(t0 + Duration::from_millis(1999)), None);
        assert_eq!(
            end.complete(t0 + Duration::from_secs(2)),
            Some(StopReason::EndOfRunTimeout)
        );
        end.observe(last, t0 + Duration::from_secs(1));
        assert_eq!(
            end.complete(t0 + Duration::from_secs(1)),
            Some(StopReason::EndOfRun)
        );
    }
}
