//! The recording of the pipeline, on top of [`dimu_runtime`]; a crate of its own so that the
//! processes that neither record nor replay (acquisition, motor, filter, attitude) do not link
//! `mcap` and its `zstd`.
//!
//! The recorder: every message of the pipeline's data topics into a binary log, the CSV files
//! of the offline `simulate` command, and a JSON summary of the run.
//!
//! * [`log`]: the binary log format, [`LogWriter`] and [`LogReader`] (damage-tolerant).
//! * [`codec`] and [`record`]: a message's bytes in the log (made by its declaration in
//!   [`dimu_runtime::messages`]), and [`Record`], one message of any
//!   recorded topic.
//! * [`join`]: truth, estimate and attitude of one sample arrive on different topics; the
//!   bounded [`SampleJoin`] pairs them by `sample_index`.
//! * [`csv`]: `estimates.csv` (decimated, the columns of `simulate`), `sensor_samples.csv`,
//!   `motor_commands.csv`.
//! * [`mcap`]: the same run as an MCAP file (`run.mcap`) that Foxglove opens, and its reader.
//! * [`summary`]: `recorder_summary.json` ([`RunSummary`]).
//! * [`disk`]: the scenario's `[recording]` limits applied to the run folder; reached, the
//!   recording stops and the run goes on ([`RecordingStopped`]).
//! * [`sink`]: [`RunRecorder`], all of the above in one run folder; [`queue`]: [`RecordQueue`],
//!   the non-blocking hand-over to the writer thread that owns it; [`end_of_run`]: when a run's
//!   recording is complete.
//!
//! Above the recorder:
//!
//! * [`assess`]: after a run, each fault's detection, response and recovery, from the
//!   launcher's fault log and the recorder's log.
//! * [`sidecar`]: what a process beside the pipeline (live view, telemetry) needs to attach
//!   to a running `dimu run`.
pub mod assess;
pub mod codec;
pub mod crc;
pub mod csv;
pub mod disk;
pub mod end_of_run;
pub mod error;
pub mod inputs;
pub mod join;
pub mod log;
pub mod mcap;
pub mod queue;
pub mod record;
pub mod sidecar;
pub mod sink;
pub mod summary;

/// Bytes the recorder's files buffer before each `write(2)`. Small on purpose: a kernel
/// without preemption (this VM's boots with `Dynamic Preempt: none`) finishes a system call
/// before it lets a real-time task on the same core run, so one 1 MiB write (152 samples of
/// records) held core 0 for about a millisecond, against the sim, acquisition and motor
/// there, whatever their priority: at 2 kHz, 984 deadline misses in 60 s with 1 MiB, 184
/// with 64 KiB, in runs minutes apart. 64 KiB is about a hundred writes a second at 1 kHz.
pub const WRITE_CHUNK_BYTES: usize = 64 * 1024;

pub use codec::Encoded;
pub use disk::{RecordingStopped, StopCause};
pub use end_of_run::EndOfRun;
pub use error::RecorderError;
pub use inputs::{RecordSource, subscribe_all};
pub use join::{Row, SampleJoin};
pub use log::{LogError, LogProblem, LogReader, LogWriter, read_log};
pub use queue::RecordQueue;
pub use record::{LogMessage, PerTopic, Record, RecordView};
pub use sink::{RecorderOptions, RunRecorder};
pub use summary::{InputStats, RunSummary, StopReason, TopicInput};
