//! The kernel's own tools as the judge (issue 25): libiio (Debian's `libiio-utils`) reads
//! the fake tree where it reads a board's, bound over `/sys` and `/dev` in a private mount
//! namespace (`unshare -m`), and must list the devices and channels the drivers see and
//! read back the scans the feed wrote.

use std::process::Command;

use dimu_core::devices::Device;
use dimu_core::devices::hardware::{HardwareConfig, IioImuConfig};
use dimu_core::scenario::Scenario;
use dimu_core::simulator::Simulator;
use dimu_drivers::fake::{FakeIioSpec, FakeTree};
use dimu_drivers::feed::GyroFeed;
use dimu_drivers::scenario::{Placed, Roots, find_gyro, open_gyros};

/// Whether the check can run here; where it cannot, why (CI sets
/// `DIMU_REQUIRE_LIBIIO=1`, and then a missing tool or permission fails the test).
fn can_run() -> Result<(), String> {
    for tool in ["iio_info", "iio_readdev", "unshare"] {
        let found = Command::new("sh")
            .args(["-c", &format!("command -v {tool}")])
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            return Err(format!(
                "`{tool}` is not installed (Debian: libiio-utils, util-linux)"
            ));
        }
    }
    let private = Command::new("unshare").args(["-m", "true"]).output();
    if !private.is_ok_and(|o| o.status.success()) {
        return Err("`unshare -m` is not permitted here (needs CAP_SYS_ADMIN)".into());
    }
    Ok(())
}

fn skip_or_fail(why: String) {
    if std::env::var_os("DIMU_REQUIRE_LIBIIO").is_some() {
        panic!("the libiio check cannot run: {why}");
    }
    eprintln!("skipped: {why}");
}

/// Runs `script` with the fake tree's `sys` and `dev` bound over `/sys` and `/dev` in a
/// private mount namespace (the real `/dev/null` kept inside it).
fn in_fake_tree(tree: &FakeTree, script: &str) -> std::process::Output {
    std::fs::write(tree.dev_root().join("null"), "").unwrap();
    let setup = format!(
        "set -e; mount --bind /dev/null '{dev}/null'; mount --bind '{sys}' /sys; \
         mount --bind '{dev}' /dev; {script}",
        sys = tree.sys_root().display(),
        dev = tree.dev_root().display(),
    );
    Command::new("unshare")
        .args(["-m", "sh", "-c", &setup])
        .output()
        .unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "status {}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Issue 25's judge: `iio_info` lists both identical gyros by label with every scan element
/// the drivers read, of the same type; `iio_readdev` reads back byte for byte the scans the
/// simulator's readings were fed as, after the drivers set the buffer up.
#[test]
fn libiio_lists_the_fake_devices_and_reads_back_the_simulators_scans() {
    if let Err(why) = can_run() {
        return skip_or_fail(why);
    }
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    for (label, bus) in [("imu_a", "spi0.0"), ("imu_b", "spi1.0")] {
        tree.add_iio(&FakeIioSpec::adis16470("adis16470").label(label).on_bus(bus))
            .unwrap();
    }
    let hw = HardwareConfig {
        sys_root: tree.sys_root().display().to_string(),
        dev_root: tree.dev_root().display().to_string(),
        ..Default::default()
    };
    let imu_b = IioImuConfig {
        label: Some("imu_b".into()),
        ..IioImuConfig::named("adis16470")
    };

    // The listing: both devices, each scan element with the type the drivers parsed.
    let info = in_fake_tree(&tree, "iio_info");
    assert!(info.status.success(), "{}", text(&info));
    let listing = String::from_utf8_lossy(&info.stdout).to_lowercase();
    for (entry, label) in [("iio:device0", "imu_a"), ("iio:device1", "imu_b")] {
        assert!(
            listing.contains(&format!("{entry}: adis16470 (label: {label})")),
            "{listing}"
        );
    }
    let roots = Roots::of(&hw);
    let device = find_gyro(&roots, &imu_b).unwrap();
    for e in device.scan_elements().unwrap() {
        let line = format!(
            "{}:  (input, index: {}, format: {})",
            e.name,
            e.index,
            e.scan_type.to_string().to_lowercase()
        );
        assert!(listing.contains(&line), "`{line}` not in\n{listing}");
    }
    assert!(listing.contains("trigger1: adis16470-dev1"), "{listing}");
    drop(device);

    // The drivers set the buffer up as the acquisition does; the simulator's IMU B readings
    // are fed as scans; libiio reads them back.
    let placed = |config: IioImuConfig| Placed {
        config,
        roots: roots.clone(),
        simulated: false,
    };
    let imu_a = IioImuConfig {
        label: Some("imu_a".into()),
        ..imu_b.clone()
    };
    let [_, mut gyro] = open_gyros([&placed(imu_a), &placed(imu_b.clone())], [1000.0; 2]).unwrap();
    let mut feed = GyroFeed::open(&roots, &imu_b).unwrap();
    let mut sim = Simulator::new(&Scenario::default());
    let mut readings = Vec::new();
    let mut fed = 0;
    while fed < SCANS {
        readings.clear();
        sim.next_tick(&mut readings)
            .expect("the scenario lasts longer");
        for r in readings.iter().filter(|r| r.device == Device::ImuB) {
            if fed < SCANS {
                feed.feed(r, r.timestamp_ns).unwrap();
                fed += 1;
            }
        }
    }
    let written = std::fs::read(gyro.device.char_dev_path()).unwrap();
    assert_eq!(written.len(), SCANS * gyro.channels.layout().scan_bytes());
    gyro.device.disable().unwrap();
    let read = in_fake_tree(
        &tree,
        &format!(
            "iio_readdev -t adis16470-dev1 -b {SCANS} -s {SCANS} iio:device1 \
             anglvel_x anglvel_y anglvel_z timestamp"
        ),
    );
    assert!(read.status.success(), "{}", text(&read));
    assert_eq!(
        read.stdout, written,
        "iio_readdev's bytes are not the feed's"
    );
    // And libiio left the device as the kernel's rules allow: its own trigger, enabled then
    // disabled.
    let state = std::fs::read_to_string(
        tree.sys_root()
            .join("bus/iio/devices/iio:device1/trigger/current_trigger"),
    )
    .unwrap();
    assert_eq!(state.trim_matches(['\n', '\0']), "adis16470-dev1");
}

/// Scans read back.
const SCANS: usize = 64;
