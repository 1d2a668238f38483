//! Service names: `"{prefix}/{topic}"`.
//!
//! iceoryx2 services are machine-global: two runs (or two tests) that both open `imu_a` would
//! talk to each other. Every service name therefore starts with a per-run prefix that the
//! launcher chooses (e.g. `dimu/<run-id>`) and hands to every process it starts.

use std::sync::atomic::{AtomicU64, Ordering};

use std::path::{Path, PathBuf};

use iceoryx2::prelude::{Config, FileName, SemanticString, ServiceName};

use super::private_dir::{default_ipc_dir, ensure_private_dir, iceoryx_root};
use super::{IpcError, monotonic_now_ns};

/// Builds the service names of one run, and where its iceoryx2 files go.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ServiceNames {
    prefix: String,
    /// The private folder of the run's iceoryx2 files ([`super::private_dir`]).
    ipc_dir: PathBuf,
}

impl ServiceNames {
    /// Uses `prefix` (e.g. `"dimu/20240611-1"`) for every service name.
    ///
    /// The prefix is one or more `/`-separated non-empty segments of printable ASCII without
    /// spaces; leading or trailing `/` are rejected rather than silently fixed, so that every
    /// process given the same string builds the same names.
    ///
    /// Its iceoryx2 files go to this user's private folder ([`default_ipc_dir`]);
    /// [`Self::in_dir`] names another.
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        validate_path(prefix)?;
        Ok(Self {
            prefix: prefix.to_owned(),
            ipc_dir: default_ipc_dir(),
        })
    }

    /// The same names, with the run's iceoryx2 files in `dir` (the run's `ipc.json` says
    /// which folder a run uses).
    pub fn in_dir(self, dir: &Path) -> Self {
        Self {
            ipc_dir: dir.to_path_buf(),
            ..self
        }
    }

    /// The private folder of the run's iceoryx2 files.
    pub fn ipc_dir(&self) -> &Path {
        &self.ipc_dir
    }

    /// A prefix no other run or test on this machine uses: `"{base}/{ns}-{n}/pid{pid}"`, from
    /// the monotonic clock, a per-process counter and the process id; owned by this process
    /// (see [`Self::owned_by_this_process`]).
    pub fn unique(base: &str) -> Result<Self, IpcError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        Self::owned_by_this_process(&format!("{base}/{}-{n}", monotonic_now_ns()))
    }

    /// The names of a run that this process owns (the launcher): `"{run}/pid{pid}"`. The
    /// owner's pid is then part of every file name of the run ([`Self::file_prefix`]), so
    /// that a later start can tell a dead run's leftovers from a live run's and remove them
    /// ([`remove_stale_runs`](super::remove_stale_runs)).
    pub fn owned_by_this_process(run: &str) -> Result<Self, IpcError> {
        Self::new(&format!("{run}/pid{}", std::process::id()))
    }

    /// The pid of the process that owns the run: the last segment `pid<N>` of the prefix.
    pub fn owner_pid(&self) -> Option<u32> {
        let last = self.prefix.rsplit('/').next()?;
        let digits = last.strip_prefix("pid")?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        digits.parse().ok()
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `"{prefix}/{topic}"`.
    pub fn full_name(&self, topic: &str) -> String {
        format!("{}/{topic}", self.prefix)
    }

    /// The file-name prefix of everything iceoryx2 creates for this run in `/dev/shm` and
    /// under its root folder: `dimu<hash of the prefix>_`, or `dimu<hash>p<owner pid>_` for a
    /// run with an owner ([`Self::owner_pid`]). A run with its own prefix owns its files, so
    /// the launcher can remove them all after the run, including the node counter that
    /// iceoryx2 itself never deletes; and a start after a killed launcher finds the dead
    /// run's files by the pid in their names ([`owner_of_file`]).
    pub fn file_prefix(&self) -> String {
        // FNV-1a: stable across processes and builds, unlike std's hasher.
        let hash = self.prefix.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        match self.owner_pid() {
            Some(pid) => format!("dimu{:012x}p{pid}_", hash & 0xffff_ffff_ffff),
            None => format!("dimu{:012x}_", hash & 0xffff_ffff_ffff),
        }
    }

    /// The iceoryx2 configuration of this run: the default one with [`Self::file_prefix`],
    /// its root in the run's private folder (made if missing, refused unless private:
    /// [`ensure_private_dir`]).
    pub fn iceoryx_config(&self) -> Result<Config, IpcError> {
        ensure_private_dir(&self.ipc_dir)?;
        let mut config = Config::default();
        let root = iceoryx_root(&self.ipc_dir);
        let root_path =
            iceoryx2::prelude::Path::new(root.as_bytes()).map_err(|e| IpcError::UnsafeIpcDir {
                path: self.ipc_dir.clone(),
                reason: format!("is no path iceoryx2 takes ({e:?})"),
            })?;
        config.global.set_root_path(&root_path);
        config.global.prefix =
            FileName::new(self.file_prefix().as_bytes()).map_err(|e| IpcError::InvalidName {
                name: self.file_prefix(),
                reason: format!("{e:?}"),
            })?;
        Ok(config)
    }

    /// The iceoryx2 service name of `topic`.
    pub fn service_name(&self, topic: &str) -> Result<ServiceName, IpcError> {
        validate_path(topic)?;
        let full = self.full_name(topic);
        ServiceName::new(&full).map_err(|e| IpcError::InvalidName {
            name: full.clone(),
            reason: e.to_string(),
        })
    }
}

