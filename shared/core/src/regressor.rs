//! A regressor for the measurement matrix that holds none of the current sample's noise.
//!
//! `F` multiplies the error terms by the gyro rates (model.md section 4). Built from the
//! *measured* current rate, it carries the very noise of the measurement it explains: an
//! errors-in-variables bias that grows with the sample rate (thousands of ppm of false
//! scale factor at 1 kHz). Here the current rate is predicted by a straight-line fit to the
//! previous `window` samples, extrapolated one sample ahead: independent of the current
//! noise, unbiased for rates that change linearly over the window, and with a noise variance
//! of about `4 sigma^2 / window`.

use crate::frames::Vec3;

/// Fixed-capacity history of one triad's samples; no allocation after construction.
#[derive(Debug, Clone)]
pub struct RatePredictor {
    history: Box<[Vec3]>,
    /// Index where the next sample goes.
    head: usize,
    len: usize,
    full_weights: Box<[f64]>,
}

impl RatePredictor {
    pub fn new(window: usize) -> RatePredictor {
        assert!(window >= 2, "a line fit needs at least two samples");
        let mut full_weights = vec![0.0; window].into_boxed_slice();
        line_extrapolation_weights(&mut full_weights);
        RatePredictor {
            history: vec![Vec3::zeros(); window].into_boxed_slice(),
            head: 0,
            len: 0,
            full_weights,
        }
    }

    /// Forgets the history (after a gap in the data).
    pub fn reset(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The predicted rate of the sample that is about to be pushed; `current` is used only
    /// while there is no history yet.
    pub fn predict(&self, current: &Vec3) -> Vec3 {
        let capacity = self.history.len();
        match self.len {
            0 => *current,
            1 => self.history[(self.head + capacity - 1) % capacity],
            n if n == capacity => self.weighted_sum(&self.full_weights),
            // Short fits happen only in the first samples of a run.
            n => (0..n)
                .map(|i| self.oldest(i, n) * line_extrapolation_weight(i, n))
                .sum(),
        }
    }

    /// The i-th oldest of the last n samples.
    fn oldest(&self, i: usize, n: usize) -> Vec3 {
        let capacity = self.history.len();
        self.history[(self.head + capacity - n + i) % capacity]
    }

    fn weighted_sum(&self, weights: &[f64]) -> Vec3 {
        let n = weights.len();
        let mut sum = Vec3::zeros();
        for (i, w) in weights.iter().enumerate() {
            sum += self.oldest(i, n) * *w;
        }
        sum
    }

    pub fn push(&mut self, sample: &Vec3) {
        let capacity = self.history.len();
        self.history[self.head] = *sample;
        self.head = (self.head + 1) % capacity;
        self.len = (self.len + 1).min(capacity);
    }
}

/// Weights `w_i` so that `sum w_i y_i` is the least-squares line through `(i, y_i)`,
/// `i = 0..n`, evaluated at `x = n`.
fn line_extrapolation_weights(weights: &mut [f64]) {
    let n = weights.len();
    for (i, w) in weights.iter_mut().enumerate() {
        *w = line_extrapolation_weight(i, n);
    }
}

fn line_extrapolation_weight(i: usize, n: usize) -> f64 {
    let n = n as f64;
    let mean_x = (n - 1.0) / 2.0;
    let sxx = n * (n * n - 1.0) / 12.0;
    1.0 / n + (n - mean_x) * (i as f64 - mean_x) / sxx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrapolates_a_line_exactly() {
        let mut p = RatePredictor::new(16);
        for k in 0..40 {
            let y = Vec3::new(0.1 * k as f64, -0.02 * k as f64 + 1.0, 3.0);
            if k >= 2 {
                let expected = y;
                assert!(
                    (p.predict(&Vec3::repeat(99.0)) - expected).norm() < 1e-12,
                    "k={k}"
                );
            }
            p.push(&y);
        }
    }

    #[test]
    fn ignores_the_current_sample() {
        let mut p = RatePredictor::new(8);
        for _ in 0..8 {
            p.push(&Vec3::repeat(1.0));
        }
        assert!((p.predict(&Vec3::repeat(1e6)) - Vec3::repeat(1.0)).norm() < 1e-12);
    }

    #[test]
    fn weights_sum_to_one() {
        let mut w = [0.0; 64];
        line_extrapolation_weights(&mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // Variance of the extrapolation: sum of squares is (1/n + 3/n approx) for large n.
        let var: f64 = w.iter().map(|x| x * x).sum();
        assert!((var * 64.0 - 4.0).abs() < 0.2, "{var}");
    }
}
