//! The functional core of the telemetry: the pipeline's records in, the ground link's JSON
//! messages out (no socket, no IPC). What a vehicle knows, never the simulator's truth:
//! decimated estimates with their sigmas and attitudes, health once a second, and, from the
//! recorder's view stream, the per-second latency summaries and the flag episodes (`/latency`
//! and `/log` of `run.mcap`).

use dimu_core::scenario::{TelemetryConfig, TelemetryTopic};
use dimu_core::state::{STATE_COUNT, STATES};
#[cfg(test)]
use dimu_recording::Record;
use dimu_recording::RecordView;
use dimu_recording::csv::decimation;
use dimu_recording::mcap::view::{LATENCY_VIEW, LOG_VIEW};
use dimu_recording::mcap::{ViewMessage, ViewStream};
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, flags};
use serde_json::{Value, json};
use std::time::Duration;

/// Health goes once per this many wall-clock seconds.
pub const HEALTH_PERIOD_S: f64 = 1.0;

/// One message for the ground link: its topic (the key is `<key_prefix>/<topic>`) and payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub topic: TelemetryTopic,
    pub value: Value,
}

/// Samples between two messages of a topic sent `rate_hz` times per wall-clock second, for
/// a run of `sample_rate_hz` at `time_scale` (the link's load does not grow with the speed).
pub fn send_every(sample_rate_hz: f64, time_scale: f64, rate_hz: f64) -> u64 {
    decimation(sample_rate_hz * time_scale, rate_hz)
}

/// The filter's `StepOutcome` by its number in [`EstimateMsg::outcome`].
pub fn outcome_name(outcome: u32) -> &'static str {
    match outcome {
        0 => "initialised",
        1 => "updated",
        2 => "gated",
        3 => "reanchored",
        4 => "refused",
        _ => "unknown",
    }
}

/// Counts since the start of the telemetry, and the latest flags seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Health {
    samples_suspect: u64,
    estimates_refused: u64,
    attitudes_degraded: u64,
    sample_suspect_now: bool,
    estimate_refused_now: bool,
    attitude_degraded_now: bool,
}

/// The records of one run, turned into the ground link's messages.
#[derive(Debug)]
pub struct TelemetryFeed {
    topics: Vec<TelemetryTopic>,
    every: u64,
    health_every: u64,
    /// Latency seconds and flag episodes; it is given no truth, so it joins no estimate row.
    view: ViewStream,
    health: Health,
    records: u64,
    lost_in_queues: u64,
    views: Vec<ViewMessage>,
    out: Vec<Outgoing>,
}

impl TelemetryFeed {
    pub fn new(config: &TelemetryConfig, sample_rate_hz: f64, time_scale: f64) -> TelemetryFeed {
        TelemetryFeed {
            topics: config.topics.clone(),
            every: send_every(sample_rate_hz, time_scale, config.rate_hz),
            health_every: send_every(sample_rate_hz, time_scale, 1.0 / HEALTH_PERIOD_S),
            // Frames and estimates of the view stream are not sent: shown only at the end.
            // Nothing is held back for order (the ground wants it now): a late line is
            // only restamped.
            view: ViewStream::new(sample_rate_hz, u64::MAX, Duration::ZERO),
            health: Health::default(),
            records: 0,
            lost_in_queues: 0,
            views: Vec::new(),
            out: Vec::new(),
        }
    }

    /// Samples between two estimates (and two attitudes).
    pub fn every(&self) -> u64 {
        self.every
    }

    fn sends(&self, topic: TelemetryTopic) -> bool {
        self.topics.contains(&topic)
    }

    fn shows(&self, index: u64, flags_bits: u32, every: u64) -> bool {
        index.is_multiple_of(every) || flags_bits & flags::END_OF_RUN != 0
    }

    /// Messages the telemetry's own queues lost so far (reported in health).
    pub fn set_lost_in_queues(&mut self, lost: u64) {
        self.lost_in_queues = lost;
    }

