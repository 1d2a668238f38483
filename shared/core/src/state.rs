//! The 27-state vector, its blocks, and the names and display units of every state.
//!
//! `x = [phi_A, phi_B, cs(C_A), eps_A, cs(C_B), eps_B, delta]` (paper, equations 6-7), where
//! `cs()` stacks a matrix's columns and `C = dK + (C_p^s - E)`: scale factors on the diagonal,
//! misalignments off it. Reports show the paper's misalignment angles (alpha for A, beta for
//! B), so an off-diagonal element is shown with the sign the paper's matrix gives it.

use crate::frames::{Mat3, Vec3};
use crate::units::{RAD_PER_MRAD, RAD_S_PER_DEG_H};
use nalgebra::{SMatrix, SVector};

pub const STATE_COUNT: usize = 27;
pub const ERROR_STATE_COUNT: usize = 25;
pub const MEASUREMENT_COUNT: usize = 3;

pub type StateVector = SVector<f64, STATE_COUNT>;
pub type StateMatrix = SMatrix<f64, STATE_COUNT, STATE_COUNT>;
pub type ErrorVector = SVector<f64, ERROR_STATE_COUNT>;

pub const PHI_A: usize = 0;
pub const PHI_B: usize = 1;
pub const C_A: usize = 2;
pub const EPS_A: usize = 11;
pub const C_B: usize = 14;
pub const EPS_B: usize = 23;
pub const DELTA: usize = 26;

/// A contiguous group of states, for per-block NEES and for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block {
    pub name: &'static str,
    pub start: usize,
    pub len: usize,
}

pub const BLOCKS: [Block; 6] = [
    Block {
        name: "platform_angles",
        start: PHI_A,
        len: 2,
    },
    Block {
        name: "c_a",
        start: C_A,
        len: 9,
    },
    Block {
        name: "bias_a",
        start: EPS_A,
        len: 3,
    },
    Block {
        name: "c_b",
        start: C_B,
        len: 9,
    },
    Block {
        name: "bias_b",
        start: EPS_B,
        len: 3,
    },
    Block {
        name: "delta",
        start: DELTA,
        len: 1,
    },
];

/// Name (with its unit) and the factor from the state's SI value to the displayed value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateInfo {
    pub name: &'static str,
    /// Display unit, the same as the name's suffix.
    pub unit: &'static str,
    pub to_display: f64,
}

const PPM: f64 = 1e6;
const MRAD: f64 = 1.0 / RAD_PER_MRAD;
const DEG_H: f64 = 1.0 / RAD_S_PER_DEG_H;

const fn info(name: &'static str, to_display: f64) -> StateInfo {
    let unit = if to_display == PPM {
        "ppm"
    } else if to_display == MRAD || to_display == -MRAD {
        "mrad"
    } else if to_display == DEG_H {
        "deg/h"
    } else {
        "rad"
    };
    StateInfo {
        name,
        unit,
        to_display,
    }
}

/// Every state in order. The misalignment names follow the paper: `mis_a_xz` is
/// `alpha_x^z`, the angle of sensor axis x about platform axis z, which sits at C(1,2)
/// with a plus sign; `alpha_y^z` sits at C(2,1) with a minus sign, and so on.
pub const STATES: [StateInfo; STATE_COUNT] = [
    info("phi_a_rad", 1.0),
    info("phi_b_rad", 1.0),
    // cs(C_A): C11, C21, C31, C12, C22, C32, C13, C23, C33
    info("sf_a_x_ppm", PPM),
    info("mis_a_yz_mrad", -MRAD),
    info("mis_a_zy_mrad", MRAD),
    info("mis_a_xz_mrad", MRAD),
    info("sf_a_y_ppm", PPM),
    info("mis_a_zx_mrad", -MRAD),
    info("mis_a_xy_mrad", -MRAD),
    info("mis_a_yx_mrad", MRAD),
    info("sf_a_z_ppm", PPM),
    info("bias_a_x_deg_h", DEG_H),
    info("bias_a_y_deg_h", DEG_H),
    info("bias_a_z_deg_h", DEG_H),
    info("sf_b_x_ppm", PPM),
    info("mis_b_yz_mrad", -MRAD),
    info("mis_b_zy_mrad", MRAD),
    info("mis_b_xz_mrad", MRAD),
    info("sf_b_y_ppm", PPM),
    info("mis_b_zx_mrad", -MRAD),
    info("mis_b_xy_mrad", -MRAD),
    info("mis_b_yx_mrad", MRAD),
    info("sf_b_z_ppm", PPM),
    info("bias_b_x_deg_h", DEG_H),
    info("bias_b_y_deg_h", DEG_H),
    info("bias_b_z_deg_h", DEG_H),
    info("delta_mrad", MRAD),
];

/// Index of a state by its name, for tests and reports.
pub fn state_index(name: &str) -> Option<usize> {
    STATES.iter().position(|s| s.name == name)
}

/// The gyro errors of one triad in the filter's parametrisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriadErrors {
    /// `C = dK + (C_p^s - E)`: scale factors on the diagonal, misalignments off it.
    pub error_matrix: Mat3,
    /// Bias `eps`, rad/s.
    pub bias_rad_s: Vec3,
}

