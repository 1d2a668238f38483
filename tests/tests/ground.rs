//! The ground link over Zenoh, on the loopback with two sessions: a sped-up lockstep run with
//! `[telemetry]` on, and `dimu-ground` listening on a private port (no scouting: tests do not
//! find each other); the estimates arrive every `rate_hz` of wall-clock time, each equal to
//! the run's own (its `estimates.csv`), and the run is what it is without telemetry. And with
//! no ground at all, the run is unchanged too.

use dimu_integration_tests::*;
use dimu_recording::csv::decimation;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// Two pipelines at once on two cores would each see the other's load: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn exclusive() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

const LIMIT: Duration = Duration::from_secs(120);
const TIME_SCALE: f64 = 5.0;
const RATE_HZ: f64 = 25.0;

/// The private key prefix and the settings of a run with telemetry connecting to `port`.
fn telemetry_settings(name: &str, port: u16) -> (String, Vec<String>) {
    let prefix = format!("dimu/it-{name}-{}", std::process::id());
    let settings = vec![
        format!("pipeline.time_scale={TIME_SCALE}"),
        "pipeline.lockstep=true".into(),
        "run.duration_s=6".into(),
        "telemetry.enabled=true".into(),
        format!("telemetry.rate_hz={RATE_HZ}"),
        format!("telemetry.key_prefix={prefix}"),
        format!("telemetry.connect=[\"tcp/127.0.0.1:{port}\"]"),
        "telemetry.listen=[]".into(),
    ];
    (prefix, settings)
}

/// `message number -> (key, field -> value)` from the ground's CSV.
fn read_ground_csv(path: &Path) -> BTreeMap<u64, (String, BTreeMap<String, String>)> {
    let text = std::fs::read_to_string(path).expect("the ground's CSV");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("message,received_s,key,field,value"));
    let mut messages: BTreeMap<u64, (String, BTreeMap<String, String>)> = BTreeMap::new();
    for line in lines {
        // No field of an estimate, attitude or health message holds a comma.
        let cells: Vec<&str> = line.splitn(5, ',').collect();
        let number: u64 = cells[0].parse().expect("message number");
        let entry = messages
            .entry(number)
            .or_insert_with(|| (cells[2].to_string(), BTreeMap::new()));
        entry.1.insert(cells[3].to_string(), cells[4].to_string());
    }
    messages
}

/// The recorder's `estimates.csv`, by the bits of its `time_s`: column name -> value.
fn read_estimates_csv(path: &Path) -> BTreeMap<u64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).expect("estimates.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let row = header
                .iter()
                .zip(&cells)
                .map(|(h, c)| (h.to_string(), c.parse::<f64>().unwrap_or(f64::NAN)))
                .collect();
            let time_s: f64 = cells[0].parse().expect("time_s");
            (time_s.to_bits(), row)
        })
        .collect()
}

