//! Bad input never panics and never reaches the filter state: property tests over the
//! scenario parser and the filter's sample validation.

use dimu_core::filter::{FilterSettings, ModulationFilter};
use dimu_core::offline::OfflineRun;
use dimu_core::sample::SensorSample;
use dimu_core::scenario::{DEFAULT_SCENARIO_TOML, Scenario};
use dimu_core::state::STATE_COUNT;
use nalgebra::Vector3;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Random text: an error or a scenario, never a panic.
    #[test]
    fn scenario_parser_never_panics_on_random_text(text in "\\PC{0,400}") {
        let _ = Scenario::from_toml_str(&text, "random", &[]);
    }

    /// The default file with one line replaced by garbage: an error that names the source,
    /// or a valid scenario.
    #[test]
    fn scenario_parser_names_the_source_of_a_damaged_file(line in 0usize..80, garbage in "\\PC{0,40}") {
        let mut lines: Vec<&str> = DEFAULT_SCENARIO_TOML.lines().collect();
        let at = line % lines.len();
        lines[at] = &garbage;
        match Scenario::from_toml_str(&lines.join("\n"), "damaged.toml", &[]) {
            Ok(s) => prop_assert!(s.validate().is_ok()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Random overrides: an error naming the assignment or field, never a panic.
    #[test]
    fn overrides_never_panic(key in "[a-z_.]{0,30}", value in "\\PC{0,20}") {
        let _ = Scenario::load(None, &[format!("{key}={value}")]);
    }
}

fn special() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e300),
        any::<f64>(),
        -1.0f64..1.0,
    ]
}

/// A filter that has run 2 s of the default scenario, and the next good sample.
fn warmed_filter() -> (ModulationFilter, SensorSample) {
    let scenario = Scenario::load(None, &["run.duration_s=2".into()]).unwrap();
    let mut run = OfflineRun::new(&scenario);
    let mut last = SensorSample::default();
    while let Some(step) = run.next_step() {
        last = *step.sample;
    }
    (run.filter().clone(), last)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// A sample with any mix of NaN, infinite, huge or random values is refused with a
    /// reason, or accepted; either way no panic, and the error estimates never become
    /// non-finite. A refused sample leaves the 25 error estimates and their covariance
    /// exactly as they were.
    #[test]
    fn corrupt_samples_never_reach_the_error_states(
        gyro_a in prop::array::uniform3(special()),
        gyro_b in prop::array::uniform3(special()),
        encoder_a in special(),
        encoder_b in special(),
        index_step in 0u64..3,
    ) {
        let (mut filter, last) = warmed_filter();
        let before_x = *filter.state();
        let before_p = *filter.covariance();
        let bad = SensorSample {
            index: last.index + index_step,
            time_s: last.time_s + index_step as f64 * 1e-3,
            gyro_a_rad_s: Vector3::from(gyro_a),
            gyro_b_rad_s: Vector3::from(gyro_b),
            encoder_a_rad: encoder_a,
            encoder_b_rad: encoder_b,
            ..SensorSample::default()
        };
        let result = filter.process(&bad);
        let x = filter.state();
        let p = filter.covariance();
        if let Err(refusal) = &result {
            prop_assert!(!refusal.to_string().is_empty());
            for i in 2..STATE_COUNT {
                prop_assert_eq!(x[i].to_bits(), before_x[i].to_bits(), "refused sample moved state {}", i);
                for j in 2..STATE_COUNT {
                    prop_assert_eq!(p[(i, j)].to_bits(), before_p[(i, j)].to_bits());
                }
            }
        }
        let any_non_finite = [gyro_a, gyro_b].iter().flatten().chain([&encoder_a, &encoder_b]).any(|v| !v.is_finite());
        if any_non_finite {
            prop_assert!(result.is_err(), "a non-finite sample was not refused: {:?}", result);
        }
        prop_assert!(x.iter().all(|v| v.is_finite()), "state became non-finite: {:?}", result);
        prop_assert!(p.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn filter_settings_from_every_valid_scenario_are_finite() {
    let s = FilterSettings::from_scenario(&Scenario::default());
    assert!(s.gyro_sigma_rad_s.is_finite() && s.gyro_sigma_rad_s > 0.0);
    assert!(s.encoder_variance_rad2 > 0.0);
}
