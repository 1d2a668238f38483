//! The Foxglove WebSocket server (`foxglove` crate, subprotocol `foxglove.sdk.v1`, and
//! `foxglove.websocket.v1` through the gate): one JSON channel per viewable channel, with
//! its JSON schema. The server listens on an ephemeral loopback port; clients reach it
//! through [`crate::gate`] on the public address.

use crate::gate::AllowedOrigins;
use dimu_recording::mcap::ViewMessage;
use dimu_recording::mcap::view::{JSON_ENCODING, JSON_SCHEMA_ENCODING, VIEW_CHANNELS};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::sync::Arc;
use std::time::Duration;

/// Messages queued per client before the oldest are dropped: about a second of the four
/// channels at the view rate (an estimate is about 6 KB of JSON, so at most ~1.5 MB per
/// client). A slow client loses messages; it never makes the queue grow.
pub const CLIENT_BACKLOG_MESSAGES: usize = 256;

/// How long the clients have to take their close frames at the end.
pub const CLOSE_WAIT: Duration = Duration::from_secs(1);

/// Where the server itself listens: only the gate talks to it.
const UPSTREAM_HOST: &str = "127.0.0.1";

pub struct LiveServer {
    /// Owned here: the server and the channels hold it weakly (dropped, the server would
    /// advertise nothing).
    _context: Arc<Context>,
    handle: foxglove::WebSocketServerHandle,
    /// The public port: the gate's ([`crate::gate`]), in front of the server's own.
    port: u16,
    channels: Vec<Arc<RawChannel>>,
    /// Messages handed to the server (for subscribed channels), and skipped (no subscriber).
    pub sent: u64,
    pub unsubscribed: u64,
}

impl LiveServer {
    /// Binds `bind:port` (port 0: any free one) with the gate, which lets in the origins
    /// `allowed` ([`crate::gate`]), and advertises the viewable channels.
    pub fn start(bind: &str, port: u16, allowed: AllowedOrigins) -> Result<LiveServer, String> {
        let context = Context::new();
        let mut channels = Vec::new();
        for c in VIEW_CHANNELS {
            let schema = serde_json::to_vec(&(c.schema)())
                .map_err(|e| format!("the JSON schema of {}: {e}", c.topic))?;
            let channel = ChannelBuilder::new(c.topic)
                .context(&context)
                .message_encoding(JSON_ENCODING)
                .schema(Schema::new(c.schema_name, JSON_SCHEMA_ENCODING, schema))
                .build_raw()
                .map_err(|e| format!("the live view's channel {}: {e}", c.topic))?;
            channels.push(channel);
        }
        let handle = WebSocketServer::new()
            .name("dimu live view")
            .context(&context)
            .bind(UPSTREAM_HOST, 0)
            .message_backlog_size(CLIENT_BACKLOG_MESSAGES)
            .start_blocking()
            .map_err(|e| format!("starting the live view's server: {e}"))?;
        let upstream = std::net::SocketAddr::from(([127, 0, 0, 1], handle.port()));
        let port = crate::gate::open(bind, port, upstream, allowed)?;
        Ok(LiveServer {
            _context: context,
            handle,
            port,
            channels,
            sent: 0,
            unsubscribed: 0,
        })
    }

    /// The port it listens on (the gate's).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Hands `m` to the clients subscribed to its channel, stamped on the run's clock (as in
    /// `run.mcap`); with no subscriber, it is not even serialised.
    pub fn send(&mut self, m: &ViewMessage) {
        let Some(channel) = self.channels.iter().find(|c| c.topic() == m.channel.topic) else {
            return;
        };
        if !channel.has_sinks() {
            self.unsubscribed += 1;
            return;
        }
        match serde_json::to_vec(&m.value) {
            Ok(bytes) => {
                channel.log_with_meta(&bytes, PartialMetadata::with_log_time(m.log_time_ns));
                self.sent += 1;
            }
            Err(e) => dimu_runtime::log_line!(
                "live_view: warning: a message of {} not sent: {e}",
                m.channel.topic
            ),
        }
    }

    pub fn client_count(&self) -> usize {
        self.handle.client_count()
    }

    /// Closes every connection with a close frame, waiting at most [`CLOSE_WAIT`] for the
    /// clients (what is left then is cut).
    pub fn stop(self) {
        let shutdown = self.handle.stop();
        let (done, closed) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            shutdown.wait_blocking();
            let _ = done.send(());
        });
        let _ = closed.recv_timeout(CLOSE_WAIT);
    }
}
