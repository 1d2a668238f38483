//! Starting, watching and stopping the pipeline's processes.

use super::Ending;
use super::delivery::DeliveryWatch;
use super::fault_desk::{Action, FaultDesk};
use anyhow::{Context, Result};
use dimu_core::scenario::{ProcessConfig, RestartPolicy, Scenario};
use dimu_core::verdict::TopicDelivery;
use dimu_runtime::faults::schedule::scheduled;
use dimu_runtime::faults::{Detection, FaultSpec};
use dimu_runtime::graph::{ProcessId, control_topic};
use dimu_runtime::ipc::{IpcNode, ServiceNames, TopicPublisher, TopicSubscriber, monotonic_now_ns};
use dimu_runtime::messages::{ControlMsg, EstimateMsg, StatusMsg, control, process_state};
use dimu_runtime::pipeline::resume::ResumePoint;
use dimu_runtime::pipeline::status_topic;
use dimu_runtime::pipeline::{ProcessArgs, pipeline_qos};
use dimu_runtime::placement::placement;
use dimu_runtime::sd_notify::{self, WatchdogPing};
use indicatif::{ProgressBar, ProgressStyle};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const READY_TIMEOUT: Duration = Duration::from_secs(20);
const EXIT_TIMEOUT: Duration = Duration::from_secs(5);
/// Lead time between START and sample 0, so every process is waiting when it comes.
const START_LEAD: Duration = Duration::from_millis(50);
/// Beyond the scenario's wall-clock length, how long a run may take to end.
const RUN_MARGIN: Duration = Duration::from_secs(30);
/// How long a stopped run (SIGTERM, SIGINT) may take to end on its last sample once the
/// clock was told ([`control::END_RUN`]); after that it is cut short (well inside the
/// 30 s `TimeoutStopSec` of the unit `dimu deploy systemd` writes).
const STOP_GRACE: Duration = Duration::from_secs(10);
/// How a process ended, with its last heartbeat.
#[derive(Debug, Clone)]
pub struct ProcessEnd {
    pub id: ProcessId,
    pub name: &'static str,
    pub exit: String,
    pub last_status: StatusMsg,
    /// A process off the flight path (the recorder) that died mid-run and was not
    /// restarted: the run's sample when it went; the flight went on without it.
    pub left_at_sample: Option<u64>,
}

struct Supervised {
    id: ProcessId,
    name: &'static str,
    child: Child,
    status: TopicSubscriber<StatusMsg>,
    last: StatusMsg,
    exit: Option<String>,
    placement: ProcessConfig,
    restarts: u32,
    /// When a restart is due (after the backoff).
    restart_at: Option<Instant>,
    last_heard: Instant,
    /// The heartbeat was found lost and nothing was heard since.
    heartbeat_lost: bool,
    /// Restarted: its faults go out again once it is ready.
    resend_faults: bool,
    /// Off the flight path, died and not restarted: the run's sample then.
    left_at_sample: Option<u64>,
    /// Restarted and not running again yet: by when it must be
    /// ([`ProcessSpec::rejoin_patience`](dimu_runtime::graph::ProcessSpec::rejoin_patience)).
    rejoin_by: Option<Instant>,
}

/// One restart of a process, for the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Restart {
    pub process: &'static str,
    pub exit: String,
    /// Seconds into the run when the exit was seen, and when the new process started.
    pub detected_s: f64,
    pub restarted_s: f64,
    /// The estimate a restarted filter resumed from.
    pub resumed_from_sample: Option<u64>,
}

/// A command (words split at white space) to start every pipeline process through, the
/// executable and its arguments after it: `qemu-aarch64 -L /usr/aarch64-linux-gnu` lets an
/// aarch64 launcher under qemu user emulation start its processes on a machine whose
/// kernel runs no aarch64 executable itself (`launch/cross/aarch64.sh check`). Unset or
/// empty, the processes are started directly.
pub const PROCESS_RUNNER_ENV: &str = "DIMU_PROCESS_RUNNER";

