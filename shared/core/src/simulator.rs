//! The hardware stand-in: true attitude, platform angles, and the four devices' streams,
//! each on its own clock: both gyro triads (equation 1, exact, each reading the mean rate or
//! the angle increment over its own interval) and both encoders, stamped and delivered
//! through their simulated transport (`devices::transport`).
//!
//! Time advances in ticks of IMU B's true period (IMU B is the master; the motor commands
//! act per tick). Within a tick the devices' sample instants fall where their clocks put
//! them; a triad's interval that spans ticks is integrated piece by piece. In the
//! synchronous case every instant is a tick's end, and each reading is computed exactly as
//! one mean over the whole tick.

use crate::devices::clock::DeviceClock;
use crate::devices::config::ImuOutput;
use crate::devices::faults::{DeviceFaults, Drive};
use crate::devices::transport::{DeviceLink, InFlight, seconds_to_ns};
use crate::devices::{Device, DeviceReading, Quantity};
use crate::frames::{Mat3, Vec3, body_to_platform_a, mounting_delta, rotation_x};
use crate::motion::{BodyMotion, ModulationProfile};
use crate::motor::{MotorCommand, PlatformState};
use crate::scenario::Scenario;
use crate::sensors::{BiasDrift, EncoderModel, Stream, draw_gyro_errors, normal, rng};
use crate::state::GyroErrors;
use crate::units::{RAD_PER_DEG, arw_to_sample_sigma_rad_s};
use nalgebra::{Quaternion, UnitQuaternion};
use rand_chacha::ChaCha8Rng;

/// What really happened at one sample time; flight code never sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub index: u64,
    pub time_s: f64,
    /// Body to reference frame.
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vec3,
    pub phi_a_rad: f64,
    pub phi_b_rad: f64,
    /// The gyro errors in force (bias including its drift, if any).
    pub errors: GyroErrors,
}

/// Four-point Gauss-Legendre nodes on [-1, 1] and their weights: exact for polynomials of
/// degree 7, so the interval mean of these smooth rates is exact to rounding.
const GAUSS_NODES: [f64; 4] = [
    -0.861_136_311_594_052_6,
    -0.339_981_043_584_856_3,
    0.339_981_043_584_856_3,
    0.861_136_311_594_052_6,
];
const GAUSS_WEIGHTS: [f64; 4] = [
    0.347_854_845_137_453_9,
    0.652_145_154_862_546_1,
    0.652_145_154_862_546_1,
    0.347_854_845_137_453_9,
];

/// The most readings one tick hands over (the transport's capacity per master period);
/// what arrives beyond it waits for the next tick.
pub const MAX_READINGS_PER_TICK: usize = 32;

/// Motor commands kept, by the sample they answer.
const COMMAND_RING: usize = 8;

/// A triad's motion accumulated since its last sample instant.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Accumulated {
    Empty,
    /// One piece: its length and mean rate (kept as they are, so that a reading whose
    /// interval is one whole tick is that tick's mean, bit for bit).
    One {
        len_s: f64,
        mean: Vec3,
    },
    /// Several pieces: their total length and the integral of the rate.
    Many {
        len_s: f64,
        integral: Vec3,
    },
}

impl Accumulated {
    fn add(&mut self, len_s: f64, mean: Vec3) {
        *self = match *self {
            Accumulated::Empty => Accumulated::One { len_s, mean },
            Accumulated::One { len_s: l, mean: m } => Accumulated::Many {
                len_s: l + len_s,
                integral: m * l + mean * len_s,
            },
            Accumulated::Many { len_s: l, integral } => Accumulated::Many {
                len_s: l + len_s,
                integral: integral + mean * len_s,
            },
        }
    }

    /// Length and mean rate of the whole interval.
    fn take(&mut self) -> (f64, Vec3) {
        let out = match *self {
            Accumulated::Empty => (0.0, Vec3::zeros()),
            Accumulated::One { len_s, mean } => (len_s, mean),
            Accumulated::Many { len_s, integral } => (len_s, integral / len_s),
        };
        *self = Accumulated::Empty;
        out
    }
}

