//! The second unit as a spare, end to end offline: the cases (2 s faults at 8 s of
//! a 20 s run, default seed) isolated on the right unit, the attitude kept, and a stepped
//! unit's errors re-estimated.

use dimu_core::devices::faults::{DeviceFaultKind, DeviceFaultSpec, FaultedPart};
use dimu_core::health::Unit;
use dimu_core::health::spare::{HealthChange, HealthEvent};
use dimu_core::offline::OfflineRun;
use dimu_core::scenario::Scenario;
use dimu_core::state::{EPS_A, EPS_B};

struct Outcome {
    attitude_error_rad: f64,
    /// (time, unit) of every event that blames a unit: out or isolated.
    blamed: Vec<(f64, Unit)>,
}

fn run(fault: Option<DeviceFaultSpec>, redundancy: bool) -> Outcome {
    let mut s = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
    s.filter.redundancy = redundancy;
    if let Some(f) = &fault {
        s.schedule(f.clone());
    }
    let mut run = OfflineRun::new(&s);
    let mut attitude_error_rad = 0.0;
    while let Some(step) = run.next_step() {
        attitude_error_rad = step.attitude.compensated_error_rad;
    }
    let blamed = run.spare().map_or(Vec::new(), |spare| {
        spare
            .events()
            .iter()
            .filter(|e| {
                matches!(
                    e.what,
                    HealthChange::Out { .. } | HealthChange::Isolated { .. }
                )
            })
            .map(|e| (e.time_s, e.unit))
            .collect()
    });
    Outcome {
        attitude_error_rad,
        blamed,
    }
}

#[test]
fn a_failed_unit_is_isolated_and_the_attitude_kept() {
    let clean = run(None, true);
    assert!(clean.blamed.is_empty(), "{:?}", clean.blamed);
    let bound = 2.0 * clean.attitude_error_rad;
    for (part, kind, unit) in [
        (FaultedPart::ImuA, DeviceFaultKind::Stuck, Unit::ImuA),
        (FaultedPart::ImuB, DeviceFaultKind::Stuck, Unit::ImuB),
        (FaultedPart::ImuB, DeviceFaultKind::Saturated, Unit::ImuB),
        (FaultedPart::ImuA, DeviceFaultKind::BiasStep, Unit::ImuA),
        (FaultedPart::ImuB, DeviceFaultKind::BiasStep, Unit::ImuB),
    ] {
        let fault = DeviceFaultSpec::new(part, kind, 8.0, 2.0);
        let label = fault.label();
        let with = run(Some(fault.clone()), true);
        assert!(!with.blamed.is_empty(), "{label}: not isolated");
        assert!(
            with.blamed.iter().all(|(_, u)| *u == unit),
            "{label}: {:?}",
            with.blamed
        );
        assert!(
            with.blamed[0].0 >= 8.0 && with.blamed[0].0 <= 10.5,
            "{label}: {:?}",
            with.blamed
        );
        assert!(
            with.attitude_error_rad <= bound,
            "{label}: {} rad with the spare, clean {}",
            with.attitude_error_rad,
            clean.attitude_error_rad
        );
        if kind != DeviceFaultKind::BiasStep {
            // A bias step of 2 s costs the attitude little even without the spare (the
            // filter follows part of it): the figures are in FAULTS.md.
            let without = run(Some(fault), false);
            assert!(
                without.attitude_error_rad > bound,
                "{label}: {} rad without",
                without.attitude_error_rad
            );
        }
    }
}

/// A lasting 200 deg/h step on either unit: isolated, its errors re-opened, its bias
/// estimates back inside 3 sigma of the new truth within 10 s of the step, and the other
/// unit's inside theirs throughout (the filter takes nothing while the parity test decides,
/// so the shared estimate does not carry the fault into the healthy unit).
#[test]
fn a_stepped_unit_is_re_estimated() {
    for (part, unit, other) in [
        (FaultedPart::ImuA, Unit::ImuA, Unit::ImuB),
        (FaultedPart::ImuB, Unit::ImuB, Unit::ImuA),
    ] {
        let with = lasting_step(part, true);
        assert!(
            with.stepped_at_end <= 3.0,
            "{part:?}: the stepped unit's bias {:.2} sigma off at the end",
            with.stepped_at_end
        );
        assert!(
            with.healthy_worst <= 3.0,
            "{part:?}: the healthy unit's bias {:.2} sigma off at worst",
            with.healthy_worst
        );
        assert!(
            with.events
                .iter()
                .any(|e| e.unit == unit && matches!(e.what, HealthChange::Isolated { .. })),
            "{:?}",
            with.events
        );
        assert!(
            !with.events.iter().any(|e| e.unit == other
                && matches!(
                    e.what,
                    HealthChange::Isolated { .. } | HealthChange::Out { .. }
                )),
            "{:?}",
            with.events
        );
        // Without the spare the filter carries its confident pre-step estimate: the
        // stepped unit's biases are still far outside their sigmas at 18 s.
        let without = lasting_step(part, false);
        assert!(
            without.stepped_at_end > 3.0,
            "{part:?} without the spare: {:.2} sigma",
            without.stepped_at_end
        );
    }
}

