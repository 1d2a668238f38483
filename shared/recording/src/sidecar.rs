//! What a process beside the pipeline (the live view, the telemetry) needs to attach to a
//! running `dimu run` from its folder: the run's IPC prefix and launcher (`ipc.json`), its
//! scenario, and a core off the real-time path. Such a process reads the topics with the
//! recorder's long queues ([`dimu_runtime::pipeline::lagging_qos`]) and never waits on their
//! events.

use crate::{RecordSource, RecordView, subscribe_all};
use dimu_core::scenario::Scenario;
use dimu_runtime::graph::ProcessId;
use dimu_runtime::ipc::{IpcNode, ServiceNames};
use dimu_runtime::pipeline::lagging_qos;
use dimu_runtime::placement::placement;
use dimu_runtime::rt::{RtRequest, apply, current_affinity, leave_real_time};
use std::path::Path;
use std::process::ExitCode;

/// A sidecar binary's `main`: its arguments parsed by `parse`, then `run`; an error is
/// logged under `who` (exit status 2 for bad arguments, 1 for a failed run).
pub fn sidecar_main<A>(
    who: &str,
    parse: impl FnOnce(std::iter::Skip<std::env::Args>) -> Result<A, String>,
    run: impl FnOnce(&A) -> Result<(), String>,
) -> ExitCode {
    let args = match parse(std::env::args().skip(1)) {
        Ok(args) => args,
        Err(e) => {
            dimu_runtime::log_line!("{who}: error: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            dimu_runtime::log_line!("{who}: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Why a sidecar attached to the run `ipc` names should stop now, if it should: a signal,
/// or the run's launcher gone.
pub fn why_stop(node: &IpcNode, ipc: &RunIpc) -> Option<&'static str> {
    if node.termination_requested() {
        return Some("SIGINT or SIGTERM");
    }
    if ipc.launcher_pid.is_some_and(|pid| !alive(pid)) {
        return Some("the run's launcher is gone");
    }
    None
}

/// Attaches `who` to the run `ipc` names: off the real-time path (said in its log), an
/// iceoryx2 node, and a subscriber with the recorder's long queues on every topic. Called
/// before anything else is opened, so that what the pipeline publishes meanwhile is queued.
pub fn attach(
    who: &str,
    ipc: &RunIpc,
    scenario: &Scenario,
) -> Result<(IpcNode, Vec<Box<dyn RecordSource>>), String> {
    match leave_the_real_time_path(who, scenario) {
        Some(c) => dimu_runtime::log_line!("{who}: normal priority on core {} ({})", c.core, c.why),
        None => dimu_runtime::log_line!("{who}: normal priority, not pinned"),
    }
    let names = ipc.names().map_err(|e| format!("{IPC_FILE}: {e}"))?;
    let node = IpcNode::new(who, names).map_err(|e| e.to_string())?;
    let sources = subscribe_all(&node, &lagging_qos())
        .map_err(|e| format!("subscribing to the run's topics: {e}"))?;
    Ok((node, sources))
}

/// What a sidecar does with the run's records; [`serve_sidecar`] owns its loop.
pub trait SidecarFeed {
    /// Takes one record, read where it lies in shared memory.
    fn take(&mut self, record: RecordView<'_>);
    /// After each read of the queues: sends what is due (`lost`: records lost in the
    /// sidecar's queues so far).
    fn flush(&mut self, lost: u64);
    /// The sidecar stops (`why`) after records up to sample `last_index`: sends its last
    /// words.
    fn finish(&mut self, last_index: u64, why: &str);
}

/// What a sidecar's run came to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SidecarEnd {
    /// Why it stopped ([`why_stop`]).
    pub why: &'static str,
    /// Records read.
    pub read: u64,
    /// Records lost in its queues.
    pub lost: u64,
}

/// The loop every sidecar shares: `rate_hz` times a second until [`why_stop`] says stop,
/// every record waiting in `sources` goes to `feed`, then `feed` flushes; at the end it
/// finishes. It never waits on the topics' events, so no publisher ever wakes it.
pub fn serve_sidecar(
    node: &IpcNode,
    ipc: &RunIpc,
    sources: &[Box<dyn RecordSource>],
    rate_hz: f64,
    feed: &mut impl SidecarFeed,
) -> Result<SidecarEnd, String> {
    let period = std::time::Duration::from_secs_f64(1.0 / rate_hz);
    let lost = || sources.iter().map(|s| s.lost_samples()).sum::<u64>();
    let (mut read, mut last_index) = (0, 0);
    let why = loop {
        if let Some(why) = why_stop(node, ipc) {
            break why;
        }
        for source in sources {
            read += source
                .view_all(&mut |record| {
                    last_index = last_index.max(record.sample_index());
                    feed.take(record);
                })
                .map_err(|e| format!("reading {}: {e}", source.topic().name()))?;
        }
        feed.flush(lost());
        std::thread::sleep(period);
    };
    feed.finish(last_index, why);
    Ok(SidecarEnd {
        why,
        read,
        lost: lost(),
    })
}

/// What `<run dir>/ipc.json` says of the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunIpc {
    /// The run's private service-name prefix.
    pub prefix: String,
    /// The launcher of the run: when it is gone, so is the run.
    pub launcher_pid: Option<u32>,
    /// The run's private folder of iceoryx2 files (absent in runs before it was recorded).
    pub ipc_dir: Option<std::path::PathBuf>,
}

impl RunIpc {
    /// The run's service names, with its iceoryx2 files where the run keeps them.
    pub fn names(&self) -> Result<ServiceNames, dimu_runtime::ipc::IpcError> {
        let names = ServiceNames::new(&self.prefix)?;
        Ok(match &self.ipc_dir {
            Some(dir) => names.in_dir(dir),
            None => names,
        })
    }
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
    let ipc_dir = v["ipc_dir"].as_str().map(std::path::PathBuf::from);
    Ok(RunIpc {
        prefix,
        launcher_pid,
        ipc_dir,
    })
}

/// The run in `dir`: its `ipc.json` and its `scenario.toml`.
pub fn read_run(dir: &Path) -> Result<(RunIpc, Scenario), String> {
    let path = dir.join(IPC_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "reading {}: {e} (the run folder of a running `dimu run`)",
            path.display()
        )
    })?;
    let ipc = parse_ipc(&path, &text)?;
    let scenario_path = dir.join("scenario.toml");
    let scenario = Scenario::load(Some(&scenario_path), &[])
        .map_err(|e| format!("reading {}: {e}", scenario_path.display()))?;
    Ok((ipc, scenario))
}

