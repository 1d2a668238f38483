//! Idle-state control through the PM QoS interface `/dev/cpu_dma_latency`: while a process
//! holds the file open with a 4-byte latency target written to it, the cpuidle governor
//! picks no idle state whose exit latency exceeds the target (0: only polling), as
//! `cyclictest` does. Closing the file (dropping the hold) lifts the request.
//!
//! The price: idle cores poll instead of sleeping (power, heat; on a virtual machine the
//! host sees the virtual CPU busy).

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// The kernel's PM QoS file for the CPU wake-up latency.
pub const CPU_DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// An open `/dev/cpu_dma_latency` with a target written: the request holds until this is
/// dropped.
#[derive(Debug)]
pub struct CpuDmaLatencyHold {
    _file: File,
    path: PathBuf,
    target_us: i32,
}

impl CpuDmaLatencyHold {
    /// Opens `path` (normally [`CPU_DMA_LATENCY_PATH`]) for writing and writes `target_us`
    /// as a 4-byte native-endian integer; the error names the path and what to do.
    pub fn new(path: &Path, target_us: i32) -> io::Result<CpuDmaLatencyHold> {
        let context = |e: io::Error, what: &str| {
            let hint = match e.kind() {
                io::ErrorKind::PermissionDenied => {
                    "; it is root's (mode 0600): run as root, or give the service's user \
                     write access with a udev rule"
                }
                io::ErrorKind::NotFound => "; the kernel has no PM QoS interface here",
                _ => "",
            };
            io::Error::new(e.kind(), format!("{what} {}: {e}{hint}", path.display()))
        };
        let mut file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| context(e, "cannot open"))?;
        file.write_all(&target_us.to_ne_bytes())
            .map_err(|e| context(e, "cannot write the latency target to"))?;
        Ok(CpuDmaLatencyHold {
            _file: file,
            path: path.to_path_buf(),
            target_us,
        })
    }

    /// Holds the machine's `/dev/cpu_dma_latency` at `target_us`.
    pub fn system(target_us: i32) -> io::Result<CpuDmaLatencyHold> {
        Self::new(Path::new(CPU_DMA_LATENCY_PATH), target_us)
    }

    /// The latency target held, microseconds.
    pub fn target_us(&self) -> i32 {
        self.target_us
    }

    /// The file held open.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_four_bytes_and_keeps_the_file_open() {
        let path = std::env::temp_dir().join(format!("dimu-dma-latency-{}", std::process::id()));
        std::fs::write(&path, b"").unwrap();
        let hold = CpuDmaLatencyHold::new(&path, 0).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), 0i32.to_ne_bytes());
        assert_eq!((hold.target_us(), hold.path()), (0, path.as_path()));
        drop(hold);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_missing_file_is_an_error_naming_it() {
        let e = CpuDmaLatencyHold::new(Path::new("/nonexistent/cpu_dma_latency"), 0).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("/nonexistent/cpu_dma_latency"), "{text}");
        assert!(text.contains("no PM QoS interface"), "{text}");
    }
}
