//! The overlapping Allan deviation of a gyro's rate record, and the two noise terms a
//! gyro's `[gyro]` section gives, fitted from it (IEEE Std 952-1997, annex C; the same
//! estimator as `allantools.oadev` with `data_type = "freq"`).
//!
//! The rates `w_k` (one per sample period `dt`) integrate to angles `theta_0 = 0`,
//! `theta_k = dt * (w_1 + ... + w_k)`; for a cluster of `m` samples, `tau = m dt`,
//!
//! ```text
//! sigma^2(tau) = sum_{k=0}^{N-2m} (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2 / (2 tau^2 (N+1-2m))
//! ```
//!
//! over the `N + 1` angles of `N` rates. Angle random walk is the slope -1/2 line,
//! `sigma(tau) = ARW / sqrt(tau)`, read at `tau` = 1 s; bias instability is the flat floor,
//! `sigma_min = 0.664 B` (flicker rate noise). Each point's 68 % interval comes from the
//! chi-square distribution with the equivalent degrees of freedom of overlapping estimates
//! of white rate noise (Howe, Allan and Barnes 1981: `edf = (3 (N' - 1) / (2m) - 2 (N' - 2) /
//! N') 4 m^2 / (4 m^2 + 5)`, `N'` the number of angles), the dominant noise at short taus.

use crate::analysis::chi_square::chi_square_quantile;

/// One tau of the overlapping Allan deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllanPoint {
    /// Cluster size, samples.
    pub cluster: usize,
    /// `cluster * dt`, s.
    pub tau_s: f64,
    /// The overlapping Allan deviation, in the unit of the rates.
    pub adev: f64,
    /// Second differences summed.
    pub terms: usize,
    /// Equivalent degrees of freedom (white rate noise).
    pub edf: f64,
    /// The 68 % interval of `adev`.
    pub low: f64,
    pub high: f64,
}

/// Cluster sizes 1, 2, 4, ... up to a quarter of the record (so that every point averages
/// at least half the record's second differences).
pub fn octave_clusters(samples: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut m = 1usize;
    while m * 4 <= samples {
        out.push(m);
        m *= 2;
    }
    out
}

/// The equivalent degrees of freedom of an overlapping estimate with `angles` angles and
/// cluster size `m`, for white rate noise.
pub fn white_rate_edf(angles: usize, m: usize) -> f64 {
    let n = angles as f64;
    let m = m as f64;
    ((3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * 4.0 * m * m / (4.0 * m * m + 5.0))
        .max(1.0)
}

/// The overlapping Allan deviation of `rates` (one per `dt_s`) at each of `clusters`
/// (a cluster with fewer than one second difference is left out).
pub fn overlapping_adev(rates: &[f64], dt_s: f64, clusters: &[usize]) -> Vec<AllanPoint> {
    let mut theta = Vec::with_capacity(rates.len() + 1);
    theta.push(0.0);
    let mut sum = 0.0;
    for w in rates {
        sum += w * dt_s;
        theta.push(sum);
    }
    let angles = theta.len();
    clusters
        .iter()
        .filter(|&&m| m > 0 && angles > 2 * m)
        .map(|&m| {
            let terms = angles - 2 * m;
            let s: f64 = (0..terms)
                .map(|k| {
                    let v = theta[k + 2 * m] - 2.0 * theta[k + m] + theta[k];
                    v * v
                })
                .sum();
            let tau_s = m as f64 * dt_s;
            let adev = (s / (2.0 * terms as f64)).sqrt() / tau_s;
            let edf = white_rate_edf(angles, m);
            AllanPoint {
                cluster: m,
                tau_s,
                adev,
                terms,
                edf,
                low: adev * (edf / chi_square_quantile(edf, 0.84)).sqrt(),
                high: adev * (edf / chi_square_quantile(edf, 0.16)).sqrt(),
            }
        })
        .collect()
}

/// The angle random walk fitted to the slope -1/2 part of the curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArwFit {
    /// `sigma(tau) sqrt(tau)`, in the rates' unit times sqrt(s) (rad/sqrt(s) for rad/s).
    pub coefficient: f64,
    /// The taus fitted, s: from the shortest to the last one still on the slope.
    pub tau_range_s: (f64, f64),
}

