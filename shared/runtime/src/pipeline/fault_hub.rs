//! A process's side of fault injection and detection: the faults the launcher sends, the
//! publishers that apply them ([`FaultyPublisher`]), the monitors of its inputs, and the
//! events it reports (`fault_events/<process>`).

use crate::faults::{
    DataLimits, Detection, FaultKind, FaultPayload, FaultSpec, Findings, InputMonitor,
    MonitorConfig, TopicInjector, Transition, wire,
};
use crate::graph::{ProcessId, TopicId, control_topic};
use crate::ipc::{
    IpcError, IpcNode, Loan, TopicPublisher, TopicQos, TopicSubscriber, monotonic_now_ns,
};
use crate::messages::{FaultCommandMsg, FaultEventMsg, fault_event};
use dimu_core::scenario::Scenario;
use dimu_core::timing::SampleTiming;
use std::cell::RefCell;
use std::rc::Rc;

/// A detection of the same kind on the same topic within this much sample time of the last
/// one belongs to the same episode and sends no new event.
const EPISODE_GAP_S: f64 = 0.5;

/// The fault topics' QoS: one publisher (the launcher, or `dimu inject`) and every process
/// listening, with room for restarted processes.
pub fn fault_qos() -> TopicQos {
    TopicQos {
        subscriber_buffer: 64,
        max_subscriber_buffer: 64,
        max_publishers: 4,
        max_subscribers: 16,
        ..TopicQos::default()
    }
}

/// The topic a process's fault events go out on: `fault_events/<process>`.
pub fn fault_events_topic(process: ProcessId) -> String {
    format!("{}/{}", control_topic::FAULT_EVENTS, process.name())
}

/// What one process knows about faults.
pub struct FaultHub {
    process: ProcessId,
    timing: SampleTiming,
    seed: u64,
    commands: TopicSubscriber<FaultCommandMsg>,
    events: TopicPublisher<FaultEventMsg>,
    /// Every fault received, in order; publishers take those of their topic.
    received: Vec<(u32, FaultSpec)>,
    slow_loops: Vec<SlowLoop>,
    /// Per (topic or none, detection): sample time of the last detection and the count.
    last_detection_s: [[f64; Detection::COUNT]; TopicId::ALL.len() + 1],
    counts: [[u64; Detection::COUNT]; TopicId::ALL.len() + 1],
    limits: DataLimits,
}

struct SlowLoop {
    id: u32,
    start_s: Option<f64>,
    duration_s: f64,
    extra_work_ns: u64,
    active: bool,
    done: bool,
}

impl FaultHub {
    pub fn new(
        node: &IpcNode,
        process: ProcessId,
        scenario: &Scenario,
        timing: SampleTiming,
    ) -> Result<FaultHub, IpcError> {
        let qos = fault_qos();
        Ok(FaultHub {
            process,
            timing,
            seed: scenario.run.seed,
            commands: TopicSubscriber::new(node, control_topic::FAULT_COMMANDS, &qos)?,
            events: TopicPublisher::new(node, &fault_events_topic(process), &qos)?,
            received: Vec::new(),
            slow_loops: Vec::new(),
            last_detection_s: [[f64::NEG_INFINITY; Detection::COUNT]; TopicId::ALL.len() + 1],
            counts: [[0; Detection::COUNT]; TopicId::ALL.len() + 1],
            limits: DataLimits::for_scenario(scenario),
        })
    }

    /// Reads the launcher's fault commands; a malformed one is reported and skipped.
    pub fn poll(&mut self) {
        while let Ok(Some(command)) = self.commands.take_copy() {
            match wire::from_message(&command) {
                Ok(spec) => self.accept(command.fault_id, spec),
                Err(e) => crate::log_line!(
                    "{}: warning: fault command {} ignored: {e}",
                    self.process.name(),
                    command.fault_id
                ),
            }
        }
    }

    fn accept(&mut self, id: u32, spec: FaultSpec) {
        if spec.kind == FaultKind::SlowLoop && spec.process() == Some(&self.process) {
            let p = spec.params();
            self.slow_loops.push(SlowLoop {
                id,
                start_s: spec.start_s,
                duration_s: spec.duration_s,
                extra_work_ns: if p.extra_work_ns > 0 {
                    p.extra_work_ns
                } else {
                    self.timing.wall_periods_ns(2)
                },
                active: false,
                done: false,
            });
        } else if spec.topic().is_some_and(|t| t.publisher() == self.process) {
            self.received.push((id, spec));
        }
    }

    /// A monitor for an input topic, with the pipeline's thresholds.
    pub fn monitor(&self, check_time: bool) -> InputMonitor {
        let mut config = MonitorConfig::for_timing(self.timing, self.limits);
        config.check_time = check_time;
        InputMonitor::new(config)
    }

    /// Counts what a monitor found on `input` at `sample_index`, and reports each new
    /// episode as an event.
    pub fn report(&mut self, input: Option<TopicId>, findings: Findings, sample_index: u64) {
        if findings.is_empty() {
            return;
        }
        let t = input.map_or(TopicId::COUNT, TopicId::index);
        let time_s = self.timing.sample_time_s(sample_index);
        for d in findings.iter() {
            let i = d.code() as usize;
            self.counts[t][i] += 1;
            let last = self.last_detection_s[t][i];
            self.last_detection_s[t][i] = time_s;
            if (time_s - last).abs() > EPISODE_GAP_S {
                self.send(FaultEventMsg {
                    event: fault_event::DETECTED,
                    fault_id: wire::NONE,
                    topic: input.map_or(wire::NONE, TopicId::fault_code),
                    code: d.code(),
                    sample_index,
                    time_s,
                    count: self.counts[t][i],
                    ..Default::default()
                });
            }
        }
    }

