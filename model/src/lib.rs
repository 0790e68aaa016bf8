//! # trj — Temporal Residual Jacobians
//!
//! Rig-free motion transfer after Muralikrishnan et al., "Temporal Residual Jacobians for
//! Rig-free Motion Transfer", ECCV 2024. This crate holds everything that is not Bevy:
//!
//! - [`mesh`]: importing OBJ and glTF meshes, welding seams, components, normalisation;
//! - [`geometry`]: face frames, the gradient operator `G`, areas, the cotangent Laplacian and
//!   lumped mass (the spatial operators of paper section 3);
//! - [`jacobians`]: per-face Jacobians of a deformation (paper eq. 1);
//! - [`poisson`]: integrating Jacobians back into vertex positions and its adjoint (paper eq. 2);
//! - [`placement`]: where the solve puts each separate piece of a character;
//! - [`wks`]: the Wave Kernel Signature used in the per-face features;
//! - [`motion`]: the 22-joint stick figure, BVH import and the clip library;
//! - [`synth`]: synthetic ground truth (parametric bodies, skinning, soft tissue, dataset);
//! - the networks, one module each: [`pointnet`] (features `C`, `beta`), [`primary`]
//!   (`f_P`, eq. 4-5), [`attention`] (`A^P`, `A^R`, eq. 10-11), [`residual_ode`] (`f_R`,
//!   eq. 6-9), wired together with the differentiable Poisson op in [`model`], and the
//!   VertexODE baseline [`vertex_ode`];
//! - [`inference`]: the engine's API (prepare once, then window after window), with
//!   [`proxy`] standing in for dense surfaces: a decimated copy and the wrap deformer that
//!   carries its motion back to every vertex;
//! - [`threads`]: how inference shares the cores (call [`threads::prefer_rayon_threads`] at
//!   the top of `main`).
//!
//! Conventions (units, axes, face frames) are those of the project's design notes: metres,
//! Y up, characters face +Z, feet on `y = 0`.

pub mod attention;
pub mod bake;
pub mod data;
pub mod eval;
pub mod geometry;
pub mod inference;
pub mod jacobians;
pub mod layers;
pub mod mesh;
pub mod model;
pub mod motion;
pub mod placement;
pub mod pointnet;
pub mod poisson;
pub mod primary;
pub mod proxy;
pub mod residual_ode;
pub mod synth;
pub mod threads;
pub mod train;
pub mod vertex_ode;
pub mod wks;

pub(crate) use model::outer_sum;

/// The largest absolute difference between two tensors of one shape (unit tests comparing
/// two ways of computing the same thing).
#[cfg(test)]
pub(crate) fn max_abs_diff(a: &candle_core::Tensor, b: &candle_core::Tensor) -> f32 {
    max_abs(&(a - b).unwrap())
}

/// The largest absolute value in a tensor (unit tests: the scale a difference is measured
/// against).
#[cfg(test)]
pub(crate) fn max_abs(t: &candle_core::Tensor) -> f32 {
    t.abs().unwrap().max_all().unwrap().to_scalar().unwrap()
}
