//! The doctor against fake machines: a tree of the kernel's files as each machine would
//! show them, read by the same code as `/`, and made-up limits and measurements.

use super::checks::{self, Check, Needs, Preemption, Status, preemption_model};
use super::facts::{CoreJitter, Facts, Jitter, Limit, Live, Space, Steal, gather_files, under};
use dimu_core::scenario::Scenario;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// A fake root folder, removed when dropped.
struct Tree {
    root: PathBuf,
}

impl Tree {
    fn new(name: &str) -> Tree {
        static N: AtomicU32 = AtomicU32::new(0);
        let root = std::env::temp_dir().join(format!(
            "dimu-doctor-{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        Tree { root }
    }

    fn file(&self, path: &str, text: &str) -> &Tree {
        let p = under(&self.root, path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
        self
    }

    fn config(&self, text: &str) -> &Tree {
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(text.as_bytes()).unwrap();
        let p = under(&self.root, "/proc/config.gz");
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, gz.finish().unwrap()).unwrap();
        self
    }

    fn idle(&self, core: usize, states: &[(&str, u64, bool)]) -> &Tree {
        for (k, (name, latency, disabled)) in states.iter().enumerate() {
            let dir = format!("/sys/devices/system/cpu/cpu{core}/cpuidle/state{k}");
            self.file(&format!("{dir}/name"), &format!("{name}\n"));
            self.file(&format!("{dir}/latency"), &format!("{latency}\n"));
            self.file(
                &format!("{dir}/disable"),
                if *disabled { "1\n" } else { "0\n" },
            );
        }
        self
    }

    fn governor(&self, core: usize, governor: &str) -> &Tree {
        self.file(
            &format!("/sys/devices/system/cpu/cpu{core}/cpufreq/scaling_governor"),
            &format!("{governor}\n"),
        )
    }

    fn facts(&self, needs: &Needs, live: Live) -> Facts {
        Facts {
            root: self.root.clone(),
            files: gather_files(&self.root, &needs.cores),
            live,
            steal: None,
            jitter: None,
        }
    }
}

impl Drop for Tree {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

const ALL_CAPS: &str = "Uid:\t0\t0\t0\t0\nCapEff:\t000001ffffffffff\n";
const NO_CAPS: &str = "Uid:\t1000\t1000\t1000\t1000\nCapEff:\t0000000000000000\n";
const NO_SWAP: &str = "Filename\t\t\t\tType\t\tSize\t\tUsed\t\tPriority\n";

fn scenario(overrides: &[&str]) -> Scenario {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load(None, &overrides).unwrap()
}

/// The default pipeline moved to a 4-core board's cores 2 and 3, the recorder on core 0.
fn onboard_scenario() -> Scenario {
    scenario(&[
        "pipeline.recorder={ core = 0, fifo_priority = 0 }",
        "pipeline.sim={ core = 2, fifo_priority = 80 }",
        "pipeline.acquisition={ core = 2, fifo_priority = 75 }",
        "pipeline.motor={ core = 2, fifo_priority = 70 }",
        "pipeline.filter={ core = 3, fifo_priority = 70 }",
        "pipeline.attitude={ core = 3, fifo_priority = 65 }",
        "pipeline.hold_cpu_dma_latency=true",
    ])
}

fn roomy_live() -> Live {
    Live {
        memlock_bytes: Some(Limit {
            soft: None,
            hard: None,
        }),
        rtprio: Some(Limit {
            soft: Some(0),
            hard: Some(0),
        }),
        shm: Some(Space {
            total_bytes: 2 << 30,
            available_bytes: 2 << 30,
        }),
        affinity: vec![0, 1],
        cpu_dma_latency_writable: true,
    }
}

fn quiet_jitter(cores: &[usize], period_ns: u64, max_ns: u64, late: u64) -> Jitter {
    Jitter {
        seconds: 2.0,
        period_ns,
        fifo_priority: 80,
        cores: cores
            .iter()
            .map(|&core| CoreJitter {
                core,
                wakeups: 2000,
                p99_ns: 20_000,
                max_ns,
                late,
            })
            .collect(),
        warnings: vec![],
    }
}

fn find<'a>(checks: &'a [Check], name: &str) -> &'a Check {
    checks
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no check {name} in {checks:#?}"))
}

/// A real-time board: PREEMPT_RT, the real-time cores isolated and tickless, no RT
/// throttling, performance governor, shallow idle states held, no swap, capabilities.
fn rt_ready_tree() -> Tree {
    let t = Tree::new("rt-ready");
    t.file("/sys/kernel/realtime", "1\n")
        .file(
            "/proc/sys/kernel/version",
            "#1 SMP PREEMPT_RT Debian 6.12.9-1\n",
        )
        .file(
            "/proc/cmdline",
            "isolcpus=managed_irq,domain,2-3 nohz_full=2-3 rcu_nocbs=2-3 irqaffinity=0-1\n",
        )
        .file("/sys/devices/system/cpu/online", "0-3\n")
        .file("/sys/devices/system/cpu/isolated", "2-3\n")
        .file("/sys/devices/system/cpu/nohz_full", "2-3\n")
        .file("/proc/sys/kernel/sched_rt_runtime_us", "-1\n")
        .file("/proc/sys/kernel/sched_rt_period_us", "1000000\n")
        .file("/proc/self/status", ALL_CAPS)
        .file("/proc/swaps", NO_SWAP)
        .file(
            "/sys/devices/system/cpu/cpuidle/current_driver",
            "intel_idle\n",
        )
        .file("/dev/cpu_dma_latency", "");
    for core in [0, 2, 3] {
        t.governor(core, "performance").idle(
            core,
            &[("POLL", 0, false), ("C1", 2, false), ("C6", 170, false)],
        );
    }
    t
}

#[test]
fn an_rt_ready_machine_passes_every_check() {
    let t = rt_ready_tree();
    let needs = Needs::of(&onboard_scenario());
    assert_eq!(needs.rt_cores, vec![2, 3]);
    let mut facts = t.facts(&needs, roomy_live());
    facts.steal = Some(Steal {
        seconds: 2.0,
        per_core_ms: vec![(0, 0.0), (2, 0.0), (3, 0.0)],
    });
    facts.jitter = Some(quiet_jitter(&[2, 3], needs.period_ns, 35_000, 0));
    let checks = checks::all(&facts, &needs);
    let not_passed: Vec<&Check> = checks.iter().filter(|c| c.status != Status::Pass).collect();
    assert!(not_passed.is_empty(), "{not_passed:#?}");
    assert!(checks::ready(&checks));
    assert_eq!(checks.len(), 13);
    // Isolated cores are allowed although not in this process's affinity (0, 1).
    assert!(
        find(&checks, "placement")
            .value
            .contains("filter 3 (FIFO 70)")
    );
    assert!(find(&checks, "preemption").value.contains("PREEMPT_RT"));
    let text = super::render("onboard.toml", &t.root, &needs, &checks);
    assert!(
        text.contains("Ready: nothing keeps a run from meeting its deadline (0 warnings)"),
        "{text}"
    );
    assert!(!text.contains("fix:"), "{text}");
}

/// What this VM shows: PREEMPT_DYNAMIC built with CONFIG_PREEMPT_NONE, nothing isolated, no
/// nohz_full, the default RT throttle, haltpoll idle, no cpufreq, steal, and a wake-up later
/// than the period.
fn this_vm_tree() -> Tree {
    let t = Tree::new("vm");
    t.file("/proc/version", "Linux version 6.18.44-fc (gcc 16.2.0) #1 SMP PREEMPT_DYNAMIC @0\n")
        .file("/proc/sys/kernel/version", "#1 SMP PREEMPT_DYNAMIC @0\n")
        .file("/proc/cmdline", "console=ttyS0 quiet cpuidle_haltpoll.force=1 haltpoll.guest_halt_poll_ns=0\n")
        .config("CONFIG_PREEMPT_BUILD=y\nCONFIG_PREEMPT_NONE=y\n# CONFIG_PREEMPT_VOLUNTARY is not set\n# CONFIG_PREEMPT is not set\nCONFIG_PREEMPT_DYNAMIC=y\nCONFIG_HZ=250\n")
        .file("/sys/devices/system/cpu/online", "0-1\n")
        .file("/sys/devices/system/cpu/isolated", "\n")
        .file("/proc/sys/kernel/sched_rt_runtime_us", "950000\n")
        .file("/proc/sys/kernel/sched_rt_period_us", "1000000\n")
        .file("/proc/self/status", ALL_CAPS)
        .file("/proc/swaps", NO_SWAP)
        .file("/sys/devices/system/cpu/cpuidle/current_driver", "haltpoll\n")
        .file("/dev/cpu_dma_latency", "");
    for core in [0, 1] {
        t.idle(core, &[("POLL", 0, false), ("haltpoll idle", 1, false)]);
    }
    t
}

#[test]
fn this_vm_names_its_real_findings_and_is_not_ready() {
    let t = this_vm_tree();
    let needs = Needs::of(&Scenario::default());
    let mut facts = t.facts(&needs, roomy_live());
    facts.steal = Some(Steal {
        seconds: 2.0,
        per_core_ms: vec![(0, 0.0), (1, 10.0)],
    });
    facts.jitter = Some(quiet_jitter(&[0, 1], needs.period_ns, 1_235_000, 3));
    let checks = checks::all(&facts, &needs);
    let status = |name: &str| find(&checks, name).status;
    let preemption = find(&checks, "preemption");
    assert_eq!(preemption.status, Status::Warn);
    assert!(
        preemption.value.contains("no preemption (none)"),
        "{}",
        preemption.value
    );
    assert!(
        preemption.value.contains("CONFIG_PREEMPT_NONE=y"),
        "{}",
        preemption.value
    );
    assert!(
        preemption.fix.contains("preempt=full"),
        "{}",
        preemption.fix
    );
    let throttling = find(&checks, "RT throttling");
    assert_eq!(throttling.status, Status::Warn);
    assert!(throttling.value.contains("950000"), "{}", throttling.value);
    let idle = find(&checks, "idle states");
    assert_eq!(idle.status, Status::Warn);
    assert!(idle.value.contains("haltpoll"), "{}", idle.value);
    assert!(idle.fix.contains("hold_cpu_dma_latency"), "{}", idle.fix);
    assert_eq!(status("isolated cores"), Status::Warn);
    assert!(
        find(&checks, "isolated cores")
            .fix
            .contains("keep one for the system")
    );
    let nohz = find(&checks, "nohz_full");
    assert_eq!(nohz.status, Status::Warn);
    assert!(nohz.value.contains("250 Hz"), "{}", nohz.value);
    assert_eq!(status("CPU frequency"), Status::Pass);
    assert!(find(&checks, "CPU frequency").value.contains("no cpufreq"));
    assert_eq!(status("steal"), Status::Warn);
    let jitter = find(&checks, "wake-up jitter");
    assert_eq!(jitter.status, Status::Fail);
    assert!(jitter.value.contains("max 1235 us"), "{}", jitter.value);
    for passing in [
        "placement",
        "SCHED_FIFO",
        "memory locking",
        "/dev/shm",
        "swap",
    ] {
        assert_eq!(
            status(passing),
            Status::Pass,
            "{passing}: {:?}",
            find(&checks, passing)
        );
    }
    assert!(!checks::ready(&checks));
    let text = super::render("the default scenario", Path::new("/"), &needs, &checks);
    assert!(
        text.contains("Not ready: 1 check fails (6 warnings); exit status 1."),
        "{text}"
    );
    assert!(text.contains("fix: boot with preempt=full"), "{text}");
}

#[test]
fn an_unprivileged_user_without_limits_cannot_get_fifo_or_lock_memory() {
    let t = this_vm_tree();
    t.file("/proc/self/status", NO_CAPS);
    let needs = Needs::of(&Scenario::default());
    let live = Live {
        memlock_bytes: Some(Limit {
            soft: Some(8 << 20),
            hard: Some(8 << 20),
        }),
        rtprio: Some(Limit {
            soft: Some(0),
            hard: Some(0),
        }),
        cpu_dma_latency_writable: false,
        ..roomy_live()
    };
    let checks = checks::all(&t.facts(&needs, live.clone()), &needs);
    let fifo = find(&checks, "SCHED_FIFO");
    assert_eq!(fifo.status, Status::Fail);
    assert!(
        fifo.value.contains("RLIMIT_RTPRIO 0") && fifo.value.contains("uid 1000"),
        "{}",
        fifo.value
    );
    assert!(fifo.fix.contains("LimitRTPRIO=99"), "{}", fifo.fix);
    let lock = find(&checks, "memory locking");
    assert_eq!(lock.status, Status::Fail);
    assert!(
        lock.value.contains("RLIMIT_MEMLOCK 8 MiB"),
        "{}",
        lock.value
    );
    assert!(lock.fix.contains("LimitMEMLOCK=infinity"), "{}", lock.fix);
    assert!(!checks::ready(&checks));
    // RLIMIT_RTPRIO up to the scenario's highest priority is enough without the capability.
    let enough = Live {
        rtprio: Some(Limit {
            soft: Some(80),
            hard: Some(99),
        }),
        ..live
    };
    let checks = checks::all(&t.facts(&needs, enough), &needs);
    assert_eq!(find(&checks, "SCHED_FIFO").status, Status::Pass);
    // With swap on and memory that cannot be locked, swap warns.
    t.file(
        "/proc/swaps",
        &format!("{NO_SWAP}/swapfile  file  1048572  0  -2\n"),
    );
    let checks = checks::all(&t.facts(&needs, live_without_lock()), &needs);
    let swap = find(&checks, "swap");
    assert_eq!(swap.status, Status::Warn);
    assert!(swap.value.contains("/swapfile"), "{}", swap.value);
}

fn live_without_lock() -> Live {
    Live {
        memlock_bytes: Some(Limit {
            soft: Some(64 << 10),
            hard: Some(64 << 10),
        }),
        ..roomy_live()
    }
}

#[test]
fn a_busy_poller_under_rt_throttling_fails() {
    let t = this_vm_tree();
    let needs = Needs::of(&scenario(&[
        "pipeline.filter={ core = 1, fifo_priority = 70, busy_poll = true }",
        "pipeline.attitude={ core = 0, fifo_priority = 65 }",
    ]));
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    let throttling = find(&checks, "RT throttling");
    assert_eq!(throttling.status, Status::Fail);
    assert!(
        throttling.value.contains("filter busy-poll"),
        "{}",
        throttling.value
    );
    assert!(throttling.value.contains("50 ms"), "{}", throttling.value);
    assert!(
        throttling.fix.contains("sched_rt_runtime_us=-1"),
        "{}",
        throttling.fix
    );
}

#[test]
fn a_small_dev_shm_fails_and_a_tight_one_warns() {
    let t = this_vm_tree();
    let needs = Needs::of(&Scenario::default());
    let with_shm = |available_bytes: u64| Live {
        shm: Some(Space {
            total_bytes: 64 << 20,
            available_bytes,
        }),
        ..roomy_live()
    };
    let checks = checks::all(&t.facts(&needs, with_shm(64 << 20)), &needs);
    let shm = find(&checks, "/dev/shm");
    assert_eq!(shm.status, Status::Fail, "{shm:?}");
    assert!(
        shm.value.contains("64 MiB free") && shm.value.contains("a run takes ~82 MiB"),
        "{}",
        shm.value
    );
    let checks = checks::all(&t.facts(&needs, with_shm(needs.shm_bytes * 3 / 2)), &needs);
    assert_eq!(find(&checks, "/dev/shm").status, Status::Warn);
    let unmounted = Live {
        shm: None,
        ..roomy_live()
    };
    let checks = checks::all(&t.facts(&needs, unmounted), &needs);
    assert!(find(&checks, "/dev/shm").value.contains("not mounted"));
}

#[test]
fn a_core_that_is_not_there_fails_the_placement() {
    let t = this_vm_tree();
    let needs = Needs::of(&scenario(&[
        "pipeline.filter={ core = 7, fifo_priority = 70 }",
    ]));
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    let placement = find(&checks, "placement");
    assert_eq!(placement.status, Status::Fail);
    assert!(
        placement
            .value
            .contains("filter on core 7, which is not online (online: 0-1)"),
        "{}",
        placement.value
    );
    // Online but outside this process's affinity and not isolated.
    let narrow = Live {
        affinity: vec![0],
        ..roomy_live()
    };
    let needs = Needs::of(&Scenario::default());
    let checks = checks::all(&t.facts(&needs, narrow), &needs);
    assert!(
        find(&checks, "placement")
            .value
            .contains("may not use (allowed: 0)")
    );
}

#[test]
fn the_preemption_model_is_found_wherever_the_kernel_says_it() {
    let model = |t: &Tree| preemption_model(&gather_files(&t.root, &[])).0;
    let t = Tree::new("preempt-debugfs");
    t.file("/proc/sys/kernel/version", "#1 SMP PREEMPT_DYNAMIC\n")
        .file(
            "/sys/kernel/debug/sched/preempt",
            "none voluntary (full) lazy\n",
        )
        .file("/proc/cmdline", "preempt=none\n");
    assert_eq!(
        model(&t),
        Some(Preemption::Full),
        "debugfs is the live truth"
    );
    let t = Tree::new("preempt-cmdline");
    t.file("/proc/sys/kernel/version", "#1 SMP PREEMPT_DYNAMIC\n")
        .file("/proc/cmdline", "quiet preempt=full\n")
        .config("CONFIG_PREEMPT_VOLUNTARY=y\nCONFIG_PREEMPT_DYNAMIC=y\n");
    assert_eq!(model(&t), Some(Preemption::Full));
    let t = Tree::new("preempt-default");
    t.file("/proc/sys/kernel/version", "#1 SMP PREEMPT_DYNAMIC\n")
        .config("CONFIG_PREEMPT_VOLUNTARY=y\nCONFIG_PREEMPT_DYNAMIC=y\n");
    assert_eq!(model(&t), Some(Preemption::Voluntary));
    let t = Tree::new("preempt-static");
    t.file("/proc/sys/kernel/version", "#1 SMP PREEMPT Tue Jan 1\n");
    assert_eq!(model(&t), Some(Preemption::Full));
    let t = Tree::new("preempt-rt-uname");
    t.file(
        "/proc/version",
        "Linux version 6.1.0-rt-amd64 #1 SMP PREEMPT_RT Debian\n",
    );
    assert_eq!(model(&t), Some(Preemption::Rt));
    let t = Tree::new("preempt-plain");
    t.file("/proc/sys/kernel/version", "#1 SMP Tue Jan 1\n");
    assert_eq!(model(&t), Some(Preemption::Voluntary));
    let t = Tree::new("preempt-dynamic-unknown");
    t.file("/proc/sys/kernel/version", "#1 SMP PREEMPT_DYNAMIC\n");
    let (m, how) = preemption_model(&gather_files(&t.root, &[]));
    assert_eq!(m, None);
    assert!(how.contains("neither"), "{how}");
    let check = checks::preemption(&gather_files(&t.root, &[]));
    assert_eq!(check.status, Status::Warn);
    assert!(check.value.starts_with("unknown"), "{}", check.value);
}

#[test]
fn deep_idle_states_fail_at_the_period_and_a_hold_covers_them() {
    let t = Tree::new("idle");
    t.file(
        "/sys/devices/system/cpu/cpuidle/current_driver",
        "intel_idle\n",
    )
    .file("/sys/devices/system/cpu/online", "0-1\n");
    for core in [0, 1] {
        t.idle(
            core,
            &[("POLL", 0, false), ("C1", 2, false), ("C10", 1200, false)],
        );
    }
    let needs = Needs::of(&Scenario::default());
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    let idle = find(&checks, "idle states");
    assert_eq!(idle.status, Status::Fail);
    assert!(
        idle.value.contains("waking from C10 takes 1200 us"),
        "{}",
        idle.value
    );
    // Disabled, the deepest left is C1 (2 us): passes.
    for core in [0, 1] {
        t.idle(
            core,
            &[("POLL", 0, false), ("C1", 2, false), ("C10", 1200, true)],
        );
    }
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    assert_eq!(find(&checks, "idle states").status, Status::Pass);
    // A scenario that holds /dev/cpu_dma_latency passes where it may write it, warns where not.
    for core in [0, 1] {
        t.idle(
            core,
            &[("POLL", 0, false), ("C1", 2, false), ("C10", 1200, false)],
        );
    }
    let holding = Needs::of(&scenario(&["pipeline.hold_cpu_dma_latency=true"]));
    let checks = checks::all(&t.facts(&holding, roomy_live()), &holding);
    assert_eq!(find(&checks, "idle states").status, Status::Pass);
    let unwritable = Live {
        cpu_dma_latency_writable: false,
        ..roomy_live()
    };
    let checks = checks::all(&t.facts(&holding, unwritable), &holding);
    let idle = find(&checks, "idle states");
    assert_eq!(idle.status, Status::Warn);
    assert!(idle.value.contains("missing (no PM QoS)"), "{}", idle.value);
}

#[test]
fn a_powersave_governor_warns() {
    let t = rt_ready_tree();
    t.governor(3, "powersave");
    let needs = Needs::of(&onboard_scenario());
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    let freq = find(&checks, "CPU frequency");
    assert_eq!(freq.status, Status::Warn);
    assert!(freq.value.contains("core 3 powersave"), "{}", freq.value);
    // Warnings alone leave the machine ready.
    assert!(checks::ready(&checks));
}

#[test]
fn half_a_period_of_jitter_warns() {
    let t = rt_ready_tree();
    let needs = Needs::of(&onboard_scenario());
    let mut facts = t.facts(&needs, roomy_live());
    facts.jitter = Some(quiet_jitter(&[2, 3], needs.period_ns, 600_000, 0));
    assert_eq!(checks::jitter(&facts).status, Status::Warn);
    facts.jitter = Some(quiet_jitter(&[2, 3], needs.period_ns, 1_000_001, 1));
    assert_eq!(checks::jitter(&facts).status, Status::Fail);
}

#[test]
fn the_json_names_every_check_with_its_status() {
    let t = this_vm_tree();
    let needs = Needs::of(&Scenario::default());
    let checks = checks::all(&t.facts(&needs, roomy_live()), &needs);
    let json = serde_json::to_value(&checks).unwrap();
    let first = &json[0];
    assert_eq!(first["name"], "placement");
    assert_eq!(first["status"], "pass");
    let statuses: Vec<&str> = json
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["status"].as_str().unwrap())
        .collect();
    assert!(statuses.contains(&"warn"), "{statuses:?}");
    assert_eq!(
        statuses.len(),
        11,
        "no measurements: no steal or jitter check"
    );
}
