//! Offline analysis: Monte Carlo consistency and covariance studies.
pub mod chi_square;
pub mod covariance;
pub mod montecarlo;
