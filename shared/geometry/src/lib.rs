//! SE(3) and SO(3) on nalgebra, as the pose-uncertainty model needs them.
//!
//! Perturbations follow the left convention of the paper (Barfoot): a noisy pose is
//! `T = exp(xi^) T_bar` with `xi = (rho, phi)`, position part first. The adjoint of a pose
//! `C = (R, t)` is `Ad(C) = [[R, [t]x R], [0, R]]`, so that `C exp(xi^) C^-1 = exp((Ad(C) xi)^)`.
#![deny(missing_docs)]

use nalgebra::{Matrix3, Matrix4, Matrix6, Rotation3, Vector3, Vector6};

/// 6x6 matrix: covariances and adjoints of SE(3).
pub type Mat6 = Matrix6<f64>;
/// 6-vector: an SE(3) perturbation `(rho, phi)`.
pub type Vec6 = Vector6<f64>;

/// Skew-symmetric matrix of `v`: `hat(v) w = v x w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The `^` operator of se(3): `[[phi^, rho], [0, 0]]`.
pub fn hat(xi: &Vec6) -> Matrix4<f64> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&phi));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&rho);
    m
}

/// A rigid-body pose: rotation `R` and translation `t` (map or start frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation.
    pub rotation: Rotation3<f64>,
    /// Translation, metres.
    pub translation: Vector3<f64>,
}

impl Pose {
    /// The identity pose.
    pub fn identity() -> Self {
        Self { rotation: Rotation3::identity(), translation: Vector3::zeros() }
    }

    /// A planar pose: position `(x, y, 0)` and heading `yaw` (radians, 0 = +x, counter-clockwise).
    pub fn planar(x: f64, y: f64, yaw: f64) -> Self {
        Self {
            rotation: Rotation3::from_axis_angle(&Vector3::z_axis(), yaw),
            translation: Vector3::new(x, y, 0.0),
        }
    }

    /// The 4x4 homogeneous matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(self.rotation.matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The adjoint `Ad(C) = [[R, [t]x R], [0, R]]`.
    pub fn adjoint(&self) -> Mat6 {
        let r = *self.rotation.matrix();
        let mut ad = Mat6::zeros();
        ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&self.translation) * r));
        ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        ad
    }
}

/// The exponential map of SE(3): `exp(xi^)` as a 4x4 matrix (closed form, Barfoot eq. 7.83).
pub fn exp_se3(xi: &Vec6) -> Matrix4<f64> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let angle = phi.norm();
    let px = skew(&phi);
    let (r, j) = if angle < 1e-9 {
        // Second-order series near the identity; exact enough for |phi| < 1e-9.
        (Matrix3::identity() + px, Matrix3::identity() + 0.5 * px)
    } else {
        let a = angle.sin() / angle;
        let b = (1.0 - angle.cos()) / (angle * angle);
        let c = (angle - angle.sin()) / (angle * angle * angle);
        (Matrix3::identity() + a * px + b * px * px, Matrix3::identity() + b * px + c * px * px)
    };
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&(j * rho));
    m
}

/// `Ad(C) S Ad(C)^T`: a perturbation covariance `S` expressed at pose `C`.
pub fn transport_covariance(pose: &Pose, s: &Mat6) -> Mat6 {
    let ad = pose.adjoint();
    ad * s * ad.transpose()
}

/// The coefficients of `a(t) = tr(W Ad(R, t) S Ad(R, t)^T)` as an exact quadratic in
/// planar `t = (tx, ty, 0)` for a fixed rotation `R`.
///
/// `Ad(R, t) = A0 + tx Ex + ty Ey` is affine in `t`, so `a` is exactly
/// `c[0] + c[1] tx + c[2] ty + c[3] tx^2 + c[4] tx ty + c[5] ty^2`. The planners evaluate
/// this polynomial per cell instead of two 6x6 products.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceQuadratic {
    /// `[c0, c_x, c_y, c_xx, c_xy, c_yy]`.
    pub c: [f64; 6],
}

