//! Faults of one part of the hardware at a time, as the simulator applies them: a gyro
//! triad's axis (stuck, saturated, a bias or scale-factor step, a noise burst, spikes), an
//! encoder (missed counts, stuck, noisy) or a platform's motor (stalled, sluggish).
//!
//! They are `[[fault]]` tables that name a `device`, in datasheet units (the one fault
//! vocabulary, its parser and its checks are [`crate::faults`]):
//!
//! ```toml
//! [[fault]]
//! device = "imu_b"      # imu_a, imu_b, encoder_a, encoder_b, motor_a, motor_b
//! axis = "x"            # gyros only; left out, all three axes
//! kind = "bias_step"
//! start_s = 8.0
//! duration_s = 2.0
//! bias_deg_h = 200.0
//! ```
//!
//! Faults draw their randomness (noise bursts, spike signs) from a stream of their own, so
//! that every reading a fault does not touch is bit for bit that of the same seed's clean
//! run. A bias or scale-factor step is a change of the gyro's true errors: the truth the
//! simulator reports carries it, so the filter's errors are judged against the new truth.

use crate::devices::Device;
use crate::faults::FaultTable;
use crate::frames::Vec3;
use crate::scenario::Scenario;
use crate::sensors::{Stream, normal, rng};
use crate::state::GyroErrors;
use crate::units::{RAD_PER_DEG, arcsec_to_rad, deg_h_to_rad_s, ppm_to_ratio};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The part a device fault strikes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultedPart {
    ImuA,
    ImuB,
    EncoderA,
    EncoderB,
    MotorA,
    MotorB,
}

impl FaultedPart {
    pub const ALL: [FaultedPart; 6] = [
        FaultedPart::ImuA,
        FaultedPart::ImuB,
        FaultedPart::EncoderA,
        FaultedPart::EncoderB,
        FaultedPart::MotorA,
        FaultedPart::MotorB,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FaultedPart::ImuA => "imu_a",
            FaultedPart::ImuB => "imu_b",
            FaultedPart::EncoderA => "encoder_a",
            FaultedPart::EncoderB => "encoder_b",
            FaultedPart::MotorA => "motor_a",
            FaultedPart::MotorB => "motor_b",
        }
    }

    /// The device whose readings the fault changes (a motor's fault shows in none directly).
    pub fn device(self) -> Option<Device> {
        match self {
            FaultedPart::ImuA => Some(Device::ImuA),
            FaultedPart::ImuB => Some(Device::ImuB),
            FaultedPart::EncoderA => Some(Device::EncoderA),
            FaultedPart::EncoderB => Some(Device::EncoderB),
            FaultedPart::MotorA | FaultedPart::MotorB => None,
        }
    }

    pub(crate) fn is_gyro(self) -> bool {
        matches!(self, FaultedPart::ImuA | FaultedPart::ImuB)
    }

    fn is_encoder(self) -> bool {
        matches!(self, FaultedPart::EncoderA | FaultedPart::EncoderB)
    }

    /// The kinds of fault this part can have.
    pub fn kinds(self) -> &'static [DeviceFaultKind] {
        use DeviceFaultKind::*;
        if self.is_gyro() {
            &[Stuck, Saturated, BiasStep, ScaleStep, NoiseBurst, Spikes]
        } else if self.is_encoder() {
            &[MissedCounts, Stuck, Noisy]
        } else {
            &[Stalled, Sluggish]
        }
    }
}

/// A gyro triad's axis, in its sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        ["x", "y", "z"][self as usize]
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceFaultKind {
    /// Gyro axis or encoder: the output frozen (at `value_deg_s`, or at the first faulted
    /// reading).
    Stuck,
    /// Gyro axis: pegged at its range, with the sign of the first faulted reading.
    Saturated,
    /// Gyro axis: `bias_deg_h` added to its bias.
    BiasStep,
    /// Gyro axis: `scale_ppm` added to its scale factor.
    ScaleStep,
    /// Gyro axis: white noise of `noise_deg_s` added.
    NoiseBurst,
    /// Gyro axis: one reading in `spike_every` off by `spike_deg_s`, of random sign.
    Spikes,
    /// Encoder: `jump_arcsec` of counts lost (the angle jumps, and stays off until the fault
    /// ends: the index mark re-homes it).
    MissedCounts,
    /// Encoder: white noise of `noise_arcsec` added.
    Noisy,
    /// Motor: the platform stops dead and does not move.
    Stalled,
    /// Motor: only `torque_fraction` of the commanded acceleration.
    Sluggish,
}

