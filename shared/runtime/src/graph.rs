//! The pipeline's graph, declared once: its topics (name, message type, publisher, whether
//! faults may be injected there) and its processes (inputs, outputs, deadline, restart
//! eligibility, resumable state, heartbeat patience, default placement). The launcher, the
//! supervisor, the recorder, fault injection, the campaign, the report and the README's
//! table ([`markdown_table`]) all read it; nothing else names a process or a topic.
//!
//! Adding a topic: its message's one `message!` declaration in [`crate::messages`] (and a
//! `FaultPayload` only if faults may be injected there), one row in [`crate::topic_table!`]
//! (which names its publisher: a process's outputs are not listed twice), its subscribers'
//! `inputs` below, and the README's table from `dimu graph`
//! (the list in [`crate::messages`] says what each gives). Adding a process: its stage, one entry in
//! [`PROCESSES`] (and a variant of [`ProcessId`]) and its binary.

use crate::ipc::registered_type_name;
use serde::{Deserialize, Serialize};
use std::marker::PhantomData;
use std::time::Duration;

/// A typed handle on one topic: a publisher or subscriber made from it carries its message
/// type, so that a publisher of the wrong type does not compile.
pub struct Topic<T> {
    pub id: TopicId,
    message: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    const fn new(id: TopicId) -> Topic<T> {
        Topic {
            id,
            message: PhantomData,
        }
    }

    /// The topic's name under the run's prefix.
    pub fn name(self) -> &'static str {
        self.id.name()
    }
}

/// One row of the topic table.
#[derive(Debug, Clone, Copy)]
pub struct TopicSpec {
    pub id: TopicId,
    /// The service name under the run's prefix.
    pub name: &'static str,
    /// The message's Rust type, for the docs.
    pub message: &'static str,
    /// The one process that publishes it (where its faults are applied).
    pub publisher: ProcessId,
    /// Whether faults may be injected at its publisher (never into the truth: it is what
    /// faults are judged against).
    pub faultable: bool,
    /// The message's versioned iceoryx2 type name, e.g. `dimu_estimate_v1`.
    pub type_name: fn() -> &'static str,
    /// Bytes of one message.
    pub size: usize,
}

