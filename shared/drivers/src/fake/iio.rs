//! Fake IIO devices: `<sys>/bus/iio/devices/iio:deviceN/` with the attributes the kernel
//! creates for a buffered device (sysfs-bus-iio) and `<dev>/iio:deviceN`.

use std::os::unix::fs::symlink;
use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::fake::{FakeTree, append_bytes, make_fifo, next_index, write_file};
use crate::iio::channels::channel_type;
use crate::iio::{TIMESTAMP, iio_devices_dir};
use crate::sysfs;

/// Where a channel's `scale` and `offset` attributes live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScaleSharing {
    /// `in_<chan>_scale` (the driver's `info_mask_separate`).
    PerChannel,
    /// `in_<type>_scale`, one for all channels of the type (`info_mask_shared_by_type`;
    /// the first channel of the type gives the text).
    #[default]
    SharedByType,
}

/// What `<dev>/iio:deviceN` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CharDevKind {
    /// A FIFO: opening it to read blocks until a writer opens it; the reader sees the end
    /// of the stream when the writer closes.
    Fifo,
    /// A regular file: scans appended before reading, end of stream at its end.
    #[default]
    RegularFile,
}

/// One channel of a fake IIO device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FakeIioChannel {
    /// Channel name, e.g. `anglvel_x`, `temp0`, `timestamp`.
    pub name: String,
    /// Scan index.
    pub index: u32,
    /// `_type` text, written as given (so malformed text can be tested).
    pub type_text: String,
    /// `scale` text; none written when `None`.
    pub scale: Option<String>,
    /// `offset` text; none written when `None`.
    pub offset: Option<String>,
    /// Overrides the device's [`ScaleSharing`] for this channel.
    pub sharing: Option<ScaleSharing>,
}

impl FakeIioChannel {
    /// A channel without scale or offset.
    pub fn new(name: &str, index: u32, type_text: &str) -> FakeIioChannel {
        FakeIioChannel {
            name: name.to_string(),
            index,
            type_text: type_text.to_string(),
            scale: None,
            offset: None,
            sharing: None,
        }
    }

    /// With `scale` text.
    pub fn scale(mut self, scale: &str) -> Self {
        self.scale = Some(scale.to_string());
        self
    }

    /// With `offset` text.
    pub fn offset(mut self, offset: &str) -> Self {
        self.offset = Some(offset.to_string());
        self
    }

    /// With its own scale sharing.
    pub fn sharing(mut self, sharing: ScaleSharing) -> Self {
        self.sharing = Some(sharing);
        self
    }
}

/// A fake IIO device's description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FakeIioSpec {
    /// The `name` file.
    pub name: String,
    /// The channels.
    pub channels: Vec<FakeIioChannel>,
    /// Default scale/offset sharing.
    pub sharing: ScaleSharing,
    /// What the char device is.
    pub char_dev: CharDevKind,
    /// The rate attribute's name (`sampling_frequency`, or bmg160's shared-by-type
    /// `in_anglvel_sampling_frequency`) and text; absent when `None`.
    pub sampling_frequency: Option<(String, String)>,
    /// The `label` file (the device tree's `label`); absent when `None`.
    pub label: Option<String>,
    /// The bus device it hangs from: the device's directory is then
    /// `<sys>/devices/platform/<bus_device>/iio:deviceN`, linked from `bus/iio/devices`.
    pub bus_device: Option<String>,
    /// Whether the driver registers a data-ready trigger `<name>-dev<N>` (as the ADIS and
    /// bmg160 drivers do, without selecting it).
    pub data_ready_trigger: bool,
}

impl FakeIioSpec {
    /// A device with no channels, scales shared by type, a regular-file char device,
    /// `sampling_frequency` = `2000` and a data-ready trigger.
    pub fn new(name: &str) -> FakeIioSpec {
        FakeIioSpec {
            name: name.to_string(),
            channels: Vec::new(),
            sharing: ScaleSharing::SharedByType,
            char_dev: CharDevKind::RegularFile,
            sampling_frequency: Some(("sampling_frequency".into(), "2000".into())),
            label: None,
            bus_device: None,
            data_ready_trigger: true,
        }
    }

