//! The structured filter step (`ModulationFilter`, O(n^2), structure of Phi and H exploited)
//! against two plain dense implementations of the same filter (full Phi, Gamma, H, D, W and
//! dense products; `benches/common/mod.rs`), one with `DMatrix` and one with `SMatrix`, in
//! lockstep on the same samples. Agreement at every step to rounding proves the structure
//! exploitation exact. Also: the structured step does not touch the heap.

#[path = "../benches/common/mod.rs"]
mod common;

use common::{DenseDynamicFilter, DenseStaticFilter, scenario_samples};
use dimu_core::filter::{FilterSettings, ModulationFilter, StepOutcome};
use dimu_core::offline::OfflineRun;
use dimu_core::sample::SensorSample;
use dimu_core::scenario::Scenario;
use dimu_core::state::{STATE_COUNT, StateMatrix, StateVector};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Relative tolerance on everything compared.
const TOLERANCE: f64 = 1e-9;

/// Largest differences seen between a reference and the structured filter.
#[derive(Debug, Default, Clone, Copy)]
struct Worst {
    /// |x_ref - x| / sigma.
    state_in_sigma: f64,
    /// |P_ref(i,i) - P(i,i)| / P(i,i).
    diagonal_relative: f64,
    /// |P_ref(i,j) - P(i,j)| / sqrt(P(i,i) P(j,j)).
    off_diagonal_in_correlation: f64,
    /// |NIS_ref - NIS| / max(NIS, 1).
    nis_relative: f64,
}

impl Worst {
    fn record(
        &mut self,
        x: &StateVector,
        p: &StateMatrix,
        x_ref: &StateVector,
        p_ref: &StateMatrix,
    ) {
        for i in 0..STATE_COUNT {
            let sigma = p[(i, i)].sqrt();
            self.state_in_sigma = self.state_in_sigma.max((x_ref[i] - x[i]).abs() / sigma);
            self.diagonal_relative = self
                .diagonal_relative
                .max((p_ref[(i, i)] - p[(i, i)]).abs() / p[(i, i)]);
            for j in 0..STATE_COUNT {
                let scale = (p[(i, i)] * p[(j, j)]).sqrt();
                self.off_diagonal_in_correlation = self
                    .off_diagonal_in_correlation
                    .max((p_ref[(i, j)] - p[(i, j)]).abs() / scale);
            }
        }
    }

    fn within(&self, tolerance: f64) -> bool {
        self.state_in_sigma <= tolerance
            && self.diagonal_relative <= tolerance
            && self.off_diagonal_in_correlation <= tolerance
            && self.nis_relative <= tolerance
    }
}

/// Runs the scenario's samples through the structured filter and both dense references;
/// checks every step. Returns the outcome counts and the worst differences of each reference.
fn run_in_lockstep(scenario: &Scenario) -> ([u64; 4], Worst, Worst) {
    let samples = scenario_samples(scenario, scenario.sample_count() + 1);
    let (outcomes, dynamic, fixed, structured) =
        samples_in_lockstep(FilterSettings::from_scenario(scenario), &samples);
    let mut run = OfflineRun::new(scenario);
    while run.next_step().is_some() {}
    assert_eq!(
        (structured.state(), structured.counters()),
        (run.filter().state(), run.filter().counters()),
        "the structured filter fed the samples by hand is not the offline run's"
    );
    (outcomes, dynamic, fixed)
}

/// The structured filter and both dense references on `samples`, compared at every step.
fn samples_in_lockstep(
    settings: FilterSettings,
    samples: &[SensorSample],
) -> ([u64; 4], Worst, Worst, ModulationFilter) {
    let mut structured = ModulationFilter::new(settings.clone());
    let mut dynamic = DenseDynamicFilter::new(settings.clone());
    let mut fixed = DenseStaticFilter::new(settings);
    let (mut worst_dynamic, mut worst_static) = (Worst::default(), Worst::default());
    let mut outcomes = [0u64; 4];
    for sample in samples {
        let index = sample.index;
        let report = structured
            .process(sample)
            .unwrap_or_else(|r| panic!("structured filter refused a sample: {r}"));
        outcomes[match report.outcome {
            StepOutcome::Initialised => 0,
            StepOutcome::Updated => 1,
            StepOutcome::Gated => 2,
            StepOutcome::Reanchored => 3,
        }] += 1;
        let (x, p) = (structured.state(), structured.covariance());
        for (name, result, worst) in [
            ("dynamic", dynamic.process(sample), &mut worst_dynamic),
            ("static", fixed.process(sample), &mut worst_static),
        ] {
            let reference = result.unwrap_or_else(|r| panic!("{name} reference refused: {r}"));
            assert_eq!(
                reference.outcome, report.outcome,
                "sample {index}: {name} reference took another path"
            );
            worst.nis_relative = worst
                .nis_relative
                .max((reference.nis - report.nis).abs() / report.nis.max(1.0));
            for k in 0..3 {
                let scale = report.innovation[k].abs().max(1e-300);
                assert!(
                    (reference.innovation[k] - report.innovation[k]).abs() <= TOLERANCE * scale
                        || (reference.innovation[k] - report.innovation[k]).abs() < 1e-15,
                    "sample {index}: {name} innovation {k}: {} vs {}",
                    reference.innovation[k],
                    report.innovation[k]
                );
            }
        }
        worst_dynamic.record(x, p, &dynamic.state(), &dynamic.covariance());
        worst_static.record(x, p, &fixed.state(), &fixed.covariance());
        assert!(
            worst_dynamic.within(TOLERANCE) && worst_static.within(TOLERANCE),
            "sample {index}: dense references differ from the structured filter\n\
             dynamic {worst_dynamic:?}\nstatic {worst_static:?}"
        );
    }
    assert_eq!(dynamic.counters(), structured.counters());
    assert_eq!(fixed.counters(), structured.counters());
    (outcomes, worst_dynamic, worst_static, structured)
}

