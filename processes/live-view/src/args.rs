//! The command line: a plain function of its inputs. (The run it attaches to and the core it
//! runs on: [`dimu_recording::sidecar`], shared with the telemetry.)

use std::path::PathBuf;

/// Foxglove's own default port.
pub const DEFAULT_PORT: u16 = 8765;
pub const DEFAULT_BIND: &str = "127.0.0.1";

/// `--run-dir DIR [--port N] [--bind ADDR]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveViewArgs {
    /// The folder of the running pipeline (`ipc.json`, `scenario.toml`).
    pub run_dir: PathBuf,
    /// 0: any free port (written to `live_view.json`).
    pub port: u16,
    pub bind: String,
}

impl LiveViewArgs {
    pub const USAGE: &'static str = "usage: dimu-live-view --run-dir <run folder of a running `dimu run`> \
         [--port <TCP port, default 8765; 0: any free one>] [--bind <address, default 127.0.0.1>]";

    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<LiveViewArgs, String> {
        let mut run_dir = None;
        let mut port = DEFAULT_PORT;
        let mut bind = DEFAULT_BIND.to_string();
        let mut args = args.into_iter();
        while let Some(arg) = args.next() {
            let mut value = |name: &str| {
                args.next()
                    .ok_or_else(|| format!("{name} needs a value; {}", Self::USAGE))
            };
            match arg.as_str() {
                "--run-dir" => run_dir = Some(PathBuf::from(value("--run-dir")?)),
                "--port" => {
                    let text = value("--port")?;
                    port = text.parse().map_err(|_| {
                        format!(
                            "--port {text}: not a TCP port (0 to 65535); {}",
                            Self::USAGE
                        )
                    })?;
                }
                "--bind" => bind = value("--bind")?,
                other => return Err(format!("unknown argument `{other}`; {}", Self::USAGE)),
            }
        }
        Ok(LiveViewArgs {
            run_dir: run_dir.ok_or_else(|| format!("--run-dir is missing; {}", Self::USAGE))?,
            port,
            bind,
        })
    }

    /// The arguments as the launcher passes them.
    pub fn to_args(&self) -> Vec<String> {
        vec![
            "--run-dir".into(),
            self.run_dir.display().to_string(),
            "--port".into(),
            self.port.to_string(),
            "--bind".into(),
            self.bind.clone(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(args: &[&str]) -> Vec<String> {
        args.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn arguments_round_trip_and_mistakes_are_named() {
        let args = LiveViewArgs {
            run_dir: "/tmp/run-1".into(),
            port: 9000,
            bind: "0.0.0.0".into(),
        };
        assert_eq!(LiveViewArgs::parse(args.to_args()).unwrap(), args);
        let defaults = LiveViewArgs::parse(strings(&["--run-dir", "r"])).unwrap();
        assert_eq!((defaults.port, defaults.bind.as_str()), (8765, "127.0.0.1"));
        let e = LiveViewArgs::parse(strings(&["--run-dir", "r", "--port", "70000"])).unwrap_err();
        assert!(e.contains("--port 70000"), "{e}");
        assert!(
            LiveViewArgs::parse(strings(&["--port", "1"]))
                .unwrap_err()
                .contains("--run-dir is missing")
        );
        assert!(
            LiveViewArgs::parse(strings(&["--fast"]))
                .unwrap_err()
                .contains("`--fast`")
        );
    }
}
