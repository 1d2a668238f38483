//! Device clocks: when a simulated device really samples ([`DeviceClock`]), and the
//! acquisition's estimate of a device's clock from the timestamps it sees ([`ClockFit`]).

/// A device's sample instants in true time (the machine's monotonic clock, which the
/// simulator takes as exact): sample `n` at `phase + n * period / (1 + drift)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceClock {
    pub phase_s: f64,
    /// The true period: the nominal one shortened by the clock's frequency error.
    pub true_period_s: f64,
}

impl DeviceClock {
    pub fn new(nominal_rate_hz: f64, phase_s: f64, drift_ppm: f64) -> DeviceClock {
        DeviceClock {
            phase_s,
            true_period_s: (1.0 / nominal_rate_hz) / (1.0 + drift_ppm * 1e-6),
        }
    }

    /// The true instant of sample `n`, s.
    pub fn instant_s(&self, n: u64) -> f64 {
        self.phase_s + n as f64 * self.true_period_s
    }
}

/// A running fit of a device's timestamps: `timestamp(n) = n * nominal + a + b * n`, with the
/// offset `a` and the drift `b` (ns per sample) by least squares over every reading so far,
/// `b` held to its prior (the clock tolerance) while few readings are in. The timestamps'
/// jitter averages out: after `N` readings over `T` seconds the period is known to about
/// `jitter / T * sqrt(12 / N)`, far better than any single interval.
///
/// On exact timestamps of a nominal clock every residual is zero, the fit stays exactly
/// zero, and [`ClockFit::time_s`] is exactly `n * nominal_period_s`: the synchronous case
/// is reproduced bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockFit {
    nominal_period_s: f64,
    nominal_period_ns: f64,
    /// `(jitter / drift prior)^2`, in samples squared: the ridge on `b`.
    prior_weight: f64,
    count: f64,
    mean_n: f64,
    mean_residual_ns: f64,
    sum_sq_n: f64,
    sum_n_residual: f64,
    jitter_ns: f64,
}

/// A timestamp the fit will not take, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImplausibleTimestamp {
    pub seq: u64,
    /// How far from the fitted clock, ns.
    pub residual_ns: f64,
}

/// Readings in before a timestamp may be judged against the fit.
const JUDGE_AFTER: f64 = 16.0;

impl ClockFit {
    pub fn new(nominal_rate_hz: f64, jitter_s: f64, prior_ppm: f64) -> ClockFit {
        let nominal_period_s = 1.0 / nominal_rate_hz;
        let nominal_period_ns = nominal_period_s * 1e9;
        let drift_sigma_ns = prior_ppm * 1e-6 * nominal_period_ns;
        let jitter_ns = jitter_s * 1e9;
        ClockFit {
            nominal_period_s,
            nominal_period_ns,
            prior_weight: (jitter_ns / drift_sigma_ns).powi(2),
            count: 0.0,
            mean_n: 0.0,
            mean_residual_ns: 0.0,
            sum_sq_n: 0.0,
            sum_n_residual: 0.0,
            jitter_ns,
        }
    }

    pub fn nominal_period_s(&self) -> f64 {
        self.nominal_period_s
    }

    /// Readings taken so far.
    pub fn count(&self) -> u64 {
        self.count as u64
    }

    fn residual_ns(&self, seq: u64, timestamp_ns: i64) -> f64 {
        timestamp_ns as f64 - seq as f64 * self.nominal_period_ns
    }

    /// Takes reading `seq`'s timestamp, or refuses it when, once the fit has settled, it is
    /// further from the fitted clock than ten jitters and a quarter period.
    pub fn take(&mut self, seq: u64, timestamp_ns: i64) -> Result<(), ImplausibleTimestamp> {
        let residual = self.residual_ns(seq, timestamp_ns);
        if self.count >= JUDGE_AFTER {
            let (a, b) = self.line();
            let off = residual - (a + b * seq as f64);
            if off.abs() > 10.0 * self.jitter_ns + 0.25 * self.nominal_period_ns {
                return Err(ImplausibleTimestamp {
                    seq,
                    residual_ns: off,
                });
            }
        }
        let n = seq as f64;
        self.count += 1.0;
        let dn = n - self.mean_n;
        self.mean_n += dn / self.count;
        let dr = residual - self.mean_residual_ns;
        self.mean_residual_ns += dr / self.count;
        self.sum_sq_n += dn * (n - self.mean_n);
        self.sum_n_residual += dn * (residual - self.mean_residual_ns);
        Ok(())
    }