impl TraceQuadratic {
    /// Builds the quadratic for rotation `yaw` (about +z), weight `W` and covariance `S`.
    pub fn new(yaw: f64, weight: &Mat6, s: &Mat6) -> Self {
        let base = Pose::planar(0.0, 0.0, yaw).adjoint();
        let r = *Pose::planar(0.0, 0.0, yaw).rotation.matrix();
        let lin = |axis: Vector3<f64>| {
            let mut e = Mat6::zeros();
            e.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&axis) * r));
            e
        };
        let ex = lin(Vector3::x());
        let ey = lin(Vector3::y());
        // tr(W X S Y^T), symmetric in the sense used below.
        let f = |x: &Mat6, y: &Mat6| (weight * x * s * y.transpose()).trace();
        Self {
            c: [
                f(&base, &base),
                f(&base, &ex) + f(&ex, &base),
                f(&base, &ey) + f(&ey, &base),
                f(&ex, &ex),
                f(&ex, &ey) + f(&ey, &ex),
                f(&ey, &ey),
            ],
        }
    }

    /// Evaluates `a(tx, ty)`.
    #[inline]
    pub fn eval(&self, tx: f64, ty: f64) -> f64 {
        let c = &self.c;
        c[0] + tx * (c[1] + c[3] * tx + c[4] * ty) + ty * (c[2] + c[5] * ty)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_cov() -> Mat6 {
        // A full (non-diagonal) SPD matrix, so cross terms are exercised.
        let l = Mat6::from_fn(|i, j| if j <= i { 0.1 + 0.05 * (i + 2 * j) as f64 } else { 0.0 });
        l * l.transpose() + Mat6::identity() * 0.01
    }

    /// Ad(C) against a numeric derivative of the group action: d/de C exp(e xi^) C^-1 at e = 0
    /// equals (Ad(C) xi)^.
    #[test]
    fn adjoint_matches_numeric_derivative_of_conjugation() {
        let poses = [
            Pose::planar(3.0, -2.0, 0.7),
            Pose {
                rotation: Rotation3::from_euler_angles(0.3, -0.4, 1.2),
                translation: Vector3::new(1.5, 4.0, -0.5),
            },
        ];
        let h = 1e-6;
        for pose in poses {
            let c = pose.to_matrix();
            let c_inv = c.try_inverse().expect("rigid transform is invertible");
            let ad = pose.adjoint();
            for k in 0..6 {
                let mut xi = Vec6::zeros();
                xi[k] = 1.0;
                let plus = c * exp_se3(&(xi * h)) * c_inv;
                let minus = c * exp_se3(&(xi * -h)) * c_inv;
                let numeric = (plus - minus) / (2.0 * h);
                let analytic = hat(&(ad * xi));
                assert!((numeric - analytic).abs().max() < 1e-6, "column {k}: {numeric} vs {analytic}");
            }
        }
    }

    #[test]
    fn exp_of_pure_translation_and_rotation() {
        let xi = Vec6::new(1.0, 2.0, 3.0, 0.0, 0.0, 0.0);
        let m = exp_se3(&xi);
        assert!((m.fixed_view::<3, 1>(0, 3) - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        let xi = Vec6::new(0.0, 0.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let m = exp_se3(&xi);
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        assert!((m.fixed_view::<3, 3>(0, 0) - r.matrix()).abs().max() < 1e-12);
    }

    #[test]
    fn trace_quadratic_equals_direct_evaluation() {
        let s = sample_cov();
        let mut w = Mat6::identity();
        w[(0, 0)] = 2.0;
        w[(4, 4)] = 0.5;
        for yaw in [0.0, 0.785, 2.0, -2.356] {
            let q = TraceQuadratic::new(yaw, &w, &s);
            for (tx, ty) in [(0.0, 0.0), (10.0, -3.0), (-150.0, 80.0), (0.2, 0.4)] {
                let direct = (w * transport_covariance(&Pose::planar(tx, ty, yaw), &s)).trace();
                let rel = (q.eval(tx, ty) - direct).abs() / direct.abs().max(1e-12);
                assert!(rel < 1e-10, "yaw {yaw} t ({tx},{ty}): {} vs {direct}", q.eval(tx, ty));
            }
        }
    }

    #[test]
    fn transported_covariance_stays_symmetric_positive() {
        let s = sample_cov();
        let p = transport_covariance(&Pose::planar(40.0, 12.0, 1.1), &s);
        assert!((p - p.transpose()).abs().max() < 1e-9);
        assert!(p.symmetric_eigenvalues().iter().all(|&e| e > 0.0));
    }
}
