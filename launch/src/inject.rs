//! `dimu inject`: pokes a live run with one fault, through the launcher's `fault_requests`
//! topic. The launcher hands topic faults and slowed loops to the processes and applies
//! crash, hang and hog itself.

use anyhow::{Context, Result, bail};
use clap::Args;
use dimu_runtime::faults::{parse_words, wire};
use dimu_runtime::graph::control_topic;
use dimu_runtime::ipc::{IpcNode, TopicPublisher};
use dimu_runtime::pipeline::fault_hub::fault_qos;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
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
    refuse_another_users_run(&args.run_dir)?;
    let path = args.run_dir.join("ipc.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{} is not a live run's folder (no {})",
            args.run_dir.display(),
            path.display()
        )
    })?;
    let ipc = dimu_recording::sidecar::parse_ipc(&path, &text).map_err(anyhow::Error::msg)?;
    let Some(pid) = ipc.launcher_pid else {
        bail!("{} names no launcher pid", path.display());
    };
    if !std::path::Path::new(&format!("/proc/{pid}")).exists() {
        bail!(
            "the run in {} is over (its launcher, pid {pid}, is gone)",
            args.run_dir.display()
        );
    }
    let node = IpcNode::new("inject", ipc.names()?)?;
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

/// Only the run's owner (or root) may inject into it: its shared memory and files are its
/// owner's alone. Said before anything else is tried, with the owner's name, rather than as
/// whatever iceoryx2 or the file system would answer.
fn refuse_another_users_run(run_dir: &Path) -> Result<()> {
    let owner = match std::fs::metadata(run_dir) {
        Ok(meta) => meta.uid(),
        // Not there, or not even to be looked at: the read of ipc.json says which.
        Err(_) => return Ok(()),
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    if me == 0 || me == owner {
        return Ok(());
    }
    bail!(
        "permission denied: the run in {} belongs to {} (uid {owner}); only its owner or root \
         may inject faults into it",
        run_dir.display(),
        user_name(owner).unwrap_or_else(|| "another user".into())
    )
}

/// The login name of `uid`, from the password database.
fn user_name(uid: u32) -> Option<String> {
    let mut buffer = vec![0 as libc::c_char; 4096];
    // SAFETY: an all-zero passwd is a valid value to be overwritten by getpwuid_r.
    let mut entry: libc::passwd = unsafe { std::mem::zeroed() };
    let mut found: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: every pointer is to live memory of the stated size; getpwuid_r writes only
    // into `entry` and `buffer`, and sets `found` to `&entry` or null.
    let rc = unsafe {
        libc::getpwuid_r(
            uid,
            &mut entry,
            buffer.as_mut_ptr(),
            buffer.len(),
            &mut found,
        )
    };
    if rc != 0 || found.is_null() {
        return None;
    }
    // SAFETY: on success pw_name points at a NUL-terminated string inside `buffer`.
    let name = unsafe { std::ffi::CStr::from_ptr(entry.pw_name) };
    Some(name.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_is_named_from_the_password_database() {
        assert_eq!(user_name(0).as_deref(), Some("root"));
    }
}
