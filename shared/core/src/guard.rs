//! The filter's answer to data that is wrong but plausible (a biased gyro, a shifted
//! encoder): each sample passes the per-sample checks and the gate, but the mean NIS over a
//! window rises far out of its band. Left alone, the filter would absorb the bias into the
//! error estimates and carry it after the fault has gone.
//!
//! The guard keeps checkpoints of the state and covariance taken while the innovations were
//! healthy. On an alarm it rewinds the filter to one from before the window that raised it,
//! then refuses samples for a quarantine; after it, updates resume on probation (the window
//! may alarm again after a shorter fill). While the fault lasts, every probe ends in another
//! rewind; once it has gone the probe passes and the filter carries on from the checkpoint,
//! never having kept the bias.

use crate::filter::{ModulationFilter, StepOutcome, StepReport};
use crate::state::{StateMatrix, StateVector};

/// NIS values in the window; its mean is watched.
pub const WINDOW: usize = 500;
/// Sigmas of the window mean above 3 that raise the alarm.
const ALARM_SIGMAS: f64 = 6.0;
/// The alarm may fire once this many values are in the window (on probation).
const EARLY_FILL: usize = 100;
/// Sigmas of the full window's mean below which the innovations are healthy.
const HEALTHY_SIGMAS: f64 = 2.0;
/// Samples refused after a rewind.
const QUARANTINE: u64 = 500;
/// A checkpoint every this many healthy updates; this many kept.
const CHECKPOINT_EVERY: u64 = 250;
const CHECKPOINTS: usize = 8;

#[derive(Debug, Clone)]
struct Checkpoint {
    index: u64,
    x: StateVector,
    p: Box<StateMatrix>,
}

/// What the guard decided after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuardEvent {
    /// The window's mean NIS raised the alarm: the filter was rewound to the checkpoint of
    /// this sample index (None: no checkpoint yet, the state was kept).
    Rewound { to_index: Option<u64> },
}

#[derive(Debug, Clone)]
pub struct InnovationGuard {
    values: Box<[f64; WINDOW]>,
    next: usize,
    filled: usize,
    sum: f64,
    checkpoints: Vec<Checkpoint>,
    updates_since_checkpoint: u64,
    quarantine_until: Option<u64>,
    /// No checkpoint is taken until the window has refilled after an alarm.
    refilling: bool,
    alarms: u64,
}

impl Default for InnovationGuard {
    fn default() -> Self {
        InnovationGuard::new()
    }
}

impl InnovationGuard {
    pub fn new() -> InnovationGuard {
        InnovationGuard {
            values: Box::new([0.0; WINDOW]),
            next: 0,
            filled: 0,
            sum: 0.0,
            checkpoints: Vec::with_capacity(CHECKPOINTS),
            updates_since_checkpoint: 0,
            quarantine_until: None,
            refilling: false,
            alarms: 0,
        }
    }

    /// Whether sample `index` may reach the filter (not during a quarantine).
    pub fn admits(&self, index: u64) -> bool {
        self.quarantine_until.is_none_or(|end| index >= end)
    }

    pub fn alarms(&self) -> u64 {
        self.alarms
    }

    /// Watches one step's outcome; on an alarm rewinds `filter` and starts a quarantine.
    pub fn after_step(
        &mut self,
        filter: &mut ModulationFilter,
        report: &StepReport,
    ) -> Option<GuardEvent> {
        if report.outcome != StepOutcome::Updated || !report.nis.is_finite() {
            return None;
        }
        self.push(report.nis);
        if self.alarmed() {
            return Some(self.rewind(filter, report.index));
        }
        if self.filled == WINDOW && self.mean() < threshold(WINDOW, HEALTHY_SIGMAS) {
            self.refilling = false;
        }
        self.updates_since_checkpoint += 1;
        if !self.refilling && self.updates_since_checkpoint >= CHECKPOINT_EVERY {
            self.updates_since_checkpoint = 0;
            if self.checkpoints.len() == CHECKPOINTS {
                self.checkpoints.remove(0);
            }
            self.checkpoints.push(Checkpoint {
                index: report.index,
                x: *filter.state(),
                p: Box::new(*filter.covariance()),
            });
        }
        None
    }

    fn push(&mut self, nis: f64) {
        let old = if self.filled == WINDOW {
            self.values[self.next]
        } else {
            0.0
        };
        self.sum += nis - old;
        self.values[self.next] = nis;
        self.next = (self.next + 1) % WINDOW;
        self.filled = (self.filled + 1).min(WINDOW);
    }