/// A 200 deg/h step on one unit from 8 s to the end of an 18 s run.
struct LastingStep {
    /// The stepped unit's largest bias error at the end, in its sigmas.
    stepped_at_end: f64,
    /// The other unit's largest bias error at any time, in its sigmas.
    healthy_worst: f64,
    events: Vec<HealthEvent>,
}

fn lasting_step(part: FaultedPart, redundancy: bool) -> LastingStep {
    let mut s = Scenario::load(
        None,
        &[
            "run.duration_s=18".into(),
            format!("filter.redundancy={redundancy}"),
        ],
    )
    .unwrap();
    s.schedule(DeviceFaultSpec::new(
        part,
        DeviceFaultKind::BiasStep,
        8.0,
        100.0,
    ));
    let (stepped, healthy) = match part {
        FaultedPart::ImuA => (EPS_A, EPS_B),
        _ => (EPS_B, EPS_A),
    };
    let mut run = OfflineRun::new(&s);
    let (mut t, mut stepped_at_end, mut healthy_worst) = (0.0, 0.0, 0.0f64);
    while let Some(step) = run.next_step() {
        let p = step.filter.covariance();
        let error = step.state_error();
        let sigmas = |start: usize| {
            (0..3)
                .map(|i| error[start + i].abs() / p[(start + i, start + i)].sqrt())
                .fold(0.0, f64::max)
        };
        t = step.truth.time_s;
        stepped_at_end = sigmas(stepped);
        healthy_worst = healthy_worst.max(sigmas(healthy));
    }
    assert!(t >= 17.99, "{t}");
    LastingStep {
        stepped_at_end,
        healthy_worst,
        events: run.spare().map_or(Vec::new(), |s| s.events().to_vec()),
    }
}

/// Every device fault of the campaign: none is ever blamed on the healthy unit, and every
/// fault a device check or the parity test can see is put on its own unit.
#[test]
fn no_device_fault_is_blamed_on_the_wrong_unit() {
    use dimu_core::analysis::device_campaign::{Isolation, device_campaign, every_device_fault};
    let s = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
    let faults = every_device_fault(8.0, 2.0);
    assert_eq!(faults.len(), 2 * 6 + 2 * 3 + 2 * 2);
    let (_, rows) = device_campaign(&s, &faults);
    for row in &rows {
        assert_ne!(
            row.isolation,
            Isolation::WrongUnit,
            "{}: {:?}",
            row.fault,
            row.events
        );
    }
    let right = rows
        .iter()
        .filter(|r| r.isolation == Isolation::RightUnit)
        .count();
    // A sluggish motor still tracks its profile and is not seen.
    assert!(right >= 20, "{right} of {} on the right unit", rows.len());
}

/// A platform held while its encoder is stuck, then brought back to its profile, loses its
/// modulation once and has it back once: the return does not flicker across the limit.
#[test]
fn a_held_platform_s_modulation_is_lost_and_back_once() {
    let fault = DeviceFaultSpec::new(FaultedPart::EncoderB, DeviceFaultKind::Stuck, 8.0, 2.0);
    let mut s = Scenario::load(None, &["run.duration_s=20".into()]).unwrap();
    s.schedule(fault.clone());
    let mut run = OfflineRun::new(&s);
    while run.next_step().is_some() {}
    let kinds: Vec<&str> = run
        .spare()
        .unwrap()
        .events()
        .iter()
        .filter(|e| {
            matches!(
                e.what,
                HealthChange::ModulationLost | HealthChange::ModulationBack
            )
        })
        .map(|e| e.what.kind())
        .collect();
    assert_eq!(kinds, ["modulation_lost", "modulation_back"]);
}
