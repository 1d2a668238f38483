//! Fake PWM chips: `<sys>/class/pwm/pwmchipN/` (sysfs-class-pwm) with channels already
//! exported, since a fake tree cannot react to `export`.

use std::path::PathBuf;

use crate::error::Result;
use crate::fake::{FakeTree, next_index, write_file};
use crate::pwm::{PwmState, PwmWrite, pwm_class_dir};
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

/// How a kernel's PWM core judges the state a sysfs write asks for (`drivers/pwm/core.c`,
/// `__pwm_apply`): the fake's model of what a board refuses, since a file in a fake tree
/// takes any write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PwmCoreRules {
    /// Kernels before the change that lets a disabled state hold anything: every state
    /// needs a period above 0 and a duty cycle within it, disabled or not (a fresh export,
    /// period 0, refuses even `enable` = 0).
    PeriodAlwaysRequired,
    /// Newer kernels: a disabled state may hold anything, an enabled one needs a period
    /// above 0 and a duty within it; an invalid state may follow an invalid one.
    DisabledHoldsAnything,
}

/// A write the PWM core refused: EINVAL, and the state it would have made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused {
    /// The write refused.
    pub write: PwmWrite,
    /// The state it asked for.
    pub state: PwmState,
}

impl PwmCoreRules {
    /// Both rule sets: what the drivers must satisfy on any board.
    pub const ALL: [PwmCoreRules; 2] = [
        PwmCoreRules::PeriodAlwaysRequired,
        PwmCoreRules::DisabledHoldsAnything,
    ];

    /// Whether a channel can be found in `state` under these rules (a state the core
    /// accepted, or a fresh export's).
    pub fn can_hold(self, state: PwmState) -> bool {
        let fresh = state.period_ns == 0 && state.duty_ns == 0 && !state.enabled;
        fresh || self.accepts(state)
    }

    /// The state `write` makes of `current`, or EINVAL.
    pub fn apply(
        self,
        current: PwmState,
        write: PwmWrite,
    ) -> std::result::Result<PwmState, Refused> {
        let next = write.applied_to(current);
        let accepted = match self {
            PwmCoreRules::PeriodAlwaysRequired => self.accepts(next),
            PwmCoreRules::DisabledHoldsAnything => self.accepts(next) || !self.accepts(current),
        };
        accepted
            .then_some(next)
            .ok_or(Refused { write, state: next })
    }

    fn accepts(self, state: PwmState) -> bool {
        let within = state.period_ns > 0 && state.duty_ns <= state.period_ns;
        match self {
            PwmCoreRules::PeriodAlwaysRequired => within,
            PwmCoreRules::DisabledHoldsAnything => within || !state.enabled,
        }
    }
}
