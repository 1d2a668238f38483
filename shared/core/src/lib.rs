//! Estimation core of the dual rotating-IMU attitude system: plain functions and types, no
//! IPC, real-time, histogram or OS dependency, so that tests, the offline commands and the
//! pipeline's processes run the same code.
//!
//! * Scenario and units: [`scenario`] (the file model, datasheet units converted once, at
//!   load), [`units`].
//! * Frames and the truth model: [`frames`], [`motion`], [`sensors`], [`simulator`], and the
//!   platforms' position loop [`motor`], made safe against a failed encoder by
//!   [`motor_safety`].
//! * The devices as the computer sees them, each on its own clock, and the acquisition's
//!   alignment of their streams into the filter's [`sample`]: [`devices`].
//! * The 27-state filter: [`state`], [`regressor`], [`filter`], and its innovation
//!   [`guard`] against wrong but plausible data.
//! * Attitude integration: [`attitude`], and which unit carries it over each sample, for the
//!   offline run and the pipeline alike: [`attitude_stepper`].
//! * Offline runs and their analysis: [`offline`], [`analysis`], the estimates' [`fingerprint`];
//!   the run's clock: [`timing`].
//! * Faults, one vocabulary for a scenario's `[[fault]]` tables and `dimu inject`: the
//!   hardware's (applied by the simulator, [`devices`]) and the pipeline's: [`faults`].
//! * The ground link's settings (`[telemetry]`): [`telemetry`].
pub mod analysis;
pub mod attitude;
pub mod attitude_stepper;
pub mod devices;
pub mod faults;
pub mod filter;
pub mod fingerprint;
pub mod forensics;
pub mod frames;
pub mod guard;
pub mod health;
pub mod motion;
pub mod motor;
pub mod motor_safety;
pub mod offline;
pub mod recording;
pub mod regressor;
pub mod sample;
pub mod scenario;
pub mod sensors;
pub mod simulator;
pub mod state;
pub mod telemetry;
pub mod timing;
pub mod units;
pub mod verdict;
