//! `sim`: the hardware stand-in. Paced by absolute deadlines, once per period of IMU B (the
//! master) it hands over the device frame (what each device delivered by then, on its own
//! clock, with its error models) and the truth, and drives both platforms with the motor's
//! commands (each acts one period after the acquisition made the sample it answers).
//! With devices, it writes each reading of a device it stands in for into that device
//! instead, as the kernel would deliver it (the simulated devices of a mixed setup, or
//! every device of a fake tree with `[hardware] simulator_feeds_devices`), and the frame
//! goes out empty.

use dimu_core::devices::Device;
use dimu_core::devices::DeviceReading;
use dimu_core::devices::hardware::{CounterEncoderConfig, IioImuConfig};
use dimu_core::motor::MotorCommand;
use dimu_core::scenario::Scenario;
use dimu_core::simulator::{MAX_READINGS_PER_TICK, Simulator, TruthSample};
use dimu_drivers::feed::{EncoderFeed, GyroFeed};
use dimu_drivers::scenario::{Placed, SensingDevices};
use dimu_recording::mcap::RecordedInput;
use dimu_runtime::faults::Findings;
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::ipc::BoxError;
use dimu_runtime::messages::{DeviceFrame, MotorCommandMsg, TruthMsg, flags};
use dimu_runtime::pipeline::convert::{fill_frame, truth_to_message};
use dimu_runtime::pipeline::credits::LOCKSTEP_PATIENCE;
use dimu_runtime::pipeline::run_paced_source;
use dimu_runtime::pipeline::stage::PacedSource;
use std::path::Path;
use std::process::ExitCode;

/// The process body; `main` of the `dimu-sim` binary and of `dimu process sim`.
pub fn run() -> ExitCode {
    run_paced_source(|setup| {
        let sim = Simulator::new(setup.scenario);
        let recorded = match &setup.scenario.pipeline.replay_from {
            Some(path) => Some(load_recorded(Path::new(path), sim.tick_count())?),
            None => None,
        };
        Ok(Sim {
            last_index: sim.tick_count() - 1,
            recorded,
            next_recorded: 0,
            recorded_truth: None,
            sim,
            readings: Vec::with_capacity(MAX_READINGS_PER_TICK),
            feeds: None,
            devices: FedDevices::of(setup.scenario, &setup.args.run_dir)?,
            wall_period_ns: setup.timing.wall_period_ns,
            time_scale: setup.timing.time_scale,
            lockstep: setup.scenario.pipeline.lockstep,
            last_was_late: false,
            truth: None,
        })
    })
}

/// A recording's frames for a run of `ticks` samples; an error that names the mismatch.
fn load_recorded(path: &Path, ticks: u64) -> Result<RecordedInput, BoxError> {
    let input = RecordedInput::load(path)?;
    if input.len() as u64 != ticks {
        return Err(format!(
            "{} holds {} samples, the scenario {ticks} (replay a recording with its own scenario: `dimu replay RECORDING --pipeline`)",
            path.display(),
            input.len()
        )
        .into());
    }
    dimu_runtime::log_line!(
        "sim: handing over the {} frames recorded in {}",
        input.len(),
        path.display()
    );
    Ok(input)
}

pub struct Sim {
    sim: Simulator,
    /// With `pipeline.replay_from`: the recorded frames handed over instead of simulated
    /// ones (the platforms' motion is the recording's: commands change nothing).
    recorded: Option<RecordedInput>,
    next_recorded: usize,
    /// The recorded truth of the frame last handed over.
    recorded_truth: Option<TruthMsg>,
    /// The readings of the tick under way (preallocated).
    readings: Vec<DeviceReading>,
    /// The devices fed instead of the frame, opened at the first tick (once the
    /// acquisition has set them up).
    feeds: Option<Feeds>,
    /// With devices: which of them the simulator feeds.
    devices: Option<FedDevices>,
    wall_period_ns: u64,
    time_scale: f64,
    last_index: u64,
    lockstep: bool,
    last_was_late: bool,
    /// The truth of the sample last produced (with its flags and deadline), made into its
    /// message only after the frame went out.
    truth: Option<(TruthSample, u32, u64)>,
}

/// The sensing devices of a run with devices, and which of them the simulator feeds: the
/// simulated ones of a mixed setup, and every one of a fake tree (`simulator_feeds_devices`).
/// A real device it does not feed delivers its own readings; the simulator's are dropped.
struct FedDevices {
    sensing: SensingDevices,
    fed: [bool; 4],
}

impl FedDevices {
    fn of(scenario: &Scenario, run_dir: &Path) -> Result<Option<FedDevices>, BoxError> {
        let hw = &scenario.hardware;
        Ok(
            SensingDevices::of(scenario, run_dir)?.map(|sensing| FedDevices {
                sensing,
                fed: Device::ALL.map(|d| hw.is_simulated(d) || hw.simulator_feeds_devices),
            }),
        )
    }
}

/// The devices the simulator writes its readings into, by [`Device`] index.
struct Feeds {
    gyros: [Option<GyroFeed>; 2],
    encoders: [Option<EncoderFeed>; 2],
    failed: bool,
}

impl Feeds {
    fn open(devices: &FedDevices) -> Result<Feeds, dimu_drivers::DriverError> {
        let [imu_a, imu_b] = &devices.sensing.imus;
        let [enc_a, enc_b] = &devices.sensing.encoders;
        let fed = |d: Device| devices.fed[d as usize];
        let gyro = |d: Device, g: &Placed<IioImuConfig>| {
            fed(d)
                .then(|| GyroFeed::open(&g.roots, &g.config))
                .transpose()
        };
        let encoder = |d: Device, e: &Placed<CounterEncoderConfig>| {
            fed(d)
                .then(|| EncoderFeed::open(&e.roots, &e.config))
                .transpose()
        };
        Ok(Feeds {
            gyros: [gyro(Device::ImuA, imu_a)?, gyro(Device::ImuB, imu_b)?],
            encoders: [
                encoder(Device::EncoderA, enc_a)?,
                encoder(Device::EncoderB, enc_b)?,
            ],
            failed: false,
        })
    }

