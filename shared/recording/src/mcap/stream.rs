//! [`ViewStream`]: records and joined rows in, the viewable channels' messages out
//! ([`super::view`]), decimated; no file and no socket. The MCAP recorder writes what it gives
//! into `run.mcap`, the live view (`dimu-live-view`) sends it to Foxglove: both show the
//! same messages, built by the same code.

use super::order::LogTimeOrder;
use super::view::{
    self, ESTIMATE_VIEW, FRAMES_VIEW, LATENCY_VIEW, LOG_VIEW, LatencySummary, ViewChannel, level,
};
use crate::join::{DEFAULT_WINDOW, Row, SampleJoin};
#[cfg(test)]
use crate::record::Record;
use crate::record::{PerTopic, RecordView};
use dimu_runtime::graph::TopicId;
use dimu_runtime::messages::flags;
use hdrhistogram::Histogram;
use serde_json::Value;
use std::collections::BTreeMap;
use std::time::Duration;

/// One message of a viewable channel, stamped on the run's clock.
#[derive(Debug, Clone)]
pub struct ViewMessage {
    pub channel: ViewChannel,
    /// The sample's time on the run's clock (`sample_index * period`), ns.
    pub log_time_ns: u64,
    pub value: Value,
}

/// What makes a sample part of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Condition {
    /// The record carries this flag.
    Flag(u32),
    /// A shown attitude that is no rotation (NaN, not of unit norm): its frames are left
    /// out of `/tf`, and the log says so, since a viewer sees only a frame that stops moving.
    NoRotation,
}

/// A stretch of samples meeting one condition, reported once as it begins and once as it
/// ends.
#[derive(Debug, Clone, Copy)]
struct Episode {
    topic: TopicId,
    condition: Condition,
    /// Who speaks in the log, and what the flag means.
    name: &'static str,
    what: &'static str,
    since: Option<u64>,
}

const EPISODES: [Episode; 4] = [
    Episode {
        topic: TopicId::SensorSample,
        condition: Condition::Flag(flags::SUSPECT),
        name: "acquisition",
        what: "flagged suspect",
        since: None,
    },
    Episode {
        topic: TopicId::Estimate,
        condition: Condition::Flag(flags::REFUSED),
        name: "filter",
        what: "refused",
        since: None,
    },
    Episode {
        topic: TopicId::Attitude,
        condition: Condition::Flag(flags::DEGRADED),
        name: "attitude",
        what: "integrated degraded",
        since: None,
    },
    Episode {
        topic: TopicId::Attitude,
        condition: Condition::NoRotation,
        name: "view",
        what: "left out of /tf (the attitude is no rotation)",
        since: None,
    },
];

/// How long a recording holds view messages to put them in log-time order: longer than the
/// recorder's bursts (it takes its topics in turn) on a loaded machine.
pub const RECORDING_ORDER_HORIZON: Duration = Duration::from_secs(1);

/// What the viewable channels show of one run: frames and estimates of every
/// `view_every`-th sample (and the last), flag episodes as log lines, per-second latency
/// percentiles.
pub struct ViewStream {
    period_ns: f64,
    view_every: u64,
    episodes: [Episode; 4],
    /// Per second of the run, per topic: microseconds from the sample instant to publish.
    latency: BTreeMap<u64, PerTopic<Option<Histogram<u64>>>>,
    /// Truth, estimate and attitude of one sample, joined for the estimate channel.
    join: SampleJoin,
    last_time_ns: u64,
    /// What is emitted goes out in log-time order within each channel.
    order: LogTimeOrder,
}

impl ViewStream {
    /// A run of `sample_rate_hz` whose frames and estimates are shown every `view_every`-th
    /// sample (at least 1): `decimation(sample_rate_hz, VIEW_RATE_HZ)` for 50 messages a
    /// second of the run. Messages are held for `order_horizon` of the run's clock to be
    /// put in log-time order ([`LogTimeOrder`]): [`RECORDING_ORDER_HORIZON`] for a file, less
    /// for a live viewer, who would rather see it now.
    pub fn new(sample_rate_hz: f64, view_every: u64, order_horizon: Duration) -> ViewStream {
        ViewStream {
            period_ns: 1e9 / sample_rate_hz,
            view_every: view_every.max(1),
            episodes: EPISODES,
            latency: BTreeMap::new(),
            join: SampleJoin::new(DEFAULT_WINDOW),
            last_time_ns: 0,
            order: LogTimeOrder::new(order_horizon),
        }
    }

    /// View messages that came later than the order horizon and were stamped with their
    /// channel's last log time.
    pub fn restamped(&self) -> u64 {
        self.order.restamped()
    }