/// Declares the data topics from one table: [`TopicId`], [`TOPICS`] and the typed handles.
macro_rules! declare_topics {
    ($( $(#[$doc:meta])* $konst:ident, $id:ident, $name:literal, $msg:ident, $publisher:ident, $faultable:literal; )*) => {
        /// A data topic of the pipeline, in the order of [`TOPICS`] (which is also the
        /// order of the recorder's kind codes, `index + 1`: keep it, the logs depend on it).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum TopicId { $($id,)* }

        /// Every data topic.
        pub const TOPICS: [TopicSpec; [$(TopicId::$id),*].len()] = [$(
            TopicSpec {
                id: TopicId::$id,
                name: $name,
                message: stringify!($msg),
                publisher: ProcessId::$publisher,
                faultable: $faultable,
                type_name: registered_type_name::<crate::messages::$msg>,
                size: std::mem::size_of::<crate::messages::$msg>(),
            },
        )*];

        $( $(#[$doc])* pub const $konst: Topic<crate::messages::$msg> = Topic::new(TopicId::$id); )*

    };
}

/// The topic table, the one place the pipeline's data topics are declared: expands
/// `$callback! { rows }` with one row per topic (doc, handle, id, name, message, publisher,
/// faultable; the message is a type of `dimu_runtime::messages`). This module makes [`TopicId`], [`TOPICS`] and the handles of it; the recorder
/// its `Record` and its subscriptions. Adding a topic: its message type and one row here
/// (the order is the recorder's kind codes: append, never reorder).
#[macro_export]
macro_rules! topic_table {
    ($callback:ident) => {
        $callback! {
        // handle        id            name             message (in crate::messages)
        //                                                               publisher    faults
        /// Both triads and both encoders as the hardware (or `sim`) delivers them.
        DEVICE_FRAME,  DeviceFrame,  "device_frame",  DeviceFrame,     Sim,         true;
        /// The truth of each sample, for the recorder and the report only.
        TRUTH,         Truth,        "truth",         TruthMsg,        Sim,         false;
        /// A checked, synchronised sensor sample.
        SENSOR_SAMPLE, SensorSample, "sensor_sample", SensorSampleMsg, Acquisition, true;
        /// The platforms' acceleration commands.
        MOTOR_COMMAND, MotorCommand, "motor_command", MotorCommandMsg, Motor,       true;
        /// The filter's state, covariance and health.
        ESTIMATE,      Estimate,     "estimate",      EstimateMsg,     Filter,      true;
        /// The integrated attitude, compensated and raw.
        ATTITUDE,      Attitude,     "attitude",      AttitudeMsg,     Attitude,    true;
        }
    };
}

topic_table!(declare_topics);

impl TopicId {
    /// Every data topic, in table order.
    pub const ALL: [TopicId; TOPICS.len()] = {
        let mut all = [TopicId::DeviceFrame; TOPICS.len()];
        let mut i = 0;
        while i < TOPICS.len() {
            all[i] = TOPICS[i].id;
            i += 1;
        }
        all
    };
    pub const COUNT: usize = TOPICS.len();

    pub fn spec(self) -> &'static TopicSpec {
        &TOPICS[self.index()]
    }

    pub fn name(self) -> &'static str {
        self.spec().name
    }

    pub fn publisher(self) -> ProcessId {
        self.spec().publisher
    }

    pub fn faultable(self) -> bool {
        self.spec().faultable
    }

    pub fn type_name(self) -> &'static str {
        (self.spec().type_name)()
    }

    pub fn size(self) -> usize {
        self.spec().size
    }

    /// Position in [`TOPICS`], for per-topic arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    pub fn from_name(name: &str) -> Option<TopicId> {
        TopicId::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The topics faults may be injected into.
    pub fn faultable_topics() -> impl Iterator<Item = TopicId> {
        TopicId::ALL.into_iter().filter(|t| t.faultable())
    }

    /// The topic's number in fault commands and events: its position among the faultable
    /// topics (also what seeds its injector).
    pub fn fault_code(self) -> u32 {
        TopicId::faultable_topics()
            .position(|t| t == self)
            .unwrap_or(0) as u32
    }

    pub fn from_fault_code(code: u32) -> Option<TopicId> {
        TopicId::faultable_topics().nth(code as usize)
    }

    /// The byte that tags the topic's records in the recorder's log.
    pub fn record_code(self) -> u8 {
        self.index() as u8 + 1
    }

    pub fn from_record_code(code: u8) -> Option<TopicId> {
        (code as usize)
            .checked_sub(1)
            .and_then(|i| TopicId::ALL.get(i).copied())
    }
}

/// The control-plane topics (launcher and processes), beside the data topics.
pub mod control_topic {
    /// Launcher to every process: start and shutdown.
    pub const CONTROL: &str = "control";
    /// `status/<process>`: one heartbeat topic per process.
    pub const STATUS: &str = "status";
    /// `credit/<process>`: in lockstep, the samples a process has taken, for the clock.
    pub const CREDIT: &str = "credit";
    /// `dimu inject` to the launcher: a fault to inject into the live run.
    pub const FAULT_REQUESTS: &str = "fault_requests";
    /// The launcher to every process: the faults of the run, scheduled and live.
    pub const FAULT_COMMANDS: &str = "fault_commands";
    /// `fault_events/<process>`: faults a process injected, and what it detected.
    pub const FAULT_EVENTS: &str = "fault_events";
}

/// A process of the pipeline, in the launcher's start order (consumers before producers, so
/// nothing is published before it is heard).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProcessId {
    Recorder,
    Attitude,
    Filter,
    Motor,
    Acquisition,
    Sim,
}

/// Where a process runs unless the scenario's `[pipeline]` says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DefaultPlacement {
    pub core: usize,
    /// `SCHED_FIFO` priority; 0 keeps the normal scheduler.
    pub fifo_priority: i32,
}

