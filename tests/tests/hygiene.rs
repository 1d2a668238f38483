//! The launcher's hygiene, through the real `dimu run`: a placement on a core that is not
//! there is refused before anything starts; after the launcher is killed with SIGKILL its
//! processes go, what it left in /dev/shm is not writable by others and is removed by the
//! next start; and a run's summary carries every process's setup and the doctor's checks.

use dimu_integration_tests::*;
use dimu_runtime::ipc::ServiceNames;
use std::os::unix::fs::PermissionsExt;
use std::time::{Duration, Instant};

const LIMIT: Duration = Duration::from_secs(120);

#[test]
fn a_core_that_is_not_there_is_refused_before_anything_starts() {
    let dir = fresh_dir("core-1000");
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=1",
            "pipeline.filter={ core = 1000, fifo_priority = 70 }",
        ],
    );
    let out = dir.join("run");
    let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "the run started: {stderr}");
    assert!(
        stderr.contains("filter is placed on core 1000") && stderr.contains("allowed: "),
        "{stderr}"
    );
    assert!(!out.exists(), "the run's folder was created");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 28: a second run whose live view and telemetry would take the ports of a first
/// (here held by the test) is refused before it starts, naming the setting and the port;
/// before, its sidecars died with "Address already in use" and it reported success.
#[test]
fn a_port_in_use_is_refused_before_anything_starts() {
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = held.local_addr().unwrap().port();
    for (setting, named) in [
        (
            format!("pipeline.live_view_port={port}"),
            "pipeline.live_view_port",
        ),
        (
            format!("telemetry={{ enabled = true, listen = [\"tcp/127.0.0.1:{port}\"] }}"),
            "telemetry.listen",
        ),
    ] {
        let dir = fresh_dir("port-in-use");
        let (scenario, _) = write_scenario(&dir, &["run.duration_s=1", &setting]);
        let out = dir.join("run");
        let output = wait_with_limit(start_run(&scenario, &out), LIMIT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "the run started: {stderr}");
        assert!(
            stderr.contains(named) && stderr.contains(&format!("127.0.0.1:{port} is in use")),
            "{stderr}"
        );
        assert!(!out.exists(), "the run's folder was created");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// The files in /dev/shm of the run owned by launcher `pid` (its file prefix ends in
/// `p<pid>_`), with their modes.
fn shm_files_of(prefix: &str) -> Vec<(String, u32)> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| {
            let mode = e.metadata().map(|m| m.permissions().mode()).unwrap_or(0);
            (e.file_name().to_string_lossy().into_owned(), mode)
        })
        .collect()
}

#[test]
fn a_killed_launchers_leftovers_go_at_the_next_start() {
    let dir = fresh_dir("sigkill-launcher");
    let (scenario, _) = write_scenario(&dir, &["run.duration_s=50", "pipeline.time_scale=5"]);
    let out = dir.join("run");
    let mut child = start_run(&scenario, &out);
    assert!(
        wait_for_file(&out.join("processes.json"), Duration::from_secs(30)),
        "the run did not start"
    );
    std::thread::sleep(Duration::from_secs(2));
    let ipc = read_json(&out.join("ipc.json"));
    let names = ServiceNames::new(ipc["prefix"].as_str().expect("prefix")).unwrap();
    assert_eq!(names.owner_pid(), Some(child.id()), "{ipc}");
    let prefix = names.file_prefix();
    // While it runs, nothing of it is writable by group or others.
    let running = shm_files_of(&prefix);
    assert!(!running.is_empty(), "no files of the run in /dev/shm");
    let open: Vec<_> = running
        .iter()
        .filter(|(_, mode)| mode & 0o077 != 0)
        .collect();
    assert!(open.is_empty(), "readable or writable by others: {open:?}");

    let pids = process_pids(&out);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let started = Instant::now();
    while pids.iter().any(|(_, pid)| process_alive(*pid)) {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "processes outlived their killed launcher: {pids:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let left = shm_files_of(&prefix);
    assert!(
        !left.is_empty(),
        "nothing left to sweep: iceoryx2 now removes its node counter itself?"
    );

    // The next start removes them.
    let next_dir = fresh_dir("sigkill-next");
    let (next, _) = write_scenario(
        &next_dir,
        &[
            "run.duration_s=2",
            "pipeline.time_scale=2",
            "pipeline.lockstep=true",
        ],
    );
    let next_out = next_dir.join("run");
    let output = wait_with_limit(start_run(&next, &next_out), LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&format!("(pid {}) is gone", child.id())),
        "{stderr}"
    );
    assert_eq!(
        shm_files_of(&prefix),
        vec![],
        "the dead run's files are still there"
    );

    // Its summary has every process's setup and this machine's checks.
    let summary = read_json(&next_out.join("summary.json"));
    let setup = summary["process_setup"].as_array().expect("process_setup");
    let mut processes: Vec<&str> = setup
        .iter()
        .map(|s| s["process"].as_str().unwrap())
        .collect();
    processes.sort_unstable();
    assert_eq!(
        processes,
        [
            "acquisition",
            "attitude",
            "filter",
            "motor",
            "recorder",
            "sim"
        ]
    );
    assert!(summary["warnings"].is_array(), "{summary}");
    let checks = summary["doctor"]["checks"]
        .as_array()
        .expect("doctor checks");
    assert!(
        checks.iter().any(|c| c["name"] == "preemption"),
        "{:?}",
        summary["doctor"]
    );
    assert_eq!(summary["doctor"]["measured"], false);
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&next_dir).unwrap();
}

