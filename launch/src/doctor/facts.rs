//! What the doctor looks at, gathered once by the shell and handed to the pure checks
//! ([`super::checks`]): the text of the kernel's files (every `/proc` and `/sys` path read
//! under a root, `/` for this machine, a fake tree in the tests), the live limits of this
//! process (rlimits, `/dev/shm`'s space, affinity), and the measurements (steal, wake-up
//! jitter). A test builds a [`Facts`] from a fake tree and made-up live values.

use std::io::Read;
use std::path::{Path, PathBuf};

/// Everything the checks decide on.
#[derive(Debug, Clone, Default)]
pub struct Facts {
    /// The root the files were read under, for the report.
    pub root: PathBuf,
    pub files: Files,
    pub live: Live,
    /// The hypervisor's steal over a short interval; `None`: not measured.
    pub steal: Option<Steal>,
    /// The wake-up jitter on the scenario's cores; `None`: not measured.
    pub jitter: Option<Jitter>,
}

/// The text of each file the checks read; `None` where it is absent or unreadable.
#[derive(Debug, Clone, Default)]
pub struct Files {
    /// `/sys/kernel/realtime` (`1` on a PREEMPT_RT kernel).
    pub realtime: Option<String>,
    /// `/proc/version`.
    pub proc_version: Option<String>,
    /// `/proc/sys/kernel/version`: what `uname -v` prints (`#1 SMP PREEMPT_DYNAMIC ...`).
    pub uname_v: Option<String>,
    /// `/sys/kernel/debug/sched/preempt` (debugfs: `none voluntary (full) lazy`).
    pub debug_preempt: Option<String>,
    /// `/proc/cmdline`.
    pub cmdline: Option<String>,
    /// `/proc/config.gz`, decompressed.
    pub kernel_config: Option<String>,
    /// `/sys/devices/system/cpu/{online,isolated,nohz_full}`.
    pub cpu_online: Option<String>,
    pub cpu_isolated: Option<String>,
    pub nohz_full: Option<String>,
    /// `/proc/sys/kernel/sched_rt_{runtime,period}_us`.
    pub sched_rt_runtime_us: Option<String>,
    pub sched_rt_period_us: Option<String>,
    /// `/proc/self/status` (Uid, CapEff).
    pub self_status: Option<String>,
    /// `/proc/swaps`.
    pub swaps: Option<String>,
    /// `/sys/devices/system/cpu/cpuidle/current_driver`.
    pub idle_driver: Option<String>,
    /// Per core the scenario places a process on.
    pub cores: Vec<CoreFiles>,
    /// Whether `/dev/cpu_dma_latency` exists under the root.
    pub cpu_dma_latency_exists: bool,
}

/// One core's frequency governor and idle states.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CoreFiles {
    pub core: usize,
    /// `cpuN/cpufreq/scaling_governor`.
    pub governor: Option<String>,
    /// `cpuN/cpuidle/stateK/`, in K order.
    pub idle_states: Vec<IdleState>,
}

/// One idle state of a core.
#[derive(Debug, Clone, PartialEq)]
pub struct IdleState {
    pub index: usize,
    pub name: String,
    /// Exit latency, microseconds (`latency`).
    pub exit_latency_us: Option<u64>,
    /// `disable` is 1.
    pub disabled: bool,
}

/// A resource limit; `None` is unlimited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limit {
    pub soft: Option<u64>,
    pub hard: Option<u64>,
}

/// A file system's size and what this user may still write to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Space {
    pub total_bytes: u64,
    pub available_bytes: u64,
}

/// What this process may do, asked of the kernel directly.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Live {
    /// `RLIMIT_MEMLOCK`, bytes.
    pub memlock_bytes: Option<Limit>,
    /// `RLIMIT_RTPRIO`.
    pub rtprio: Option<Limit>,
    /// `statvfs` of `/dev/shm`; `None` where it is not mounted.
    pub shm: Option<Space>,
    /// `sched_getaffinity` of this process.
    pub affinity: Vec<usize>,
    /// Whether this user may write `/dev/cpu_dma_latency` (`access(W_OK)`).
    pub cpu_dma_latency_writable: bool,
}

/// Steal per core over an interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Steal {
    pub seconds: f64,
    pub per_core_ms: Vec<(usize, f64)>,
}

