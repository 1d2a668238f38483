//! [`LogTimeOrder`]: the view's messages put in log-time order within each channel.
//!
//! The recorder takes its topics' queues in turn, and a loaded machine delivers them in
//! bursts, so a channel fed by two topics (`/tf`: the truth's frame and the attitude's) went
//! back in time hundreds of times in a run (what the MCAP doctor warns of, and what makes a
//! live 3D panel jump). A message is held until the newest log time seen is `horizon` past
//! it, then released oldest first. One that comes later still is stamped with its channel's
//! last released log time (its payload keeps its own `timestamp`): log time never goes back
//! within a channel, and nothing is dropped.

use super::stream::ViewMessage;
use std::collections::BTreeMap;
use std::time::Duration;

/// The reorder buffer (see the module documentation). Bounded by the horizon: it holds
/// about `horizon x` the view's message rate.
#[derive(Debug)]
pub struct LogTimeOrder {
    horizon_ns: u64,
    /// By (log time, arrival): equal times keep their arrival order.
    held: BTreeMap<(u64, u64), ViewMessage>,
    arrivals: u64,
    /// Per channel topic, the log time of the last message released.
    released: Vec<(&'static str, u64)>,
    restamped: u64,
}

impl LogTimeOrder {
    /// Messages are held until the newest log time is `horizon` past theirs (zero: released
    /// at once, only restamped).
    pub fn new(horizon: Duration) -> LogTimeOrder {
        LogTimeOrder {
            horizon_ns: u64::try_from(horizon.as_nanos()).unwrap_or(u64::MAX),
            held: BTreeMap::new(),
            arrivals: 0,
            released: Vec::new(),
            restamped: 0,
        }
    }

    pub fn hold(&mut self, message: ViewMessage) {
        self.arrivals += 1;
        self.held
            .insert((message.log_time_ns, self.arrivals), message);
    }

    /// Releases into `out`, oldest first, what is `horizon` older than `newest_ns`.
    pub fn release(&mut self, newest_ns: u64, out: &mut Vec<ViewMessage>) {
        while let Some(entry) = self.held.first_entry() {
            if entry.key().0.saturating_add(self.horizon_ns) > newest_ns {
                break;
            }
            let message = entry.remove();
            self.send(message, out);
        }
    }

    /// Releases everything held, and from then on holds nothing (the end of the run: what
    /// is said after it, a last log line, goes out at once).
    pub fn release_all(&mut self, out: &mut Vec<ViewMessage>) {
        self.horizon_ns = 0;
        while let Some((_, message)) = self.held.pop_first() {
            self.send(message, out);
        }
    }

    /// Messages that came later than the horizon and were stamped with their channel's last
    /// log time.
    pub fn restamped(&self) -> u64 {
        self.restamped
    }

    fn send(&mut self, mut message: ViewMessage, out: &mut Vec<ViewMessage>) {
        let topic = message.channel.topic;
        match self.released.iter_mut().find(|(t, _)| *t == topic) {
            Some((_, last)) if message.log_time_ns < *last => {
                message.log_time_ns = *last;
                self.restamped += 1;
            }
            Some((_, last)) => *last = message.log_time_ns,
            None => self.released.push((topic, message.log_time_ns)),
        }
        out.push(message);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::view::{FRAMES_VIEW, LOG_VIEW, ViewChannel};
    use serde_json::json;

    fn message(channel: ViewChannel, ms: u64) -> ViewMessage {
        ViewMessage {
            channel,
            log_time_ns: ms * 1_000_000,
            value: json!({ "at_ms": ms }),
        }
    }

    fn times(out: &[ViewMessage]) -> Vec<(u64, u64)> {
        out.iter()
            .map(|m| {
                (
                    m.log_time_ns / 1_000_000,
                    m.value["at_ms"].as_u64().unwrap(),
                )
            })
            .collect()
    }

    #[test]
    fn a_burst_taken_topic_by_topic_comes_out_in_time_order() {
        let mut order = LogTimeOrder::new(Duration::from_millis(100));
        let mut out = Vec::new();
        // Truth frames of 0..60 ms, then the attitude frames of the same samples.
        for ms in [0, 20, 40, 60, 0, 20, 40, 60] {
            order.hold(message(FRAMES_VIEW, ms));
            order.release(60_000_000, &mut out);
        }
        assert!(out.is_empty(), "all within the horizon of 60 ms");
        order.release(140_000_000, &mut out);
        assert_eq!(
            times(&out),
            [(0, 0), (0, 0), (20, 20), (20, 20), (40, 40), (40, 40)]
        );
        order.release_all(&mut out);
        assert_eq!(out.len(), 8);
        assert_eq!(order.restamped(), 0);
        order.hold(message(LOG_VIEW, 60));
        order.release(60_000_000, &mut out);
        assert_eq!(out.len(), 9, "after the end, nothing is held");
    }

    #[test]
    fn one_later_than_the_horizon_is_restamped_not_dropped_and_channels_are_apart() {
        let mut order = LogTimeOrder::new(Duration::ZERO);
        let mut out = Vec::new();
        for (channel, ms) in [(FRAMES_VIEW, 50), (FRAMES_VIEW, 30), (LOG_VIEW, 10)] {
            order.hold(message(channel, ms));
            order.release(50_000_000, &mut out);
        }
        // The late frame keeps its payload and takes the channel's last time; the log
        // line, on a channel of its own, keeps its time.
        assert_eq!(times(&out), [(50, 50), (50, 30), (10, 10)]);
        assert_eq!(order.restamped(), 1);
    }
}
