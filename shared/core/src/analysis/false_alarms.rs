//! False alarms of the spare logic over clean flights (issue 26): seeded offline flights
//! with no fault, every health event the spare raises counted, and the rate per flight hour
//! with its exact one-sided Poisson upper bound. A clean flight's every alarm is false; one
//! that takes a unit out or isolates it also blames a healthy unit.

use crate::health::spare::{HealthChange, HealthEvent};
use crate::offline::OfflineRun;
use crate::scenario::Scenario;
use rayon::prelude::*;

/// One clean flight's alarms.
#[derive(Debug, Clone)]
pub struct CleanFlight {
    pub seed: u64,
    pub duration_s: f64,
    /// Every health event, in order (follow-ups such as "back in" included).
    pub events: Vec<HealthEvent>,
    /// Events beyond the spare's record.
    pub events_dropped: u64,
    /// Samples the filter did not take.
    pub refused_samples: u64,
}

impl CleanFlight {
    /// The events that are alarms (not a unit or platform coming back).
    pub fn alarms(&self) -> impl Iterator<Item = &HealthEvent> {
        self.events.iter().filter(|e| is_alarm(&e.what))
    }

    /// The alarms that blame a unit (take it out or isolate it).
    pub fn blaming(&self) -> impl Iterator<Item = &HealthEvent> {
        self.events.iter().filter(|e| blames_a_unit(&e.what))
    }
}

/// Whether a health change raises an alarm (as against a return).
pub fn is_alarm(what: &HealthChange) -> bool {
    matches!(
        what,
        HealthChange::Out { .. }
            | HealthChange::Isolated { .. }
            | HealthChange::NotIsolated { .. }
            | HealthChange::ModulationLost
    )
}

/// Whether a health change puts the blame on one unit.
pub fn blames_a_unit(what: &HealthChange) -> bool {
    matches!(
        what,
        HealthChange::Out { .. } | HealthChange::Isolated { .. }
    )
}

/// Flies `scenario` (which must have no fault and an end) to its end with the spare on.
pub fn clean_flight(scenario: &Scenario) -> CleanFlight {
    let mut s = scenario.clone();
    s.filter.redundancy = true;
    let mut run = OfflineRun::new(&s);
    let mut refused = 0u64;
    while let Some(step) = run.next_step() {
        if step.report.is_err() {
            refused += 1;
        }
    }
    let (events, events_dropped) = run.spare().map_or((Vec::new(), 0), |spare| {
        (spare.events().to_vec(), spare.events_dropped())
    });
    CleanFlight {
        seed: s.run.seed,
        duration_s: s.run.duration_s,
        events,
        events_dropped,
        refused_samples: refused,
    }
}

/// Clean flights of `seeds` seeds (the scenario's, then the following ones), on all cores.
pub fn clean_flights(
    scenario: &Scenario,
    seeds: u64,
    on_flight_done: impl Fn() + Sync,
) -> Vec<CleanFlight> {
    (0..seeds)
        .into_par_iter()
        .map(|i| {
            let mut s = scenario.clone();
            s.run.seed = scenario.run.seed.wrapping_add(i);
            let flight = clean_flight(&s);
            on_flight_done();
            flight
        })
        .collect()
}

/// A count of events over an exposure, as a rate with its bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRate {
    pub events: u64,
    pub hours: f64,
    pub per_hour: f64,
    /// The rate that would give at most `events` events with probability 5 %: the exact
    /// one-sided 95 % upper bound of a Poisson rate (3.0 / hours for no event).
    pub upper_95_per_hour: f64,
}

/// The rate of `events` in `hours` and its exact Poisson upper bound.
pub fn event_rate(events: u64, hours: f64) -> EventRate {
    EventRate {
        events,
        hours,
        per_hour: events as f64 / hours,
        upper_95_per_hour: poisson_upper_bound(events, 0.05) / hours,
    }
}

/// The mean `m` with `P(X <= k; m) = alpha` for Poisson `X`: found by bisection on the CDF,
/// which falls monotonically in `m`.
pub fn poisson_upper_bound(k: u64, alpha: f64) -> f64 {
    let cdf = |m: f64| {
        // Terms summed in the log domain's running product: e^-m m^i / i!.
        let mut term = (-m).exp();
        let mut sum = term;
        for i in 1..=k {
            term *= m / i as f64;
            sum += term;
        }
        sum
    };
    let (mut lo, mut hi) = (0.0, 10.0 + 4.0 * k as f64);
    while cdf(hi) > alpha {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the exact values, half the chi-square quantile 0.95 with 2(k + 1) dof (Gehrels
    /// 1986, table 3, one-sided 95 %).
    #[test]
    fn the_poisson_upper_bound_matches_the_tables() {
        for (k, upper) in [
            (0, 2.996),
            (1, 4.744),
            (2, 6.296),
            (5, 10.513),
            (10, 16.962),
        ] {
            let m = poisson_upper_bound(k, 0.05);
            assert!((m - upper).abs() < 0.01, "k = {k}: {m} against {upper}");
        }
        let r = event_rate(0, 10.0);
        assert_eq!(r.per_hour, 0.0);
        assert!((r.upper_95_per_hour - 0.2996).abs() < 1e-3);
    }

    #[test]
    fn returns_are_not_alarms_and_only_out_or_isolated_blames() {
        assert!(!is_alarm(&HealthChange::Back) && !is_alarm(&HealthChange::Reconverged));
        let not_isolated = HealthChange::NotIsolated {
            fit_a: 1.0,
            fit_b: 1.0,
        };
        assert!(is_alarm(&not_isolated) && !blames_a_unit(&not_isolated));
        let isolated = HealthChange::Isolated {
            confidence: 0.99,
            fit_a: 1.0,
            fit_b: 9.0,
        };
        assert!(is_alarm(&isolated) && blames_a_unit(&isolated));
    }

    /// A short clean flight of the default scenario raises nothing (the hours-long measure
    /// is `dimu false-alarms`, not a unit test).
    #[test]
    fn a_short_clean_flight_raises_no_alarm() {
        let mut s = Scenario::default();
        s.run.duration_s = 20.0;
        let flight = clean_flight(&s);
        assert_eq!(flight.alarms().count(), 0, "{:?}", flight.events);
        assert_eq!(flight.seed, s.run.seed);
    }
}
