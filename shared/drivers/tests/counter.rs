//! Counter: counts to angle, sysfs configuration, `struct counter_event` records.

use std::f64::consts::PI;

use dimu_core::devices::{Device, Quantity};
use dimu_drivers::DriverError;
use dimu_drivers::counter::event::{component_type, event_type, scope};
use dimu_drivers::counter::{
    CountFunction, CounterComponent, CounterDevice, CounterEvent, CounterWatch, EncoderReader,
    EncoderScale, EventReader,
};
use dimu_drivers::fake::{self, FakeTree};

#[test]
fn counts_to_angle() {
    // 1024 lines, quadrature x4: 4096 counts per revolution; zero mark at count 100.
    let s = EncoderScale::new(4096.0, 100).unwrap();
    // 2*pi / 4096 rad per count.
    assert_eq!(s.scale_rad_per_count(), 2.0 * PI / 4096.0);
    // 100 + 1024 counts is a quarter turn: pi/2.
    let r = s.reading(Device::EncoderA, 7, 1124, 42);
    assert_eq!(r.quantity, Quantity::Angle);
    assert_eq!(
        (r.raw[0], r.scale, r.offset),
        (1124.0, 2.0 * PI / 4096.0, -100.0)
    );
    assert!((r.value(0) - PI / 2.0).abs() < 1e-15);
    assert_eq!((r.seq, r.timestamp_ns, r.device), (7, 42, Device::EncoderA));
    // Below the zero: -90 counts = -90 * 2pi / 4096 rad.
    assert!((s.angle_rad(10) + 90.0 * 2.0 * PI / 4096.0).abs() < 1e-15);
    // A full turn past the zero is 2pi (not wrapped).
    assert!((s.angle_rad(4196) - 2.0 * PI).abs() < 1e-15);
    assert!(EncoderScale::new(0.0, 0).is_err());
    assert!(EncoderScale::new(f64::NAN, 0).is_err());
}

#[test]
fn sysfs_count_configuration_and_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    tree.add_counter("other", 0).unwrap();
    let fake = tree.add_counter("104-quad-8", 2048).unwrap();
    let dev = CounterDevice::find(tree.sys_root(), tree.dev_root(), "104-quad-8").unwrap();
    assert_eq!(dev.index(), 1);
    assert_eq!(dev.char_dev_path(), fake.char_dev);
    let by_index = CounterDevice::at_index(tree.sys_root(), tree.dev_root(), 1).unwrap();
    assert_eq!(by_index.name(), "104-quad-8");

    let count = dev.count(0).unwrap();
    assert_eq!(count.function().unwrap(), CountFunction::QuadratureX4);
    assert_eq!(count.function().unwrap().counts_per_line(), Some(4));
    count.set_ceiling(4095).unwrap();
    count.enable().unwrap();
    assert_eq!(fake.attr("count0/ceiling").unwrap(), "4095");
    assert_eq!(fake.attr("count0/enable").unwrap(), "1");
    assert!(count.is_enabled().unwrap());
    count.set_function(&CountFunction::QuadratureX2A).unwrap();
    assert_eq!(fake.attr("count0/function").unwrap(), "quadrature x2 a");
    assert_eq!(count.read().unwrap(), 2048);

    let scale = EncoderScale::new(4096.0, 0).unwrap();
    let mut reader = EncoderReader::new(count.clone(), scale, Device::EncoderB);
    // 2048 of 4096 counts: half a turn, pi.
    let r = reader.read_reading_at(5).unwrap();
    assert!((r.value(0) - PI).abs() < 1e-15);
    assert_eq!((r.seq, r.timestamp_ns), (0, 5));
    fake.set_count(1024).unwrap();
    let before = dimu_drivers::clock::monotonic_now_ns().unwrap();
    let r = reader.read_reading().unwrap();
    let after = dimu_drivers::clock::monotonic_now_ns().unwrap();
    assert!((r.value(0) - PI / 2.0).abs() < 1e-15);
    assert_eq!(r.seq, 1);
    assert!((before..=after).contains(&r.timestamp_ns));

    let missing = dev.count(3).unwrap_err();
    assert!(
        matches!(missing, DriverError::ChannelNotFound { ref available, .. } if available == &["count0"])
    );
}

/// One record laid out by hand per include/uapi/linux/counter.h (little-endian host):
/// timestamp u64 @0, value u64 @8, watch {component {type, scope, parent, id}, event,
/// channel} @16..22, status @22, padding @23.
fn hand_built_record() -> [u8; 24] {
    let mut b = [0u8; 24];
    // 0x0000_0001_2A05_F200 = 5000000000 ns
    b[0..8].copy_from_slice(&[0x00, 0xF2, 0x05, 0x2A, 0x01, 0x00, 0x00, 0x00]);
    // value 4095 = 0x0FFF
    b[8..16].copy_from_slice(&[0xFF, 0x0F, 0, 0, 0, 0, 0, 0]);
    // COUNTER_COMPONENT_COUNT (2), COUNTER_SCOPE_COUNT (2), parent 0, id 0,
    // COUNTER_EVENT_INDEX (4), channel 0, status 0
    b[16..23].copy_from_slice(&[2, 2, 0, 0, 4, 0, 0]);
    b
}

