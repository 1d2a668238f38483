//! The live view's front door: a small relay on the public address in front of the
//! `foxglove` crate's server (which listens on an ephemeral loopback port), for what that
//! server does not do:
//!
//! * **Origin**: a browser sends the page's origin with every WebSocket handshake, and any
//!   page the operator opens could otherwise read the flight from `ws://127.0.0.1:8765`. A
//!   handshake whose `Origin` is neither on this machine (`localhost`, `127.0.0.1`, `[::1]`)
//!   nor in `pipeline.live_view_origins` gets 403. Clients that are not browsers send none
//!   and are let in.
//! * **The protocol's old name**: the crate (0.30) accepts only `foxglove.sdk.v1`, the same
//!   protocol as the published `foxglove.websocket.v1` under a new name, and answers 400 to
//!   a client that offers the old name alone (older Foxglove apps, Lichtblick before late
//!   2025, PlotJuggler). Such an offer is passed on as `foxglove.sdk.v1`, and the server's
//!   answer renamed back, so the client gets the name it asked for.
//!
//! Only the handshake (the HTTP head) is read and rewritten; after it, bytes are relayed
//! both ways untouched.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

/// The name the crate's server accepts, and the published one.
pub const SDK_PROTOCOL: &str = "foxglove.sdk.v1";
pub const PUBLISHED_PROTOCOL: &str = "foxglove.websocket.v1";

/// The longest handshake head accepted, bytes.
const MAX_HEAD: usize = 16 * 1024;
/// How long a client may take to send its handshake.
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);

/// Which page origins may open the live view: this machine's, and `extra`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllowedOrigins {
    pub extra: Vec<String>,
}

