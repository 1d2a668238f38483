//! Chi-square quantiles for consistency bands.
//!
//! Wilson-Hilferty: `chi2_k(p) ~= k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3`, with `z_p` the normal
//! quantile (Acklam's rational approximation, relative error below 1.2e-9). For the band
//! limits used here (k >= 3, p = 0.025 or 0.975) the relative error is below 0.5 %, and
//! below 0.05 % for k >= 50.

/// Quantile of the standard normal distribution.
pub fn normal_quantile(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "probability {p} is not in (0, 1)");
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Quantile of the chi-square distribution with `dof` degrees of freedom.
pub fn chi_square_quantile(dof: f64, p: f64) -> f64 {
    let z = normal_quantile(p);
    let c = 2.0 / (9.0 * dof);
    dof * (1.0 - c + z * c.sqrt()).powi(3).max(0.0)
}

/// The two-sided 95 % band of the mean of `runs` independent chi-square(dof) values.
pub fn mean_band_95(dof: usize, runs: usize) -> (f64, f64) {
    let k = (dof * runs) as f64;
    (
        chi_square_quantile(k, 0.025) / runs as f64,
        chi_square_quantile(k, 0.975) / runs as f64,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_tables() {
        // Tabulated: chi2_3(0.975) = 9.348, chi2_100(0.025) = 74.22, chi2_100(0.975) = 129.56.
        assert!((chi_square_quantile(3.0, 0.975) - 9.348).abs() < 0.05);
        assert!((chi_square_quantile(100.0, 0.025) - 74.22).abs() < 0.05);
        assert!((chi_square_quantile(100.0, 0.975) - 129.56).abs() < 0.05);
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
    }

    #[test]
    fn model_md_band_for_27_states_and_50_runs() {
        let (lo, hi) = mean_band_95(27, 50);
        assert!(
            (lo - 25.0).abs() < 0.1 && (hi - 29.1).abs() < 0.1,
            "{lo} {hi}"
        );
    }
}
