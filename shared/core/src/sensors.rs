//! Sensor error models: seeded draws of the gyro errors, gyro noise and bias drift, and the
//! encoder model with its constant, harmonic and random errors and quantisation.

use crate::frames::{Mat3, Vec3};
use crate::scenario::Scenario;
use crate::state::{GyroErrors, TriadErrors};
use crate::units::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Independent random streams of one seed, so that changing one noise level never changes
/// another draw.
#[derive(Debug, Clone, Copy)]
pub enum Stream {
    GyroErrors = 1,
    GyroNoise = 2,
    EncoderNoise = 3,
    /// Device faults' own randomness (noise bursts, spike signs), apart from the rest.
    DeviceFaults = 4,
}

pub fn rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream as u64);
    rng
}

pub fn normal(rng: &mut impl Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// Draws the 25 constant gyro errors from the scenario's one-sigma values.
pub fn draw_gyro_errors(s: &Scenario) -> GyroErrors {
    let mut rng = rng(s.run.seed, Stream::GyroErrors);
    let sf = ppm_to_ratio(s.gyro.scale_factor_ppm);
    let mis = mrad_to_rad(s.gyro.misalignment_mrad);
    let bias = deg_h_to_rad_s(s.gyro.bias_deg_h);
    let triad = |rng: &mut ChaCha8Rng| {
        let error_matrix = Mat3::from_fn(|r, c| if r == c { sf } else { mis } * normal(rng));
        let bias_rad_s = Vec3::from_fn(|_, _| bias * normal(rng));
        TriadErrors {
            error_matrix,
            bias_rad_s,
        }
    };
    let a = triad(&mut rng);
    let b = triad(&mut rng);
    let delta_rad = mrad_to_rad(s.mounting.delta_mrad) * normal(&mut rng);
    GyroErrors { a, b, delta_rad }
}

/// First-order Gauss-Markov bias drift, exact discretisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasDrift {
    pub decay: f64,
    pub drive_sigma_rad_s: f64,
}

impl BiasDrift {
    pub fn from_scenario(s: &Scenario) -> Option<BiasDrift> {
        let sigma = deg_h_to_rad_s(s.gyro.bias_instability_deg_h);
        if sigma == 0.0 {
            return None;
        }
        let decay = (-s.sample_period_s() / s.gyro.bias_correlation_time_s).exp();
        Some(BiasDrift {
            decay,
            drive_sigma_rad_s: sigma * (1.0 - decay * decay).sqrt(),
        })
    }

    pub fn step(&self, drift: &mut Vec3, rng: &mut impl Rng) {
        for i in 0..3 {
            drift[i] = self.decay * drift[i] + self.drive_sigma_rad_s * normal(rng);
        }
    }
}

/// Encoder: `phi_m = phi + dphi0 + sum a_h sin(h phi + theta_h) + noise`, quantised.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderModel {
    pub constant_error_rad: f64,
    /// (order, amplitude rad, phase rad)
    pub harmonics: Vec<(f64, f64, f64)>,
    pub noise_sigma_rad: f64,
    /// Quantisation step; None for an ideal encoder.
    pub lsb_rad: Option<f64>,
}

impl EncoderModel {
    /// Encoder A (index 0) or B (index 1) of the scenario.
    pub fn from_scenario(s: &Scenario, index: usize) -> EncoderModel {
        EncoderModel {
            constant_error_rad: arcsec_to_rad(s.encoder.constant_error_arcsec[index]),
            harmonics: s
                .encoder
                .harmonics
                .iter()
                .map(|h| {
                    (
                        h.order as f64,
                        arcsec_to_rad(h.amplitude_arcsec),
                        h.phase_deg * RAD_PER_DEG,
                    )
                })
                .collect(),
            noise_sigma_rad: arcsec_to_rad(s.encoder.noise_arcsec),
            lsb_rad: (s.encoder.resolution_bits > 0)
                .then(|| encoder_lsb_rad(s.encoder.resolution_bits)),
        }
    }

    /// The reading for the true angle `phi_rad`, with `unit_normal` the noise draw, rad.
    pub fn measure(&self, phi_rad: f64, unit_normal: f64) -> f64 {
        let (count, scale) = self.counts(phi_rad, unit_normal);
        count * scale
    }

    /// The same reading as the device delivers it: its count and the radians per count (an
    /// ideal encoder's count is the angle itself, at 1 rad per count).
    pub fn counts(&self, phi_rad: f64, unit_normal: f64) -> (f64, f64) {
        let harmonic: f64 = self
            .harmonics
            .iter()
            .map(|&(h, a, th)| a * (h * phi_rad + th).sin())
            .sum();
        let reading =
            phi_rad + self.constant_error_rad + harmonic + self.noise_sigma_rad * unit_normal;
        match self.lsb_rad {
            Some(lsb) => ((reading / lsb).round(), lsb),
            None => (reading, 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_and_scaled() {
        let s = Scenario::default();
        assert_eq!(draw_gyro_errors(&s), draw_gyro_errors(&s));
        let other = Scenario::load(None, &["run.seed=2".into()]).unwrap();
        assert_ne!(draw_gyro_errors(&s), draw_gyro_errors(&other));
        // Spread over many seeds matches the one-sigma values.
        let mut sum_sq = 0.0;
        let n = 400;
        for seed in 0..n {
            let s = Scenario::load(None, &[format!("run.seed={seed}")]).unwrap();
            sum_sq += draw_gyro_errors(&s).a.bias_rad_s.x.powi(2);
        }
        let sigma_deg_h = rad_s_to_deg_h((sum_sq / n as f64).sqrt());
        assert!((sigma_deg_h - 100.0).abs() < 12.0, "{sigma_deg_h}");
    }

    #[test]
    fn encoder_quantises_and_adds_constant() {
        let s = Scenario::load(
            None,
            &[
                "encoder.constant_error_arcsec=[36.0, 0.0]".into(),
                "encoder.resolution_bits=16".into(),
            ],
        )
        .unwrap();
        let enc = EncoderModel::from_scenario(&s, 0);
        let lsb = encoder_lsb_rad(16);
        let m = enc.measure(0.5, 0.0);
        assert!((m / lsb - (m / lsb).round()).abs() < 1e-9);
        assert!((m - 0.5 - arcsec_to_rad(36.0)).abs() <= lsb / 2.0 + 1e-15);
    }
}
