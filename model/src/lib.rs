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
//! - [`wks`]: the Wave Kernel Signature used in the per-face features;
//! - [`motion`]: the 22-joint stick figure, BVH import and the clip library.
//!
//! Conventions (units, axes, face frames) are those of the project's design notes: metres,
//! Y up, characters face +Z, feet on `y = 0`.

pub mod data;
pub mod geometry;
pub mod jacobians;
pub mod mesh;
pub mod motion;
pub mod poisson;
pub mod wks;
