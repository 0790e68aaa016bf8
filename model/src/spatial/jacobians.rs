//! Per-face Jacobians of a deformation (paper eq. 1, convention of the design notes).
//!
//! The Jacobian of a deformation `X` at face `i` is the 3x3 matrix whose columns are the
//! derivatives of `X` along the face's rest tangent axes `e1`, `e2` and the deformed unit
//! normal. At rest it is exactly the face frame `B_i`, a rotation; a rigid motion `R` gives
//! `R B_i`, again a rotation. The deformation gradient acting on rest vectors is
//! `F_i = J_i B_i^T`.

use crate::spatial::geometry::{self, corners};
use glam::{DMat3, DVec3};

/// What the Jacobians of one mesh need to know about its rest pose.
#[derive(Debug, Clone)]
pub struct JacobianOperator {
    faces: Vec<[u32; 3]>,
    /// Gradient rows `[e1, e2]` per face, one coefficient per corner.
    coeffs: Vec<[[f64; 3]; 2]>,
    /// Rest frames `B_i` (= rest Jacobians `J_0`).
    frames: Vec<DMat3>,
}

impl JacobianOperator {
    /// Builds the operator for a rest pose.
    pub fn new(rest: &[DVec3], faces: &[[u32; 3]]) -> Self {
        Self {
            faces: faces.to_vec(),
            coeffs: geometry::gradient_coefficients(rest, faces),
            frames: geometry::face_frames(rest, faces),
        }
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// Faces.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Per-face gradient rows along `e1` and `e2`.
    pub fn coefficients(&self) -> &[[[f64; 3]; 2]] {
        &self.coeffs
    }

    /// The rest Jacobians `J_0 = B_i`.
    pub fn rest(&self) -> &[DMat3] {
        &self.frames
    }

    /// Jacobians of the deformation that takes the rest pose to `deformed`.
    pub fn jacobians(&self, deformed: &[DVec3]) -> Vec<DMat3> {
        self.faces
            .iter()
            .zip(&self.coeffs)
            .map(|(&f, c)| {
                let x = corners(deformed, f);
                let d1 = x[0] * c[0][0] + x[1] * c[0][1] + x[2] * c[0][2];
                let d2 = x[0] * c[1][0] + x[1] * c[1][1] + x[2] * c[1][2];
                let n = (x[1] - x[0]).cross(x[2] - x[0]).normalize_or_zero();
                DMat3::from_cols(d1, d2, n)
            })
            .collect()
    }

    /// The deformation gradient `F_i = J_i B_i^T` of face `i` (acts on rest-pose vectors).
    pub fn deformation_gradient(&self, face: usize, jacobian: &DMat3) -> DMat3 {
        *jacobian * self.frames[face].transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn rest_jacobians_are_the_frames_and_rigid_motions_give_rotations() {
        let mesh = shapes::icosphere(2, 1.0);
        let op = JacobianOperator::new(&mesh.positions, &mesh.triangles);
        for (j, b) in op.jacobians(&mesh.positions).iter().zip(op.rest()) {
            assert!(j.abs_diff_eq(*b, 1e-12));
        }
        let r = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
        let moved: Vec<DVec3> = mesh
            .positions
            .iter()
            .map(|&p| r * p + DVec3::new(3.0, -1.0, 0.2))
            .collect();
        for (j, b) in op.jacobians(&moved).iter().zip(op.rest()) {
            assert!(
                (j.transpose() * *j).abs_diff_eq(DMat3::IDENTITY, 1e-12),
                "a rotation"
            );
            assert!(j.abs_diff_eq(r * *b, 1e-12));
        }
    }

    #[test]
    fn linear_maps_are_recovered_exactly() {
        let mesh = shapes::icosphere(1, 1.0);
        let op = JacobianOperator::new(&mesh.positions, &mesh.triangles);
        let a = DMat3::from_cols_array(&[1.2, 0.1, -0.3, 0.4, 0.8, 0.2, 0.0, -0.2, 1.5]);
        let moved: Vec<DVec3> = mesh.positions.iter().map(|&p| a * p).collect();
        for (i, j) in op.jacobians(&moved).iter().enumerate() {
            let f = op.deformation_gradient(i, j);
            // F agrees with A on the tangent plane.
            let b = op.rest()[i];
            assert!((f * b.x_axis - a * b.x_axis).length() < 1e-12);
            assert!((f * b.y_axis - a * b.y_axis).length() < 1e-12);
        }
    }
}
