//! Golden scans: hand-made binary buffers in the kernel's formats (tests/golden/*.bin),
//! described and worked out by hand beside them (tests/golden/*.toml), decoded through the
//! whole path: a fake sysfs tree, `IioDevice::find`, `start_buffer`, the char device read.

use std::path::{Path, PathBuf};

use dimu_core::devices::{Device, Quantity};
use dimu_drivers::fake::{FakeIioChannel, FakeIioSpec, FakeTree, ScaleSharing};
use dimu_drivers::iio::{BufferConfig, GyroKind, IioDevice, ScanReader};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    device: GoldenDevice,
    scans: Vec<GoldenScan>,
}

#[derive(Deserialize)]
struct GoldenDevice {
    name: String,
    spec: Option<String>,
    kind: String,
    sharing: Option<String>,
    #[serde(default)]
    channels: Vec<GoldenChannel>,
    data: String,
    scan_bytes: usize,
    reading_scale: f64,
    reading_offset: f64,
    encode_round_trip: bool,
}

#[derive(Deserialize)]
struct GoldenChannel {
    name: String,
    index: u32,
    #[serde(rename = "type")]
    type_text: String,
    scale: Option<String>,
    offset: Option<String>,
}

#[derive(Deserialize)]
struct GoldenScan {
    counts: [i64; 3],
    value: [f64; 3],
    timestamp_ns: i64,
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn load(name: &str) -> Golden {
    let text = std::fs::read_to_string(golden_dir().join(name)).unwrap();
    toml::from_str(&text).unwrap()
}

fn spec_of(d: &GoldenDevice) -> FakeIioSpec {
    match d.spec.as_deref() {
        Some("adis16470") => FakeIioSpec::adis16470(&d.name),
        Some("adis16477") => FakeIioSpec::adis16477(&d.name),
        Some("bmi088_gyro") => FakeIioSpec::bmi088_gyro(&d.name),
        Some(other) => panic!("unknown spec {other}"),
        None => {
            let sharing = match d.sharing.as_deref() {
                Some("per_channel") => ScaleSharing::PerChannel,
                _ => ScaleSharing::SharedByType,
            };
            let mut spec = FakeIioSpec::new(&d.name).sharing(sharing);
            for c in &d.channels {
                let mut ch = FakeIioChannel::new(&c.name, c.index, &c.type_text);
                if let Some(s) = &c.scale {
                    ch = ch.scale(s);
                }
                if let Some(o) = &c.offset {
                    ch = ch.offset(o);
                }
                spec = spec.channel(ch);
            }
            spec
        }
    }
}

fn close(got: f64, want: f64) -> bool {
    got == want || (got - want).abs() <= 1e-12 * want.abs().max(got.abs())
}

fn check(file: &str) {
    let g = load(file);
    let kind = match g.device.kind.as_str() {
        "rate" => GyroKind::Rate,
        "delta_angle" => GyroKind::DeltaAngle,
        other => panic!("unknown kind {other}"),
    };
    let tmp = tempfile::tempdir().unwrap();
    let tree = FakeTree::new(tmp.path()).unwrap();
    // A second device first, so the one under test is not iio:device0.
    tree.add_iio(&FakeIioSpec::bmi088_gyro("decoy")).unwrap();
    let fake = tree.add_iio(&spec_of(&g.device)).unwrap();
    let bytes = std::fs::read(golden_dir().join(&g.device.data)).unwrap();
    fake.append_scan(&bytes).unwrap();

    let mut dev = IioDevice::find(tree.sys_root(), tree.dev_root(), &g.device.name).unwrap();
    assert_eq!(dev.char_dev_path(), fake.char_dev);
    let config = BufferConfig {
        kind,
        sampling_frequency_hz: Some(2000.0),
        ..BufferConfig::default()
    };
    let channels = dev.start_buffer(&config).unwrap().channels;
    assert_eq!(
        channels.layout().scan_bytes(),
        g.device.scan_bytes,
        "{file}"
    );
    assert_eq!(bytes.len(), g.device.scan_bytes * g.scans.len(), "{file}");

    // Raw integers through the scan reader.
    let mut scans = ScanReader::new(bytes.as_slice(), channels.layout().clone(), file);
    for want in &g.scans {
        let scan = scans.read_scan().unwrap().unwrap();
        let counts: Vec<i64> = kind
            .axis_channels()
            .iter()
            .map(|n| scan.channel(channels.layout(), n).unwrap()[0])
            .collect();
        assert_eq!(counts, want.counts, "{file}");
        assert_eq!(scan.timestamp_ns, Some(want.timestamp_ns), "{file}");
        if g.device.encode_round_trip {
            let re = channels.layout().encode(&scan.values).unwrap();
            assert_eq!(channels.layout().decode(&re).unwrap(), scan);
        }
    }
    assert!(scans.read_scan().unwrap().is_none());
    if g.device.encode_round_trip {
        // The hand-made bytes are exactly what the encoder produces.
        let mut scans = ScanReader::new(bytes.as_slice(), channels.layout().clone(), file);
        let mut re = Vec::new();
        while let Some(s) = scans.read_scan().unwrap() {
            re.extend(channels.layout().encode(&s.values).unwrap());
        }
        assert_eq!(re, bytes, "{file}");
    }

    // Readings through the char device.
    let mut reader = dev.open_reader(channels, Device::ImuA).unwrap();
    for (seq, want) in g.scans.iter().enumerate() {
        let r = reader.read_reading().unwrap().unwrap();
        assert_eq!(r.device, Device::ImuA);
        assert_eq!(r.seq, seq as u64);
        assert_eq!(r.timestamp_ns, want.timestamp_ns, "{file}");
        assert_eq!(r.quantity, kind.quantity());
        assert_eq!(r.scale, g.device.reading_scale, "{file}");
        assert_eq!(r.offset, g.device.reading_offset, "{file}");
        for axis in 0..3 {
            assert!(
                close(r.value(axis), want.value[axis]),
                "{file} scan {seq} axis {axis}: got {} want {}",
                r.value(axis),
                want.value[axis]
            );
        }
    }
    assert!(reader.read_reading().unwrap().is_none());
    assert_eq!(fake.attr("buffer/enable").unwrap(), "1");
    drop(dev);
    assert_eq!(fake.attr("buffer/enable").unwrap(), "0", "disabled on drop");
}

#[test]
fn adis16470_big_endian_s32() {
    check("adis16470.toml");
}

#[test]
fn bmi088_gyro_little_endian_s16() {
    check("bmi088_gyro.toml");
}

#[test]
fn shifted_12_in_16_with_folded_per_channel_scales() {
    check("shifted12.toml");
}

#[test]
fn adis16477_delta_angle() {
    check("adis16477_deltaangl.toml");
    assert_eq!(GyroKind::DeltaAngle.quantity(), Quantity::DeltaAngle);
}
