//! Service names: `"{prefix}/{topic}"`.
//!
//! iceoryx2 services are machine-global: two runs (or two tests) that both open `imu_a` would
//! talk to each other. Every service name therefore starts with a per-run prefix that the
//! launcher chooses (e.g. `dimu/<run-id>`) and hands to every process it starts.

use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::{Config, FileName, SemanticString, ServiceName};

use super::{IpcError, monotonic_now_ns};

/// Builds the service names of one run.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Uses `prefix` (e.g. `"dimu/20240611-1"`) for every service name.
    ///
    /// The prefix is one or more `/`-separated non-empty segments of printable ASCII without
    /// spaces; leading or trailing `/` are rejected rather than silently fixed, so that every
    /// process given the same string builds the same names.
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        validate_path(prefix)?;
        Ok(Self {
            prefix: prefix.to_owned(),
        })
    }

    /// A prefix no other run or test on this machine uses: `"{base}/{pid}-{ns}-{n}"`, from the
    /// process id, the monotonic clock and a per-process counter.
    pub fn unique(base: &str) -> Result<Self, IpcError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let prefix = format!("{base}/{}-{}-{n}", std::process::id(), monotonic_now_ns());
        Self::new(&prefix)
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
    /// under its root folder: `dimu<hash of the prefix>_`. A run with its own prefix owns its
    /// files, so the launcher can remove them all after the run, including the node counter
    /// that iceoryx2 itself never deletes.
    pub fn file_prefix(&self) -> String {
        // FNV-1a: stable across processes and builds, unlike std's hasher.
        let hash = self.prefix.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        format!("dimu{:012x}_", hash & 0xffff_ffff_ffff)
    }

    /// The iceoryx2 configuration of this run: the default one with [`Self::file_prefix`].
    pub fn iceoryx_config(&self) -> Result<Config, IpcError> {
        let mut config = Config::default();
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
    fn unique_prefixes_differ() {
        let a = ServiceNames::unique("t").unwrap();
        let b = ServiceNames::unique("t").unwrap();
        assert_ne!(a, b);
        assert!(
            a.prefix()
                .starts_with(&format!("t/{}-", std::process::id()))
        );
    }
}
