//! Starting, watching and stopping the pipeline's processes.

use super::Ending;
use super::processes::PROCESSES;
use anyhow::{Context, Result};
use dual_imu::ipc::{IpcNode, ServiceNames, TopicPublisher, TopicSubscriber, monotonic_now_ns};
use dual_imu::messages::{ControlMsg, StatusMsg, control, process_state, topic};
use dual_imu::pipeline::{ProcessArgs, pipeline_qos};
use dual_imu::scenario::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const READY_TIMEOUT: Duration = Duration::from_secs(20);
const EXIT_TIMEOUT: Duration = Duration::from_secs(5);
/// Lead time between START and sample 0, so every process is waiting when it comes.
const START_LEAD: Duration = Duration::from_millis(50);
/// Beyond the scenario's wall-clock length, how long a run may take to end.
const RUN_MARGIN: Duration = Duration::from_secs(30);

/// How a process ended, with its last heartbeat.
#[derive(Debug, Clone)]
pub struct ProcessEnd {
    pub name: &'static str,
    pub exit: String,
    pub last_status: StatusMsg,
}

struct Supervised {
    name: &'static str,
    child: Child,
    status: TopicSubscriber<StatusMsg>,
    last: StatusMsg,
    exit: Option<String>,
}

pub struct Supervisor<'n> {
    node: &'n IpcNode,
    processes: Vec<Supervised>,
    control: TopicPublisher<ControlMsg>,
    last_sample_index: u64,
    time_scale: f64,
    /// Wall-clock time the run may take before it is declared stuck.
    run_limit: Duration,
    sample_rate_hz: f64,
    bar: ProgressBar,
}

