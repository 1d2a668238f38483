//! Every device fault on every part, each in its own offline run, with the spare on and
//! off: who was blamed, how soon, and what the attitude lost (`dimu campaign`'s device
//! table).

use crate::devices::faults::{DeviceFaultSpec, FaultedPart};
use crate::health::Unit;
use crate::health::spare::{HealthChange, HealthEvent};
use crate::offline::OfflineRun;
use crate::scenario::Scenario;
use rayon::prelude::*;
use serde::Serialize;

/// Every kind of device fault on every part it applies to, all axes, default parameters.
pub fn every_device_fault(at_s: f64, duration_s: f64) -> Vec<DeviceFaultSpec> {
    FaultedPart::ALL
        .into_iter()
        .flat_map(|part| {
            part.kinds()
                .iter()
                .map(move |&kind| DeviceFaultSpec::new(part, kind, at_s, duration_s))
        })
        .collect()
}

/// The unit a part belongs to (a unit is a triad with its encoder and its motor).
pub fn unit_of(part: FaultedPart) -> Unit {
    match part {
        FaultedPart::ImuA | FaultedPart::EncoderA | FaultedPart::MotorA => Unit::ImuA,
        FaultedPart::ImuB | FaultedPart::EncoderB | FaultedPart::MotorB => Unit::ImuB,
    }
}

/// Whom the health logic blamed for a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Isolation {
    RightUnit,
    /// Any blame on the healthy unit from the fault's start on, however late: a failure.
    WrongUnit,
    /// The units were seen to disagree, and the test said it could not tell which.
    NotIsolated,
    /// Nothing was seen.
    NotSeen,
}

impl Isolation {
    pub fn name(self) -> &'static str {
        match self {
            Isolation::RightUnit => "right unit",
            Isolation::WrongUnit => "WRONG UNIT",
            Isolation::NotIsolated => "not isolated",
            Isolation::NotSeen => "not seen",
        }
    }
}

/// One run's attitude error and health events.
#[derive(Debug, Clone, Serialize)]
pub struct CaseRun {
    /// The largest compensated attitude error from the fault's start to 1 s after its end.
    pub attitude_during_max_mrad: f64,
    pub attitude_end_mrad: f64,
    #[serde(skip)]
    pub events: Vec<HealthEvent>,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceCaseRow {
    pub fault: String,
    pub isolation: Isolation,
    /// From the fault's start to the first blame on the right unit, s.
    pub time_to_isolate_s: Option<f64>,
    pub with_spare: CaseRun,
    pub without_spare: CaseRun,
    /// The health events of the run with the spare, described.
    pub events: Vec<String>,
}

/// Runs `scenario` with `fault` (none: the clean run) and the spare on or off.
pub fn run_case(scenario: &Scenario, fault: Option<&DeviceFaultSpec>, spare: bool) -> CaseRun {
    let mut s = scenario.clone();
    s.filter.redundancy = spare;
    let window = fault.map(|f| (f.start_s, f.start_s + f.duration_s + 1.0));
    if let Some(f) = fault {
        s.schedule(f.clone());
    }
    let mut run = OfflineRun::new(&s);
    let (mut during, mut end) = (0.0_f64, 0.0);
    while let Some(step) = run.next_step() {
        let t = step.truth.time_s;
        end = step.attitude.compensated_error_rad;
        if window.is_some_and(|(from, to)| t >= from && t <= to) {
            during = during.max(end);
        }
    }
    CaseRun {
        attitude_during_max_mrad: during * 1e3,
        attitude_end_mrad: end * 1e3,
        events: run.spare().map_or(Vec::new(), |s| s.events().to_vec()),
    }
}

/// Whom the events blame for `fault`, and how soon.
pub fn classify(fault: &DeviceFaultSpec, events: &[HealthEvent]) -> (Isolation, Option<f64>) {
    let faulty = unit_of(fault.device);
    let (from, to) = (fault.start_s, fault.start_s + fault.duration_s + 1.0);
    let is_blame = |e: &HealthEvent| {
        matches!(
            e.what,
            HealthChange::Out { .. } | HealthChange::Isolated { .. } | HealthChange::ModulationLost
        )
    };
    // A clean run blames nothing, so a blame on the healthy unit at any time from the
    // fault's start on is the fault's doing: a wrong isolation, however late.
    if events
        .iter()
        .any(|e| e.time_s >= from && is_blame(e) && e.unit != faulty)
    {
        return (Isolation::WrongUnit, None);
    }
    let blamed: Vec<&HealthEvent> = events
        .iter()
        .filter(|e| e.time_s >= from && e.time_s <= to && is_blame(e))
        .collect();
    if let Some(first) = blamed.first() {
        return (Isolation::RightUnit, Some(first.time_s - fault.start_s));
    }
    let disagreed = events.iter().any(|e| {
        e.time_s >= from && e.time_s <= to && matches!(e.what, HealthChange::NotIsolated { .. })
    });
    if disagreed {
        (Isolation::NotIsolated, None)
    } else {
        (Isolation::NotSeen, None)
    }
}

/// The clean run (spare on) and every fault's row, the runs in parallel.
pub fn device_campaign(
    scenario: &Scenario,
    faults: &[DeviceFaultSpec],
) -> (CaseRun, Vec<DeviceCaseRow>) {
    let clean = run_case(scenario, None, true);
    let rows = faults
        .par_iter()
        .map(|fault| {
            let with_spare = run_case(scenario, Some(fault), true);
            let without_spare = run_case(scenario, Some(fault), false);
            let (isolation, time_to_isolate_s) = classify(fault, &with_spare.events);
            DeviceCaseRow {
                fault: fault.label(),
                isolation,
                time_to_isolate_s,
                events: with_spare
                    .events
                    .iter()
                    .map(|e| format!("{:.3} s: {}", e.time_s, e.describe()))
                    .collect(),
                with_spare,
                without_spare,
            }
        })
        .collect();
    (clean, rows)
}
