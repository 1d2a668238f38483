//! The acquisition on real Linux devices (`[hardware]`): paced by IMU B's scans instead of
//! the simulator's frames (a [`DevicePacedSource`]). Every device's char device is read
//! without blocking; the runner waits on IMU B's with a timeout, so that heartbeats go on
//! and a device that stops delivering is reported as a silent input. Timestamps are on the machine's monotonic
//! clock; the alignment works in sample time, `(t - start) * time_scale` from the run's
//! START (1:1 on a real-time run). Encoders are read as their `count0/count` when IMU B's
//! scan arrives (every counter driver has it), or as timestamped count events.

use crate::findings_of;
use dimu_core::devices::align::Aligner;
use dimu_core::devices::hardware::{CounterEncoderConfig, CounterRead};
use dimu_core::devices::{Device, DeviceReading};
use dimu_core::scenario::Scenario;
use dimu_drivers::counter::{CounterEvent, is_reading_of};
use dimu_drivers::record_stream::Readiness;
use dimu_drivers::scenario::{
    EncoderInput, GyroInput, Placed, SensingDevices, open_encoder, open_gyros,
};
use dimu_runtime::faults::Findings;
use dimu_runtime::graph::{self, ProcessId};
use dimu_runtime::ipc::BoxError;
use dimu_runtime::messages::{SensorSampleMsg, flags};
use dimu_runtime::pipeline::convert::aligned_to_message;
use dimu_runtime::pipeline::device_source::{CompletedSample, DevicePacedSource};
use std::time::Duration;

/// The run's sample clock on the machine's monotonic clock.
#[derive(Debug, Clone, Copy)]
struct SampleClock {
    start_ns: i64,
    time_scale: f64,
}

impl SampleClock {
    fn sample_ns(&self, machine_ns: i64) -> i64 {
        ((machine_ns - self.start_ns) as f64 * self.time_scale).round() as i64
    }
}

/// A device's sample number from its timestamps: one more per nominal period elapsed, so
/// that a scan the kernel dropped leaves a gap rather than shifting every later one.
#[derive(Debug, Clone, Copy)]
struct Counter {
    period_ns: f64,
    last: Option<(u64, i64)>,
}

impl Counter {
    fn new(rate_hz: f64) -> Counter {
        Counter {
            period_ns: 1e9 / rate_hz,
            last: None,
        }
    }

    fn seq(&mut self, sample_ns: i64) -> u64 {
        let seq = match self.last {
            None => (sample_ns as f64 / self.period_ns).round().max(0.0) as u64,
            Some((seq, t)) => {
                seq + ((sample_ns - t) as f64 / self.period_ns).round().max(1.0) as u64
            }
        };
        self.last = Some((seq, sample_ns));
        seq
    }
}

struct Inputs {
    gyros: [GyroInput; 2],
    encoders: [EncoderInput; 2],
    read: [CounterRead; 2],
    counters: [Counter; 4],
    /// Per encoder, events that were not readings of its watch.
    unwatched_events: [u64; 2],
}

impl Inputs {
    fn open(s: &Scenario, run_dir: &std::path::Path) -> Result<Inputs, BoxError> {
        let rate = |d: Device| s.devices.of(d).rate_hz(s.run.sample_rate_hz);
        let sensing = SensingDevices::of(s, run_dir)?
            .ok_or("no sensing device in [hardware]: the simulator's frames are read instead")?;
        let [imu_a, imu_b] = &sensing.imus;
        let gyros = open_gyros([imu_a, imu_b], [rate(Device::ImuA), rate(Device::ImuB)])?;
        let [enc_a, enc_b] = &sensing.encoders;
        let encoders = [
            open_encoder(&enc_a.roots, &enc_a.config)?,
            open_encoder(&enc_b.roots, &enc_b.config)?,
        ];
        let line = |device: Device, simulated: bool, setup: String| {
            let simulated = if simulated { " (simulated)" } else { "" };
            format!("{}{simulated}: {setup}", device.name())
        };
        let counter = |input: &EncoderInput, placed: &Placed<CounterEncoderConfig>| {
            let read = match placed.config.read {
                CounterRead::Count => "count",
                CounterRead::Events => "events",
            };
            format!("{}, read {read}", input.describe(&placed.config))
        };
        let lines = [
            line(Device::ImuA, imu_a.simulated, gyros[0].setup.clone()),
            line(Device::ImuB, imu_b.simulated, gyros[1].setup.clone()),
            line(
                Device::EncoderA,
                enc_a.simulated,
                counter(&encoders[0], enc_a),
            ),
            line(
                Device::EncoderB,
                enc_b.simulated,
                counter(&encoders[1], enc_b),
            ),
        ];
        for line in &lines {
            dimu_runtime::log_line!("acquisition: {line}");
        }
        if let Err(e) = dimu_runtime::pipeline::setup::append_device_lines(run_dir, &lines) {
            dimu_runtime::log_line!("acquisition: warning: device setup not written: {e}");
        }
        Ok(Inputs {
            gyros,
            encoders,
            read: [enc_a.config.read, enc_b.config.read],
            counters: Device::ALL.map(|d| Counter::new(rate(d))),
            unwatched_events: [0; 2],
        })
    }

