//! A motor driven by one PWM channel: a signed command (e.g. platform acceleration,
//! rad/s²) mapped linearly from `0..=max_command` in magnitude to a duty cycle of
//! `0..=period_ns`, its sign on a direction GPIO (legacy sysfs GPIO `value` file,
//! Documentation/ABI/obsolete/sysfs-gpio: `1` for negative commands) or, without one, on
//! the PWM polarity (`inversed` for negative commands; for a stage that reads an inverted
//! waveform as reverse).

use std::path::PathBuf;

use crate::error::{DriverError, Result};
use crate::pwm::chip::{Polarity, PwmChannel};
use crate::pwm::state::writes_to_rest;
use crate::sysfs;

/// Where the command's sign goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Direction {
    /// A GPIO `value` file: `1` for negative commands, `0` otherwise.
    Gpio(PathBuf),
    /// The PWM polarity: `inversed` for negative commands, `normal` otherwise.
    Polarity,
}

/// A motor drive's fixed parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorDriveConfig {
    /// The PWM period, ns.
    pub period_ns: u64,
    /// The command magnitude that gives a duty cycle of one full period (e.g. rad/s²);
    /// larger commands are clamped to it.
    pub max_command: f64,
    /// Where the sign goes.
    pub direction: Direction,
}

/// What a command became.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// The duty cycle written, ns.
    pub duty_ns: u64,
    /// Whether the command was negative (direction `1`, or polarity `inversed`).
    pub negative: bool,
    /// Whether the command exceeded `max_command` in magnitude and was clamped.
    pub clamped: bool,
    /// The command after clamping.
    pub applied_command: f64,
}

/// The output for `command` under `config`, without touching any file. Errors on a
/// non-finite command or an unusable config.
pub fn plan_drive(config: &MotorDriveConfig, command: f64) -> Result<DriveOutput> {
    validate(config)?;
    if !command.is_finite() {
        return Err(DriverError::InvalidArgument(format!(
            "motor command {command} is not a finite number"
        )));
    }
    let limit = config.max_command;
    let clamped = command.abs() > limit;
    let applied = command.clamp(-limit, limit);
    let fraction = applied.abs() / limit;
    let duty_ns = ((fraction * config.period_ns as f64).round() as u64).min(config.period_ns);
    Ok(DriveOutput {
        duty_ns,
        negative: applied < 0.0,
        clamped,
        applied_command: applied,
    })
}

fn validate(config: &MotorDriveConfig) -> Result<()> {
    if config.period_ns == 0 {
        return Err(DriverError::InvalidArgument(
            "PWM period must be positive".to_string(),
        ));
    }
    if !(config.max_command.is_finite() && config.max_command > 0.0) {
        return Err(DriverError::InvalidArgument(format!(
            "max command {} is not a positive number",
            config.max_command
        )));
    }
    Ok(())
}

/// A PWM channel driving a motor. Disabled (duty 0, enable 0) on drop.
#[derive(Debug)]
pub struct MotorDrive {
    channel: PwmChannel,
    config: MotorDriveConfig,
    negative: bool,
    enabled: bool,
}

impl MotorDrive {
    /// Sets the channel up at rest and enables it: from the state read back, the writes of
    /// [`writes_to_rest`] (the period first on a fresh export, which an older kernel
    /// requires), direction `0`, `enable` 1.
    pub fn new(channel: PwmChannel, config: MotorDriveConfig) -> Result<MotorDrive> {
        validate(&config)?;
        let mut drive = MotorDrive {
            channel,
            config,
            negative: false,
            enabled: false,
        };
        drive.enable()?;
        Ok(drive)
    }

    /// (Re-)enables the drive at rest, as [`MotorDrive::new`] does.
    pub fn enable(&mut self) -> Result<()> {
        let current = self.channel.state()?;
        for write in writes_to_rest(current, self.config.period_ns) {
            self.channel.write(write)?;
        }
        if let Direction::Gpio(path) = &self.config.direction {
            sysfs::write_attr(path, "0")?;
        }
        self.negative = false;
        self.channel.enable()?;
        self.enabled = true;
        Ok(())
    }

    /// The channel driven.
    pub fn channel(&self) -> &PwmChannel {
        &self.channel
    }

    /// The parameters.
    pub fn config(&self) -> &MotorDriveConfig {
        &self.config
    }

    /// Whether the drive is enabled.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Applies `command`: clamps it, writes the direction when the sign changes (duty 0
    /// first, so the reversal happens at rest) and the duty cycle. A zero command keeps the
    /// current direction. Errors (writing nothing) on a non-finite command or a disabled
    /// drive.
    pub fn command(&mut self, command: f64) -> Result<DriveOutput> {
        if !self.enabled {
            return Err(DriverError::InvalidArgument(
                "motor drive is disabled; call enable() first".to_string(),
            ));
        }
        let out = plan_drive(&self.config, command)?;
        let negative = if out.applied_command == 0.0 {
            self.negative
        } else {
            out.negative
        };
        if negative != self.negative {
            self.channel.set_duty_cycle_ns(0)?;
            self.set_direction(negative)?;
            self.negative = negative;
        }
        self.channel.set_duty_cycle_ns(out.duty_ns)?;
        Ok(out)
    }

    /// `duty_cycle` 0, then `enable` 0.
    pub fn disable(&mut self) -> Result<()> {
        let duty = self.channel.set_duty_cycle_ns(0);
        let enable = self.channel.disable();
        self.enabled = false;
        duty.and(enable)
    }

    fn set_direction(&self, negative: bool) -> Result<()> {
        match &self.config.direction {
            Direction::Gpio(path) => sysfs::write_attr(path, if negative { "1" } else { "0" }),
            Direction::Polarity => {
                // Polarity changes are refused by many drivers while enabled.
                self.channel.disable()?;
                self.channel.set_polarity(if negative {
                    Polarity::Inversed
                } else {
                    Polarity::Normal
                })?;
                self.channel.enable()
            }
        }
    }
}

impl Drop for MotorDrive {
    fn drop(&mut self) {
        if self.enabled {
            let _ = self.disable();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> MotorDriveConfig {
        MotorDriveConfig {
            period_ns: 50_000,
            max_command: 20.0,
            direction: Direction::Polarity,
        }
    }

    #[test]
    fn linear_map_and_clamp() {
        let o = plan_drive(&cfg(), 5.0).unwrap();
        assert_eq!((o.duty_ns, o.negative, o.clamped), (12_500, false, false));
        let o = plan_drive(&cfg(), -30.0).unwrap();
        assert_eq!((o.duty_ns, o.negative, o.clamped), (50_000, true, true));
        assert_eq!(o.applied_command, -20.0);
        assert!(plan_drive(&cfg(), f64::NAN).is_err());
        let bad = MotorDriveConfig {
            max_command: 0.0,
            ..cfg()
        };
        assert!(plan_drive(&bad, 1.0).is_err());
    }
}
