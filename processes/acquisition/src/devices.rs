//! The acquisition on real Linux devices (`[hardware]`): paced by IMU B's scans instead of
//! the simulator's frames. Every device's char device is read without blocking; the loop
//! waits on IMU B's with a timeout, so that heartbeats go on and a device that stops
//! delivering is reported as a silent input. Timestamps are on the machine's monotonic
//! clock; the alignment works in sample time, `(t - start) * time_scale` from the run's
//! START (1:1 on a real-time run). Encoders are read as their `count0/count` when IMU B's
//! scan arrives (every counter driver has it), or as timestamped count events.

use crate::findings_of;
use dimu_core::devices::align::Aligner;
use dimu_core::devices::hardware::CounterRead;
use dimu_core::devices::{Device, DeviceReading};
use dimu_core::scenario::Scenario;
use dimu_drivers::clock::monotonic_now_ns;
use dimu_drivers::counter::CounterEvent;
use dimu_drivers::record_stream::Readiness;
use dimu_drivers::scenario::{EncoderInput, GyroInput, open_encoder, open_gyro};
use dimu_runtime::faults::{Detection, Findings};
use dimu_runtime::graph;
use dimu_runtime::ipc::BoxError;
use dimu_runtime::latency::StageTimes;
use dimu_runtime::messages::flags;
use dimu_runtime::pipeline::context::{ProcessContext, Progress};
use dimu_runtime::pipeline::convert::aligned_to_message;
use std::time::Duration;

/// How long one wait on IMU B lasts before the loop looks after its heartbeat.
const WAIT: Duration = Duration::from_millis(10);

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
}

impl Inputs {
    fn open(s: &Scenario) -> Result<Inputs, BoxError> {
        let hw = &s.hardware;
        let rate = |d: Device| s.devices.of(d).rate_hz(s.run.sample_rate_hz);
        let need = |what: &str| format!("[hardware.{what}] is missing");
        let imu_a = hw.imu_a.as_ref().ok_or_else(|| need("imu_a"))?;
        let imu_b = hw.imu_b.as_ref().ok_or_else(|| need("imu_b"))?;
        let enc_a = hw.encoder_a.as_ref().ok_or_else(|| need("encoder_a"))?;
        let enc_b = hw.encoder_b.as_ref().ok_or_else(|| need("encoder_b"))?;
        Ok(Inputs {
            gyros: [
                open_gyro(hw, imu_a, rate(Device::ImuA))?,
                open_gyro(hw, imu_b, rate(Device::ImuB))?,
            ],
            encoders: [open_encoder(hw, enc_a)?, open_encoder(hw, enc_b)?],
            read: [enc_a.read, enc_b.read],
            counters: Device::ALL.map(|d| Counter::new(rate(d))),
        })
    }

    /// Everything the devices delivered: IMU B's readings into `masters`, the others'
    /// into `others`, timestamps in sample time.
    fn drain(
        &mut self,
        clock: SampleClock,
        masters: &mut Vec<DeviceReading>,
        others: &mut Vec<DeviceReading>,
    ) -> Result<(), BoxError> {
        let now = monotonic_now_ns()?;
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
                    let t = clock.sample_ns(monotonic_now_ns()?);
                    let seq = counter.last.map_or(0, |(seq, _)| seq + 1);
                    counter.last = Some((seq, t));
                    others.push(scale.reading(device, seq, count, t));
                }
                continue;
            }
            input.stream.drain(|bytes| {
                if let Ok(record) = <&[u8; CounterEvent::SIZE]>::try_from(bytes) {
                    let event = CounterEvent::from_bytes(record);
                    let t = clock.sample_ns(event.timestamp_ns as i64);
                    let seq = counter.seq(t);
                    others.push(scale.reading(device, seq, event.value, t));
                }
            })?;
        }
        Ok(())
    }
}

