//! The run's clock, derived once: the sample period in sample time, the same period in
//! wall-clock time (divided by the pipeline's `time_scale`), and the filter's deadline.

use crate::scenario::Scenario;

/// Sample period, wall-clock period and deadline of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleTiming {
    /// One sample period of sample time, s.
    pub sample_period_s: f64,
    /// Simulated seconds per wall-clock second.
    pub time_scale: f64,
    /// One sample period of wall-clock time, ns (rounded once, here).
    pub wall_period_ns: u64,
}

impl SampleTiming {
    pub fn of(scenario: &Scenario) -> SampleTiming {
        let sample_period_s = scenario.sample_period_s();
        let time_scale = scenario.pipeline.time_scale;
        SampleTiming {
            sample_period_s,
            time_scale,
            wall_period_ns: (sample_period_s / time_scale * 1e9).round() as u64,
        }
    }

    /// A stage's deadline: one sample period of wall-clock time, ns.
    pub fn deadline_ns(&self) -> u64 {
        self.wall_period_ns
    }

    /// `periods` sample periods of wall-clock time, ns.
    pub fn wall_periods_ns(&self, periods: u64) -> u64 {
        periods * self.wall_period_ns
    }

    /// `sample_s` seconds of sample time as wall-clock time.
    pub fn wall_duration(&self, sample_s: f64) -> std::time::Duration {
        std::time::Duration::from_secs_f64(sample_s / self.time_scale)
    }

    /// `wall_s` seconds of wall-clock time as sample time, s.
    pub fn sample_s(&self, wall_s: f64) -> f64 {
        wall_s * self.time_scale
    }

    /// The sample time of sample `index`, s.
    pub fn sample_time_s(&self, index: u64) -> f64 {
        index as f64 * self.sample_period_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_period_follows_the_time_scale() {
        let mut s = Scenario::default();
        s.run.sample_rate_hz = 1000.0;
        s.pipeline.time_scale = 4.0;
        let t = SampleTiming::of(&s);
        assert_eq!(t.wall_period_ns, 250_000);
        assert_eq!(t.deadline_ns(), 250_000);
        assert_eq!(t.wall_periods_ns(20), 5_000_000);
        assert_eq!(t.sample_time_s(1500), 1.5);
        assert_eq!(t.wall_duration(2.0), std::time::Duration::from_millis(500));
        assert_eq!(t.sample_s(0.5), 2.0);
    }
}
