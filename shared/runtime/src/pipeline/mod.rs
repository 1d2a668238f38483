//! What every pipeline process shares: its command line ([`args`]), how it is run
//! ([`runner`]: a process builds one shape from a narrow setup, and the runner of that shape,
//! in [`stage`], [`device_source`] or [`sink`], owns its loop and its run context; a
//! stage's further topics are [`SideOutput`]s), its side
//! of faults ([`fault_hub`]), and conversions between core types and messages ([`convert`]). The math stays in
//! `dimu_core`; a process holds only its domain decision.
pub mod args;
mod context;
pub mod convert;
pub mod credits;
pub mod device_source;
pub mod fault_hub;
pub mod footprint;
pub mod log;
pub mod resume;
pub mod runner;
pub mod setup;
pub mod side_output;
pub mod sink;
pub mod stage;

pub use args::ProcessArgs;
pub use context::{Progress, RECORDER_BUFFER, lagging_qos, pipeline_qos, status_topic};
pub use runner::{
    Ports, Runner, StageSetup, run, run_join_stage, run_paced_source, run_sink, run_stage,
};
pub use side_output::SideOutput;