#[test]
fn a_ground_station_receives_the_runs_own_estimates_at_the_configured_rate() {
    let ground = ground_exe();
    let _one = exclusive();
    let dir = fresh_dir("ground");
    let port = free_port();
    let (prefix, settings) = telemetry_settings("ground", port);
    let settings: Vec<&str> = settings.iter().map(String::as_str).collect();
    let (scenario, _) = write_scenario(&dir, &settings);
    let csv = dir.join("ground.csv");
    let mut station = Command::new(&ground)
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--key", &format!("{prefix}/**")])
        .arg("--csv")
        .arg(&csv)
        .args(["--until-end", "--duration", "60", "--no-table"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting dimu-ground");
    // Its first line comes once it listens and has subscribed.
    let mut stderr = BufReader::new(station.stderr.take().expect("stderr"));
    let mut first = String::new();
    stderr
        .read_line(&mut first)
        .expect("the ground's first line");
    assert!(first.contains("dimu ground:"), "{first}");

    let out = dir.join("run");
    let summary = summary_of_run_with_sidecar(start_run(&scenario, &out), &out, LIMIT, "telemetry");
    assert_eq!(
        summary["telemetry"]["keys"][0],
        format!("{prefix}/estimate")
    );
    assert_eq!(
        summary["identical_to_offline"], true,
        "lockstep, nothing dropped: the telemetry changes no estimate"
    );
    let status = station
        .wait()
        .expect("the ground ends after the run's last estimate");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).expect("its last lines");
    assert!(status.success(), "{rest}");
    assert!(rest.contains("the run's last sample"), "{rest}");

    let messages = read_ground_csv(&csv);
    let of_topic = |topic: &str| -> Vec<&BTreeMap<String, String>> {
        messages
            .values()
            .filter(|(key, _)| key == &format!("{prefix}/{topic}"))
            .map(|(_, fields)| fields)
            .collect()
    };
    let estimates = of_topic("estimate");
    let indices: Vec<u64> = estimates
        .iter()
        .map(|e| e["sample_index"].parse().expect("sample_index"))
        .collect();
    // Every `every`-th sample, `rate_hz` of wall-clock time at the run's speed, and the last.
    let every = decimation(1000.0 * TIME_SCALE, RATE_HZ);
    let last = summary["recorder"]["estimates"]
        .as_u64()
        .expect("estimates")
        - 1;
    let mut expected: Vec<u64> = (0..=last).step_by(every as usize).collect();
    if expected.last() != Some(&last) {
        expected.push(last);
    }
    // Nothing may be missing: the launcher starts the telemetry before the pipeline's
    // processes, so its subscriptions exist before anything is published (and its queues
    // hold 200 ms at 5x while its session opens), and the session opens connected, the ground
    // listening first (Zenoh sends nothing before the ground's subscription is known).
    assert_eq!(
        indices,
        expected,
        "{} estimates, every {every} samples",
        indices.len()
    );

    let recorded = read_estimates_csv(&out.join("estimates.csv"));
    for e in &estimates {
        let row = recorded
            .get(&e["time_s"].parse::<f64>().expect("time_s").to_bits())
            .unwrap_or_else(|| panic!("no row of estimates.csv at {} s", e["time_s"]));
        for s in &dimu_core::state::STATES {
            for (field, column) in [
                ("estimate", s.name.to_string()),
                ("sigma", format!("{}_sigma", s.name)),
            ] {
                let sent: f64 = e[&format!("states.{}.{field}", s.name)]
                    .parse()
                    .expect("a number");
                assert_eq!(
                    sent.to_bits(),
                    row[&column].to_bits(),
                    "sample {}: {column} sent {sent}, recorded {}",
                    e["sample_index"],
                    row[&column]
                );
            }
        }
    }
    // The attitude of each of those samples: the ground waits for the run's last attitude
    // after its last estimate (the attitude process answers after the filter).
    let attitudes: Vec<u64> = of_topic("attitude")
        .iter()
        .map(|a| a["sample_index"].parse().expect("sample_index"))
        .collect();
    assert_eq!(attitudes, expected, "attitudes of samples");
    let health = of_topic("health");
    assert!(!health.is_empty(), "health once a second");
    assert!(health.iter().all(
        |h| h.contains_key("filter.updated") && h.contains_key("since_start.estimates_refused")
    ));
    let latency = of_topic("latency");
    assert!(!latency.is_empty(), "latency once a second of the run");
    assert!(latency[0].contains_key("from_sample_instant.estimate.p99_us"));
}

#[test]
fn with_no_ground_station_the_run_is_unchanged() {
    let _ = ground_exe();
    let _one = exclusive();
    let dir = fresh_dir("ground-absent");
    // Nobody listens there: the telemetry retries in the background and drops what it sends.
    let (_, settings) = telemetry_settings("absent", free_port());
    let settings: Vec<&str> = settings.iter().map(String::as_str).collect();
    let (scenario, _) = write_scenario(&dir, &settings);
    let out = dir.join("run");
    let summary = summary_of_run_with_sidecar(start_run(&scenario, &out), &out, LIMIT, "telemetry");
    assert_eq!(summary["identical_to_offline"], true);
    let log = std::fs::read_to_string(out.join("logs/telemetry.log")).expect("its log");
    assert!(log.contains("stopped (SIGINT or SIGTERM)"), "{log}");
    let published: u64 = log
        .split(" published")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count of published messages: {log}"));
    assert!(published > 0, "it published into the void, dropping: {log}");
}

/// `launch/scripts/ground-certs.sh DIR`: the README's recipe, run as a user would.
fn make_certificates(dir: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/scripts/ground-certs.sh");
    let made = Command::new("bash")
        .arg(&script)
        .arg(dir)
        .output()
        .expect("running ground-certs.sh (needs openssl)");
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
}

/// `dimu-ground` over TLS, listening on `port` with `dir`'s ground certificate; returns
/// once it listens and has subscribed.
fn start_tls_ground(dir: &Path, port: u16, prefix: &str, csv: &Path) -> std::process::Child {
    let file = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let mut station = Command::new(ground_exe())
        .args(["--listen", &format!("tls/127.0.0.1:{port}")])
        .args(["--tls-ca", &file("ca.pem")])
        .args(["--tls-cert", &file("ground.pem")])
        .args(["--tls-key", &file("ground.key")])
        .args(["--key", &format!("{prefix}/**")])
        .arg("--csv")
        .arg(csv)
        .args(["--until-end", "--duration", "60", "--no-table"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting dimu-ground");
    let mut first = String::new();
    BufReader::new(station.stderr.as_mut().expect("stderr"))
        .read_line(&mut first)
        .expect("the ground's first line");
    assert!(first.contains("dimu ground:"), "{first}");
    station
}

/// Issue 28: the ground link over TLS with mutual certificates, on the loopback. A ground
/// holding a certificate of the vehicle's CA receives every decimated estimate; a ground
/// whose certificate another CA signed receives nothing (the vehicle refuses it, and it
/// refuses the vehicle), and the flight goes on unchanged.
#[test]
fn the_ground_link_over_tls_takes_only_a_ground_of_its_own_ca() {
    let _one = exclusive();
    let dir = fresh_dir("ground-tls");
    let (ours, foreign) = (dir.join("tls"), dir.join("foreign"));
    make_certificates(&ours);
    make_certificates(&foreign);
    let vehicle = |name: &str| ours.join(name).to_str().unwrap().to_string();
    for (case, ground_certs, delivered) in [("own", &ours, true), ("foreign", &foreign, false)] {
        let port = free_port();
        let (prefix, mut settings) = telemetry_settings(&format!("tls-{case}"), port);
        settings.retain(|s| !s.starts_with("telemetry.connect"));
        settings.extend([
            format!("telemetry.connect=[\"tls/127.0.0.1:{port}\"]"),
            format!("telemetry.tls.ca_certificate={}", vehicle("ca.pem")),
            format!("telemetry.tls.certificate={}", vehicle("vehicle.pem")),
            format!("telemetry.tls.private_key={}", vehicle("vehicle.key")),
        ]);
        let settings: Vec<&str> = settings.iter().map(String::as_str).collect();
        std::fs::create_dir_all(dir.join(case)).unwrap();
        let (scenario, _) = write_scenario(&dir.join(case), &settings);
        let csv = dir.join(format!("{case}.csv"));
        let started = std::time::Instant::now();
        let mut station = start_tls_ground(ground_certs, port, &prefix, &csv);
        let out = dir.join(case).join("run");
        let summary =
            summary_of_run_with_sidecar(start_run(&scenario, &out), &out, LIMIT, "telemetry");
        assert_eq!(summary["identical_to_offline"], true, "{case}");
        eprintln!(
            "{case}: the run ended {:.1} s after the ground started",
            started.elapsed().as_secs_f64()
        );
        let estimates = |csv: &Path| {
            read_ground_csv(csv)
                .values()
                .filter(|(key, _)| key == &format!("{prefix}/estimate"))
                .count()
        };
        if delivered {
            assert!(station.wait().expect("the ground ends").success());
            let every = decimation(1000.0 * TIME_SCALE, RATE_HZ) as usize;
            let samples = summary["recorder"]["estimates"].as_u64().unwrap() as usize;
            assert_eq!(estimates(&csv), samples.div_ceil(every), "{case}");
        } else {
            // It waits for a run it never hears of: stopped here (Ctrl-C), after the run.
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(station.id() as libc::pid_t, libc::SIGINT) };
            station.wait().expect("the ground ends");
            assert_eq!(estimates(&csv), 0, "a ground of another CA got estimates");
        }
    }
}