/// One row of the process table.
#[derive(Debug, Clone, Copy)]
pub struct ProcessSpec {
    pub id: ProcessId,
    pub name: &'static str,
    /// The topics it subscribes to. Its outputs are the topics whose row in
    /// [`crate::topic_table!`] names it as publisher ([`ProcessId::outputs`]).
    pub inputs: &'static [TopicId],
    /// Its latency stage's name in the run's files (`latency/<process>_<stage>_...`);
    /// `None`: it keeps no latency histograms.
    pub stage: Option<&'static str>,
    /// Whether its stage has a deadline of one sample period (counted as misses).
    pub has_deadline: bool,
    /// On the real-time path (the recorder is not: its own losses are reported apart).
    pub flight: bool,
    /// Paces the run: its sample index is the run's progress (the sim, the hardware).
    pub clock: bool,
    /// Its FINISHED completes the run (the recorder: it has seen every topic end).
    pub completes_run: bool,
    /// Whether the launcher may restart it (the sim is the hardware and the run's clock: a
    /// run without it has ended).
    pub restartable: bool,
    /// Whether a restarted process resumes from the last output the launcher kept (the
    /// filter: from its last estimate and covariance).
    pub resumes: bool,
    /// How long its heartbeat may be silent before it is declared hung.
    pub heartbeat_patience: Duration,
    pub default_placement: DefaultPlacement,
}

impl ProcessSpec {
    /// How long a restarted process may take to run again (to publish a RUNNING heartbeat)
    /// before the run stops: its heartbeat patience and the time to start a process, its
    /// IPC node and its ports ([`RESTART_ALLOWANCE`]).
    pub fn rejoin_patience(&self) -> Duration {
        self.heartbeat_patience + RESTART_ALLOWANCE
    }
}

/// Starting a process again before it can beat: its executable, its IPC node and ports
/// (a restart takes about 100 ms on a quiet machine, seconds under qemu).
pub const RESTART_ALLOWANCE: Duration = Duration::from_secs(2);

/// Heartbeats come every 100 ms; a flight process silent for this long has lost its own.
const FLIGHT_PATIENCE: Duration = Duration::from_millis(500);

const fn on(core: usize, fifo_priority: i32) -> DefaultPlacement {
    DefaultPlacement {
        core,
        fifo_priority,
    }
}

use TopicId as T;

/// What a row of [`PROCESSES`] does not say: a restartable flight process with no deadline,
/// no resumable state and the flight heartbeat patience.
const FLIGHT: ProcessSpec = ProcessSpec {
    id: ProcessId::Recorder,
    name: "",
    inputs: &[],
    stage: None,
    has_deadline: false,
    flight: true,
    clock: false,
    completes_run: false,
    restartable: true,
    resumes: false,
    heartbeat_patience: FLIGHT_PATIENCE,
    default_placement: on(0, 0),
};

/// Every process, in start order. Default placement: an onboard computer's two cores, the
/// hardware side (sim, acquisition, motor) and the recorder on core 0, the estimation
/// (filter, attitude) on core 1, so that a fault on the hardware side cannot starve the
/// estimator (all five flight processes on one core missed fewer deadlines in plain runs
/// but lost the estimator for 5 s when the motor or acquisition loop was slowed:
/// BENCHMARKS.md, FAULTS.md).
pub const PROCESSES: [ProcessSpec; 6] = [
    ProcessSpec {
        id: ProcessId::Recorder,
        name: "recorder",
        inputs: &T::ALL,
        stage: None,
        flight: false,
        completes_run: true,
        // It runs at the normal priority and flushes its files at the end: it may be
        // starved or busy for longer without being hung.
        heartbeat_patience: Duration::from_secs(5),
        default_placement: on(0, 0),
        ..FLIGHT
    },
    ProcessSpec {
        id: ProcessId::Attitude,
        name: "attitude",
        inputs: &[T::SensorSample, T::Estimate],
        stage: Some("attitude"),
        default_placement: on(1, 65),
        ..FLIGHT
    },
    ProcessSpec {
        id: ProcessId::Filter,
        name: "filter",
        inputs: &[T::SensorSample],
        stage: Some("estimate"),
        has_deadline: true,
        resumes: true,
        default_placement: on(1, 70),
        ..FLIGHT
    },
    ProcessSpec {
        id: ProcessId::Motor,
        name: "motor",
        inputs: &[T::SensorSample],
        stage: Some("command"),
        default_placement: on(0, 70),
        ..FLIGHT
    },
    ProcessSpec {
        id: ProcessId::Acquisition,
        name: "acquisition",
        inputs: &[T::DeviceFrame],
        stage: Some("sample"),
        default_placement: on(0, 75),
        ..FLIGHT
    },
    ProcessSpec {
        id: ProcessId::Sim,
        name: "sim",
        inputs: &[T::MotorCommand],
        stage: Some("frame"),
        clock: true,
        restartable: false,
        default_placement: on(0, 80),
        ..FLIGHT
    },
];