/// Wake-up lateness per core, as `dimu jitter` measures it.
#[derive(Debug, Clone, PartialEq)]
pub struct Jitter {
    pub seconds: f64,
    pub period_ns: u64,
    pub fifo_priority: i32,
    pub cores: Vec<CoreJitter>,
    /// What the measuring threads could not set up (no FIFO, not pinned).
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreJitter {
    pub core: usize,
    pub wakeups: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    /// Wake-ups later than one period.
    pub late: u64,
}

/// Reads `path` (absolute, as on the machine) under `root`.
fn read(root: &Path, path: &str) -> Option<String> {
    std::fs::read_to_string(under(root, path)).ok()
}

/// `path` (absolute) under `root`.
pub fn under(root: &Path, path: &str) -> PathBuf {
    root.join(path.trim_start_matches('/'))
}

/// `/proc/config.gz` under `root`, decompressed; `None` if absent or not gzip.
fn read_kernel_config(root: &Path) -> Option<String> {
    let bytes = std::fs::read(under(root, "/proc/config.gz")).ok()?;
    let mut text = String::new();
    flate2::read::GzDecoder::new(bytes.as_slice())
        .read_to_string(&mut text)
        .ok()?;
    Some(text)
}

/// Every file the checks read, for the scenario's `cores`.
pub fn gather_files(root: &Path, cores: &[usize]) -> Files {
    let cpu = "/sys/devices/system/cpu";
    let cores = cores
        .iter()
        .map(|&core| CoreFiles {
            core,
            governor: read(root, &format!("{cpu}/cpu{core}/cpufreq/scaling_governor")),
            idle_states: idle_states(root, core),
        })
        .collect();
    Files {
        realtime: read(root, "/sys/kernel/realtime"),
        proc_version: read(root, "/proc/version"),
        uname_v: read(root, "/proc/sys/kernel/version"),
        debug_preempt: read(root, "/sys/kernel/debug/sched/preempt"),
        cmdline: read(root, "/proc/cmdline"),
        kernel_config: read_kernel_config(root),
        cpu_online: read(root, &format!("{cpu}/online")),
        cpu_isolated: read(root, &format!("{cpu}/isolated")),
        nohz_full: read(root, &format!("{cpu}/nohz_full")),
        sched_rt_runtime_us: read(root, "/proc/sys/kernel/sched_rt_runtime_us"),
        sched_rt_period_us: read(root, "/proc/sys/kernel/sched_rt_period_us"),
        self_status: read(root, "/proc/self/status"),
        swaps: read(root, "/proc/swaps"),
        idle_driver: read(root, &format!("{cpu}/cpuidle/current_driver")),
        cores,
        cpu_dma_latency_exists: under(root, "/dev/cpu_dma_latency").exists(),
    }
}

/// `cpuN/cpuidle/stateK/{name,latency,disable}` for K = 0, 1, ... until one is missing.
fn idle_states(root: &Path, core: usize) -> Vec<IdleState> {
    (0..64)
        .map_while(|index| {
            let dir = format!("/sys/devices/system/cpu/cpu{core}/cpuidle/state{index}");
            let name = read(root, &format!("{dir}/name"))?;
            let number = |file: &str| {
                read(root, &format!("{dir}/{file}")).and_then(|t| t.trim().parse::<u64>().ok())
            };
            Some(IdleState {
                index,
                name: name.trim().to_string(),
                exit_latency_us: number("latency"),
                disabled: number("disable").is_some_and(|d| d != 0),
            })
        })
        .collect()
}

/// This process's limits, `/dev/shm`'s space under `root`, its affinity, and whether it may
/// write `/dev/cpu_dma_latency` under `root`.
pub fn gather_live(root: &Path) -> Live {
    Live {
        memlock_bytes: rlimit(libc::RLIMIT_MEMLOCK),
        rtprio: rlimit(libc::RLIMIT_RTPRIO),
        shm: statvfs(&under(root, "/dev/shm")),
        affinity: dimu_runtime::rt::current_affinity().unwrap_or_default(),
        cpu_dma_latency_writable: writable(&under(root, "/dev/cpu_dma_latency")),
    }
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Option<Limit> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a valid, writable rlimit for the duration of the call.
    if unsafe { libc::getrlimit(resource, &mut limit) } != 0 {
        return None;
    }
    let value = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    Some(Limit {
        soft: value(limit.rlim_cur),
        hard: value(limit.rlim_max),
    })
}

fn c_path(path: &Path) -> Option<std::ffi::CString> {
    use std::os::unix::ffi::OsStrExt;
    std::ffi::CString::new(path.as_os_str().as_bytes()).ok()
}

fn statvfs(path: &Path) -> Option<Space> {
    if !path.is_dir() {
        return None;
    }
    let c = c_path(path)?;
    // SAFETY: statvfs is plain data; all-zero is a valid value to be overwritten.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `s` is valid and writable.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    Some(Space {
        total_bytes: s.f_blocks as u64 * s.f_frsize as u64,
        available_bytes: s.f_bavail as u64 * s.f_frsize as u64,
    })
}

fn writable(path: &Path) -> bool {
    // SAFETY: `c` is a NUL-terminated path; access(2) only checks permissions.
    c_path(path).is_some_and(|c| unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn files_are_read_under_the_root_and_missing_ones_are_none() {
        let root = std::env::temp_dir().join(format!("dimu-facts-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let write = |path: &str, text: &[u8]| {
            let p = under(&root, path);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, text).unwrap();
        };
        write("/proc/cmdline", b"quiet preempt=full\n");
        write(
            "/sys/devices/system/cpu/cpu1/cpufreq/scaling_governor",
            b"performance\n",
        );
        let state = "/sys/devices/system/cpu/cpu1/cpuidle";
        write(&format!("{state}/state0/name"), b"POLL\n");
        write(&format!("{state}/state0/latency"), b"0\n");
        write(&format!("{state}/state1/name"), b"C6\n");
        write(&format!("{state}/state1/latency"), b"133\n");
        write(&format!("{state}/state1/disable"), b"1\n");
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(b"CONFIG_PREEMPT_RT=y\n").unwrap();
        write("/proc/config.gz", &gz.finish().unwrap());
        let files = gather_files(&root, &[1]);
        assert_eq!(files.cmdline.as_deref(), Some("quiet preempt=full\n"));
        assert_eq!(
            files.kernel_config.as_deref(),
            Some("CONFIG_PREEMPT_RT=y\n")
        );
        assert_eq!(files.realtime, None);
        assert!(!files.cpu_dma_latency_exists);
        let core = &files.cores[0];
        assert_eq!(core.governor.as_deref(), Some("performance\n"));
        assert_eq!(
            core.idle_states,
            vec![
                IdleState {
                    index: 0,
                    name: "POLL".into(),
                    exit_latency_us: Some(0),
                    disabled: false
                },
                IdleState {
                    index: 1,
                    name: "C6".into(),
                    exit_latency_us: Some(133),
                    disabled: true
                },
            ]
        );
        let live = gather_live(&root);
        assert_eq!(live.shm, None, "no dev/shm in the fake tree");
        assert!(!live.cpu_dma_latency_writable);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
