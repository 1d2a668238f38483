//! Real-time setup of the current process: CPU pinning, `SCHED_FIFO`, locked memory, and an
//! absolute-deadline sleep.
//!
//! [`apply`] never fails: each step that is not permitted (or not possible) leaves the process
//! as it was and adds a human-readable warning to the [`RtOutcome`], so a process can run
//! unprivileged (slower, with more jitter) and still say why.
//!
//! # Threads
//!
//! CPU affinity and the scheduling policy are per *thread* on Linux: [`apply`] sets them for
//! the calling thread, and threads it spawns afterwards inherit them (glibc's default
//! `PTHREAD_INHERIT_SCHED`; the affinity mask is always inherited). Threads that already exist
//! keep theirs. So call [`apply`] from the main thread at start-up, before spawning any thread
//! (including thread pools such as rayon's and iceoryx2 nodes' helper threads), to make it hold
//! for the whole process. Memory locking ([`RtRequest::lock_memory`]) is per process.
//!
//! # Safety net for `SCHED_FIFO`
//!
//! A `SCHED_FIFO` thread that never blocks starves every normal thread on its CPU. The kernel's
//! real-time throttling (`/proc/sys/kernel/sched_rt_runtime_us`, 950 000 of every 1 000 000 us
//! by default) still leaves normal tasks 5 % of each CPU, but processes should block (e.g. in
//! [`sleep_until_ns`] or an iceoryx2 wait) rather than spin.

use std::fmt;
use std::io;

use crate::ipc::monotonic_now_ns;

/// What real-time treatment the current process asks for. The default asks for nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// Pin the calling thread (and the threads it spawns later) to this CPU.
    pub core: Option<usize>,
    /// Switch the calling thread (and the threads it spawns later) to `SCHED_FIFO` at this
    /// priority (1..=99 on Linux; higher preempts lower).
    pub fifo_priority: Option<i32>,
    /// Lock all current and future memory of the process into RAM (`mlockall(MCL_CURRENT |
    /// MCL_FUTURE)`), so no page fault to disk happens on the real-time path. Note that every
    /// later mapping (thread stacks, iceoryx2 shared memory) is then locked, and faulted in, too.
    pub lock_memory: bool,
}

/// What [`apply`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtOutcome {
    /// The CPU the calling thread is now pinned to.
    pub pinned_core: Option<usize>,
    /// The `SCHED_FIFO` priority now in effect.
    pub fifo_priority: Option<i32>,
    /// Whether `mlockall` succeeded.
    pub memory_locked: bool,
    /// One line per requested step that was not applied, saying why and what to do about it.
    pub warnings: Vec<String>,
}

impl RtOutcome {
    /// Whether everything requested was applied.
    pub fn fully_applied(&self) -> bool {
        self.warnings.is_empty()
    }
}

impl fmt::Display for RtOutcome {
    /// One line: `core 1, SCHED_FIFO 80, memory locked`, or `no real-time settings`; warnings
    /// are not included.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        if let Some(core) = self.pinned_core {
            parts.push(format!("core {core}"));
        }
        if let Some(priority) = self.fifo_priority {
            parts.push(format!("SCHED_FIFO {priority}"));
        }
        if self.memory_locked {
            parts.push("memory locked".to_owned());
        }
        if parts.is_empty() {
            f.write_str("no real-time settings")
        } else {
            f.write_str(&parts.join(", "))
        }
    }
}

/// Applies `request` to the calling thread and process, in this order: CPU pinning, memory
/// locking, `SCHED_FIFO`. Never fails; see [`RtOutcome::warnings`] and the
/// [module documentation](self) on threads.
pub fn apply(request: &RtRequest) -> RtOutcome {
    let mut outcome = RtOutcome::default();
    if let Some(core) = request.core {
        pin(core, &mut outcome);
    }
    if request.lock_memory {
        lock_memory(&mut outcome);
    }
    if let Some(priority) = request.fifo_priority {
        set_fifo(priority, &mut outcome);
    }
    outcome
}

