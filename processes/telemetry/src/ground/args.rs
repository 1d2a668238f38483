//! `dimu-ground`'s command line: a plain function of its inputs.

use dimu_core::telemetry::endpoint_problem;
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
}

impl GroundArgs {
    pub const USAGE: &'static str = "usage: dimu ground [--connect tcp/HOST:PORT]... [--listen tcp/HOST:PORT]... \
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
        };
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
        if a.connect.is_empty() && a.listen.is_empty() {
            a.connect.push(DEFAULT_CONNECT.into());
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
}
