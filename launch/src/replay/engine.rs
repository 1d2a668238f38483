//! Replay's core: the pipeline's own filter and attitude stages, fed the recorded sensor
//! samples one by one with the input checks the pipeline runs (on data and sample time;
//! arrival-time checks cannot fail here, since a replayed sample arrives at its instant).

use dimu_attitude::Attitude;
use dimu_core::filter::{FilterSettings, ModulationFilter};
use dimu_core::scenario::Scenario;
use dimu_core::timing::SampleTiming;
use dimu_filter::Filter;
use dimu_runtime::faults::{DataLimits, InputMonitor, MonitorConfig};
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, SensorSampleMsg};
use dimu_runtime::pipeline::stage::{JoinStage, Stage};

/// The filter and attitude stages of one replay.
pub struct Replay {
    filter: Filter,
    attitude: Attitude,
    filter_input: InputMonitor,
    attitude_samples: InputMonitor,
    attitude_estimates: InputMonitor,
    estimate: Box<EstimateMsg>,
}

/// Long enough that no replayed sample waits out its patience (they all arrive at once).
const NO_PATIENCE_LIMIT_NS: u64 = u64::MAX / 4;

impl Replay {
    pub fn new(scenario: &Scenario) -> Replay {
        let config = MonitorConfig::for_timing(
            SampleTiming::of(scenario),
            DataLimits::for_scenario(scenario),
        );
        Replay {
            filter: Filter::for_scenario(
                scenario,
                ModulationFilter::new(FilterSettings::from_scenario(scenario)),
            ),
            attitude: Attitude::new(scenario, NO_PATIENCE_LIMIT_NS),
            filter_input: InputMonitor::new(config),
            attitude_samples: InputMonitor::new(config),
            attitude_estimates: InputMonitor::new(config),
            estimate: Box::default(),
        }
    }

    /// Runs `sample` through the filter and the attitude; the estimate it made, and the
    /// attitudes that became ready (appended to `attitudes`).
    pub fn step(
        &mut self,
        sample: &SensorSampleMsg,
        attitudes: &mut Vec<AttitudeMsg>,
    ) -> &EstimateMsg {
        let arrival_ns = sample.header.sample_time_ns;
        let checks = self.filter_input.observe(sample, arrival_ns);
        // The filter's own findings (gated, innovation alarm) go to reports in the pipeline;
        // its estimate says what they did.
        let _ = self.filter.answer(sample, checks, &mut self.estimate);
        let checks = self.attitude_samples.observe(sample, arrival_ns);
        self.attitude.take_first(sample, checks, arrival_ns);
        let checks = self.attitude_estimates.observe(&*self.estimate, arrival_ns);
        let _ = self.attitude.take_second(&self.estimate, checks);
        let mut out = AttitudeMsg::default();
        while self.attitude.next_output(arrival_ns, &mut out) {
            attitudes.push(out);
            out = AttitudeMsg::default();
        }
        &self.estimate
    }
}
