//! After a run: for each injected fault, when it began and ended, when and by whom it was
//! detected, what the pipeline did about it, how long recovery took, how many samples were
//! lost, and the estimation and attitude errors during and after it.
//!
//! The inputs are the launcher's `faults.json` ([`FaultLog`]) and the recorder's log, read
//! into a per-sample [`Timeline`] (what was published, against the truth).

use crate::Record;
use dimu_core::state::STATE_COUNT;
use dimu_runtime::faults::FaultSpec;
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, TruthMsg, flags};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// Recovered: this many samples in a row estimated, with every error state inside 3 sigma
/// (or inside the worst of the [`BASELINE_SAMPLES`] before the fault, if that is wider).
const RECOVERED_AFTER_SAMPLES: u64 = 100;
/// Samples before a fault that set its error envelope.
const BASELINE_SAMPLES: u64 = 2000;
/// A detection this long (sample time) before the fault's start cannot be about it.
const DETECTION_LEAD_S: f64 = 0.0;
/// Detections this long after the fault ended still count as detecting it.
const DETECTION_GRACE_S: f64 = 1.0;

/// One fault of a run, as the launcher handed it out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    pub id: u32,
    pub spec: FaultSpec,
    /// "scenario" or "live".
    pub origin: String,
}

/// One event of a run: a fault injected or cleared, or something detected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// "injected", "cleared" or "detected".
    pub event: String,
    pub fault_id: Option<u32>,
    /// The process that reported it (the launcher's own: `launcher` or `launcher (<process>)`).
    pub by: String,
    pub topic: Option<String>,
    /// The fault kind (injected, cleared) or the detection (detected).
    pub what: String,
    pub sample_index: u64,
    pub time_s: f64,
    pub count: u64,
    /// Seconds of wall-clock time since the run's START.
    pub wall_s: f64,
}

/// `faults.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultLog {
    pub faults: Vec<FaultRecord>,
    pub events: Vec<EventRecord>,
}

/// What was published for one sample, against the truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SampleOutcome {
    /// The largest `|estimate - truth| / sigma` over the 25 error states (NaN: unusable).
    pub worst_sigma_ratio: Option<f64>,
    /// The filter updated its state with this sample.
    pub updated: bool,
    pub refused: bool,
    pub attitude_error_mrad: Option<f64>,
    pub attitude_degraded: bool,
}

/// Per sample index, what the run published.
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    pub period_s: f64,
    pub samples: BTreeMap<u64, SampleOutcome>,
    truth: HashMap<u64, TruthMsg>,
}

impl Timeline {
    pub fn new(period_s: f64) -> Timeline {
        Timeline {
            period_s,
            ..Timeline::default()
        }
    }

    /// Takes one recorded message (in any order).
    pub fn add(&mut self, record: &Record) {
        match record {
            Record::Truth(t) => {
                self.truth.insert(t.sample_index, **t);
                // Only recent truth is needed to pair with what comes late.
                if self.truth.len() > 20_000 {
                    let newest = t.sample_index;
                    self.truth.retain(|i, _| i + 10_000 > newest);
                }
            }
            Record::Estimate(e) => self.add_estimate(e),
            Record::Attitude(a) => self.add_attitude(a),
            _ => {}
        }
    }

    fn add_estimate(&mut self, e: &EstimateMsg) {
        let Some(truth) = self.truth.get(&e.sample_index) else {
            return;
        };
        let ratio = (2..STATE_COUNT)
            .map(|i| {
                let sigma = e.covariance[i * STATE_COUNT + i].sqrt();
                (e.state[i] - truth.state[i]).abs() / sigma
            })
            .fold(
                0.0_f64,
                |worst, r| if r.is_nan() { f64::NAN } else { worst.max(r) },
            );
        let slot = self.samples.entry(e.sample_index).or_default();
        slot.worst_sigma_ratio = Some(ratio);
        slot.updated = e.outcome == 1;
        slot.refused = e.flags & flags::REFUSED != 0;
    }