/// The run file prefix (`dimu<12 hex>p<pid>_`) and owner pid of a file iceoryx2 made for an
/// owned run ([`ServiceNames::file_prefix`]); `None` for any other name.
pub fn owner_of_file(file_name: &str) -> Option<(String, u32)> {
    let rest = file_name.strip_prefix("dimu")?;
    let hex = rest.get(..12)?;
    if !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let rest = rest[12..].strip_prefix('p')?;
    let end = rest.find('_')?;
    let digits = &rest[..end];
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let pid = digits.parse().ok()?;
    Some((format!("dimu{hex}p{digits}_"), pid))
}

/// Accepts `seg(/seg)*` where every segment is non-empty printable ASCII without spaces.
fn validate_path(name: &str) -> Result<(), IpcError> {
    let reject = |reason: &str| {
        Err(IpcError::InvalidName {
            name: name.to_owned(),
            reason: reason.to_owned(),
        })
    };
    if name.is_empty() {
        return reject("empty");
    }
    if name.split('/').any(str::is_empty) {
        return reject("empty segment (leading, trailing or double '/')");
    }
    if !name.bytes().all(|b| b.is_ascii_graphic()) {
        return reject("only printable ASCII without spaces is allowed");
    }
    if name.contains("://") {
        return reject("'://' is reserved by iceoryx2");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_prefixed_names() {
        let names = ServiceNames::new("dimu/run-1").unwrap();
        assert_eq!(names.full_name("imu_a"), "dimu/run-1/imu_a");
        let service = names.service_name("imu_a").unwrap();
        assert_eq!(service.as_str(), "dimu/run-1/imu_a");
    }

    #[test]
    fn rejects_malformed_names() {
        for bad in ["", "/dimu", "dimu/", "a//b", "with space", "iox2://x", "é"] {
            assert!(ServiceNames::new(bad).is_err(), "{bad:?} accepted");
        }
        let names = ServiceNames::new("dimu").unwrap();
        assert!(names.service_name("").is_err());
        assert!(names.service_name("a/").is_err());
        assert!(names.service_name(&"x".repeat(300)).is_err());
    }

    #[test]
    fn unique_prefixes_differ_and_are_owned() {
        let a = ServiceNames::unique("t").unwrap();
        let b = ServiceNames::unique("t").unwrap();
        assert_ne!(a, b);
        assert!(a.prefix().starts_with("t/"));
        assert_eq!(a.owner_pid(), Some(std::process::id()));
    }

    #[test]
    fn an_owned_run_carries_its_pid_into_its_file_names() {
        let names = ServiceNames::new("dimu/1734-7-0/pid4242").unwrap();
        assert_eq!(names.owner_pid(), Some(4242));
        let prefix = names.file_prefix();
        assert!(
            prefix.starts_with("dimu") && prefix.ends_with("p4242_"),
            "{prefix}"
        );
        let file = format!("{prefix}9204dd18_node.0_10_0.global_mgmt");
        assert_eq!(owner_of_file(&file), Some((prefix, 4242)));
        // A run without an owner, and names that are not a run's.
        let plain = ServiceNames::new("dimu/run-1").unwrap();
        assert_eq!(plain.owner_pid(), None);
        assert_eq!(owner_of_file(&format!("{}x", plain.file_prefix())), None);
        for other in [
            "",
            "dimu",
            "dimu0123456789abp_x",
            "dimu0123456789zzp1_x",
            "sem.x",
        ] {
            assert_eq!(owner_of_file(other), None, "{other}");
        }
        assert_eq!(ServiceNames::new("a/pidx").unwrap().owner_pid(), None);
    }
}