    /// One record of any topic.
    pub fn take(&mut self, record: RecordView<'_>) {
        if matches!(record, RecordView::Truth(_)) {
            return;
        }
        self.records += 1;
        match record {
            RecordView::SensorSample(m) => {
                self.health.sample_suspect_now = m.flags & flags::SUSPECT != 0;
                self.health.samples_suspect += u64::from(self.health.sample_suspect_now);
            }
            RecordView::Estimate(m) => {
                self.health.estimate_refused_now = m.flags & flags::REFUSED != 0;
                self.health.estimates_refused += u64::from(self.health.estimate_refused_now);
                if self.sends(TelemetryTopic::Estimate)
                    && self.shows(m.sample_index, m.flags, self.every)
                {
                    self.out.push(Outgoing {
                        topic: TelemetryTopic::Estimate,
                        value: estimate_message(m),
                    });
                }
                if self.sends(TelemetryTopic::Health)
                    && self.shows(m.sample_index, m.flags, self.health_every)
                {
                    let value = self.health_message(m);
                    self.out.push(Outgoing {
                        topic: TelemetryTopic::Health,
                        value,
                    });
                }
            }
            RecordView::Attitude(m) => {
                self.health.attitude_degraded_now = m.flags & flags::DEGRADED != 0;
                self.health.attitudes_degraded += u64::from(self.health.attitude_degraded_now);
                if self.sends(TelemetryTopic::Attitude)
                    && self.shows(m.sample_index, m.flags, self.every)
                {
                    self.out.push(Outgoing {
                        topic: TelemetryTopic::Attitude,
                        value: attitude_message(m),
                    });
                }
            }
            _ => {}
        }
        self.view.record(record, &mut self.views);
        self.take_views();
    }

    /// The end: open flag episodes and latency seconds are closed, and `note` (why the
    /// telemetry stopped) goes out on the faults topic at the latest sample seen.
    pub fn finish(&mut self, last_sample_index: u64, note: &str) {
        self.view.log(
            last_sample_index,
            dimu_recording::mcap::view::level::INFO,
            "telemetry",
            note,
            &mut self.views,
        );
        self.view.finish(&mut self.views);
        self.take_views();
    }

    /// The view stream's latency and log messages, as latency and faults.
    fn take_views(&mut self) {
        for m in self.views.drain(..) {
            let topic = if m.channel.topic == LATENCY_VIEW.topic {
                TelemetryTopic::Latency
            } else if m.channel.topic == LOG_VIEW.topic {
                TelemetryTopic::Faults
            } else {
                continue;
            };
            if self.topics.contains(&topic) {
                self.out.push(Outgoing {
                    topic,
                    value: m.value,
                });
            }
        }
    }

    fn health_message(&self, m: &EstimateMsg) -> Value {
        let h = &self.health;
        json!({
            "sample_index": m.sample_index,
            "time_s": finite(m.time_s),
            "filter": {
                "outcome": outcome_name(m.outcome),
                "nis": finite(m.nis),
                "updated": m.updated,
                "gated": m.gated,
                "reanchored": m.reanchored,
                "refused": m.refused,
            },
            "now": {
                "sample_suspect": h.sample_suspect_now,
                "estimate_refused": h.estimate_refused_now,
                "attitude_degraded": h.attitude_degraded_now,
            },
            "since_start": {
                "samples_suspect": h.samples_suspect,
                "estimates_refused": h.estimates_refused,
                "attitudes_degraded": h.attitudes_degraded,
            },
            "telemetry": {
                "records_read": self.records,
                "lost_in_queues": self.lost_in_queues,
            },
        })
    }

    /// The messages made since the last call, oldest first.
    pub fn drain(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.out.drain(..)
    }
}

