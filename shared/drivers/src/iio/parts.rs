//! The scale of a gyro's scan value, exactly.
//!
//! The kernel prints `in_<type>_scale` from the driver's integers: the ADIS16475 family as
//! `IIO_VAL_FRACTIONAL` (1 / IIO_RAD_TO_DEGREE(sensitivity << 16)) or
//! `IIO_VAL_FRACTIONAL_LOG2` (IIO_DEGREE_TO_RAD(range) / 2^31), both truncated to nine
//! decimals, bmg160 as `IIO_VAL_INT_PLUS_MICRO` of its own rounded table. For a value near
//! 1e-8 nine decimals are two significant digits: the ADIS16470's rate scale reads
//! `0.000000026` for 2.6632e-8 (23 700 ppm low, against a 1000 ppm scale-factor prior), the
//! ADIS16477-1's delta angle `0.000000002` for 2.9258e-9 (31.6 % low).
//!
//! So the scale is taken, in order, from the scenario's `scale_override_deg_per_lsb`, from
//! [`PARTS`] (the datasheet's sensitivity for the range the kernel's text identifies), or
//! from the kernel's text where that text is exact to [`KERNEL_TEXT_TOLERANCE_PPM`]; any
//! other case is refused with what to write in the scenario.

/// The most a kernel `_scale` text may be off (its last digit's worth, relative to its
/// value) to be used as it is: a hundredth of a MEMS gyro's scale-factor prior.
pub const KERNEL_TEXT_TOLERANCE_PPM: f64 = 10.0;

/// One row of the parts table: a part's datasheet sensitivity for one channel type, at
/// the range whose `_scale` text the kernel prints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartScale {
    /// The device's `name` as its driver sets it.
    pub part: &'static str,
    /// `anglvel` or `deltaangl`.
    pub channel_type: &'static str,
    /// The kernel's `in_<type>_scale` text at this range.
    pub kernel_text: &'static str,
    /// Degrees ((deg/s) for a rate) per LSB of the scan's value, from the datasheet.
    pub deg_per_lsb: f64,
    /// The datasheet's words for it.
    pub datasheet: &'static str,
}

/// Sensitivity `lsb_per_deg_s_16bit` of a 16-bit rate register, read as the 32-bit scan
/// value (the high word and the low word): (deg/s) per LSB.
const fn rate_32bit(lsb_per_deg_s_16bit: f64) -> f64 {
    1.0 / (lsb_per_deg_s_16bit * 65536.0)
}

/// A 32-bit delta-angle register of range +-`range_deg`: deg per LSB.
const fn delta_32bit(range_deg: f64) -> f64 {
    range_deg / 2_147_483_648.0
}

/// The supported parts (drivers/iio/imu/adis16475.c, drivers/iio/gyro/bmg160_core.c, and
/// their datasheets).
pub const PARTS: &[PartScale] = &[
    PartScale {
        part: "adis16470",
        channel_type: "anglvel",
        kernel_text: "0.000000026",
        deg_per_lsb: rate_32bit(10.0),
        datasheet: "ADIS16470: +-2000 deg/s, 10 LSB/(deg/s) at 16 bits",
    },
    PartScale {
        part: "adis16477-1",
        channel_type: "anglvel",
        kernel_text: "0.000000001",
        deg_per_lsb: rate_32bit(160.0),
        datasheet: "ADIS16477-1: +-125 deg/s, 160 LSB/(deg/s) at 16 bits",
    },
    PartScale {
        part: "adis16477-1",
        channel_type: "deltaangl",
        kernel_text: "0.000000002",
        deg_per_lsb: delta_32bit(360.0),
        datasheet: "ADIS16477-1: delta angle +-360 deg over 32 bits",
    },
    PartScale {
        part: "adis16477-2",
        channel_type: "anglvel",
        kernel_text: "0.000000006",
        deg_per_lsb: rate_32bit(40.0),
        datasheet: "ADIS16477-2: +-500 deg/s, 40 LSB/(deg/s) at 16 bits",
    },
    PartScale {
        part: "adis16477-2",
        channel_type: "deltaangl",
        kernel_text: "0.000000006",
        deg_per_lsb: delta_32bit(720.0),
        datasheet: "ADIS16477-2: delta angle +-720 deg over 32 bits",
    },
    PartScale {
        part: "adis16477-3",
        channel_type: "anglvel",
        kernel_text: "0.000000026",
        deg_per_lsb: rate_32bit(10.0),
        datasheet: "ADIS16477-3: +-2000 deg/s, 10 LSB/(deg/s) at 16 bits",
    },
    PartScale {
        part: "adis16477-3",
        channel_type: "deltaangl",
        kernel_text: "0.000000017",
        deg_per_lsb: delta_32bit(2160.0),
        datasheet: "ADIS16477-3: delta angle +-2160 deg over 32 bits",
    },
    PartScale {
        part: "bmi088_gyro",
        channel_type: "anglvel",
        kernel_text: "0.001065",
        deg_per_lsb: 1.0 / 16.384,
        datasheet: "BMI088 gyro: +-2000 deg/s, 16.384 LSB/(deg/s)",
    },
    PartScale {
        part: "bmi088_gyro",
        channel_type: "anglvel",
        kernel_text: "0.000532",
        deg_per_lsb: 1.0 / 32.768,
        datasheet: "BMI088 gyro: +-1000 deg/s, 32.768 LSB/(deg/s)",
    },
    PartScale {
        part: "bmi088_gyro",
        channel_type: "anglvel",
        kernel_text: "0.000266",
        deg_per_lsb: 1.0 / 65.536,
        datasheet: "BMI088 gyro: +-500 deg/s, 65.536 LSB/(deg/s) (the driver's default range)",
    },
    PartScale {
        part: "bmi088_gyro",
        channel_type: "anglvel",
        kernel_text: "0.000133",
        deg_per_lsb: 1.0 / 131.072,
        datasheet: "BMI088 gyro: +-250 deg/s, 131.072 LSB/(deg/s)",
    },
    PartScale {
        part: "bmi088_gyro",
        channel_type: "anglvel",
        kernel_text: "0.000066",
        deg_per_lsb: 1.0 / 262.144,
        datasheet: "BMI088 gyro: +-125 deg/s, 262.144 LSB/(deg/s)",
    },
];

