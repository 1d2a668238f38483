//! The sysfs side of an IIO device: what `start_buffer` writes, a FIFO char device, the
//! scale lookup, the fake tree's layout.

use std::io::Write;

use dimu_core::devices::Device;
use dimu_drivers::fake::{self, CharDevKind, FakeIioChannel, FakeIioSpec, FakeTree};
use dimu_drivers::iio::{BufferConfig, GyroKind, IioDevice};

#[test]
fn start_buffer_writes_the_documented_attributes() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree.add_iio(&FakeIioSpec::adis16470("adis16470")).unwrap();
    // Left enabled by a previous run, with accel enabled.
    fake.set_attr("buffer/enable", "1").unwrap();
    fake.set_attr("scan_elements/in_accel_x_en", "1").unwrap();

    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap();
    assert_eq!(dev.index(), 0);
    let config = BufferConfig {
        kind: GyroKind::Rate,
        sampling_frequency_hz: Some(1000.0),
        buffer_length: 128,
        watermark: Some(4),
        timestamp: true,
        ..BufferConfig::default()
    };
    let channels = dev.start_buffer(&config).unwrap().channels;
    for (attr, want) in [
        ("scan_elements/in_anglvel_x_en", "1"),
        ("scan_elements/in_anglvel_y_en", "1"),
        ("scan_elements/in_anglvel_z_en", "1"),
        ("scan_elements/in_timestamp_en", "1"),
        ("scan_elements/in_accel_x_en", "0"),
        ("scan_elements/in_temp0_en", "0"),
        ("buffer0/in_accel_x_en", "0"),
        ("sampling_frequency", "1000"),
        ("current_timestamp_clock", "monotonic"),
        ("trigger/current_trigger", "adis16470-dev0"),
        ("buffer/length", "128"),
        ("buffer/watermark", "4"),
        ("buffer/enable", "1"),
        ("buffer0/enable", "1"),
    ] {
        assert_eq!(fake.attr(attr).unwrap(), want, "{attr}");
    }
    assert_eq!(channels.layout().scan_bytes(), 24);
    // The datasheet's 0.1 (deg/s)/LSB at 16 bits, not the kernel's 9-decimal text.
    let c = channels.calibration();
    let datasheet = (0.1f64 / 65536.0).to_radians();
    assert!(
        (c[0].scale / datasheet - 1.0).abs() < 1e-12,
        "{}",
        c[0].scale
    );
    assert_eq!(c[2].offset, 0.0);
    dev.disable().unwrap();
    assert_eq!(fake.attr("buffer/enable").unwrap(), "0");
}

#[test]
fn per_channel_scale_wins_over_shared() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree.add_iio(&FakeIioSpec::bmi088_gyro("g")).unwrap();
    std::fs::write(fake.sysfs_dir.join("in_anglvel_y_scale"), "0.5\n").unwrap();
    std::fs::write(fake.sysfs_dir.join("in_anglvel_offset"), "-3\n").unwrap();
    let dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "g").unwrap();
    let x = dev.calibration("anglvel_x").unwrap();
    let y = dev.calibration("anglvel_y").unwrap();
    assert_eq!((x.scale, x.offset), (0.000266, -3.0));
    assert_eq!((y.scale, y.offset), (0.5, -3.0));
}

#[test]
fn fifo_char_device_streams_until_the_writer_closes() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let spec = FakeIioSpec::bmi088_gyro("bmi088_gyro").char_dev(CharDevKind::Fifo);
    let fake = tree.add_iio(&spec).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "bmi088_gyro").unwrap();
    let channels = dev.start_buffer(&BufferConfig::default()).unwrap().channels;
    let layout = channels.layout().clone();
    let path = fake.char_dev.clone();
    let writer = std::thread::spawn(move || {
        let mut f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        for i in 0..100i64 {
            let scan = fake::encode_scan(
                &layout,
                &[
                    ("anglvel_x", i),
                    ("anglvel_y", -i),
                    ("anglvel_z", 2 * i),
                    ("timestamp", 1_000_000 + 500_000 * i),
                ],
            )
            .unwrap();
            // Split each scan over two writes: the reader must reassemble it.
            f.write_all(&scan[..5]).unwrap();
            f.flush().unwrap();
            f.write_all(&scan[5..]).unwrap();
        }
    });
    let mut reader = dev.open_reader(channels, Device::ImuB).unwrap();
    let mut n = 0i64;
    while let Some(r) = reader.read_reading().unwrap() {
        assert_eq!(r.seq, n as u64);
        assert_eq!(r.raw, [n as f64, -n as f64, 2.0 * n as f64]);
        assert_eq!(r.timestamp_ns, 1_000_000 + 500_000 * n);
        n += 1;
    }
    writer.join().unwrap();
    assert_eq!(n, 100);
}

