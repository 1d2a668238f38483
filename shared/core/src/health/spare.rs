//! The second unit as a spare: what the device checks and the parity test decide, sample by
//! sample, for the filter and the attitude.
//!
//! * A unit whose gyro or encoder a check flags is **out**: the filter takes no sample
//!   while it is (the difference measurement needs both triads), and the attitude goes on
//!   with the other unit (IMU A compensated and turned to the body through its platform
//!   angle when IMU B is out). It is back in after [`RETURN_AFTER_SAMPLES`] clean samples.
//! * From a parity window that disagrees to the test's verdict, the filter takes no
//!   sample: its estimate is shared by both units through their difference, and would
//!   carry the fault into the healthy unit's errors meanwhile.
//! * A unit the parity test isolates (a plausible bias or scale-factor step) is
//!   **re-converging**: the filter re-opens the covariance of its twelve error states
//!   ([`ModulationFilter::reopen`]) and re-estimates them, and puts the healthy unit's
//!   (which followed the fault until it was isolated) back to the estimate from before the
//!   fault's onset ([`ModulationFilter::restore`]); the attitude uses the other
//!   unit meanwhile, and the unit is back in once its bias sigmas are within
//!   [`RECONVERGED_SIGMA_RATIO`] of the other unit's.
//! * A disagreement the test cannot pin on either unit is reported as such and blames
//!   neither: the estimate no longer fits the data, so the filter re-opens the covariance
//!   of all its error states and re-learns them, rather than trusting an estimate that is
//!   wrong with a small sigma (a later test against it could blame the healthy unit: the
//!   aftermath of an encoder's missed counts did, before).
//! * A platform off its profile (a stalled or weak motor) keeps its unit in, but its
//!   modulation is gone: the report says which errors are no longer observable.

use super::Unit;
use super::checks::{DeviceChecks, Findings, SampleFindings};
use super::parity::{ParityMonitor, ParitySettings, ParityVerdict};
use crate::filter::ModulationFilter;
use crate::sample::SensorSample;
use crate::scenario::Scenario;
use crate::state::{C_A, C_B, DELTA, EPS_A, EPS_B};

/// Clean samples before an out unit is taken back.
pub const RETURN_AFTER_SAMPLES: u32 = 200;
/// Events kept over a run (preallocated: no allocation on the sample path); later ones
/// are counted, not kept.
pub const EVENT_CAPACITY: usize = 256;
/// A re-converging unit is back in once each of its bias sigmas is at most this many times
/// the other unit's on the same axis.
pub const RECONVERGED_SIGMA_RATIO: f64 = 2.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnitState {
    In,
    /// A device check flagged it.
    Out,
    /// Isolated by the parity test; its errors are being re-estimated.
    Reconverging,
}

/// Which unit integrates the attitude over a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttitudeSource {
    ImuB,
    /// IMU A, the spare.
    ImuA,
    /// Neither: the body rate is held.
    Hold,
}

/// What the spare logic decides for one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Whether the filter may take the sample.
    pub filter_sample: bool,
    pub attitude_from: AttitudeSource,
}

/// Something the health logic found or did, for the run's report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthEvent {
    pub time_s: f64,
    pub unit: Unit,
    pub what: HealthChange,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HealthChange {
    /// A device check took the unit out.
    Out {
        part: &'static str,
        findings: Findings,
    },
    Back,
    Isolated {
        confidence: f64,
        fit_a: f64,
        fit_b: f64,
    },
    Reconverged,
    /// The units disagree and the test cannot tell which (reported on IMU B by
    /// convention; `unit` means nothing here).
    NotIsolated {
        fit_a: f64,
        fit_b: f64,
    },
    /// The unit's platform is off its profile: its modulation is lost.
    ModulationLost,
    ModulationBack,
}

impl HealthChange {
    /// What happened, as a key for machine-readable reports.
    pub fn kind(&self) -> &'static str {
        match self {
            HealthChange::Out { .. } => "out",
            HealthChange::Back => "back",
            HealthChange::Isolated { .. } => "isolated",
            HealthChange::Reconverged => "reconverged",
            HealthChange::NotIsolated { .. } => "not_isolated",
            HealthChange::ModulationLost => "modulation_lost",
            HealthChange::ModulationBack => "modulation_back",
        }
    }
}

impl HealthEvent {
    pub fn describe(&self) -> String {
        let unit = self.unit.name();
        match &self.what {
            HealthChange::Out { part, findings } => {
                format!("{unit} out: {part} {}", findings.describe())
            }
            HealthChange::Back => format!("{unit} back in"),
            HealthChange::Isolated { confidence, .. } => format!(
                "{unit} isolated by the parity test ({:.1} % against the other unit); its errors re-opened",
                100.0 * confidence
            ),
            HealthChange::Reconverged => format!("{unit} re-estimated, back in"),
            HealthChange::NotIsolated { fit_a, fit_b } => format!(
                "the units disagree, not isolated (fit residuals: A {fit_a:.1}, B {fit_b:.1})"
            ),
            HealthChange::ModulationLost => {
                let axes = match self.unit {
                    Unit::ImuA => {
                        "A's errors along its rotation axis (body y) and those its turning separated"
                    }
                    Unit::ImuB => {
                        "B's errors along its rotation axis (body x) and those its turning separated"
                    }
                };
                format!(
                    "{unit}'s platform off its profile: modulation lost, {axes} no longer observable"
                )
            }
            HealthChange::ModulationBack => format!("{unit}'s platform back on its profile"),
        }
    }
}

