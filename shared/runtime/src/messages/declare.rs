//! The `message!` macro: a message declared once (see [`crate::messages`]).

/// Declares one message: the struct exactly as written (its doc comments, attributes, field
/// order and names), made `#[repr(C)]`, and from its one field list:
///
/// * [`Plain`](crate::plain::Plain) (so [`Encoded`](crate::plain::Encoded), the log's bytes)
///   and the layout the MCAP schemas publish, with the compile-time checks that the fields
///   leave no padding;
/// * by its kind, written before the struct:
///   * `plain`: nothing more (a struct nested in messages, e.g. the header);
///   * `message`: [`Message`](crate::ipc::Message), from its `header` field;
///   * `data(index = field)` or `data(index = field, time = field)`: `Message` and
///     [`DataMessage`](crate::messages::DataMessage), the sample index (and time, in
///     seconds) being the fields named, the flags the `flags` field.
///
/// The struct and its fields are `pub`; it must derive `ZeroCopySend` with a `#[type_name("..._vN")]`: the name is its
/// wire and log identity.
macro_rules! message {
    (@kind plain $t:ident) => {};
    (@kind message $t:ident) => {
        impl $crate::ipc::Message for $t {
            fn header(&self) -> &$crate::ipc::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::ipc::Header {
                &mut self.header
            }
        }
    };
    (@kind data(index = $index:ident $(, time = $time:ident)? $(,)?) $t:ident) => {
        $crate::messages::declare::message!(@kind message $t);
        impl $crate::messages::DataMessage for $t {
            fn sample_index(&self) -> u64 {
                self.$index
            }
            fn time_s(&self) -> Option<f64> {
                $crate::messages::declare::message!(@time self $($time)?)
            }
            fn set_time_s(&mut self, time_s: f64) {
                $crate::messages::declare::message!(@set_time self time_s $($time)?)
            }
            fn flags(&self) -> u32 {
                self.flags
            }
            fn set_flags(&mut self, flags: u32) {
                self.flags = flags;
            }
        }
    };
    (@time $self:ident) => {
        None
    };
    (@time $self:ident $time:ident) => {
        Some($self.$time)
    };
    (@set_time $self:ident $value:ident) => {{
        let _ = $value;
    }};
    (@set_time $self:ident $value:ident $time:ident) => {{
        $self.$time = $value;
    }};
    (
        $kind:ident $(($($args:tt)*))?
        $(#[$attr:meta])*
        pub struct $t:ident {
            $($(#[$field_attr:meta])* pub $field:ident: $ft:ty),* $(,)?
        }
    ) => {
        #[repr(C)]
        $(#[$attr])*
        pub struct $t {
            $($(#[$field_attr])* pub $field: $ft,)*
        }
        $crate::plain::impl_plain!($t { $($field: $ft),* });
        $crate::messages::declare::message!(@kind $kind $(($($args)*))? $t);
    };
}

pub(crate) use message;
