//! What a type needs to be sent over a topic.

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use super::Header;

/// A fixed-size message that can be published on a topic.
///
/// * [`ZeroCopySend`] (derive it, together with `#[repr(C)]` and a stable
///   `#[type_name("...")]`) lets iceoryx2 place the value in shared memory and check that both
///   sides of a service agree on the type. The type name, size and alignment must match in every
///   process, so bump the name (`..._v2`) whenever the layout changes.
/// * [`Copy`] lets a subscriber copy the value out and release the shared-memory slot at once.
/// * The [`Header`] accessors let the publisher stamp sequence and publish time and let the
///   subscriber count lost samples.
///
/// ```
/// use dimu_runtime::ipc::{Header, Message, ZeroCopySend};
///
/// #[repr(C)]
/// #[derive(Debug, Clone, Copy, ZeroCopySend)]
/// #[type_name("example_rate_v1")]
/// struct Rate {
///     header: Header,
///     rad_s: [f64; 3],
/// }
///
/// impl Message for Rate {
///     fn header(&self) -> &Header {
///         &self.header
///     }
///     fn header_mut(&mut self) -> &mut Header {
///         &mut self.header
///     }
/// }
/// ```
pub trait Message: ZeroCopySend + Copy + Debug + 'static {
    /// The message header.
    fn header(&self) -> &Header;
    /// The message header, for the publisher to stamp.
    fn header_mut(&mut self) -> &mut Header;
}

/// The name iceoryx2 checks when two processes open a topic (`#[type_name("...")]`), which the
/// recorder's log header records next to the size.
pub fn registered_type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` has no precondition for its caller: the `unsafe` states the
    // implementer's promise that every definition with this name has the same layout, which the
    // derive and the layout checks of the `message!` declarations uphold. It only returns a
    // string.
    unsafe { <T as ZeroCopySend>::type_name() }
}
