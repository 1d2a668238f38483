//! The ground link over Zenoh. Two binaries, the only ones linking Zenoh (the flight
//! binaries and `dimu` do not):
//!
//! * `dimu-telemetry --run-dir DIR`: started by `dimu run` when the scenario's
//!   `[telemetry] enabled = true`, beside the pipeline as the live view is: one more
//!   subscriber of every topic (the recorder's long queues), read [`POLLS_PER_S`] times a
//!   second without ever waiting on the topics' events, at the normal priority on a core the
//!   scenario leaves free or else the recorder's
//!   ([`dimu_recording::sidecar::leave_the_real_time_path`]; Zenoh's threads are started after
//!   the pinning and inherit it). It publishes [`feed`]'s messages under
//!   `<key_prefix>/<topic>` with congestion control *drop*: a slow or absent ground loses
//!   messages, the pipeline never waits (its publishers overwrite the oldest in this
//!   process's queues, which it counts).
//! * `dimu-ground` (`dimu ground` runs it): subscribes to `<prefix>/**` and shows the latest
//!   of each topic as a table redrawn in the terminal, and every message as CSV rows
//!   ([`ground`]).
//!
//! * [`args`]: the telemetry's command line; [`feed`]: records into messages; [`link`]: the
//!   Zenoh session of either end.

pub mod args;
pub mod feed;
pub mod ground;
pub mod link;

use args::TelemetryArgs;
use dimu_core::scenario::TelemetryTopic;
use dimu_recording::RecordView;
use dimu_recording::sidecar::{
    SidecarFeed, attach, read_run, serve_sidecar, sidecar_main, write_atomically,
};
use feed::TelemetryFeed;
use std::process::ExitCode;
use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;

/// How often the telemetry reads its queues: at 5x a queue of 1024 holds 200 ms of a 1 kHz
/// topic, 10 reads of it.
pub const POLLS_PER_S: f64 = 50.0;

/// Written into the run folder once the session is open: the key expressions and endpoints.
pub const TELEMETRY_FILE: &str = "telemetry.json";

/// `main` of `dimu-telemetry`.
pub fn main() -> ExitCode {
    sidecar_main("telemetry", TelemetryArgs::parse, run)
}

/// Publishes the run in `args.run_dir` until SIGINT or SIGTERM, or until its launcher is
/// gone.
pub fn run(args: &TelemetryArgs) -> Result<(), String> {
    let (ipc, scenario) = read_run(&args.run_dir)?;
    let config = &scenario.telemetry;
    // Subscribed first: what the pipeline publishes while the session opens is queued.
    let (node, sources) = attach("telemetry", &ipc, &scenario)?;
    let session = link::open(link::Endpoints {
        connect: &config.connect,
        listen: &config.listen,
        tls: config.tls.as_ref(),
    })?;
    let mut publishers = Vec::new();
    for &topic in &config.topics {
        let key = config.key(topic);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| format!("declaring the publisher of {key}: {e}"))?;
        publishers.push((topic, publisher));
    }
    let keys: Vec<String> = config.topics.iter().map(|&t| config.key(t)).collect();
    let info = serde_json::json!({
        "keys": keys, "rate_hz": config.rate_hz, "connect": config.connect,
        "listen": config.listen, "zid": session.zid().to_string(), "pid": std::process::id(),
    });
    write_atomically(&args.run_dir.join(TELEMETRY_FILE), &info.to_string())?;
    dimu_runtime::log_line!(
        "telemetry: publishing {} at {} Hz (connect {:?}, listen {:?})",
        keys.join(", "),
        config.rate_hz,
        config.connect,
        config.listen
    );

    let mut telemetry = Telemetry {
        feed: TelemetryFeed::new(
            config,
            scenario.run.sample_rate_hz,
            scenario.pipeline.time_scale,
        ),
        publishers: &publishers,
        counts: Counts::default(),
    };
    let end = serve_sidecar(&node, &ipc, &sources, POLLS_PER_S, &mut telemetry)?;
    dimu_runtime::log_line!(
        "telemetry: stopped ({}): {} messages read, {} lost in its queues, {} published, {} refused by Zenoh",
        end.why,
        end.read,
        end.lost,
        telemetry.counts.sent,
        telemetry.counts.failed
    );
    drop(publishers);
    session
        .close()
        .wait()
        .map_err(|e| format!("closing the Zenoh session: {e}"))
}

#[derive(Debug, Default)]
struct Counts {
    sent: u64,
    failed: u64,
}

/// The telemetry's side of the sidecar loop: records into messages, each put on its key.
struct Telemetry<'a, 'p> {
    feed: TelemetryFeed,
    publishers: &'a [(TelemetryTopic, Publisher<'p>)],
    counts: Counts,
}

impl Telemetry<'_, '_> {
    fn send_due(&mut self) {
        for m in self.feed.drain() {
            let Some((_, publisher)) = self.publishers.iter().find(|(t, _)| *t == m.topic) else {
                continue;
            };
            match publisher.put(m.value.to_string()).wait() {
                Ok(()) => self.counts.sent += 1,
                Err(_) => self.counts.failed += 1,
            }
        }
    }
}

impl SidecarFeed for Telemetry<'_, '_> {
    fn take(&mut self, record: RecordView<'_>) {
        self.feed.take(record);
    }

    fn flush(&mut self, lost: u64) {
        self.feed.set_lost_in_queues(lost);
        self.send_due();
    }

    fn finish(&mut self, last_index: u64, why: &str) {
        self.feed
            .finish(last_index, &format!("telemetry stopped: {why}"));
        self.send_due();
    }
}
