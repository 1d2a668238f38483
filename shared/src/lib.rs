//! Estimation core of the dual rotating-IMU attitude system.
pub mod ipc;
pub mod units;