#[test]
fn dense_references_reproduce_the_structured_filter_over_the_default_run() {
    let scenario = Scenario::default();
    let (outcomes, dynamic, fixed) = run_in_lockstep(&scenario);
    println!("outcomes [initialised, updated, gated, reanchored] = {outcomes:?}");
    println!("dense dynamic, worst over the run: {dynamic:?}");
    println!("dense static,  worst over the run: {fixed:?}");
    assert_eq!(outcomes[0], 1);
    // The simulator gives samples 0..=sample_count: one anchor, then one step each.
    assert_eq!(
        outcomes.iter().sum::<u64>() as usize,
        scenario.sample_count() + 1
    );
    assert!(outcomes[1] > 0);
}

/// The other paths of a step: bias drift in Q, gated steps (prediction only) and the
/// re-anchoring after consecutive gated steps.
#[test]
fn dense_references_agree_on_gated_reanchored_and_drifting_steps() {
    let scenario = Scenario::load(
        None,
        &[
            "run.duration_s=5".into(),
            "filter.gate_nis=4".into(),
            "gyro.bias_instability_deg_h=5".into(),
        ],
    )
    .unwrap();
    assert!(FilterSettings::from_scenario(&scenario).bias_variance_rate_rad2_s3 > 0.0);
    let (outcomes, dynamic, fixed) = run_in_lockstep(&scenario);
    println!("outcomes [initialised, updated, gated, reanchored] = {outcomes:?}");
    println!("dense dynamic, worst over the run: {dynamic:?}");
    println!("dense static,  worst over the run: {fixed:?}");
    assert!(outcomes[2] > 0, "no gated step: {outcomes:?}");
    assert!(outcomes[3] > 0, "no re-anchored step: {outcomes:?}");
}

/// Counts heap allocations of the current thread (tests run on parallel threads).
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_allocation() {
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn structured_step_does_not_allocate() {
    let scenario = Scenario::load(None, &["run.duration_s=3".into()]).unwrap();
    let samples = scenario_samples(&scenario, 3000);
    let (warm_up, measured) = samples.split_at(1000);
    let settings = FilterSettings::from_scenario(&scenario);
    let mut structured = ModulationFilter::new(settings.clone());
    let mut dynamic = DenseDynamicFilter::new(settings.clone());
    let mut fixed = DenseStaticFilter::new(settings);
    for sample in warm_up {
        structured.process(sample).unwrap();
        dynamic.process(sample).unwrap();
        fixed.process(sample).unwrap();
    }
    let mut per_step = [0u64; 3];
    for sample in measured {
        let before = allocations();
        let report = structured.process(sample).unwrap();
        let after_structured = allocations();
        fixed.process(sample).unwrap();
        let after_static = allocations();
        dynamic.process(sample).unwrap();
        let after_dynamic = allocations();
        assert_eq!(report.outcome, StepOutcome::Updated);
        per_step[0] += after_structured - before;
        per_step[1] += after_static - after_structured;
        per_step[2] += after_dynamic - after_static;
    }
    let steps = measured.len() as f64;
    println!(
        "heap allocations per step over {} steps: structured {}, dense static {}, dense dynamic {}",
        measured.len(),
        per_step[0] as f64 / steps,
        per_step[1] as f64 / steps,
        per_step[2] as f64 / steps
    );
    assert_eq!(per_step[0], 0, "the structured step allocated");
    assert_eq!(per_step[1], 0, "the dense static step allocated");
    assert!(per_step[2] > 0, "the counter does not see the heap");
}

/// Sample intervals that are not the nominal period (a sensor clock that jitters by up to
/// 40 %): the dense references form Q = Gamma W Gamma^T and S = Gamma W D^T from the interval
/// itself, so the structured filter agrees only if its Q, S and bias drift use the same
/// interval as its Phi.
#[test]
fn dense_references_agree_when_the_sample_interval_varies() {
    let scenario = Scenario::load(
        None,
        &[
            "run.duration_s=3".into(),
            "gyro.bias_instability_deg_h=5".into(),
        ],
    )
    .unwrap();
    let period_s = scenario.sample_period_s();
    let mut samples = scenario_samples(&scenario, scenario.sample_count() + 1);
    for s in &mut samples {
        // Deterministic, bounded and never reordering: within +-0.2 periods of the nominal
        // time, so each interval is 0.6 to 1.4 periods.
        s.time_s = s.index as f64 * period_s + 0.2 * period_s * (s.index as f64 * 2.0).sin();
    }
    let intervals: Vec<f64> = samples
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    let spread = intervals
        .iter()
        .fold(0.0_f64, |m, dt| m.max((dt - period_s).abs()));
    assert!(
        spread > 0.3 * period_s,
        "the intervals hardly vary: {spread}"
    );
    let (outcomes, dynamic, fixed, _) =
        samples_in_lockstep(FilterSettings::from_scenario(&scenario), &samples);
    println!("outcomes {outcomes:?}\ndynamic {dynamic:?}\nstatic {fixed:?}");
    assert_eq!(
        outcomes[3], 0,
        "an irregular interval re-anchored: {outcomes:?}"
    );
    assert_eq!(outcomes[1] as usize, samples.len() - 1);
}
