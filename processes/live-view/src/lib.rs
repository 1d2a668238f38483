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
pub mod gate;
pub mod server;

use args::LiveViewArgs;
use dimu_recording::RecordView;
use dimu_recording::mcap::view::{VIEW_RATE_HZ, level};
use dimu_recording::sidecar::{
    SidecarFeed, attach, read_run, serve_sidecar, sidecar_main, write_atomically,
};
use feed::{LiveFeed, view_every};
use server::LiveServer;
use std::process::ExitCode;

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
    let allowed = gate::AllowedOrigins {
        extra: scenario.pipeline.live_view_origins.clone(),
    };
    let mut server = LiveServer::start(&args.bind, args.port, allowed)?;
    let port = server.port();
    let url = format!("ws://{}:{port}", args.bind);
    let info = serde_json::json!({ "url": url, "bind": args.bind, "port": port, "pid": std::process::id() });
    write_atomically(&args.run_dir.join(LIVE_VIEW_FILE), &info.to_string())?;
    dimu_runtime::log_line!(
        "live_view: serving {url} (Foxglove: Open connection, Foxglove WebSocket); channels /estimate, /tf, /log, /latency"
    );

    let sample_rate_hz = scenario.run.sample_rate_hz;
    let mut view = LiveView {
        feed: LiveFeed::new(
            sample_rate_hz,
            view_every(sample_rate_hz, scenario.pipeline.time_scale),
        ),
        server: &mut server,
    };
    let end = serve_sidecar(&node, &ipc, &sources, VIEW_RATE_HZ, &mut view)?;
    dimu_runtime::log_line!(
        "live_view: stopped ({}): {} messages read, {} lost in its queues, {} view messages sent, {} with no subscriber, {} clients connected at the end",
        end.why,
        end.read,
        end.lost,
        server.sent,
        server.unsubscribed,
        server.client_count()
    );
    server.stop();
    Ok(())
}

/// The live view's side of the sidecar loop: records into view messages, sent to every
/// client.
struct LiveView<'a> {
    feed: LiveFeed,
    server: &'a mut LiveServer,
}

impl SidecarFeed for LiveView<'_> {
    fn take(&mut self, record: RecordView<'_>) {
        self.feed.take(record);
    }

    fn flush(&mut self, _lost: u64) {
        for m in self.feed.drain() {
            self.server.send(&m);
        }
    }

    fn finish(&mut self, last_index: u64, why: &str) {
        self.feed.note(
            last_index,
            level::INFO,
            &format!("live view stopped: {why}"),
        );
        self.feed.finish();
        self.flush(0);
    }
}
