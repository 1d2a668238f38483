//! Topic faults, applied at the publisher: each sample on its way out passes through a
//! [`TopicInjector`], which drops, freezes, garbles, biases, delays, reorders or re-times it
//! while a fault on that topic is active (in sample time, from the sample index, which is
//! the device's own clock and survives every timestamp fault).

use super::payload::FaultPayload;
use super::spec::{FaultKind, FaultParams, FaultSpec};
use crate::messages::flags::END_OF_RUN;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// Faults one topic may carry at once; more are refused.
pub const MAX_FAULTS: usize = 16;
/// Samples a `delayed` fault may hold back.
const MAX_HELD: usize = 4096;

/// A fault began or ended on a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    Injected {
        fault_id: u32,
        sample_index: u64,
        time_s: f64,
    },
    Cleared {
        fault_id: u32,
        sample_index: u64,
        time_s: f64,
    },
}

#[derive(Debug, Clone)]
struct Scheduled {
    id: u32,
    kind: FaultKind,
    params: FaultParams,
    duration_s: f64,
    /// None: begins with the next sample (a live injection).
    start_s: Option<f64>,
    active: bool,
    done: bool,
}

/// The faults of one topic and what they hold (a frozen value, delayed samples, a sample
/// waiting to be swapped).
#[derive(Debug)]
pub struct TopicInjector<T: FaultPayload> {
    period_s: f64,
    faults: Vec<Scheduled>,
    frozen: Option<T>,
    held: VecDeque<T>,
    swap: Option<T>,
    slow_count: u64,
    rng: ChaCha8Rng,
}

