//! Linux generic counters (Documentation/ABI/testing/sysfs-bus-counter,
//! Documentation/driver-api/generic-counter.rst): a quadrature encoder's count read from
//! sysfs or as timestamped events from the char device, turned into angle readings.

pub mod angle;
pub mod device;
pub mod event;
pub mod function;
pub mod watch;

pub use angle::{EncoderReader, EncoderScale};
pub use device::{Count, CounterDevice, counter_devices_dir};
pub use event::{CounterComponent, CounterEvent, CounterWatch, EventReader};
pub use function::CountFunction;
pub use watch::{WatchSetup, count_watch, is_reading_of, set_up_watch};