    fn add_attitude(&mut self, a: &AttitudeMsg) {
        let Some(truth) = self.truth.get(&a.sample_index) else {
            return;
        };
        let q =
            |w: [f64; 4]| UnitQuaternion::new_unchecked(Quaternion::new(w[0], w[1], w[2], w[3]));
        let error = q(a.compensated_wxyz).angle_to(&q(truth.attitude_wxyz)) * 1e3;
        let slot = self.samples.entry(a.sample_index).or_default();
        slot.attitude_error_mrad = Some(error);
        slot.attitude_degraded = a.flags & flags::DEGRADED != 0;
    }
}

/// Errors over a stretch of samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// The worst `|estimate - truth| / sigma` of any error state (None: nothing published,
    /// or a published estimate was not even finite).
    pub worst_sigma_ratio: Option<f64>,
    pub worst_attitude_error_mrad: Option<f64>,
}

/// What happened to one fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultOutcome {
    pub id: u32,
    pub target: String,
    pub kind: String,
    pub injected_s: Option<f64>,
    pub cleared_s: Option<f64>,
    /// The first detection: by whom, what, on which topic.
    pub detected_by: Option<String>,
    pub detected_s: Option<f64>,
    /// Wall-clock time from injection to the first detection, ms.
    pub detection_latency_ms: Option<f64>,
    /// Every process that detected it, with what.
    pub detections: Vec<String>,
    /// What the pipeline did: refusals, degraded attitude, restarts.
    pub response: String,
    /// The envelope the estimates had to return into, sigmas.
    pub envelope_sigmas: f64,
    /// Sample time from the end of the fault to recovery: the first of 100 samples in a row
    /// estimated inside the envelope.
    pub recovery_s: Option<f64>,
    /// Samples from injection to recovery without an updated estimate (or not recorded).
    pub samples_lost: u64,
    pub during: ErrorStats,
    pub after: ErrorStats,
    /// At the end of the run.
    pub at_end: ErrorStats,
}

/// One outcome per fault in `log`; `restarts` names the processes restarted, with the
/// sample time of each restart.
pub fn assess(
    log: &FaultLog,
    timeline: &Timeline,
    restarts: &[(String, f64)],
) -> Vec<FaultOutcome> {
    log.faults
        .iter()
        .map(|f| assess_one(f, log, timeline, restarts))
        .collect()
}

