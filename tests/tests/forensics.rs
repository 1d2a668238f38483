//! Per-miss forensics on a real run: every flight process writes its hop records, the
//! report counts the misses by first cause and the causes add up to the total, and the probe
//! alongside reports the bare platform's floor. A sped-up run (a 250 us deadline) so that
//! this shared machine misses some; the assertions hold with none as well.

use dimu_integration_tests::*;
use std::time::Duration;

#[test]
fn a_run_reports_its_misses_by_cause_and_the_causes_add_up() {
    let dir = fresh_dir("forensics");
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=3",
            "pipeline.time_scale=4",
            "pipeline.probe=true",
        ],
    );
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), Duration::from_secs(120));
    assert!(
        output.status.success(),
        "dimu run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = read_json(&out.join("summary.json"));
    let total = summary["filter_deadline_misses"].as_u64().expect("misses");
    let by_cause = &summary["misses_by_cause"];
    assert_eq!(by_cause["misses"].as_u64(), Some(total));
    let sum = |key: &str| -> u64 {
        by_cause[key]
            .as_object()
            .expect(key)
            .values()
            .map(|n| n.as_u64().unwrap())
            .sum()
    };
    assert_eq!(sum("by_cause"), total, "{by_cause}");
    assert_eq!(sum("by_process"), total, "{by_cause}");
    for process in ["sim", "acquisition", "motor", "filter", "attitude"] {
        let file = out.join(format!("forensics/{process}.bin"));
        assert!(file.exists(), "{} missing", file.display());
    }
    // Every miss was recorded (the ring holds the whole run): none is unrecorded.
    assert!(
        by_cause["by_cause"].get("unrecorded").is_none(),
        "{by_cause}"
    );
    // The worst misses are kept whole, at most the number the file states; every one is
    // counted above, and the file says how many it left out.
    let misses = read_json(&out.join("forensics/misses.json"));
    let most = misses["misses_kept_at_most"].as_u64().expect("the bound");
    let kept = misses["misses"].as_array().map_or(0, Vec::len) as u64;
    assert_eq!(kept, total.min(most));
    assert_eq!(misses["misses_left_out"].as_u64(), Some(total - kept));
    let svg = out.join("forensics_timeline.svg");
    assert_eq!(svg.exists(), total > 0);
    // The probe ran on both of the scenario's cores, for the length of the run.
    let probe = &summary["probe"];
    let cores: Vec<u64> = probe["cores"]
        .as_array()
        .expect("probe cores")
        .iter()
        .map(|c| c["core"].as_u64().unwrap())
        .collect();
    assert_eq!(cores, vec![0, 1]);
    let wakeups = probe["cores"][0]["wakeups"].as_u64().unwrap();
    // At least the run's 3000 periods of 250 us (it also covers the start and the end).
    assert!(wakeups >= 3_000, "{probe}");
    assert!(probe["late_by_more_than_one_period"].is_u64());
}
