//! A PWM chip and its channels in sysfs: `<sys>/class/pwm/pwmchipN/{npwm,export,unexport}`
//! and `pwmchipN/pwmM/{period,duty_cycle,polarity,enable}`, times in ns
//! (Documentation/ABI/testing/sysfs-class-pwm).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::error::{DriverError, Result};
use crate::pwm::state::{PwmState, PwmWrite};
use crate::sysfs;

/// `<sys>/class/pwm`.
pub fn pwm_class_dir(sys_root: &Path) -> PathBuf {
    sys_root.join("class/pwm")
}

/// How long [`PwmChip::export`] waits for `pwmM/` to appear after writing `export`.
const EXPORT_WAIT: Duration = Duration::from_millis(500);

/// A PWM chip.
#[derive(Debug, Clone)]
pub struct PwmChip {
    index: u32,
    dir: PathBuf,
}

impl PwmChip {
    /// `<sys_root>/class/pwm/pwmchip<index>`.
    pub fn open(sys_root: &Path, index: u32) -> Result<PwmChip> {
        let root = pwm_class_dir(sys_root);
        let dir = root.join(format!("pwmchip{index}"));
        if !dir.is_dir() {
            let found = if root.is_dir() {
                sysfs::list_dir(&root)?
            } else {
                Vec::new()
            };
            return Err(DriverError::DeviceNotFound {
                subsystem: "pwm",
                wanted: format!("pwmchip{index}"),
                root,
                found,
            });
        }
        Ok(PwmChip { index, dir })
    }

    /// N of `pwmchipN`.
    pub fn index(&self) -> u32 {
        self.index
    }

    /// `<sys>/class/pwm/pwmchipN`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `npwm`: the number of channels.
    pub fn npwm(&self) -> Result<u32> {
        sysfs::read_parsed(&self.dir.join("npwm"), "a channel count (unsigned integer)")
    }

    /// Channel `channel`, exported first (writing its number to `export`) unless `pwmM/`
    /// already exists.
    pub fn export(&self, channel: u32) -> Result<PwmChannel> {
        let dir = self.dir.join(format!("pwm{channel}"));
        if !dir.is_dir() {
            let npwm = self.npwm()?;
            if channel >= npwm {
                return Err(DriverError::ChannelNotFound {
                    device: format!("pwmchip{}", self.index),
                    channel: format!("pwm{channel}"),
                    dir: self.dir.clone(),
                    available: (0..npwm).map(|m| format!("pwm{m}")).collect(),
                });
            }
            sysfs::write_attr(&self.dir.join("export"), &channel.to_string())?;
            let start = Instant::now();
            while !dir.is_dir() {
                if start.elapsed() > EXPORT_WAIT {
                    return Err(DriverError::ChannelNotFound {
                        device: format!("pwmchip{}", self.index),
                        channel: format!(
                            "pwm{channel} (exported, but the directory did not appear)"
                        ),
                        dir: self.dir.clone(),
                        available: sysfs::list_dir(&self.dir)?
                            .into_iter()
                            .filter(|n| sysfs::index_after(n, "pwm").is_some())
                            .collect(),
                    });
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        Ok(PwmChannel { dir })
    }
}

/// A PWM output's polarity (`pwmM/polarity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Polarity {
    /// `normal`: high for `duty_cycle` of each period.
    #[default]
    Normal,
    /// `inversed`: low for `duty_cycle` of each period.
    Inversed,
}

impl Polarity {
    /// The sysfs text.
    pub fn as_str(self) -> &'static str {
        match self {
            Polarity::Normal => "normal",
            Polarity::Inversed => "inversed",
        }
    }
}

/// An exported PWM channel: `pwmchipN/pwmM/`.
#[derive(Debug, Clone)]
pub struct PwmChannel {
    dir: PathBuf,
}

impl PwmChannel {
    /// `pwmchipN/pwmM`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `period`, ns.
    pub fn period_ns(&self) -> Result<u64> {
        sysfs::read_parsed(&self.dir.join("period"), "a period, ns")
    }

    /// Writes `period`, ns (the kernel refuses a period below the current duty cycle).
    pub fn set_period_ns(&self, period_ns: u64) -> Result<()> {
        sysfs::write_attr(&self.dir.join("period"), &period_ns.to_string())
    }

    /// `duty_cycle`, ns.
    pub fn duty_cycle_ns(&self) -> Result<u64> {
        sysfs::read_parsed(&self.dir.join("duty_cycle"), "a duty cycle, ns")
    }

    /// Writes `duty_cycle`, ns (at most the period).
    pub fn set_duty_cycle_ns(&self, duty_ns: u64) -> Result<()> {
        sysfs::write_attr(&self.dir.join("duty_cycle"), &duty_ns.to_string())
    }

    /// `polarity`.
    pub fn polarity(&self) -> Result<Polarity> {
        let path = self.dir.join("polarity");
        match sysfs::read_trimmed(&path)?.as_str() {
            "normal" => Ok(Polarity::Normal),
            "inversed" => Ok(Polarity::Inversed),
            other => Err(DriverError::BadValue {
                path,
                text: other.to_string(),
                what: "`normal` or `inversed`",
            }),
        }
    }

    /// Writes `polarity` (many drivers accept it only while disabled).
    pub fn set_polarity(&self, polarity: Polarity) -> Result<()> {
        sysfs::write_attr(&self.dir.join("polarity"), polarity.as_str())
    }

    /// `enable`.
    pub fn is_enabled(&self) -> Result<bool> {
        sysfs::read_bool(&self.dir.join("enable"))
    }

    /// `enable` = 1.
    pub fn enable(&self) -> Result<()> {
        sysfs::write_attr(&self.dir.join("enable"), "1")
    }

    /// `enable` = 0.
    pub fn disable(&self) -> Result<()> {
        sysfs::write_attr(&self.dir.join("enable"), "0")
    }

    /// The four attributes read back.
    pub fn state(&self) -> Result<PwmState> {
        Ok(PwmState {
            period_ns: self.period_ns()?,
            duty_ns: self.duty_cycle_ns()?,
            polarity: self.polarity()?,
            enabled: self.is_enabled()?,
        })
    }

    /// One attribute written.
    pub fn write(&self, write: PwmWrite) -> Result<()> {
        match write {
            PwmWrite::Period(ns) => self.set_period_ns(ns),
            PwmWrite::Duty(ns) => self.set_duty_cycle_ns(ns),
            PwmWrite::Polarity(polarity) => self.set_polarity(polarity),
            PwmWrite::Enable(true) => self.enable(),
            PwmWrite::Enable(false) => self.disable(),
        }
    }
}