fn pin(core: usize, outcome: &mut RtOutcome) {
    let available = core_affinity::get_core_ids().unwrap_or_default();
    if !available.iter().any(|c| c.id == core) {
        let ids: Vec<String> = available.iter().map(|c| c.id.to_string()).collect();
        outcome.warnings.push(format!(
            "CPU {core} is not available to this process (available: {}): not pinned",
            if ids.is_empty() {
                "unknown".to_owned()
            } else {
                ids.join(", ")
            }
        ));
        return;
    }
    if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
        outcome.pinned_core = Some(core);
    } else {
        let err = io::Error::last_os_error();
        outcome.warnings.push(format!(
            "pinning to CPU {core} failed ({}): running unpinned",
            describe(&err)
        ));
    }
}

fn lock_memory(outcome: &mut RtOutcome) {
    // SAFETY: mlockall takes only flags and touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        outcome.memory_locked = true;
        return;
    }
    let err = io::Error::last_os_error();
    let hint = match err.raw_os_error() {
        Some(libc::EPERM) => "grant CAP_IPC_LOCK or run as root",
        Some(libc::ENOMEM) => "raise RLIMIT_MEMLOCK (ulimit -l) or grant CAP_IPC_LOCK",
        _ => "check RLIMIT_MEMLOCK and CAP_IPC_LOCK",
    };
    outcome.warnings.push(format!(
        "mlockall(MCL_CURRENT | MCL_FUTURE) not permitted ({}): memory may be paged out; {hint}",
        describe(&err)
    ));
}

fn set_fifo(priority: i32, outcome: &mut RtOutcome) {
    // SAFETY: plain queries without pointers.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if min >= 0 && max >= min && !(min..=max).contains(&priority) {
        outcome.warnings.push(format!(
            "SCHED_FIFO priority {priority} is outside {min}..={max}: running with the normal \
             scheduler"
        ));
        return;
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param for the duration of the call; pid 0 is the calling
    // thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        outcome.fifo_priority = Some(priority);
        return;
    }
    let err = io::Error::last_os_error();
    let hint = match err.raw_os_error() {
        Some(libc::EPERM) => {
            "; grant CAP_SYS_NICE or run as root (in a container also allow real-time runtime, \
             e.g. cpu.rt_runtime_us > 0 or RLIMIT_RTPRIO)"
        }
        _ => "",
    };
    outcome.warnings.push(format!(
        "SCHED_FIFO priority {priority} not permitted ({}): running with the normal scheduler{hint}",
        describe(&err)
    ));
}

/// `EPERM`, `ENOMEM`, ... or the OS message.
fn describe(err: &io::Error) -> String {
    let name = match err.raw_os_error() {
        Some(libc::EPERM) => "EPERM",
        Some(libc::EINVAL) => "EINVAL",
        Some(libc::ENOMEM) => "ENOMEM",
        Some(libc::EAGAIN) => "EAGAIN",
        Some(libc::ESRCH) => "ESRCH",
        Some(libc::ENOSYS) => "ENOSYS",
        _ => return err.to_string(),
    };
    name.to_owned()
}

/// The CPUs the calling thread may run on (`sched_getaffinity`), ascending.
pub fn current_affinity() -> io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data; all-zero is a valid (empty) set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is valid and writable for `size_of::<cpu_set_t>()` bytes; pid 0 is the
    // calling thread.
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    let bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: CPU_ISSET only reads `set`; `cpu` is below the set's capacity.
    Ok((0..bits)
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect())
}

