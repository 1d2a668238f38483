//! The estimate a restarted filter resumes from: the last one the old filter published,
//! kept by the launcher and handed over as a file (state and full covariance).

use crate::messages::EstimateMsg;
use dimu_core::state::{STATE_COUNT, StateMatrix, StateVector};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResumePoint {
    pub sample_index: u64,
    pub state: Vec<f64>,
    /// Row-major.
    pub covariance: Vec<f64>,
}

impl ResumePoint {
    pub fn from_estimate(e: &EstimateMsg) -> ResumePoint {
        ResumePoint {
            sample_index: e.sample_index,
            state: e.state.to_vec(),
            covariance: e.covariance.to_vec(),
        }
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(
            path,
            serde_json::to_string(self).map_err(std::io::Error::other)?,
        )
    }

    /// Reads and checks a resume file; the error names the file and what is wrong.
    pub fn read(path: &Path) -> Result<(u64, StateVector, StateMatrix), String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read resume file {}: {e}", path.display()))?;
        let point: ResumePoint = serde_json::from_str(&text)
            .map_err(|e| format!("resume file {} is malformed: {e}", path.display()))?;
        if point.state.len() != STATE_COUNT || point.covariance.len() != STATE_COUNT * STATE_COUNT {
            return Err(format!(
                "resume file {} holds {} states and {} covariance values, not {STATE_COUNT} and {}",
                path.display(),
                point.state.len(),
                point.covariance.len(),
                STATE_COUNT * STATE_COUNT
            ));
        }
        if point
            .state
            .iter()
            .chain(&point.covariance)
            .any(|v| !v.is_finite())
        {
            return Err(format!(
                "resume file {} holds non-finite values",
                path.display()
            ));
        }
        let p = StateMatrix::from_row_slice(&point.covariance);
        if p.cholesky().is_none() {
            return Err(format!(
                "resume file {}: the covariance is not positive definite",
                path.display()
            ));
        }
        Ok((
            point.sample_index,
            StateVector::from_column_slice(&point.state),
            p,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_rejects_damage() {
        let mut e = EstimateMsg {
            sample_index: 42,
            ..Default::default()
        };
        for i in 0..STATE_COUNT {
            e.state[i] = i as f64 * 1e-3;
            e.covariance[i * STATE_COUNT + i] = 1e-6;
        }
        let path = std::env::temp_dir().join(format!("dimu-resume-{}.json", std::process::id()));
        ResumePoint::from_estimate(&e).write(&path).unwrap();
        let (index, x, p) = ResumePoint::read(&path).unwrap();
        assert_eq!(index, 42);
        assert_eq!(x[5], 5e-3);
        assert_eq!(p[(3, 3)], 1e-6);
        std::fs::write(&path, "{\"sample_index\": 1, \"state\": [1.0]").unwrap();
        assert!(ResumePoint::read(&path).unwrap_err().contains("malformed"));
        std::fs::remove_file(&path).unwrap();
        assert!(
            ResumePoint::read(&path)
                .unwrap_err()
                .contains("cannot read")
        );
    }
}
