//! The byte encoding of a message: its `#[repr(C)]` memory image, written field by field in
//! little-endian order, without `unsafe`; and its layout (field names, types, offsets and
//! sizes), which the MCAP schemas publish.
//!
//! Every message is plain old data (only `u32`, `u64`, `i64`, `f64`, arrays of them and other
//! such structs, with explicit padding fields). A struct declared with the `message!` macro of
//! [`crate::messages`] gets its [`Plain`] implementation from its one field list, and a
//! compile-time check that each field sits at the offset the running sum of the previous sizes
//! gives and that the sizes add up to `size_of`: so the encoding has no gaps, misses no field
//! and is byte for byte the in-memory layout on a little-endian machine (and portable to a
//! big-endian one). Decoding accepts any bit pattern, as every field type does.

use serde::Serialize;

/// A fixed-size value with a little-endian, field-by-field byte encoding.
pub trait Plain: Sized {
    /// Bytes of the encoding (equal to `size_of::<Self>()`, which the declarations check).
    const SIZE: usize;
    /// Appends the encoding of `self` to `out`.
    fn put(&self, out: &mut Vec<u8>);
    /// Takes `SIZE` bytes from the front of `input`; `None` if there are fewer.
    fn take(input: &mut &[u8]) -> Option<Self>;
    /// How a layout names the type: `u32`, `f64[3]`, or a struct's versioned type name.
    fn layout_type() -> String;
    /// Appends the layouts of the structs this type is or contains, each once, outermost
    /// first (nothing for a number).
    fn collect_layouts(_out: &mut Vec<Layout>) {}
}

/// A message's byte encoding in the log (its `#[repr(C)]` image, little-endian): the whole
/// of a [`Plain`] value, of exactly its size.
pub trait Encoded: Sized {
    /// Bytes of one encoded message (equal to `size_of::<Self>()`).
    const ENCODED_SIZE: usize;
    /// Appends the encoding of `self` to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// The message encoded in `bytes`; `None` unless `bytes` is exactly `ENCODED_SIZE` long.
    fn decode(bytes: &[u8]) -> Option<Self>;
}

impl<T: Plain> Encoded for T {
    const ENCODED_SIZE: usize = T::SIZE;
    fn encode(&self, out: &mut Vec<u8>) {
        out.reserve(Self::ENCODED_SIZE);
        self.put(out);
    }
    fn decode(mut bytes: &[u8]) -> Option<Self> {
        if bytes.len() != Self::ENCODED_SIZE {
            return None;
        }
        T::take(&mut bytes)
    }
}

/// One field of a `#[repr(C)]` struct.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: &'static str,
    /// `f64`, `u64`, `i64`, `u32`, an array `f64[27]`, or another layout's type name.
    #[serde(rename = "type")]
    pub type_name: String,
    pub offset: usize,
    pub size: usize,
}

/// A struct's layout.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct Layout {
    pub type_name: &'static str,
    pub size: usize,
    pub fields: Vec<FieldLayout>,
}

/// The layouts of `T` and of the structs it nests, `T`'s first.
pub fn layouts<T: Plain>() -> Vec<Layout> {
    let mut out = Vec::new();
    T::collect_layouts(&mut out);
    out
}

macro_rules! primitive {
    ($($t:ty),*) => {$(
        impl Plain for $t {
            const SIZE: usize = core::mem::size_of::<$t>();
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn take(input: &mut &[u8]) -> Option<Self> {
                let (head, rest) = input.split_first_chunk::<{ core::mem::size_of::<$t>() }>()?;
                *input = rest;
                Some(<$t>::from_le_bytes(*head))
            }
            fn layout_type() -> String {
                stringify!($t).to_string()
            }
        }
    )*};
}

primitive!(u32, u64, i64, f64);