/// One device's stream: its clock, the next sample it will take, its transport.
#[derive(Debug, Clone)]
struct DeviceStream {
    device: Device,
    clock: DeviceClock,
    next_seq: u64,
    link: DeviceLink,
    /// Triads: output form, per-reading noise, the interval under way.
    output: ImuOutput,
    sigma_rad_s: f64,
    started: bool,
    piece_start_tau_s: f64,
    accumulated: Accumulated,
}

/// A sample instant inside the current tick.
#[derive(Debug, Clone, Copy)]
struct Event {
    tau_s: f64,
    device: Device,
    seq: u64,
    instant_s: f64,
}

pub struct Simulator {
    /// IMU B's true period: one tick.
    tick_s: f64,
    master: DeviceClock,
    sample_count: usize,
    /// Ticks past the last sample, for the acquisition's alignment delay.
    extra_ticks: u64,
    /// Ticks from a motor command's sample to the end of the interval it drives.
    command_lead: u64,
    motion: BodyMotion,
    errors: GyroErrors,
    transfer_a: Mat3,
    transfer_b: Mat3,
    mounting: Mat3,
    drift: Option<BiasDrift>,
    drift_a: Vec3,
    drift_b: Vec3,
    encoder_a: EncoderModel,
    encoder_b: EncoderModel,
    gyro_noise: ChaCha8Rng,
    encoder_noise: ChaCha8Rng,
    streams: [DeviceStream; 4],
    events: Vec<Event>,
    in_flight: InFlight,
    next_index: u64,
    attitude: UnitQuaternion<f64>,
    platform_a: PlatformState,
    platform_b: PlatformState,
    commands: [Option<MotorCommand>; COMMAND_RING],
    in_force: MotorCommand,
    late_commands: u64,
    consecutive_late: u64,
    /// One part of the hardware failing at a time (`[[fault]] device = ...`).
    faults: DeviceFaults,
}

impl Simulator {
    pub fn new(s: &Scenario) -> Simulator {
        let errors = draw_gyro_errors(s);
        let [x, y, z] = s.motion.initial_attitude_xyz_deg.map(|d| d * RAD_PER_DEG);
        let stream = |device: Device| {
            let c = s.devices.of(device);
            let rate_hz = c.rate_hz(s.run.sample_rate_hz);
            DeviceStream {
                device,
                clock: DeviceClock::new(rate_hz, c.phase_us * 1e-6, c.clock_drift_ppm),
                next_seq: 0,
                link: DeviceLink::new(c, s.run.seed, device),
                output: c.output,
                sigma_rad_s: arw_to_sample_sigma_rad_s(s.gyro.arw_deg_sqrt_h, rate_hz),
                started: false,
                piece_start_tau_s: 0.0,
                accumulated: Accumulated::Empty,
            }
        };
        let streams = Device::ALL.map(stream);
        let master = streams[Device::ImuB as usize].clock;
        let delay = s.acquisition.alignment_delay_samples as u64;
        Simulator {
            tick_s: master.true_period_s,
            master,
            sample_count: s.sample_count(),
            extra_ticks: delay,
            command_lead: s.motor_command_lead(),
            motion: BodyMotion::from_scenario(s),
            transfer_a: errors.a.transfer_matrix(),
            transfer_b: errors.b.transfer_matrix(),
            mounting: mounting_delta(errors.delta_rad),
            errors,
            drift: BiasDrift::from_scenario(s),
            drift_a: Vec3::zeros(),
            drift_b: Vec3::zeros(),
            encoder_a: EncoderModel::from_scenario(s, 0),
            encoder_b: EncoderModel::from_scenario(s, 1),
            gyro_noise: rng(s.run.seed, Stream::GyroNoise),
            encoder_noise: rng(s.run.seed, Stream::EncoderNoise),
            streams,
            events: Vec::with_capacity(4 * MAX_READINGS_PER_TICK),
            in_flight: InFlight::with_capacity(16 * MAX_READINGS_PER_TICK),
            next_index: 0,
            attitude: UnitQuaternion::from_euler_angles(x, y, z),
            platform_a: Self::initial_platform(s),
            platform_b: Self::initial_platform(s),
            commands: [None; COMMAND_RING],
            in_force: MotorCommand::default(),
            late_commands: 0,
            consecutive_late: 0,
            faults: DeviceFaults::from_scenario(s),
        }
    }

