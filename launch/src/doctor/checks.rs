//! The doctor's checks: pure functions from the [`Facts`] of a machine and the [`Needs`] of
//! a scenario to a [`Check`] each (pass, warn or fail, the value seen, and the fix).
//!
//! A **fail** is what keeps a run from meeting its deadline (or from running at all): a
//! core it cannot use, no `SCHED_FIFO`, memory it cannot lock, `/dev/shm` too small, RT
//! throttling of a busy poller, an idle state or a measured wake-up later than a period. A
//! **warn** is what makes a miss likely or the worst case unbounded without proving it
//! (no kernel preemption, cores shared with the system, throttling on, a haltpoll guest,
//! steal).

use super::facts::{Facts, Files, Limit};
use dimu_core::scenario::Scenario;
use dimu_runtime::graph::ProcessId;
use dimu_runtime::platform::{format_cpu_list, parse_cpu_list};
use serde::Serialize;

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Pass,
    Warn,
    Fail,
}

impl Status {
    pub fn label(self) -> &'static str {
        match self {
            Status::Pass => "pass",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
        }
    }
}

/// One check: what it looked at, its verdict, what it saw, and what to change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub status: Status,
    pub value: String,
    /// Empty when there is nothing to change.
    pub fix: String,
}

fn check(name: &'static str, status: Status, value: String, fix: &str) -> Check {
    Check {
        name,
        status,
        value,
        fix: fix.to_string(),
    }
}

