//! Sysfs PWM (Documentation/ABI/testing/sysfs-class-pwm): export a channel of a
//! `pwmchipN`, set its period, duty cycle, polarity and enable; and a [`MotorDrive`]
//! mapping a signed command (e.g. an acceleration, rad/s²) to duty cycle and direction.

pub mod chip;
pub mod motor;
pub mod state;

pub use chip::{Polarity, PwmChannel, PwmChip, pwm_class_dir};
pub use motor::{Direction, DriveOutput, MotorDrive, MotorDriveConfig, plan_drive};
pub use state::{PwmState, PwmWrite, writes_to_rest};