/// The slope between two points of the curve, in log-log.
fn slope(a: &AllanPoint, b: &AllanPoint) -> f64 {
    (b.adev / a.adev).ln() / (b.tau_s / a.tau_s).ln()
}

/// The ARW line fitted (in log-log, slope fixed at -1/2, each point weighted by its
/// degrees of freedom) to the points from the shortest tau on while the curve's slope stays
/// within 0.15 of -1/2 (the angle-random-walk region, before the bias floor).
pub fn fit_arw(points: &[AllanPoint]) -> Option<ArwFit> {
    let first = points.first()?;
    let mut last = 0;
    while last + 1 < points.len() && (slope(&points[last], &points[last + 1]) + 0.5).abs() < 0.15 {
        last += 1;
    }
    let fitted = &points[..=last];
    let (mut weighted, mut weights) = (0.0, 0.0);
    for p in fitted {
        let w = p.edf;
        weighted += w * (p.adev * p.tau_s.sqrt()).ln();
        weights += w;
    }
    Some(ArwFit {
        coefficient: (weighted / weights).exp(),
        tau_range_s: (first.tau_s, fitted[last].tau_s),
    })
}

/// The curve's floor: its lowest point, and whether the record reached it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasFloor {
    /// The lowest Allan deviation, in the rates' unit.
    pub min_adev: f64,
    /// Where, s.
    pub tau_s: f64,
    /// `min_adev / 0.664`: the bias instability (flicker floor, IEEE 952).
    pub bias_instability: f64,
    /// False when the lowest point is the longest tau: the curve still falls there, and
    /// the bias instability is below the value given (a longer record would show it).
    pub reached: bool,
}

/// The floor of `points`.
pub fn bias_floor(points: &[AllanPoint]) -> Option<BiasFloor> {
    let (i, p) = points
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.adev.total_cmp(&b.1.adev))?;
    Some(BiasFloor {
        min_adev: p.adev,
        tau_s: p.tau_s,
        bias_instability: p.adev / 0.664,
        reached: i + 1 < points.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// White rate noise of sigma s per sample at dt: ARW = s sqrt(dt), and the deviation at
    /// the cluster of one is s itself.
    #[test]
    fn white_rate_noise_gives_the_minus_half_slope_and_its_arw() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (sigma, dt) = (0.01, 1e-3);
        let normal = Normal::new(0.0, sigma).unwrap();
        let rates: Vec<f64> = (0..400_000).map(|_| normal.sample(&mut rng)).collect();
        let points = overlapping_adev(&rates, dt, &octave_clusters(rates.len()));
        assert_eq!(points.len(), 17);
        assert!(
            (points[0].adev / sigma - 1.0).abs() < 0.01,
            "{:?}",
            points[0]
        );
        let fit = fit_arw(&points).unwrap();
        let arw = sigma * dt.sqrt();
        assert!(
            (fit.coefficient / arw - 1.0).abs() < 0.01,
            "{fit:?} against {arw}"
        );
        for p in &points {
            assert!(p.low < p.adev && p.adev < p.high, "{p:?}");
        }
        // The interval holds the truth about as often as a 68 % interval should.
        let inside = points
            .iter()
            .filter(|p| (p.low..p.high).contains(&(arw / p.tau_s.sqrt())))
            .count();
        assert!(
            inside >= 9,
            "{inside} of {} intervals hold the truth",
            points.len()
        );
        let floor = bias_floor(&points).unwrap();
        assert!(!floor.reached, "white noise has no floor: {floor:?}");
    }

    /// A bias that steps halfway: the curve turns up, and its floor is found before the end.
    #[test]
    fn a_wandering_bias_makes_a_floor() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let normal = Normal::new(0.0, 0.01).unwrap();
        let rates: Vec<f64> = (0..200_000)
            .map(|k| normal.sample(&mut rng) + if k < 100_000 { 0.0 } else { 1e-3 })
            .collect();
        let points = overlapping_adev(&rates, 1e-3, &octave_clusters(rates.len()));
        let floor = bias_floor(&points).unwrap();
        assert!(floor.reached, "{floor:?}");
        assert!((floor.bias_instability - floor.min_adev / 0.664).abs() < 1e-18);
    }
}
