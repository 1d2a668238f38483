//! What every pipeline process shares: its command line ([`args`]), the run context (node,
//! status heartbeats, start and shutdown, [`context`]), the generic runner of a stage that
//! answers one input with one output ([`stage`]), its side of faults ([`fault_hub`]), and
//! conversions between core types and messages ([`convert`]). The math stays in
//! `dimu_core`; a process holds only its domain decision.
pub mod args;
pub mod attitude_task;
pub mod context;
pub mod convert;
pub mod credits;
pub mod fault_hub;
pub mod footprint;
pub mod log;
pub mod resume;
pub mod setup;
pub mod stage;

pub use args::ProcessArgs;
pub use context::{
    Flow, ProcessContext, Progress, lagging_qos, pipeline_qos, run_process, serve, status_topic,
};