    /// The sample's time on the run's clock, ns: the log time of its messages.
    pub fn time_ns(&self, sample_index: u64) -> u64 {
        (sample_index as f64 * self.period_ns).round() as u64
    }

    /// Whether the sample is shown on the frames and estimate channels.
    pub fn shows(&self, sample_index: u64, end_of_run: bool) -> bool {
        sample_index.is_multiple_of(self.view_every) || end_of_run
    }

    fn emit(&mut self, out: &mut Vec<ViewMessage>, channel: ViewChannel, t: u64, value: Value) {
        self.last_time_ns = self.last_time_ns.max(t);
        self.order.hold(ViewMessage {
            channel,
            log_time_ns: t,
            value,
        });
        self.order.release(self.last_time_ns, out);
    }

    /// What `record` shows, appended to `out`: its frames (a shown sample's attitude or
    /// truth), the estimate row it completes, the flag episodes it opens or closes, and
    /// the latency seconds it completes.
    pub fn record(&mut self, record: RecordView<'_>, out: &mut Vec<ViewMessage>) {
        let kind = record.kind();
        let index = record.sample_index();
        let t = self.time_ns(index);
        self.last_time_ns = self.last_time_ns.max(t);
        let shown = self.shows(
            index,
            record.flags() & dimu_runtime::messages::flags::END_OF_RUN != 0,
        );
        match record {
            RecordView::Attitude(m) if shown => {
                self.emit(out, FRAMES_VIEW, t, view::attitude_frames(m, t))
            }
            RecordView::Truth(m) if shown => {
                self.emit(out, FRAMES_VIEW, t, view::truth_frames(m, t))
            }
            _ => {}
        }
        let row = match record {
            RecordView::Truth(m) => self.join.insert_truth(m),
            RecordView::Estimate(m) => self.join.insert_estimate(m),
            RecordView::Attitude(m) => self.join.insert_attitude(m),
            _ => None,
        };
        if let Some(row) = row {
            self.row(&row, out);
        }
        let no_rotation = match record {
            RecordView::Attitude(m) if shown => Some(!view::is_rotation(m)),
            _ => None,
        };
        self.follow_episodes(kind, index, record.flags(), no_rotation, t, out);
        let header = *record.header();
        if header.publish_time_ns > 0 && header.sample_time_ns > 0 {
            self.add_latency(
                kind,
                index,
                header.publish_time_ns.saturating_sub(header.sample_time_ns),
                out,
            );
        }
    }

    /// A joined row on the estimate channel, if its sample is shown.
    fn row(&mut self, row: &Row, out: &mut Vec<ViewMessage>) {
        if self.shows(row.sample_index, row.end_of_run) {
            let t = self.time_ns(row.sample_index);
            self.emit(out, ESTIMATE_VIEW, t, view::estimate_view(row, t));
        }
    }

    /// A line on the log channel, at the time of `sample_index`.
    pub fn log(
        &mut self,
        sample_index: u64,
        level: u8,
        name: &str,
        message: &str,
        out: &mut Vec<ViewMessage>,
    ) {
        let t = self.time_ns(sample_index);
        self.emit(out, LOG_VIEW, t, view::log(t, level, name, message));
    }

    fn follow_episodes(
        &mut self,
        kind: TopicId,
        index: u64,
        bits: u32,
        no_rotation: Option<bool>,
        t: u64,
        out: &mut Vec<ViewMessage>,
    ) {
        for i in 0..self.episodes.len() {
            let e = self.episodes[i];
            if e.topic != kind {
                continue;
            }
            let holds = match e.condition {
                Condition::Flag(flag) => bits & flag != 0,
                // Decided by shown samples only: the others are on no frame anyway.
                Condition::NoRotation => match no_rotation {
                    Some(holds) => holds,
                    None => continue,
                },
            };
            match (e.since, holds) {
                (None, true) => {
                    self.episodes[i].since = Some(index);
                    let text = format!(
                        "sample {index} {} (and those after it, until a line says otherwise)",
                        e.what
                    );
                    let line = view::log(t, level::WARNING, e.name, &text);
                    self.emit(out, LOG_VIEW, t, line);
                }
                (Some(since), false) => {
                    self.episodes[i].since = None;
                    let text = format!(
                        "samples {since} to {} {} ({} samples); sample {index} is not",
                        index.saturating_sub(1),
                        e.what,
                        index.saturating_sub(since)
                    );
                    let line = view::log(t, level::INFO, e.name, &text);
                    self.emit(out, LOG_VIEW, t, line);
                }
                _ => {}
            }
        }
    }

