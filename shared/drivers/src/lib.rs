//! `dimu-drivers`: the onboard software's side of the Linux kernel's documented userspace
//! ABIs, in pure Rust (no C library):
//!
//! - [`iio`]: buffered IIO gyros (ADIS16470/7x, BMI088-gyro-like), sysfs-bus-iio and the
//!   IIO char device, to [`dimu_core::devices::DeviceReading`]s in rad/s or rad;
//! - [`counter`]: generic counters (quadrature encoders), sysfs-bus-counter and
//!   `struct counter_event` from the counter char device, to angle readings;
//! - [`pwm`]: sysfs PWM (sysfs-class-pwm) and a [`pwm::MotorDrive`] mapping a signed
//!   command to duty cycle and direction;
//! - [`fake`]: a fake sysfs and /dev tree for tests, here and in other crates;
//! - [`record_stream`]: scans and events read without blocking (`poll(2)` with a timeout);
//! - [`scenario`]: the devices a scenario's `[hardware]` section names, opened;
//! - [`feed`]: the simulator's end of a fake device;
//! - [`simulated`]: the fake devices a mixed setup's simulated sensing devices are.
//!
//! Every sysfs root and /dev root is a parameter, so nothing here assumes `/sys` or `/dev`.

#![deny(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod clock;
pub mod counter;
pub mod error;
pub mod fake;
pub mod feed;
pub mod iio;
pub mod pwm;
pub mod record_stream;
pub mod scenario;
pub mod simulated;
mod stream;
pub mod sysfs;

pub use error::{DriverError, Result};
