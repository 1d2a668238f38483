//! Fake PWM chips: `<sys>/class/pwm/pwmchipN/` (sysfs-class-pwm) with channels already
//! exported, since a fake tree cannot react to `export`.

use std::path::PathBuf;

use crate::error::Result;
use crate::fake::{FakeTree, next_index, write_file};
use crate::pwm::pwm_class_dir;
use crate::sysfs;

/// A fake PWM chip in a tree.
#[derive(Debug, Clone)]
pub struct FakePwmChip {
    /// N of `pwmchipN`.
    pub index: u32,
    /// `<sys>/class/pwm/pwmchipN`.
    pub dir: PathBuf,
}

impl FakePwmChip {
    /// `pwmchipN/pwm<channel>`.
    pub fn channel_dir(&self, channel: u32) -> PathBuf {
        self.dir.join(format!("pwm{channel}"))
    }

    /// The trimmed text of `pwm<channel>/<attr>` (`period`, `duty_cycle`, `polarity`,
    /// `enable`).
    pub fn attr(&self, channel: u32, attr: &str) -> Result<String> {
        sysfs::read_trimmed(&self.channel_dir(channel).join(attr))
    }
}

impl FakeTree {
    /// Adds a chip with `npwm` channels: `npwm`, `export`, `unexport`, and for each of
    /// `exported` the directory `pwmM/{period,duty_cycle,polarity,enable,capture}` as a
    /// fresh export leaves it (0, 0, `normal`, 0).
    pub fn add_pwm_chip(&self, npwm: u32, exported: &[u32]) -> Result<FakePwmChip> {
        let root = pwm_class_dir(self.sys_root());
        let index = next_index(&root, "pwmchip")?;
        let dir = root.join(format!("pwmchip{index}"));
        write_file(&dir.join("npwm"), &format!("{npwm}\n"))?;
        write_file(&dir.join("export"), "")?;
        write_file(&dir.join("unexport"), "")?;
        let chip = FakePwmChip { index, dir };
        for &m in exported {
            let ch = chip.channel_dir(m);
            for (file, text) in [
                ("period", "0"),
                ("duty_cycle", "0"),
                ("polarity", "normal"),
                ("enable", "0"),
                ("capture", "0 0"),
            ] {
                write_file(&ch.join(file), &format!("{text}\n"))?;
            }
        }
        Ok(chip)
    }
}