#[test]
fn counter_event_parse() {
    if cfg!(target_endian = "big") {
        return;
    }
    let e = CounterEvent::from_bytes(&hand_built_record());
    let want = CounterEvent {
        timestamp_ns: 5_000_000_000,
        value: 4095,
        watch: CounterWatch {
            component: CounterComponent {
                component_type: component_type::COUNT,
                scope: scope::COUNT,
                parent: 0,
                id: 0,
            },
            event: event_type::INDEX,
            channel: 0,
        },
        status: 0,
    };
    assert_eq!(e, want);
    assert_eq!(fake::encode_counter_event(&want), hand_built_record());
}

#[test]
fn event_stream_from_char_device() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree.add_counter("enc", 0).unwrap();
    let mut e = CounterEvent {
        timestamp_ns: 10,
        value: 1,
        ..CounterEvent::default()
    };
    fake.append_event(&e).unwrap();
    e.timestamp_ns = 20;
    e.status = 5; // EIO
    fake.append_event(&e).unwrap();
    let dev = CounterDevice::find(tree.sys_root(), tree.dev_root(), "enc").unwrap();
    let mut events = dev.open_events().unwrap();
    let a = events.read_event().unwrap().unwrap();
    assert_eq!((a.timestamp_ns, a.value, a.status), (10, 1, 0));
    let b = events.read_event().unwrap().unwrap();
    assert_eq!(b.status_error().unwrap().raw_os_error(), Some(5));
    assert!(events.read_event().unwrap().is_none());
}

#[test]
fn short_counter_event_is_an_error() {
    let rec = hand_built_record();
    let mut r = EventReader::new(&rec[..20], "/dev/counter0");
    match r.read_event() {
        Err(DriverError::ShortCounterEvent {
            expected,
            got,
            path,
        }) => {
            assert_eq!((expected, got), (24, 20));
            assert_eq!(path.to_str(), Some("/dev/counter0"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn missing_counter_lists_what_is_there() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    tree.add_counter("a", 0).unwrap();
    let e = CounterDevice::find(tree.sys_root(), tree.dev_root(), "b").unwrap_err();
    assert!(e.to_string().contains("a (counter0)"), "{e}");
    let e = CounterDevice::at_index(tree.sys_root(), tree.dev_root(), 4).unwrap_err();
    assert!(e.to_string().contains("counter0"), "{e}");
}

/// `read = "count"` reads sysfs only and leaves `/dev/counterN` closed: the kernel lets one
/// reader have it (issue 25). `read = "events"` needs it and names it when it is missing.
#[test]
fn only_an_event_reader_opens_the_counters_char_device() {
    use dimu_core::devices::hardware::{CounterEncoderConfig, CounterRead, HardwareConfig};
    use dimu_drivers::scenario::{Roots, open_encoder};
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree.add_counter("encoder_a", 512).unwrap();
    // Gone, as if another process held it: a count reader does not care.
    std::fs::remove_file(&fake.char_dev).unwrap();
    let hw = HardwareConfig {
        sys_root: tree.sys_root().display().to_string(),
        dev_root: tree.dev_root().display().to_string(),
        ..Default::default()
    };
    let config = |read| CounterEncoderConfig {
        name: "encoder_a".into(),
        counts_per_revolution: 1024,
        zero_count: 512,
        preset_zero_at_start: true,
        read,
        event: Default::default(),
        event_channel: 0,
    };
    let counting = open_encoder(&Roots::of(&hw), &config(CounterRead::Count)).expect("sysfs only");
    assert!(counting.stream.is_none());
    let error = open_encoder(&Roots::of(&hw), &config(CounterRead::Events))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains(&fake.char_dev.display().to_string()),
        "{error}"
    );
}

/// A quadrature counter starts at 0 wherever the platform is (issue 25): the count is
/// preset to `zero_count` at start, so that the start is angle 0, not -pi; an absolute
/// count is left as it is.
#[test]
fn the_count_is_preset_to_its_zero_at_start_unless_it_is_absolute() {
    use dimu_core::devices::hardware::{CounterEncoderConfig, CounterRead, HardwareConfig};
    use dimu_drivers::scenario::{Roots, open_encoder};
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    let fake = tree.add_counter("ti-eqep", 0).unwrap();
    let hw = HardwareConfig {
        sys_root: tree.sys_root().display().to_string(),
        dev_root: tree.dev_root().display().to_string(),
        ..Default::default()
    };
    let config = |preset| CounterEncoderConfig {
        name: "ti-eqep".into(),
        counts_per_revolution: 1 << 20,
        zero_count: 1 << 19,
        preset_zero_at_start: preset,
        read: CounterRead::Count,
        event: Default::default(),
        event_channel: 0,
    };
    let absolute = open_encoder(&Roots::of(&hw), &config(false)).unwrap();
    let count = absolute.counter.count(0).unwrap().read().unwrap();
    assert_eq!(count, 0);
    assert!((absolute.scale.angle_rad(count) + std::f64::consts::PI).abs() < 1e-12);
    let preset = open_encoder(&Roots::of(&hw), &config(true)).unwrap();
    assert_eq!(fake.attr("count0/count").unwrap(), "524288");
    let count = preset.counter.count(0).unwrap().read().unwrap();
    assert_eq!(preset.scale.angle_rad(count), 0.0);
    // A driver whose count is read-only: the run stops saying what to set.
    let path = fake.sysfs_dir.join("count0/count");
    std::fs::remove_file(&path).unwrap();
    std::fs::create_dir(&path).unwrap();
    let error = open_encoder(&Roots::of(&hw), &config(true))
        .unwrap_err()
        .to_string();
    assert!(error.contains("preset_zero_at_start = false"), "{error}");
}