/// The acquisition's loop on the devices.
pub fn serve_devices(ctx: &mut ProcessContext) -> Result<(), BoxError> {
    let scenario = ctx.scenario.clone();
    let mut inputs = Inputs::open(&scenario)?;
    let mut outputs = ctx.fault_publisher(graph::SENSOR_SAMPLE)?;
    let mut latency = ctx.stage_latency();
    let mut aligner = Aligner::new(&scenario);
    for (device, read) in [Device::EncoderA, Device::EncoderB]
        .into_iter()
        .zip(inputs.read)
    {
        if read == CounterRead::Count {
            aligner.set_stamped(device);
        }
    }
    let delay = aligner.delay_samples();
    let last_sample = scenario.sample_count() as u64;
    let wall_period_ns = ctx.timing.wall_period_ns;
    let silence_after_ns = (20 * wall_period_ns).max(20_000_000) as i64;
    ctx.ready();
    let Some(start_ns) = ctx.wait_for_start() else {
        return Ok(());
    };
    let clock = SampleClock {
        start_ns: start_ns as i64,
        time_scale: scenario.pipeline.time_scale,
    };
    let (mut masters, mut others) = (Vec::with_capacity(64), Vec::with_capacity(256));
    let mut next_sample = 0u64;
    let mut progress = Progress::default();
    // Silence is counted from the run's start (which START may set a little ahead).
    let mut last_master_ns = monotonic_now_ns()?.max(start_ns as i64);
    let mut silent = false;
    'run: loop {
        let readiness = inputs.gyros[1].stream.wait(WAIT)?;
        masters.clear();
        others.clear();
        inputs.drain(clock, &mut masters, &mut others)?;
        let now_ns = monotonic_now_ns()?;
        if masters.is_empty() {
            if !silent && now_ns - last_master_ns > silence_after_ns {
                silent = true;
                let mut found = Findings::default();
                found.insert(Detection::Silence);
                ctx.report(None, found, next_sample);
                dimu_runtime::log_line!(
                    "acquisition: {} delivered nothing for {} ms",
                    inputs.gyros[1].stream.path().display(),
                    (now_ns - last_master_ns) / 1_000_000
                );
            }
            ctx.note_progress(progress);
            if ctx.shutdown_requested() {
                break;
            }
            if readiness == Readiness::Hangup {
                std::thread::sleep(Duration::from_millis(1));
            }
            let refused = aligner.take(clock.sample_ns(now_ns), &others);
            ctx.report(None, findings_of(refused, None), next_sample);
            continue;
        }
        silent = false;
        last_master_ns = now_ns;
        let receive_ns = now_ns as u64;
        let sample_now = clock.sample_ns(now_ns);
        let refused = aligner.take(sample_now, &others);
        ctx.report(None, findings_of(refused, None), next_sample);
        for master in &masters {
            aligner.take(sample_now, std::slice::from_ref(master));
            // Every sample up to this period's goes out: one the devices missed, flagged.
            while next_sample + delay <= master.seq && next_sample <= last_sample {
                let k = next_sample;
                next_sample += 1;
                let aligned = aligner.sample(k, sample_now);
                let own = findings_of(Default::default(), Some(&aligned));
                ctx.report(None, own, k);
                let end = if k == last_sample {
                    flags::END_OF_RUN
                } else {
                    0
                };
                let suspect = if aligned.usable() { 0 } else { flags::SUSPECT };
                let deadline_ns = start_ns + (k + delay) * wall_period_ns;
                let mut message = outputs.loan()?;
                *message = aligned_to_message(&aligned, deadline_ns, end | suspect);
                let work_done_ns = monotonic_now_ns()? as u64;
                let published_ns = outputs.send(message)?;
                let times = StageTimes {
                    input_publish_ns: None,
                    receive_ns,
                    work_done_ns,
                    sample_time_ns: deadline_ns,
                    output_publish_ns: published_ns,
                };
                progress = ctx.end_sample(&mut latency, times, progress.next(k, 0));
                // The master reading this sample waited for has been taken.
                ctx.grant_credit(k + delay);
                if end != 0 {
                    break 'run;
                }
            }
        }
    }
    ctx.write_latency(&latency);
    ctx.write_forensics();
    ctx.finish(progress);
    Ok(())
}
