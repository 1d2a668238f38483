//! The scenario's `[telemetry]` table: what the ground link (`dimu-telemetry`, over Zenoh)
//! sends, how often, under which key expressions, and over which endpoints. Off by default:
//! a run without the table is what it always was.

use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

/// One kind of message the ground link can send, each under `<key_prefix>/<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TelemetryTopic {
    /// The filter's estimate of every state with its sigma, decimated to `rate_hz`.
    Estimate,
    /// The integrated attitude (compensated and raw), decimated to `rate_hz`.
    Attitude,
    /// The filter's counters and the flags of the latest samples, once a second.
    Health,
    /// Per second of the run: p50, p99 and max from each sample's instant to each topic's
    /// publish.
    Latency,
    /// Where samples began and stopped being flagged suspect, refused or degraded.
    Faults,
}

impl TelemetryTopic {
    pub const ALL: [TelemetryTopic; 5] = [
        TelemetryTopic::Estimate,
        TelemetryTopic::Attitude,
        TelemetryTopic::Health,
        TelemetryTopic::Latency,
        TelemetryTopic::Faults,
    ];

    /// The last chunk of its key expression.
    pub fn name(self) -> &'static str {
        match self {
            TelemetryTopic::Estimate => "estimate",
            TelemetryTopic::Attitude => "attitude",
            TelemetryTopic::Health => "health",
            TelemetryTopic::Latency => "latency",
            TelemetryTopic::Faults => "faults",
        }
    }

    /// The topic whose key expression ends in `name`'s last chunk, if any.
    pub fn of_key(key: &str) -> Option<TelemetryTopic> {
        let last = key.rsplit('/').next()?;
        TelemetryTopic::ALL.into_iter().find(|t| t.name() == last)
    }
}

/// `[telemetry]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// `dimu run` starts `dimu-telemetry` beside the pipeline.
    pub enabled: bool,
    /// Estimates and attitudes sent per wall-clock second, whatever the run's speed.
    pub rate_hz: f64,
    /// What is sent.
    pub topics: Vec<TelemetryTopic>,
    /// Every key expression starts with it: `<key_prefix>/estimate`, ...
    pub key_prefix: String,
    /// Zenoh endpoints the telemetry connects to (`tcp/HOST:PORT`; retried until reached).
    pub connect: Vec<String>,
    /// Zenoh endpoints the telemetry listens on, for a ground station to connect to.
    pub listen: Vec<String>,
    /// Accepts endpoints beyond this machine (not loopback): the link has neither
    /// encryption nor authentication, so anyone on that network may read the flight's
    /// estimates (or pose as its ground). Off, such an endpoint is refused.
    pub allow_plaintext: bool,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            enabled: false,
            rate_hz: 10.0,
            topics: TelemetryTopic::ALL.to_vec(),
            key_prefix: "dimu/vehicle".into(),
            connect: Vec::new(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            allow_plaintext: false,
        }
    }
}

impl TelemetryConfig {
    /// The key expression of `topic`.
    pub fn key(&self, topic: TelemetryTopic) -> String {
        format!("{}/{}", self.key_prefix, topic.name())
    }

    pub fn sends(&self, topic: TelemetryTopic) -> bool {
        self.topics.contains(&topic)
    }

    /// Checks the values' ranges and forms; the error names the field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let invalid =
            |field: &'static str, reason: String| Err(ScenarioError::Invalid { field, reason });
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return invalid(
                "telemetry.rate_hz",
                format!("{} is not in (0, 1000]", self.rate_hz),
            );
        }
        if let Some(problem) = key_prefix_problem(&self.key_prefix) {
            return invalid(
                "telemetry.key_prefix",
                format!("`{}` {problem}", self.key_prefix),
            );
        }
        for endpoint in &self.connect {
            if let Some(problem) = endpoint_problem(endpoint) {
                return invalid("telemetry.connect", format!("`{endpoint}` {problem}"));
            }
        }
        for endpoint in &self.listen {
            if let Some(problem) = endpoint_problem(endpoint).or_else(|| listen_problem(endpoint)) {
                return invalid("telemetry.listen", format!("`{endpoint}` {problem}"));
            }
        }
        if !self.allow_plaintext {
            let beyond = |list: &[String]| list.iter().find(|e| !loopback(e)).cloned();
            for (field, list) in [
                ("telemetry.listen", &self.listen),
                ("telemetry.connect", &self.connect),
            ] {
                if let Some(endpoint) = beyond(list) {
                    return invalid(
                        field,
                        format!(
                            "`{endpoint}` reaches beyond this machine, and the ground link is \
                             neither encrypted nor authenticated (no TLS is built in): anyone on \
                             that network could read the flight or pose as its ground. Set \
                             telemetry.allow_plaintext = true to accept that on a network you trust"
                        ),
                    );
                }
            }
        }
        if self.enabled && self.connect.is_empty() && self.listen.is_empty() {
            return invalid(
                "telemetry.listen",
                "neither connect nor listen names an endpoint: the telemetry could reach no one"
                    .into(),
            );
        }
        Ok(())
    }
}

/// Why `prefix` cannot start a key expression the ground can subscribe under, if it cannot:
/// chunks of plain characters separated by single slashes, no wildcard.
fn key_prefix_problem(prefix: &str) -> Option<&'static str> {
    if prefix.is_empty() {
        Some("is empty")
    } else if prefix.starts_with('/') || prefix.ends_with('/') || prefix.contains("//") {
        Some("has an empty chunk (a leading, trailing or double slash)")
    } else if prefix.contains(['*', '$', '?', '#', ' ']) {
        Some("holds a wildcard, `?`, `#` or a space: a prefix names one vehicle")
    } else {
        None
    }
}

