//! systemd's service notification protocol (`sd_notify(3)`), by hand: one datagram of
//! `KEY=VALUE` lines to the unix socket named in `$NOTIFY_SOCKET` (a path, or the abstract
//! namespace when it starts with `@`). Only when the variable is set, that is when systemd
//! (a `Type=notify` unit) started the process: elsewhere every call is a no-op.
//!
//! The launcher sends `READY=1` once every process of the pipeline is up, `WATCHDOG=1` every
//! half `$WATCHDOG_USEC` while the pipeline meets its deadlines ([`WatchdogPing`]), and
//! `STOPPING=1` when it shuts down.

use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

/// The environment variable systemd names its socket in.
pub const NOTIFY_SOCKET_ENV: &str = "NOTIFY_SOCKET";

/// Sends `state` (e.g. `"READY=1"`) to `$NOTIFY_SOCKET`. Returns `Ok(false)` without
/// sending when the variable is not set (not started by systemd).
pub fn notify(state: &str) -> io::Result<bool> {
    match std::env::var(NOTIFY_SOCKET_ENV) {
        Ok(socket) if !socket.is_empty() => notify_socket(&socket, state).map(|()| true),
        _ => Ok(false),
    }
}

/// Sends `state` as one datagram to `socket`: a filesystem path, or `@name` for the
/// abstract namespace (systemd's own notation).
pub fn notify_socket(socket: &str, state: &str) -> io::Result<()> {
    let address = socket_address(socket)?;
    let sender = UnixDatagram::unbound()?;
    let sent = sender.send_to_addr(state.as_bytes(), &address)?;
    if sent != state.len() {
        return Err(io::Error::other(format!(
            "sd_notify: sent {sent} of {} bytes to {socket}",
            state.len()
        )));
    }
    Ok(())
}

/// The socket address `$NOTIFY_SOCKET` names.
fn socket_address(socket: &str) -> io::Result<SocketAddr> {
    let invalid = |why: &str| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("NOTIFY_SOCKET `{socket}` {why}"),
        )
    };
    if let Some(name) = socket.strip_prefix('@') {
        if name.is_empty() {
            return Err(invalid("names an empty abstract socket"));
        }
        SocketAddr::from_abstract_name(name.as_bytes())
    } else if socket.starts_with('/') {
        SocketAddr::from_pathname(socket)
    } else {
        Err(invalid("is neither an absolute path nor @abstract"))
    }
}

/// How often the watchdog wants a ping: half of `$WATCHDOG_USEC` (systemd's advice), when
/// `$WATCHDOG_PID` is unset or this process's pid; `None` when no watchdog is armed or the
/// values are malformed.
pub fn watchdog_interval(
    watchdog_usec: Option<&str>,
    watchdog_pid: Option<&str>,
    own_pid: u32,
) -> Option<Duration> {
    if let Some(pid) = watchdog_pid
        && pid.trim().parse::<u32>().ok() != Some(own_pid)
    {
        return None;
    }
    let usec: u64 = watchdog_usec?.trim().parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec / 2))
}

/// The watchdog interval of this process from its environment (see [`watchdog_interval`]).
pub fn watchdog_interval_from_env() -> Option<Duration> {
    let usec = std::env::var("WATCHDOG_USEC").ok();
    let pid = std::env::var("WATCHDOG_PID").ok();
    watchdog_interval(usec.as_deref(), pid.as_deref(), std::process::id())
}

/// When to send `WATCHDOG=1`: once per interval, and only while the pipeline is healthy,
/// that is no deadline was missed since the last ping and every process is heard. A
/// pipeline that stops meeting its deadlines for the whole `WatchdogSec` is then restarted
/// by systemd (`Restart=on-failure`).
#[derive(Debug, Clone)]
pub struct WatchdogPing {
    interval: Duration,
    last_ping: Instant,
    misses_at_last_ping: u64,
}

impl WatchdogPing {
    /// Starts counting at `now` with `misses` deadline misses so far.
    pub fn new(interval: Duration, now: Instant, misses: u64) -> WatchdogPing {
        WatchdogPing {
            interval,
            last_ping: now,
            misses_at_last_ping: misses,
        }
    }

    /// The interval between pings.
    pub fn interval(&self) -> Duration {
        self.interval
    }

    /// Whether a ping is due at `now`, given the deadline misses so far and whether every
    /// process is heard; a due ping of an unhealthy pipeline is withheld (and the interval
    /// starts again, so one bad interval is forgiven as soon as the next is clean).
    pub fn due(&mut self, now: Instant, misses: u64, all_heard: bool) -> bool {
        if now.duration_since(self.last_ping) < self.interval {
            return false;
        }
        let healthy = all_heard && misses <= self.misses_at_last_ping;
        self.last_ping = now;
        self.misses_at_last_ping = misses;
        healthy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn receive(socket: &UnixDatagram) -> String {
        socket
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut buf = [0u8; 256];
        let n = socket.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn a_datagram_reaches_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("dimu-sd-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let listener = UnixDatagram::bind(&path).unwrap();
        notify_socket(path.to_str().unwrap(), "READY=1\nSTATUS=running").unwrap();
        assert_eq!(receive(&listener), "READY=1\nSTATUS=running");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_datagram_reaches_an_abstract_socket() {
        let name = format!("dimu-sd-notify-test-{}", std::process::id());
        let address = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let listener = UnixDatagram::bind_addr(&address).unwrap();
        notify_socket(&format!("@{name}"), "WATCHDOG=1").unwrap();
        assert_eq!(receive(&listener), "WATCHDOG=1");
    }

    #[test]
    fn malformed_sockets_are_refused_with_their_name() {
        let e = notify_socket("relative/path", "READY=1").unwrap_err();
        assert!(e.to_string().contains("relative/path"), "{e}");
        let e = notify_socket("@", "READY=1").unwrap_err();
        assert!(e.to_string().contains("empty abstract"), "{e}");
        // Nobody listens there: the send fails, it does not hang.
        assert!(notify_socket("/nonexistent/dimu/notify.sock", "READY=1").is_err());
    }

    #[test]
    fn the_watchdog_interval_is_half_of_watchdog_usec() {
        assert_eq!(
            watchdog_interval(Some("5000000"), None, 7),
            Some(Duration::from_millis(2500))
        );
        assert_eq!(
            watchdog_interval(Some("5000000"), Some("7"), 7),
            Some(Duration::from_millis(2500))
        );
        // Another process's watchdog, none, or nonsense: no pings.
        assert_eq!(watchdog_interval(Some("5000000"), Some("8"), 7), None);
        assert_eq!(watchdog_interval(None, None, 7), None);
        assert_eq!(watchdog_interval(Some("0"), None, 7), None);
        assert_eq!(watchdog_interval(Some("soon"), None, 7), None);
    }

    #[test]
    fn pings_only_while_the_deadlines_are_met() {
        let t0 = Instant::now();
        let s = Duration::from_secs(1);
        let mut ping = WatchdogPing::new(s, t0, 0);
        assert!(!ping.due(t0 + s / 2, 0, true), "not due yet");
        assert!(ping.due(t0 + s, 0, true));
        // Two misses in the next interval: withheld.
        assert!(!ping.due(t0 + 2 * s, 2, true));
        // A clean interval after it: pinged again.
        assert!(ping.due(t0 + 3 * s, 2, true));
        // A process not heard: withheld.
        assert!(!ping.due(t0 + 4 * s, 2, false));
    }
}
