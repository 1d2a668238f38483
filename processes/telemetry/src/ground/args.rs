//! `dimu-ground`'s command line: a plain function of its inputs.

use dimu_core::telemetry::{TlsConfig, endpoint_problem, transport_problem};
use std::path::PathBuf;
use std::time::Duration;

/// Where the ground connects when it is given no endpoint: a telemetry on this machine with
/// the default `listen`.
pub const DEFAULT_CONNECT: &str = "tcp/127.0.0.1:7447";
/// Every vehicle's every topic.
pub const DEFAULT_KEY: &str = "dimu/**";

#[derive(Debug, Clone, PartialEq)]
pub struct GroundArgs {
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// The key expression subscribed to.
    pub key: String,
    /// Every message received, as rows.
    pub csv: Option<PathBuf>,
    /// Stop after this many estimates.
    pub count: Option<u64>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop after the estimate of a run's last sample.
    pub until_end: bool,
    /// Redraw the table (default: when standard output is a terminal).
    pub table: Option<bool>,
    /// The ground's identity on `tls/` endpoints (`--tls-ca`, `--tls-cert`, `--tls-key`).
    pub tls: Option<TlsConfig>,
}

impl GroundArgs {
    pub const USAGE: &'static str = "usage: dimu ground [--connect tcp/HOST:PORT]... [--listen tcp/HOST:PORT]... \
         [--tls-ca CA.pem --tls-cert GROUND.pem --tls-key GROUND.key (then tls/HOST:PORT endpoints)] \
         [--key KEYEXPR (default dimu/**)] [--csv FILE] [--count N (estimates)] [--duration SECONDS] \
         [--until-end] [--table | --no-table]; with no endpoint it connects to tcp/127.0.0.1:7447";

    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<GroundArgs, String> {
        let mut a = GroundArgs {
            connect: Vec::new(),
            listen: Vec::new(),
            key: DEFAULT_KEY.into(),
            csv: None,
            count: None,
            duration: None,
            until_end: false,
            table: None,
            tls: None,
        };
        let (mut ca, mut cert, mut key) = (None, None, None);
        let mut args = args.into_iter();
        while let Some(arg) = args.next() {
            let mut value = |name: &str| {
                args.next()
                    .ok_or_else(|| format!("{name} needs a value; {}", Self::USAGE))
            };
            match arg.as_str() {
                "--connect" | "--listen" => {
                    let endpoint = value(&arg)?;
                    if let Some(problem) = endpoint_problem(&endpoint) {
                        return Err(format!("{arg} `{endpoint}` {problem}"));
                    }
                    if arg == "--connect" {
                        a.connect.push(endpoint);
                    } else {
                        a.listen.push(endpoint);
                    }
                }
                "--key" => a.key = value("--key")?,
                "--tls-ca" => ca = Some(PathBuf::from(value(&arg)?)),
                "--tls-cert" => cert = Some(PathBuf::from(value(&arg)?)),
                "--tls-key" => key = Some(PathBuf::from(value(&arg)?)),
                "--csv" => a.csv = Some(PathBuf::from(value("--csv")?)),
                "--count" => {
                    let text = value("--count")?;
                    let n = text
                        .parse::<u64>()
                        .ok()
                        .filter(|&n| n > 0)
                        .ok_or_else(|| format!("--count {text}: not a whole number above 0"))?;
                    a.count = Some(n);
                }
                "--duration" => {
                    let text = value("--duration")?;
                    let s = text
                        .parse::<f64>()
                        .ok()
                        .filter(|s| s.is_finite() && *s > 0.0)
                        .ok_or_else(|| {
                            format!("--duration {text}: not a number of seconds above 0")
                        })?;
                    a.duration = Some(Duration::from_secs_f64(s));
                }
                "--until-end" => a.until_end = true,
                "--table" => a.table = Some(true),
                "--no-table" => a.table = Some(false),
                other => return Err(format!("unknown argument `{other}`; {}", Self::USAGE)),
            }
        }
        if a.key.is_empty() {
            return Err(format!("--key is empty; {}", Self::USAGE));
        }
        a.tls = match (ca, cert, key) {
            (None, None, None) => None,
            (Some(ca_certificate), Some(certificate), Some(private_key)) => {
                // Relative paths are the ground's own: made absolute here, once.
                let absolute = |p: PathBuf| std::path::absolute(&p).unwrap_or(p);
                Some(TlsConfig {
                    ca_certificate: absolute(ca_certificate),
                    certificate: absolute(certificate),
                    private_key: absolute(private_key),
                })
            }
            _ => {
                return Err(format!(
                    "--tls-ca, --tls-cert and --tls-key go together; {}",
                    Self::USAGE
                ));
            }
        };
        if a.connect.is_empty() && a.listen.is_empty() {
            let default = DEFAULT_CONNECT.replacen("tcp/", "tls/", usize::from(a.tls.is_some()));
            a.connect.push(default);
        }
        for (option, list) in [("--connect", &a.connect), ("--listen", &a.listen)] {
            for endpoint in list {
                if let Some(problem) = transport_problem(endpoint, a.tls.is_some()) {
                    return Err(format!("{option} `{endpoint}` {problem}"));
                }
            }
        }
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<GroundArgs, String> {
        GroundArgs::parse(args.iter().map(|s| s.to_string()))
    }

    #[test]
    fn defaults_and_options() {
        let a = parse(&[]).unwrap();
        assert_eq!(a.connect, [DEFAULT_CONNECT]);
        assert_eq!(
            (a.key.as_str(), a.count, a.until_end),
            ("dimu/**", None, false)
        );
        let a = parse(&[
            "--listen",
            "tcp/127.0.0.1:9000",
            "--key",
            "dimu/v1/**",
            "--csv",
            "g.csv",
            "--count",
            "5",
            "--duration",
            "2.5",
            "--until-end",
            "--no-table",
        ])
        .unwrap();
        assert!(a.connect.is_empty(), "an endpoint given: no default");
        assert_eq!(a.listen, ["tcp/127.0.0.1:9000"]);
        assert_eq!(a.count, Some(5));
        assert_eq!(a.duration, Some(Duration::from_millis(2500)));
        assert_eq!((a.until_end, a.table), (true, Some(false)));
        assert_eq!(a.csv, Some(PathBuf::from("g.csv")));
    }

    #[test]
    fn mistakes_are_named() {
        assert!(
            parse(&["--connect", "udp/1.2.3.4:1"])
                .unwrap_err()
                .contains("udp/1.2.3.4:1")
        );
        assert!(parse(&["--count", "0"]).unwrap_err().contains("--count 0"));
        assert!(
            parse(&["--duration", "-1"])
                .unwrap_err()
                .contains("--duration -1")
        );
        assert!(
            parse(&["--csv"])
                .unwrap_err()
                .contains("--csv needs a value")
        );
        assert!(parse(&["--fast"]).unwrap_err().contains("`--fast`"));
    }

    #[test]
    fn tls_takes_its_three_files_and_tls_endpoints() {
        let tls = [
            "--tls-ca",
            "/c/ca.pem",
            "--tls-cert",
            "g.pem",
            "--tls-key",
            "/c/g.key",
        ];
        let a = parse(&tls).unwrap();
        assert_eq!(a.connect, ["tls/127.0.0.1:7447"], "the default, over TLS");
        let files = a.tls.expect("tls");
        assert_eq!(files.ca_certificate, PathBuf::from("/c/ca.pem"));
        assert!(files.certificate.is_absolute() && files.certificate.ends_with("g.pem"));
        let e = parse(&[&tls[..], &["--connect", "tcp/10.0.0.2:7447"]].concat()).unwrap_err();
        assert!(
            e.contains("--connect `tcp/10.0.0.2:7447` is not `tls/`"),
            "{e}"
        );
        let e = parse(&tls[..4]).unwrap_err();
        assert!(e.contains("go together"), "{e}");
        let e = parse(&["--connect", "tls/10.0.0.2:7447"]).unwrap_err();
        assert!(e.contains("without certificates"), "{e}");
    }
}
