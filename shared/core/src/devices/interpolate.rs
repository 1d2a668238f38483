//! Interpolation of sampled quantities at an instant between samples.

/// The cubic through four points `(t[i], v[i])` (distinct instants, in order), at `at`:
/// Lagrange's form. At one of the instants it returns that point's value exactly.
pub fn cubic(t: [f64; 4], v: [f64; 4], at: f64) -> f64 {
    let mut sum = 0.0;
    for i in 0..4 {
        let mut weight = 1.0;
        for j in 0..4 {
            if j != i {
                weight *= (at - t[j]) / (t[i] - t[j]);
            }
        }
        sum += weight * v[i];
    }
    sum
}

/// The line through `(t0, v0)` and `(t1, v1)` at `at`, and the interpolated value's noise
/// variance in units of one point's: `(1 - f)^2 + f^2` at fraction `f`, from 1 at either
/// point down to 1/2 halfway.
pub fn linear(t0: f64, v0: f64, t1: f64, v1: f64, at: f64) -> (f64, f64) {
    let f = (at - t0) / (t1 - t0);
    (v0 + f * (v1 - v0), (1.0 - f) * (1.0 - f) + f * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cubic_is_reproduced_and_knots_are_exact() {
        let p = |t: f64| 0.3 - 1.2 * t + 0.7 * t * t + 2.5 * t * t * t;
        let t = [0.0, 0.9e-3, 2.1e-3, 3.0e-3];
        let v = t.map(p);
        for at in [0.5e-3, 1.0e-3, 1.7e-3, 2.9e-3] {
            assert!((cubic(t, v, at) - p(at)).abs() < 1e-15);
        }
        assert_eq!(cubic(t, v, t[2]), v[2]);
    }

    #[test]
    fn linear_interpolation_and_its_noise_gain() {
        let (v, gain) = linear(1.0, 10.0, 2.0, 20.0, 1.25);
        assert_eq!(v, 12.5);
        assert_eq!(gain, 0.625);
        assert_eq!(linear(1.0, 10.0, 2.0, 20.0, 1.0), (10.0, 1.0));
    }
}
