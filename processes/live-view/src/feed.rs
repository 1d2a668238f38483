//! The functional core of the live view: the pipeline's records in, the viewable channels'
//! messages out, with the recorder's view stream (which joins the samples) (so the live view shows what
//! `run.mcap` holds, decimated for the wire).

use dimu_recording::RecordView;
use dimu_recording::csv::decimation;
use dimu_recording::mcap::view::VIEW_RATE_HZ;
use dimu_recording::mcap::{ViewMessage, ViewStream};
use std::time::Duration;

/// Frames and estimates are shown every this many samples: [`VIEW_RATE_HZ`] of wall-clock
/// time, whatever the run's speed (a run at 5x sends 50 estimates a second, each 100
/// samples apart at 1 kHz, not 250), so the client's load does not grow with the speed.
pub fn view_every(sample_rate_hz: f64, time_scale: f64) -> u64 {
    decimation(sample_rate_hz * time_scale, VIEW_RATE_HZ)
}

/// How long (of the run's clock) the live view holds its messages to send them in log-time
/// order: five frames at 50 Hz, short enough to look live (a recording holds a second).
pub const LIVE_ORDER_HORIZON: Duration = Duration::from_millis(100);

/// The records of one run, joined and turned into view messages.
#[derive(Debug)]
pub struct LiveFeed {
    stream: ViewStream,
    out: Vec<ViewMessage>,
}

impl LiveFeed {
    pub fn new(sample_rate_hz: f64, view_every: u64) -> LiveFeed {
        LiveFeed {
            stream: ViewStream::new(sample_rate_hz, view_every, LIVE_ORDER_HORIZON),
            out: Vec::new(),
        }
    }

    /// One record of any topic: what it shows on its own (frames, flag episodes, latency
    /// seconds), then the estimate row it completes, if any.
    pub fn take(&mut self, record: RecordView<'_>) {
        self.stream.record(record, &mut self.out);
    }

    /// The end: open flag episodes and latency seconds are closed.
    pub fn finish(&mut self) {
        self.stream.finish(&mut self.out);
    }

    /// A line on the log channel at the latest sample seen.
    pub fn note(&mut self, sample_index: u64, level: u8, message: &str) {
        self.stream
            .log(sample_index, level, "live_view", message, &mut self.out);
    }

    /// The messages made since the last call, oldest first.
    pub fn drain(&mut self) -> std::vec::Drain<'_, ViewMessage> {
        self.out.drain(..)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_recording::mcap::view::{ESTIMATE_VIEW, FRAMES_VIEW};
    use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, TruthMsg, flags};

    fn sample(feed: &mut LiveFeed, i: u64, end: bool) {
        let flags = if end { flags::END_OF_RUN } else { 0 };
        let q = [1.0, 0.0, 0.0, 0.0];
        feed.take(RecordView::from(&TruthMsg {
            sample_index: i,
            attitude_wxyz: q,
            flags,
            ..Default::default()
        }));
        feed.take(RecordView::from(&AttitudeMsg {
            sample_index: i,
            compensated_wxyz: q,
            raw_wxyz: q,
            flags,
            ..Default::default()
        }));
        feed.take(RecordView::from(&EstimateMsg {
            sample_index: i,
            time_s: i as f64 * 1e-3,
            flags,
            ..Default::default()
        }));
    }

    #[test]
    fn the_wire_gets_the_view_rate_of_wall_clock_time_at_any_speed() {
        assert_eq!(view_every(1000.0, 1.0), 20);
        assert_eq!(view_every(1000.0, 5.0), 100);
        assert_eq!(view_every(10.0, 1.0), 1);
    }

    #[test]
    fn a_shown_sample_gives_its_frames_and_its_joined_estimate() {
        let mut feed = LiveFeed::new(1000.0, 100);
        for i in 0..=250 {
            sample(&mut feed, i, i == 250);
        }
        let early: Vec<u64> = feed.drain().map(|m| m.log_time_ns).collect();
        assert!(
            early.iter().all(|&t| t + 100_000_000 <= 250_000_000),
            "what is within the order horizon of the newest sample is held: {early:?}"
        );
        feed.finish();
        let out: Vec<ViewMessage> = feed.drain().collect();
        let estimates: Vec<u64> = out
            .iter()
            .filter(|m| m.channel.topic == ESTIMATE_VIEW.topic)
            .map(|m| m.value["sample_index"].as_u64().unwrap())
            .collect();
        assert_eq!(
            estimates,
            [200, 250],
            "every 100th and the last, after the held"
        );
        let frames = out
            .iter()
            .filter(|m| m.channel.topic == FRAMES_VIEW.topic)
            .count();
        assert_eq!(frames, 4, "truth and attitude of each shown sample");
        assert_eq!(feed.drain().count(), 0, "drained");
        feed.note(250, 2, "stopped");
        let note: Vec<ViewMessage> = feed.drain().collect();
        assert_eq!(note[0].value["name"], "live_view");
        assert_eq!(note[0].log_time_ns, 250_000_000);
    }
}
