//! Estimation core of the dual rotating-IMU attitude system.
//!
//! Functional core: scenario and units ([`scenario`], [`units`]), frames ([`frames`]), the
//! truth model ([`motion`], [`sensors`], [`simulator`]), the 27-state filter ([`state`],
//! [`filter`]), attitude integration ([`attitude`]), offline analysis ([`analysis`]), and the
//! IPC helpers for the multiprocess pipeline ([`ipc`]).
pub mod analysis;
pub mod attitude;
pub mod faults;
pub mod filter;
pub mod frames;
pub mod ipc;
pub mod latency;
pub mod messages;
pub mod motion;
pub mod motor;
pub mod offline;
pub mod pipeline;
pub mod platform;
pub mod recorder;
pub mod regressor;
pub mod rt;
pub mod scenario;
pub mod sensors;
pub mod simulator;
pub mod state;
pub mod units;