/// The core a process beside the pipeline is pinned to, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CoreChoice {
    pub core: usize,
    pub why: &'static str,
}

/// A core of `available` on which the scenario places no process (it then disturbs none);
/// else the recorder's core, where the other normal-priority reader already takes what the
/// real-time processes leave (the default placement's core 0, with the hardware side, away
/// from the filter whose deadline is counted on core 1); else the first available core.
/// `None` with no core available (nothing to pin to).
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

/// Off the real-time path: the normal scheduler (a launcher at a real-time priority would
/// hand its own down), pinned as [`choose_core`] says. Call it before any thread is started
/// (threads inherit it). `who` names the process in its warnings.
pub fn leave_the_real_time_path(who: &str, scenario: &Scenario) -> Option<CoreChoice> {
    if let Err(e) = leave_real_time() {
        dimu_runtime::log_line!("{who}: warning: could not take the normal scheduler: {e}");
    }
    let available = current_affinity().unwrap_or_default();
    let choice = choose_core(scenario, &available)?;
    let outcome = apply(&RtRequest {
        core: Some(choice.core),
        ..RtRequest::default()
    });
    for warning in &outcome.warnings {
        dimu_runtime::log_line!("{who}: warning: {warning}");
    }
    Some(choice)
}

/// Whether the process `pid` is still there (a run whose launcher is gone has ended).
pub fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Writes `text` to `path` through a temporary file, so that a reader never sees half.
pub fn write_atomically(path: &Path, text: &str) -> Result<(), String> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| format!("writing {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::scenario::ProcessConfig;
    use dimu_runtime::placement::place;

    #[test]
    fn the_run_is_read_from_ipc_json() {
        let path = Path::new("/r/ipc.json");
        let ipc = parse_ipc(path, r#"{"prefix":"dimu/1-2-0","launcher_pid":42}"#).unwrap();
        assert_eq!(
            ipc,
            RunIpc {
                prefix: "dimu/1-2-0".into(),
                launcher_pid: Some(42),
                ipc_dir: None,
            }
        );
        let text = r#"{"prefix":"dimu/1-2-0","launcher_pid":42,"ipc_dir":"/tmp/dimu-7"}"#;
        let names = parse_ipc(path, text).unwrap().names().unwrap();
        assert_eq!(names.ipc_dir(), Path::new("/tmp/dimu-7"));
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