/// The CPUs the launcher may pin its processes to: its own affinity (`sched_getaffinity`)
/// and the online cores isolated from the scheduler (`isolcpus=`: the kernel leaves them
/// out of every process's default affinity, but an explicit pin to one is allowed).
pub fn placeable_cores() -> io::Result<Vec<usize>> {
    let read = |name: &str| std::fs::read_to_string(format!("/sys/devices/system/cpu/{name}"));
    let list = |name: &str| {
        read(name)
            .ok()
            .and_then(|t| crate::platform::parse_cpu_list(&t).ok())
            .unwrap_or_default()
    };
    let online = list("online");
    let mut cores = current_affinity()?;
    cores.extend(list("isolated").into_iter().filter(|c| online.contains(c)));
    cores.sort_unstable();
    cores.dedup();
    Ok(cores)
}

/// The `SCHED_FIFO` priority of the calling thread, or `None` if it runs another policy.
pub fn current_fifo_priority() -> Option<i32> {
    // SAFETY: plain query of the calling thread.
    let policy = unsafe { libc::sched_getscheduler(0) };
    if policy != libc::SCHED_FIFO {
        return None;
    }
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid and writable; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_getparam(0, &mut param) };
    (rc == 0).then_some(param.sched_priority)
}

/// Puts the calling thread back on the normal scheduler (`SCHED_OTHER`), e.g. for the work
/// at the end of a run: encoding and writing latency files takes milliseconds, and at a
/// real-time priority it would hold the core against the lower-priority processes there that
/// still handle the run's last samples. A no-op for a thread that is not real-time.
pub fn leave_real_time() -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid; pid 0 is the calling thread. Lowering one's own policy needs
    // no privilege.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_monotonic_ns` (the clock of
/// [`monotonic_now_ns`]), with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ...)`.
///
/// An absolute deadline does not drift: a periodic loop adds the period to its previous
/// deadline, whatever the time spent in between. Returns at once if the deadline has passed;
/// resumes after signals (`EINTR`).
pub fn sleep_until_ns(deadline_monotonic_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_monotonic_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_monotonic_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        match rc {
            0 => return,
            libc::EINTR => continue,
            _ => {
                // Only EINVAL (impossible for this timespec) or ENOTSUP remain; fall back to a
                // relative sleep so the caller still does not run early.
                let now = monotonic_now_ns();
                if now < deadline_monotonic_ns {
                    std::thread::sleep(std::time::Duration::from_nanos(
                        deadline_monotonic_ns - now,
                    ));
                }
                return;
            }
        }
    }
}