/// What a run of the scenario asks of the machine.
#[derive(Debug, Clone, PartialEq)]
pub struct Needs {
    /// `(process, core, SCHED_FIFO priority, busy-polls)` of every process.
    pub placements: Vec<(&'static str, Option<usize>, i32, bool)>,
    /// The cores a real-time (FIFO) process is pinned to, ascending.
    pub rt_cores: Vec<usize>,
    /// Every core a process is pinned to, ascending.
    pub cores: Vec<usize>,
    pub max_fifo_priority: i32,
    /// The deadline: one sample period of wall-clock time, ns.
    pub period_ns: u64,
    /// Whether the real-time processes lock their memory.
    pub lock_memory: bool,
    /// `/dev/shm` a run takes, bytes.
    pub shm_bytes: u64,
    /// Memory one real-time process locks at most, bytes.
    pub memlock_bytes: u64,
    pub hold_cpu_dma_latency: bool,
}

/// Beside the shared memory it maps, what a process locks: its binary, heap and stacks
/// (a default run's largest, the filter, locked 99 MB with 84 MB of shared memory).
const PROCESS_MEMORY_BYTES: u64 = 32 << 20;

impl Needs {
    pub fn of(scenario: &Scenario) -> Needs {
        let all = dimu_runtime::placement::placements(scenario);
        let placements: Vec<_> = all
            .iter()
            .map(|(id, p)| (ProcessId::name(*id), p.core, p.fifo_priority, p.busy_poll))
            .collect();
        let sorted = |iter: &mut dyn Iterator<Item = usize>| {
            let mut v: Vec<usize> = iter.collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let rt_cores = sorted(
            &mut all
                .iter()
                .filter(|(_, p)| p.fifo_priority > 0)
                .filter_map(|(_, p)| p.core),
        );
        let cores = sorted(&mut all.iter().filter_map(|(_, p)| p.core));
        let max_fifo_priority = all.iter().map(|(_, p)| p.fifo_priority).max().unwrap_or(0);
        let shm_bytes = dimu_runtime::pipeline::footprint::run_shm_estimate_bytes();
        Needs {
            placements,
            rt_cores,
            cores,
            max_fifo_priority,
            period_ns: scenario.timing().deadline_ns(),
            lock_memory: scenario.pipeline.lock_memory && max_fifo_priority > 0,
            shm_bytes,
            memlock_bytes: shm_bytes + PROCESS_MEMORY_BYTES,
            hold_cpu_dma_latency: scenario.pipeline.hold_cpu_dma_latency,
        }
    }
}

/// Every check, in the order of the report. The measured ones (steal, jitter) only when
/// measured.
pub fn all(facts: &Facts, needs: &Needs) -> Vec<Check> {
    let mut checks = vec![
        placement(facts, needs),
        preemption(&facts.files),
        isolated_cores(&facts.files, needs),
        nohz_full(&facts.files, needs),
        rt_throttling(&facts.files, needs),
        fifo_priority(facts, needs),
        memory_locking(facts, needs),
        dev_shm(facts, needs),
        cpu_frequency(&facts.files, needs),
        idle_states(facts, needs),
        swap(facts, needs),
    ];
    if facts.steal.is_some() {
        checks.push(steal(facts));
    }
    if facts.jitter.is_some() {
        checks.push(jitter(facts));
    }
    checks
}

/// Whether a run can meet its deadline: no check failed.
pub fn ready(checks: &[Check]) -> bool {
    checks.iter().all(|c| c.status != Status::Fail)
}

fn cpus(text: &Option<String>) -> Vec<usize> {
    text.as_deref()
        .map(|t| t.trim())
        .filter(|t| *t != "(null)")
        .and_then(|t| parse_cpu_list(t).ok())
        .unwrap_or_default()
}

fn list(cores: &[usize]) -> String {
    if cores.is_empty() {
        "none".into()
    } else {
        format_cpu_list(cores)
    }
}

fn mib(bytes: u64) -> String {
    let mib = bytes as f64 / (1u64 << 20) as f64;
    if mib >= 10_240.0 {
        format!("{:.1} GiB", mib / 1024.0)
    } else {
        format!("{mib:.0} MiB")
    }
}

/// Every pinned process on a core that is online and that the launcher may use (its
/// affinity, or isolated): what `dimu run` refuses otherwise.
pub fn placement(facts: &Facts, needs: &Needs) -> Check {
    let online = cpus(&facts.files.cpu_online);
    let isolated = cpus(&facts.files.cpu_isolated);
    let mut allowed: Vec<usize> = facts.live.affinity.clone();
    allowed.extend(isolated.iter().filter(|c| online.contains(c)));
    allowed.sort_unstable();
    allowed.dedup();
    let mut problems = Vec::new();
    for &(process, core, _, _) in &needs.placements {
        let Some(core) = core else { continue };
        if !online.is_empty() && !online.contains(&core) {
            problems.push(format!(
                "{process} on core {core}, which is not online (online: {})",
                list(&online)
            ));
        } else if !allowed.contains(&core) {
            problems.push(format!(
                "{process} on core {core}, which this process may not use (allowed: {})",
                list(&allowed)
            ));
        }
    }
    if !problems.is_empty() {
        return check(
            "placement",
            Status::Fail,
            problems.join("; "),
            "place every process on an allowed core (pipeline.<process>={ core = N, ... }), or allow the core (taskset, CPUAffinity= in the unit, the cgroup's cpuset)",
        );
    }
    let placed: Vec<String> = needs
        .placements
        .iter()
        .map(|(p, core, fifo, _)| match core {
            Some(c) if *fifo > 0 => format!("{p} {c} (FIFO {fifo})"),
            Some(c) => format!("{p} {c}"),
            None => format!("{p} unpinned"),
        })
        .collect();
    check("placement", Status::Pass, placed.join(", "), "")
}

/// The kernel's preemption model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preemption {
    Rt,
    Full,
    Lazy,
    Voluntary,
    None,
}

impl Preemption {
    fn from_word(word: &str) -> Option<Preemption> {
        match word.trim() {
            "none" => Some(Preemption::None),
            "voluntary" => Some(Preemption::Voluntary),
            "full" => Some(Preemption::Full),
            "lazy" => Some(Preemption::Lazy),
            "rt" => Some(Preemption::Rt),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Preemption::Rt => "PREEMPT_RT",
            Preemption::Full => "full",
            Preemption::Lazy => "lazy",
            Preemption::Voluntary => "voluntary",
            Preemption::None => "none",
        }
    }
}

fn config_says(config: &str, key: &str) -> bool {
    config.lines().any(|l| l.trim() == format!("{key}=y"))
}

/// The build's own model, from `/proc/config.gz`.
fn config_model(config: &str) -> Option<(Preemption, &'static str)> {
    [
        ("CONFIG_PREEMPT_RT", Preemption::Rt),
        ("CONFIG_PREEMPT_LAZY", Preemption::Lazy),
        ("CONFIG_PREEMPT", Preemption::Full),
        ("CONFIG_PREEMPT_VOLUNTARY", Preemption::Voluntary),
        ("CONFIG_PREEMPT_NONE", Preemption::None),
    ]
    .into_iter()
    .find(|(key, _)| config_says(config, key))
    .map(|(key, model)| (model, key))
}

/// The preemption model in force and how it was found: `/sys/kernel/realtime`, `uname -v`
/// (PREEMPT_RT, PREEMPT, PREEMPT_DYNAMIC), debugfs's `sched/preempt`, `preempt=` on the
/// command line, and the build's configuration, in that order.
pub fn preemption_model(f: &Files) -> (Option<Preemption>, String) {
    if f.realtime.as_deref().map(str::trim) == Some("1") {
        return (Some(Preemption::Rt), "/sys/kernel/realtime is 1".into());
    }
    let version = f
        .uname_v
        .as_deref()
        .or(f.proc_version.as_deref())
        .unwrap_or("");
    let words: Vec<&str> = version.split_whitespace().collect();
    let uname = format!("uname -v `{}`", version.trim());
    if words.contains(&"PREEMPT_RT") {
        return (Some(Preemption::Rt), uname);
    }
    if let Some(text) = &f.debug_preempt
        && let Some(start) = text.find('(')
        && let Some(end) = text[start..].find(')')
        && let Some(model) = Preemption::from_word(&text[start + 1..start + end])
    {
        return (
            Some(model),
            format!("/sys/kernel/debug/sched/preempt `{}`", text.trim()),
        );
    }
    let config = f.kernel_config.as_deref().unwrap_or("");
    let dynamic =
        words.contains(&"PREEMPT_DYNAMIC") || config_says(config, "CONFIG_PREEMPT_DYNAMIC");
    if dynamic {
        let chosen = f
            .cmdline
            .as_deref()
            .unwrap_or("")
            .split_whitespace()
            .filter_map(|w| w.strip_prefix("preempt="))
            .next_back();
        if let Some(word) = chosen {
            return match Preemption::from_word(word) {
                Some(model) => (
                    Some(model),
                    format!("PREEMPT_DYNAMIC with preempt={word} on the kernel command line"),
                ),
                None => (
                    None,
                    format!("PREEMPT_DYNAMIC with an unknown preempt={word}"),
                ),
            };
        }
        if let Some((model, key)) = config_model(config) {
            return (
                Some(model),
                format!(
                    "PREEMPT_DYNAMIC, no preempt= on the command line: the build's default ({key}=y in /proc/config.gz)"
                ),
            );
        }
        return (
            None,
            format!(
                "PREEMPT_DYNAMIC ({uname}), and neither debugfs's sched/preempt, preempt= nor /proc/config.gz says which"
            ),
        );
    }
    if let Some((model, key)) = config_model(config) {
        return (Some(model), format!("{key}=y in /proc/config.gz"));
    }
    if words.contains(&"PREEMPT") {
        return (Some(Preemption::Full), uname);
    }
    if version.is_empty() {
        return (None, "no /proc/sys/kernel/version or /proc/version".into());
    }
    (
        Some(Preemption::Voluntary),
        format!("{uname} without PREEMPT: voluntary or none"),
    )
}

pub fn preemption(f: &Files) -> Check {
    let (model, how) = preemption_model(f);
    let dynamic = how.starts_with("PREEMPT_DYNAMIC")
        || f.uname_v
            .as_deref()
            .is_some_and(|v| v.contains("PREEMPT_DYNAMIC"));
    let fix = if dynamic {
        "boot with preempt=full (this kernel is PREEMPT_DYNAMIC), or run a PREEMPT_RT kernel"
    } else {
        "run a PREEMPT_RT kernel (e.g. Debian's linux-image-rt-amd64) or one built with CONFIG_PREEMPT"
    };
    match model {
        Some(Preemption::Rt) => check(
            "preemption",
            Status::Pass,
            format!("PREEMPT_RT ({how})"),
            "",
        ),
        Some(m @ (Preemption::Full | Preemption::Lazy)) => check(
            "preemption",
            Status::Pass,
            format!(
                "{} ({how}); PREEMPT_RT bounds the worst case further",
                m.name()
            ),
            "",
        ),
        Some(m) => check(
            "preemption",
            Status::Warn,
            format!(
                "no preemption ({}): a SCHED_FIFO wake-up waits until the kernel code running on its core reaches a preemption point ({how})",
                m.name()
            ),
            fix,
        ),
        None => check("preemption", Status::Warn, format!("unknown: {how}"), fix),
    }
}

fn boot_fix(cores: &[usize], online: &[usize]) -> String {
    let rt = list(cores);
    let others: Vec<usize> = online
        .iter()
        .copied()
        .filter(|c| !cores.contains(c))
        .collect();
    let mut fix = format!(
        "on the kernel command line: isolcpus=managed_irq,domain,{rt} nohz_full={rt} rcu_nocbs={rt}"
    );
    if others.is_empty() {
        fix.push_str(&format!(
            "; every online core ({}) runs a real-time process here: keep one for the system (e.g. place the recorder and the hardware side on core {}) and isolate the rest",
            list(online),
            online.first().copied().unwrap_or(0)
        ));
    } else {
        fix.push_str(&format!(" irqaffinity={}", list(&others)));
    }
    fix
}

/// The real-time cores isolated from the scheduler's load balancing (`isolcpus`).
pub fn isolated_cores(f: &Files, needs: &Needs) -> Check {
    let isolated = cpus(&f.cpu_isolated);
    let online = cpus(&f.cpu_online);
    if needs.rt_cores.is_empty() {
        return check(
            "isolated cores",
            Status::Pass,
            "no real-time process is pinned".into(),
            "",
        );
    }
    let missing: Vec<usize> = needs
        .rt_cores
        .iter()
        .copied()
        .filter(|c| !isolated.contains(c))
        .collect();
    if missing.is_empty() {
        return check(
            "isolated cores",
            Status::Pass,
            format!(
                "isolated {}; real-time cores {}",
                list(&isolated),
                list(&needs.rt_cores)
            ),
            "",
        );
    }
    check(
        "isolated cores",
        Status::Warn,
        format!(
            "isolated: {}; real-time core(s) {} not isolated: shared with every other task and interrupt",
            list(&isolated),
            list(&missing),
        ),
        &boot_fix(&needs.rt_cores, &online),
    )
}

/// The scheduler tick stopped on the real-time cores (`nohz_full`).
pub fn nohz_full(f: &Files, needs: &Needs) -> Check {
    if needs.rt_cores.is_empty() {
        return check(
            "nohz_full",
            Status::Pass,
            "no real-time process is pinned".into(),
            "",
        );
    }
    let hz = f
        .kernel_config
        .as_deref()
        .and_then(|c| c.lines().find_map(|l| l.strip_prefix("CONFIG_HZ=")))
        .map_or(String::new(), |hz| {
            format!("; the {hz} Hz tick interrupts every core")
        });
    let Some(text) = &f.nohz_full else {
        return check(
            "nohz_full",
            Status::Warn,
            format!(
                "no /sys/devices/system/cpu/nohz_full: the kernel is built without NO_HZ_FULL{hz}"
            ),
            "a kernel with CONFIG_NO_HZ_FULL, booted with nohz_full=<real-time cores> (the tick stops only on a core with one runnable task)",
        );
    };
    let nohz = cpus(&Some(text.clone()));
    let missing: Vec<usize> = needs
        .rt_cores
        .iter()
        .copied()
        .filter(|c| !nohz.contains(c))
        .collect();
    if missing.is_empty() {
        check(
            "nohz_full",
            Status::Pass,
            format!("nohz_full {}", list(&nohz)),
            "",
        )
    } else {
        check(
            "nohz_full",
            Status::Warn,
            format!(
                "nohz_full: {}; real-time cores {} keep the tick{hz}",
                list(&nohz),
                list(&missing)
            ),
            &format!(
                "boot with nohz_full={} (and rcu_nocbs= the same)",
                list(&needs.rt_cores)
            ),
        )
    }
}

/// `sched_rt_runtime_us`: -1 (no throttling) passes; the default 950000 warns, and fails
/// a scenario with a busy poller at FIFO (stopped 50 ms every second).
pub fn rt_throttling(f: &Files, needs: &Needs) -> Check {
    let number = |t: &Option<String>| t.as_deref().and_then(|t| t.trim().parse::<i64>().ok());
    let Some(runtime) = number(&f.sched_rt_runtime_us) else {
        return check(
            "RT throttling",
            Status::Warn,
            "/proc/sys/kernel/sched_rt_runtime_us unreadable".into(),
            "check that /proc/sys is mounted",
        );
    };
    let period = number(&f.sched_rt_period_us).unwrap_or(1_000_000);
    if runtime < 0 || runtime >= period {
        return check(
            "RT throttling",
            Status::Pass,
            format!("sched_rt_runtime_us {runtime}: off"),
            "",
        );
    }
    let stopped_ms = (period - runtime) as f64 / period as f64 * 1000.0;
    let pollers: Vec<&str> = needs
        .placements
        .iter()
        .filter(|(_, _, fifo, busy)| *busy && *fifo > 0)
        .map(|(p, ..)| *p)
        .collect();
    let fix = "sysctl -w kernel.sched_rt_runtime_us=-1 (and kernel.sched_rt_runtime_us = -1 in /etc/sysctl.d/); it removes the safety net against a runaway FIFO task: the pipeline's processes sleep on events, only busy pollers spin";
    if pollers.is_empty() {
        check(
            "RT throttling",
            Status::Warn,
            format!(
                "sched_rt_runtime_us {runtime} of {period} (the default throttle): real-time tasks are stopped for {stopped_ms:.0} ms once they ran {:.0} ms in a second",
                runtime as f64 / 1000.0
            ),
            fix,
        )
    } else {
        check(
            "RT throttling",
            Status::Fail,
            format!(
                "sched_rt_runtime_us {runtime} of {period}: {} busy-poll at SCHED_FIFO and are stopped for {stopped_ms:.0} ms every second",
                pollers.join(", ")
            ),
            fix,
        )
    }
}

/// `CapEff` of `/proc/self/status` holds capability `bit`.
fn has_capability(status: Option<&str>, bit: u32) -> bool {
    status
        .and_then(|s| s.lines().find_map(|l| l.strip_prefix("CapEff:")))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << bit) != 0)
}

