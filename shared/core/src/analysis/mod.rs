//! Offline analysis: Monte Carlo consistency, covariance studies, the effect of timing, and
//! a gyro's Allan deviation.
pub mod allan;
pub mod chi_square;
pub mod covariance;
pub mod device_campaign;
pub mod montecarlo;
pub mod timing_trap;
