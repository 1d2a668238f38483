//! Fault commands and checked samples from anywhere never panic: property tests over the
//! fault parsers (`dimu inject`'s words, `[[fault]]` tables, command messages) and the
//! input checks and injector on arbitrary samples.

use dimu_core::scenario::{DEFAULT_SCENARIO_TOML, Scenario};
use dimu_core::state::ERROR_STATE_COUNT;
use dimu_runtime::faults::payload::DataLimits;
use dimu_runtime::faults::schedule::scheduled;
use dimu_runtime::faults::{
    FaultKind, FaultSpec, InputMonitor, MonitorConfig, TopicInjector, parse_words, wire,
};
use dimu_runtime::graph::TopicId;
use dimu_runtime::messages::{FaultCommandMsg, SensorSampleMsg};
use proptest::prelude::*;

fn limits() -> DataLimits {
    DataLimits {
        max_rate_rad_s: 35.0,
        max_angle_rad: 12.0,
        max_accel_rad_s2: 1e3,
        prior_sigma: [1e-3; ERROR_STATE_COUNT],
        estimate_sigmas: 20.0,
    }
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>(),
        Just(f64::NAN),
        Just(f64::INFINITY),
        -100.0..100.0f64
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Random words: a spec that validates, or an error naming a field, never a panic.
    #[test]
    fn inject_words_never_panic(words in proptest::collection::vec("\\PC{0,24}", 0..6)) {
        match parse_words(&words) {
            Ok(spec) => prop_assert!(spec.validate().is_ok()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Plausible keys with random values: the same.
    #[test]
    fn inject_values_never_panic(
        key in prop_oneof![Just("duration_s"), Just("start_s"), Just("keep_every"), Just("drop_probability"), Just("delay_ms"), Just("kind"), Just("topic"), Just("process")],
        value in "\\PC{0,12}",
    ) {
        let words = ["topic=estimate".to_string(), "kind=slow".to_string(), format!("{key}={value}")];
        if let Ok(spec) = parse_words(&words) {
            prop_assert!(spec.validate().is_ok());
        }
    }

    /// A scenario with a random `[[fault]]` table: a valid scenario or an error, never a
    /// panic.
    #[test]
    fn fault_tables_never_panic(body in "\\PC{0,120}") {
        let text = format!("{DEFAULT_SCENARIO_TOML}\n[[fault]]\n{body}\n");
        if let Ok(s) = Scenario::from_toml_str(&text, "faulty.toml", &[])
            && let Ok(faults) = scheduled(&s)
        {
            prop_assert!(faults.iter().all(|f| f.validate().is_ok()));
        }
    }

    /// Random command messages (as from a broken `dimu inject`): a valid spec or an error.
    #[test]
    fn command_messages_never_panic(
        topic in any::<u32>(), process in any::<u32>(), kind in any::<u32>(),
        start in any_f64(), duration in any_f64(),
        params in proptest::array::uniform8(any_f64()),
    ) {
        let message = FaultCommandMsg { topic, process, kind, start_s: start, duration_s: duration, params, ..Default::default() };
        if let Ok(spec) = wire::from_message(&message) {
            prop_assert!(spec.validate().is_ok());
            prop_assert_eq!(wire::from_message(&wire::to_message(0, &spec)), Ok(spec));
        }
    }

    /// Arbitrary samples through every topic fault and the input checks: no panic, and a
    /// sample with a non-finite value is never usable.
    #[test]
    fn checks_and_faults_never_panic_on_arbitrary_samples(
        values in proptest::collection::vec((any::<u64>(), any_f64(), proptest::array::uniform8(any_f64())), 1..40),
        kind in 0usize..10,
    ) {
        let mut monitor = InputMonitor::new(MonitorConfig::for_period(1e-3, 1_000_000, limits()));
        let mut injector = TopicInjector::new(1e-3, 3);
        let spec = FaultSpec::on_topic(TopicId::SensorSample, FaultKind::TOPIC_KINDS[kind], 0.0, 1e9);
        injector.add(0, &spec);
        for (index, time_s, v) in values {
            let sample = SensorSampleMsg {
                sample_index: index,
                time_s,
                gyro_a_rad_s: [v[0], v[1], v[2]],
                gyro_b_rad_s: [v[3], v[4], v[5]],
                encoder_a_rad: v[6],
                encoder_b_rad: v[7],
                ..Default::default()
            };
            let mut out = Vec::new();
            injector.apply(sample, &mut |s| out.push(s), &mut |_| {});
            for s in out {
                let findings = monitor.observe(&s, index);
                let finite = s.gyro_a_rad_s.iter().chain(&s.gyro_b_rad_s).all(|x| x.is_finite())
                    && s.encoder_a_rad.is_finite() && s.encoder_b_rad.is_finite();
                prop_assert!(finite || !findings.usable());
            }
        }
    }
}
