//! Offline analysis: Monte Carlo consistency, covariance studies, the effect of timing, a
//! gyro's Allan deviation, and the spare's false alarms over clean flights.
pub mod allan;
pub mod chi_square;
pub mod covariance;
pub mod device_campaign;
pub mod false_alarms;
pub mod montecarlo;
pub mod timing_trap;
