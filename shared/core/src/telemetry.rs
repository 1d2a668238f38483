//! The scenario's `[telemetry]` table: what the ground link (`dimu-telemetry`, over Zenoh)
//! sends, how often, under which key expressions, and over which endpoints. Off by default:
//! a run without the table is what it always was.

use crate::scenario::ScenarioError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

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
    /// Zenoh endpoints the telemetry connects to (`tcp/HOST:PORT`, or `tls/HOST:PORT` with
    /// [`TelemetryConfig::tls`]; retried until reached).
    pub connect: Vec<String>,
    /// Zenoh endpoints the telemetry listens on, for a ground station to connect to.
    pub listen: Vec<String>,
    /// Accepts `tcp/` endpoints beyond this machine (not loopback): plain TCP has neither
    /// encryption nor authentication, so anyone on that network may read the flight's
    /// estimates (or pose as its ground). Off, such an endpoint is refused.
    pub allow_plaintext: bool,
    /// `[telemetry.tls]`: the link over TLS with mutual certificates. Every endpoint is then
    /// `tls/HOST:PORT`, and each end proves itself with a certificate of the same CA.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tls: Option<TlsConfig>,
}

/// `[telemetry.tls]` (and `dimu ground --tls-ca/--tls-cert/--tls-key`): one end's identity on
/// a TLS link with mutual authentication. Both ends trust one CA; each presents its own
/// certificate, signed by it, whether it listens or connects; a connecting end checks that
/// the listener's certificate names the host it dialled (its subjectAltName). PEM files,
/// absolute paths (the run reads them from its own folder's copy of the scenario).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The CA certificate both ends' certificates are signed by.
    pub ca_certificate: PathBuf,
    /// This end's certificate.
    pub certificate: PathBuf,
    /// This end's private key (keep it 0600).
    pub private_key: PathBuf,
}

