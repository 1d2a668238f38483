//! `struct counter_event` as read from the counter char device
//! (include/uapi/linux/counter.h; Documentation/driver-api/generic-counter.rst, "Counter
//! character device"):
//!
//! ```c
//! struct counter_component { __u8 type; __u8 scope; __u8 parent; __u8 id; };
//! struct counter_watch { struct counter_component component; __u8 event; __u8 channel; };
//! struct counter_event {
//!     __aligned_u64 timestamp;   /* ns, ktime_get_ns(): CLOCK_MONOTONIC */
//!     __aligned_u64 value;
//!     struct counter_watch watch;
//!     __u8 status;               /* errno of the driver's read, 0 when fine */
//! };
//! ```
//!
//! Offsets 0, 8, 16..22, 22; 23 bytes of fields padded to 24 by the 8-byte alignment.
//! Fields are in the host's byte order.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{DriverError, Result};
use crate::stream::read_full;

/// `enum counter_component_type`.
pub mod component_type {
    /// `COUNTER_COMPONENT_NONE`.
    pub const NONE: u8 = 0;
    /// `COUNTER_COMPONENT_SIGNAL`.
    pub const SIGNAL: u8 = 1;
    /// `COUNTER_COMPONENT_COUNT`.
    pub const COUNT: u8 = 2;
    /// `COUNTER_COMPONENT_FUNCTION`.
    pub const FUNCTION: u8 = 3;
    /// `COUNTER_COMPONENT_SYNAPSE_ACTION`.
    pub const SYNAPSE_ACTION: u8 = 4;
    /// `COUNTER_COMPONENT_EXTENSION`.
    pub const EXTENSION: u8 = 5;
}

/// `enum counter_scope`.
pub mod scope {
    /// `COUNTER_SCOPE_DEVICE`.
    pub const DEVICE: u8 = 0;
    /// `COUNTER_SCOPE_SIGNAL`.
    pub const SIGNAL: u8 = 1;
    /// `COUNTER_SCOPE_COUNT`.
    pub const COUNT: u8 = 2;
}

/// `enum counter_event_type`.
pub mod event_type {
    /// `COUNTER_EVENT_OVERFLOW`.
    pub const OVERFLOW: u8 = 0;
    /// `COUNTER_EVENT_UNDERFLOW`.
    pub const UNDERFLOW: u8 = 1;
    /// `COUNTER_EVENT_OVERFLOW_UNDERFLOW`.
    pub const OVERFLOW_UNDERFLOW: u8 = 2;
    /// `COUNTER_EVENT_THRESHOLD`.
    pub const THRESHOLD: u8 = 3;
    /// `COUNTER_EVENT_INDEX`: the encoder's index (zero) mark.
    pub const INDEX: u8 = 4;
    /// `COUNTER_EVENT_CHANGE_OF_STATE`.
    pub const CHANGE_OF_STATE: u8 = 5;
    /// `COUNTER_EVENT_CAPTURE`.
    pub const CAPTURE: u8 = 6;
}

/// `struct counter_component`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CounterComponent {
    /// `type`: one of [`component_type`].
    pub component_type: u8,
    /// `scope`: one of [`scope`].
    pub scope: u8,
    /// `parent`: the Signal or Count id the component belongs to.
    pub parent: u8,
    /// `id`: the component's id.
    pub id: u8,
}

/// `struct counter_watch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CounterWatch {
    /// The component whose value the event carries.
    pub component: CounterComponent,
    /// `event`: one of [`event_type`].
    pub event: u8,
    /// `channel`: the event channel.
    pub channel: u8,
}

/// `struct counter_event`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CounterEvent {
    /// When the event occurred, `CLOCK_MONOTONIC` ns.
    pub timestamp_ns: u64,
    /// The watched component's value (the count, for a count watch).
    pub value: u64,
    /// The watch that produced the event.
    pub watch: CounterWatch,
    /// The errno of the driver's read of `value`, 0 when it succeeded.
    pub status: u8,
}

impl CounterEvent {
    /// `sizeof(struct counter_event)`.
    pub const SIZE: usize = 24;

    /// The event of one record in host byte order.
    pub fn from_bytes(b: &[u8; CounterEvent::SIZE]) -> CounterEvent {
        let u64_at = |at: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[at..at + 8]);
            u64::from_ne_bytes(w)
        };
        CounterEvent {
            timestamp_ns: u64_at(0),
            value: u64_at(8),
            watch: CounterWatch {
                component: CounterComponent {
                    component_type: b[16],
                    scope: b[17],
                    parent: b[18],
                    id: b[19],
                },
                event: b[20],
                channel: b[21],
            },
            status: b[22],
        }
    }

    /// The record of this event (padding zero).
    pub fn to_bytes(&self) -> [u8; CounterEvent::SIZE] {
        let mut b = [0u8; CounterEvent::SIZE];
        b[0..8].copy_from_slice(&self.timestamp_ns.to_ne_bytes());
        b[8..16].copy_from_slice(&self.value.to_ne_bytes());
        let c = self.watch.component;
        b[16..23].copy_from_slice(&[
            c.component_type,
            c.scope,
            c.parent,
            c.id,
            self.watch.event,
            self.watch.channel,
            self.status,
        ]);
        b
    }

    /// The driver's error for this event, if `status` is not 0.
    pub fn status_error(&self) -> Option<std::io::Error> {
        (self.status != 0).then(|| std::io::Error::from_raw_os_error(i32::from(self.status)))
    }
}

/// Reads `struct counter_event` records from any byte stream.
#[derive(Debug)]
pub struct EventReader<R> {
    source: R,
    path: PathBuf,
}

impl<R: Read> EventReader<R> {
    /// Events from `source`; `path` names it in errors.
    pub fn new(source: R, path: impl Into<PathBuf>) -> EventReader<R> {
        EventReader {
            source,
            path: path.into(),
        }
    }

    /// The stream's name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next event; `Ok(None)` at the end of the stream, an error if it ends inside one.
    pub fn read_event(&mut self) -> Result<Option<CounterEvent>> {
        let mut buf = [0u8; CounterEvent::SIZE];
        match read_full(&mut self.source, &mut buf, &self.path)? {
            0 => Ok(None),
            CounterEvent::SIZE => Ok(Some(CounterEvent::from_bytes(&buf))),
            got => Err(DriverError::ShortCounterEvent {
                path: self.path.clone(),
                expected: CounterEvent::SIZE,
                got,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The record layout matches a `#[repr(C)]` mirror of the kernel struct.
    #[test]
    fn size_and_offsets_match_repr_c() {
        #[allow(dead_code)]
        #[repr(C)]
        struct Component {
            t: u8,
            s: u8,
            p: u8,
            i: u8,
        }
        #[allow(dead_code)]
        #[repr(C)]
        struct Watch {
            c: Component,
            e: u8,
            ch: u8,
        }
        #[allow(dead_code)]
        #[repr(C, align(8))]
        struct Event {
            ts: u64,
            v: u64,
            w: Watch,
            st: u8,
        }
        assert_eq!(std::mem::size_of::<Event>(), CounterEvent::SIZE);
        assert_eq!(std::mem::offset_of!(Event, w), 16);
        assert_eq!(std::mem::offset_of!(Event, st), 22);
        assert_eq!(std::mem::size_of::<Watch>(), 6);
    }

    #[test]
    fn round_trip() {
        let e = CounterEvent {
            timestamp_ns: 123_456_789,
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
        assert_eq!(CounterEvent::from_bytes(&e.to_bytes()), e);
        assert!(e.status_error().is_none());
    }
}
