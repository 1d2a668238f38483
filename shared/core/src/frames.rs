//! Frames and rotation matrices of the two platforms (model.md section 2).
//!
//! Notation: `C_x^y` transforms a vector's coordinates from frame x to frame y. Body frame
//! b: x to the right wing, y forward, z up. Platform A turns about body y, platform B about
//! the x axis of a frame turned by the mounting angle delta about body z.

use nalgebra::{Matrix3, Vector3};

pub type Mat3 = Matrix3<f64>;
pub type Vec3 = Vector3<f64>;

/// `C_b^pA(phi)`: body to platform A, a turn by `phi` about y.
pub fn body_to_platform_a(phi_rad: f64) -> Mat3 {
    let (s, c) = phi_rad.sin_cos();
    Mat3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}

/// `d C_b^pA / d phi`.
pub fn body_to_platform_a_derivative(phi_rad: f64) -> Mat3 {
    let (s, c) = phi_rad.sin_cos();
    Mat3::new(-s, 0.0, -c, 0.0, 0.0, 0.0, c, 0.0, -s)
}

/// `R_x(phi)`: a turn by `phi` about x (platform B relative to the delta-turned frame).
pub fn rotation_x(phi_rad: f64) -> Mat3 {
    let (s, c) = phi_rad.sin_cos();
    Mat3::new(1.0, 0.0, 0.0, 0.0, c, s, 0.0, -s, c)
}

/// `d R_x / d phi`.
pub fn rotation_x_derivative(phi_rad: f64) -> Mat3 {
    let (s, c) = phi_rad.sin_cos();
    Mat3::new(0.0, 0.0, 0.0, 0.0, -s, c, 0.0, -c, -s)
}

/// `C_delta`: the mounting of platform B's axis, a turn by `delta` about z.
pub fn mounting_delta(delta_rad: f64) -> Mat3 {
    let (s, c) = delta_rad.sin_cos();
    Mat3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// `C_b^pB = R_x(phi_B) C_delta`.
pub fn body_to_platform_b(phi_rad: f64, delta_rad: f64) -> Mat3 {
    rotation_x(phi_rad) * mounting_delta(delta_rad)
}

/// Skew-symmetric matrix `[v x]`, so that `skew(a) * b = a x b`.
pub fn skew(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_derivative(f: impl Fn(f64) -> Mat3, x: f64) -> Mat3 {
        let h = 1e-6;
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for phi in [-1.3, 0.0, 0.4, 2.0] {
            let d =
                body_to_platform_a_derivative(phi) - numeric_derivative(body_to_platform_a, phi);
            assert!(d.norm() < 1e-8);
            let d = rotation_x_derivative(phi) - numeric_derivative(rotation_x, phi);
            assert!(d.norm() < 1e-8);
        }
    }

    #[test]
    fn rotations_are_orthonormal_and_compose_about_one_axis() {
        let a = body_to_platform_a(0.3) * body_to_platform_a(0.4);
        assert!((a - body_to_platform_a(0.7)).norm() < 1e-14);
        let r = rotation_x(0.9);
        assert!((r * r.transpose() - Mat3::identity()).norm() < 1e-14);
    }

    #[test]
    fn small_delta_is_minus_skew_of_delta_z() {
        // C_delta w ~= w + [w x] [0, 0, delta], model.md section 4.
        let d = 1e-4;
        let w = Vec3::new(0.3, -0.2, 0.1);
        let exact = mounting_delta(d) * w;
        let approx = w + skew(&w) * Vec3::new(0.0, 0.0, d);
        assert!((exact - approx).norm() < 1e-8);
    }
}