    /// Everything the devices delivered: IMU B's readings into `masters`, the others'
    /// into `others`, timestamps in sample time.
    fn drain(
        &mut self,
        clock: SampleClock,
        now: i64,
        masters: &mut Vec<DeviceReading>,
        others: &mut Vec<DeviceReading>,
    ) -> Result<(), BoxError> {
        // IMU B first: whether its scans came decides whether the counts are read.
        for (i, device) in [(1, Device::ImuB), (0, Device::ImuA)] {
            let input = &mut self.gyros[i];
            let counter = &mut self.counters[device as usize];
            let out = if device == Device::ImuB {
                &mut *masters
            } else {
                &mut *others
            };
            let channels = &input.channels;
            input.stream.drain(|bytes| {
                if let Some(scan) = channels.layout().decode(bytes) {
                    let mut r = channels.to_reading(&scan, device, 0, now);
                    r.timestamp_ns = clock.sample_ns(r.timestamp_ns);
                    r.seq = counter.seq(r.timestamp_ns);
                    out.push(r);
                }
            })?;
        }
        masters.sort_by_key(|r| r.seq);
        for (i, device) in [Device::EncoderA, Device::EncoderB].into_iter().enumerate() {
            let input = &mut self.encoders[i];
            let counter = &mut self.counters[device as usize];
            let scale = input.scale;
            if self.read[i] == CounterRead::Count {
                // Read with IMU B's scans only, so that the readings keep a period.
                // A read that fails is a missing reading, which the alignment flags.
                if !masters.is_empty()
                    && let Ok(count) = input.counter.count(0).and_then(|c| c.read())
                {
                    // Read when asked, not clocked: numbered in order, placed by its stamp.
                    let t = clock.sample_ns(dimu_drivers::clock::monotonic_now_ns()?);
                    let seq = counter.last.map_or(0, |(seq, _)| seq + 1);
                    counter.last = Some((seq, t));
                    others.push(scale.reading(device, seq, count, t));
                }
                continue;
            }
            let Some(stream) = &mut input.stream else {
                continue;
            };
            let watch = input.watch;
            let unwatched = &mut self.unwatched_events[i];
            stream.drain(|bytes| {
                if let Ok(record) = <&[u8; CounterEvent::SIZE]>::try_from(bytes) {
                    let event = CounterEvent::from_bytes(record);
                    // Another watch's event, or a failed read of the count: no reading
                    // (the alignment flags it missing).
                    if !is_reading_of(&event, &watch) {
                        *unwatched += 1;
                        return;
                    }
                    let t = clock.sample_ns(event.timestamp_ns as i64);
                    let seq = counter.seq(t);
                    others.push(scale.reading(device, seq, event.value, t));
                }
            })?;
        }
        Ok(())
    }
}

impl Drop for Inputs {
    /// Says, once the run is over, what the encoders pushed that was not a reading.
    fn drop(&mut self) {
        for (device, n) in [Device::EncoderA, Device::EncoderB]
            .into_iter()
            .zip(self.unwatched_events)
        {
            if n > 0 {
                dimu_runtime::log_line!(
                    "acquisition: {}: {n} counter events were not readings of its watch \
                     (another event or channel, or a failed read of the count): ignored",
                    device.name()
                );
            }
        }
    }
}