/// Every state's estimate and sigma in display units (each name ends in its unit), as
/// `estimates.csv` has them: `value * to_display`, `sqrt(P_ii) * |to_display|`.
pub fn estimate_message(m: &EstimateMsg) -> Value {
    let states: serde_json::Map<String, Value> = STATES
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let sigma = m.covariance[i * STATE_COUNT + i].sqrt();
            (
                s.name.to_string(),
                json!({
                    "estimate": finite(m.state[i] * s.to_display),
                    "sigma": finite(sigma * s.to_display.abs()),
                }),
            )
        })
        .collect();
    json!({
        "sample_index": m.sample_index,
        "time_s": finite(m.time_s),
        "end_of_run": m.flags & flags::END_OF_RUN != 0,
        "refused": m.flags & flags::REFUSED != 0,
        "outcome": outcome_name(m.outcome),
        "nis": finite(m.nis),
        "states": states,
    })
}

/// The attitude, body to reference, as integrated with IMU B compensated and raw.
pub fn attitude_message(m: &AttitudeMsg) -> Value {
    json!({
        "sample_index": m.sample_index,
        "time_s": finite(m.time_s),
        "end_of_run": m.flags & flags::END_OF_RUN != 0,
        "degraded": m.flags & flags::DEGRADED != 0,
        "estimate_index": m.estimate_index,
        "compensated_wxyz": m.compensated_wxyz.map(finite),
        "raw_wxyz": m.raw_wxyz.map(finite),
    })
}