impl<T: FaultPayload> TopicInjector<T> {
    /// An injector for a topic whose samples come every `period_s`; `seed` drives garbage
    /// and drops.
    pub fn new(period_s: f64, seed: u64) -> Self {
        TopicInjector {
            period_s,
            faults: Vec::with_capacity(MAX_FAULTS),
            frozen: None,
            held: VecDeque::with_capacity(MAX_HELD),
            swap: None,
            slow_count: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Schedules a fault (a topic kind; others are ignored). False if the topic has too
    /// many already.
    pub fn add(&mut self, id: u32, spec: &FaultSpec) -> bool {
        if !spec.kind.acts_on_topic() {
            return true;
        }
        if self.faults.len() >= MAX_FAULTS {
            return false;
        }
        self.faults.push(Scheduled {
            id,
            kind: spec.kind,
            params: spec.params(),
            duration_s: spec.duration_s,
            start_s: spec.start_s,
            active: false,
            done: false,
        });
        true
    }

    /// True when no fault is scheduled that has not ended and nothing is held back: every
    /// sample would pass through unchanged, so its publisher may send it as it is.
    pub fn idle(&self) -> bool {
        self.faults.iter().all(|f| f.done) && self.held.is_empty() && self.swap.is_none()
    }

    /// True while any fault is active or holds samples back.
    pub fn busy(&self) -> bool {
        self.faults.iter().any(|f| f.active) || !self.held.is_empty() || self.swap.is_some()
    }

    /// Passes one sample through the active faults: `emit` gets whatever goes out now (none,
    /// one, or several), `transition` every fault that began or ended with this sample.
    pub fn apply(
        &mut self,
        sample: T,
        emit: &mut dyn FnMut(T),
        transition: &mut dyn FnMut(Transition),
    ) {
        let index = sample.sample_index();
        let t = index as f64 * self.period_s;
        self.update_activity(index, t, emit, transition);
        if sample.flags() & END_OF_RUN != 0 {
            // The run's last sample always goes out, after whatever was held: downstream
            // processes finish on it.
            self.release_held(f64::INFINITY, emit);
            if let Some(held) = self.swap.take() {
                emit(held);
            }
            emit(sample);
            return;
        }
        if !self.faults.iter().any(|f| f.active) {
            emit(sample);
            return;
        }
        let mut sample = sample;
        for i in 0..self.faults.len() {
            let f = &self.faults[i];
            if !f.active {
                continue;
            }
            let (kind, p) = (f.kind, f.params);
            match kind {
                FaultKind::Off => return,
                FaultKind::Intermittent => {
                    if self.rng.random_bool(p.drop_probability.clamp(0.0, 1.0)) {
                        return;
                    }
                }
                FaultKind::Slow => {
                    self.slow_count += 1;
                    if !(self.slow_count - 1).is_multiple_of(u64::from(p.keep_every.max(1))) {
                        return;
                    }
                }
                FaultKind::Stuck => match &self.frozen {
                    Some(frozen) => sample.freeze_to(frozen),
                    None => self.frozen = Some(sample),
                },
                FaultKind::Garbage => sample.garble(&mut self.rng),
                FaultKind::Wrong => sample.make_wrong(&p),
                FaultKind::TimeBackward => sample.shift_time(-p.jump_s, self.period_s),
                FaultKind::TimeForward => sample.shift_time(p.jump_s, self.period_s),
                FaultKind::Delayed => {
                    if self.held.len() < MAX_HELD {
                        self.held.push_back(sample);
                    }
                    self.release_held(t - p.delay_s, emit);
                    return;
                }
                FaultKind::Reorder => match self.swap.take() {
                    None => {
                        self.swap = Some(sample);
                        return;
                    }
                    Some(earlier) => {
                        emit(sample);
                        sample = earlier;
                    }
                },
                FaultKind::Crash | FaultKind::Hang | FaultKind::Hog | FaultKind::SlowLoop => {}
            }
        }
        emit(sample);
    }

    /// Starts and ends faults at sample time `t`; what an ending fault held goes out first.
    fn update_activity(
        &mut self,
        index: u64,
        t: f64,
        emit: &mut dyn FnMut(T),
        transition: &mut dyn FnMut(Transition),
    ) {
        for i in 0..self.faults.len() {
            let f = &mut self.faults[i];
            if f.done {
                continue;
            }
            let start = *f.start_s.get_or_insert(t);
            let now_active = t >= start && t < start + f.duration_s;
            if now_active == f.active {
                continue;
            }
            f.active = now_active;
            let (fault_id, kind) = (f.id, f.kind);
            if now_active {
                transition(Transition::Injected {
                    fault_id,
                    sample_index: index,
                    time_s: t,
                });
                continue;
            }
            f.done = true;
            match kind {
                FaultKind::Stuck => self.frozen = None,
                FaultKind::Delayed => self.release_held(f64::INFINITY, emit),
                FaultKind::Reorder => {
                    if let Some(held) = self.swap.take() {
                        emit(held);
                    }
                }
                _ => {}
            }
            transition(Transition::Cleared {
                fault_id,
                sample_index: index,
                time_s: t,
            });
        }
        self.faults.retain(|f| !f.done);
    }

    /// Emits the held samples whose sample time is at or before `up_to_s`.
    fn release_held(&mut self, up_to_s: f64, emit: &mut dyn FnMut(T)) {
        while let Some(front) = self.held.front() {
            if front.sample_index() as f64 * self.period_s > up_to_s {
                break;
            }
            if let Some(held) = self.held.pop_front() {
                emit(held);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::TopicId;
    use crate::messages::SensorSampleMsg;

    const DT: f64 = 1e-3;

    fn sample(index: u64) -> SensorSampleMsg {
        SensorSampleMsg {
            sample_index: index,
            time_s: index as f64 * DT,
            gyro_a_rad_s: [index as f64, 0.0, 0.0],
            ..Default::default()
        }
    }

    /// Runs samples 0..100 through a fault from 0.010 s for 0.020 s; returns what went out
    /// and the transitions.
    fn run(spec: FaultSpec) -> (Vec<SensorSampleMsg>, Vec<Transition>) {
        let mut injector = TopicInjector::new(DT, 7);
        assert!(injector.add(3, &spec));
        let (mut out, mut transitions) = (Vec::new(), Vec::new());
        for i in 0..100 {
            injector.apply(sample(i), &mut |s| out.push(s), &mut |t| {
                transitions.push(t)
            });
        }
        (out, transitions)
    }

    fn fault(kind: FaultKind) -> FaultSpec {
        FaultSpec::on_topic(TopicId::SensorSample, kind, 0.010, 0.020)
    }

    fn indices(out: &[SensorSampleMsg]) -> Vec<u64> {
        out.iter().map(|s| s.sample_index).collect()
    }

    #[test]
    fn off_drops_the_window_and_reports_both_ends() {
        let (out, transitions) = run(fault(FaultKind::Off));
        assert_eq!(out.len(), 80);
        assert!(!indices(&out).contains(&10) && !indices(&out).contains(&29));
        assert!(indices(&out).contains(&30));
        assert!(matches!(
            transitions[..],
            [
                Transition::Injected {
                    fault_id: 3,
                    sample_index: 10,
                    ..
                },
                Transition::Cleared {
                    fault_id: 3,
                    sample_index: 30,
                    ..
                }
            ]
        ));
    }

    #[test]
    fn stuck_freezes_data_but_not_index() {
        let (out, _) = run(fault(FaultKind::Stuck));
        assert_eq!(out.len(), 100);
        assert!(out[10..30].iter().all(|s| s.gyro_a_rad_s[0] == 10.0));
        assert!(
            out[10..30]
                .iter()
                .enumerate()
                .all(|(i, s)| s.sample_index == 10 + i as u64)
        );
        assert_eq!(out[30].gyro_a_rad_s[0], 30.0);
    }

    #[test]
    fn garbage_contains_non_finite_values() {
        let (out, _) = run(fault(FaultKind::Garbage));
        assert!(
            out[10..30]
                .iter()
                .any(|s| s.gyro_a_rad_s.iter().any(|v| !v.is_finite()))
        );
        assert_eq!(out[31], sample(31));
    }

    #[test]
    fn wrong_biases_triad_a() {
        let (out, _) = run(fault(FaultKind::Wrong));
        let bias = out[15].gyro_a_rad_s[1];
        assert!(
            bias > 0.0 && bias < 0.01,
            "1000 deg/h is 4.8 mrad/s, got {bias}"
        );
        assert_eq!(out[35], sample(35));
    }

    #[test]
    fn slow_keeps_one_in_ten() {
        let (out, _) = run(fault(FaultKind::Slow));
        assert_eq!(out.len(), 80 + 2);
    }

    #[test]
    fn delayed_releases_everything_in_order_and_late() {
        let mut spec = fault(FaultKind::Delayed);
        spec.delay_ms = Some(5.0);
        let mut injector = TopicInjector::new(DT, 7);
        injector.add(0, &spec);
        let mut out = Vec::new();
        for i in 0..100u64 {
            injector.apply(
                sample(i),
                &mut |s| out.push((i, s.sample_index)),
                &mut |_| {},
            );
        }
        assert_eq!(out.len(), 100);
        assert!(out.windows(2).all(|w| w[0].1 < w[1].1), "order kept");
        assert!(
            out.iter().any(|(when, index)| when - index == 5),
            "held 5 samples"
        );
    }

    #[test]
    fn intermittent_drops_about_its_share() {
        let mut spec =
            FaultSpec::on_topic(TopicId::SensorSample, FaultKind::Intermittent, 0.0, 1.0);
        spec.drop_probability = Some(0.3);
        let mut injector = TopicInjector::new(DT, 11);
        injector.add(0, &spec);
        let mut kept = 0;
        for i in 0..1000 {
            injector.apply(sample(i), &mut |_| kept += 1, &mut |_| {});
        }
        assert!((620..780).contains(&kept), "kept {kept}");
    }

    #[test]
    fn time_faults_move_the_timestamp_only() {
        let (out, _) = run(fault(FaultKind::TimeBackward));
        assert!((out[12].time_s - (0.012 - 0.1)).abs() < 1e-12);
        assert_eq!(out[12].sample_index, 12);
        let (out, _) = run(fault(FaultKind::TimeForward));
        assert!((out[12].time_s - 0.112).abs() < 1e-12);
    }

    #[test]
    fn reorder_swaps_pairs_and_loses_nothing() {
        let (out, _) = run(fault(FaultKind::Reorder));
        let got = indices(&out);
        assert_eq!(got.len(), 100);
        assert_eq!(&got[10..14], &[11, 10, 13, 12]);
        let mut sorted = got.clone();
        sorted.sort();
        assert_eq!(sorted, (0..100).collect::<Vec<_>>());
    }

    #[test]
    fn the_last_sample_always_goes_out() {
        let spec = FaultSpec::on_topic(TopicId::SensorSample, FaultKind::Off, 0.0, 10.0);
        let mut injector = TopicInjector::new(DT, 1);
        injector.add(0, &spec);
        let mut out = Vec::new();
        for i in 0..10 {
            let mut s = sample(i);
            s.flags = if i == 9 { END_OF_RUN } else { 0 };
            injector.apply(s, &mut |s| out.push(s.sample_index), &mut |_| {});
        }
        assert_eq!(out, vec![9]);
    }

    #[test]
    fn a_live_fault_begins_with_the_next_sample() {
        let mut spec = fault(FaultKind::Off);
        spec.start_s = None;
        let mut injector = TopicInjector::new(DT, 1);
        let mut out = Vec::new();
        for i in 0..50 {
            if i == 20 {
                injector.add(0, &spec);
            }
            injector.apply(sample(i), &mut |s| out.push(s.sample_index), &mut |_| {});
        }
        assert_eq!(out.len(), 30);
        assert!(!out.contains(&20) && out.contains(&40));
    }
}
