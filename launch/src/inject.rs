//! `dimu inject`: pokes a live run with one fault, through the launcher's `fault_requests`
//! topic. The launcher hands topic faults and slowed loops to the processes and applies
//! crash, hang and hog itself.

use anyhow::{Context, Result, bail};
use clap::Args;
use dimu_runtime::faults::{parse_words, wire};
use dimu_runtime::graph::control_topic;
use dimu_runtime::ipc::{IpcNode, ServiceNames, TopicPublisher};
use dimu_runtime::pipeline::fault_hub::fault_qos;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, Args)]
pub struct InjectArgs {
    /// The live run's folder (`dimu run` prints it; it holds `ipc.json`).
    pub run_dir: PathBuf,
    /// The fault as `key=value` words, the keys of a `[[fault]]` table, e.g.
    /// `topic=sensor_sample kind=stuck duration_s=2` or `process=filter kind=crash`.
    /// Without `start_s` it begins at once.
    #[arg(required = true, value_name = "KEY=VALUE")]
    pub fault: Vec<String>,
}

/// How long the request stays published: the launcher reads it within 20 ms.
const LINGER: Duration = Duration::from_millis(300);

pub fn run(args: &InjectArgs) -> Result<()> {
    let spec = parse_words(&args.fault)?;
    let path = args.run_dir.join("ipc.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{} is not a live run's folder (no {})",
            args.run_dir.display(),
            path.display()
        )
    })?;
    let ipc: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is malformed", path.display()))?;
    let (Some(prefix), Some(pid)) = (ipc["prefix"].as_str(), ipc["launcher_pid"].as_u64()) else {
        bail!("{} names no prefix and launcher pid", path.display());
    };
    if !std::path::Path::new(&format!("/proc/{pid}")).exists() {
        bail!(
            "the run in {} is over (its launcher, pid {pid}, is gone)",
            args.run_dir.display()
        );
    }
    let node = IpcNode::new("inject", ServiceNames::new(prefix)?)?;
    let mut requests = TopicPublisher::new(&node, control_topic::FAULT_REQUESTS, &fault_qos())?;
    requests.send_copy(wire::to_message(0, &spec))?;
    std::thread::sleep(LINGER);
    println!(
        "Injected {} {} into the run in {} (see its faults.json and report when it ends).",
        spec.target(),
        spec.kind.name(),
        args.run_dir.display()
    );
    Ok(())
}
