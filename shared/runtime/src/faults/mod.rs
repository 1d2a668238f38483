//! Fault injection and detection: what a fault is ([`spec`], the core's one fault
//! vocabulary with the graph's topics and processes), the scenario's schedule
//! ([`schedule`]), a fault as a command message ([`wire`]), how it acts on a topic at its
//! publisher ([`inject`]), what a message offers faults and checks ([`payload`]), and what
//! the flight processes check to find faults ([`detect`]).
pub mod detect;
pub mod inject;
pub mod payload;
pub mod schedule;
pub mod spec;
pub mod wire;

pub use detect::{
    Detection, Findings, InputMonitor, JumpReference, MonitorConfig, estimate_jumped,
};
pub use inject::{TopicInjector, Transition};
pub use payload::{DataLimits, DataProblem, FaultPayload};
pub use spec::{
    FaultError, FaultKind, FaultParams, FaultSpec, FaultTarget, applied_by, parse_words,
};