impl TlsConfig {
    /// Each file with the name of its setting, for errors.
    pub fn files(&self) -> [(&'static str, &PathBuf); 3] {
        [
            ("ca_certificate", &self.ca_certificate),
            ("certificate", &self.certificate),
            ("private_key", &self.private_key),
        ]
    }

    /// Why the files cannot be read as given, if they cannot: each must be an absolute path.
    pub fn problem(&self) -> Option<String> {
        self.files()
            .into_iter()
            .find(|(_, path)| !path.is_absolute())
            .map(|(name, path)| {
                format!(
                    "{name} `{}` is not an absolute path (the run reads it from its own folder)",
                    path.display()
                )
            })
    }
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
            tls: None,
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
        if let Some(problem) = self.tls.as_ref().and_then(TlsConfig::problem) {
            return invalid("telemetry.tls", problem);
        }
        let tls = self.tls.is_some();
        for endpoint in &self.connect {
            if let Some(problem) =
                endpoint_problem(endpoint).or_else(|| transport_problem(endpoint, tls))
            {
                return invalid("telemetry.connect", format!("`{endpoint}` {problem}"));
            }
        }
        for endpoint in &self.listen {
            if let Some(problem) = endpoint_problem(endpoint)
                .or_else(|| transport_problem(endpoint, tls))
                .or_else(|| listen_problem(endpoint))
            {
                return invalid("telemetry.listen", format!("`{endpoint}` {problem}"));
            }
        }
        if !self.allow_plaintext && !tls {
            let beyond = |list: &[String]| list.iter().find(|e| !loopback(e)).cloned();
            for (field, list) in [
                ("telemetry.listen", &self.listen),
                ("telemetry.connect", &self.connect),
            ] {
                if let Some(endpoint) = beyond(list) {
                    return invalid(
                        field,
                        format!(
                            "`{endpoint}` reaches beyond this machine, and plain TCP is neither \
                             encrypted nor authenticated: anyone on that network could read the \
                             flight or pose as its ground. Give [telemetry.tls] (tls/ endpoints, \
                             mutual certificates), or set telemetry.allow_plaintext = true to \
                             accept that on a network you trust"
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

/// The transports the link is built with: plain TCP, and TLS over TCP.
const TRANSPORTS: [&str; 2] = ["tcp/", "tls/"];

/// `endpoint` without its transport (`tcp/` or `tls/`), if it has one of them.
fn address_of(endpoint: &str) -> Option<&str> {
    TRANSPORTS.iter().find_map(|t| endpoint.strip_prefix(t))
}

/// Why `endpoint` is not an endpoint `tcp/HOST:PORT` or `tls/HOST:PORT`, if it is not (the
/// link is built with Zenoh's TCP and TLS transports only). A host written as dotted
/// numbers must be an IPv4 address (`999.1.1.1` is none).
pub fn endpoint_problem(endpoint: &str) -> Option<&'static str> {
    let Some(address) = address_of(endpoint) else {
        return Some("is not `tcp/HOST:PORT` or `tls/HOST:PORT` (the transports built in)");
    };
    match address.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {
            let dotted = host.bytes().all(|b| b.is_ascii_digit() || b == b'.');
            (dotted && host.parse::<std::net::Ipv4Addr>().is_err())
                .then_some("has a host of dotted numbers that is no IPv4 address")
        }
        _ => Some("has no HOST:PORT after its transport"),
    }
}

/// Why `endpoint`'s transport does not match the link's, if it does not: with TLS set up
/// every endpoint is `tls/` (a `tcp/` one would be a plaintext door beside it), without it
/// none is (it has no certificate to offer).
pub fn transport_problem(endpoint: &str, tls: bool) -> Option<&'static str> {
    match (endpoint.starts_with("tls/"), tls) {
        (false, true) => Some("is not `tls/`: with TLS set up, every endpoint of the link is"),
        (true, false) => Some(
            "is `tls/` without certificates ([telemetry.tls] or --tls-ca/--tls-cert/--tls-key)",
        ),
        _ => None,
    }
}

/// The socket address a listen endpoint `tcp/IP:PORT` (or `tls/`) binds (`[IPv6]:PORT`
/// too), if its host is an address: a listen endpoint binds one of this machine's addresses.
pub fn listen_address(endpoint: &str) -> Option<std::net::SocketAddr> {
    address_of(endpoint)?.parse().ok()
}

/// Whether `endpoint` stays on this machine: a loopback address, or `localhost`.
fn loopback(endpoint: &str) -> bool {
    let Some(address) = address_of(endpoint) else {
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
        .then_some("does not name an IP address to listen on (`tcp/127.0.0.1:7447`, `tls/0.0.0.0:7447`, `tcp/[::1]:7447`)")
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

    fn tls(ca: &str) -> Option<TlsConfig> {
        Some(TlsConfig {
            ca_certificate: ca.into(),
            certificate: "/etc/dimu/vehicle.pem".into(),
            private_key: "/etc/dimu/vehicle.key".into(),
        })
    }

    #[test]
    fn tls_endpoints_go_anywhere_and_only_with_certificates() {
        let mut c = TelemetryConfig {
            enabled: true,
            listen: vec!["tls/0.0.0.0:7447".into()],
            connect: vec!["tls/ground.local:7447".into()],
            tls: tls("/etc/dimu/ca.pem"),
            ..TelemetryConfig::default()
        };
        c.validate().unwrap();
        assert_eq!(
            listen_address("tls/0.0.0.0:7447"),
            Some("0.0.0.0:7447".parse().unwrap())
        );
        // A plaintext door beside the TLS one is refused, whatever allow_plaintext says.
        c.connect = vec!["tcp/127.0.0.1:7447".into()];
        c.allow_plaintext = true;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("telemetry.connect") && e.contains("not `tls/`"),
            "{e}"
        );
        c.connect.clear();
        c.tls = tls("ca.pem");
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("telemetry.tls")
                && e.contains("ca_certificate `ca.pem` is not an absolute path"),
            "{e}"
        );
        c.tls = None;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("telemetry.listen") && e.contains("without certificates"),
            "{e}"
        );
    }
}
