//! A count's function: `countY/function`, one of `countY/function_available`
//! (sysfs-bus-counter; the kernel's `counter_function_str[]`).

/// How a count evaluates its signals.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CountFunction {
    /// `increase`.
    Increase,
    /// `decrease`.
    Decrease,
    /// `pulse-direction`.
    PulseDirection,
    /// `quadrature x1 a`.
    QuadratureX1A,
    /// `quadrature x1 b`.
    QuadratureX1B,
    /// `quadrature x2 a`.
    QuadratureX2A,
    /// `quadrature x2 b`.
    QuadratureX2B,
    /// `quadrature x4`: every edge of both signals, four counts per line.
    QuadratureX4,
    /// Any other text the driver reports.
    Other(String),
}

const NAMES: [(&str, CountFunction); 8] = [
    ("increase", CountFunction::Increase),
    ("decrease", CountFunction::Decrease),
    ("pulse-direction", CountFunction::PulseDirection),
    ("quadrature x1 a", CountFunction::QuadratureX1A),
    ("quadrature x1 b", CountFunction::QuadratureX1B),
    ("quadrature x2 a", CountFunction::QuadratureX2A),
    ("quadrature x2 b", CountFunction::QuadratureX2B),
    ("quadrature x4", CountFunction::QuadratureX4),
];

impl CountFunction {
    /// The function of the sysfs text (trimmed).
    pub fn parse(text: &str) -> CountFunction {
        let text = text.trim();
        NAMES
            .iter()
            .find(|(n, _)| *n == text)
            .map(|(_, f)| f.clone())
            .unwrap_or_else(|| CountFunction::Other(text.to_string()))
    }

    /// The sysfs text.
    pub fn as_str(&self) -> &str {
        match self {
            CountFunction::Other(s) => s,
            known => NAMES
                .iter()
                .find(|(_, f)| f == known)
                .map(|(n, _)| *n)
                .unwrap_or(""),
        }
    }

    /// Counts per encoder line (quadrature cycle) for the quadrature functions.
    pub fn counts_per_line(&self) -> Option<u32> {
        match self {
            CountFunction::QuadratureX1A | CountFunction::QuadratureX1B => Some(1),
            CountFunction::QuadratureX2A | CountFunction::QuadratureX2B => Some(2),
            CountFunction::QuadratureX4 => Some(4),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_round_trip() {
        for (n, f) in NAMES.iter() {
            assert_eq!(&CountFunction::parse(n), f);
            assert_eq!(f.as_str(), *n);
        }
        assert_eq!(
            CountFunction::parse("quadrature x4\n").counts_per_line(),
            Some(4)
        );
        let other = CountFunction::parse("frobnicate");
        assert_eq!(other.as_str(), "frobnicate");
    }
}
