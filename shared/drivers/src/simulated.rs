//! Mixed setups (hardware in the loop): real gyros with simulated encoders, or the reverse.
//! A sensing device the scenario lists in `[hardware] simulated` is a fake device of a
//! known part that the launcher lays in the run folder (`<run>/simulated-devices/{sys,dev}`)
//! before the processes start. The simulator writes that device's readings into it as the
//! kernel would deliver them ([`crate::feed`]), and the acquisition reads it through the same
//! drivers as the real devices ([`crate::scenario::SensingDevices`]), so that one path reads
//! all four and a real device can replace a simulated one by a change of section.
//!
//! What the simulated devices are:
//! - a gyro: an ADIS16477-3 (rate and delta-angle scan elements, the scale the parts table
//!   knows exactly), labelled `simulated-<device>`, its data-ready trigger, its char device
//!   a FIFO;
//! - an encoder: a quadrature counter `simulated-<device>`, 2^20 counts per revolution from
//!   a zero at 2^31 (half its ceiling: either way for hours), read as timestamped capture
//!   events from a FIFO. Stamped by the simulator at each reading's instant, so that the
//!   readings keep their times on a loaded machine and in lockstep.

use std::path::{Path, PathBuf};

use dimu_core::devices::Device;
use dimu_core::devices::config::ImuOutput;
use dimu_core::devices::hardware::{
    CounterEncoderConfig, CounterEventKind, CounterRead, IioChannels, IioImuConfig,
};
use dimu_core::scenario::Scenario;

use crate::error::Result;
use crate::fake::{CharDevKind, FakeIioSpec, FakeTree};
use crate::scenario::Roots;

/// The run folder's subfolder that holds the simulated devices.
pub const FOLDER: &str = "simulated-devices";

/// The part a simulated gyro is (its driver's `name`).
pub const GYRO_PART: &str = "adis16477-3";

/// Counts per revolution of a simulated encoder.
pub const ENCODER_COUNTS_PER_REVOLUTION: u64 = 1 << 20;

/// The count of a simulated encoder at zero platform angle.
pub const ENCODER_ZERO_COUNT: i64 = 1 << 31;

/// The roots of the simulated devices of the run in `run_dir`.
pub fn roots(run_dir: &Path) -> Roots {
    let tree = tree_root(run_dir);
    Roots {
        sys: tree.join("sys"),
        dev: tree.join("dev"),
        config: tree.join("config"),
    }
}

fn tree_root(run_dir: &Path) -> PathBuf {
    run_dir.join(FOLDER)
}

/// The label of `device`'s simulated gyro or the name of its simulated counter.
pub fn device_name(device: Device) -> String {
    format!("simulated-{}", device.name())
}

/// The section of `device`'s simulated gyro: the channels the simulator's device delivers
/// (`[devices.<device>] output`), its own trigger, the run's rate for it.
pub fn imu_config(scenario: &Scenario, device: Device) -> IioImuConfig {
    IioImuConfig {
        label: Some(device_name(device)),
        channels: match scenario.devices.of(device).output {
            ImuOutput::Rate => IioChannels::Anglvel,
            ImuOutput::DeltaAngle => IioChannels::Deltaangl,
        },
        ..IioImuConfig::named(GYRO_PART)
    }
}

/// The section of `device`'s simulated counter.
pub fn encoder_config(device: Device) -> CounterEncoderConfig {
    CounterEncoderConfig {
        name: device_name(device),
        counts_per_revolution: ENCODER_COUNTS_PER_REVOLUTION,
        zero_count: ENCODER_ZERO_COUNT,
        preset_zero_at_start: true,
        read: CounterRead::Events,
        event: CounterEventKind::Capture,
        event_channel: 0,
    }
}

/// Lays the fake devices of `scenario`'s simulated sensing devices in `run_dir`; returns
/// their roots, or `None` when the scenario has none.
pub fn lay(scenario: &Scenario, run_dir: &Path) -> Result<Option<Roots>> {
    let hw = &scenario.hardware;
    if hw.simulated.is_empty() {
        return Ok(None);
    }
    let tree = FakeTree::new(&tree_root(run_dir))?;
    for device in Device::ALL.into_iter().filter(|&d| hw.is_simulated(d)) {
        if device.is_encoder() {
            let zero = ENCODER_ZERO_COUNT as u64;
            tree.add_counter_with(&device_name(device), zero, CharDevKind::Fifo)?;
        } else {
            tree.add_iio(
                &FakeIioSpec::adis16477(GYRO_PART)
                    .label(&device_name(device))
                    .char_dev(CharDevKind::Fifo),
            )?;
        }
    }
    Ok(Some(roots(run_dir)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{SensingDevices, find_gyro, open_encoder};

    fn mixed(simulated: &[Device]) -> Scenario {
        let mut s = Scenario::default();
        s.hardware.imu_a = Some(IioImuConfig::named("adis16470"));
        s.hardware.imu_b = Some(IioImuConfig::named("bmi088_gyro"));
        s.hardware.simulated = simulated.to_vec();
        s
    }

    /// The simulated devices are laid where the run's sections say, each found by the
    /// drivers as a real one would be; the real ones stay under `[hardware]`'s roots.
    #[test]
    fn simulated_encoders_are_laid_in_the_run_folder_and_found_there() {
        let run = tempfile::tempdir().unwrap();
        let s = mixed(&[Device::EncoderA, Device::EncoderB]);
        s.hardware.validate().expect("a mixed setup");
        let laid = lay(&s, run.path()).unwrap().expect("simulated devices");
        let devices = SensingDevices::of(&s, run.path()).unwrap().unwrap();
        assert!(devices.imus.iter().all(|g| !g.simulated));
        assert_eq!(devices.imus[0].roots, Roots::of(&s.hardware));
        for (i, e) in devices.encoders.iter().enumerate() {
            assert!(e.simulated);
            assert_eq!(e.roots, laid);
            let input = open_encoder(&e.roots, &e.config).expect("the simulated counter");
            assert_eq!(input.counter.index(), i as u32);
            assert!(input.stream.is_some(), "read as events");
        }
    }

    #[test]
    fn a_simulated_gyro_delivers_what_its_device_is_set_to() {
        let run = tempfile::tempdir().unwrap();
        let mut s = Scenario::default();
        s.hardware.encoder_a = Some(encoder_config(Device::EncoderA));
        s.hardware.encoder_b = Some(encoder_config(Device::EncoderB));
        s.hardware.simulated = vec![Device::ImuA, Device::ImuB];
        s.devices.imu_a.output = ImuOutput::DeltaAngle;
        lay(&s, run.path()).unwrap();
        let devices = SensingDevices::of(&s, run.path()).unwrap().unwrap();
        let [a, b] = &devices.imus;
        assert_eq!(a.config.channels, IioChannels::Deltaangl);
        assert_eq!(b.config.channels, IioChannels::Anglvel);
        for g in [a, b] {
            let found = find_gyro(&g.roots, &g.config).expect("the simulated gyro");
            assert_eq!(found.label(), g.config.label.as_deref());
        }
        assert!(devices.encoders.iter().all(|e| !e.simulated));
    }

    #[test]
    fn without_simulated_devices_nothing_is_laid() {
        let run = tempfile::tempdir().unwrap();
        assert_eq!(lay(&Scenario::default(), run.path()).unwrap(), None);
        assert!(!run.path().join(FOLDER).exists());
        assert!(
            SensingDevices::of(&Scenario::default(), run.path())
                .unwrap()
                .is_none()
        );
    }
}