impl DeviceFaultKind {
    pub const ALL: [DeviceFaultKind; 10] = [
        DeviceFaultKind::Stuck,
        DeviceFaultKind::Saturated,
        DeviceFaultKind::BiasStep,
        DeviceFaultKind::ScaleStep,
        DeviceFaultKind::NoiseBurst,
        DeviceFaultKind::Spikes,
        DeviceFaultKind::MissedCounts,
        DeviceFaultKind::Noisy,
        DeviceFaultKind::Stalled,
        DeviceFaultKind::Sluggish,
    ];

    pub fn from_name(name: &str) -> Option<DeviceFaultKind> {
        DeviceFaultKind::ALL.into_iter().find(|k| k.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            DeviceFaultKind::Stuck => "stuck",
            DeviceFaultKind::Saturated => "saturated",
            DeviceFaultKind::BiasStep => "bias_step",
            DeviceFaultKind::ScaleStep => "scale_step",
            DeviceFaultKind::NoiseBurst => "noise_burst",
            DeviceFaultKind::Spikes => "spikes",
            DeviceFaultKind::MissedCounts => "missed_counts",
            DeviceFaultKind::Noisy => "noisy",
            DeviceFaultKind::Stalled => "stalled",
            DeviceFaultKind::Sluggish => "sluggish",
        }
    }
}

/// One device fault as written (datasheet units; parameters left out take their default):
/// a [`crate::faults::Fault`], read from and written as its [`FaultTable`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FaultTable", into = "FaultTable")]
pub struct DeviceFaultSpec {
    pub device: FaultedPart,
    pub axis: Option<Axis>,
    pub kind: DeviceFaultKind,
    /// Sample time at which the fault begins, s.
    pub start_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// `stuck` gyro: the frozen value, deg/s (default: the first faulted reading).
    pub value_deg_s: Option<f64>,
    /// `saturated`: the gyro's range, deg/s (default 2000).
    pub range_deg_s: Option<f64>,
    /// `bias_step`, deg/h (default 200).
    pub bias_deg_h: Option<f64>,
    /// `scale_step`, ppm (default 5000).
    pub scale_ppm: Option<f64>,
    /// `noise_burst`: one sigma per reading, deg/s (default 2).
    pub noise_deg_s: Option<f64>,
    /// `spikes`: size, deg/s (default 100).
    pub spike_deg_s: Option<f64>,
    /// `spikes`: one reading in this many (default 50).
    pub spike_every: Option<u32>,
    /// `missed_counts`: the angle lost, arcsec (default 3600).
    pub jump_arcsec: Option<f64>,
    /// `noisy` encoder: one sigma per reading, arcsec (default 600).
    pub noise_arcsec: Option<f64>,
    /// `sluggish`: the fraction of the commanded acceleration the motor still gives
    /// (default 0.2).
    pub torque_fraction: Option<f64>,
}

/// The default range a `saturated` gyro pegs at, deg/s: a common MEMS full scale.
pub const DEFAULT_GYRO_RANGE_DEG_S: f64 = 2000.0;

/// A device fault's parameters, defaults filled in, in SI units (converted once, here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceFaultParams {
    pub value_rad_s: Option<f64>,
    pub range_rad_s: f64,
    pub bias_rad_s: f64,
    pub scale: f64,
    pub noise_rad_s: f64,
    pub spike_rad_s: f64,
    pub spike_every: u32,
    pub jump_rad: f64,
    pub noise_rad: f64,
    pub torque_fraction: f64,
}

impl DeviceFaultSpec {
    /// A fault of `kind` on every axis of `device`, default parameters.
    pub fn new(device: FaultedPart, kind: DeviceFaultKind, start_s: f64, duration_s: f64) -> Self {
        DeviceFaultSpec {
            device,
            axis: None,
            kind,
            start_s,
            duration_s,
            value_deg_s: None,
            range_deg_s: None,
            bias_deg_h: None,
            scale_ppm: None,
            noise_deg_s: None,
            spike_deg_s: None,
            spike_every: None,
            jump_arcsec: None,
            noise_arcsec: None,
            torque_fraction: None,
        }
    }

    /// "imu_b x bias_step", for reports.
    pub fn label(&self) -> String {
        match self.axis {
            Some(axis) => format!(
                "{} {} {}",
                self.device.name(),
                axis.name(),
                self.kind.name()
            ),
            None => format!("{} {}", self.device.name(), self.kind.name()),
        }
    }

