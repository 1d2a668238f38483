//! `dimu-live-view`: the viewable channels of a running `dimu run` (`/estimate`, `/tf`,
//! `/log`, `/latency`: the JSON channels of `run.mcap`) served live to Foxglove over its
//! WebSocket protocol.
//!
//! It attaches to the run as one more subscriber of every topic (the prefix from
//! `<run dir>/ipc.json`, the recorder's long queues, [`dimu_runtime::pipeline::lagging_qos`]), off the real-time
//! path: at the normal priority, pinned to a core the scenario leaves free or else to the
//! recorder's ([`dimu_recording::sidecar::choose_core`]). It never waits on the topics' wake-up
//! events: it reads its queues [`VIEW_RATE_HZ`] times a second, so a publisher never wakes it (its notify stays
//! a flag in shared memory) and a slow or stopped live view only loses the oldest messages of
//! its own queues. It is its own binary, the only one linking a web server; the launcher
//! starts it when the scenario sets `pipeline.live_view_port`.
//!
//! * [`args`]: the command line;
//! * [`feed`]: records into view messages (the recorder's join and view stream);
//! * [`server`]: the Foxglove WebSocket server, a bounded queue per client that drops the
//!   oldest.

pub mod args;
pub mod feed;
pub mod server;

use args::LiveViewArgs;
use dimu_recording::mcap::view::{VIEW_RATE_HZ, level};
use dimu_recording::sidecar::{attach, read_run, sidecar_main, why_stop, write_atomically};
use feed::{LiveFeed, view_every};
use server::LiveServer;
use std::process::ExitCode;
use std::time::Duration;

/// Written into the run folder once the server listens: its address and port (for
/// `--port 0`, the one it was given).
pub const LIVE_VIEW_FILE: &str = "live_view.json";

/// `main` of `dimu-live-view`.
pub fn main() -> ExitCode {
    sidecar_main("live_view", LiveViewArgs::parse, run)
}

/// Serves the run in `args.run_dir` until SIGINT or SIGTERM, or until its launcher is gone.
pub fn run(args: &LiveViewArgs) -> Result<(), String> {
    let (ipc, scenario) = read_run(&args.run_dir)?;
    let (node, sources) = attach("live_view", &ipc, &scenario)?;
    let mut server = LiveServer::start(&args.bind, args.port)?;
    let port = server.port();
    let url = format!("ws://{}:{port}", args.bind);
    let info = serde_json::json!({ "url": url, "bind": args.bind, "port": port, "pid": std::process::id() });
    write_atomically(&args.run_dir.join(LIVE_VIEW_FILE), &info.to_string())?;
    dimu_runtime::log_line!(
        "live_view: serving {url} (Foxglove: Open connection, Foxglove WebSocket); channels /estimate, /tf, /log, /latency"
    );

    let sample_rate_hz = scenario.run.sample_rate_hz;
    let mut feed = LiveFeed::new(
        sample_rate_hz,
        view_every(sample_rate_hz, scenario.pipeline.time_scale),
    );
    let period = Duration::from_secs_f64(1.0 / VIEW_RATE_HZ);
    let mut last_index = 0;
    let mut received = 0u64;
    let stop = loop {
        if let Some(why) = why_stop(&node, &ipc) {
            break why;
        }
        for source in &sources {
            received += source
                .view_all(&mut |record| {
                    last_index = last_index.max(record.sample_index());
                    feed.take(record);
                })
                .map_err(|e| format!("reading {}: {e}", source.topic().name()))?;
        }
        for m in feed.drain() {
            server.send(&m);
        }
        std::thread::sleep(period);
    };
    feed.note(
        last_index,
        level::INFO,
        &format!("live view stopped: {stop}"),
    );
    feed.finish();
    for m in feed.drain() {
        server.send(&m);
    }
    let lost: u64 = sources.iter().map(|s| s.lost_samples()).sum();
    dimu_runtime::log_line!(
        "live_view: stopped ({stop}): {received} messages read, {lost} lost in its queues, {} view messages sent, {} with no subscriber, {} clients connected at the end",
        server.sent,
        server.unsubscribed,
        server.client_count()
    );
    server.stop();
    Ok(())
}