/// How long the kernel's real-time throttling takes the CPU away from `SCHED_FIFO` tasks
/// that never sleep, in milliseconds per second (`sched_rt_period_us - sched_rt_runtime_us`);
/// None when throttling is off (`sched_rt_runtime_us = -1`) or unreadable. A busy-polling
/// process at a FIFO priority is stopped for that long every period: measured here, 50 ms
/// each second, 2421 filter deadline misses in a 50 s run.
pub fn rt_throttling_ms_per_s() -> Option<f64> {
    let read = |name: &str| {
        std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
            .ok()?
            .trim()
            .parse::<i64>()
            .ok()
    };
    let runtime = read("sched_rt_runtime_us")?;
    let period = read("sched_rt_period_us")?;
    (runtime >= 0 && period > 0 && runtime < period)
        .then(|| (period - runtime) as f64 / period as f64 * 1000.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};

    #[test]
    fn empty_request_changes_nothing() {
        let before = current_affinity().unwrap();
        let outcome = apply(&RtRequest::default());
        assert_eq!(outcome, RtOutcome::default());
        assert!(outcome.fully_applied());
        assert_eq!(outcome.to_string(), "no real-time settings");
        assert_eq!(current_affinity().unwrap(), before);
    }

    // Pins only this test's thread: affinity is per thread.
    #[test]
    fn pins_to_core_0() {
        let outcome = apply(&RtRequest {
            core: Some(0),
            ..RtRequest::default()
        });
        assert!(outcome.fully_applied(), "{:?}", outcome.warnings);
        assert_eq!(outcome.pinned_core, Some(0));
        assert_eq!(current_affinity().unwrap(), vec![0]);
        // Threads spawned afterwards inherit the mask.
        let child = std::thread::spawn(|| current_affinity().unwrap())
            .join()
            .unwrap();
        assert_eq!(child, vec![0]);
    }

    #[test]
    fn missing_core_is_a_warning() {
        let before = current_affinity().unwrap();
        let outcome = apply(&RtRequest {
            core: Some(100_000),
            ..RtRequest::default()
        });
        assert_eq!(outcome.pinned_core, None);
        assert_eq!(outcome.warnings.len(), 1);
        assert!(outcome.warnings[0].contains("CPU 100000 is not available"));
        assert_eq!(current_affinity().unwrap(), before);
    }

    #[test]
    fn out_of_range_priority_is_a_warning() {
        let outcome = apply(&RtRequest {
            fifo_priority: Some(1000),
            ..RtRequest::default()
        });
        assert_eq!(outcome.fifo_priority, None);
        assert!(
            outcome.warnings[0].contains("outside"),
            "{:?}",
            outcome.warnings
        );
        assert_eq!(current_fifo_priority(), None);
    }

    #[test]
    fn sleep_until_waits_for_the_deadline() {
        let start = monotonic_now_ns();
        sleep_until_ns(start + 2_000_000);
        assert!(monotonic_now_ns() >= start + 2_000_000);
        // A deadline in the past returns at once.
        let t = Instant::now();
        sleep_until_ns(start);
        sleep_until_ns(0);
        assert!(t.elapsed() < Duration::from_millis(50));
    }

    const CHILD_ENV: &str = "DUAL_IMU_RT_TEST_CHILD";

    /// Runs SCHED_FIFO + mlockall in a short-lived child process (this test binary, filtered to
    /// this test), so the test process itself never becomes real-time. The child busy-loops for
    /// at most 50 ms on one core and is killed if it has not finished after 20 s.
    #[test]
    fn fifo_and_mlockall_in_a_child_process() {
        if std::env::var_os(CHILD_ENV).is_some() {
            let outcome = apply(&RtRequest {
                core: Some(0),
                fifo_priority: Some(10),
                lock_memory: true,
            });
            println!("RT_OUTCOME {outcome}");
            for w in &outcome.warnings {
                println!("RT_WARNING {w}");
            }
            if outcome.fifo_priority.is_some() {
                assert_eq!(current_fifo_priority(), Some(10));
                let end = monotonic_now_ns() + 50_000_000;
                let mut spins = 0_u64;
                while monotonic_now_ns() < end {
                    spins = std::hint::black_box(spins + 1);
                }
                // Wake-up latency of an absolute sleep under SCHED_FIFO.
                let deadline = monotonic_now_ns() + 1_000_000;
                sleep_until_ns(deadline);
                println!("RT_WAKEUP_LATE_NS {}", monotonic_now_ns() - deadline);
                leave_real_time().unwrap();
                assert_eq!(current_fifo_priority(), None, "still SCHED_FIFO");
            }
            return;
        }
        let exe = std::env::current_exe().unwrap();
        let mut child = Command::new(exe)
            .args([
                "--exact",
                "rt::tests::fifo_and_mlockall_in_a_child_process",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let started = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if started.elapsed() > Duration::from_secs(20) {
                child.kill().unwrap();
                panic!("real-time child did not finish in 20 s");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let output = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            status.success(),
            "child failed: {stdout}\n{}",
            String::from_utf8_lossy(&output.stderr)
        );
        // libtest may print the test name on the same line before the child's output.
        let report: Vec<&str> = stdout
            .lines()
            .filter_map(|l| l.find("RT_").map(|i| &l[i..]))
            .collect();
        eprintln!("{}", report.join("\n"));
        assert!(
            report.iter().any(|l| l.starts_with("RT_OUTCOME")),
            "{stdout}"
        );
    }
}