    pub fn params(&self) -> DeviceFaultParams {
        DeviceFaultParams {
            value_rad_s: self.value_deg_s.map(|v| v * RAD_PER_DEG),
            range_rad_s: self.range_deg_s.unwrap_or(DEFAULT_GYRO_RANGE_DEG_S) * RAD_PER_DEG,
            bias_rad_s: deg_h_to_rad_s(self.bias_deg_h.unwrap_or(200.0)),
            scale: ppm_to_ratio(self.scale_ppm.unwrap_or(5000.0)),
            noise_rad_s: self.noise_deg_s.unwrap_or(2.0) * RAD_PER_DEG,
            spike_rad_s: self.spike_deg_s.unwrap_or(100.0) * RAD_PER_DEG,
            spike_every: self.spike_every.unwrap_or(50),
            jump_rad: arcsec_to_rad(self.jump_arcsec.unwrap_or(3600.0)),
            noise_rad: arcsec_to_rad(self.noise_arcsec.unwrap_or(600.0)),
            torque_fraction: self.torque_fraction.unwrap_or(0.2),
        }
    }

    /// Whether sample time `t_s` falls inside the fault.
    pub fn active_at(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }
}

/// What a motor fault leaves of a platform's drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    Healthy,
    /// The platform stands still.
    Stalled,
    /// This fraction of the commanded acceleration.
    Weak(f64),
}

#[derive(Debug, Clone)]
struct Scheduled {
    spec: DeviceFaultSpec,
    params: DeviceFaultParams,
    /// Per axis (encoders: index 0): the frozen value once the fault began.
    held: [Option<f64>; 3],
    /// Readings the fault has touched (the spikes' count).
    readings: u64,
}

impl Scheduled {
    fn axes(&self) -> impl Iterator<Item = usize> + use<> {
        let (lo, hi) = match self.spec.axis {
            Some(axis) => (axis.index(), axis.index() + 1),
            None => (0, 3),
        };
        lo..hi
    }
}

/// The run's device faults, applied by the simulator reading by reading.
#[derive(Debug, Clone)]
pub struct DeviceFaults {
    scheduled: Vec<Scheduled>,
    rng: ChaCha8Rng,
}

