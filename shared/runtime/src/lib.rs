//! Runtime of the dual rotating-IMU pipeline, on top of [`dimu_core`]: everything a process
//! needs around the math, and nothing of the math itself.
//!
//! * [`messages`]: the fixed-size `#[repr(C)]` samples the processes exchange, each declared
//!   once; [`plain`]: their little-endian byte encoding and layout, made from the declaration.
//! * [`ipc`]: iceoryx2 shared memory (nodes, typed publishers and subscribers, waiting).
//! * [`rt`]: pinning, `SCHED_FIFO`, `mlockall`, absolute-deadline sleeps; [`platform`]: what
//!   the machine did meanwhile (the hypervisor's steal); [`idle`]: holding
//!   `/dev/cpu_dma_latency`; [`sd_notify`]: telling systemd the run is ready and healthy.
//! * [`latency`]: per-stage HdrHistograms and deadline misses.
//! * [`graph`]: the pipeline's topics and processes, declared once; [`placement`]: where
//!   each process runs.
//! * [`faults`]: fault schedules, their injection at a topic's publisher, the input checks.
//! * [`health_record`]: the filter's health events (the spare logic's), written for the
//!   report after the run.
//! * [`pipeline`]: what every process shares: its run context and event loop, the stage
//!   runner, its side of faults ([`pipeline::fault_hub`]).
//!
//! The recorder (the run's log, CSV files, summary and MCAP files), the fault assessment
//! after a run and the sidecars' attachment to a run are the crate `dimu-recording`, above
//! this one, so that the processes that neither record nor replay do not link `mcap` and
//! `zstd`.
pub mod faults;
pub mod forensics;
pub mod graph;
pub mod health_record;
pub mod idle;
pub mod ipc;
pub mod latency;
pub mod messages;
pub mod pipeline;
pub mod placement;
pub mod plain;
pub mod platform;
pub mod probe;
pub mod rt;
pub mod sd_notify;
