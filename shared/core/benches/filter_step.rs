//! One filter step three ways, plus the attitude step, in one criterion group:
//!
//! - `structured`: `ModulationFilter::process`, O(n^2) on the stack (src/filter.rs);
//! - `dense_static`: the same filter with full `SMatrix` products (benches/common);
//! - `dense_dynamic`: the same with `DMatrix` / `DVector`, what a user would write first;
//! - `attitude`: `body_increment_from_b` + `AttitudeIntegrator::step`.
//!
//! Every filter starts from the same state, warmed up over the first 1000 samples of the
//! default scenario, and each timed iteration is one real step over the next samples (a
//! ring of 10 000; at its end the state is reset to the warmed-up one, outside the timing).
//! `tests/dense_reference.rs` proves the three filters give the same numbers.
//!
//! `cargo bench -p dimu-core --bench filter_step` prints criterion's lines, then the medians
//! and their ratios.

mod common;

use common::{DenseDynamicFilter, DenseStaticFilter, scenario_samples};
use criterion::{Bencher, Criterion, criterion_group};
use dimu_core::attitude::{AttitudeIntegrator, body_increment_from_b};
use dimu_core::filter::{FilterSettings, ModulationFilter, Refusal, StepOutcome, StepReport};
use dimu_core::sample::SensorSample;
use dimu_core::scenario::Scenario;
use nalgebra::UnitQuaternion;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

const GROUP: &str = "filter_step";
const WARM_UP_SAMPLES: usize = 1000;
const RING_SAMPLES: usize = 10_000;

/// Times `iters` consecutive steps of `state` over `ring`, continuing where the previous
/// call stopped; at the end of the ring the state goes back to `start`, untimed.
fn bench_ring<S: Clone, T>(
    b: &mut Bencher,
    start: &S,
    ring: &[T],
    mut step: impl FnMut(&mut S, &T),
) {
    let mut state = start.clone();
    let mut cursor = 0;
    b.iter_custom(|iters| {
        let mut elapsed = Duration::ZERO;
        let mut remaining = iters as usize;
        while remaining > 0 {
            if cursor == ring.len() {
                state = start.clone();
                cursor = 0;
            }
            let chunk = &ring[cursor..ring.len().min(cursor + remaining)];
            let started = Instant::now();
            for item in chunk {
                step(&mut state, black_box(item));
            }
            elapsed += started.elapsed();
            cursor += chunk.len();
            remaining -= chunk.len();
        }
        elapsed
    });
}

/// A filter after the warm-up samples, checked to update on every sample of the ring.
fn warmed<F: Clone>(
    mut filter: F,
    warm_up: &[SensorSample],
    ring: &[SensorSample],
    process: impl Fn(&mut F, &SensorSample) -> Result<StepReport, Refusal>,
) -> F {
    for sample in warm_up {
        process(&mut filter, sample).expect("warm-up sample accepted");
    }
    let mut check = filter.clone();
    for sample in ring {
        let report = process(&mut check, sample).expect("ring sample accepted");
        assert_eq!(report.outcome, StepOutcome::Updated, "{report:?}");
    }
    filter
}

fn filter_step(c: &mut Criterion) {
    let scenario = Scenario::default();
    let settings = FilterSettings::from_scenario(&scenario);
    let samples = scenario_samples(&scenario, WARM_UP_SAMPLES + RING_SAMPLES);
    assert_eq!(samples.len(), WARM_UP_SAMPLES + RING_SAMPLES);
    let (warm_up, ring) = samples.split_at(WARM_UP_SAMPLES);

    let structured = warmed(
        ModulationFilter::new(settings.clone()),
        warm_up,
        ring,
        ModulationFilter::process,
    );
    let dense_static = warmed(
        DenseStaticFilter::new(settings.clone()),
        warm_up,
        ring,
        DenseStaticFilter::process,
    );
    let dense_dynamic = warmed(
        DenseDynamicFilter::new(settings),
        warm_up,
        ring,
        DenseDynamicFilter::process,
    );
    // Attitude: each interval with its start encoder angle, compensated with the warmed-up
    // estimate.
    let errors = structured.estimated_errors();
    let dt = scenario.sample_period_s();
    let intervals: Vec<(f64, SensorSample)> = samples[WARM_UP_SAMPLES - 1..]
        .windows(2)
        .map(|pair| (pair[0].encoder_b_rad, pair[1]))
        .collect();
    let integrator = AttitudeIntegrator::new(UnitQuaternion::identity());

    let mut group = c.benchmark_group(GROUP);
    group
        .sample_size(50)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    group.bench_function("structured", |b| {
        bench_ring(b, &structured, ring, |f, s| {
            black_box(f.process(s)).ok();
        })
    });
    group.bench_function("dense_static", |b| {
        bench_ring(b, &dense_static, ring, |f, s| {
            black_box(f.process(s)).ok();
        })
    });
    group.bench_function("dense_dynamic", |b| {
        bench_ring(b, &dense_dynamic, ring, |f, s| {
            black_box(f.process(s)).ok();
        })
    });
    group.bench_function("attitude", |b| {
        bench_ring(b, &integrator, &intervals, |integrator, (start, s)| {
            let increment =
                body_increment_from_b(&s.gyro_b_rad_s, *start, s.encoder_b_rad, dt, &errors)
                    .expect("compensation is regular");
            integrator.step(&increment);
            black_box(integrator.attitude());
        })
    });
    group.finish();
}

/// Medians of this run's benchmarks, from criterion's estimates (ns); None for a benchmark
/// that did not run now (filtered out, or `--test` mode).
fn median_ns(target: &std::path::Path, name: &str, since: SystemTime) -> Option<f64> {
    let path = target
        .join("criterion")
        .join(GROUP)
        .join(name)
        .join("new/estimates.json");
    if std::fs::metadata(&path).ok()?.modified().ok()? < since {
        return None;
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    json["median"]["point_estimate"].as_f64()
}

fn target_directory() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("CARGO_TARGET_DIR") {
        return Some(PathBuf::from(dir));
    }
    // target/<profile>/deps/<bench executable>
    Some(
        std::env::current_exe()
            .ok()?
            .parent()?
            .parent()?
            .parent()?
            .to_path_buf(),
    )
}

fn summary(since: SystemTime) {
    if std::env::var_os("CRITERION_HOME").is_some() || !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let Some(target) = target_directory() else {
        return;
    };
    let median = |name| median_ns(&target, name, since);
    let names = ["structured", "dense_static", "dense_dynamic", "attitude"];
    println!("\nMedians of one step ({GROUP}):");
    for name in names {
        if let Some(ns) = median(name) {
            println!("  {name:<14} {:>10.3} us", ns / 1000.0);
        }
    }
    if let Some(structured) = median("structured") {
        for name in ["dense_static", "dense_dynamic"] {
            if let Some(ns) = median(name) {
                println!("  {name} / structured = {:.1}", ns / structured);
            }
        }
    }
}

criterion_group!(benches, filter_step);

fn main() {
    let started = SystemTime::now();
    benches();
    Criterion::default().configure_from_args().final_summary();
    summary(started);
}