/// The spare logic's state over a run.
#[derive(Debug, Clone)]
pub struct Spare {
    checks: DeviceChecks,
    parity: ParityMonitor,
    state: [UnitState; 2],
    clean_streak: [u32; 2],
    modulation_lost: [bool; 2],
    /// Samples in a row each platform has been on its profile.
    on_profile_streak: [u32; 2],
    /// The sample under way is held back from the filter while the parity test decides.
    withheld_for_parity: bool,
    events: Vec<HealthEvent>,
    events_dropped: u64,
}

fn index(unit: Unit) -> usize {
    unit as usize
}

/// The unit a sample's findings take out, with the part and what was found.
fn flagged(f: &SampleFindings, unit: Unit) -> Option<(&'static str, Findings)> {
    let (gyro, encoder) = match unit {
        Unit::ImuA => ((f.imu_a, "imu_a"), (f.encoder_a, "encoder_a")),
        Unit::ImuB => ((f.imu_b, "imu_b"), (f.encoder_b, "encoder_b")),
    };
    [gyro, encoder]
        .into_iter()
        .find(|(findings, _)| !findings.is_empty())
        .map(|(findings, part)| (part, findings))
}

impl Spare {
    pub fn new(scenario: &Scenario, filter: &ModulationFilter) -> Spare {
        Spare {
            checks: DeviceChecks::new(scenario),
            parity: ParityMonitor::new(filter.settings(), ParitySettings::default()),
            state: [UnitState::In; 2],
            clean_streak: [0; 2],
            modulation_lost: [false; 2],
            on_profile_streak: [0; 2],
            withheld_for_parity: false,
            events: Vec::with_capacity(EVENT_CAPACITY),
            events_dropped: 0,
        }
    }

    pub fn events(&self) -> &[HealthEvent] {
        &self.events
    }

    pub fn state(&self, unit: Unit) -> UnitState {
        self.state[index(unit)]
    }

    /// Events beyond [`EVENT_CAPACITY`], counted only.
    pub fn events_dropped(&self) -> u64 {
        self.events_dropped
    }

    fn event(&mut self, time_s: f64, unit: Unit, what: HealthChange) {
        if self.events.len() < EVENT_CAPACITY {
            self.events.push(HealthEvent { time_s, unit, what });
        } else {
            self.events_dropped += 1;
        }
    }

    /// A sample the acquisition could not complete: the checks and the parity test start
    /// afresh after it (a reading two seconds after the last is no jump).
    pub fn gap(&mut self) {
        self.checks.gap();
        self.parity.gap();
        self.withheld_for_parity = false;
    }

    /// A sample with a part missing (the acquisition could not complete it): the filter
    /// takes none of it (as [`Spare::gap`]). The attitude goes on with the unit that
    /// carries it, IMU B while it is in: where IMU A's parts are what is missing, B's
    /// readings are whole and are integrated; where B's are, the attitude stepper bridges
    /// them with IMU A or holds the body rate ([`crate::attitude_stepper::AttitudeStepper`]).
    pub fn incomplete(&mut self) -> Decision {
        self.gap();
        let attitude_from = if self.state[index(Unit::ImuB)] == UnitState::In {
            AttitudeSource::ImuB
        } else if self.state[index(Unit::ImuA)] == UnitState::In {
            AttitudeSource::ImuA
        } else {
            AttitudeSource::Hold
        };
        Decision {
            filter_sample: false,
            attitude_from,
        }
    }