#[test]
fn no_timestamp_channel_stamps_on_arrival() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let spec = FakeIioSpec::new("nots").axes("anglvel", 0, "le:s16/16>>0", "0.250000");
    let fake = tree.add_iio(&spec).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "nots").unwrap();
    let config = BufferConfig {
        timestamp: false,
        ..BufferConfig::default()
    };
    let channels = dev.start_buffer(&config).unwrap().channels;
    assert_eq!(channels.layout().scan_bytes(), 6);
    let scan = fake::encode_scan(channels.layout(), &[("anglvel_z", -4)]).unwrap();
    fake.append_scan(&scan).unwrap();
    let before = dimu_drivers::clock::monotonic_now_ns().unwrap();
    let mut reader = dev.open_reader(channels, Device::ImuA).unwrap();
    let r = reader.read_reading().unwrap().unwrap();
    let after = dimu_drivers::clock::monotonic_now_ns().unwrap();
    assert!((before..=after).contains(&r.timestamp_ns));
    assert_eq!(r.value(2), -1.0);
}

#[test]
fn fake_tree_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let a = tree.add_iio(&FakeIioSpec::adis16470("a")).unwrap();
    let b = tree
        .add_iio(
            &FakeIioSpec::new("b")
                .channel(FakeIioChannel::new("anglvel_x", 0, "le:s16/16>>0").scale("1")),
        )
        .unwrap();
    assert_eq!((a.index, b.index), (0, 1));
    let sys = tree.sys_root();
    for rel in [
        "bus/iio/devices/iio:device0/name",
        "bus/iio/devices/iio:device0/dev",
        "bus/iio/devices/iio:device0/sampling_frequency",
        "bus/iio/devices/iio:device0/in_anglvel_scale",
        "bus/iio/devices/iio:device0/in_anglvel_x_raw",
        "bus/iio/devices/iio:device0/in_temp0_scale",
        "bus/iio/devices/iio:device0/scan_elements/in_timestamp_type",
        "bus/iio/devices/iio:device0/buffer/length",
        "bus/iio/devices/iio:device0/trigger/current_trigger",
        "bus/iio/devices/iio:device1/name",
    ] {
        assert!(sys.join(rel).exists(), "{rel}");
    }
    assert!(tree.dev_root().join("iio:device1").exists());
    assert_eq!(
        fake::read_trimmed(&a.sysfs_dir.join("scan_elements/in_anglvel_x_type")).unwrap(),
        "be:s32/32>>0"
    );
}

/// The kernel enables a triggered buffer only with a trigger set, and the ADIS16475 and
/// bmg160 drivers set none (issue 25): the driver's writes pass the kernel's rules on a
/// fresh device, where the writes without the trigger (what it did before) are refused.
#[test]
fn the_buffer_starts_on_the_devices_own_data_ready_trigger() {
    use dimu_drivers::fake::{IioBufferState, IioCoreRules};
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    tree.add_iio(&FakeIioSpec::bmi088_gyro("bmi088_gyro"))
        .unwrap();
    let fake = tree.add_iio(&FakeIioSpec::adis16470("adis16470")).unwrap();
    let rules = IioCoreRules::of_tree(&fake).unwrap();
    assert_eq!(rules.triggers, ["bmi088_gyro-dev0", "adis16470-dev1"]);
    let fresh = IioBufferState::of(&fake).unwrap();
    assert_eq!(fresh.current_trigger, "");

    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap();
    let config = BufferConfig {
        sampling_frequency_hz: Some(2000.0),
        ..BufferConfig::default()
    };
    let plan = dev.buffer_writes(&config, "adis16470-dev1").unwrap();
    let end = rules
        .run(fresh.clone(), &plan)
        .expect("the kernel takes the plan");
    assert!(end.enabled);
    let untriggered: Vec<_> = plan
        .iter()
        .filter(|w| w.attr != "trigger/current_trigger")
        .cloned()
        .collect();
    let refused = rules.run(fresh.clone(), &untriggered).unwrap_err();
    assert_eq!(
        (refused.write.attr.as_str(), refused.errno),
        ("buffer/enable", "EINVAL")
    );
    // Scan elements cannot change under a running buffer.
    let mut late = plan.clone();
    late.push(plan[0].clone());
    assert_eq!(rules.run(fresh, &late).unwrap_err().errno, "EBUSY");

    let started = dev.start_buffer(&config).unwrap();
    assert_eq!(started.trigger, "adis16470-dev1");
    assert_eq!(started.rate_taken_hz, Some(2000.0));
    assert_eq!(
        IioBufferState::of(&fake).unwrap(),
        end,
        "the tree as the plan left it"
    );
}