    /// Detections of `d` on `input` so far.
    pub fn count_of(&self, input: Option<TopicId>, d: Detection) -> u64 {
        let t = input.map_or(TopicId::COUNT, TopicId::index);
        self.counts[t][d.code() as usize]
    }

    fn transition(&mut self, topic: Option<TopicId>, kind: FaultKind, t: Transition) {
        let (event, fault_id, sample_index, time_s) = match t {
            Transition::Injected {
                fault_id,
                sample_index,
                time_s,
            } => (fault_event::INJECTED, fault_id, sample_index, time_s),
            Transition::Cleared {
                fault_id,
                sample_index,
                time_s,
            } => (fault_event::CLEARED, fault_id, sample_index, time_s),
        };
        self.send(FaultEventMsg {
            event,
            fault_id,
            topic: topic.map_or(wire::NONE, TopicId::fault_code),
            code: kind.code(),
            sample_index,
            time_s,
            ..Default::default()
        });
    }

    fn send(&mut self, mut event: FaultEventMsg) {
        event.process = self.process.code();
        event.at_ns = monotonic_now_ns();
        if let Err(e) = self.events.send_copy(event) {
            crate::log_line!(
                "{}: warning: fault event not published: {e}",
                self.process.name()
            );
        }
    }

    /// A slowed loop: spins for the extra work of every active `slow_loop` fault at
    /// `sample_index`.
    pub fn slow_loop(&mut self, sample_index: u64) {
        let t = self.timing.sample_time_s(sample_index);
        let mut extra_ns = 0;
        let mut transitions = Vec::new();
        for s in self.slow_loops.iter_mut().filter(|s| !s.done) {
            let start = *s.start_s.get_or_insert(t);
            let active = t >= start && t < start + s.duration_s;
            if active != s.active {
                s.active = active;
                s.done = !active;
                let tr = if active {
                    Transition::Injected {
                        fault_id: s.id,
                        sample_index,
                        time_s: t,
                    }
                } else {
                    Transition::Cleared {
                        fault_id: s.id,
                        sample_index,
                        time_s: t,
                    }
                };
                transitions.push(tr);
            }
            if s.active {
                extra_ns += s.extra_work_ns;
            }
        }
        for tr in transitions {
            self.transition(None, FaultKind::SlowLoop, tr);
        }
        if extra_ns > 0 {
            let until = monotonic_now_ns() + extra_ns;
            while monotonic_now_ns() < until {
                std::hint::spin_loop();
            }
        }
    }
}

/// A publisher that passes every sample through its topic's faults.
pub struct FaultyPublisher<T: FaultPayload> {
    inner: TopicPublisher<T>,
    topic: TopicId,
    injector: TopicInjector<T>,
    hub: Rc<RefCell<FaultHub>>,
    taken: usize,
}

impl<T: FaultPayload> FaultyPublisher<T> {
    pub fn new(inner: TopicPublisher<T>, topic: TopicId, hub: Rc<RefCell<FaultHub>>) -> Self {
        let (period_s, seed) = {
            let h = hub.borrow();
            (
                h.timing.sample_period_s,
                h.seed ^ (0x9e37_79b9 * (topic.fault_code() as u64 + 1)),
            )
        };
        FaultyPublisher {
            inner,
            topic,
            injector: TopicInjector::new(period_s, seed),
            hub,
            taken: 0,
        }
    }

    /// A slot to write the next sample into, in place ([`send`](Self::send) it).
    pub fn loan(&self) -> Result<Loan<T>, IpcError>
    where
        T: Default,
    {
        self.inner.loan()
    }

    /// Sends `sample` through the topic's faults; returns the publish time of the last
    /// sample that went out (now, if the faults swallowed it). With no fault scheduled on
    /// the topic the loaned slot goes out as it is; while one is (or holds samples back),
    /// the sample is copied out of its slot and whatever the faults let through is sent as
    /// copies: the fault path pays for the faults.
    pub fn send(&mut self, sample: Loan<T>) -> Result<u64, IpcError> {
        let mut hub = self.hub.borrow_mut();
        while self.taken < hub.received.len() {
            let (id, spec) = &hub.received[self.taken];
            if spec.topic() == Some(&self.topic) && !self.injector.add(*id, spec) {
                crate::log_line!(
                    "{}: warning: fault {id} ignored: too many faults on {}",
                    hub.process.name(),
                    self.topic.name()
                );
            }
            self.taken += 1;
        }
        if self.injector.idle() {
            return self.inner.send(sample);
        }
        let value = sample.to_owned_copy();
        drop(sample);
        let mut kinds = Vec::new();
        let mut published_ns = None;
        let mut failure = None;
        let inner = &mut self.inner;
        let mut emit = |m: T| match inner.send_copy(m) {
            Ok(ns) => published_ns = Some(ns),
            Err(e) => failure = Some(e),
        };
        let received = &hub.received;
        self.injector.apply(value, &mut emit, &mut |t| {
            let id = match t {
                Transition::Injected { fault_id, .. } | Transition::Cleared { fault_id, .. } => {
                    fault_id
                }
            };
            let kind = received
                .iter()
                .find(|(i, _)| *i == id)
                .map_or(FaultKind::Off, |(_, s)| s.kind);
            kinds.push((kind, t));
        });
        for (kind, t) in kinds {
            hub.transition(Some(self.topic), kind, t);
        }
        match failure {
            Some(e) => Err(e),
            None => Ok(published_ns.unwrap_or_else(monotonic_now_ns)),
        }
    }

    pub fn published(&self) -> u64 {
        self.inner.published()
    }
}