    /// Both platforms start on the profile, already turning at its rate.
    fn initial_platform(s: &Scenario) -> PlatformState {
        let start = ModulationProfile::from_scenario(s).at(0.0);
        PlatformState {
            angle_rad: start.angle_rad,
            rate_rad_s: start.rate_rad_s,
        }
    }

    /// Hands the sim a motor command; the command from sample `k` drives the interval that
    /// ends at tick `k + 2 + delay` (one period of actuation delay after the acquisition
    /// made sample `k`, `delay` periods after its interval ended).
    pub fn submit_command(&mut self, command: MotorCommand) {
        self.commands[(command.from_sample % COMMAND_RING as u64) as usize] = Some(command);
    }

    /// Whether the motor command the next tick's interval needs has arrived (always true
    /// for the first ticks, which run on the initial command).
    pub fn has_due_command(&self) -> bool {
        let Some(due) = self.next_index.checked_sub(self.command_lead) else {
            return true;
        };
        self.commands[(due % COMMAND_RING as u64) as usize].is_some_and(|c| c.from_sample == due)
    }

    /// Intervals for which the due motor command had not arrived (the last one was held).
    pub fn late_commands(&self) -> u64 {
        self.late_commands
    }

    /// The command for the interval that ends at tick `index`.
    fn command_for(&mut self, index: u64) -> MotorCommand {
        let Some(due) = index.checked_sub(self.command_lead) else {
            return self.in_force;
        };
        match self.commands[(due % COMMAND_RING as u64) as usize] {
            Some(c) if c.from_sample == due => {
                self.in_force = c;
                self.consecutive_late = 0;
            }
            _ => {
                self.late_commands += 1;
                self.consecutive_late += 1;
                // The drive's own watchdog: one late command is held, then the platform
                // coasts at its rate rather than accelerate on a stale command.
                if self.consecutive_late > 1 {
                    self.in_force.accel_a_rad_s2 = 0.0;
                    self.in_force.accel_b_rad_s2 = 0.0;
                }
            }
        }
        self.in_force
    }

    /// A motor fault over the tick from `t0_s`: a stalled platform stops dead and stays; a
    /// sluggish one gets a fraction of the commanded acceleration.
    fn apply_drive_faults(&mut self, t0_s: f64, command: &mut MotorCommand) {
        for (a, platform, accel) in [
            (true, &mut self.platform_a, &mut command.accel_a_rad_s2),
            (false, &mut self.platform_b, &mut command.accel_b_rad_s2),
        ] {
            match self.faults.drive(a, t0_s) {
                Drive::Healthy => {}
                Drive::Stalled => {
                    platform.rate_rad_s = 0.0;
                    *accel = 0.0;
                }
                Drive::Weak(fraction) => *accel *= fraction,
            }
        }
    }

    /// The constant errors this run drew.
    pub fn errors(&self) -> &GyroErrors {
        &self.errors
    }

    /// Samples of the run, including the encoder-only sample 0.
    pub fn sample_count(&self) -> usize {
        self.sample_count + 1
    }

    /// Ticks the simulator runs: the run's samples and the alignment delay after them.
    pub fn tick_count(&self) -> u64 {
        self.sample_count as u64 + 1 + self.extra_ticks
    }

    /// The true rate of IMU A's or IMU B's platform frame, in its own frame, `tau` into the
    /// tick that starts at `t0`.
    fn platform_rate(&self, device: Device, t0: f64, tau: f64, command: &MotorCommand) -> Vec3 {
        let w = self.motion.body_rate_rad_s(t0 + tau);
        if device == Device::ImuA {
            let a = self.platform_a.at(command.accel_a_rad_s2, tau);
            body_to_platform_a(a.angle_rad) * (w + Vec3::new(0.0, a.rate_rad_s, 0.0))
        } else {
            let b = self.platform_b.at(command.accel_b_rad_s2, tau);
            rotation_x(b.angle_rad) * (self.mounting * w + Vec3::new(b.rate_rad_s, 0.0, 0.0))
        }
    }