    /// Checks a sample the acquisition found complete and decides its use.
    pub fn before_filter(&mut self, sample: &SensorSample) -> Decision {
        let findings = self.checks.check(sample);
        let t = sample.time_s;
        for unit in [Unit::ImuA, Unit::ImuB] {
            let i = index(unit);
            match flagged(&findings, unit) {
                Some((part, found)) => {
                    self.clean_streak[i] = 0;
                    if self.state[i] != UnitState::Out {
                        self.state[i] = UnitState::Out;
                        let findings = found;
                        self.event(t, unit, HealthChange::Out { part, findings });
                    }
                }
                None if self.state[i] == UnitState::Out => {
                    self.clean_streak[i] += 1;
                    if self.clean_streak[i] >= RETURN_AFTER_SAMPLES {
                        self.state[i] = UnitState::In;
                        self.event(t, unit, HealthChange::Back);
                    }
                }
                None => {}
            }
            let motor = if unit == Unit::ImuA {
                findings.motor_a
            } else {
                findings.motor_b
            };
            // Lost at once, back after as many samples on the profile as a unit takes to be
            // back in: a platform returning to its profile crosses the limit back and forth
            // for a few samples.
            let off_profile = motor.contains(Findings::TRACKING);
            self.on_profile_streak[i] = if off_profile {
                0
            } else {
                self.on_profile_streak[i].saturating_add(1)
            };
            if off_profile && !self.modulation_lost[i] {
                self.modulation_lost[i] = true;
                self.event(t, unit, HealthChange::ModulationLost);
            } else if self.modulation_lost[i] && self.on_profile_streak[i] >= RETURN_AFTER_SAMPLES {
                self.modulation_lost[i] = false;
                self.event(t, unit, HealthChange::ModulationBack);
            }
        }
        let out = |u: Unit| self.state[index(u)] == UnitState::Out;
        let unit_out = out(Unit::ImuA) || out(Unit::ImuB);
        if unit_out {
            self.parity.gap();
        }
        // While the parity test decides, the filter takes nothing: its estimate, shared by
        // both units through their difference, would follow the fault into the healthy
        // unit's errors (4 sigma off within the 2 s the test takes, before this).
        self.withheld_for_parity = !unit_out && self.parity.is_suspect();
        let filter_sample = !unit_out && !self.withheld_for_parity;
        let attitude_from = match (self.state[0], self.state[1]) {
            (_, UnitState::In) => AttitudeSource::ImuB,
            (UnitState::In, _) => AttitudeSource::ImuA,
            // B out, A re-converging: B's reading is unusable, A's the better of the two.
            (UnitState::Reconverging, UnitState::Out) => AttitudeSource::ImuA,
            _ => AttitudeSource::Hold,
        };
        Decision {
            filter_sample,
            attitude_from,
        }
    }

    /// Why [`Spare::before_filter`]'s decision kept its sample from the filter.
    pub fn withheld_reason(&self) -> &'static str {
        if self.withheld_for_parity {
            "held back while the parity test decides"
        } else {
            "a unit is out (device check)"
        }
    }

    /// After the filter's step: the parity test on a sample the filter took (`accepted`)
    /// or that was held back for it, and what its verdict makes the filter do.
    pub fn after_filter(
        &mut self,
        sample: &SensorSample,
        filter: &mut ModulationFilter,
        accepted: bool,
    ) {
        if !accepted && !self.withheld_for_parity {
            self.parity.gap();
            return;
        }
        let t = sample.time_s;
        if let Some(unit) = [Unit::ImuA, Unit::ImuB]
            .into_iter()
            .find(|u| self.state[index(*u)] == UnitState::Reconverging)
        {
            if reconverged(filter, unit) {
                self.state[index(unit)] = UnitState::In;
                self.event(t, unit, HealthChange::Reconverged);
                self.parity.restart();
            }
            // The test waits: the re-opened estimate is no reference yet.
            return;
        }
        let verdict = self
            .parity
            .push(sample, &filter.estimated_errors(), filter.covariance());
        match verdict {
            Some(ParityVerdict::Isolated {
                unit,
                confidence,
                fit_a,
                fit_b,
                ..
            }) => {
                // The healthy unit's estimate followed the fault until it was isolated:
                // back to the test's reference from before the onset, with delta.
                if let Some((x, p)) = self.parity.reference() {
                    let healthy = if unit == Unit::ImuA { C_B } else { C_A };
                    let mut states = [DELTA; 13];
                    for (k, state) in states.iter_mut().take(12).enumerate() {
                        *state = healthy + k;
                    }
                    filter.restore(&states, &x.to_error_vector(), &p);
                }
                let start = if unit == Unit::ImuA { C_A } else { C_B };
                filter.reopen(start, 12);
                self.state[index(unit)] = UnitState::Reconverging;
                let what = HealthChange::Isolated {
                    confidence,
                    fit_a,
                    fit_b,
                };
                self.event(t, unit, what);
                self.parity.restart();
            }
            Some(ParityVerdict::NotIsolated { fit_a, fit_b, .. }) => {
                // The estimate disagrees with the data beyond chance and neither unit's
                // step explains it: neither is blamed, and the estimate's covariance is
                // re-opened, so that it is re-learnt rather than trusted (a later test
                // against an estimate that is wrong with a small sigma could blame the
                // healthy unit).
                filter.reopen(C_A, 2 * 12 + 1);
                self.event(t, Unit::ImuB, HealthChange::NotIsolated { fit_a, fit_b });
                self.parity.restart();
            }
            _ => {}
        }
    }
}

/// Whether a re-opened unit's bias sigmas are back near the other unit's.
fn reconverged(filter: &ModulationFilter, unit: Unit) -> bool {
    let p = filter.covariance();
    let (mine, other) = match unit {
        Unit::ImuA => (EPS_A, EPS_B),
        Unit::ImuB => (EPS_B, EPS_A),
    };
    (0..3).all(|i| {
        p[(mine + i, mine + i)].sqrt() <= RECONVERGED_SIGMA_RATIO * p[(other + i, other + i)].sqrt()
    })
}