impl TriadErrors {
    pub const ZERO: TriadErrors = TriadErrors {
        error_matrix: Mat3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        bias_rad_s: Vec3::new(0.0, 0.0, 0.0),
    };

    /// Scale-factor errors (the diagonal), dimensionless.
    pub fn scale_factor(&self) -> Vec3 {
        self.error_matrix.diagonal()
    }

    /// The sensor's transfer matrix from platform rate to reading: `(E + dK) C_p^s`
    /// (equation 1, no linearisation).
    pub fn transfer_matrix(&self) -> Mat3 {
        let mut misalignment = self.error_matrix;
        misalignment.set_diagonal(&Vec3::zeros());
        Mat3::from_diagonal(&(Vec3::repeat(1.0) + self.scale_factor()))
            * (Mat3::identity() + misalignment)
    }

    /// Inverts the sensor model exactly: the platform rate that gives `reading`,
    /// `(E + M)^-1 (E + dK)^-1 (J - eps)`. None if the transfer matrix is singular.
    pub fn compensate(&self, reading: &Vec3) -> Option<Vec3> {
        self.transfer_matrix()
            .lu()
            .solve(&(reading - self.bias_rad_s))
    }
}

/// All 25 constant gyro error terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroErrors {
    pub a: TriadErrors,
    pub b: TriadErrors,
    /// Mounting angle delta between the platforms' axes, rad.
    pub delta_rad: f64,
}

impl GyroErrors {
    pub const ZERO: GyroErrors = GyroErrors {
        a: TriadErrors::ZERO,
        b: TriadErrors::ZERO,
        delta_rad: 0.0,
    };

    /// The 25 error states in the filter's order.
    pub fn to_error_vector(&self) -> ErrorVector {
        let mut x = ErrorVector::zeros();
        x.fixed_rows_mut::<9>(0)
            .copy_from_slice(self.a.error_matrix.as_slice());
        x.fixed_rows_mut::<3>(9).copy_from(&self.a.bias_rad_s);
        x.fixed_rows_mut::<9>(12)
            .copy_from_slice(self.b.error_matrix.as_slice());
        x.fixed_rows_mut::<3>(21).copy_from(&self.b.bias_rad_s);
        x[24] = self.delta_rad;
        x
    }

    /// Reads the 25 error terms out of a full state vector.
    pub fn from_state(x: &StateVector) -> GyroErrors {
        let triad = |c: usize, e: usize| TriadErrors {
            error_matrix: Mat3::from_column_slice(x.fixed_rows::<9>(c).as_slice()),
            bias_rad_s: x.fixed_rows::<3>(e).into_owned(),
        };
        GyroErrors {
            a: triad(C_A, EPS_A),
            b: triad(C_B, EPS_B),
            delta_rad: x[DELTA],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_blocks_cover_the_state() {
        for (i, s) in STATES.iter().enumerate() {
            assert_eq!(state_index(s.name), Some(i));
        }
        let covered: usize = BLOCKS.iter().map(|b| b.len).sum();
        assert_eq!(covered, STATE_COUNT);
        for pair in BLOCKS.windows(2) {
            assert_eq!(pair[0].start + pair[0].len, pair[1].start);
        }
    }

    #[test]
    fn column_stacking_matches_the_names() {
        // C(1,2) = alpha_x^z, C(1,3) = -alpha_x^y (paper's C_pA^sA).
        let mut c = Mat3::zeros();
        c[(0, 1)] = 1e-3;
        c[(0, 2)] = -2e-3;
        let errors = GyroErrors {
            a: TriadErrors {
                error_matrix: c,
                bias_rad_s: Vec3::zeros(),
            },
            ..GyroErrors::ZERO
        };
        let mut x = StateVector::zeros();
        x.fixed_rows_mut::<25>(2)
            .copy_from(&errors.to_error_vector());
        let xz = state_index("mis_a_xz_mrad").unwrap();
        let xy = state_index("mis_a_xy_mrad").unwrap();
        assert!((x[xz] * STATES[xz].to_display - 1.0).abs() < 1e-12);
        assert!((x[xy] * STATES[xy].to_display - 2.0).abs() < 1e-12);
        assert_eq!(GyroErrors::from_state(&x), errors);
    }

    #[test]
    fn compensation_inverts_the_transfer() {
        let mut c = Mat3::new(
            1e-3, 2e-3, -1e-3, -0.5e-3, -2e-3, 1e-3, 0.3e-3, 0.7e-3, 3e-3,
        );
        c[(1, 1)] = -1e-3;
        let triad = TriadErrors {
            error_matrix: c,
            bias_rad_s: Vec3::new(1e-4, -2e-4, 3e-4),
        };
        let rate = Vec3::new(0.3, -0.7, 0.2);
        let reading = triad.transfer_matrix() * rate + triad.bias_rad_s;
        assert!((triad.compensate(&reading).unwrap() - rate).norm() < 1e-15);
    }
}