/// Whether `process`'s row of [`PROCESSES`] lists `topic` among its inputs; a `const fn`,
/// so that the runners check a stage's topics against the graph when they are compiled.
pub const fn reads(process: ProcessId, topic: TopicId) -> bool {
    lists(PROCESSES[process as usize].inputs, topic)
}

/// Whether `process` publishes `topic`: the topic's row in [`crate::topic_table!`] names it
/// (each topic has exactly one publisher, declared once, there).
pub const fn writes(process: ProcessId, topic: TopicId) -> bool {
    TOPICS[topic as usize].publisher as usize == process as usize
}

const fn lists(topics: &[TopicId], topic: TopicId) -> bool {
    let mut i = 0;
    while i < topics.len() {
        if topics[i] as usize == topic as usize {
            return true;
        }
        i += 1;
    }
    false
}

/// A port a process asked for that its row of the graph does not list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotInGraph {
    pub process: ProcessId,
    pub topic: TopicId,
    /// True for a subscriber, false for a publisher.
    pub input: bool,
}

impl std::fmt::Display for NotInGraph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (process, topic) = (self.process.name(), self.topic.name());
        if self.input {
            write!(
                f,
                "{process} subscribes to {topic}, which is not among its inputs in the graph \
                 (dimu_runtime::graph::PROCESSES)"
            )
        } else {
            write!(
                f,
                "{process} publishes {topic}, whose publisher in the graph is {} \
                 (dimu_runtime::topic_table!)",
                self.topic.publisher().name()
            )
        }
    }
}

impl std::error::Error for NotInGraph {}

/// Ok if `process`'s row lists `topic` as an input (`input`) or an output: what the runners
/// ask before they make a port.
pub fn check_port(process: ProcessId, topic: TopicId, input: bool) -> Result<(), NotInGraph> {
    let listed = if input {
        reads(process, topic)
    } else {
        writes(process, topic)
    };
    if listed {
        Ok(())
    } else {
        Err(NotInGraph {
            process,
            topic,
            input,
        })
    }
}

/// A process beside the pipeline that reads its topics (started by the launcher where the
/// scenario asks for it, never on the real-time path, never waited for).
#[derive(Debug, Clone, Copy)]
pub struct SidecarSpec {
    pub name: &'static str,
    pub inputs: &'static [TopicId],
    pub what: &'static str,
}

/// The sidecars: one row each, as [`PROCESSES`] has for the pipeline.
pub const SIDECARS: [SidecarSpec; 2] = [
    SidecarSpec {
        name: "live_view",
        inputs: &T::ALL,
        what: "the Foxglove live view (`dimu-live-view`)",
    },
    SidecarSpec {
        name: "telemetry",
        inputs: &T::ALL,
        what: "the ground link over Zenoh (`dimu-telemetry`)",
    },
];

/// The topics the run's verdict asks not to fall silent ([`dimu_core::verdict`]): the
/// hardware loop (device frames in, motor commands out) and the flight's products (the
/// estimate, the attitude). Not the sensor sample: the filter answers every one with an
/// estimate, so its silence is the estimate's, and a seventh reader on it would raise every
/// topic's subscriber budget ([`SUBSCRIBER_BUDGET`]: 10 MiB more shared memory per run).
/// Not the truth: a flight has none.
pub const FLIGHT_TOPICS: &[TopicId] = &[T::DeviceFrame, T::MotorCommand, T::Estimate, T::Attitude];

/// What the launcher itself reads: every flight topic, for the verdict (and the estimate:
/// a restarted filter resumes from the last).
pub const LAUNCHER_INPUTS: &[TopicId] = FLIGHT_TOPICS;

