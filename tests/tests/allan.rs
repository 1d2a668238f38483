//! `dimu allan` (issue 25): on a simulated static hour it gives the scenario's angle random
//! walk, and its overlapping Allan deviation is `allantools.oadev`'s at every tau (the
//! independent implementation on PyPI, run on the rates the command analysed).

use dimu_integration_tests::*;
use std::process::Command;

/// The check with allantools, as a Python script: every axis of both triads, at the taus
/// the command reported; prints the worst relative difference.
const ALLANTOOLS_CHECK: &str = r#"
import json, sys
import numpy as np
import allantools
out = sys.argv[1]
summary = json.load(open(out + "/allan.json"))
worst = 0.0
for a in summary["axes"]:
    rates = np.fromfile(out + "/rates_%s.f64" % a["imu"], dtype="<f8").reshape(-1, 3)
    taus = np.array([p["tau_s"] for p in a["points"]])
    ours = np.array([p["adev_rad_s"] for p in a["points"]])
    t, dev, err, n = allantools.oadev(rates[:, "xyz".index(a["axis"])], rate=1000.0,
                                       data_type="freq", taus=taus)
    if len(t) != len(taus) or not np.allclose(t, taus):
        sys.exit("allantools took other taus: %s against %s" % (t, taus))
    worst = max(worst, float(np.max(np.abs(ours / dev - 1.0))))
print(worst)
"#;

#[test]
fn a_static_hour_gives_the_scenarios_arw_and_allantools_deviation() {
    let dir = fresh_dir("allan");
    let out = dir.join("allan");
    let run = Command::new(dimu_exe())
        .args(["allan", "--json", "--write-rates", "--out"])
        .arg(&out)
        .output()
        .expect("running dimu allan");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).expect("JSON");
    let axes = summary["axes"].as_array().expect("axes");
    assert_eq!(axes.len(), 6);
    // The default scenario's 0.3 deg/sqrt(h), within 5 %, on every axis of both triads.
    for a in axes {
        let arw = a["arw_deg_sqrt_h"].as_f64().expect("an ARW fit");
        assert!((arw / 0.3 - 1.0).abs() < 0.05, "{}: {arw}", a["axis"]);
        // An hour reaches taus of 512 s (a quarter of the record at most).
        let points = a["points"].as_array().unwrap();
        assert_eq!(points.len(), 20, "{a}");
    }
    // Written as the scenario's field, ready to paste.
    let toml = summary["gyro_toml"].as_str().unwrap();
    let fitted: toml::Table = toml::from_str(toml).expect("the [gyro] fields as TOML");
    let arw = fitted["gyro"]["arw_deg_sqrt_h"].as_float().unwrap();
    assert!((arw / 0.3 - 1.0).abs() < 0.05, "{toml}");
    assert!(out.join("allan.svg").exists() && out.join("allan.csv").exists());

    let required = std::env::var_os("DIMU_REQUIRE_ALLANTOOLS").is_some();
    let check = Command::new("python3")
        .args(["-c", ALLANTOOLS_CHECK])
        .arg(&out)
        .output();
    let check = match check {
        Ok(o) if o.status.success() => o,
        Ok(o) if !required && String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!("skipped the allantools comparison: pip install allantools");
            return;
        }
        Err(e) if !required => {
            eprintln!("skipped the allantools comparison: no python3 ({e})");
            return;
        }
        Ok(o) => panic!(
            "the allantools check failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("python3: {e}"),
    };
    let worst: f64 = String::from_utf8_lossy(&check.stdout)
        .trim()
        .parse()
        .expect("the worst difference");
    assert!(worst < 0.01, "Allan deviation {worst} off allantools.oadev");
    let _ = std::fs::remove_dir_all(&dir);
}