    /// Writes every reading of a fed device into it, stamped on the machine's clock by
    /// `machine_ns` (from its sample-time stamp). IMU B's scans go last: they wake the
    /// acquisition, which then reads the counts (`read = "count"`). A real counter counts
    /// all the time; a fake one only when written, so its count must be the tick's by then,
    /// not the last tick's.
    fn feed(&mut self, readings: &[DeviceReading], machine_ns: impl Fn(i64) -> i64) {
        let others = readings.iter().filter(|r| r.device != Device::ImuB);
        let masters = readings.iter().filter(|r| r.device == Device::ImuB);
        for r in others.chain(masters) {
            let t = machine_ns(r.timestamp_ns);
            let result = match r.device {
                Device::ImuA => self.gyros[0].as_mut().map(|f| f.feed(r, t)),
                Device::ImuB => self.gyros[1].as_mut().map(|f| f.feed(r, t)),
                Device::EncoderA => self.encoders[0].as_mut().map(|f| f.feed(r, t)),
                Device::EncoderB => self.encoders[1].as_mut().map(|f| f.feed(r, t)),
            };
            if let Some(Err(e)) = result
                && !self.failed
            {
                self.failed = true;
                dimu_runtime::log_line!("sim: a device could not be fed: {e}");
            }
        }
    }
}

impl PacedSource for Sim {
    type Command = MotorCommandMsg;
    type Output = DeviceFrame;
    type Reference = TruthMsg;
    const PROCESS: ProcessId = ProcessId::Sim;
    const COMMANDS: graph::Topic<MotorCommandMsg> = graph::MOTOR_COMMAND;
    const OUTPUT: graph::Topic<DeviceFrame> = graph::DEVICE_FRAME;
    const REFERENCE: graph::Topic<TruthMsg> = graph::TRUTH;

    fn last_index(&self) -> u64 {
        self.last_index
    }

    /// Commands are kept by the sample they answer: their order does not matter.
    /// Implausible commands are never applied.
    fn take_command(&mut self, c: &MotorCommandMsg, checks: Findings) {
        if checks.values_usable() && self.recorded.is_none() {
            self.sim.submit_command(MotorCommand {
                from_sample: c.from_sample,
                accel_a_rad_s2: c.accel_a_rad_s2,
                accel_b_rad_s2: c.accel_b_rad_s2,
            });
        }
    }

    fn has_due_command(&self) -> bool {
        self.recorded.is_some() || self.sim.has_due_command()
    }

    /// The actuator takes the command at the start of the interval; a late command is
    /// waited for up to one period (it shows in this stage's latency), then the last one is
    /// held and counted late. After a late one it is not waited for: a silent motor must not
    /// slow the hardware down (a sim that falls behind catches up in a burst that starves
    /// its core). In lockstep it is waited for up to `LOCKSTEP_PATIENCE` (the runner beats
    /// meanwhile).
    fn command_patience_ns(&self, period_ns: u64) -> u64 {
        if self.lockstep {
            LOCKSTEP_PATIENCE.as_nanos() as u64
        } else if self.last_was_late {
            0
        } else {
            period_ns
        }
    }

    fn command_wait_over(&mut self, command_in: bool) {
        self.last_was_late = !command_in;
    }

    fn produce(&mut self, deadline_ns: u64, last: bool, frame: &mut DeviceFrame) -> bool {
        if let Some(recorded) = &self.recorded {
            if !recorded.fill_frame(self.next_recorded, frame) {
                return false;
            }
            let end = if last { flags::END_OF_RUN } else { 0 };
            let mut truth = recorded.truth(self.next_recorded);
            truth.header.sample_time_ns = deadline_ns;
            truth.flags = end;
            self.recorded_truth = Some(truth);
            self.next_recorded += 1;
            frame.flags = end;
            frame.header.sample_time_ns = deadline_ns;
            return true;
        }
        let Some(truth) = self.sim.next_tick(&mut self.readings) else {
            return false;
        };
        let end = if last { flags::END_OF_RUN } else { 0 };
        frame.sample_index = truth.index;
        frame.time_s = truth.time_s;
        frame.flags = end;
        if let Some(devices) = &self.devices {
            let start_ns = deadline_ns.saturating_sub(truth.index * self.wall_period_ns);
            if self.feeds.is_none() {
                match Feeds::open(devices) {
                    Ok(feeds) => self.feeds = Some(feeds),
                    Err(e) => dimu_runtime::log_line!("sim: cannot feed the devices: {e}"),
                }
            }
            if let Some(feeds) = &mut self.feeds {
                let scale = self.time_scale;
                feeds.feed(&self.readings, |t| {
                    start_ns as i64 + (t as f64 / scale).round() as i64
                });
            }
        } else {
            fill_frame(frame, &self.readings);
        }
        frame.header.sample_time_ns = deadline_ns;
        self.truth = Some((truth, end, deadline_ns));
        true
    }

    fn reference(&mut self, reference: &mut TruthMsg) {
        if let Some(truth) = self.recorded_truth.take() {
            *reference = truth;
            return;
        }
        let Some((truth, end, deadline_ns)) = self.truth.take() else {
            return;
        };
        *reference = truth_to_message(&truth, self.sim.late_commands(), end);
        reference.header.sample_time_ns = deadline_ns;
    }

    fn late_commands(&self) -> u64 {
        self.sim.late_commands()
    }
}