impl<'n> Supervisor<'n> {
    /// Subscribes to every process's status, then starts them all.
    pub fn new(
        node: &'n IpcNode,
        scenario: &Scenario,
        dir: &Path,
        names: &ServiceNames,
        quiet: bool,
    ) -> Result<Supervisor<'n>> {
        let qos = pipeline_qos();
        let control = TopicPublisher::new(node, topic::CONTROL, &qos)?;
        let exe = std::env::current_exe()
            .context("finding the dimu executable to start the processes")?;
        let args = ProcessArgs {
            prefix: names.prefix().to_string(),
            run_dir: dir.to_path_buf(),
        };
        let mut processes = Vec::new();
        std::fs::create_dir_all(dir.join("logs"))
            .with_context(|| format!("creating {}", dir.join("logs").display()))?;
        for name in PROCESSES {
            let status = TopicSubscriber::new(node, &format!("{}/{name}", topic::STATUS), &qos)?;
            let log_path = dir.join("logs").join(format!("{name}.log"));
            let log = std::fs::File::create(&log_path)
                .with_context(|| format!("creating {}", log_path.display()))?;
            let mut command = Command::new(&exe);
            // SAFETY: prctl only sets a flag of the new process; it is async-signal-safe.
            // If the launcher dies, even by SIGKILL, its processes get SIGTERM: no orphans.
            unsafe {
                command.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
            let child = command
                .arg0(format!("dimu-{name}"))
                .arg("process")
                .arg(name)
                .args(args.to_args())
                .stdin(Stdio::null())
                .process_group(0)
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .with_context(|| format!("starting process {name} ({})", exe.display()))?;
            processes.push(Supervised {
                name,
                child,
                status,
                last: StatusMsg::default(),
                exit: None,
            });
        }
        let pids: serde_json::Map<String, serde_json::Value> = processes
            .iter()
            .map(|p| (p.name.to_string(), p.child.id().into()))
            .collect();
        let pids_path = dir.join("processes.json");
        std::fs::write(&pids_path, serde_json::Value::Object(pids).to_string())
            .with_context(|| format!("writing {}", pids_path.display()))?;
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(scenario.sample_count() as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} samples ({elapsed})")
                .expect("valid template")
                .progress_chars("=> "),
        );
        Ok(Supervisor {
            node,
            processes,
            control,
            last_sample_index: 0,
            time_scale: scenario.pipeline.time_scale,
            run_limit: Duration::from_secs_f64(
                scenario.run.duration_s / scenario.pipeline.time_scale,
            ) + RUN_MARGIN,
            sample_rate_hz: scenario.run.sample_rate_hz,
            bar,
        })
    }

    /// Waits for every process to be ready, starts the run and watches it to its end.
    pub fn run(&mut self) -> Ending {
        let started = Instant::now();
        while !self
            .processes
            .iter()
            .all(|p| p.last.state >= process_state::READY)
        {
            if let Some(ending) = self.poll() {
                return ending;
            }
            if started.elapsed() > READY_TIMEOUT {
                let waiting: Vec<&str> = self
                    .processes
                    .iter()
                    .filter(|p| p.last.state < process_state::READY)
                    .map(|p| p.name)
                    .collect();
                return Ending::Timeout(format!(
                    "not ready after {} s: {}",
                    READY_TIMEOUT.as_secs(),
                    waiting.join(", ")
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let start_time_ns = monotonic_now_ns() + START_LEAD.as_nanos() as u64;
        if let Err(e) = self.control.publish(ControlMsg {
            command: control::START,
            start_time_ns,
            ..Default::default()
        }) {
            return Ending::Timeout(format!("could not send START: {e}"));
        }
        self.bar
            .set_message(format!("running at {}x", self.time_scale));
        let run_started = Instant::now();
        loop {
            if run_started.elapsed() > self.run_limit {
                self.bar.finish_and_clear();
                return Ending::Timeout(format!(
                    "the run did not end within {:.0} s; not finished: {}",
                    self.run_limit.as_secs_f64(),
                    self.unfinished().join(", ")
                ));
            }
            if let Some(ending) = self.poll() {
                self.bar.finish_and_clear();
                return ending;
            }
            let recorder_done = self
                .processes
                .iter()
                .any(|p| p.name == "recorder" && p.last.state == process_state::FINISHED);
            let all_done = self
                .processes
                .iter()
                .all(|p| p.last.state == process_state::FINISHED);
            if recorder_done || all_done {
                self.bar.finish_and_clear();
                return Ending::Completed;
            }
            self.bar.set_position(self.last_sample_index);
            let t = self.last_sample_index as f64 / self.sample_rate_hz;
            let misses = self.status_of("filter").map_or(0, |s| s.deadline_misses);
            self.bar
                .set_message(format!("t = {t:6.1} s, filter deadline misses {misses}"));
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn unfinished(&self) -> Vec<&'static str> {
        let open = |p: &&Supervised| p.last.state != process_state::FINISHED;
        self.processes.iter().filter(open).map(|p| p.name).collect()
    }

    fn status_of(&self, name: &str) -> Option<&StatusMsg> {
        self.processes
            .iter()
            .find(|p| p.name == name)
            .map(|p| &p.last)
    }

    /// Reads statuses and child exits; Some(ending) if the run cannot go on.
    fn poll(&mut self) -> Option<Ending> {
        if self.node.termination_requested() {
            return Some(Ending::Interrupted);
        }
        for p in &mut self.processes {
            while let Ok(Some(status)) = p.status.try_take() {
                p.last = status;
                if p.name == "sim" {
                    self.last_sample_index = status.last_sample_index;
                }
            }
            if p.exit.is_none()
                && let Ok(Some(exit)) = p.child.try_wait()
            {
                p.exit = Some(describe(exit));
                if p.last.state != process_state::FINISHED {
                    return Some(Ending::ProcessDied {
                        name: p.name,
                        detail: describe(exit),
                    });
                }
            }
        }
        None
    }

    /// Sends SHUTDOWN, waits for every process to leave, and escalates to SIGTERM and
    /// SIGKILL for those that do not. Returns each process's exit and last status.
    pub fn shut_down(&mut self) -> Vec<ProcessEnd> {
        let _ = self.control.publish(ControlMsg {
            command: control::SHUTDOWN,
            ..Default::default()
        });
        self.wait_for_exits(EXIT_TIMEOUT);
        for signal in [libc::SIGTERM, libc::SIGKILL] {
            let mut signalled = false;
            for p in self.processes.iter().filter(|p| p.exit.is_none()) {
                // SAFETY: kill(2) on our own child's pid.
                unsafe { libc::kill(p.child.id() as libc::pid_t, signal) };
                signalled = true;
            }
            if signalled {
                self.wait_for_exits(EXIT_TIMEOUT);
            }
        }
        for p in &mut self.processes {
            while let Ok(Some(status)) = p.status.try_take() {
                p.last = status;
            }
        }
        let end = |p: &Supervised| ProcessEnd {
            name: p.name,
            exit: p.exit.clone().unwrap_or_else(|| "did not exit".into()),
            last_status: p.last,
        };
        self.processes.iter().map(end).collect()
    }

    fn wait_for_exits(&mut self, timeout: Duration) {
        let started = Instant::now();
        while started.elapsed() < timeout {
            let mut all = true;
            for p in &mut self.processes {
                if p.exit.is_none() {
                    match p.child.try_wait() {
                        Ok(Some(exit)) => p.exit = Some(describe(exit)),
                        _ => all = false,
                    }
                }
            }
            if all {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

fn describe(exit: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (exit.code(), exit.signal()) {
        (Some(0), _) => "exited normally".into(),
        (Some(code), _) => format!("exited with status {code}"),
        (None, Some(signal)) => format!("killed by signal {signal} ({})", signal_name(signal)),
        _ => "ended".into(),
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGSTOP => "SIGSTOP",
        _ => "signal",
    }
}
