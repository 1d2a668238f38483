//! A PWM channel's state as sysfs shows it, and the order of writes that brings a channel
//! from any state the kernel holds to rest at a new period, each write one the kernel
//! accepts.
//!
//! The sysfs attributes change one field at a time, and the kernel applies the whole state
//! after each write (`drivers/pwm/core.c`, `__pwm_apply`). Kernels before the change that
//! lets a disabled state hold anything refuse every state whose period is 0 or whose duty
//! cycle exceeds its period, disabled or not, with EINVAL: on a fresh export (period 0)
//! even `enable` = 0 and `duty_cycle` = 0 are refused. Newer kernels accept any disabled
//! state. [`writes_to_rest`] is accepted by both: it writes nothing that is already so, and
//! the period before anything else that needs one.

use super::chip::Polarity;

/// `pwmM/{period,duty_cycle,polarity,enable}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PwmState {
    /// `period`, ns.
    pub period_ns: u64,
    /// `duty_cycle`, ns.
    pub duty_ns: u64,
    /// `polarity`.
    pub polarity: Polarity,
    /// `enable`.
    pub enabled: bool,
}

/// One sysfs write to a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PwmWrite {
    /// `period`, ns.
    Period(u64),
    /// `duty_cycle`, ns.
    Duty(u64),
    /// `polarity`.
    Polarity(Polarity),
    /// `enable`.
    Enable(bool),
}

impl PwmWrite {
    /// The state after the write, as the kernel would hold it if it accepts it.
    pub fn applied_to(self, state: PwmState) -> PwmState {
        match self {
            PwmWrite::Period(period_ns) => PwmState { period_ns, ..state },
            PwmWrite::Duty(duty_ns) => PwmState { duty_ns, ..state },
            PwmWrite::Polarity(polarity) => PwmState { polarity, ..state },
            PwmWrite::Enable(enabled) => PwmState { enabled, ..state },
        }
    }
}

/// At most this many writes bring a channel to rest.
pub const MAX_WRITES_TO_REST: usize = 5;

/// The writes that take a channel from `current` to rest, disabled, at `period_ns` (duty
/// 0, polarity normal), from where `enable` = 1 is accepted: stopped first if it runs (duty
/// 0, then `enable` 0), the duty cycle zeroed before a period it would exceed, the period,
/// the duty, the polarity. A write that would change nothing is left out (an old kernel
/// refuses even that on a fresh export). `period_ns` must be positive.
pub fn writes_to_rest(current: PwmState, period_ns: u64) -> Vec<PwmWrite> {
    let mut writes = Vec::with_capacity(MAX_WRITES_TO_REST);
    let mut state = current;
    let mut write = |w: PwmWrite, state: &mut PwmState| {
        let next = w.applied_to(*state);
        if next != *state {
            writes.push(w);
            *state = next;
        }
    };
    if state.enabled {
        // Running: a period above 0 and a duty within it, so both writes are valid.
        write(PwmWrite::Duty(0), &mut state);
        write(PwmWrite::Enable(false), &mut state);
    }
    if state.duty_ns > period_ns {
        // A duty above 0 lies within a period above 0: valid.
        write(PwmWrite::Duty(0), &mut state);
    }
    write(PwmWrite::Period(period_ns), &mut state);
    write(PwmWrite::Duty(0), &mut state);
    write(PwmWrite::Polarity(Polarity::Normal), &mut state);
    writes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fake::{PwmCoreRules, Refused};

    const PERIOD_NS: u64 = 50_000;

    /// Every combination of a few periods and duties (zero, within, equal, above the
    /// target), both polarities, enabled or not.
    fn states() -> Vec<PwmState> {
        let values = [0, 1_000, PERIOD_NS, 80_000];
        let mut all = Vec::new();
        for period_ns in values {
            for duty_ns in values {
                for polarity in [Polarity::Normal, Polarity::Inversed] {
                    for enabled in [false, true] {
                        all.push(PwmState {
                            period_ns,
                            duty_ns,
                            polarity,
                            enabled,
                        });
                    }
                }
            }
        }
        all
    }

    fn apply(
        rules: PwmCoreRules,
        from: PwmState,
        writes: &[PwmWrite],
    ) -> Result<PwmState, Refused> {
        writes
            .iter()
            .try_fold(from, |state, &w| rules.apply(state, w))
    }

    #[test]
    fn from_any_state_a_kernel_holds_every_write_to_rest_is_accepted() {
        let mut checked = 0;
        for rules in PwmCoreRules::ALL {
            for from in states().into_iter().filter(|s| rules.can_hold(*s)) {
                let mut writes = writes_to_rest(from, PERIOD_NS);
                assert!(writes.len() <= MAX_WRITES_TO_REST, "{writes:?}");
                writes.push(PwmWrite::Enable(true));
                let end = apply(rules, from, &writes)
                    .unwrap_or_else(|r| panic!("{rules:?}, from {from:?}: {r:?}"));
                let at_rest = PwmState {
                    period_ns: PERIOD_NS,
                    duty_ns: 0,
                    polarity: Polarity::Normal,
                    enabled: true,
                };
                assert_eq!(end, at_rest, "{rules:?}, from {from:?}");
                checked += 1;
            }
        }
        // 38 states an older kernel can hold, 50 a newer one.
        assert_eq!(checked, 88);
    }

    /// What `MotorDrive::enable` wrote before (issue 25): `enable` 0, `duty_cycle` 0, then
    /// `period`. An older kernel refuses its first write on a fresh export.
    #[test]
    fn the_old_order_is_refused_on_a_fresh_export_by_an_older_kernel() {
        let fresh = PwmState::default();
        let old_order = [
            PwmWrite::Enable(false),
            PwmWrite::Duty(0),
            PwmWrite::Period(PERIOD_NS),
            PwmWrite::Polarity(Polarity::Normal),
            PwmWrite::Enable(true),
        ];
        let refused = apply(PwmCoreRules::PeriodAlwaysRequired, fresh, &old_order).unwrap_err();
        assert_eq!(refused.write, PwmWrite::Enable(false));
        assert!(apply(PwmCoreRules::DisabledHoldsAnything, fresh, &old_order).is_ok());
        assert_eq!(
            writes_to_rest(fresh, PERIOD_NS),
            [PwmWrite::Period(PERIOD_NS)]
        );
    }
}
