//! A scan element's storage format: the `in_<chan>_type` file of
//! Documentation/ABI/testing/sysfs-bus-iio, written by the kernel's `iio_show_fixed_type()`
//! as `"%s:%c%d/%d>>%u"` (or `"%s:%c%d/%dX%d>>%u"` when `repeat > 1`):
//! `[be|le]:[s|u]<realbits>/<storagebits>[X<repeat>]>><shift>`, e.g. `le:s12/16>>4`.

use std::path::Path;

use crate::error::{DriverError, Result};

/// Byte order of an element in the scan (the kernel resolves `IIO_CPU` to one of these).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endianness {
    /// `be`.
    Big,
    /// `le`.
    Little,
}

/// One scan element's format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanType {
    /// Byte order of the storage word.
    pub endianness: Endianness,
    /// `s`: two's complement; `u`: unsigned.
    pub signed: bool,
    /// Bits of data, 1..=storage_bits.
    pub real_bits: u32,
    /// Bits of storage per value: 8, 16, 32 or 64.
    pub storage_bits: u32,
    /// Values per element (`X<repeat>`), 1 when absent.
    pub repeat: u32,
    /// Right shift applied to the storage word before masking to `real_bits`.
    pub shift: u32,
}

impl ScanType {
    /// Parses the text of `path` (for the error message); `text` is trimmed first.
    pub fn parse(text: &str, path: &Path) -> Result<ScanType> {
        let text = text.trim();
        parse_inner(text).map_err(|reason| DriverError::BadScanType {
            path: path.to_path_buf(),
            text: text.to_string(),
            reason,
        })
    }

    /// Bytes of one value's storage word.
    pub fn value_bytes(&self) -> usize {
        (self.storage_bits / 8) as usize
    }

    /// Bytes of the whole element (`storagebits / 8 * repeat`), which is also its alignment
    /// in the scan (the kernel's `iio_storage_bytes_for_si()`).
    pub fn element_bytes(&self) -> usize {
        self.value_bytes() * self.repeat as usize
    }

    /// Decodes one value from its storage word (`bytes.len() == value_bytes()`): the word in
    /// the element's byte order, shifted right by `shift`, masked to `real_bits`, then
    /// sign-extended when signed. Unsigned 64-bit data is returned as its two's-complement
    /// reinterpretation.
    pub fn decode_value(&self, bytes: &[u8]) -> i64 {
        let word = bytes
            .iter()
            .enumerate()
            .fold(0u64, |acc, (i, &b)| match self.endianness {
                Endianness::Big => (acc << 8) | u64::from(b),
                Endianness::Little => acc | u64::from(b).checked_shl(8 * i as u32).unwrap_or(0),
            });
        let masked = word.checked_shr(self.shift).unwrap_or(0) & mask(self.real_bits);
        match self.real_bits {
            bits @ 1..64 if self.signed => {
                let unused = 64 - bits;
                ((masked << unused) as i64) >> unused
            }
            _ => masked as i64,
        }
    }

    /// Encodes one value into its storage word (the inverse of [`ScanType::decode_value`]):
    /// `out.len() == value_bytes()`. Bits outside the data field are zero. Errors if `value`
    /// does not fit in `real_bits`.
    pub fn encode_value(&self, value: i64, out: &mut [u8]) -> Result<()> {
        if !self.fits(value) {
            return Err(DriverError::InvalidArgument(format!(
                "value {value} does not fit {}{} bits",
                if self.signed { "s" } else { "u" },
                self.real_bits
            )));
        }
        let word = ((value as u64) & mask(self.real_bits))
            .checked_shl(self.shift)
            .unwrap_or(0);
        let n = out.len();
        for (i, byte) in out.iter_mut().enumerate() {
            let k = match self.endianness {
                Endianness::Big => n - 1 - i,
                Endianness::Little => i,
            };
            *byte = word.checked_shr(8 * k as u32).unwrap_or(0) as u8;
        }
        Ok(())
    }

    /// Whether `value` is representable in this element's data field.
    pub fn fits(&self, value: i64) -> bool {
        let bits = self.real_bits;
        if bits >= 64 {
            return true;
        }
        if bits == 0 {
            return value == 0;
        }
        if self.signed {
            let lim = 1i64 << (bits - 1);
            (-lim..lim).contains(&value)
        } else {
            value >= 0 && (value as u64) <= mask(bits)
        }
    }
}

impl std::fmt::Display for ScanType {
    /// The kernel's text for this type.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let e = match self.endianness {
            Endianness::Big => "be",
            Endianness::Little => "le",
        };
        let s = if self.signed { 's' } else { 'u' };
        if self.repeat > 1 {
            write!(
                f,
                "{e}:{s}{}/{}X{}>>{}",
                self.real_bits, self.storage_bits, self.repeat, self.shift
            )
        } else {
            write!(
                f,
                "{e}:{s}{}/{}>>{}",
                self.real_bits, self.storage_bits, self.shift
            )
        }
    }
}

fn mask(bits: u32) -> u64 {
    if bits >= 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    }
}