    /// Offset (ns) and drift (ns per sample) of the fitted line.
    fn line(&self) -> (f64, f64) {
        let denominator = self.sum_sq_n + self.prior_weight;
        let b = if denominator > 0.0 {
            self.sum_n_residual / denominator
        } else {
            0.0
        };
        (self.mean_residual_ns - b * self.mean_n, b)
    }

    /// The fitted instant of sample `seq`, s (None before the first reading).
    pub fn time_s(&self, seq: u64) -> Option<f64> {
        if self.count == 0.0 {
            return None;
        }
        let (a, b) = self.line();
        Some(seq as f64 * self.nominal_period_s + (a + b * seq as f64) * 1e-9)
    }

    /// How much longer the fitted period is than the nominal one, ppm (positive: the
    /// device's clock runs slow).
    pub fn period_error_ppm(&self) -> f64 {
        self.line().1 / self.nominal_period_ns * 1e6
    }

    /// The sample whose fitted instant is the last at or before `t_s`, if the fit has one.
    pub fn seq_at_or_before(&self, t_s: f64) -> Option<u64> {
        let (a, b) = self.line();
        if self.count == 0.0 {
            return None;
        }
        let per_sample_s = self.nominal_period_s + b * 1e-9;
        let guess = ((t_s - a * 1e-9) / per_sample_s).floor();
        if guess < 0.0 {
            return None;
        }
        let mut n = guess as u64;
        // The guess is right to rounding; settle it on the fitted instants themselves.
        while n > 0 && self.time_s(n)? > t_s {
            n -= 1;
        }
        while self.time_s(n + 1)? <= t_s {
            n += 1;
        }
        (self.time_s(n)? <= t_s).then_some(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::normal;
    use rand::SeedableRng;

    #[test]
    fn exact_nominal_timestamps_give_the_nominal_instants_bit_for_bit() {
        let mut fit = ClockFit::new(1000.0, 20e-6, 100.0);
        for n in 1..500u64 {
            fit.take(n, n as i64 * 1_000_000).unwrap();
            assert_eq!(fit.time_s(n).unwrap(), n as f64 * (1.0 / 1000.0));
        }
        assert_eq!(fit.seq_at_or_before(0.2495), Some(249));
        assert_eq!(fit.seq_at_or_before(0.25), Some(250));
    }

    #[test]
    fn jittered_timestamps_of_a_drifting_clock_are_fitted_to_a_fraction_of_a_ppm() {
        let clock = DeviceClock::new(1000.0, 0.3e-3, -50.0);
        let mut fit = ClockFit::new(1000.0, 20e-6, 100.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in 0..20_000u64 {
            let t = clock.instant_s(n) + 20e-6 * normal(&mut rng);
            fit.take(n, (t * 1e9).round() as i64).unwrap();
        }
        // The device runs 50 ppm slow: its samples are 50 ppm further apart.
        let drift = fit.period_error_ppm();
        assert!((drift - 50.0).abs() < 0.2, "{drift} ppm");
        let error_s = fit.time_s(19_999).unwrap() - clock.instant_s(19_999);
        assert!(error_s.abs() < 1e-6, "{error_s} s");
    }

    #[test]
    fn a_timestamp_far_off_the_fitted_clock_is_refused() {
        let mut fit = ClockFit::new(1000.0, 20e-6, 100.0);
        for n in 0..100u64 {
            fit.take(n, n as i64 * 1_000_000).unwrap();
        }
        let refused = fit.take(100, 100_000_000 + 5_000_000).unwrap_err();
        assert_eq!(refused.seq, 100);
        assert!((refused.residual_ns - 5e6).abs() < 1.0);
    }
}
