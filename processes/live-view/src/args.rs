//! The command line, the run it attaches to, and the core it runs on: plain functions of
//! their inputs.

use dimu_core::scenario::Scenario;
use dimu_runtime::graph::ProcessId;
use dimu_runtime::placement::placement;
use std::path::{Path, PathBuf};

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

/// What `<run dir>/ipc.json` says of the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunIpc {
    /// The run's private service-name prefix.
    pub prefix: String,
    /// The launcher of the run: when it is gone, so is the run.
    pub launcher_pid: Option<u32>,
}

/// The file the launcher writes into the run folder.
pub const IPC_FILE: &str = "ipc.json";

/// Parses the text of `ipc.json` (`path` names it in errors).
pub fn parse_ipc(path: &Path, text: &str) -> Result<RunIpc, String> {
    let v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| format!("{}: not JSON ({e}): is this a run folder?", path.display()))?;
    let prefix = v["prefix"]
        .as_str()
        .ok_or_else(|| format!("{}: no \"prefix\" string", path.display()))?
        .to_string();
    let launcher_pid = v["launcher_pid"]
        .as_u64()
        .and_then(|p| u32::try_from(p).ok());
    Ok(RunIpc {
        prefix,
        launcher_pid,
    })
}

/// The core the live view is pinned to, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CoreChoice {
    pub core: usize,
    pub why: &'static str,
}

/// A core of `available` on which the scenario places no process (the live view then
/// disturbs none); else the recorder's core, where the other normal-priority reader already
/// takes what the real-time processes leave (the default placement's core 0, with the
/// hardware side, away from the filter whose deadline is counted on core 1); else the first
/// available core. `None` with no core available (nothing to pin to).
pub fn choose_core(scenario: &Scenario, available: &[usize]) -> Option<CoreChoice> {
    let placed: Vec<usize> = ProcessId::ALL
        .into_iter()
        .filter_map(|p| placement(scenario, p).core)
        .collect();
    if let Some(&core) = available.iter().find(|c| !placed.contains(c)) {
        return Some(CoreChoice {
            core,
            why: "no process of the scenario runs there",
        });
    }
    if let Some(core) = placement(scenario, ProcessId::Recorder)
        .core
        .filter(|c| available.contains(c))
    {
        return Some(CoreChoice {
            core,
            why: "the recorder's core: no core is free of the pipeline, and there the real-time processes above it keep their priority",
        });
    }
    available.first().map(|&core| CoreChoice {
        core,
        why: "the first core available: no core is free and the recorder is not pinned",
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::scenario::ProcessConfig;
    use dimu_runtime::placement::place;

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

    #[test]
    fn the_run_is_read_from_ipc_json() {
        let path = Path::new("/r/ipc.json");
        let ipc = parse_ipc(path, r#"{"prefix":"dimu/1-2-0","launcher_pid":42}"#).unwrap();
        assert_eq!(
            ipc,
            RunIpc {
                prefix: "dimu/1-2-0".into(),
                launcher_pid: Some(42)
            }
        );
        let e = parse_ipc(path, "{}").unwrap_err();
        assert!(e.contains("/r/ipc.json") && e.contains("prefix"), "{e}");
        assert!(
            parse_ipc(path, "not json")
                .unwrap_err()
                .contains("run folder")
        );
    }

    #[test]
    fn a_free_core_first_then_the_recorders() {
        let s = Scenario::default();
        // The default placement uses cores 0 and 1.
        assert_eq!(choose_core(&s, &[0, 1, 2, 3]).unwrap().core, 2);
        let c = choose_core(&s, &[0, 1]).unwrap();
        assert_eq!(c.core, 0);
        assert!(c.why.contains("recorder"));
        let mut s = Scenario::default();
        place(
            &mut s,
            ProcessId::Recorder,
            ProcessConfig {
                core: None,
                ..ProcessConfig::on(0, 0)
            },
        );
        assert_eq!(choose_core(&s, &[1, 0]).unwrap().core, 1, "first available");
        assert_eq!(choose_core(&s, &[]), None);
    }
}