/// Subscribers a process may leave behind on a topic while it is restarted (its dead
/// predecessor not cleaned up yet), plus one for a diagnostic tool.
const SUBSCRIBER_HEADROOM: usize = 2;

/// Readers of `topic` in the graph: its processes, its sidecars and the launcher.
pub const fn readers_of(topic: TopicId) -> usize {
    let mut n = lists(LAUNCHER_INPUTS, topic) as usize;
    let mut i = 0;
    while i < PROCESSES.len() {
        n += lists(PROCESSES[i].inputs, topic) as usize;
        i += 1;
    }
    let mut i = 0;
    while i < SIDECARS.len() {
        n += lists(SIDECARS[i].inputs, topic) as usize;
        i += 1;
    }
    n
}

/// The subscribers every data topic must allow: the most readers any topic has in the
/// graph, plus headroom for a restart and a diagnostic tool. Computed, so that a new
/// sidecar or reader raises it (every participant of a topic must agree on it).
pub const SUBSCRIBER_BUDGET: usize = {
    let mut most = 0;
    let mut i = 0;
    while i < TopicId::ALL.len() {
        let n = readers_of(TopicId::ALL[i]);
        if n > most {
            most = n;
        }
        i += 1;
    }
    most + SUBSCRIBER_HEADROOM
};

impl ProcessId {
    /// Every process, in start order.
    pub const ALL: [ProcessId; PROCESSES.len()] = {
        let mut all = [ProcessId::Recorder; PROCESSES.len()];
        let mut i = 0;
        while i < PROCESSES.len() {
            all[i] = PROCESSES[i].id;
            i += 1;
        }
        all
    };

    pub fn spec(self) -> &'static ProcessSpec {
        &PROCESSES[self as usize]
    }

    pub fn name(self) -> &'static str {
        self.spec().name
    }

    pub fn from_name(name: &str) -> Option<ProcessId> {
        ProcessId::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The process's number in fault commands and events.
    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<ProcessId> {
        ProcessId::ALL.get(code as usize).copied()
    }

    /// The topics it publishes, in table order (from the publisher column of the topic
    /// table).
    pub fn outputs(self) -> Vec<TopicId> {
        TopicId::ALL
            .into_iter()
            .filter(|&t| writes(self, t))
            .collect()
    }

    /// Its latency files' stem, `<process>_<stage>`, where it keeps latency.
    pub fn stage_key(self) -> Option<String> {
        self.spec()
            .stage
            .map(|stage| format!("{}_{stage}", self.name()))
    }

    /// Every process name, comma-separated (for error messages).
    pub fn names() -> String {
        ProcessId::ALL.map(ProcessId::name).join(", ")
    }
}

