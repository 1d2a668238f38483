//! Joining the parts of one sample that arrive on different topics at different moments: the
//! truth, the filter's estimate and the attitude of one `sample_index`.
//!
//! A [`SampleJoin`] is a ring of a fixed number of slots (a window of the most recent sample
//! indices), allocated once: it never grows. A part goes to slot `sample_index % window`; a
//! newer index evicts the older one there (counted as incomplete if it never became a row), a
//! part older than the window is counted and dropped. Each sample yields its [`Row`] once, when
//! its last part arrives; the parts stay in the window afterwards, for look-ups.

use dimu_core::attitude::attitude_error_rad;
use dimu_core::state::{STATE_COUNT, STATES};
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, TruthMsg, flags};
use nalgebra::{Quaternion, UnitQuaternion};

/// Slots of the default window: about 4 s at 1 kHz.
pub const DEFAULT_WINDOW: usize = 4096;

/// What the join keeps of a truth message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPart {
    pub time_s: f64,
    pub attitude_wxyz: [f64; 4],
    /// SI, the filter's order.
    pub state: [f64; STATE_COUNT],
    pub flags: u32,
}

impl From<&TruthMsg> for TruthPart {
    fn from(m: &TruthMsg) -> Self {
        TruthPart {
            time_s: m.time_s,
            attitude_wxyz: m.attitude_wxyz,
            state: m.state,
            flags: m.flags,
        }
    }
}

/// What the join keeps of an estimate: the state and the standard deviations (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatePart {
    pub time_s: f64,
    pub state: [f64; STATE_COUNT],
    /// `sqrt(P[i][i])`.
    pub sigma: [f64; STATE_COUNT],
    pub nis: f64,
    pub flags: u32,
}

impl From<&EstimateMsg> for EstimatePart {
    fn from(m: &EstimateMsg) -> Self {
        EstimatePart {
            time_s: m.time_s,
            state: m.state,
            sigma: std::array::from_fn(|i| m.covariance[i * STATE_COUNT + i].sqrt()),
            nis: m.nis,
            flags: m.flags,
        }
    }
}

/// What the join keeps of an attitude message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudePart {
    pub compensated_wxyz: [f64; 4],
    pub raw_wxyz: [f64; 4],
    pub flags: u32,
}

impl From<&AttitudeMsg> for AttitudePart {
    fn from(m: &AttitudeMsg) -> Self {
        AttitudePart {
            compensated_wxyz: m.compensated_wxyz,
            raw_wxyz: m.raw_wxyz,
            flags: m.flags,
        }
    }
}

/// Attitude errors of one sample against its truth, mrad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeErrors {
    pub sample_index: u64,
    pub time_s: f64,
    pub compensated_mrad: f64,
    pub raw_mrad: f64,
}

impl AttitudeErrors {
    pub fn of(sample_index: u64, attitude: &AttitudePart, truth: &TruthPart) -> AttitudeErrors {
        let t = quaternion(truth.attitude_wxyz);
        AttitudeErrors {
            sample_index,
            time_s: truth.time_s,
            compensated_mrad: attitude_error_rad(&quaternion(attitude.compensated_wxyz), &t) * 1e3,
            raw_mrad: attitude_error_rad(&quaternion(attitude.raw_wxyz), &t) * 1e3,
        }
    }
}

/// A `[w, x, y, z]` message quaternion, taken as it is (it was normalised by its producer;
/// normalising again could change the last bit and the error with it).
fn quaternion(wxyz: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]))
}

/// One complete sample in display units: a row of `estimates.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub sample_index: u64,
    pub time_s: f64,
    pub estimate: [f64; STATE_COUNT],
    pub sigma: [f64; STATE_COUNT],
    pub truth: [f64; STATE_COUNT],
    pub attitude_error_compensated_mrad: f64,
    pub attitude_error_raw_mrad: f64,
    pub nis: f64,
    /// A part carried [`flags::END_OF_RUN`]: the last row of the run.
    pub end_of_run: bool,
}