    fn mean(&self) -> f64 {
        self.sum / self.filled.max(1) as f64
    }

    fn alarmed(&self) -> bool {
        self.filled >= EARLY_FILL && self.mean() > threshold(self.filled, ALARM_SIGMAS)
    }

    fn rewind(&mut self, filter: &mut ModulationFilter, index: u64) -> GuardEvent {
        self.alarms += 1;
        // The newest checkpoint older than the whole window that raised the alarm.
        let before = index.saturating_sub(self.filled as u64 + CHECKPOINT_EVERY);
        let checkpoint = self
            .checkpoints
            .iter()
            .rev()
            .find(|c| c.index <= before)
            .or(self.checkpoints.first());
        let to_index = checkpoint.map(|c| {
            filter.rewind(c.x, *c.p);
            c.index
        });
        // Checkpoints after the one used may hold the bias.
        if let Some(i) = to_index {
            self.checkpoints.retain(|c| c.index <= i);
        }
        self.quarantine_until = Some(index + QUARANTINE);
        self.filled = 0;
        self.next = 0;
        self.sum = 0.0;
        self.refilling = true;
        self.updates_since_checkpoint = 0;
        GuardEvent::Rewound { to_index }
    }
}

/// 3 (the mean of a 3-dof chi-square) plus `sigmas` standard deviations of a mean of `n`.
fn threshold(n: usize, sigmas: f64) -> f64 {
    3.0 + sigmas * (6.0 / n as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::FilterSettings;
    use crate::motor::MotorController;
    use crate::offline::SimulatedAcquisition;
    use crate::offline::true_state;
    use crate::scenario::Scenario;
    use crate::units::deg_h_to_rad_s;

    /// Worst |error| / sigma over the 25 error states.
    fn worst_ratio(filter: &ModulationFilter, truth: &StateVector) -> f64 {
        (2..27)
            .map(|i| (filter.state()[i] - truth[i]).abs() / filter.covariance()[(i, i)].sqrt())
            .fold(0.0, f64::max)
    }

    /// 30 s of the paper's scenario; gyro A reads `bias_deg_h` too high on every axis from
    /// 12 s to 14 s. Returns the worst ratio over 20..30 s, the most refusals and the alarms.
    fn run(bias_deg_h: f64, guarded: bool) -> (f64, u64) {
        let scenario = Scenario::load(None, &["run.duration_s=30".into()]).unwrap();
        let mut sim = SimulatedAcquisition::new(&scenario);
        let mut motor = MotorController::from_scenario(&scenario);
        let mut filter = ModulationFilter::new(FilterSettings::from_scenario(&scenario));
        let mut guard = InnovationGuard::new();
        let mut worst_after: f64 = 0.0;
        while let Some((aligned, truth)) = sim.next_sample() {
            let mut sample = aligned.sample;
            sim.submit_command(motor.command(
                sample.index,
                sample.encoder_a_rad,
                sample.encoder_b_rad,
            ));
            if (12_000..14_000).contains(&sample.index) {
                sample
                    .gyro_a_rad_s
                    .add_scalar_mut(deg_h_to_rad_s(bias_deg_h));
            }
            if guarded && !guard.admits(sample.index) {
                filter.refuse_unusable(sample.index, "quarantine");
            } else if let Ok(report) = filter.process(&sample)
                && guarded
            {
                guard.after_step(&mut filter, &report);
            }
            if sample.index >= 20_000 {
                worst_after = worst_after.max(worst_ratio(&filter, &true_state(&truth)));
            }
        }
        (worst_after, guard.alarms())
    }

    #[test]
    fn a_biased_gyro_is_rewound_out_of_the_estimates() {
        let (unguarded, _) = run(1000.0, false);
        let (guarded, alarms) = run(1000.0, true);
        assert!(
            unguarded > 5.0,
            "the bias corrupts an unguarded filter: {unguarded:.1} sigma"
        );
        assert!(alarms >= 1, "the guard saw the bias");
        assert!(
            guarded < 4.0,
            "guarded: {guarded:.1} sigma after the fault (unguarded {unguarded:.1})"
        );
    }

    #[test]
    fn clean_data_raises_no_alarm() {
        let (_, alarms) = run(0.0, true);
        assert_eq!(alarms, 0);
    }
}