impl<T: Plain + Copy + Default, const N: usize> Plain for [T; N] {
    const SIZE: usize = T::SIZE * N;
    fn put(&self, out: &mut Vec<u8>) {
        self.iter().for_each(|v| v.put(out));
    }
    fn take(input: &mut &[u8]) -> Option<Self> {
        let mut values = [T::default(); N];
        for v in &mut values {
            *v = T::take(input)?;
        }
        Some(values)
    }
    fn layout_type() -> String {
        format!("{}[{N}]", T::layout_type())
    }
    fn collect_layouts(out: &mut Vec<Layout>) {
        T::collect_layouts(out);
    }
}

/// Implements [`Plain`] for a `#[repr(C)]` struct from its field list, with the layout
/// checks described in the module documentation. The `message!` macro of
/// [`crate::messages`] calls it with the fields it declares; the struct must derive
/// `ZeroCopySend` with a `#[type_name]` (its layout's name).
macro_rules! impl_plain {
    ($t:ident { $($field:ident: $ft:ty),* $(,)? }) => {
        impl $crate::plain::Plain for $t {
            const SIZE: usize = 0 $(+ <$ft as $crate::plain::Plain>::SIZE)*;
            fn put(&self, out: &mut Vec<u8>) {
                $($crate::plain::Plain::put(&self.$field, out);)*
            }
            fn take(input: &mut &[u8]) -> Option<Self> {
                Some(Self { $($field: <$ft as $crate::plain::Plain>::take(input)?,)* })
            }
            fn layout_type() -> String {
                $crate::ipc::registered_type_name::<$t>().to_string()
            }
            fn collect_layouts(out: &mut Vec<$crate::plain::Layout>) {
                let type_name = $crate::ipc::registered_type_name::<$t>();
                if out.iter().any(|l| l.type_name == type_name) {
                    return;
                }
                out.push($crate::plain::Layout {
                    type_name,
                    size: core::mem::size_of::<$t>(),
                    fields: vec![$($crate::plain::FieldLayout {
                        name: stringify!($field),
                        type_name: <$ft as $crate::plain::Plain>::layout_type(),
                        offset: core::mem::offset_of!($t, $field),
                        size: core::mem::size_of::<$ft>(),
                    }),*],
                });
                $(<$ft as $crate::plain::Plain>::collect_layouts(out);)*
            }
        }
        const _: () = {
            let mut offset = 0;
            $(
                assert!(
                    core::mem::offset_of!($t, $field) == offset,
                    concat!(stringify!($t), ".", stringify!($field), " is out of order or preceded by implicit padding")
                );
                offset += <$ft as $crate::plain::Plain>::SIZE;
            )*
            assert!(
                offset == core::mem::size_of::<$t>(),
                concat!(stringify!($t), " has trailing padding")
            );
        };
    };
}

pub(crate) use impl_plain;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_arrays_are_little_endian() {
        let mut out = Vec::new();
        0x0102_0304u32.put(&mut out);
        [0x05u64, 0x0607].put(&mut out);
        assert_eq!(
            out,
            [4, 3, 2, 1, 5, 0, 0, 0, 0, 0, 0, 0, 7, 6, 0, 0, 0, 0, 0, 0]
        );
        let mut input = &out[..];
        assert_eq!(u32::take(&mut input), Some(0x0102_0304));
        assert_eq!(<[u64; 2]>::take(&mut input), Some([5, 0x0607]));
        assert!(input.is_empty());
        assert_eq!(u64::take(&mut input), None);
    }

    #[test]
    fn a_value_decodes_only_from_its_exact_size() {
        let mut out = Vec::new();
        (-5i64).encode(&mut out);
        assert_eq!(i64::decode(&out), Some(-5));
        assert_eq!(i64::decode(&out[1..]), None);
        out.push(0);
        assert_eq!(i64::decode(&out), None);
    }

    #[test]
    fn array_layout_types_say_their_length() {
        assert_eq!(<[f64; 27]>::layout_type(), "f64[27]");
    }
}