fn assess_one(
    fault: &FaultRecord,
    log: &FaultLog,
    timeline: &Timeline,
    restarts: &[(String, f64)],
) -> FaultOutcome {
    let of_fault = |event: &str| {
        log.events
            .iter()
            .find(|e| e.fault_id == Some(fault.id) && e.event == event)
    };
    let injected = of_fault("injected");
    let cleared = of_fault("cleared");
    let injected_s = injected.map(|e| e.time_s);
    let cleared_s = cleared.map(|e| e.time_s).or_else(|| {
        // A crash has no end: it is over when it happened.
        injected_s.filter(|_| fault.spec.kind.name() == "crash")
    });
    let window_end_s = cleared_s.unwrap_or(f64::INFINITY) + DETECTION_GRACE_S;
    let detections: Vec<&EventRecord> = match injected_s {
        Some(start) => log
            .events
            .iter()
            .filter(|e| {
                e.event == "detected"
                    && e.time_s >= start - DETECTION_LEAD_S
                    && e.time_s <= window_end_s
            })
            .collect(),
        None => Vec::new(),
    };
    let first = detections
        .iter()
        .min_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
    let describe = |e: &EventRecord| match &e.topic {
        Some(t) => format!("{}: {} on {t}", e.by, e.what),
        None => format!("{}: {}", e.by, e.what),
    };
    let mut seen = Vec::new();
    for e in &detections {
        let d = describe(e);
        if !seen.contains(&d) {
            seen.push(d);
        }
    }

    let period = timeline.period_s;
    let index_of = |t: f64| (t / period).round().max(0.0) as u64;
    let start_index = injected_s.map(index_of);
    let end_index = cleared_s.map(index_of);
    let last_index = timeline.samples.keys().next_back().copied().unwrap_or(0);

    // Back inside 3 sigma, or inside what the run had in the seconds before the fault (with
    // 25 states, one of them a little beyond 3 sigma for a while is normal).
    let before = start_index.map_or(ErrorStats::default(), |s| {
        stats(timeline, s.saturating_sub(BASELINE_SAMPLES), s)
    });
    let envelope = before
        .worst_sigma_ratio
        .filter(|r| r.is_finite())
        .unwrap_or(0.0)
        .max(3.0);
    let recovered_index = end_index.and_then(|end| recovered_from(timeline, end, envelope));
    let stretch = |from: u64, to: u64| stats(timeline, from, to);
    let during = match (start_index, end_index) {
        (Some(s), Some(e)) => stretch(s, e.max(s + 1)),
        _ => ErrorStats::default(),
    };
    let after = end_index.map_or_else(ErrorStats::default, |e| stretch(e, last_index + 1));
    let at_end = stretch(last_index, last_index + 1);
    let lost_until = recovered_index.or(end_index).unwrap_or(last_index);
    let samples_lost = start_index.map_or(0, |s| {
        (s..lost_until)
            .filter(|i| !timeline.samples.get(i).is_some_and(|o| o.updated))
            .count() as u64
    });

    let (mut refused, mut degraded) = (0, 0);
    if let (Some(s), Some(e)) = (start_index, Some(lost_until)) {
        for (_, o) in timeline.samples.range(s..e.max(s + 1)) {
            refused += u64::from(o.refused);
            degraded += u64::from(o.attitude_degraded);
        }
    }
    let mut response = Vec::new();
    if refused > 0 {
        response.push(format!("filter refused {refused}"));
    }
    if degraded > 0 {
        response.push(format!("attitude degraded {degraded}"));
    }
    for (process, at_s) in restarts {
        if injected_s.is_some_and(|s| *at_s >= s && *at_s <= window_end_s + 5.0) {
            response.push(format!("{process} restarted"));
        }
    }

    FaultOutcome {
        id: fault.id,
        target: fault.spec.target(),
        kind: fault.spec.kind.name().to_string(),
        injected_s,
        cleared_s,
        detected_by: first.map(|e| describe(e)),
        detected_s: first.map(|e| e.time_s),
        detection_latency_ms: first
            .zip(injected)
            .map(|(d, i)| ((d.wall_s - i.wall_s) * 1e3).max(0.0)),
        detections: seen,
        response: if response.is_empty() {
            "none needed".into()
        } else {
            response.join(", ")
        },
        envelope_sigmas: envelope,
        recovery_s: recovered_index
            .zip(end_index)
            .map(|(r, e)| r.saturating_sub(e) as f64 * period),
        samples_lost,
        during,
        after,
        at_end,
    }
}

/// The first index at or after `from` that starts a run of [`RECOVERED_AFTER_SAMPLES`]
/// recorded samples, each estimated with every error state inside `envelope` sigmas.
/// Samples the recorder did not record neither count nor break the run (a recorder's own
/// loss is not the pipeline's).
fn recovered_from(timeline: &Timeline, from: u64, envelope: f64) -> Option<u64> {
    let mut run: Option<(u64, u64)> = None;
    for (&i, o) in timeline.samples.range(from..) {
        let good = o.updated && o.worst_sigma_ratio.is_some_and(|r| r <= envelope);
        if !good {
            run = None;
            continue;
        }
        let (start, count) = run.get_or_insert((i, 0));
        *count += 1;
        if *count >= RECOVERED_AFTER_SAMPLES {
            return Some(*start);
        }
    }
    None
}

