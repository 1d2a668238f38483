//! A minimal Foxglove WebSocket client for the live view's test and for
//! `examples/live_view_client.rs`: it connects, reads the server's `serverInfo` and
//! `advertise`, subscribes, and reads `messageData` (opcode 0x01: u32 subscription id, u64
//! log time in ns, then the payload).
//!
//! By default it offers the protocol under both its names, as the Foxglove app does: the
//! published `foxglove.websocket.v1`, and `foxglove.sdk.v1`, the same protocol under the name
//! the `foxglove` crate's server (0.30) accepts; the live view's gate speaks the old name to
//! a client that offers only it ([`Client::connect_offering`]).

#![allow(dead_code)]

use serde_json::{Value, json};
use std::net::TcpStream;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// The names the client offers, the one a server picks first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// One advertised channel.
#[derive(Debug, Clone)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: String,
}

/// One `messageData`.
#[derive(Debug, Clone)]
pub struct Data {
    pub subscription_id: u32,
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

pub struct Client {
    /// The subprotocol the server chose.
    pub protocol: String,
    socket: WebSocket<TcpStream>,
    pub server_info: Value,
    pub channels: Vec<Channel>,
}

/// What a read gave.
pub enum Event {
    Data(Data),
    /// A text message other than `advertise` (status, unadvertise...).
    Text(Value),
    /// Nothing within the read timeout.
    Idle,
    /// The server closed the connection.
    Closed,
}

impl Client {
    /// Connects to `127.0.0.1:port`, retrying until `limit` (the server may not be up
    /// yet), and reads `serverInfo` and the channels advertised with it.
    pub fn connect(port: u16, limit: Duration) -> Result<Client, String> {
        Client::connect_offering(port, limit, &SUBPROTOCOLS, None)
    }

    /// As [`Client::connect`], offering `protocols` only and sending `origin` as a browser
    /// would.
    pub fn connect_offering(
        port: u16,
        limit: Duration,
        protocols: &[&str],
        origin: Option<&str>,
    ) -> Result<Client, String> {
        let started = Instant::now();
        let stream = loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => break s,
                Err(e) if started.elapsed() > limit => {
                    return Err(format!("connecting to 127.0.0.1:{port}: {e}"));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        };
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .map_err(|e| e.to_string())?;
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .map_err(|e| e.to_string())?;
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            protocols.join(", ").parse().expect("a header value"),
        );
        if let Some(origin) = origin {
            request
                .headers_mut()
                .insert("Origin", origin.parse().expect("a header value"));
        }
        let (socket, response) =
            tungstenite::client(request, stream).map_err(|e| format!("handshake: {e}"))?;
        let protocol = response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_string();
        if !protocols.contains(&protocol.as_str()) {
            return Err(format!("the server chose subprotocol {protocol:?}"));
        }
        let mut client = Client {
            protocol,
            socket,
            server_info: Value::Null,
            channels: Vec::new(),
        };
        while client.server_info.is_null() || client.channels.is_empty() {
            if started.elapsed() > limit {
                return Err(format!(
                    "no serverInfo and advertise within {limit:?} (server info: {})",
                    client.server_info
                ));
            }
            match client.next()? {
                Event::Text(v) if v["op"] == "serverInfo" => client.server_info = v,
                Event::Closed => return Err("closed before advertising".into()),
                _ => {}
            }
        }
        Ok(client)
    }

    /// The channel of `topic`, if advertised.
    pub fn channel(&self, topic: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// Subscribes to `channel_id` as subscription `id`.
    pub fn subscribe(&mut self, id: u32, channel_id: u64) -> Result<(), String> {
        let text =
            json!({ "op": "subscribe", "subscriptions": [{ "id": id, "channelId": channel_id }] });
        self.socket
            .send(Message::Text(text.to_string().into()))
            .map_err(|e| format!("subscribing: {e}"))
    }

    /// The next event; `advertise` messages are taken in here.
    pub fn next(&mut self) -> Result<Event, String> {
        match self.socket.read() {
            Ok(Message::Text(text)) => {
                let v: Value = serde_json::from_str(&text)
                    .map_err(|e| format!("a text message is not JSON ({e}): {text}"))?;
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().into_iter().flatten() {
                        let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                        self.channels.push(Channel {
                            id: c["id"].as_u64().unwrap_or(u64::MAX),
                            topic: s("topic"),
                            encoding: s("encoding"),
                            schema_name: s("schemaName"),
                            schema_encoding: s("schemaEncoding"),
                            schema: s("schema"),
                        });
                    }
                }
                Ok(Event::Text(v))
            }
            Ok(Message::Binary(bytes)) => parse_data(&bytes).map(Event::Data),
            Ok(Message::Close(_)) => Ok(Event::Closed),
            Ok(_) => Ok(Event::Idle),
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(Event::Idle)
            }
            Err(
                tungstenite::Error::ConnectionClosed
                | tungstenite::Error::AlreadyClosed
                | tungstenite::Error::Protocol(
                    tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
                ),
            ) => Ok(Event::Closed),
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::ConnectionReset | std::io::ErrorKind::UnexpectedEof
                ) =>
            {
                Ok(Event::Closed)
            }
            Err(e) => Err(format!("reading: {e}")),
        }
    }
}

fn parse_data(bytes: &[u8]) -> Result<Data, String> {
    if bytes.len() < 13 || bytes[0] != 0x01 {
        return Err(format!(
            "a binary message that is no messageData: opcode {:?}, {} bytes",
            bytes.first(),
            bytes.len()
        ));
    }
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    Ok(Data {
        subscription_id: u32_at(1),
        log_time_ns: u64_at(5),
        payload: bytes[13..].to_vec(),
    })
}