    fn add_latency(
        &mut self,
        kind: TopicId,
        index: u64,
        latency_ns: u64,
        out: &mut Vec<ViewMessage>,
    ) {
        let second = self.time_ns(index) / 1_000_000_000;
        let per_topic = self.latency.entry(second).or_default();
        if per_topic[kind].is_none() {
            // Auto-resizing, 3 significant figures (a valid precision: this cannot fail).
            per_topic[kind] = Histogram::new(3).ok();
        }
        if let Some(histogram) = per_topic[kind].as_mut() {
            // `record` grows the histogram to the value: a platform stall of 130 ms shows
            // as 130 ms (`saturating_record` kept every value inside the first range, 2047
            // us). It fails only past u64's range, which it then clamps to.
            let latency_us = latency_ns.div_ceil(1_000).max(1);
            if histogram.record(latency_us).is_err() {
                histogram.saturating_record(latency_us);
            }
        }
        // A second is complete once a sample two seconds later arrived (topics interleave
        // within milliseconds).
        while let Some((&first, _)) = self.latency.first_key_value() {
            if first + 2 > second {
                break;
            }
            self.flush_latency_second(out);
        }
    }

    fn flush_latency_second(&mut self, out: &mut Vec<ViewMessage>) {
        let Some((second, per_topic)) = self.latency.pop_first() else {
            return;
        };
        let summaries: Vec<(&str, LatencySummary)> = TopicId::ALL
            .iter()
            .filter_map(|&t| {
                per_topic[t].as_ref().map(|h| {
                    (
                        t.name(),
                        LatencySummary {
                            count: h.len(),
                            p50_us: h.value_at_quantile(0.5) as f64,
                            p99_us: h.value_at_quantile(0.99) as f64,
                            max_us: h.max() as f64,
                        },
                    )
                })
            })
            .collect();
        // Stamped at the end of its second, or at the last sample of a run that ended
        // inside it (a 10 s run's last second holds only sample 10 000, at 10 s).
        let t = ((second + 1) * 1_000_000_000).min(self.last_time_ns.max(second * 1_000_000_000));
        let value = view::latency_view(second, t, &summaries);
        self.emit(out, LATENCY_VIEW, t, value);
    }

    /// The end of the run: closes open flag episodes (at the latest time seen) and the
    /// latency seconds still open.
    pub fn finish(&mut self, out: &mut Vec<ViewMessage>) {
        for i in 0..self.episodes.len() {
            if let Some(since) = self.episodes[i].since.take() {
                let e = self.episodes[i];
                let text = format!(
                    "samples from {since} {} until the end of the recording",
                    e.what
                );
                let t = self.last_time_ns;
                self.emit(
                    out,
                    LOG_VIEW,
                    t,
                    view::log(t, level::WARNING, e.name, &text),
                );
            }
        }
        while !self.latency.is_empty() {
            self.flush_latency_second(out);
        }
        self.order.release_all(out);
    }
}

