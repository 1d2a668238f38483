//! The launcher's side of fault injection: it hands every scheduled and live topic fault to
//! the processes (`fault_commands`), applies the process faults itself (crash, hang, hog),
//! takes live requests from `dimu inject` (`fault_requests`), and collects every process's
//! fault events into `faults.json`.

use anyhow::{Context, Result};
use dimu_core::timing::SampleTiming;
use dimu_recording::assess::{EventRecord, FaultLog, FaultRecord};
use dimu_runtime::faults::{Detection, FaultKind, FaultSpec, applied_by, wire};
use dimu_runtime::graph::{ProcessId, TopicId, control_topic};
use dimu_runtime::ipc::{IpcNode, TopicPublisher, TopicSubscriber, monotonic_now_ns};
use dimu_runtime::messages::{FaultCommandMsg, FaultEventMsg, fault_event};
use dimu_runtime::pipeline::fault_hub::{fault_events_topic, fault_qos};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A process fault the launcher applies, as it stands.
#[derive(Debug)]
struct ProcessFault {
    id: u32,
    process: ProcessId,
    kind: FaultKind,
    start_s: Option<f64>,
    duration_s: f64,
    phase: Phase,
    /// When it began, wall-clock: a hung sim stops the sample clock, so a fault also ends
    /// after its duration in wall-clock time.
    began: Option<std::time::Instant>,
    /// The pid a hang stopped (SIGCONT goes to that one only).
    stopped_pid: Option<u32>,
    hog: Option<Arc<AtomicBool>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Pending,
    Active,
    Done,
}

/// What the supervisor must do to a process now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Signal {
        process: ProcessId,
        signal: i32,
    },
    /// SIGCONT to this pid, if it is still the process's.
    Continue {
        process: ProcessId,
        pid: u32,
    },
}

pub struct FaultDesk {
    commands: TopicPublisher<FaultCommandMsg>,
    requests: TopicSubscriber<FaultCommandMsg>,
    events: Vec<(ProcessId, TopicSubscriber<FaultEventMsg>)>,
    faults: Vec<FaultRecord>,
    process_faults: Vec<ProcessFault>,
    log: Vec<EventRecord>,
    timing: SampleTiming,
    start_ns: u64,
    core_of: Vec<(ProcessId, Option<usize>)>,
}

impl FaultDesk {
    pub fn new(
        node: &IpcNode,
        timing: SampleTiming,
        core_of: Vec<(ProcessId, Option<usize>)>,
    ) -> Result<FaultDesk> {
        let qos = fault_qos();
        let mut events = Vec::new();
        for process in ProcessId::ALL {
            let topic = fault_events_topic(process);
            events.push((process, TopicSubscriber::new(node, &topic, &qos)?));
        }
        Ok(FaultDesk {
            commands: TopicPublisher::new(node, control_topic::FAULT_COMMANDS, &qos)?,
            requests: TopicSubscriber::new(node, control_topic::FAULT_REQUESTS, &qos)?,
            events,
            faults: Vec::new(),
            process_faults: Vec::new(),
            log: Vec::new(),
            timing,
            start_ns: 0,
            core_of,
        })
    }

    /// Hands the scenario's faults out; called just before START.
    pub fn schedule(&mut self, faults: &[FaultSpec], start_ns: u64) -> Result<()> {
        self.start_ns = start_ns;
        for spec in faults {
            self.add(spec.clone(), "scenario")?;
        }
        Ok(())
    }

    fn add(&mut self, spec: FaultSpec, origin: &'static str) -> Result<()> {
        let id = self.faults.len() as u32;
        let launcher_applies = applied_by(&spec).is_none();
        if launcher_applies {
            let process = *spec.process().context("a process fault names no process")?;
            self.process_faults.push(ProcessFault {
                id,
                process,
                kind: spec.kind,
                start_s: spec.start_s,
                duration_s: spec.duration_s,
                phase: Phase::Pending,
                began: None,
                stopped_pid: None,
                hog: None,
            });
        } else {
            self.commands
                .send_copy(wire::to_message(id, &spec))
                .context("sending a fault to the processes")?;
        }
        self.faults.push(FaultRecord {
            id,
            spec,
            origin: origin.into(),
        });
        Ok(())
    }

