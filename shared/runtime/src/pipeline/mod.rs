//! Wiring shared by the pipeline's processes: their command line, the run context (node,
//! status heartbeats, start and shutdown), and conversions between library types and
//! messages. The math stays in the library modules; a process's `main` only wires topics.
pub mod args;
pub mod attitude_task;
pub mod context;
pub mod convert;
pub mod faults;
pub mod log;
pub mod resume;

pub use args::ProcessArgs;
pub use context::{Flow, ProcessContext, Progress, pipeline_qos, run_process, serve, status_topic};