/// The parts-table row for `part`'s `channel_type` at the range `kernel_text` names.
pub fn part_scale(part: &str, channel_type: &str, kernel_text: &str) -> Option<&'static PartScale> {
    PARTS
        .iter()
        .find(|p| p.part == part && p.channel_type == channel_type && p.kernel_text == kernel_text)
}

/// Where the scale used came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ScaleSource {
    /// The scenario's `scale_override_deg_per_lsb`.
    Override,
    /// The parts table's row (its datasheet words).
    PartsTable(&'static str),
    /// The kernel's `_scale` text, exact to [`KERNEL_TEXT_TOLERANCE_PPM`].
    Kernel,
}

/// The scale a channel's values are multiplied by, with what the kernel said.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedScale {
    /// SI units (rad/s or rad) per LSB, used.
    pub si_per_lsb: f64,
    /// Where it came from.
    pub source: ScaleSource,
    /// The kernel's `_scale` text.
    pub kernel_text: String,
}

impl ResolvedScale {
    /// How far the kernel's text is from the scale used, ppm (negative: the text is low).
    pub fn kernel_difference_ppm(&self) -> f64 {
        match self.kernel_text.parse::<f64>() {
            Ok(k) => (k / self.si_per_lsb - 1.0) * 1e6,
            Err(_) => f64::NAN,
        }
    }

    /// One line for the run's report: the value used, its source, the kernel's text and
    /// the difference.
    pub fn describe(&self) -> String {
        let source = match &self.source {
            ScaleSource::Override => "the scenario's scale_override_deg_per_lsb".to_string(),
            ScaleSource::PartsTable(words) => format!("the parts table ({words})"),
            ScaleSource::Kernel => "the driver's _scale".to_string(),
        };
        format!(
            "{:.6e} per LSB from {source}; the driver's _scale `{}` is {:+.0} ppm from it",
            self.si_per_lsb,
            self.kernel_text,
            self.kernel_difference_ppm()
        )
    }
}

/// Why no exact scale could be had.
#[derive(Debug, Clone, PartialEq)]
pub struct InexactScale {
    /// The kernel's text.
    pub kernel_text: String,
    /// Its last digit relative to its value, ppm.
    pub uncertainty_ppm: f64,
}

/// The relative worth of the last printed digit of `text`, ppm (infinite for a zero or
/// unparsable value).
pub fn text_uncertainty_ppm(text: &str) -> f64 {
    let Ok(value) = text.parse::<f64>() else {
        return f64::INFINITY;
    };
    let decimals = text.split_once('.').map_or(0, |(_, d)| d.len());
    let quantum = 10f64.powi(-(decimals as i32));
    if value == 0.0 {
        f64::INFINITY
    } else {
        quantum / value.abs() * 1e6
    }
}