    /// With `label`.
    pub fn label(mut self, label: &str) -> Self {
        self.label = Some(label.to_string());
        self
    }

    /// On bus device `bus_device` (e.g. `spi0.0`).
    pub fn on_bus(mut self, bus_device: &str) -> Self {
        self.bus_device = Some(bus_device.to_string());
        self
    }

    /// Without a data-ready trigger (a part whose interrupt line is not wired).
    pub fn without_trigger(mut self) -> Self {
        self.data_ready_trigger = false;
        self
    }

    /// With `channel`.
    pub fn channel(mut self, channel: FakeIioChannel) -> Self {
        self.channels.push(channel);
        self
    }

    /// With scale sharing `sharing`.
    pub fn sharing(mut self, sharing: ScaleSharing) -> Self {
        self.sharing = sharing;
        self
    }

    /// With char device kind `kind`.
    pub fn char_dev(mut self, kind: CharDevKind) -> Self {
        self.char_dev = kind;
        self
    }

    /// The ADIS16470 as drivers/iio/imu/adis16475.c exposes it: `anglvel_{x,y,z}` 0–2 and
    /// `accel_{x,y,z}` 3–5 `be:s32/32>>0` (scales shared by type), `temp0` 6
    /// `be:s16/16>>0` (own scale), `timestamp` 7 `le:s64/64>>0`. `in_anglvel_scale` is the
    /// kernel's `IIO_VAL_FRACTIONAL` text of 1 / IIO_RAD_TO_DEGREE(10 << 16), `0.000000026`;
    /// `in_accel_scale` of 1 / IIO_M_S_2_TO_G(800 << 16), `0.000000187`.
    pub fn adis16470(name: &str) -> FakeIioSpec {
        FakeIioSpec::new(name)
            .axes("anglvel", 0, "be:s32/32>>0", "0.000000026")
            .axes("accel", 3, "be:s32/32>>0", "0.000000187")
            .channel(
                FakeIioChannel::new("temp0", 6, "be:s16/16>>0")
                    .scale("100")
                    .sharing(ScaleSharing::PerChannel),
            )
            .channel(FakeIioChannel::new(TIMESTAMP, 7, "le:s64/64>>0"))
    }

    /// The ADIS16477-3 (the driver's `adis16477-3`: +-2000 deg/s, the ADIS16470's rate
    /// scale) with delta-angle scan elements: the ADIS16470 channels, `deltaangl_{x,y,z}`
    /// 7–9 (`IIO_VAL_FRACTIONAL_LOG2` of IIO_DEGREE_TO_RAD(2160) / 2^31, `0.000000017`) and
    /// `deltavelocity_{x,y,z}` 10–12 `be:s32/32>>0`, `timestamp` 13.
    pub fn adis16477(name: &str) -> FakeIioSpec {
        let mut spec = FakeIioSpec::adis16470(name);
        spec.channels.retain(|c| c.name != TIMESTAMP);
        spec.axes("deltaangl", 7, "be:s32/32>>0", "0.000000017")
            .axes("deltavelocity", 10, "be:s32/32>>0", "0.000000093")
            .channel(FakeIioChannel::new(TIMESTAMP, 13, "le:s64/64>>0"))
    }