impl Row {
    /// Converts to display units the way the offline `simulate` command does:
    /// `value * to_display`, `sigma * |to_display|`.
    pub fn assemble(
        sample_index: u64,
        truth: &TruthPart,
        estimate: &EstimatePart,
        attitude: &AttitudePart,
    ) -> Row {
        let k = |i: usize| STATES[i].to_display;
        let errors = AttitudeErrors::of(sample_index, attitude, truth);
        Row {
            sample_index,
            time_s: estimate.time_s,
            estimate: std::array::from_fn(|i| estimate.state[i] * k(i)),
            sigma: std::array::from_fn(|i| estimate.sigma[i] * k(i).abs()),
            truth: std::array::from_fn(|i| truth.state[i] * k(i)),
            attitude_error_compensated_mrad: errors.compensated_mrad,
            attitude_error_raw_mrad: errors.raw_mrad,
            nis: estimate.nis,
            end_of_run: (truth.flags | estimate.flags | attitude.flags) & flags::END_OF_RUN != 0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    index: Option<u64>,
    truth: Option<TruthPart>,
    estimate: Option<EstimatePart>,
    attitude: Option<AttitudePart>,
    emitted: bool,
}

/// Counters of a [`SampleJoin`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct JoinCounts {
    /// Rows completed.
    pub rows: u64,
    /// Samples evicted from the window before all three parts arrived.
    pub incomplete: u64,
    /// Parts that arrived after their sample had left the window.
    pub too_old: u64,
}

/// The bounded window of samples being joined (see the module documentation).
#[derive(Debug, Clone)]
pub struct SampleJoin {
    slots: Vec<Slot>,
    counts: JoinCounts,
}

impl Default for SampleJoin {
    fn default() -> Self {
        SampleJoin::new(DEFAULT_WINDOW)
    }
}

impl SampleJoin {
    /// A window of `window` samples (at least 1).
    pub fn new(window: usize) -> SampleJoin {
        SampleJoin {
            slots: vec![Slot::default(); window.max(1)],
            counts: JoinCounts::default(),
        }
    }

    pub fn insert_truth(&mut self, m: &TruthMsg) -> Option<Row> {
        self.insert(m.sample_index, |s| s.truth = Some(m.into()))
    }

    pub fn insert_estimate(&mut self, m: &EstimateMsg) -> Option<Row> {
        self.insert(m.sample_index, |s| s.estimate = Some(m.into()))
    }

    pub fn insert_attitude(&mut self, m: &AttitudeMsg) -> Option<Row> {
        self.insert(m.sample_index, |s| s.attitude = Some(m.into()))
    }

    /// The truth of `sample_index`, if it is in the window.
    pub fn truth(&self, sample_index: u64) -> Option<&TruthPart> {
        self.slot(sample_index).and_then(|s| s.truth.as_ref())
    }

    /// The attitude errors of the newest sample in the window that has both its attitude and
    /// its truth.
    pub fn latest_attitude_errors(&self) -> Option<AttitudeErrors> {
        self.slots
            .iter()
            .filter_map(|s| Some((s.index?, s.attitude.as_ref()?, s.truth.as_ref()?)))
            .max_by_key(|(index, _, _)| *index)
            .map(|(index, attitude, truth)| AttitudeErrors::of(index, attitude, truth))
    }

    pub fn counts(&self) -> JoinCounts {
        self.counts
    }

    fn slot(&self, sample_index: u64) -> Option<&Slot> {
        let slot = &self.slots[(sample_index % self.slots.len() as u64) as usize];
        (slot.index == Some(sample_index)).then_some(slot)
    }

    fn insert(&mut self, sample_index: u64, put: impl FnOnce(&mut Slot)) -> Option<Row> {
        let window = self.slots.len() as u64;
        let slot = &mut self.slots[(sample_index % window) as usize];
        match slot.index {
            Some(i) if i > sample_index => {
                self.counts.too_old += 1;
                return None;
            }
            Some(i) if i < sample_index => {
                if !slot.emitted {
                    self.counts.incomplete += 1;
                }
                *slot = Slot::default();
            }
            _ => {}
        }
        slot.index = Some(sample_index);
        put(slot);
        if slot.emitted {
            return None;
        }
        let (Some(truth), Some(estimate), Some(attitude)) =
            (&slot.truth, &slot.estimate, &slot.attitude)
        else {
            return None;
        };
        slot.emitted = true;
        self.counts.rows += 1;
        Some(Row::assemble(sample_index, truth, estimate, attitude))
    }