/// Under systemd (`Type=notify`, `WatchdogSec=`): the launcher says READY=1 once every
/// process is up, feeds the watchdog, and says STOPPING=1 at the end, each a datagram to
/// the socket in `$NOTIFY_SOCKET` (here one the test binds).
#[test]
fn the_launcher_notifies_systemd() {
    use std::os::unix::net::UnixDatagram;
    let dir = fresh_dir("sd-notify");
    let socket_path = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (scenario, _) = write_scenario(
        &dir,
        &[
            "run.duration_s=2",
            "pipeline.time_scale=2",
            "pipeline.lockstep=true",
        ],
    );
    let out = dir.join("run");
    let child = std::process::Command::new(dimu_exe())
        .arg("run")
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .env("NOTIFY_SOCKET", &socket_path)
        // A ping due every 10 ms.
        .env("WATCHDOG_USEC", "20000")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let reader = std::thread::spawn(move || {
        let mut messages = Vec::new();
        let started = Instant::now();
        let mut buf = [0u8; 512];
        while started.elapsed() < LIMIT {
            if let Ok(n) = socket.recv(&mut buf) {
                let message = String::from_utf8_lossy(&buf[..n]).into_owned();
                let stopping = message == "STOPPING=1";
                messages.push(message);
                if stopping {
                    break;
                }
            }
        }
        messages
    });
    let output = wait_with_limit(child, LIMIT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let messages = reader.join().unwrap();
    let ready: Vec<usize> = (0..messages.len())
        .filter(|&i| messages[i].starts_with("READY=1\n"))
        .collect();
    assert_eq!(ready.len(), 1, "{messages:?}");
    assert_eq!(messages.last().map(String::as_str), Some("STOPPING=1"));
    // Withheld only for a 10 ms interval with a deadline miss (unit-tested in sd_notify).
    assert!(
        messages[ready[0]..].iter().any(|m| m == "WATCHDOG=1"),
        "no watchdog ping while running: {messages:?}"
    );
    for m in &messages {
        assert!(
            m == "WATCHDOG=1" || m == "STOPPING=1" || m.starts_with("READY=1\nSTATUS=running"),
            "unexpected notification {m:?}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Output into a pipe whose reader has gone (`dimu graph | head -c 10`) ends the command by
/// SIGPIPE, as it ends `cat`, not by a panic with a backtrace (exit 101).
#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    use std::os::fd::FromRawFd;
    use std::os::unix::process::ExitStatusExt;
    let mut fds = [0; 2];
    // SAFETY: pipe(2) fills `fds`; the read end is closed at once, so that any write fails.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    unsafe { libc::close(fds[0]) };
    // SAFETY: `fds[1]` is the pipe's write end, owned from here on by the child's stdout.
    let stdout = unsafe { std::process::Stdio::from_raw_fd(fds[1]) };
    let output = std::process::Command::new(dimu_exe())
        .arg("graph")
        .stdout(stdout)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("running dimu graph");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {stderr}",
        output.status
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// `dimu campaign --out DIR` makes DIR, however deep, whichever runs `--only` chooses (here
/// no pipeline run, one offline device run): every table lands in it.
#[test]
fn a_campaign_makes_its_folder() {
    let out = fresh_dir("campaign-out").join("not/yet/there");
    let output = std::process::Command::new(dimu_exe())
        .args([
            "campaign",
            "--only",
            "imu_a bias_step",
            "--duration-s",
            "12",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("running dimu campaign");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    for table in [
        "campaign.txt",
        "campaign.json",
        "devices.txt",
        "devices.json",
    ] {
        assert!(
            out.join(table).is_file(),
            "{table} not in {}",
            out.display()
        );
    }
}

/// Issue 28: another local user can neither read a run nor poke it. Run as root, the test
/// takes uid 65534 (`nobody`) for the other user: `dimu inject` is refused with "permission
/// denied" and the run's owner, and none of the run's files (folder, /dev/shm) is readable
/// to it. Skipped, with a note, where the test cannot change uid.
#[test]
fn another_user_can_neither_read_nor_inject_into_a_run() {
    use std::os::unix::process::CommandExt;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: taking another uid needs root");
        return;
    }
    const NOBODY: u32 = 65534;
    let as_nobody = |program: &str| {
        let mut command = std::process::Command::new(program);
        command.uid(NOBODY).gid(NOBODY);
        command
    };
    let dir = fresh_dir("another-user");
    let (scenario, _) = write_scenario(&dir, &["run.duration_s=30", "pipeline.time_scale=5"]);
    let out = dir.join("run");
    let child = start_run(&scenario, &out);
    assert!(
        wait_for_file(&out.join("processes.json"), Duration::from_secs(30)),
        "the run did not start"
    );
    let inject = as_nobody(dimu_exe().to_str().unwrap())
        .arg("inject")
        .arg(&out)
        .arg("process=filter")
        .arg("kind=crash")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&inject.stderr);
    assert!(!inject.status.success(), "{stderr}");
    assert!(
        stderr.contains("permission denied: the run in") && stderr.contains("belongs to root"),
        "{stderr}"
    );
    let readable = |args: &[&str]| {
        let found = as_nobody("find")
            .args(args)
            .arg("-readable")
            .output()
            .unwrap();
        String::from_utf8_lossy(&found.stdout).into_owned()
    };
    assert_eq!(
        readable(&[out.to_str().unwrap()]),
        "",
        "run files readable by nobody"
    );
    let ipc = read_json(&out.join("ipc.json"));
    let ipc_dir = ipc["ipc_dir"].as_str().expect("the run's IPC folder");
    assert_eq!(
        readable(&[ipc_dir]),
        "",
        "the run's IPC folder readable by nobody"
    );
    let prefix = ServiceNames::new(ipc["prefix"].as_str().unwrap())
        .unwrap()
        .file_prefix();
    assert!(
        !shm_files_of(&prefix).is_empty(),
        "the run has files in /dev/shm"
    );
    let pattern = format!("{prefix}*");
    assert_eq!(
        readable(&["/dev/shm", "-maxdepth", "1", "-name", &pattern]),
        "",
        "shared memory of the run readable by nobody"
    );
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let run = wait_with_limit(child, LIMIT);
    // Nothing of the refused request reached the run.
    let summary = summary_of(&out, &run);
    assert_eq!(
        summary["faults"],
        serde_json::json!([]),
        "{}",
        summary["faults"]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 28: the folder of a run's iceoryx2 files must be the run user's own, closed to
/// others. A folder open to others, or (as root) one pre-created by another uid, is refused
/// before the run starts, naming the folder and why.
#[test]
fn an_ipc_folder_another_user_could_touch_is_refused() {
    let dir = fresh_dir("ipc-dir");
    let (scenario, _) = write_scenario(&dir, &["run.duration_s=1"]);
    let ipc_dir = dir.join("ipc");
    std::fs::create_dir(&ipc_dir).unwrap();
    let mut cases = vec![(0o755, None, "has mode 755")];
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        cases.push((0o700, Some(65534), "belongs to uid 65534"));
    }
    for (mode, owner, said) in cases {
        std::fs::set_permissions(&ipc_dir, std::fs::Permissions::from_mode(mode)).unwrap();
        if let Some(uid) = owner {
            std::os::unix::fs::chown(&ipc_dir, Some(uid), Some(uid)).unwrap();
        }
        let out = dir.join("run");
        let output = std::process::Command::new(dimu_exe())
            .arg("run")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .env("DIMU_IPC_DIR", &ipc_dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "the run started: {stderr}");
        assert!(
            stderr.contains(&format!("the IPC folder {}", ipc_dir.display()))
                && stderr.contains(said),
            "{stderr}"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