/// The acquisition on the devices: IMU B's scans pace it; every sample up to the one the
/// latest scan closes (less the alignment delay) goes out, one the devices missed flagged.
pub struct DeviceAcquisition {
    inputs: Inputs,
    aligner: Aligner,
    /// Alignment delay, samples.
    delay: u64,
    last_sample: u64,
    wall_period_ns: u64,
    time_scale: f64,
    /// Set by START.
    clock: SampleClock,
    start_ns: u64,
    /// IMU B's readings of the last read, taken one by one as samples go out.
    masters: Vec<DeviceReading>,
    next_master: usize,
    /// The sequence number of the last master reading taken.
    master_seq: Option<u64>,
    others: Vec<DeviceReading>,
    /// Sample time of the last read, ns.
    sample_now: i64,
    next_sample: u64,
}

impl DeviceAcquisition {
    /// Opens the devices `scenario.hardware` names.
    /// Says in `run_dir/setup/devices.txt` how each gyro was set up.
    pub fn open(
        scenario: &Scenario,
        wall_period_ns: u64,
        run_dir: &std::path::Path,
    ) -> Result<DeviceAcquisition, BoxError> {
        let inputs = Inputs::open(scenario, run_dir)?;
        let mut aligner = Aligner::new(scenario);
        for (device, read) in [Device::EncoderA, Device::EncoderB]
            .into_iter()
            .zip(inputs.read)
        {
            if read == CounterRead::Count {
                aligner.set_stamped(device);
            }
        }
        Ok(DeviceAcquisition {
            inputs,
            delay: aligner.delay_samples(),
            aligner,
            last_sample: scenario.sample_count() as u64,
            wall_period_ns,
            time_scale: scenario.pipeline.time_scale,
            clock: SampleClock {
                start_ns: 0,
                time_scale: scenario.pipeline.time_scale,
            },
            start_ns: 0,
            masters: Vec::with_capacity(64),
            next_master: 0,
            master_seq: None,
            others: Vec::with_capacity(256),
            sample_now: 0,
            next_sample: 0,
        })
    }
}

impl DevicePacedSource for DeviceAcquisition {
    type Output = SensorSampleMsg;
    const PROCESS: ProcessId = ProcessId::Acquisition;
    const OUTPUT: graph::Topic<SensorSampleMsg> = graph::SENSOR_SAMPLE;

    fn start(&mut self, start_ns: u64) {
        self.start_ns = start_ns;
        self.clock = SampleClock {
            start_ns: start_ns as i64,
            time_scale: self.time_scale,
        };
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), BoxError> {
        if self.inputs.gyros[1].stream.wait(timeout)? == Readiness::Hangup {
            // A FIFO with no writer is always readable: do not spin on it.
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    fn read(&mut self, now_ns: u64) -> Result<(bool, Findings), BoxError> {
        self.masters.clear();
        self.others.clear();
        self.next_master = 0;
        let now_ns = now_ns as i64;
        self.inputs
            .drain(self.clock, now_ns, &mut self.masters, &mut self.others)?;
        self.sample_now = self.clock.sample_ns(now_ns);
        let refused = self.aligner.take(self.sample_now, &self.others);
        Ok((!self.masters.is_empty(), findings_of(refused, None)))
    }

    fn next_sample(&mut self, output: &mut SensorSampleMsg) -> Option<CompletedSample> {
        loop {
            // Every sample up to the latest master's goes out: one the devices missed, flagged.
            if let Some(seq) = self.master_seq
                && self.next_sample + self.delay <= seq
                && self.next_sample <= self.last_sample
            {
                let k = self.next_sample;
                self.next_sample += 1;
                let aligned = self.aligner.sample(k, self.sample_now);
                let end = if k == self.last_sample {
                    flags::END_OF_RUN
                } else {
                    0
                };
                let suspect = if aligned.usable() { 0 } else { flags::SUSPECT };
                let deadline_ns = self.start_ns + (k + self.delay) * self.wall_period_ns;
                *output = aligned_to_message(&aligned, deadline_ns, end | suspect);
                return Some(CompletedSample {
                    index: k,
                    deadline_ns,
                    // The master reading this sample waited for has been taken.
                    credit_index: k + self.delay,
                    findings: findings_of(Default::default(), Some(&aligned)),
                });
            }
            let master = *self.masters.get(self.next_master)?;
            self.next_master += 1;
            self.aligner
                .take(self.sample_now, std::slice::from_ref(&master));
            self.master_seq = Some(master.seq);
        }
    }

    fn pacing_device(&self) -> String {
        self.inputs.gyros[1].stream.path().display().to_string()
    }
}