    /// Takes live requests and events, and says what to do to which process at sample
    /// `sample_index` (the latest the launcher knows of). `pid_of` gives a process's pid.
    pub fn poll(
        &mut self,
        sample_index: u64,
        pid_of: &dyn Fn(ProcessId) -> Option<u32>,
    ) -> Vec<Action> {
        while let Ok(Some(request)) = self.requests.take_copy() {
            match wire::from_message(&request) {
                Ok(spec) => {
                    dimu_runtime::log_line!(
                        "launcher: live fault: {} {}",
                        spec.target(),
                        spec.kind.name()
                    );
                    if let Err(e) = self.add(spec, "live") {
                        dimu_runtime::log_line!(
                            "launcher: warning: live fault not injected: {e:#}"
                        );
                    }
                }
                Err(e) => dimu_runtime::log_line!("launcher: warning: fault request refused: {e}"),
            }
        }
        for i in 0..self.events.len() {
            let name = self.events[i].0;
            while let Ok(Some(event)) = self.events[i].1.take_copy() {
                let record = self.decode(name, &event);
                self.log.push(record);
            }
        }
        let t = self.timing.sample_time_s(sample_index);
        let mut actions = Vec::new();
        let mut transitions = Vec::new();
        let now = std::time::Instant::now();
        let timing = self.timing;
        for f in &mut self.process_faults {
            let start = *f.start_s.get_or_insert(t);
            let wall_duration = timing.wall_duration(f.duration_s);
            let over = t >= start + f.duration_s
                || f.began
                    .is_some_and(|b| now.duration_since(b) >= wall_duration);
            match f.phase {
                Phase::Pending if t >= start => {
                    f.began = Some(now);
                    f.phase = if f.kind == FaultKind::Crash {
                        Phase::Done
                    } else {
                        Phase::Active
                    };
                    transitions.push((f.id, f.kind, fault_event::INJECTED));
                    match f.kind {
                        FaultKind::Crash => actions.push(Action::Signal {
                            process: f.process,
                            signal: libc::SIGKILL,
                        }),
                        FaultKind::Hang => {
                            f.stopped_pid = pid_of(f.process);
                            actions.push(Action::Signal {
                                process: f.process,
                                signal: libc::SIGSTOP,
                            });
                        }
                        FaultKind::Hog => {
                            let core = self
                                .core_of
                                .iter()
                                .find(|(n, _)| *n == f.process)
                                .and_then(|(_, c)| *c);
                            f.hog = Some(start_hog(core));
                        }
                        _ => {}
                    }
                }
                Phase::Active if over => {
                    f.phase = Phase::Done;
                    transitions.push((f.id, f.kind, fault_event::CLEARED));
                    if let Some(pid) = f.stopped_pid.take() {
                        actions.push(Action::Continue {
                            process: f.process,
                            pid,
                        });
                    }
                    if let Some(stop) = f.hog.take() {
                        stop.store(true, Ordering::Relaxed);
                    }
                }
                _ => {}
            }
        }
        for (id, kind, event) in transitions {
            let process = self
                .process_faults
                .iter()
                .find(|f| f.id == id)
                .map(|f| f.process);
            self.note(event, Some(id), process, kind.name().into(), sample_index);
        }
        actions
    }

    /// Sends a restarted `process` the faults it applies that have not ended, from the
    /// time they began (its predecessor took them along).
    pub fn resend_for(&mut self, process: ProcessId) {
        for f in &self.faults {
            if applied_by(&f.spec) != Some(process) {
                continue;
            }
            let events = |what: &str| {
                self.log
                    .iter()
                    .find(|e| e.fault_id == Some(f.id) && e.event == what)
            };
            if events("cleared").is_some() {
                continue;
            }
            let mut spec = f.spec.clone();
            if let Some(injected) = events("injected") {
                spec.start_s = Some(injected.time_s);
            }
            if let Err(e) = self.commands.send_copy(wire::to_message(f.id, &spec)) {
                dimu_runtime::log_line!("launcher: warning: fault {} not sent again: {e}", f.id);
            }
        }
    }

    /// The launcher's own detection (a lost heartbeat, an exit) of `process`.
    pub fn detected(&mut self, process: ProcessId, detection: Detection, sample_index: u64) {
        self.note(
            fault_event::DETECTED,
            None,
            Some(process),
            detection.name().into(),
            sample_index,
        );
    }

    fn note(
        &mut self,
        event: u32,
        fault_id: Option<u32>,
        process: Option<ProcessId>,
        what: String,
        sample_index: u64,
    ) {
        self.log.push(EventRecord {
            event: event_name(event).into(),
            fault_id,
            by: match process {
                Some(p) if event == fault_event::DETECTED => format!("launcher ({})", p.name()),
                _ => "launcher".into(),
            },
            topic: None,
            what,
            sample_index,
            time_s: self.timing.sample_time_s(sample_index),
            count: 1,
            wall_s: self.wall_s(monotonic_now_ns()),
        });
    }

    fn decode(&self, by: ProcessId, e: &FaultEventMsg) -> EventRecord {
        let what = if e.event == fault_event::DETECTED {
            Detection::from_code(e.code).map_or("unknown", Detection::name)
        } else {
            FaultKind::from_code(e.code).map_or("unknown", FaultKind::name)
        };
        EventRecord {
            event: event_name(e.event).into(),
            fault_id: (e.fault_id != wire::NONE).then_some(e.fault_id),
            by: by.name().to_string(),
            topic: TopicId::from_fault_code(e.topic).map(|t| t.name().to_string()),
            what: what.to_string(),
            sample_index: e.sample_index,
            time_s: e.time_s,
            count: e.count,
            wall_s: self.wall_s(e.at_ns),
        }
    }

    fn wall_s(&self, at_ns: u64) -> f64 {
        (at_ns as f64 - self.start_ns as f64) * 1e-9
    }

    /// Stops every hog still running and resumes every process still stopped.
    pub fn end(&mut self) -> Vec<Action> {
        let mut actions = Vec::new();
        for f in &mut self.process_faults {
            if let Some(stop) = f.hog.take() {
                stop.store(true, Ordering::Relaxed);
            }
            if let Some(pid) = f.stopped_pid.take() {
                actions.push(Action::Continue {
                    process: f.process,
                    pid,
                });
            }
        }
        actions
    }

    /// Writes `faults.json`: the faults and every event.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join("faults.json");
        let log = FaultLog {
            faults: self.faults.clone(),
            events: self.log.clone(),
        };
        std::fs::write(&path, serde_json::to_string_pretty(&log)?)
            .with_context(|| format!("writing {}", path.display()))
    }
}

fn event_name(event: u32) -> &'static str {
    match event {
        fault_event::INJECTED => "injected",
        fault_event::CLEARED => "cleared",
        fault_event::DETECTED => "detected",
        _ => "unknown",
    }
}

/// A thread spinning on `core` (any core if none) until the flag is set.
fn start_hog(core: Option<usize>) -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    std::thread::spawn(move || {
        if let Some(core) = core {
            core_affinity::set_for_current(core_affinity::CoreId { id: core });
        }
        while !flag.load(Ordering::Relaxed) {
            std::hint::spin_loop();
        }
    });
    stop
}