impl DeviceFaults {
    /// The scenario's device faults (its pipeline faults are the runtime's).
    pub fn from_scenario(scenario: &Scenario) -> DeviceFaults {
        let specs = scenario
            .faults
            .iter()
            .filter_map(crate::faults::Fault::device);
        DeviceFaults {
            scheduled: specs
                .map(|spec| Scheduled {
                    params: spec.params(),
                    spec: spec.clone(),
                    held: [None; 3],
                    readings: 0,
                })
                .collect(),
            rng: rng(scenario.run.seed, Stream::DeviceFaults),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.scheduled.is_empty()
    }

    /// Changes a triad's reading (its mean rate, rad/s) taken at `instant_s`: `platform_rate`
    /// is the true platform-frame rate the reading measured (a scale step scales it).
    pub fn apply_to_gyro(
        &mut self,
        device: Device,
        instant_s: f64,
        platform_rate: &Vec3,
        rate: &mut Vec3,
    ) {
        for f in &mut self.scheduled {
            if f.spec.device.device() != Some(device) || !f.spec.active_at(instant_s) {
                continue;
            }
            f.readings += 1;
            let p = f.params;
            for i in f.axes() {
                match f.spec.kind {
                    DeviceFaultKind::Stuck => {
                        rate[i] = *f.held[i].get_or_insert(p.value_rad_s.unwrap_or(rate[i]));
                    }
                    DeviceFaultKind::Saturated => {
                        let sign = *f.held[i].get_or_insert(if rate[i] < 0.0 { -1.0 } else { 1.0 });
                        rate[i] = sign * p.range_rad_s;
                    }
                    DeviceFaultKind::BiasStep => rate[i] += p.bias_rad_s,
                    DeviceFaultKind::ScaleStep => rate[i] += p.scale * platform_rate[i],
                    DeviceFaultKind::NoiseBurst => {
                        rate[i] += p.noise_rad_s * normal(&mut self.rng);
                    }
                    DeviceFaultKind::Spikes if f.readings % u64::from(p.spike_every) == 0 => {
                        let sign = if normal(&mut self.rng) < 0.0 {
                            -1.0
                        } else {
                            1.0
                        };
                        rate[i] += sign * p.spike_rad_s;
                    }
                    _ => {}
                }
            }
        }
    }

    /// Changes an encoder's reading (`count` of `scale` rad each) taken at `instant_s`.
    pub fn apply_to_encoder(
        &mut self,
        device: Device,
        instant_s: f64,
        count: &mut f64,
        scale: f64,
    ) {
        for f in &mut self.scheduled {
            if f.spec.device.device() != Some(device) || !f.spec.active_at(instant_s) {
                continue;
            }
            let quantised = scale != 1.0;
            let whole = |counts: f64| if quantised { counts.round() } else { counts };
            match f.spec.kind {
                DeviceFaultKind::Stuck => *count = *f.held[0].get_or_insert(*count),
                DeviceFaultKind::MissedCounts => *count -= whole(f.params.jump_rad / scale),
                DeviceFaultKind::Noisy => {
                    *count += whole(f.params.noise_rad * normal(&mut self.rng) / scale);
                }
                _ => {}
            }
        }
    }

    /// What platform A's (`a`) or B's drive gives over the tick that starts at `t_s`.
    pub fn drive(&self, a: bool, t_s: f64) -> Drive {
        let motor = if a {
            FaultedPart::MotorA
        } else {
            FaultedPart::MotorB
        };
        let mut drive = Drive::Healthy;
        for f in self
            .scheduled
            .iter()
            .filter(|f| f.spec.device == motor && f.spec.active_at(t_s))
        {
            drive = match f.spec.kind {
                DeviceFaultKind::Stalled => Drive::Stalled,
                DeviceFaultKind::Sluggish if drive == Drive::Healthy => {
                    Drive::Weak(f.params.torque_fraction)
                }
                _ => drive,
            };
        }
        drive
    }

    /// The errors in force at `t_s`: the bias and scale-factor steps added to `errors`.
    pub fn errors_at(&self, t_s: f64, errors: &mut GyroErrors) {
        for f in self.scheduled.iter().filter(|f| f.spec.active_at(t_s)) {
            let triad = match f.spec.device {
                FaultedPart::ImuA => &mut errors.a,
                FaultedPart::ImuB => &mut errors.b,
                _ => continue,
            };
            for i in f.axes() {
                match f.spec.kind {
                    DeviceFaultKind::BiasStep => triad.bias_rad_s[i] += f.params.bias_rad_s,
                    DeviceFaultKind::ScaleStep => triad.error_matrix[(i, i)] += f.params.scale,
                    _ => {}
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::Fault;
    use crate::scenario::ScenarioError;

    fn scenario_with(tables: &str) -> Result<Scenario, ScenarioError> {
        let text = format!("{}\n{tables}", crate::scenario::DEFAULT_SCENARIO_TOML);
        Scenario::from_toml_str(&text, "faults.toml", &[])
    }

    /// The scenario's device faults, in order.
    fn device_faults(s: &Scenario) -> Vec<DeviceFaultSpec> {
        s.faults.iter().filter_map(Fault::device).cloned().collect()
    }

    #[test]
    fn tables_parse_with_defaults_and_named_errors() {
        let s = scenario_with(
            "[[fault]]\ndevice = \"imu_b\"\naxis = \"x\"\nkind = \"bias_step\"\nstart_s = 8\n\
             [[fault]]\ntopic = \"estimate\"\nkind = \"stuck\"\nstart_s = 1\n",
        )
        .unwrap();
        let faults = device_faults(&s);
        assert_eq!(faults.len(), 1, "the topic fault is the runtime's");
        assert_eq!(faults[0].label(), "imu_b x bias_step");
        assert_eq!(faults[0].duration_s, 2.0);
        assert!((faults[0].params().bias_rad_s - deg_h_to_rad_s(200.0)).abs() < 1e-18);
        for (table, needle) in [
            (
                "device = \"encoder_a\"\nkind = \"bias_step\"\nstart_s = 1",
                "not a fault of encoder_a",
            ),
            (
                "device = \"motor_a\"\naxis = \"y\"\nkind = \"stalled\"\nstart_s = 1",
                "no axes",
            ),
            (
                "device = \"imu_a\"\nkind = \"spikes\"\nstart_s = 1\nspike_every = 0",
                "spike_every",
            ),
            ("device = \"imu_a\"\nkind = \"melt\"\nstart_s = 1", "melt"),
            ("device = \"imu_c\"\nkind = \"stuck\"\nstart_s = 1", "imu_c"),
        ] {
            let e = scenario_with(&format!("[[fault]]\n{table}\n")).unwrap_err();
            assert!(e.to_string().contains(needle), "{e}");
            assert!(e.to_string().contains("number 1"), "{e}");
        }
    }

    fn faults(spec: DeviceFaultSpec) -> DeviceFaults {
        let mut s = Scenario::default();
        s.schedule(spec.clone());
        s.validate().unwrap();
        assert_eq!(device_faults(&s), vec![spec]);
        DeviceFaults::from_scenario(&s)
    }

    #[test]
    fn gyro_faults_change_only_their_axis_and_window() {
        let platform = Vec3::new(0.1, 0.2, 0.3);
        let clean = Vec3::new(0.11, -0.21, 0.31);
        let read = |f: &mut DeviceFaults, device: Device, t: f64, value: Vec3| {
            let mut rate = value;
            f.apply_to_gyro(device, t, &platform, &mut rate);
            rate
        };
        let mut spec = DeviceFaultSpec::new(FaultedPart::ImuA, DeviceFaultKind::Stuck, 1.0, 1.0);
        spec.axis = Some(Axis::Y);
        let mut f = faults(spec);
        assert_eq!(read(&mut f, Device::ImuA, 0.999, clean), clean);
        assert_eq!(read(&mut f, Device::ImuB, 1.5, clean), clean);
        let first = read(&mut f, Device::ImuA, 1.0, clean);
        let later = read(&mut f, Device::ImuA, 1.5, clean * 2.0);
        assert_eq!(later, Vec3::new(0.22, -0.21, 0.62), "y held, x and z live");
        assert_eq!(first.y, later.y);
        assert_eq!(
            read(&mut f, Device::ImuA, 2.0, clean),
            clean,
            "over at its end"
        );

        let mut f = faults(DeviceFaultSpec::new(
            FaultedPart::ImuB,
            DeviceFaultKind::Saturated,
            0.0,
            1.0,
        ));
        let range = DEFAULT_GYRO_RANGE_DEG_S * RAD_PER_DEG;
        assert_eq!(
            read(&mut f, Device::ImuB, 0.5, clean),
            Vec3::new(range, -range, range)
        );

        let mut f = faults(DeviceFaultSpec::new(
            FaultedPart::ImuB,
            DeviceFaultKind::ScaleStep,
            0.0,
            1.0,
        ));
        let d = read(&mut f, Device::ImuB, 0.5, clean) - clean;
        assert!((d - platform * 5000e-6).norm() < 1e-15, "{d}");

        let mut spec = DeviceFaultSpec::new(FaultedPart::ImuA, DeviceFaultKind::Spikes, 0.0, 10.0);
        spec.spike_every = Some(10);
        let mut f = faults(spec);
        let spiked = (0..100)
            .filter(|k| read(&mut f, Device::ImuA, *k as f64 * 0.01, clean) != clean)
            .count();
        assert_eq!(spiked, 10);
    }

    #[test]
    fn steps_are_in_the_truth() {
        let mut spec = DeviceFaultSpec::new(FaultedPart::ImuB, DeviceFaultKind::BiasStep, 8.0, 2.0);
        spec.axis = Some(Axis::Z);
        spec.bias_deg_h = Some(-100.0);
        let f = faults(spec);
        let mut errors = GyroErrors::ZERO;
        f.errors_at(7.9, &mut errors);
        assert_eq!(errors, GyroErrors::ZERO);
        f.errors_at(9.0, &mut errors);
        assert_eq!(
            errors.b.bias_rad_s,
            Vec3::new(0.0, 0.0, deg_h_to_rad_s(-100.0))
        );
        assert_eq!(errors.a, GyroErrors::ZERO.a);
    }

    #[test]
    fn encoder_and_motor_faults() {
        let lsb = 1e-4;
        let mut f = faults(DeviceFaultSpec::new(
            FaultedPart::EncoderB,
            DeviceFaultKind::MissedCounts,
            1.0,
            1.0,
        ));
        let mut count = 1000.0;
        f.apply_to_encoder(Device::EncoderB, 1.2, &mut count, lsb);
        assert_eq!(count, 1000.0 - (arcsec_to_rad(3600.0) / lsb).round());
        let mut count = 1000.0;
        f.apply_to_encoder(Device::EncoderA, 1.2, &mut count, lsb);
        assert_eq!(count, 1000.0);

        let f = faults(DeviceFaultSpec::new(
            FaultedPart::MotorA,
            DeviceFaultKind::Sluggish,
            1.0,
            1.0,
        ));
        assert_eq!(f.drive(true, 1.5), Drive::Weak(0.2));
        assert_eq!(f.drive(false, 1.5), Drive::Healthy);
        assert_eq!(f.drive(true, 2.5), Drive::Healthy);
    }
}