/// JSON has no NaN or infinity: such a value is sent as null.
fn finite(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::ipc::Header;
    use dimu_runtime::messages::{SensorSampleMsg, TruthMsg};

    fn config(topics: &[TelemetryTopic]) -> TelemetryConfig {
        TelemetryConfig {
            enabled: true,
            rate_hz: 10.0,
            topics: topics.to_vec(),
            ..TelemetryConfig::default()
        }
    }

    fn estimate(i: u64, f: u32) -> Record {
        let mut m = EstimateMsg {
            header: Header {
                sample_time_ns: 1_000,
                publish_time_ns: 1_000 + 20_000 * (1 + i % 3),
                ..Default::default()
            },
            sample_index: i,
            time_s: i as f64 * 1e-3,
            flags: f,
            outcome: 1,
            ..Default::default()
        };
        m.state[2] = 1e-6 * i as f64;
        m.covariance[2 * STATE_COUNT + 2] = 4e-12;
        Record::from(m)
    }

    fn attitude(i: u64, f: u32) -> Record {
        Record::from(AttitudeMsg {
            sample_index: i,
            compensated_wxyz: [1.0, 0.0, 0.0, 0.0],
            raw_wxyz: [1.0, 0.0, 0.0, 0.0],
            flags: f,
            ..Default::default()
        })
    }

    fn sent(feed: &mut TelemetryFeed, topic: TelemetryTopic) -> Vec<Value> {
        feed.drain()
            .filter(|o| o.topic == topic)
            .map(|o| o.value)
            .collect()
    }

    #[test]
    fn the_rate_is_of_wall_clock_time_at_any_speed() {
        assert_eq!(send_every(1000.0, 1.0, 10.0), 100);
        assert_eq!(send_every(1000.0, 5.0, 25.0), 200);
        assert_eq!(send_every(10.0, 1.0, 50.0), 1, "at most every sample");
    }

    #[test]
    fn estimates_go_every_n_samples_and_at_the_end_in_display_units() {
        let mut feed = TelemetryFeed::new(&config(&TelemetryTopic::ALL), 1000.0, 1.0);
        for i in 0..=250 {
            let f = if i == 250 { flags::END_OF_RUN } else { 0 };
            feed.take(estimate(i, f).view());
        }
        let estimates = sent(&mut feed, TelemetryTopic::Estimate);
        let indices: Vec<u64> = estimates
            .iter()
            .map(|v| v["sample_index"].as_u64().unwrap())
            .collect();
        assert_eq!(indices, [0, 100, 200, 250]);
        let last = &estimates[3];
        assert_eq!(last["end_of_run"], true);
        assert_eq!(last["outcome"], "updated");
        let s = &last["states"][STATES[2].name];
        assert_eq!(s["estimate"].as_f64(), Some(250e-6 * STATES[2].to_display));
        assert_eq!(s["sigma"].as_f64(), Some(2e-6 * STATES[2].to_display.abs()));
        assert_eq!(last["states"].as_object().unwrap().len(), STATE_COUNT);
    }

    #[test]
    fn health_counts_flags_once_a_second_of_wall_clock_time() {
        let mut feed = TelemetryFeed::new(&config(&[TelemetryTopic::Health]), 1000.0, 2.0);
        for i in 0..=2000 {
            feed.take(RecordView::from(&SensorSampleMsg {
                sample_index: i,
                flags: if (10..15).contains(&i) {
                    flags::SUSPECT
                } else {
                    0
                },
                ..Default::default()
            }));
            let refused = if (10..13).contains(&i) {
                flags::REFUSED
            } else {
                0
            };
            feed.take(estimate(i, refused).view());
            feed.take(attitude(i, if i == 2000 { flags::DEGRADED } else { 0 }).view());
        }
        feed.set_lost_in_queues(7);
        feed.take(estimate(2001, flags::END_OF_RUN).view());
        let health = sent(&mut feed, TelemetryTopic::Health);
        let indices: Vec<u64> = health
            .iter()
            .map(|v| v["sample_index"].as_u64().unwrap())
            .collect();
        assert_eq!(
            indices,
            [0, 2000, 2001],
            "every 2000 samples at 2x, and the end"
        );
        let last = &health[2];
        assert_eq!(last["since_start"]["samples_suspect"], 5);
        assert_eq!(last["since_start"]["estimates_refused"], 3);
        assert_eq!(last["since_start"]["attitudes_degraded"], 1);
        assert_eq!(last["now"]["attitude_degraded"], true);
        assert_eq!(last["now"]["estimate_refused"], false);
        assert_eq!(last["telemetry"]["lost_in_queues"], 7);
        assert_eq!(last["filter"]["outcome"], "updated");
    }

    #[test]
    fn faults_and_latency_come_from_the_view_stream_and_truth_is_never_read() {
        let mut feed = TelemetryFeed::new(
            &config(&[TelemetryTopic::Faults, TelemetryTopic::Latency]),
            1000.0,
            1.0,
        );
        feed.take(RecordView::from(&TruthMsg {
            sample_index: 5,
            header: Header {
                sample_time_ns: 1,
                publish_time_ns: 2,
                ..Default::default()
            },
            ..Default::default()
        }));
        assert_eq!(feed.records, 0, "truth is not the vehicle's");
        for i in 0..2100 {
            feed.take(estimate(i, if i == 40 { flags::REFUSED } else { 0 }).view());
        }
        let out: Vec<Outgoing> = feed.drain().collect();
        let faults: Vec<&Outgoing> = out
            .iter()
            .filter(|o| o.topic == TelemetryTopic::Faults)
            .collect();
        assert_eq!(faults.len(), 2, "the refused episode's start and end");
        assert!(
            faults[1].value["message"]
                .as_str()
                .unwrap()
                .contains("refused")
        );
        let latency: Vec<&Outgoing> = out
            .iter()
            .filter(|o| o.topic == TelemetryTopic::Latency)
            .collect();
        assert_eq!(latency.len(), 1, "second 0 is complete once second 2 began");
        let e = &latency[0].value["from_sample_instant"]["estimate"];
        assert_eq!(e["count"], 1000);
        assert_eq!(e["max_us"].as_f64(), Some(60.0));
        assert!(latency[0].value["from_sample_instant"]["truth"].is_null());
        assert!(
            out.iter().all(|o| o.topic != TelemetryTopic::Estimate),
            "not asked for"
        );
        feed.finish(2099, "stopped");
        let end: Vec<Outgoing> = feed.drain().collect();
        assert_eq!(end[0].value["message"], "stopped");
        assert_eq!(end[0].value["name"], "telemetry");
        assert_eq!(end.len(), 3, "the note and seconds 1 and 2");
    }
}