    /// A BMI088 gyro as drivers/iio/gyro/bmg160_core.c exposes it: `anglvel_{x,y,z}` 0–2
    /// `le:s16/16>>0`, `in_anglvel_scale` = `0.000266` (the +-500 deg/s range the driver
    /// starts in), its rate in `in_anglvel_sampling_frequency` (shared by type), `timestamp`
    /// 3.
    pub fn bmi088_gyro(name: &str) -> FakeIioSpec {
        let mut spec = FakeIioSpec::new(name)
            .axes("anglvel", 0, "le:s16/16>>0", "0.000266")
            .channel(FakeIioChannel::new(TIMESTAMP, 3, "le:s64/64>>0"));
        spec.sampling_frequency = Some(("in_anglvel_sampling_frequency".into(), "100".into()));
        spec
    }

    /// With `<ty>_{x,y,z}` at indices `first..first + 3`, all of `type_text` and `scale`.
    pub fn axes(mut self, ty: &str, first: u32, type_text: &str, scale: &str) -> Self {
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            self.channels.push(
                FakeIioChannel::new(&format!("{ty}_{axis}"), first + i as u32, type_text)
                    .scale(scale),
            );
        }
        self
    }
}

/// A fake IIO device in a tree.
#[derive(Debug, Clone)]
pub struct FakeIio {
    /// N of `iio:deviceN`.
    pub index: u32,
    /// `<sys>/bus/iio/devices/iio:deviceN`.
    pub sysfs_dir: PathBuf,
    /// `<dev>/iio:deviceN`.
    pub char_dev: PathBuf,
}

impl FakeIio {
    /// Appends scan bytes to the char device (a FIFO blocks until the reader opens).
    pub fn append_scan(&self, bytes: &[u8]) -> Result<()> {
        append_bytes(&self.char_dev, bytes)
    }

    /// The trimmed text of attribute `rel` (e.g. `buffer/enable`,
    /// `scan_elements/in_anglvel_x_en`).
    pub fn attr(&self, rel: &str) -> Result<String> {
        sysfs::read_trimmed(&self.sysfs_dir.join(rel))
    }

    /// Sets attribute `rel` (as the kernel would change it).
    pub fn set_attr(&self, rel: &str, text: &str) -> Result<()> {
        write_file(&self.sysfs_dir.join(rel), &format!("{text}\n"))
    }
}

impl FakeTree {
    /// Adds an IIO device: `name`, `dev`, `uevent`, `sampling_frequency`,
    /// `current_timestamp_clock` (`realtime`), `in_<chan>_raw`, the scale and offset
    /// attributes, `scan_elements/in_<chan>_{en,index,type}` (all disabled),
    /// `buffer/{enable,length,watermark,data_available,direction}`, `buffer0/` (links to
    /// those and the scan elements, as the kernel's per-buffer directory),
    /// `trigger/current_trigger` (empty), and `<dev>/iio:deviceN`.
    pub fn add_iio(&self, spec: &FakeIioSpec) -> Result<FakeIio> {
        let root = iio_devices_dir(self.sys_root());
        let index = next_index(&root, "iio:device")?;
        let entry = format!("iio:device{index}");
        let dir = root.join(&entry);
        if let Some(bus) = &spec.bus_device {
            // As the kernel lays it out: the device under its bus device, linked from the bus.
            let real = self
                .sys_root()
                .join("devices/platform")
                .join(bus)
                .join(&entry);
            std::fs::create_dir_all(&real).map_err(|e| DriverError::io("create", &real, e))?;
            link(&dir, &format!("../../../devices/platform/{bus}/{entry}"))?;
        }
        if let Some(label) = &spec.label {
            write_file(&dir.join("label"), &format!("{label}\n"))?;
        }
        if spec.data_ready_trigger {
            self.add_iio_trigger(&crate::iio::trigger::data_ready_trigger_name(
                &spec.name, index,
            ))?;
        }
        write_file(&dir.join("name"), &format!("{}\n", spec.name))?;
        write_file(&dir.join("dev"), &format!("241:{index}\n"))?;
        write_file(
            &dir.join("uevent"),
            &format!("MAJOR=241\nMINOR={index}\nDEVNAME={entry}\nDEVTYPE=iio_device\n"),
        )?;
        if let Some((attr, f)) = &spec.sampling_frequency {
            write_file(&dir.join(attr), &format!("{f}\n"))?;
        }
        write_file(&dir.join("current_timestamp_clock"), "realtime\n")?;
        write_file(&dir.join("trigger/current_trigger"), "\n")?;
        for (file, text) in [
            ("enable", "0"),
            ("length", "2"),
            ("watermark", "1"),
            ("data_available", "0"),
            ("direction", "in"),
        ] {
            write_file(&dir.join("buffer").join(file), &format!("{text}\n"))?;
            link(
                &dir.join("buffer0").join(file),
                &format!("../buffer/{file}"),
            )?;
        }
        for c in &spec.channels {
            self.add_iio_channel(&dir, spec, c)?;
        }
        let char_dev = self.dev_root().join(&entry);
        match spec.char_dev {
            CharDevKind::Fifo => make_fifo(&char_dev)?,
            CharDevKind::RegularFile => write_file(&char_dev, "")?,
        }
        Ok(FakeIio {
            index,
            sysfs_dir: dir,
            char_dev,
        })
    }