    /// Samples in the window that never became a row (for the summary at the end).
    pub fn pending(&self) -> u64 {
        self.slots
            .iter()
            .filter(|s| s.index.is_some() && !s.emitted)
            .count() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dimu_core::state::{PHI_A, state_index};

    fn truth(index: u64) -> TruthMsg {
        let mut m = TruthMsg {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        m.state[PHI_A] = 0.25;
        m
    }

    fn estimate(index: u64) -> EstimateMsg {
        let mut m = EstimateMsg {
            sample_index: index,
            time_s: index as f64 * 1e-3,
            nis: 1.5,
            ..Default::default()
        };
        let i = state_index("mis_a_yz_mrad").unwrap();
        m.state[i] = 1e-3;
        m.covariance[i * STATE_COUNT + i] = 4e-6;
        m
    }

    fn attitude(index: u64, angle_rad: f64) -> AttitudeMsg {
        let (s, c) = (angle_rad / 2.0).sin_cos();
        AttitudeMsg {
            sample_index: index,
            compensated_wxyz: [c, 0.0, 0.0, s],
            raw_wxyz: [c, s, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn a_row_comes_once_when_the_last_part_arrives_in_any_order() {
        let mut join = SampleJoin::new(8);
        assert!(join.insert_attitude(&attitude(3, 0.002)).is_none());
        assert!(join.insert_estimate(&estimate(3)).is_none());
        let row = join.insert_truth(&truth(3)).expect("complete");
        assert_eq!(
            join.insert_truth(&truth(3)),
            None,
            "a duplicate part yields no second row"
        );
        assert_eq!(row.sample_index, 3);
        let i = state_index("mis_a_yz_mrad").unwrap();
        // mis_a_yz sits at C(2,1) with a minus sign: 1e-3 rad shows as -1 mrad, its sigma as +2.
        assert!((row.estimate[i] + 1.0).abs() < 1e-12 && (row.sigma[i] - 2.0).abs() < 1e-12);
        assert_eq!(row.truth[PHI_A], 0.25);
        assert!((row.attitude_error_compensated_mrad - 2.0).abs() < 1e-9);
        assert!((row.attitude_error_raw_mrad - 2.0).abs() < 1e-9);
        assert_eq!(row.nis, 1.5);
        assert!(!row.end_of_run);
        assert_eq!(join.counts().rows, 1);
    }

    #[test]
    fn the_window_is_bounded_and_counts_what_it_drops() {
        let mut join = SampleJoin::new(4);
        join.insert_truth(&truth(1));
        join.insert_truth(&truth(5)); // evicts incomplete sample 1
        assert_eq!(join.counts().incomplete, 1);
        assert!(join.insert_estimate(&estimate(1)).is_none());
        assert_eq!(join.counts().too_old, 1);
        assert!(join.truth(1).is_none() && join.truth(5).is_some());
        for i in 6..1000 {
            join.insert_truth(&truth(i));
        }
        assert_eq!(join.slots.len(), 4);
        assert_eq!(join.pending(), 4);
    }

    #[test]
    fn attitude_errors_pair_attitude_with_the_truth_of_the_same_sample() {
        let mut join = SampleJoin::new(16);
        join.insert_truth(&truth(10));
        join.insert_attitude(&attitude(10, 0.001));
        join.insert_attitude(&attitude(11, 0.005)); // its truth has not arrived
        let errors = join.latest_attitude_errors().unwrap();
        assert_eq!(errors.sample_index, 10);
        assert!((errors.compensated_mrad - 1.0).abs() < 1e-9);
        join.insert_truth(&truth(11));
        assert_eq!(join.latest_attitude_errors().unwrap().sample_index, 11);
    }

    #[test]
    fn end_of_run_on_any_part_marks_the_row() {
        let mut join = SampleJoin::new(4);
        join.insert_truth(&truth(2));
        join.insert_estimate(&EstimateMsg {
            flags: flags::END_OF_RUN,
            ..estimate(2)
        });
        assert!(join.insert_attitude(&attitude(2, 0.0)).unwrap().end_of_run);
    }
}