/// Over the samples `from..to` recorded; none when the stretch is empty or reversed (a
/// recording that stopped before the fault ended: `to` is its last sample).
fn stats(timeline: &Timeline, from: u64, to: u64) -> ErrorStats {
    let mut s = ErrorStats::default();
    let mut worst_nan = false;
    for (_, o) in timeline.samples.range(from..to.max(from)) {
        if let Some(r) = o.worst_sigma_ratio {
            worst_nan |= r.is_nan();
            s.worst_sigma_ratio = Some(s.worst_sigma_ratio.unwrap_or(0.0).max(r));
        }
        if let Some(a) = o.attitude_error_mrad {
            s.worst_attitude_error_mrad = Some(s.worst_attitude_error_mrad.unwrap_or(0.0).max(a));
        }
    }
    if worst_nan {
        s.worst_sigma_ratio = Some(f64::INFINITY);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::faults::FaultKind;
    use dimu_runtime::graph::TopicId;

    fn event(event: &str, by: &str, what: &str, time_s: f64, wall_s: f64) -> EventRecord {
        EventRecord {
            event: event.into(),
            fault_id: (event != "detected").then_some(0),
            by: by.into(),
            topic: Some("sensor_sample".into()),
            what: what.into(),
            sample_index: (time_s * 1000.0) as u64,
            time_s,
            count: 1,
            wall_s,
        }
    }

    /// 10 s at 1 kHz; inside 3 sigma except 2.0..2.5 s, refused in 2.0..2.2 s.
    fn timeline() -> Timeline {
        let mut t = Timeline::new(1e-3);
        for i in 0..10_000u64 {
            let bad = (2000..2500).contains(&i);
            let refused = (2000..2200).contains(&i);
            t.samples.insert(
                i,
                SampleOutcome {
                    worst_sigma_ratio: Some(if bad { 5.0 } else { 1.0 }),
                    updated: !refused,
                    refused,
                    attitude_error_mrad: Some(i as f64 * 1e-3),
                    attitude_degraded: refused,
                },
            );
        }
        t
    }

    #[test]
    fn a_fault_is_timed_from_injection_to_recovery() {
        let log = FaultLog {
            faults: vec![FaultRecord {
                id: 0,
                spec: FaultSpec::on_topic(TopicId::SensorSample, FaultKind::Garbage, 2.0, 0.2),
                origin: "scenario".into(),
            }],
            events: vec![
                event("detected", "filter", "gated", 1.0, 1.0),
                event("injected", "acquisition", "garbage", 2.0, 2.0),
                event("detected", "motor", "non_finite", 2.0, 2.0005),
                event("detected", "filter", "non_finite", 2.0, 2.0004),
                event("cleared", "acquisition", "garbage", 2.2, 2.2),
            ],
        };
        let out = &assess(&log, &timeline(), &[])[0];
        assert_eq!(
            out.detected_by.as_deref(),
            Some("filter: non_finite on sensor_sample")
        );
        assert!((out.detection_latency_ms.unwrap() - 0.4).abs() < 1e-6);
        assert_eq!(
            out.detections.len(),
            2,
            "the detection before the fault is not about it"
        );
        assert!(
            (out.recovery_s.unwrap() - 0.3).abs() < 1e-9,
            "{:?}",
            out.recovery_s
        );
        assert_eq!(out.samples_lost, 200);
        assert_eq!(out.response, "filter refused 200, attitude degraded 200");
        assert_eq!(out.during.worst_sigma_ratio, Some(5.0));
        assert_eq!(out.at_end.worst_sigma_ratio, Some(1.0));
    }

    #[test]
    fn an_undetected_fault_says_so() {
        let log = FaultLog {
            faults: vec![FaultRecord {
                id: 0,
                spec: FaultSpec::on_topic(TopicId::Attitude, FaultKind::Wrong, 5.0, 1.0),
                origin: "live".into(),
            }],
            events: vec![
                event("injected", "attitude", "wrong", 5.0, 5.0),
                event("cleared", "attitude", "wrong", 6.0, 6.0),
            ],
        };
        let out = &assess(&log, &timeline(), &[])[0];
        assert_eq!(out.detected_by, None);
        assert_eq!(out.response, "none needed");
        assert_eq!(out.recovery_s, Some(0.0));
    }

    /// The recording stopped (a full disk, the recorder gone) before the fault ended: the
    /// stretches past the recording's last sample are empty, not a panic.
    #[test]
    fn a_fault_past_the_end_of_the_recording_is_assessed_on_what_was_recorded() {
        let log = FaultLog {
            faults: vec![FaultRecord {
                id: 0,
                spec: FaultSpec::on_topic(TopicId::SensorSample, FaultKind::Garbage, 12.0, 1.0),
                origin: "scenario".into(),
            }],
            events: vec![
                event("injected", "acquisition", "garbage", 12.0, 12.0),
                event("cleared", "acquisition", "garbage", 13.0, 13.0),
            ],
        };
        let out = &assess(&log, &timeline(), &[])[0];
        assert_eq!(out.during, ErrorStats::default());
        assert_eq!(out.after, ErrorStats::default());
        assert_eq!(out.recovery_s, None);
        assert_eq!(out.at_end.worst_sigma_ratio, Some(1.0));
    }
}