/// Why `endpoint` is not a TCP endpoint `tcp/HOST:PORT`, if it is not (the link is built
/// with Zenoh's TCP transport only). A host written as dotted numbers must be an IPv4
/// address (`999.1.1.1` is none).
pub fn endpoint_problem(endpoint: &str) -> Option<&'static str> {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        return Some("is not `tcp/HOST:PORT` (the only transport built in)");
    };
    match address.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {
            let dotted = host.bytes().all(|b| b.is_ascii_digit() || b == b'.');
            (dotted && host.parse::<std::net::Ipv4Addr>().is_err())
                .then_some("has a host of dotted numbers that is no IPv4 address")
        }
        _ => Some("has no HOST:PORT after `tcp/`"),
    }
}

/// The socket address a listen endpoint `tcp/IP:PORT` binds (`[IPv6]:PORT` too), if its host
/// is an address: a listen endpoint binds one of this machine's addresses.
pub fn listen_address(endpoint: &str) -> Option<std::net::SocketAddr> {
    endpoint.strip_prefix("tcp/")?.parse().ok()
}

/// Whether `endpoint` stays on this machine: a loopback address, or `localhost`.
fn loopback(endpoint: &str) -> bool {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        return false;
    };
    if let Ok(socket) = address.parse::<std::net::SocketAddr>() {
        return socket.ip().is_loopback();
    }
    address
        .rsplit_once(':')
        .is_some_and(|(host, _)| host.eq_ignore_ascii_case("localhost"))
}

fn listen_problem(endpoint: &str) -> Option<&'static str> {
    listen_address(endpoint)
        .is_none()
        .then_some("does not name an IP address to listen on (`tcp/127.0.0.1:7447`, `tcp/0.0.0.0:7447`, `tcp/[::1]:7447`)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_by_default_and_every_topic_when_on() {
        let c = TelemetryConfig::default();
        assert!(!c.enabled);
        assert_eq!(c.topics, TelemetryTopic::ALL);
        assert_eq!(c.key(TelemetryTopic::Health), "dimu/vehicle/health");
        c.validate().unwrap();
    }

    #[test]
    fn a_key_names_its_topic() {
        for t in TelemetryTopic::ALL {
            assert_eq!(
                TelemetryTopic::of_key(&format!("dimu/v1/{}", t.name())),
                Some(t)
            );
        }
        assert_eq!(TelemetryTopic::of_key("dimu/v1/other"), None);
    }

    #[test]
    fn bad_values_are_named() {
        let validated = |f: &dyn Fn(&mut TelemetryConfig)| {
            let mut c = TelemetryConfig {
                enabled: true,
                ..TelemetryConfig::default()
            };
            f(&mut c);
            c.validate()
        };
        let with = |f: &dyn Fn(&mut TelemetryConfig)| validated(f).unwrap_err().to_string();
        let with_ok = |f: &dyn Fn(&mut TelemetryConfig)| validated(f).is_ok();
        let e = with(&|c| c.rate_hz = 0.0);
        assert!(
            e.contains("telemetry.rate_hz") && e.contains("(0, 1000]"),
            "{e}"
        );
        let e = with(&|c| c.key_prefix = "dimu/*".into());
        assert!(
            e.contains("telemetry.key_prefix") && e.contains("wildcard"),
            "{e}"
        );
        let e = with(&|c| c.listen = vec!["tcp/999.1.1.1:7447".into()]);
        assert!(
            e.contains("telemetry.listen") && e.contains("no IPv4 address"),
            "{e}"
        );
        let e = with(&|c| c.connect = vec!["tcp/999.1.1.1:7447".into()]);
        assert!(e.contains("telemetry.connect"), "{e}");
        let e = with(&|c| c.listen = vec!["tcp/ground.local:7447".into()]);
        assert!(e.contains("an IP address to listen on"), "{e}");
        assert!(with_ok(&|c| c.listen = vec!["tcp/[::1]:7447".into()]));
        assert!(with_ok(&|c| c.connect = vec!["tcp/localhost:7447".into()]));
        // Beyond this machine only when plaintext is accepted in so many words.
        let e = with(&|c| c.listen = vec!["tcp/0.0.0.0:7447".into()]);
        assert!(
            e.contains("telemetry.listen") && e.contains("allow_plaintext = true"),
            "{e}"
        );
        let e = with(&|c| c.connect = vec!["tcp/ground.local:7447".into()]);
        assert!(
            e.contains("telemetry.connect") && e.contains("beyond"),
            "{e}"
        );
        assert!(with_ok(&|c| {
            c.listen = vec!["tcp/0.0.0.0:7447".into()];
            c.connect = vec!["tcp/ground.local:7447".into()];
            c.allow_plaintext = true;
        }));
        let e = with(&|c| c.key_prefix = "dimu/".into());
        assert!(e.contains("empty chunk"), "{e}");
        let e = with(&|c| c.connect = vec!["udp/1.2.3.4:7447".into()]);
        assert!(
            e.contains("telemetry.connect") && e.contains("udp/1.2.3.4"),
            "{e}"
        );
        let e = with(&|c| c.listen = vec!["tcp/127.0.0.1".into()]);
        assert!(
            e.contains("telemetry.listen") && e.contains("HOST:PORT"),
            "{e}"
        );
        let e = with(&|c| c.listen.clear());
        assert!(e.contains("reach no one"), "{e}");
        assert_eq!(endpoint_problem("tcp/[::1]:7447"), None);
    }
}