fn uid(status: Option<&str>) -> Option<u32> {
    status?
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

fn who(status: Option<&str>) -> String {
    match uid(status) {
        Some(0) => "root".into(),
        Some(u) => format!("uid {u}"),
        None => "this user".into(),
    }
}

fn limit_text(limit: Option<Limit>, unit: fn(u64) -> String) -> String {
    match limit {
        None => "unknown".into(),
        Some(Limit { soft: None, .. }) => "unlimited".into(),
        Some(Limit { soft: Some(v), .. }) => unit(v),
    }
}

/// Whether the processes get SCHED_FIFO: CAP_SYS_NICE, or RLIMIT_RTPRIO up to the
/// scenario's highest priority.
pub fn fifo_priority(facts: &Facts, needs: &Needs) -> Check {
    let status = facts.files.self_status.as_deref();
    let p = needs.max_fifo_priority;
    if p == 0 {
        return check(
            "SCHED_FIFO",
            Status::Pass,
            "no process asks for SCHED_FIFO".into(),
            "",
        );
    }
    if has_capability(status, CAP_SYS_NICE) {
        return check(
            "SCHED_FIFO",
            Status::Pass,
            format!(
                "CAP_SYS_NICE ({}): priorities up to {p} granted",
                who(status)
            ),
            "",
        );
    }
    let rtprio = facts.live.rtprio;
    let enough = match rtprio {
        Some(Limit { soft: None, .. }) => true,
        Some(Limit { soft: Some(v), .. }) => v >= p as u64,
        None => false,
    };
    let value = format!(
        "RLIMIT_RTPRIO {}, no CAP_SYS_NICE ({})",
        limit_text(rtprio, |v| v.to_string()),
        who(status)
    );
    if enough {
        check(
            "SCHED_FIFO",
            Status::Pass,
            format!("{value}: priorities up to {p} granted"),
            "",
        )
    } else {
        check(
            "SCHED_FIFO",
            Status::Fail,
            format!(
                "{value}: the scenario's priorities up to {p} would be refused and its processes run on the normal scheduler"
            ),
            "LimitRTPRIO=99 in the unit (dimu deploy systemd), or `<user> - rtprio 99` in /etc/security/limits.d/, or setcap cap_sys_nice+ep on dimu",
        )
    }
}

/// Whether the real-time processes can lock what they map.
fn can_lock(facts: &Facts, needs: &Needs) -> bool {
    has_capability(facts.files.self_status.as_deref(), CAP_IPC_LOCK)
        || match facts.live.memlock_bytes {
            Some(Limit { soft: None, .. }) => true,
            Some(Limit { soft: Some(v), .. }) => v >= needs.memlock_bytes,
            None => false,
        }
}

pub fn memory_locking(facts: &Facts, needs: &Needs) -> Check {
    let status = facts.files.self_status.as_deref();
    if !needs.lock_memory {
        return check(
            "memory locking",
            Status::Pass,
            "the scenario locks no memory (pipeline.lock_memory = false or no FIFO process)".into(),
            "",
        );
    }
    let limit = limit_text(facts.live.memlock_bytes, mib);
    if has_capability(status, CAP_IPC_LOCK) {
        return check(
            "memory locking",
            Status::Pass,
            format!(
                "CAP_IPC_LOCK ({}); RLIMIT_MEMLOCK {limit} does not apply",
                who(status)
            ),
            "",
        );
    }
    if can_lock(facts, needs) {
        return check(
            "memory locking",
            Status::Pass,
            format!(
                "RLIMIT_MEMLOCK {limit}, a process locks up to ~{}",
                mib(needs.memlock_bytes)
            ),
            "",
        );
    }
    check(
        "memory locking",
        Status::Fail,
        format!(
            "RLIMIT_MEMLOCK {limit}, no CAP_IPC_LOCK, and a real-time process locks up to ~{} (mlockall(MCL_FUTURE) and every shared-memory segment it maps): mlockall fails and the memory is not locked, or a later mapping fails",
            mib(needs.memlock_bytes)
        ),
        "LimitMEMLOCK=infinity in the unit (dimu deploy systemd), or `ulimit -l unlimited`, or `<user> - memlock unlimited` in /etc/security/limits.d/",
    )
}

pub fn dev_shm(facts: &Facts, needs: &Needs) -> Check {
    let need = needs.shm_bytes;
    let Some(space) = facts.live.shm else {
        return check(
            "/dev/shm",
            Status::Fail,
            "/dev/shm is not mounted: iceoryx2 keeps the topics there".into(),
            "mount a tmpfs on /dev/shm (mount -t tmpfs -o size=512m tmpfs /dev/shm)",
        );
    };
    let value = format!(
        "{} free of {}; a run takes ~{} (its services' data segments, preallocated and locked)",
        mib(space.available_bytes),
        mib(space.total_bytes),
        mib(need)
    );
    if space.available_bytes < need {
        check(
            "/dev/shm",
            Status::Fail,
            value,
            "make /dev/shm larger (mount -o remount,size=512m /dev/shm) or free it",
        )
    } else if space.available_bytes < 2 * need {
        check(
            "/dev/shm",
            Status::Warn,
            format!("{value}: no room for a restarted process's new segment or a second run"),
            "make /dev/shm at least twice the run's size (mount -o remount,size=512m /dev/shm)",
        )
    } else {
        check("/dev/shm", Status::Pass, value, "")
    }
}

pub fn cpu_frequency(f: &Files, needs: &Needs) -> Check {
    let cores: Vec<_> = f
        .cores
        .iter()
        .filter(|c| needs.cores.contains(&c.core))
        .collect();
    let with: Vec<(usize, &str)> = cores
        .iter()
        .filter_map(|c| c.governor.as_deref().map(|g| (c.core, g.trim())))
        .collect();
    if with.is_empty() {
        return check(
            "CPU frequency",
            Status::Pass,
            format!(
                "no cpufreq on cores {}: a virtual machine (the host sets the clock) or a fixed frequency; nothing to set here",
                list(&needs.cores)
            ),
            "",
        );
    }
    let value: Vec<String> = cores
        .iter()
        .map(|c| {
            format!(
                "core {} {}",
                c.core,
                c.governor.as_deref().map_or("no cpufreq", str::trim)
            )
        })
        .collect();
    if with.iter().all(|(_, g)| *g == "performance") && with.len() == cores.len() {
        check("CPU frequency", Status::Pass, value.join(", "), "")
    } else {
        check(
            "CPU frequency",
            Status::Warn,
            format!(
                "{}: a governor that lowers the clock makes the work time vary",
                value.join(", ")
            ),
            "cpupower frequency-set -g performance (or echo performance > /sys/devices/system/cpu/cpuN/cpufreq/scaling_governor)",
        )
    }
}

/// Idle states deeper than polling on the real-time cores, against the scenario's hold of
/// `/dev/cpu_dma_latency` and its period.
pub fn idle_states(facts: &Facts, needs: &Needs) -> Check {
    let f = &facts.files;
    let driver = f
        .idle_driver
        .as_deref()
        .map(str::trim)
        .filter(|d| !d.is_empty() && *d != "none");
    let cores: Vec<_> = f
        .cores
        .iter()
        .filter(|c| needs.rt_cores.contains(&c.core))
        .collect();
    let describe = |c: &super::facts::CoreFiles| {
        let states: Vec<String> = c
            .idle_states
            .iter()
            .map(|s| {
                format!(
                    "{} {} us{}",
                    s.name,
                    s.exit_latency_us.map_or("?".into(), |l| l.to_string()),
                    if s.disabled { " (disabled)" } else { "" }
                )
            })
            .collect();
        format!("core {}: {}", c.core, states.join(", "))
    };
    let states: Vec<String> = cores
        .iter()
        .filter(|c| !c.idle_states.is_empty())
        .map(|c| describe(c))
        .collect();
    let Some(driver) = driver else {
        return check(
            "idle states",
            Status::Pass,
            "no cpuidle driver (idle=poll, or no idle states to enter)".into(),
            "",
        );
    };
    let value = format!(
        "driver {driver}; {}",
        if states.is_empty() {
            "no states listed".into()
        } else {
            states.join("; ")
        }
    );
    if needs.hold_cpu_dma_latency {
        return if facts.live.cpu_dma_latency_writable {
            check(
                "idle states",
                Status::Pass,
                format!(
                    "{value}; the run holds /dev/cpu_dma_latency at 0 us (pipeline.hold_cpu_dma_latency): only polling"
                ),
                "",
            )
        } else {
            check(
                "idle states",
                Status::Warn,
                format!(
                    "{value}; the scenario holds /dev/cpu_dma_latency but it is {}",
                    if f.cpu_dma_latency_exists {
                        "not writable by this user"
                    } else {
                        "missing (no PM QoS)"
                    }
                ),
                "run as root, or give the service's user write access to /dev/cpu_dma_latency (a udev rule)",
            )
        };
    }
    let deepest = cores
        .iter()
        .flat_map(|c| c.idle_states.iter())
        .filter(|s| !s.disabled && s.name != "POLL")
        .filter_map(|s| s.exit_latency_us.map(|l| (l, s.name.clone())))
        .max();
    let hold_fix = "set pipeline.hold_cpu_dma_latency = true (as shared/scenarios/onboard.toml does): the launcher holds /dev/cpu_dma_latency at 0 us and idle cores poll";
    if let Some((latency_us, name)) = &deepest
        && latency_us * 1000 >= needs.period_ns
    {
        return check(
            "idle states",
            Status::Fail,
            format!(
                "{value}: waking from {name} takes {latency_us} us, a whole period of {} us",
                needs.period_ns / 1000
            ),
            &format!(
                "{hold_fix}; or disable it (echo 1 > /sys/devices/system/cpu/cpuN/cpuidle/stateK/disable)"
            ),
        );
    }
    if driver == "haltpoll" {
        return check(
            "idle states",
            Status::Warn,
            format!(
                "{value}: a virtual machine's idle vCPU polls a while, then halts to the host, and its wake-up goes through the hypervisor"
            ),
            &format!("{hold_fix}; or boot with idle=poll"),
        );
    }
    match deepest {
        Some((latency_us, name)) if latency_us > 10 => check(
            "idle states",
            Status::Warn,
            format!("{value}: waking from {name} adds up to {latency_us} us to a wake-up"),
            &format!(
                "{hold_fix}; or disable the deep states (processor.max_cstate=1 intel_idle.max_cstate=0, or stateK/disable)"
            ),
        ),
        _ => check("idle states", Status::Pass, value, ""),
    }
}

pub fn swap(facts: &Facts, needs: &Needs) -> Check {
    let Some(text) = &facts.files.swaps else {
        return check(
            "swap",
            Status::Pass,
            "no /proc/swaps (no swap support)".into(),
            "",
        );
    };
    let areas: Vec<String> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    if areas.is_empty() {
        return check("swap", Status::Pass, "no swap".into(), "");
    }
    let value = format!("swap on {}", areas.join(", "));
    if needs.lock_memory && can_lock(facts, needs) {
        check(
            "swap",
            Status::Pass,
            format!("{value}; the real-time processes lock their memory"),
            "",
        )
    } else {
        check(
            "swap",
            Status::Warn,
            format!(
                "{value}, and the real-time processes' memory is not locked: a page swapped out costs a disk read in a deadline"
            ),
            "swapoff -a (and remove it from /etc/fstab), or let the processes lock their memory",
        )
    }
}

pub fn steal(facts: &Facts) -> Check {
    let Some(s) = &facts.steal else {
        return check("steal", Status::Pass, "not measured".into(), "");
    };
    let parts: Vec<String> = s
        .per_core_ms
        .iter()
        .map(|(c, ms)| format!("core {c} {ms:.0} ms"))
        .collect();
    let value = format!(
        "{} in {:.1} s",
        if parts.is_empty() {
            "no cpu lines in /proc/stat".into()
        } else {
            parts.join(", ")
        },
        s.seconds
    );
    if s.per_core_ms.iter().any(|(_, ms)| *ms > 0.0) {
        check(
            "steal",
            Status::Warn,
            format!("{value}: the hypervisor ran something else on this machine's virtual CPUs"),
            "a virtual machine's deadlines are the host's: give it dedicated, pinned host cores, or run on bare metal",
        )
    } else {
        check("steal", Status::Pass, value, "")
    }
}

/// The measured wake-up lateness against the deadline: later than a period fails, later
/// than half of one warns.
pub fn jitter(facts: &Facts) -> Check {
    let Some(j) = &facts.jitter else {
        return check("wake-up jitter", Status::Pass, "not measured".into(), "");
    };
    let period_us = j.period_ns / 1000;
    let parts: Vec<String> = j
        .cores
        .iter()
        .map(|c| {
            let late = if c.late > 0 {
                format!(", {} of {} later than {period_us} us", c.late, c.wakeups)
            } else {
                String::new()
            };
            format!(
                "core {}: max {} us, p99 {} us{late}",
                c.core,
                c.max_ns / 1000,
                c.p99_ns / 1000
            )
        })
        .collect();
    let mut value = format!(
        "{} ({:.1} s at SCHED_FIFO {}, one wake-up per {period_us} us period)",
        parts.join("; "),
        j.seconds,
        j.fifo_priority
    );
    if !j.warnings.is_empty() {
        value.push_str(&format!("; measured without: {}", j.warnings.join("; ")));
    }
    let worst = j.cores.iter().map(|c| c.max_ns).max().unwrap_or(0);
    let fix = "the checks above: PREEMPT_RT or preempt=full, isolated cores, idle states held, no steal; `dimu jitter --seconds 60` measures longer";
    if worst > j.period_ns {
        check(
            "wake-up jitter",
            Status::Fail,
            format!(
                "{value}: a wake-up later than the deadline is a sample the pipeline misses too"
            ),
            fix,
        )
    } else if worst > j.period_ns / 2 {
        check(
            "wake-up jitter",
            Status::Warn,
            format!("{value}: more than half the period gone before the work starts"),
            fix,
        )
    } else {
        check("wake-up jitter", Status::Pass, value, "")
    }
}