/// The words of [`PROCESS_RUNNER_ENV`]'s value.
fn runner_words(value: Option<std::ffi::OsString>) -> Result<Vec<String>> {
    let Some(value) = value else {
        return Ok(Vec::new());
    };
    let value = value
        .into_string()
        .map_err(|v| anyhow::anyhow!("{PROCESS_RUNNER_ENV} is not UTF-8: {v:?}"))?;
    Ok(value.split_whitespace().map(String::from).collect())
}

/// Starts one pipeline process: `dimu process <name> --prefix .. --run-dir ..`, through
/// the runner if one is set.
struct Spawner {
    exe: PathBuf,
    runner: Vec<String>,
    args: ProcessArgs,
}

impl Spawner {
    /// The command that starts process `name`, without its `ProcessArgs`.
    fn command(&self, name: &str) -> Command {
        match self.runner.split_first() {
            None => {
                let mut command = Command::new(&self.exe);
                command.arg0(format!("dimu-{name}"));
                command
            }
            Some((program, words)) => {
                let mut command = Command::new(program);
                command.args(words).arg(&self.exe);
                command
            }
        }
    }

    fn spawn(&self, process: ProcessId, resume: Option<PathBuf>) -> Result<Child> {
        let name = process.name();
        let log_path = self.args.run_dir.join("logs").join(format!("{name}.log"));
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .with_context(|| format!("opening {}", log_path.display()))?;
        let args = ProcessArgs {
            resume,
            ..self.args.clone()
        };
        let mut command = self.command(name);
        // SAFETY: prctl only sets a flag of the new process; it is async-signal-safe.
        // If the launcher dies, even by SIGKILL, its processes get SIGTERM: no orphans.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        command
            .arg("process")
            .arg(name)
            .args(args.to_args())
            .stdin(Stdio::null())
            .process_group(0)
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| {
                let runner = if self.runner.is_empty() {
                    String::new()
                } else {
                    format!(
                        " through {PROCESS_RUNNER_ENV}=\"{}\"",
                        self.runner.join(" ")
                    )
                };
                format!("starting process {name} ({}{runner})", self.exe.display())
            })
    }
}

fn write_pids(dir: &Path, processes: &[Supervised]) -> Result<()> {
    let pids: serde_json::Map<String, serde_json::Value> = processes
        .iter()
        .map(|p| (p.name.to_string(), p.child.id().into()))
        .collect();
    let path = dir.join("processes.json");
    std::fs::write(&path, serde_json::Value::Object(pids).to_string())
        .with_context(|| format!("writing {}", path.display()))
}

pub struct Supervisor<'n> {
    node: &'n IpcNode,
    processes: Vec<Supervised>,
    control: TopicPublisher<ControlMsg>,
    spawner: Spawner,
    dir: PathBuf,
    /// Every flight topic as the launcher hears it: the verdict's deliveries, and the last
    /// estimate, kept for a restarted filter to resume from.
    delivery: DeliveryWatch,
    /// The sample time of the run's sample 0 (START's), ns.
    start_time_ns: Option<u64>,
    restarts: Vec<Restart>,
    run_started: Option<Instant>,
    last_sample_index: u64,
    time_scale: f64,
    /// One sample period of wall-clock time, ns.
    wall_period_ns: u64,
    /// The longest silence of a flight topic the verdict allows, s of sample time.
    max_silence_s: f64,
    /// Wall-clock time the run may take before it is declared stuck.
    /// How long the run may take to end; none in lockstep, which load may slow without
    /// limit (a hung process is the heartbeat watchdog's, a stuck consumer the sim's
    /// lockstep patience).
    run_limit: Option<Duration>,
    /// The scenario's run has no end of its own (`duration_s = "until_stopped"`).
    until_stopped: bool,
    /// When the run was told to end (a signal came while it ran), and at which sample.
    stopping: Option<(Instant, u64)>,
    sample_rate_hz: f64,
    /// The PWM drives the launcher stops when the motor process dies.
    hardware: dimu_core::devices::hardware::HardwareConfig,
    bar: ProgressBar,
    faults: FaultDesk,
    scheduled_faults: Vec<FaultSpec>,
    /// systemd's watchdog (`WatchdogSec=` of a `Type=notify` unit); none elsewhere.
    watchdog: Option<WatchdogPing>,
}