    /// Adds an IIO trigger `<sys>/bus/iio/devices/triggerM/name`; returns M.
    pub fn add_iio_trigger(&self, name: &str) -> Result<u32> {
        let root = iio_devices_dir(self.sys_root());
        let index = next_index(&root, "trigger")?;
        write_file(
            &root.join(format!("trigger{index}/name")),
            &format!("{name}\n"),
        )?;
        Ok(index)
    }

    /// Adds what `mkdir <configfs>/iio/triggers/hrtimer/` needs (`<root>/config`, returned:
    /// pass it as `config_root`), and, since a fake tree cannot react to the mkdir, the
    /// trigger the kernel would then register, `name` with its `sampling_frequency`.
    pub fn add_hrtimer_trigger(&self, name: &str) -> Result<PathBuf> {
        let config = self.root().join("config");
        let hrtimers = config.join("iio/triggers/hrtimer");
        std::fs::create_dir_all(&hrtimers).map_err(|e| DriverError::io("create", &hrtimers, e))?;
        let index = self.add_iio_trigger(name)?;
        write_file(
            &iio_devices_dir(self.sys_root()).join(format!("trigger{index}/sampling_frequency")),
            "0\n",
        )?;
        Ok(config)
    }

    fn add_iio_channel(&self, dir: &Path, spec: &FakeIioSpec, c: &FakeIioChannel) -> Result<()> {
        let scan = dir.join("scan_elements");
        for (suffix, text) in [
            ("en", "0".to_string()),
            ("index", c.index.to_string()),
            ("type", c.type_text.clone()),
        ] {
            let file = format!("in_{}_{suffix}", c.name);
            write_file(&scan.join(&file), &format!("{text}\n"))?;
            link(
                &dir.join("buffer0").join(&file),
                &format!("../scan_elements/{file}"),
            )?;
        }
        if c.name == TIMESTAMP {
            return Ok(());
        }
        write_file(&dir.join(format!("in_{}_raw", c.name)), "0\n")?;
        let prefix = match c.sharing.unwrap_or(spec.sharing) {
            ScaleSharing::PerChannel => c.name.as_str(),
            ScaleSharing::SharedByType => channel_type(&c.name),
        };
        for (what, text) in [("scale", &c.scale), ("offset", &c.offset)] {
            let Some(text) = text else { continue };
            let path = dir.join(format!("in_{prefix}_{what}"));
            // Shared by type: the first channel of the type writes it.
            if !path.exists() {
                write_file(&path, &format!("{text}\n"))?;
            }
        }
        Ok(())
    }
}

fn link(path: &Path, target: &str) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DriverError::io("create", parent, e))?;
    }
    if path.symlink_metadata().is_ok() {
        return Ok(());
    }
    symlink(target, path).map_err(|e| DriverError::io("create", path, e))
}