impl std::fmt::Debug for ViewStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewStream")
            .field("view_every", &self.view_every)
            .field("open_latency_seconds", &self.latency.len())
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_runtime::ipc::Header;
    use dimu_runtime::messages::{AttitudeMsg, SensorSampleMsg, TruthMsg};

    fn topics(out: &[ViewMessage]) -> Vec<&'static str> {
        out.iter().map(|m| m.channel.topic).collect()
    }

    #[test]
    fn frames_and_estimates_come_every_view_every_samples_and_at_the_end() {
        let mut stream = ViewStream::new(1000.0, 20, Duration::ZERO);
        let mut out = Vec::new();
        for i in 0..45 {
            let flags = if i == 44 { flags::END_OF_RUN } else { 0 };
            stream.record(
                RecordView::from(&AttitudeMsg {
                    sample_index: i,
                    compensated_wxyz: [1.0, 0.0, 0.0, 0.0],
                    raw_wxyz: [1.0, 0.0, 0.0, 0.0],
                    flags,
                    ..Default::default()
                }),
                &mut out,
            );
        }
        let times: Vec<u64> = out.iter().map(|m| m.log_time_ns).collect();
        assert_eq!(times, [0, 20_000_000, 40_000_000, 44_000_000]);
        assert!(topics(&out).iter().all(|t| *t == FRAMES_VIEW.topic));
        assert_eq!(
            out[1].value["transforms"][0]["timestamp"]["nsec"],
            20_000_000
        );
        out.clear();
        stream.record(
            RecordView::from(&TruthMsg {
                sample_index: 3,
                ..Default::default()
            }),
            &mut out,
        );
        assert!(out.is_empty(), "sample 3 is not shown");
    }

    #[test]
    fn a_flag_episode_is_told_as_it_begins_and_ends_and_closed_at_the_finish() {
        let mut stream = ViewStream::new(1000.0, 1_000_000, Duration::ZERO);
        let mut out = Vec::new();
        let sample = |i: u64, f: u32| {
            Record::from(SensorSampleMsg {
                sample_index: i,
                flags: f,
                ..Default::default()
            })
        };
        stream.record(sample(10, flags::SUSPECT).view(), &mut out);
        stream.record(sample(11, flags::SUSPECT).view(), &mut out);
        stream.record(sample(12, 0).view(), &mut out);
        stream.record(sample(20, flags::SUSPECT).view(), &mut out);
        assert_eq!(topics(&out), [LOG_VIEW.topic; 3]);
        assert_eq!(out[0].value["level"], level::WARNING);
        assert_eq!(
            out[1].value["message"],
            "samples 10 to 11 flagged suspect (2 samples); sample 12 is not"
        );
        out.clear();
        stream.finish(&mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].log_time_ns, 20_000_000);
        assert!(
            out[0].value["message"]
                .as_str()
                .unwrap()
                .contains("from 20")
        );
    }

    #[test]
    fn an_attitude_that_is_no_rotation_is_left_out_of_the_frames_and_said_in_the_log() {
        let mut stream = ViewStream::new(1000.0, 10, Duration::ZERO);
        let mut out = Vec::new();
        let attitude = |i: u64, w: f64| {
            Record::from(AttitudeMsg {
                sample_index: i,
                compensated_wxyz: [w, 0.0, 0.0, 0.0],
                raw_wxyz: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            })
        };
        for (i, w) in [(0, 1.0), (10, f64::NAN), (15, 1.0), (20, 3.0), (30, 1.0)] {
            stream.record(attitude(i, w).view(), &mut out);
        }
        let logs: Vec<&Value> = out
            .iter()
            .filter(|m| m.channel.topic == LOG_VIEW.topic)
            .map(|m| &m.value)
            .collect();
        assert_eq!(logs.len(), 2, "{logs:?}");
        assert_eq!(logs[0]["level"], level::WARNING);
        assert_eq!(
            logs[0]["message"],
            "sample 10 left out of /tf (the attitude is no rotation) (and those after it, \
             until a line says otherwise)"
        );
        // Sample 15 is not shown and decides nothing; sample 30 ends the episode.
        assert_eq!(
            logs[1]["message"],
            "samples 10 to 29 left out of /tf (the attitude is no rotation) (20 samples); \
             sample 30 is not"
        );
        let frames: Vec<usize> = out
            .iter()
            .filter(|m| m.channel.topic == FRAMES_VIEW.topic)
            .map(|m| m.value["transforms"].as_array().map_or(0, Vec::len))
            .collect();
        assert_eq!(frames, [2, 1, 1, 2], "the body frame left out at 10 and 20");
    }

    #[test]
    fn a_latency_second_is_summarised_once_two_seconds_later_arrived() {
        let mut stream = ViewStream::new(1000.0, 1_000_000, Duration::ZERO);
        let mut out = Vec::new();
        let sample = |i: u64, latency_us: u64| {
            Record::from(SensorSampleMsg {
                header: Header {
                    sample_time_ns: 1_000,
                    publish_time_ns: 1_000 + latency_us * 1_000,
                    ..Default::default()
                },
                sample_index: i,
                ..Default::default()
            })
        };
        for i in 0..100 {
            stream.record(sample(i, 10 + i % 2).view(), &mut out);
        }
        stream.record(sample(1500, 50).view(), &mut out);
        assert!(out.is_empty(), "second 0 still open");
        stream.record(sample(2000, 50).view(), &mut out);
        assert_eq!(topics(&out), [LATENCY_VIEW.topic]);
        let s = &out[0].value["from_sample_instant"]["sensor_sample"];
        assert_eq!(
            (s["count"].as_u64(), s["max_us"].as_f64()),
            (Some(100), Some(11.0))
        );
        assert_eq!(out[0].log_time_ns, 1_000_000_000);
        out.clear();
        // A platform stall: the view shows it as it was, not clamped.
        stream.record(sample(2001, 130_791).view(), &mut out);
        stream.finish(&mut out);
        assert_eq!(out.len(), 2, "seconds 1 and 2 at the finish");
        let s = &out[1].value["from_sample_instant"]["sensor_sample"];
        let max_us = s["max_us"].as_f64().unwrap();
        assert!(
            (max_us - 130_791.0).abs() <= 130_791.0 * 1e-3,
            "{max_us} us shown for 130 791 us"
        );
        assert_eq!(
            out[1].log_time_ns, 2_001_000_000,
            "the last second is stamped at the run's last sample, not after it"
        );
    }
}