/// A gyro without its data-ready line gets no trigger by default: the error says so and
/// names the hrtimer; with `trigger = "hrtimer"` one is made in configfs at the rate.
#[test]
fn without_a_data_ready_trigger_an_hrtimer_paces_the_buffer() {
    use dimu_drivers::iio::TriggerChoice;
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree
        .add_iio(&FakeIioSpec::adis16470("adis16470").without_trigger())
        .unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap();
    let error = dev
        .start_buffer(&BufferConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("adis16470-dev0") && error.contains("hrtimer"),
        "{error}"
    );
    let hrtimer = BufferConfig {
        trigger: TriggerChoice::Hrtimer,
        config_root: tmp.path().join("config"),
        sampling_frequency_hz: Some(1000.0),
        ..BufferConfig::default()
    };
    let error = dev.start_buffer(&hrtimer).unwrap_err().to_string();
    assert!(error.contains("iio-trig-hrtimer"), "{error}");
    let no_rate = BufferConfig {
        sampling_frequency_hz: None,
        ..hrtimer.clone()
    };
    let error = dev.start_buffer(&no_rate).unwrap_err().to_string();
    assert!(error.contains("needs the rate"), "{error}");
    // What the kernel has once configfs's mkdir is done (a fake cannot react to it).
    let config = tree.add_hrtimer_trigger("dimu-hrtimer-dev0").unwrap();
    let started = dev.start_buffer(&hrtimer).unwrap();
    assert_eq!(started.trigger, "dimu-hrtimer-dev0");
    let made = config.join("iio/triggers/hrtimer/dimu-hrtimer-dev0");
    assert!(made.is_dir());
    assert_eq!(
        fake.attr("trigger/current_trigger").unwrap(),
        "dimu-hrtimer-dev0"
    );
    let rate = tree
        .sys_root()
        .join("bus/iio/devices/trigger0/sampling_frequency");
    assert_eq!(fake::read_trimmed(&rate).unwrap(), "1000");
    drop(dev);
    assert!(
        !made.exists(),
        "the hrtimer made for the run is removed after it"
    );
}

/// Two identical parts share their name (issue 25): found by name alone they are an
/// error that lists both; a label, the bus device or the index picks each.
#[test]
fn two_identical_gyros_are_told_apart_by_label_bus_or_index() {
    use dimu_drivers::iio::IioSelector;
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let a = tree
        .add_iio(
            &FakeIioSpec::adis16470("adis16470")
                .label("imu_a")
                .on_bus("spi0.0"),
        )
        .unwrap();
    let b = tree
        .add_iio(
            &FakeIioSpec::adis16470("adis16470")
                .label("imu_b")
                .on_bus("spi1.0"),
        )
        .unwrap();
    let (sys, dev) = (tree.sys_root(), tree.dev_root());
    let error = IioDevice::find(sys, dev, "adis16470")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("2 IIO devices") && error.contains("label imu_b, on spi1.0"),
        "{error}"
    );
    let pick = |selector: IioSelector| IioDevice::select(sys, dev, &selector).unwrap();
    let base = IioSelector::by_name("adis16470");
    let by_label = pick(IioSelector {
        label: Some("imu_b".into()),
        ..base.clone()
    });
    assert_eq!(by_label.char_dev_path(), b.char_dev);
    assert_eq!(by_label.label(), Some("imu_b"));
    let by_bus = pick(IioSelector {
        bus_device: Some("spi0.0".into()),
        ..base.clone()
    });
    assert_eq!(by_bus.char_dev_path(), a.char_dev);
    let by_index = pick(IioSelector {
        index: Some(1),
        ..base.clone()
    });
    assert_eq!(by_index.char_dev_path(), b.char_dev);
    let none = IioDevice::select(
        sys,
        dev,
        &IioSelector {
            label: Some("imu_c".into()),
            ..base
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        none.contains("`adis16470, label imu_c`") && none.contains("label imu_a"),
        "{none}"
    );
}

/// The BMI088's rate is shared by type (`in_anglvel_sampling_frequency`, bmg160), and the
/// driver reads back what the device took.
#[test]
fn the_bmi088_rate_goes_to_its_own_attribute_and_is_read_back() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree
        .add_iio(&FakeIioSpec::bmi088_gyro("bmi088_gyro"))
        .unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "bmi088_gyro").unwrap();
    let started = dev
        .start_buffer(&BufferConfig {
            sampling_frequency_hz: Some(400.0),
            ..BufferConfig::default()
        })
        .unwrap();
    assert_eq!(fake.attr("in_anglvel_sampling_frequency").unwrap(), "400");
    assert_eq!(started.rate_taken_hz, Some(400.0));
    assert!(!fake.sysfs_dir.join("sampling_frequency").exists());
    assert!(started.scale.describe().contains("65.536 LSB/(deg/s)"));
}
