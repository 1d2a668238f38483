//! Lockstep paced by completion (`pipeline::credits`): load only slows a lockstep run. At
//! five times real time, beside a second, real-time run on the same two cores and a CPU hog
//! on each core, a lockstep run loses nothing anywhere (flight processes and recorder) and
//! its estimates are bit for bit the offline run's. One attempt, no retry: the run is
//! deterministic or the test fails.

use dimu_integration_tests::*;
use serde_json::Value;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(180);

/// A thread spinning on each core until dropped (normal priority: it starves what runs
/// there at normal priority, the recorder and the launchers, and shares nothing else).
struct Hog {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl Hog {
    fn on_every_core() -> Hog {
        let stop = Arc::new(AtomicBool::new(false));
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..cores)
            .map(|_| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut spins = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        spins = std::hint::black_box(spins.wrapping_add(1));
                    }
                    spins
                })
            })
            .collect();
        Hog { stop, threads }
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[test]
fn a_loaded_lockstep_run_is_bit_for_bit_the_offline_run_recorder_included() {
    // Brings `dimu` up to date (a cargo build) before anything loads the machine.
    dimu_exe();
    // The load: a real-time run on the same cores at the same priorities, long enough to
    // outlast the lockstep run (60 s in real time); stopped with SIGTERM once that is done.
    let load_dir = fresh_dir("lockstep_load");
    let (load_scenario, _) = write_scenario(&load_dir, &["run.duration_s=60", "run.seed=3"]);
    let load = start_run(&load_scenario, &load_dir.join("run"));
    assert!(
        wait_for_file(
            &load_dir.join("run/processes.json"),
            Duration::from_secs(30)
        ),
        "the loading run did not start"
    );

    let _hog = Hog::on_every_core();
    let dir = fresh_dir("lockstep_loaded");
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=5",
            "pipeline.time_scale=5",
            "pipeline.lockstep=true",
        ],
    );
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(load.id() as libc::pid_t, libc::SIGTERM) };
    let load_output = wait_with_limit(load, Duration::from_secs(60));
    assert!(
        output.status.success(),
        "the lockstep run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["ending"], "completed", "{summary}");
    assert_eq!(summary["flight_samples_lost"], 0, "{summary}");
    assert_eq!(summary["late_motor_commands"], 0, "{summary}");
    assert_eq!(summary["recorder_messages_lost"], 0, "{summary}");
    let topics = summary["recorder"]["topics"]
        .as_object()
        .expect("the recorder's topics");
    for (topic, t) in topics {
        assert_eq!(
            (&t["recorded"], &t["lost"], &t["dropped"]),
            (&Value::from(5_001), &Value::from(0), &Value::from(0)),
            "{topic}: the recorder lost or dropped messages of a lockstep run"
        );
    }
    assert_eq!(summary["any_sample_dropped"], false, "{summary}");
    assert_eq!(
        summary["identical_to_offline"], true,
        "a loaded lockstep run differs from the offline run"
    );
    // The load was real: the other run was still going when this one ended.
    let load_summary = read_json(&load_dir.join("run/summary.json"));
    assert_ne!(
        load_summary["ending"],
        "completed",
        "the loading run ended before the lockstep run: {}",
        String::from_utf8_lossy(&load_output.stderr)
    );
    let lockstep_log =
        std::fs::read_to_string(out.join("logs/sim.log")).expect("the sim's log of the run");
    assert!(
        !lockstep_log.contains("no longer lockstep"),
        "the sim gave up waiting for a credit: {lockstep_log}"
    );
}