    /// Mean platform rate over `[tau0, tau1]` of the tick that starts at `t0`.
    fn mean_platform_rate(
        &self,
        device: Device,
        t0: f64,
        tau0: f64,
        tau1: f64,
        command: &MotorCommand,
    ) -> Vec3 {
        let half = (tau1 - tau0) / 2.0;
        let mut sum = Vec3::zeros();
        for (node, weight) in GAUSS_NODES.iter().zip(GAUSS_WEIGHTS) {
            sum += self.platform_rate(device, t0, tau0 + half * (1.0 + node), command) * weight;
        }
        sum / 2.0
    }

    /// Classical RK4 on the quaternion over the tick from `t0` with the analytic body rate,
    /// in two sub-steps: error far below a nanoradian over the paper's run.
    fn integrate_attitude(&mut self, t0: f64) {
        let derivative = |q: &Quaternion<f64>, t: f64| {
            let w = self.motion.body_rate_rad_s(t);
            q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5
        };
        let h = self.tick_s / 2.0;
        let mut q = *self.attitude.quaternion();
        for sub in 0..2 {
            let t = t0 + sub as f64 * h;
            let k1 = derivative(&q, t);
            let k2 = derivative(&(q + k1 * (h / 2.0)), t + h / 2.0);
            let k3 = derivative(&(q + k2 * (h / 2.0)), t + h / 2.0);
            let k4 = derivative(&(q + k3 * h), t + h);
            q += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        self.attitude = UnitQuaternion::from_quaternion(q);
    }

    /// The devices' sample instants in the tick `(t0, t1]` (at tick 0, those at 0), in
    /// order of time, ties in device order.
    fn collect_events(&mut self, t0: f64, t1: f64, first_tick: bool) {
        self.events.clear();
        for stream in &mut self.streams {
            loop {
                let instant_s = stream.clock.instant_s(stream.next_seq);
                let inside = if first_tick {
                    instant_s <= t1
                } else {
                    instant_s > t0 && instant_s <= t1
                };
                if !inside {
                    break;
                }
                // An instant at the tick's end is the tick's whole length in, exactly.
                let tau_s = if instant_s == t1 {
                    self.tick_s
                } else {
                    instant_s - t0
                };
                let tau_s = if first_tick { 0.0 } else { tau_s };
                self.events.push(Event {
                    tau_s,
                    device: stream.device,
                    seq: stream.next_seq,
                    instant_s,
                });
                stream.next_seq += 1;
            }
        }
        self.events
            .sort_by(|a, b| a.tau_s.total_cmp(&b.tau_s).then(a.device.cmp(&b.device)));
    }

    /// The reading of triad `device` at the end of its interval, `tau` into the tick.
    fn triad_reading(
        &mut self,
        event: &Event,
        t0: f64,
        command: &MotorCommand,
    ) -> Option<DeviceReading> {
        let i = event.device as usize;
        if !self.streams[i].started {
            let s = &mut self.streams[i];
            s.started = true;
            s.piece_start_tau_s = event.tau_s;
            return None;
        }
        let piece_start = self.streams[i].piece_start_tau_s;
        if event.tau_s > piece_start {
            let mean = self.mean_platform_rate(event.device, t0, piece_start, event.tau_s, command);
            self.streams[i]
                .accumulated
                .add(event.tau_s - piece_start, mean);
        }
        let s = &mut self.streams[i];
        s.piece_start_tau_s = event.tau_s;
        let (len_s, mean) = s.accumulated.take();
        let sigma = s.sigma_rad_s;
        let output = s.output;
        let noise = Vec3::from_fn(|_, _| sigma * normal(&mut self.gyro_noise));
        let mut rate = if event.device == Device::ImuA {
            self.transfer_a * mean + self.errors.a.bias_rad_s + self.drift_a + noise
        } else {
            self.transfer_b * mean + self.errors.b.bias_rad_s + self.drift_b + noise
        };
        if !self.faults.is_empty() {
            self.faults
                .apply_to_gyro(event.device, event.instant_s, &mean, &mut rate);
        }
        let (quantity, raw) = match output {
            ImuOutput::Rate => (Quantity::Rate, rate),
            ImuOutput::DeltaAngle => (Quantity::DeltaAngle, rate * len_s),
        };
        Some(DeviceReading {
            device: event.device,
            seq: event.seq,
            timestamp_ns: 0,
            quantity,
            raw: raw.into(),
            scale: 1.0,
            offset: 0.0,
        })
    }

    /// The reading of encoder `device`, `tau` into the tick.
    fn encoder_reading(&mut self, event: &Event, command: &MotorCommand) -> DeviceReading {
        let (model, platform, accel) = if event.device == Device::EncoderA {
            (&self.encoder_a, &self.platform_a, command.accel_a_rad_s2)
        } else {
            (&self.encoder_b, &self.platform_b, command.accel_b_rad_s2)
        };
        let phi = if event.tau_s == 0.0 {
            platform.angle_rad
        } else {
            platform.at(accel, event.tau_s).angle_rad
        };
        let (mut count, scale) = model.counts(phi, normal(&mut self.encoder_noise));
        if !self.faults.is_empty() {
            self.faults
                .apply_to_encoder(event.device, event.instant_s, &mut count, scale);
        }
        DeviceReading {
            device: event.device,
            seq: event.seq,
            timestamp_ns: 0,
            quantity: Quantity::Angle,
            raw: [count, 0.0, 0.0],
            scale,
            offset: 0.0,
        }
    }

    /// Runs one tick: the readings that arrived by its end go into `arrived` (emptied
    /// first), and the truth at its end is returned; None after the last tick.
    pub fn next_tick(&mut self, arrived: &mut Vec<DeviceReading>) -> Option<TruthSample> {
        arrived.clear();
        let index = self.next_index;
        if index >= self.tick_count() {
            return None;
        }
        self.next_index += 1;
        let t1 = self.master.instant_s(index);
        let first_tick = index == 0;
        let t0 = if first_tick {
            t1
        } else {
            self.master.instant_s(index - 1)
        };
        let mut command = if first_tick {
            self.in_force
        } else {
            self.command_for(index)
        };
        if !first_tick && !self.faults.is_empty() {
            self.apply_drive_faults(t0, &mut command);
        }
        if !first_tick && let Some(drift) = self.drift {
            drift.step(&mut self.drift_a, &mut self.gyro_noise);
            drift.step(&mut self.drift_b, &mut self.gyro_noise);
        }
        self.collect_events(t0, t1, first_tick);
        for n in 0..self.events.len() {
            let event = self.events[n];
            let reading = if event.device.is_encoder() {
                Some(self.encoder_reading(&event, &command))
            } else {
                self.triad_reading(&event, t0, &command)
            };
            if let Some(mut reading) = reading
                && let Some(delivery) = self.streams[event.device as usize]
                    .link
                    .deliver(event.instant_s)
            {
                reading.timestamp_ns = delivery.timestamp_ns;
                self.in_flight.send(reading, delivery.arrival_ns);
            }
        }
        if !first_tick {
            // The triads' intervals under way run on to the tick's end.
            for i in [Device::ImuA as usize, Device::ImuB as usize] {
                let start = self.streams[i].piece_start_tau_s;
                if self.streams[i].started && start < self.tick_s {
                    let device = self.streams[i].device;
                    let mean = self.mean_platform_rate(device, t0, start, self.tick_s, &command);
                    self.streams[i].accumulated.add(self.tick_s - start, mean);
                }
                self.streams[i].piece_start_tau_s = 0.0;
            }
            self.platform_a.advance(command.accel_a_rad_s2, self.tick_s);
            self.platform_b.advance(command.accel_b_rad_s2, self.tick_s);
            self.integrate_attitude(t0);
        }
        self.in_flight
            .arrived(seconds_to_ns(t1), MAX_READINGS_PER_TICK, arrived);
        let (phi_a_rad, phi_b_rad) = (self.platform_a.angle_rad, self.platform_b.angle_rad);
        let mut errors = self.errors;
        errors.a.bias_rad_s += self.drift_a;
        errors.b.bias_rad_s += self.drift_b;
        self.faults.errors_at(t1, &mut errors);
        Some(TruthSample {
            index,
            time_s: t1,
            attitude: self.attitude,
            body_rate_rad_s: self.motion.body_rate_rad_s(t1),
            phi_a_rad,
            phi_b_rad,
            errors,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::SimulatedAcquisition;

    fn null_scenario(extra: &[&str]) -> Scenario {
        let mut overrides: Vec<String> = [
            "gyro.arw_deg_sqrt_h=0",
            "gyro.bias_deg_h=0",
            "gyro.scale_factor_ppm=0",
            "gyro.misalignment_mrad=0",
            "mounting.delta_mrad=0",
            "encoder.noise_arcsec=0",
            "encoder.resolution_bits=0",
            "run.duration_s=1",
        ]
        .map(String::from)
        .to_vec();
        overrides.extend(extra.iter().map(|s| s.to_string()));
        Scenario::load(None, &overrides).unwrap()
    }

    #[test]
    fn error_free_gyro_reads_the_mean_platform_rate() {
        let s = null_scenario(&[]);
        let mut sim = SimulatedAcquisition::new(&s);
        let (first, _) = sim.next_sample().unwrap();
        assert_eq!(first.sample.gyro_a_rad_s, Vec3::zeros());
        let (aligned, truth) = (0..99).map(|_| sim.next_sample().unwrap()).last().unwrap();
        let sample = aligned.sample;
        assert_eq!(sample.index, 99);
        // The platform-A reading expressed in the body, minus the platform rate, is the body
        // rate (to second order in the interval).
        let phi = truth.phi_a_rad;
        let body = body_to_platform_a(phi).transpose() * sample.gyro_a_rad_s;
        let phid = ModulationProfile::from_scenario(&s)
            .at(truth.time_s - 0.0005)
            .rate_rad_s;
        let w_mid = BodyMotion::from_scenario(&s).body_rate_rad_s(truth.time_s - 0.0005);
        assert!((body - Vec3::new(0.0, phid, 0.0) - w_mid).norm() < 1e-3);
        assert!((sample.encoder_a_rad - phi).abs() < 1e-15);
    }

    #[test]
    fn runs_are_reproducible() {
        let s = Scenario::load(None, &["run.duration_s=0.1".into()]).unwrap();
        let run = || {
            let mut sim = Simulator::new(&s);
            let mut readings = Vec::new();
            let mut all = Vec::new();
            while sim.next_tick(&mut readings).is_some() {
                all.extend_from_slice(&readings);
            }
            all
        };
        let a = run();
        // Each tick: both triads (none at tick 0) and both encoders.
        assert_eq!(a.len(), 101 * 4 - 2);
        assert_eq!(a, run());
    }

    /// A triad's interval that spans ticks is integrated piece by piece: with IMU A half a
    /// period out of phase, its reading over the constant-rate motion is that rate.
    #[test]
    fn an_interval_across_ticks_reads_its_mean_rate() {
        let s = null_scenario(&[
            "platform.amplitude_deg=0",
            "motion.body_rate_amplitude_rad_s=[0.1, 0.0, 0.0]",
            "motion.body_rate_frequency_hz=[0.0, 0.0, 0.0]",
            "motion.body_rate_phase_deg=[90.0, 0.0, 0.0]",
            "devices.imu_a.phase_us=500",
            "devices.imu_a.output=\"delta_angle\"",
        ]);
        let mut sim = Simulator::new(&s);
        let mut readings = Vec::new();
        let mut seen = 0;
        while sim.next_tick(&mut readings).is_some() {
            for r in readings.iter().filter(|r| r.device == Device::ImuA) {
                assert_eq!(r.quantity, Quantity::DeltaAngle);
                let expected = 0.1 * 1e-3;
                assert!((r.raw[0] - expected).abs() < 1e-15, "{:?}", r.raw);
                assert_eq!(r.timestamp_ns, 500_000 + r.seq as i64 * 1_000_000);
                seen += 1;
            }
        }
        assert_eq!(seen, 999);
    }

    #[test]
    fn attitude_integration_matches_a_constant_rate_rotation() {
        let s = Scenario::load(
            None,
            &[
                "motion.body_rate_amplitude_rad_s=[0.0, 0.0, 0.3]".into(),
                "motion.body_rate_frequency_hz=[0.0, 0.0, 0.0]".into(),
                "motion.body_rate_phase_deg=[0.0, 0.0, 90.0]".into(),
                "run.duration_s=10".into(),
            ],
        )
        .unwrap();
        let mut sim = Simulator::new(&s);
        let mut readings = Vec::new();
        let mut last = None;
        while let Some(truth) = sim.next_tick(&mut readings) {
            last = Some(truth);
        }
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
        assert!(last.unwrap().attitude.angle_to(&expected) < 1e-12);
    }
}