/// The graph as the README shows it: one row per process (a test checks that the README
/// holds exactly this table).
pub fn markdown_table() -> String {
    let topics = |ids: &[TopicId]| {
        if ids.is_empty() {
            "-".to_string()
        } else if ids.len() == TopicId::COUNT {
            "every topic".to_string()
        } else {
            ids.iter().map(|t| t.name()).collect::<Vec<_>>().join(", ")
        }
    };
    let mut out = String::from(
        "| process | inputs | outputs | deadline | restart | resumes | heartbeat | default core, FIFO |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for p in &PROCESSES {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} ms | {}, {} |\n",
            p.name,
            topics(p.inputs),
            topics(&p.id.outputs()),
            if p.has_deadline { "1 period" } else { "-" },
            if p.restartable {
                "by policy"
            } else {
                "never (the run's clock)"
            },
            if p.resumes { "last estimate" } else { "-" },
            p.heartbeat_patience.as_millis(),
            p.default_placement.core,
            p.default_placement.fifo_priority,
        ));
    }
    out.push_str(
        "\n| sidecar | inputs | what |\n\
         |---|---|---|\n",
    );
    for s in &SIDECARS {
        out.push_str(&format!(
            "| {} | {} | {} |\n",
            s.name,
            topics(s.inputs),
            s.what
        ));
    }
    out.push_str(
        "\n| topic | message | publisher | faults |\n\
         |---|---|---|---|\n",
    );
    for t in &TOPICS {
        out.push_str(&format!(
            "| {} | `{}` | {} | {} |\n",
            t.name,
            t.message,
            t.publisher.name(),
            if t.faultable { "yes" } else { "no" },
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_in_declaration_order() {
        for (i, t) in TOPICS.iter().enumerate() {
            assert_eq!(t.id.index(), i);
            assert_eq!(TopicId::from_name(t.name), Some(t.id));
            assert_eq!(TopicId::from_record_code(t.id.record_code()), Some(t.id));
        }
        for (i, p) in PROCESSES.iter().enumerate() {
            assert_eq!(p.id as usize, i);
            assert_eq!(ProcessId::from_name(p.name), Some(p.id));
            assert_eq!(ProcessId::from_code(p.id.code()), Some(p.id));
        }
        assert_eq!(TopicId::from_record_code(0), None);
        assert_eq!(TopicId::from_record_code(TopicId::COUNT as u8 + 1), None);
    }

    #[test]
    fn every_topic_has_one_publisher_and_every_process_a_port() {
        for t in TopicId::ALL {
            let publishers: Vec<_> = ProcessId::ALL
                .into_iter()
                .filter(|p| p.outputs().contains(&t))
                .collect();
            assert_eq!(
                publishers,
                vec![t.publisher()],
                "{} has one publisher",
                t.name()
            );
        }
        assert_eq!(
            ProcessId::Sim.outputs(),
            vec![TopicId::DeviceFrame, TopicId::Truth]
        );
        assert!(ProcessId::Recorder.outputs().is_empty());
        for p in &PROCESSES {
            assert!(
                !p.inputs.is_empty() || !p.id.outputs().is_empty(),
                "{} has no port",
                p.name
            );
        }
    }

    /// The README shows the graph as `dimu graph` prints it: a change to the graph that
    /// is not in the README fails here.
    #[test]
    fn the_readme_holds_the_graph() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md");
        let readme = std::fs::read_to_string(path).expect("reading the README");
        assert!(
            readme.contains(&markdown_table()),
            "README.md does not hold the graph; paste the output of `dimu graph`:\n{}",
            markdown_table()
        );
    }

    /// The runners ask the graph before they make a port: a stage whose topic is not in its
    /// process's row is refused at start, naming both.
    #[test]
    fn a_port_outside_the_row_is_refused() {
        assert_eq!(
            check_port(ProcessId::Filter, TopicId::SensorSample, true),
            Ok(())
        );
        assert_eq!(
            check_port(ProcessId::Filter, TopicId::Estimate, false),
            Ok(())
        );
        let refused = check_port(ProcessId::Filter, TopicId::Attitude, true).unwrap_err();
        assert_eq!(
            refused.to_string(),
            "filter subscribes to attitude, which is not among its inputs in the graph \
             (dimu_runtime::graph::PROCESSES)"
        );
        assert!(check_port(ProcessId::Filter, TopicId::SensorSample, false).is_err());
        assert!(check_port(ProcessId::Motor, TopicId::Estimate, true).is_err());
        for p in &PROCESSES {
            for t in TopicId::ALL {
                assert_eq!(check_port(p.id, t, true).is_ok(), p.inputs.contains(&t));
                assert_eq!(
                    check_port(p.id, t, false).is_ok(),
                    p.id.outputs().contains(&t)
                );
            }
        }
    }

    /// The budget follows the graph: the sensor sample's readers (filter, attitude, motor,
    /// recorder, both sidecars) plus the headroom.
    #[test]
    fn the_subscriber_budget_is_the_graphs() {
        assert_eq!(readers_of(TopicId::SensorSample), 6);
        assert_eq!(
            readers_of(TopicId::Estimate),
            5,
            "attitude, recorder, sidecars, launcher"
        );
        assert_eq!(SUBSCRIBER_BUDGET, 6 + SUBSCRIBER_HEADROOM);
    }

    #[test]
    fn fault_codes_number_the_faultable_topics() {
        let faultable: Vec<_> = TopicId::faultable_topics().collect();
        assert!(!faultable.contains(&TopicId::Truth));
        for (i, t) in faultable.into_iter().enumerate() {
            assert_eq!(t.fault_code(), i as u32);
            assert_eq!(TopicId::from_fault_code(i as u32), Some(t));
        }
    }
}