fn parse_inner(text: &str) -> std::result::Result<ScanType, String> {
    let (endian, rest) = text
        .split_once(':')
        .ok_or_else(|| "no `:` after the byte order".to_string())?;
    let endianness = match endian {
        "be" => Endianness::Big,
        "le" => Endianness::Little,
        other => return Err(format!("byte order `{other}` is neither `be` nor `le`")),
    };
    let mut chars = rest.chars();
    let signed = match chars.next() {
        Some('s') => true,
        Some('u') => false,
        other => {
            return Err(format!(
                "sign `{}` is neither `s` nor `u`",
                other.map(String::from).unwrap_or_default()
            ));
        }
    };
    let rest = chars.as_str();
    let (bits, shift) = rest
        .split_once(">>")
        .ok_or_else(|| "no `>>` before the shift".to_string())?;
    let (real, storage) = bits
        .split_once('/')
        .ok_or_else(|| "no `/` between realbits and storagebits".to_string())?;
    let (storage, repeat) = match storage.split_once('X') {
        Some((s, r)) => (s, Some(r)),
        None => (storage, None),
    };
    let real_bits = number(real, "realbits")?;
    let storage_bits = number(storage, "storagebits")?;
    let repeat = match repeat {
        Some(r) => number(r, "repeat")?,
        None => 1,
    };
    let shift = number(shift, "shift")?;
    if ![8, 16, 32, 64].contains(&storage_bits) {
        return Err(format!("storagebits {storage_bits} is not 8, 16, 32 or 64"));
    }
    if real_bits == 0 || real_bits > storage_bits {
        return Err(format!(
            "realbits {real_bits} is not in 1..={storage_bits} (storagebits)"
        ));
    }
    if shift + real_bits > storage_bits {
        return Err(format!(
            "shift {shift} + realbits {real_bits} exceeds storagebits {storage_bits}"
        ));
    }
    if repeat == 0 {
        return Err("repeat is 0".to_string());
    }
    Ok(ScanType {
        endianness,
        signed,
        real_bits,
        storage_bits,
        repeat,
        shift,
    })
}

fn number(text: &str, what: &str) -> std::result::Result<u32, String> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("{what} `{text}` is not a decimal number"));
    }
    text.parse()
        .map_err(|_| format!("{what} `{text}` is out of range"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(text: &str) -> Result<ScanType> {
        ScanType::parse(text, Path::new("in_x_type"))
    }

    #[test]
    fn parses_the_documented_forms() {
        let t = p("le:s12/16>>4\n").unwrap();
        assert_eq!(
            t,
            ScanType {
                endianness: Endianness::Little,
                signed: true,
                real_bits: 12,
                storage_bits: 16,
                repeat: 1,
                shift: 4
            }
        );
        let t = p("be:u16/16X4>>0").unwrap();
        assert_eq!((t.repeat, t.element_bytes()), (4, 8));
        assert_eq!(t.to_string(), "be:u16/16X4>>0");
        assert_eq!(p("le:s64/64>>0").unwrap().to_string(), "le:s64/64>>0");
    }

    #[test]
    fn rejects_other_text() {
        for bad in [
            "",
            "xe:s16/16>>0",
            "le:f32/32>>0",
            "le:s16/16",
            "le:s16>>0",
            "le:s17/16>>0",
            "le:s12/16>>5",
            "le:s12/12>>0",
            "le:s16/16X0>>0",
            "le:s+1/16>>0",
            "s16/16>>0",
        ] {
            let err = p(bad).unwrap_err();
            assert!(matches!(err, DriverError::BadScanType { .. }), "{bad}");
        }
    }

    #[test]
    fn decode_shifts_masks_and_extends() {
        let t = p("le:s12/16>>4").unwrap();
        // 0xF9CA: data field 0xF9C (-100), low nibble 0xA is not data.
        assert_eq!(t.decode_value(&[0xCA, 0xF9]), -100);
        let t = p("be:u10/16>>2").unwrap();
        // 0xFFFF >> 2 = 0x3FFF, masked to 10 bits = 0x3FF.
        assert_eq!(t.decode_value(&[0xFF, 0xFF]), 1023);
        let t = p("be:s32/32>>0").unwrap();
        assert_eq!(t.decode_value(&[0xFF, 0xFF, 0xFF, 0xFE]), -2);
        let t = p("le:s64/64>>0").unwrap();
        assert_eq!(t.decode_value(&(-5i64).to_le_bytes()), -5);
    }

    #[test]
    fn encode_inverts_decode() {
        for text in ["le:s12/16>>4", "be:s32/32>>0", "le:u8/8>>0", "be:s24/32>>8"] {
            let t = p(text).unwrap();
            let lim = if t.signed {
                1i64 << (t.real_bits - 1)
            } else {
                0
            };
            for v in [-lim, -1, 0, 1, (1i64 << (t.real_bits - 1)) - 1] {
                if !t.fits(v) {
                    continue;
                }
                let mut buf = vec![0u8; t.value_bytes()];
                t.encode_value(v, &mut buf).unwrap();
                assert_eq!(t.decode_value(&buf), v, "{text} {v}");
            }
            let mut buf = vec![0u8; t.value_bytes()];
            assert!(t.encode_value(1i64 << t.real_bits, &mut buf).is_err());
        }
    }
}
