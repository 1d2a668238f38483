//! `filter`: runs the 27-state modulation filter on every sensor sample and publishes the
//! estimate with its covariance, NIS and counters. Its deadline is one sample period.
//!
//! A sample the input checks find unusable (or the acquisition flagged suspect) is refused
//! without being looked at; gated innovations are reported; a lifted mean NIS (wrong but
//! plausible data) rewinds the filter to a checkpoint from before it and quarantines the
//! input ([`InnovationGuard`]).

use dimu_core::filter::{FilterSettings, ModulationFilter, StepOutcome};
use dimu_core::guard::InnovationGuard;
use dimu_core::health::Unit;
use dimu_core::health::spare::{AttitudeSource, Spare, UnitState};
use dimu_core::scenario::Scenario;
use dimu_runtime::faults::{Detection, Findings};
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::health_record::HealthRecord;
use dimu_runtime::messages::{EstimateMsg, SensorSampleMsg, flags};
use dimu_runtime::pipeline::convert::{attitude_flags, fill_estimate, message_to_sample};
use dimu_runtime::pipeline::resume::ResumePoint;
use dimu_runtime::pipeline::run_stage;
use dimu_runtime::pipeline::stage::Stage;
use std::path::Path;
use std::process::ExitCode;

/// The process body; `main` of the `dimu-filter` binary and of `dimu process filter`.
pub fn run() -> ExitCode {
    run_stage(|setup| {
        let settings = FilterSettings::from_scenario(setup.scenario);
        // A restarted filter resumes from the last published estimate and covariance; its
        // platform angles re-anchor on the next encoder reading.
        let filter = match &setup.args.resume {
            Some(path) => {
                let (index, x, p) = ResumePoint::read(path)?;
                dimu_runtime::log_line!("filter: resuming from the estimate of sample {index}");
                ModulationFilter::resume(settings, x, p)
            }
            None => ModulationFilter::new(settings),
        };
        Ok(Filter::for_scenario(setup.scenario, filter))
    })
}

pub struct Filter {
    filter: ModulationFilter,
    guard: InnovationGuard,
    /// The second unit as a spare (`filter.redundancy`): device checks and the parity test
    /// decide which samples the filter takes and which unit carries the attitude.
    spare: Option<Spare>,
}

impl Filter {
    /// The stage around `filter` (a fresh one, or one resumed), with a fresh guard and no
    /// spare logic.
    pub fn with(filter: ModulationFilter) -> Filter {
        Filter {
            filter,
            guard: InnovationGuard::new(),
            spare: None,
        }
    }

    /// As [`Filter::with`], with the spare logic if the scenario asks for it.
    pub fn for_scenario(scenario: &Scenario, filter: ModulationFilter) -> Filter {
        Filter {
            spare: scenario
                .filter
                .redundancy
                .then(|| Spare::new(scenario, &filter)),
            ..Filter::with(filter)
        }
    }
}

impl Stage for Filter {
    type Input = SensorSampleMsg;
    type Output = EstimateMsg;
    const PROCESS: ProcessId = ProcessId::Filter;
    const INPUT: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;
    const OUTPUT: graph::Topic<EstimateMsg> = graph::ESTIMATE;

    fn answer(
        &mut self,
        sample: &SensorSampleMsg,
        checks: Findings,
        estimate: &mut EstimateMsg,
    ) -> Findings {
        let Filter {
            filter,
            guard,
            spare,
        } = self;
        let index = sample.sample_index;
        let unusable = !checks.usable() || sample.flags & flags::SUSPECT != 0;
        let mut source = AttitudeSource::ImuB;
        if unusable && let Some(spare) = spare {
            if sample.missing_devices != 0 {
                // What the offline run does with a sample the acquisition could not complete.
                source = spare.incomplete().attitude_from;
            } else {
                spare.gap();
            }
        }
        let report = if !checks.usable() {
            Err(filter.refuse_unusable(index, "input checks"))
        } else if sample.flags & flags::SUSPECT != 0 {
            Err(filter.refuse_unusable(index, "flagged suspect by the acquisition"))
        } else if !guard.admits(index) {
            Err(filter.refuse_unusable(index, "quarantined after an innovation alarm"))
        } else {
            let values = message_to_sample(sample);
            match spare {
                // What the offline run does with the same sample (`OfflineRun`).
                Some(spare) => {
                    let decision = spare.before_filter(&values);
                    source = decision.attitude_from;
                    let report = if decision.filter_sample {
                        filter.process(&values)
                    } else {
                        Err(filter.refuse_unusable(index, spare.withheld_reason()))
                    };
                    spare.after_filter(&values, filter, report.is_ok());
                    report
                }
                None => filter.process(&values),
            }
        };
        let mut own = Findings::default();
        if let Ok(r) = &report {
            if r.outcome == StepOutcome::Gated {
                own.insert(Detection::Gated);
            }
            if guard.after_step(filter, r).is_some() {
                own.insert(Detection::InnovationBias);
            }
        }
        fill_estimate(estimate, filter, sample, &report);
        let imu_a_in = spare
            .as_ref()
            .is_some_and(|s| s.state(Unit::ImuA) == UnitState::In);
        estimate.flags |= attitude_flags(source, imu_a_in);
        own
    }

    /// The spare logic's health events, for the run's report (`health.json`).
    fn after_run(&self, run_dir: &Path) {
        let record = HealthRecord::of(self.spare.as_ref());
        if let Err(e) = record.write(run_dir) {
            dimu_runtime::log_line!(
                "filter: warning: health record not written to {}: {e}",
                HealthRecord::path(run_dir).display()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter() -> Filter {
        Filter::with(ModulationFilter::new(FilterSettings::from_scenario(
            &Scenario::default(),
        )))
    }

    /// Suspect or unusable samples are refused unseen: the state does not move, and the
    /// estimate says so.
    #[test]
    fn refused_samples_leave_the_state_as_it_was() {
        let mut f = filter();
        let before = *f.filter.state();
        let mut estimate = EstimateMsg::default();
        let sample = SensorSampleMsg {
            sample_index: 3,
            gyro_a_rad_s: [1.0, 2.0, 3.0],
            flags: flags::SUSPECT,
            ..Default::default()
        };
        f.answer(&sample, Findings::default(), &mut estimate);
        let mut checks = Findings::default();
        checks.insert(Detection::NonFinite);
        f.answer(
            &SensorSampleMsg { flags: 0, ..sample },
            checks,
            &mut estimate,
        );
        assert_eq!(*f.filter.state(), before);
        assert_ne!(estimate.flags & flags::REFUSED, 0);
        assert_eq!(estimate.refused, 2);
    }
}