impl AllowedOrigins {
    /// Whether a handshake with `origin` (the header's value) may go on.
    pub fn allows(&self, origin: &str) -> bool {
        let origin = origin.trim().trim_end_matches('/');
        if self
            .extra
            .iter()
            .any(|o| o.trim_end_matches('/').eq_ignore_ascii_case(origin))
        {
            return true;
        }
        // scheme://host[:port]
        let Some((_, rest)) = origin.split_once("://") else {
            return false;
        };
        let host = match rest.strip_prefix('[') {
            Some(v6) => v6.split_once(']').map_or("", |(h, _)| h),
            None => rest.split(':').next().unwrap_or(""),
        };
        host.eq_ignore_ascii_case("localhost")
            || host
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

/// What the gate did with one handshake head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Handshake {
    /// Refused, with the HTTP response to send.
    Refused(String),
    /// Passed on (the head as it goes to the server); `renamed`: the old protocol name was
    /// offered alone and is to be given back in the answer.
    Pass { head: String, renamed: bool },
}

/// Judges and rewrites a client's handshake head (up to and with its blank line).
pub fn judge_handshake(head: &str, allowed: &AllowedOrigins) -> Handshake {
    let headers = || head.split("\r\n").skip(1).filter_map(|l| l.split_once(':'));
    if let Some((_, origin)) =
        headers().find(|(name, _)| name.trim().eq_ignore_ascii_case("origin"))
        && !allowed.allows(origin)
    {
        let body = format!(
            "origin {} may not open the live view (allowed: this machine and \
             pipeline.live_view_origins)\n",
            origin.trim()
        );
        return Handshake::Refused(format!(
            "HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n\
             Connection: close\r\n\r\n{body}",
            body.len()
        ));
    }
    let offered: Vec<&str> = headers()
        .filter(|(name, _)| name.trim().eq_ignore_ascii_case("sec-websocket-protocol"))
        .flat_map(|(_, value)| value.split(','))
        .map(str::trim)
        .collect();
    let renamed = offered.contains(&PUBLISHED_PROTOCOL)
        && !offered.iter().any(|p| p.starts_with(SDK_PROTOCOL));
    if !renamed {
        return Handshake::Pass {
            head: head.to_string(),
            renamed,
        };
    }
    let head = head
        .split("\r\n")
        .map(|line| match line.split_once(':') {
            Some((name, _)) if name.trim().eq_ignore_ascii_case("sec-websocket-protocol") => {
                format!("{}: {SDK_PROTOCOL}", name.trim())
            }
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n");
    Handshake::Pass { head, renamed }
}

/// The server's answer head with the protocol it chose given back under the old name.
pub fn rename_answer(head: &str) -> String {
    head.split("\r\n")
        .map(|line| match line.split_once(':') {
            Some((name, value))
                if name.trim().eq_ignore_ascii_case("sec-websocket-protocol")
                    && value.trim() == SDK_PROTOCOL =>
            {
                format!("{}: {PUBLISHED_PROTOCOL}", name.trim())
            }
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

/// Listens on `bind:port` (port 0: any free one) and relays every accepted connection to
/// the server at `upstream`; returns the port it listens on. Its threads end with the
/// process.
pub fn open(
    bind: &str,
    port: u16,
    upstream: SocketAddr,
    allowed: AllowedOrigins,
) -> Result<u16, String> {
    let listener = TcpListener::bind((bind, port))
        .map_err(|e| format!("serving the live view on {bind}:{port}: {e}"))?;
    let port = listener.local_addr().map_err(|e| e.to_string())?.port();
    std::thread::Builder::new()
        .name("live-view-gate".into())
        .spawn(move || {
            for client in listener.incoming().flatten() {
                let allowed = allowed.clone();
                let _ = std::thread::Builder::new()
                    .name("live-view-client".into())
                    .spawn(move || {
                        if let Err(e) = relay(client, upstream, &allowed) {
                            dimu_runtime::log_line!("live_view: a client's connection: {e}");
                        }
                    });
            }
        })
        .map_err(|e| format!("starting the live view's gate: {e}"))?;
    Ok(port)
}

/// Reads a head (through its blank line) from `stream`: the head and the bytes after it.
fn read_head(stream: &mut TcpStream) -> std::io::Result<(String, Vec<u8>)> {
    let mut buffer = Vec::new();
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(end) = buffer.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buffer.split_off(end + 4);
            return Ok((String::from_utf8_lossy(&buffer).into_owned(), rest));
        }
        if buffer.len() > MAX_HEAD {
            return Err(std::io::Error::other("handshake head too long"));
        }
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(std::io::Error::other("closed during the handshake"));
        }
        buffer.extend_from_slice(&chunk[..n]);
    }
}

fn relay(
    mut client: TcpStream,
    upstream: SocketAddr,
    allowed: &AllowedOrigins,
) -> std::io::Result<()> {
    client.set_read_timeout(Some(HEAD_TIMEOUT))?;
    let (head, early) = read_head(&mut client)?;
    let (head, renamed) = match judge_handshake(&head, allowed) {
        Handshake::Refused(answer) => {
            client.write_all(answer.as_bytes())?;
            let _ = client.shutdown(Shutdown::Both);
            return Ok(());
        }
        Handshake::Pass { head, renamed } => (head, renamed),
    };
    let mut server = TcpStream::connect(upstream)?;
    server.set_nodelay(true)?;
    client.set_nodelay(true)?;
    server.write_all(head.as_bytes())?;
    server.write_all(&early)?;
    let (answer, after) = read_head(&mut server)?;
    let answer = if renamed {
        rename_answer(&answer)
    } else {
        answer
    };
    client.write_all(answer.as_bytes())?;
    client.write_all(&after)?;
    client.set_read_timeout(None)?;
    let (mut client_in, mut server_out) = (client.try_clone()?, server.try_clone()?);
    let upward = std::thread::spawn(move || {
        let _ = std::io::copy(&mut client_in, &mut server_out);
        let _ = server_out.shutdown(Shutdown::Write);
    });
    let _ = std::io::copy(&mut server, &mut client);
    let _ = client.shutdown(Shutdown::Both);
    let _ = upward.join();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn allowed() -> AllowedOrigins {
        AllowedOrigins {
            extra: vec!["https://app.foxglove.dev".into()],
        }
    }

    #[test]
    fn this_machine_and_the_configured_origins_only() {
        let a = allowed();
        for ok in [
            "http://localhost:8080",
            "http://127.0.0.1",
            "http://[::1]:3000",
            "https://app.foxglove.dev",
            "https://app.foxglove.dev/",
        ] {
            assert!(a.allows(ok), "{ok}");
        }
        for refused in [
            "https://evil.example",
            "http://localhost.evil.example",
            "null",
            "",
        ] {
            assert!(!a.allows(refused), "{refused}");
        }
    }

    fn head(lines: &[&str]) -> String {
        format!(
            "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\n{}\r\n\r\n",
            lines.join("\r\n")
        )
    }

    #[test]
    fn a_foreign_page_is_refused_with_403() {
        let judged = judge_handshake(&head(&["Origin: https://evil.example"]), &allowed());
        let Handshake::Refused(answer) = judged else {
            panic!("let in: {judged:?}");
        };
        assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
        assert!(answer.contains("https://evil.example"), "{answer}");
    }

    /// The old name alone is passed on as the new and given back; any other offer, and a
    /// client without an origin, as they are.
    #[test]
    fn the_old_protocol_name_is_spoken_for_those_who_offer_only_it() {
        let old = head(&["Sec-WebSocket-Protocol: foxglove.websocket.v1"]);
        let Handshake::Pass {
            head: passed,
            renamed,
        } = judge_handshake(&old, &allowed())
        else {
            panic!("refused");
        };
        assert!(renamed);
        assert!(
            passed.contains("\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{passed}"
        );
        assert!(passed.ends_with("\r\n\r\n"));
        let answer =
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        assert_eq!(
            rename_answer(answer),
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n\r\n"
        );
        let both = head(&["Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1"]);
        assert_eq!(
            judge_handshake(&both, &allowed()),
            Handshake::Pass {
                head: both.clone(),
                renamed: false
            }
        );
    }
}