/// The scale of `part`'s `channel_type` channels: the override (deg per LSB), the parts
/// table, or the kernel's text where it is exact.
pub fn resolve_scale(
    part: &str,
    channel_type: &str,
    kernel_text: &str,
    override_deg_per_lsb: Option<f64>,
) -> Result<ResolvedScale, InexactScale> {
    let resolved = |deg_per_lsb: f64, source| ResolvedScale {
        si_per_lsb: deg_per_lsb.to_radians(),
        source,
        kernel_text: kernel_text.to_string(),
    };
    if let Some(deg) = override_deg_per_lsb {
        return Ok(resolved(deg, ScaleSource::Override));
    }
    if let Some(row) = part_scale(part, channel_type, kernel_text) {
        return Ok(resolved(
            row.deg_per_lsb,
            ScaleSource::PartsTable(row.datasheet),
        ));
    }
    let uncertainty_ppm = text_uncertainty_ppm(kernel_text);
    match kernel_text.parse::<f64>() {
        Ok(v) if uncertainty_ppm <= KERNEL_TEXT_TOLERANCE_PPM && v.is_finite() => {
            Ok(ResolvedScale {
                si_per_lsb: v,
                source: ScaleSource::Kernel,
                kernel_text: kernel_text.to_string(),
            })
        }
        _ => Err(InexactScale {
            kernel_text: kernel_text.to_string(),
            uncertainty_ppm,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The kernel's integer arithmetic (include/linux/iio/iio.h) and printing
    /// (`iio_format_value`), to check the table's texts against what a kernel prints.
    fn rad_to_degree(x: u64) -> u64 {
        (x * 18_000_000 + 314_159 / 2) / 314_159
    }
    fn degree_to_rad(x: u64) -> u64 {
        (x * 314_159 + 9_000_000) / 18_000_000
    }
    fn fractional(a: u64, b: u64) -> String {
        let t = a * 1_000_000_000 / b;
        format!("{}.{:09}", t / 1_000_000_000, t % 1_000_000_000)
    }
    fn fractional_log2(a: u64, shift: u32) -> String {
        let t = (a * 1_000_000_000) >> shift;
        format!("{}.{:09}", t / 1_000_000_000, t % 1_000_000_000)
    }

    #[test]
    fn the_tables_texts_are_what_the_adis16475_driver_prints() {
        for (part, sensitivity, range) in [
            ("adis16470", 10, 2160),
            ("adis16477-1", 160, 360),
            ("adis16477-2", 40, 720),
            ("adis16477-3", 10, 2160),
        ] {
            let rate = fractional(1, rad_to_degree(sensitivity << 16));
            let row = part_scale(part, "anglvel", &rate).expect(part);
            assert_eq!(row.deg_per_lsb, 1.0 / ((sensitivity << 16) as f64));
            let delta = fractional_log2(degree_to_rad(range), 31);
            if part != "adis16470" {
                let row = part_scale(part, "deltaangl", &delta).expect(part);
                assert_eq!(row.deg_per_lsb, range as f64 / 2f64.powi(31));
            }
        }
    }

    /// Issue 25's acceptance: the ADIS16470's rate scale within 1 ppm of the datasheet's
    /// 0.1 (deg/s)/LSB at 16 bits, where the kernel's text is 2.37 % low.
    #[test]
    fn the_adis16470_rate_scale_is_the_datasheets() {
        let s = resolve_scale("adis16470", "anglvel", "0.000000026", None).unwrap();
        let datasheet = 0.1 / 65536.0 * PI / 180.0;
        assert!((s.si_per_lsb / datasheet - 1.0).abs() < 1e-6, "{s:?}");
        let ppm = s.kernel_difference_ppm();
        assert!((-23_800.0..-23_600.0).contains(&ppm), "{ppm}");
        assert!(s.describe().contains("10 LSB/(deg/s)"), "{}", s.describe());
    }

    #[test]
    fn an_override_wins_and_an_inexact_unknown_text_is_refused() {
        let s = resolve_scale("adis16470", "anglvel", "0.000000026", Some(1e-6)).unwrap();
        assert_eq!(s.source, ScaleSource::Override);
        assert!((s.si_per_lsb - 1e-6 * PI / 180.0).abs() < 1e-20);
        let e = resolve_scale("mystery", "anglvel", "0.000000026", None).unwrap_err();
        assert!(e.uncertainty_ppm > 30_000.0, "{e:?}");
        // A text with enough digits is used as it is.
        let s = resolve_scale("mystery", "anglvel", "0.000266316109", None).unwrap();
        assert_eq!(s.source, ScaleSource::Kernel);
        assert_eq!(s.si_per_lsb, 0.000266316109);
        // bmg160's default range: its own table's 266 urad/s, 1200 ppm off the datasheet.
        let s = resolve_scale("bmi088_gyro", "anglvel", "0.000266", None).unwrap();
        assert!((s.kernel_difference_ppm() + 1186.0).abs() < 5.0, "{s:?}");
    }
}
