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
    tree.add_iio_trigger("adis16470-dev0").unwrap();
    // Left enabled by a previous run, with accel enabled.
    fake.set_attr("buffer/enable", "1").unwrap();
    fake.set_attr("scan_elements/in_accel_x_en", "1").unwrap();

    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap();
    assert_eq!(dev.index(), 0);
    let config = BufferConfig {
        kind: GyroKind::Rate,
        sampling_frequency_hz: Some(1000.0),
        trigger: Some("adis16470-dev0".into()),
        buffer_length: 128,
        watermark: Some(4),
        timestamp: true,
    };
    let channels = dev.start_buffer(&config).unwrap();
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
    let c = channels.calibration();
    assert_eq!(c[0].scale, 0.000000026);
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
    assert_eq!((x.scale, x.offset), (0.001065, -3.0));
    assert_eq!((y.scale, y.offset), (0.5, -3.0));
}

#[test]
fn fifo_char_device_streams_until_the_writer_closes() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let spec = FakeIioSpec::bmi088_gyro("bmi088_gyro").char_dev(CharDevKind::Fifo);
    let fake = tree.add_iio(&spec).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "bmi088_gyro").unwrap();
    let channels = dev.start_buffer(&BufferConfig::default()).unwrap();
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
    let spec = FakeIioSpec::new("nots").axes("anglvel", 0, "le:s16/16>>0", "0.25");
    let fake = tree.add_iio(&spec).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "nots").unwrap();
    let config = BufferConfig {
        timestamp: false,
        ..BufferConfig::default()
    };
    let channels = dev.start_buffer(&config).unwrap();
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
