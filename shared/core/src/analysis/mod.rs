//! Offline analysis: Monte Carlo consistency, covariance studies, and the effect of timing.
pub mod chi_square;
pub mod covariance;
pub mod device_campaign;
pub mod montecarlo;
pub mod timing_trap;
