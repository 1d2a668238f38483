//! Every error names the path and what to do.

use std::io;
use std::path::Path;

use dimu_drivers::DriverError;
use dimu_drivers::fake::{FakeIioChannel, FakeIioSpec, FakeTree};
use dimu_drivers::iio::{BufferConfig, GyroKind, IioDevice, ScanLayout, ScanReader};

fn tree() -> (tempfile::TempDir, FakeTree) {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    (tmp, tree)
}

#[test]
fn missing_device_lists_the_names_found() {
    let (_tmp, tree) = tree();
    tree.add_iio(&FakeIioSpec::bmi088_gyro("bmi088_gyro"))
        .unwrap();
    tree.add_iio_trigger("t0").unwrap();
    let err = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap_err();
    match &err {
        DriverError::DeviceNotFound { found, .. } => {
            assert_eq!(found, &["bmi088_gyro (iio:device0)"]);
        }
        other => panic!("{other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("adis16470") && text.contains("bus/iio/devices"),
        "{text}"
    );
    // No IIO bus at all.
    let tmp = tempfile::tempdir().unwrap();
    let err = IioDevice::find(tmp.path(), tmp.path(), "x").unwrap_err();
    assert!(err.to_string().contains("(none)"), "{err}");
}

#[test]
fn missing_channel_lists_the_channels() {
    let (_tmp, tree) = tree();
    tree.add_iio(&FakeIioSpec::bmi088_gyro("g")).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "g").unwrap();
    let config = BufferConfig {
        kind: GyroKind::DeltaAngle,
        ..BufferConfig::default()
    };
    let err = dev.start_buffer(&config).unwrap_err();
    match &err {
        DriverError::ChannelNotFound {
            channel, available, ..
        } => {
            assert_eq!(channel, "deltaangl_x");
            assert_eq!(
                available,
                &["anglvel_x", "anglvel_y", "anglvel_z", "timestamp"]
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("scan_elements"), "{err}");
}

#[test]
fn wrong_type_text_names_the_file_and_text() {
    let (_tmp, tree) = tree();
    let spec = FakeIioSpec::new("bad")
        .channel(FakeIioChannel::new("anglvel_x", 0, "le:s16/16>>0").scale("1"))
        .channel(FakeIioChannel::new("anglvel_y", 1, "le:f16/16>>0").scale("1"));
    tree.add_iio(&spec).unwrap();
    let dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "bad").unwrap();
    let err = dev.scan_elements().unwrap_err();
    match &err {
        DriverError::BadScanType { path, text, .. } => {
            assert!(path.ends_with("scan_elements/in_anglvel_y_type"));
            assert_eq!(text, "le:f16/16>>0");
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("[be|le]"), "{err}");
}

#[test]
fn missing_scale_is_reported_with_the_candidates() {
    let (_tmp, tree) = tree();
    let spec = FakeIioSpec::new("noscale")
        .channel(FakeIioChannel::new("anglvel_x", 0, "le:s16/16>>0"))
        .channel(FakeIioChannel::new("anglvel_y", 1, "le:s16/16>>0"))
        .channel(FakeIioChannel::new("anglvel_z", 2, "le:s16/16>>0"))
        .channel(FakeIioChannel::new("timestamp", 3, "le:s64/64>>0"));
    tree.add_iio(&spec).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "noscale").unwrap();
    let err = dev.start_buffer(&BufferConfig::default()).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, DriverError::MissingAttribute { .. }),
        "{text}"
    );
    assert!(
        text.contains("in_anglvel_x_scale") && text.contains("in_anglvel_scale"),
        "{text}"
    );
    assert!(
        !dev.buffer_is_enabled().unwrap(),
        "buffer not enabled on failure"
    );
}

#[test]
fn short_scan_says_expected_and_got() {
    let (_tmp, tree) = tree();
    let fake = tree.add_iio(&FakeIioSpec::adis16470("adis16470")).unwrap();
    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), "adis16470").unwrap();
    let channels = dev.start_buffer(&BufferConfig::default()).unwrap().channels;
    fake.append_scan(&[0u8; 24 + 10]).unwrap();
    let mut r = dev
        .open_reader(channels, dimu_core::devices::Device::ImuA)
        .unwrap();
    assert!(r.read_reading().unwrap().is_some());
    let err = r.read_reading().unwrap_err();
    match &err {
        DriverError::ScanSizeMismatch {
            path,
            expected,
            got,
        } => {
            assert_eq!((*expected, *got), (24, 10));
            assert_eq!(path, &fake.char_dev);
        }
        other => panic!("{other:?}"),
    }
    assert!(
        err.to_string().contains("expected 24 bytes, got 10"),
        "{err}"
    );
    // An empty stream is simply the end.
    let layout = ScanLayout::from_elements(&[]);
    let mut empty = ScanReader::new(&[][..], layout, "empty");
    assert!(empty.read_scan().unwrap().is_none());
}

#[test]
fn permission_denied_mapping() {
    let e = DriverError::io(
        "read",
        Path::new("/sys/bus/iio/devices/iio:device0/name"),
        io::Error::from(io::ErrorKind::PermissionDenied),
    );
    assert!(matches!(
        e,
        DriverError::PermissionDenied { op: "read", .. }
    ));
    let text = e.to_string();
    assert!(
        text.contains("/sys/bus/iio/devices/iio:device0/name"),
        "{text}"
    );
    assert!(text.contains("udev rule") && text.contains("iio"), "{text}");
    let other = DriverError::io(
        "read",
        Path::new("/x"),
        io::Error::from(io::ErrorKind::NotFound),
    );
    assert!(matches!(other, DriverError::Io { .. }));
}

#[test]
fn permission_denied_from_a_real_mode_000_file() {
    use std::os::unix::fs::PermissionsExt;
    let (_tmp, tree) = tree();
    let fake = tree.add_iio(&FakeIioSpec::bmi088_gyro("g")).unwrap();
    let name = fake.sysfs_dir.join("name");
    std::fs::set_permissions(&name, std::fs::Permissions::from_mode(0o000)).unwrap();
    // Root (or CAP_DAC_OVERRIDE) bypasses the mode: then there is nothing to observe.
    if std::fs::File::open(&name).is_ok() {
        eprintln!("running privileged: mode 000 does not deny; mapping tested synthetically");
        return;
    }
    let err = IioDevice::find(tree.sys_root(), tree.dev_root(), "g").unwrap_err();
    match err {
        DriverError::PermissionDenied { path, .. } => assert_eq!(path, name),
        other => panic!("{other:?}"),
    }
}
