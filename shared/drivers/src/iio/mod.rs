//! Buffered IIO devices (Documentation/ABI/testing/sysfs-bus-iio,
//! Documentation/iio/iio_devbuf.rst): find a gyro by name, label, bus device or index, enable its axis channels and
//! buffer, read its scans from the char device, turn them into readings.
//!
//! The pieces are pure where they can be: [`ScanType`] parses the `_type` grammar and
//! decodes one value, [`ScanLayout`] places the enabled elements as the kernel does, a
//! [`ScanReader`] cuts a byte stream into scans, [`GyroChannels`] turns a scan into a
//! [`dimu_core::devices::DeviceReading`]. [`IioDevice`] is the sysfs side.

pub mod buffer_plan;
pub mod channels;
pub mod device;
pub mod layout;
pub mod parts;
pub mod reader;
pub mod reading;
pub mod scan_type;
pub mod select;
pub mod trigger;

pub use buffer_plan::AttrWrite;
pub use channels::{ChannelCalibration, read_calibration, read_scan_elements};
pub use device::{BufferConfig, IioDevice, StartedBuffer, iio_devices_dir};
pub use layout::{LayoutElement, Scan, ScanElement, ScanLayout, TIMESTAMP};
pub use parts::{ResolvedScale, ScaleSource};
pub use reader::ScanReader;
pub use reading::{GyroChannels, GyroKind, GyroReader};
pub use scan_type::{Endianness, ScanType};
pub use select::IioSelector;
pub use trigger::TriggerChoice;