/// Tells systemd `state` when it started this launcher (`$NOTIFY_SOCKET`); a failure is
/// logged, never fatal.
fn tell_systemd(state: &str) {
    if let Err(e) = sd_notify::notify(state) {
        dimu_runtime::log_line!("launcher: warning: sd_notify {state:?} failed: {e}");
    }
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
        let control = TopicPublisher::new(node, control_topic::CONTROL, &qos)?;
        let spawner = Spawner {
            exe: std::env::current_exe()
                .context("finding the dimu executable to start the processes")?,
            runner: runner_words(std::env::var_os(PROCESS_RUNNER_ENV))?,
            args: ProcessArgs {
                prefix: names.prefix().to_string(),
                run_dir: dir.to_path_buf(),
                resume: None,
                ipc_dir: Some(names.ipc_dir().to_path_buf()),
            },
        };
        std::fs::create_dir_all(dir.join("logs"))
            .with_context(|| format!("creating {}", dir.join("logs").display()))?;
        let mut processes = Vec::new();
        for id in ProcessId::ALL {
            let status = TopicSubscriber::new(node, &status_topic(id), &qos)?;
            processes.push(Supervised {
                id,
                name: id.name(),
                child: spawner.spawn(id, None)?,
                status,
                last: StatusMsg::default(),
                exit: None,
                placement: placement(scenario, id),
                restarts: 0,
                restart_at: None,
                last_heard: Instant::now(),
                heartbeat_lost: false,
                resend_faults: false,
                left_at_sample: None,
                rejoin_by: None,
            });
        }
        write_pids(dir, &processes)?;
        let cores = processes.iter().map(|p| (p.id, p.placement.core)).collect();
        let faults = FaultDesk::new(node, scenario.timing(), cores)?;
        let delivery = DeliveryWatch::new(node)?;
        let bar = if quiet {
            ProgressBar::hidden()
        } else if scenario.run.until_stopped() {
            ProgressBar::no_length()
        } else {
            ProgressBar::new(scenario.sample_count() as u64)
        };
        let template = if scenario.run.until_stopped() {
            "{msg} {pos} samples ({elapsed}, until stopped: Ctrl-C or SIGTERM)"
        } else {
            "{msg} [{bar:30}] {pos}/{len} samples ({elapsed})"
        };
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        Ok(Supervisor {
            node,
            processes,
            control,
            spawner,
            dir: dir.to_path_buf(),
            delivery,
            start_time_ns: None,
            restarts: Vec::new(),
            run_started: None,
            last_sample_index: 0,
            time_scale: scenario.pipeline.time_scale,
            wall_period_ns: scenario.timing().wall_period_ns,
            max_silence_s: scenario.verdict.max_silence_s,
            run_limit: (!scenario.pipeline.lockstep && !scenario.run.until_stopped())
                .then(|| scenario.timing().wall_duration(scenario.run.duration_s) + RUN_MARGIN),
            stopping: None,
            until_stopped: scenario.run.until_stopped(),
            sample_rate_hz: scenario.run.sample_rate_hz,
            hardware: scenario.hardware.clone(),
            bar,
            faults,
            scheduled_faults: scheduled(scenario)?,
            watchdog: sd_notify::watchdog_interval_from_env()
                .map(|interval| WatchdogPing::new(interval, Instant::now(), 0)),
        })
    }

    /// Deadline misses so far of the processes that have a deadline.
    fn deadline_misses(&self) -> u64 {
        self.processes
            .iter()
            .filter(|p| p.id.spec().has_deadline)
            .map(|p| p.last.deadline_misses)
            .sum()
    }

    /// Pings systemd's watchdog when due: while starting up unconditionally, once running
    /// only if no deadline was missed since the last ping, every process is heard and no
    /// flight topic has been silent for longer than the verdict allows.
    fn feed_watchdog(&mut self, running: bool) {
        let misses = self.deadline_misses();
        let all_heard = self
            .processes
            .iter()
            .all(|p| p.exit.is_none() && !p.heartbeat_lost)
            && self
                .delivery
                .silent_now(self.max_silence_s, self.time_scale)
                .is_none();
        let Some(watchdog) = &mut self.watchdog else {
            return;
        };
        let healthy = if running { all_heard } else { true };
        let misses = if running { misses } else { 0 };
        if watchdog.due(Instant::now(), misses, healthy) {
            tell_systemd("WATCHDOG=1");
        }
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
            self.feed_watchdog(false);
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
        self.start_time_ns = Some(start_time_ns);
        if let Err(e) = self.faults.schedule(&self.scheduled_faults, start_time_ns) {
            return Ending::Timeout(format!("could not hand out the scenario's faults: {e:#}"));
        }
        if let Err(e) = self.control.send_copy(ControlMsg {
            command: control::START,
            start_time_ns,
            ..Default::default()
        }) {
            return Ending::Timeout(format!("could not send START: {e}"));
        }
        self.bar
            .set_message(format!("running at {}x", self.time_scale));
        // Every process is up: the service is ready (a Type=notify unit's start ends here).
        let samples = if self.until_stopped {
            "until stopped".to_string()
        } else {
            format!("{} samples", self.bar.length().unwrap_or(0))
        };
        tell_systemd(&format!(
            "READY=1\nSTATUS=running {} processes, {samples} at {} Hz",
            self.processes.len(),
            self.sample_rate_hz
        ));
        let misses = self.deadline_misses();
        if let Some(watchdog) = &mut self.watchdog {
            *watchdog = WatchdogPing::new(watchdog.interval(), Instant::now(), misses);
        }
        let run_started = Instant::now();
        self.run_started = Some(run_started);
        loop {
            if let Some(limit) = self.run_limit
                && run_started.elapsed() > limit
            {
                self.bar.finish_and_clear();
                return Ending::Timeout(format!(
                    "the run did not end within {:.0} s; not finished: {}",
                    limit.as_secs_f64(),
                    self.unfinished().join(", ")
                ));
            }
            if let Some(ending) = self.stop_on_signal() {
                self.bar.finish_and_clear();
                return ending;
            }
            if let Some(ending) = self.poll() {
                self.bar.finish_and_clear();
                return ending;
            }
            let recorder_done = self
                .processes
                .iter()
                .any(|p| p.id.spec().completes_run && p.last.state == process_state::FINISHED);
            // Without the recorder (it died, not restarted), the run ends when every other
            // process has finished.
            let all_done = self
                .processes
                .iter()
                .all(|p| p.last.state == process_state::FINISHED || p.left_at_sample.is_some());
            if recorder_done || all_done {
                self.bar.finish_and_clear();
                // Every process has finished: what they published last is queued.
                let _ = self.delivery.poll();
                return match self.stopping {
                    None => Ending::Completed,
                    Some((_, at_sample)) if self.until_stopped => Ending::Stopped { at_sample },
                    Some(_) => Ending::Interrupted,
                };
            }
            self.feed_watchdog(true);
            self.bar.set_position(self.last_sample_index);
            let t = self.last_sample_index as f64 / self.sample_rate_hz;
            let misses = self.deadline_misses();
            self.bar
                .set_message(format!("t = {t:6.1} s, deadline misses {misses}"));
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A signal while the run goes on ends it as a timed run ends: the clock is told to flag
    /// its next sample the last ([`control::END_RUN`]) and every process finishes on it, so
    /// that the report and the recording are whole. None while that is under way; the
    /// ending if it did not come within [`STOP_GRACE`].
    fn stop_on_signal(&mut self) -> Option<Ending> {
        match self.stopping {
            None if self.node.termination_requested() => {
                let at_sample = self.last_sample_index;
                dimu_runtime::log_line!(
                    "launcher: stopping: the run ends on its next sample (about sample {at_sample})"
                );
                if self.watchdog.is_some() {
                    tell_systemd("STOPPING=1");
                }
                if let Err(e) = self.control.send_copy(ControlMsg {
                    command: control::END_RUN,
                    ..Default::default()
                }) {
                    dimu_runtime::log_line!("launcher: warning: could not send END_RUN: {e}");
                }
                self.stopping = Some((Instant::now(), at_sample));
                None
            }
            Some((since, _)) if since.elapsed() > STOP_GRACE => Some(Ending::Timeout(format!(
                "stopped, the run did not end within {} s of the stop; not finished: {}",
                STOP_GRACE.as_secs(),
                self.unfinished().join(", ")
            ))),
            _ => None,
        }
    }

    fn unfinished(&self) -> Vec<&'static str> {
        let open = |p: &&Supervised| p.last.state != process_state::FINISHED;
        self.processes.iter().filter(open).map(|p| p.name).collect()
    }

    /// Reads statuses and child exits; Some(ending) if the run cannot go on.
    fn poll(&mut self) -> Option<Ending> {
        // A signal while the run goes on is `stop_on_signal`'s: it ends the run on a sample.
        if self.stopping.is_none()
            && self.run_started.is_none()
            && self.node.termination_requested()
        {
            return Some(Ending::Interrupted);
        }
        // Only the newest estimate is kept (a restarted filter resumes from it).
        if let Err(e) = self.delivery.poll() {
            return Some(Ending::Timeout(format!(
                "the launcher could not read the flight topics: {e}"
            )));
        }
        if self.run_started.is_some() {
            self.poll_faults();
        }
        let now = Instant::now();
        let now_s = self
            .run_started
            .map_or(0.0, |s| now.duration_since(s).as_secs_f64());
        for i in 0..self.processes.len() {
            let p = &mut self.processes[i];
            while let Ok(Some(status)) = p.status.take_copy() {
                p.last = status;
                p.last_heard = now;
                p.heartbeat_lost = false;
                if p.id.spec().clock {
                    self.last_sample_index = status.last_sample_index;
                }
            }
            if p.last.state == process_state::RUNNING {
                p.rejoin_by = None;
            }
            if let Some(by) = p.rejoin_by
                && now > by
                && p.exit.is_none()
            {
                // Heartbeats alone do not make a process part of the run again: one cut
                // off from its topics beats but never runs (issue 28).
                return Some(Ending::ProcessDied {
                    name: p.name,
                    detail: format!(
                        "was restarted but did not rejoin the run within {:.1} s",
                        p.id.spec().rejoin_patience().as_secs_f64()
                    ),
                });
            }
            if p.resend_faults && p.last.state >= process_state::READY {
                p.resend_faults = false;
                self.faults.resend_for(p.id);
            }
            if self.run_started.is_some()
                && p.exit.is_none()
                && p.last.state == process_state::RUNNING
                && !p.heartbeat_lost
                && now.duration_since(p.last_heard) > p.id.spec().heartbeat_patience
            {
                // The watchdog: a hung process is killed so that its restart policy applies
                // (one that cannot be restarted, the run's clock, is only reported).
                p.heartbeat_lost = true;
                let index = self.last_sample_index;
                self.faults.detected(p.id, Detection::HeartbeatLost, index);
                if p.id.spec().restartable && p.placement.restart != RestartPolicy::Never {
                    dimu_runtime::log_line!(
                        "launcher: {} lost its heartbeat: killed to restart it",
                        p.name
                    );
                    // SAFETY: kill(2) on our own child's pid.
                    unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGKILL) };
                }
            }
            if p.exit.is_none()
                && let Ok(Some(exit)) = p.child.try_wait()
            {
                p.exit = Some(describe(exit));
                if p.id == ProcessId::Motor {
                    // A dead motor process leaves its drives as they were: stop them.
                    for problem in dimu_drivers::scenario::disable_motor_drives(&self.hardware) {
                        dimu_runtime::log_line!("launcher: a motor drive stays on: {problem}");
                    }
                }
                if p.last.state != process_state::FINISHED {
                    let index =
                        current_index(self.delivery.newest_estimate(), self.last_sample_index);
                    self.faults.detected(p.id, Detection::ProcessExit, index);
                }
                if p.last.state == process_state::FINISHED {
                    continue;
                }
                let wanted = match p.placement.restart {
                    RestartPolicy::Never => false,
                    RestartPolicy::OnFailure => !exit.success(),
                    RestartPolicy::Always => true,
                };
                // The run's clock (the hardware) cannot come back mid-run.
                let allowed = wanted && p.id.spec().restartable && self.run_started.is_some();
                if !allowed || p.restarts >= p.placement.max_restarts {
                    let limit = if allowed {
                        format!(" (after {} restarts)", p.restarts)
                    } else {
                        String::new()
                    };
                    // The recorder is not on the flight path: the flight goes on without
                    // it, and the report says from which sample nothing was recorded.
                    if !p.id.spec().flight {
                        dimu_runtime::log_line!(
                            "launcher: {} {}{limit} at about sample {}: the flight goes on without it",
                            p.name,
                            describe(exit),
                            self.last_sample_index
                        );
                        p.left_at_sample = Some(self.last_sample_index);
                        continue;
                    }
                    return Some(Ending::ProcessDied {
                        name: p.name,
                        detail: format!("{}{limit}", describe(exit)),
                    });
                }
                let backoff =
                    Duration::from_millis(p.placement.restart_backoff_ms << p.restarts.min(16));
                p.restart_at = Some(now + backoff);
                self.restarts.push(Restart {
                    process: p.name,
                    exit: describe(exit),
                    detected_s: now_s,
                    restarted_s: f64::NAN,
                    resumed_from_sample: None,
                });
            }
            if self.processes[i].restart_at.is_some_and(|at| at <= now)
                && let Err(e) = self.restart(i, now_s)
            {
                return Some(Ending::ProcessDied {
                    name: self.processes[i].name,
                    detail: format!("could not be restarted: {e:#}"),
                });
            }
        }
        None
    }

    /// Hands out live faults, applies the process faults that are due, collects events.
    fn poll_faults(&mut self) {
        let index = current_index(self.delivery.newest_estimate(), self.last_sample_index);
        let processes = &self.processes;
        let pid_of = |id: ProcessId| {
            processes
                .iter()
                .find(|p| p.id == id && p.exit.is_none())
                .map(|p| p.child.id())
        };
        let actions = self.faults.poll(index, &pid_of);
        self.apply(&actions);
    }

    fn apply(&self, actions: &[Action]) {
        for action in actions {
            let (name, pid, signal) = match *action {
                Action::Signal { process, signal } => {
                    let Some(p) = self.processes.iter().find(|p| p.id == process) else {
                        continue;
                    };
                    if p.exit.is_some() {
                        continue;
                    }
                    (process, p.child.id(), signal)
                }
                Action::Continue { process, pid } => {
                    // Only the process that was stopped: a restarted one has another pid.
                    let current = self
                        .processes
                        .iter()
                        .any(|p| p.id == process && p.exit.is_none() && p.child.id() == pid);
                    if !current {
                        continue;
                    }
                    (process, pid, libc::SIGCONT)
                }
            };
            let name = name.name();
            dimu_runtime::log_line!("launcher: fault: signal {signal} to {name} (pid {pid})");
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(pid as libc::pid_t, signal) };
        }
    }

    /// Ends every process fault still active, and writes `faults.json`.
    pub fn finish_faults(&mut self) {
        let actions = self.faults.end();
        self.apply(&actions);
        self.poll_faults();
        if let Err(e) = self.faults.write(&self.dir) {
            dimu_runtime::log_line!("warning: {e:#}");
        }
    }

    /// Starts process `i` again; one that resumes (the filter) starts from the last
    /// published estimate.
    fn restart(&mut self, i: usize, run_s: f64) -> Result<()> {
        let id = self.processes[i].id;
        let name = id.name();
        let mut resume = None;
        let mut resumed_from_sample = None;
        if id.spec().resumes
            && let Some(estimate) = self.delivery.newest_estimate()
        {
            let path = self
                .dir
                .join(format!("resume_{}.json", self.processes[i].restarts + 1));
            ResumePoint::from_estimate(estimate)
                .write(&path)
                .with_context(|| format!("writing {}", path.display()))?;
            resume = Some(path);
            resumed_from_sample = Some(estimate.sample_index);
        }
        let p = &mut self.processes[i];
        p.child = self.spawner.spawn(id, resume)?;
        p.exit = None;
        p.last_heard = Instant::now();
        p.heartbeat_lost = false;
        p.resend_faults = true;
        p.last = StatusMsg::default();
        p.restart_at = None;
        p.rejoin_by = Some(Instant::now() + id.spec().rejoin_patience());
        p.restarts += 1;
        if let Some(event) = self.restarts.iter_mut().rev().find(|r| r.process == name) {
            event.restarted_s = run_s;
            event.resumed_from_sample = resumed_from_sample;
        }
        write_pids(&self.dir, &self.processes)
    }

    /// Each flight topic's delivery from the run's start to its last sample (none if it
    /// never started), and the samples the run's clock made.
    pub fn deliveries(&self) -> (u64, Vec<TopicDelivery>) {
        let clock = self.processes.iter().find(|p| p.id.spec().clock);
        let (samples, last_index) =
            clock.map_or((0, 0), |p| (p.last.samples, p.last.last_sample_index));
        let Some(start_ns) = self.start_time_ns else {
            return (samples, Vec::new());
        };
        let scheduled_end_ns = start_ns + last_index * self.wall_period_ns;
        let end_ns = self
            .delivery
            .last_sample_time_ns()
            .map_or(scheduled_end_ns, |last| last.max(scheduled_end_ns));
        let deliveries = self.delivery.deliveries(start_ns, end_ns, self.time_scale);
        (samples, deliveries)
    }

    /// The restarts so far.
    pub fn restarts(&self) -> &[Restart] {
        &self.restarts
    }

    /// Sends SHUTDOWN, waits for every process to leave, and escalates to SIGTERM and
    /// SIGKILL for those that do not. Returns each process's exit and last status.
    pub fn shut_down(&mut self) -> Vec<ProcessEnd> {
        if self.watchdog.is_some() || std::env::var_os(sd_notify::NOTIFY_SOCKET_ENV).is_some() {
            tell_systemd("STOPPING=1");
        }
        let _ = self.control.send_copy(ControlMsg {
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
            while let Ok(Some(status)) = p.status.take_copy() {
                p.last = status;
            }
        }
        let end = |p: &Supervised| ProcessEnd {
            id: p.id,
            name: p.name,
            exit: p.exit.clone().unwrap_or_else(|| "did not exit".into()),
            last_status: p.last,
            left_at_sample: p.left_at_sample,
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

/// The latest sample index the launcher knows of: the last estimate's or the sim's.
fn current_index(last_estimate: Option<&EstimateMsg>, sim_index: u64) -> u64 {
    last_estimate.map_or(0, |e| e.sample_index).max(sim_index)
}

pub(super) fn describe(exit: std::process::ExitStatus) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn spawner(exe: &str, runner: &[&str], dir: &Path) -> Spawner {
        std::fs::create_dir_all(dir.join("logs")).unwrap();
        Spawner {
            exe: PathBuf::from(exe),
            runner: runner.iter().map(|w| w.to_string()).collect(),
            args: ProcessArgs {
                prefix: "dimu/test".into(),
                run_dir: dir.to_path_buf(),
                resume: None,
                ipc_dir: None,
            },
        }
    }

    /// What the spawned command wrote to its log (the processes' stdout goes there), and
    /// the process's arguments it should have been given.
    fn spawned(spawner: &Spawner) -> (String, String) {
        let status = spawner.spawn(ProcessId::Sim, None).unwrap().wait().unwrap();
        assert!(status.success());
        let dir = &spawner.args.run_dir;
        let log = std::fs::read_to_string(dir.join("logs").join("sim.log")).unwrap();
        let args = format!("process sim --prefix dimu/test --run-dir {}", dir.display());
        (log.trim().to_string(), args)
    }

    #[test]
    fn the_runner_is_read_as_words() {
        assert!(runner_words(None).unwrap().is_empty());
        assert!(runner_words(Some(" ".into())).unwrap().is_empty());
        assert_eq!(
            runner_words(Some("qemu-aarch64  -L /usr/aarch64-linux-gnu".into())).unwrap(),
            ["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"]
        );
    }

    #[test]
    fn processes_start_directly_or_through_the_runner() {
        let dir = std::env::temp_dir().join(format!("dimu-spawner-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // Directly: the executable gets the process's arguments.
        let (line, args) = spawned(&spawner("/bin/echo", &[], &dir.join("direct")));
        assert_eq!(line, args);
        // Through a runner: the runner gets its own words, the executable, then the same.
        let runner = spawner(
            "/opt/dimu",
            &["/bin/echo", "via", "runner"],
            &dir.join("runner"),
        );
        let (line, args) = spawned(&runner);
        assert_eq!(line, format!("via runner /opt/dimu {args}"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
