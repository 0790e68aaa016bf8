//! # trj — Temporal Residual Jacobians
//!
//! Rig-free motion transfer after Muralikrishnan et al., "Temporal Residual Jacobians for
//! Rig-free Motion Transfer", ECCV 2024. This crate holds everything that is not Bevy, in
//! the order the paper builds it:
//!
//! - [`mesh`]: importing OBJ and glTF meshes, welding seams, components, normalisation;
//! - [`spatial`]: the spatial integrator (paper section 3): face frames, the gradient
//!   operator `G` and the cotangent Laplacian ([`spatial::geometry`]), per-face Jacobians
//!   (eq. 1, [`spatial::jacobians`]), the Poisson solve and its adjoint (eq. 2,
//!   [`spatial::poisson`]), where the solve puts each separate piece
//!   ([`spatial::placement`]) and the Wave Kernel Signature ([`spatial::wks`]);
//! - [`motion`]: the 22-joint stick figure, BVH and glTF-clip import, retargeting, the clip
//!   library;
//! - [`nn`]: the networks, one file each (eq. 4-11): features `C` and `beta`
//!   ([`nn::pointnet`]), `f_P` ([`nn::primary`]), `A^P` and `A^R` ([`nn::attention`]), `f_R`
//!   ([`nn::residual_ode`]), wired together with the differentiable Poisson op in
//!   [`nn::model`], and the VertexODE baseline ([`nn::vertex_ode`]);
//! - [`runtime`]: what an engine calls: [`runtime::inference`] (prepare once, then window
//!   after window), [`runtime::proxy`] for dense surfaces, [`runtime::threads`],
//!   [`runtime::bake`], and the shipped weights ([`weights`]).
//!
//! With the `tools` feature (on by default; a game leaves it off, as `bevy_trj` does) it
//! also holds what makes and measures the weights, and the `trj` command-line tool:
//!
//! - `synth`: synthetic ground truth (parametric and MakeHuman bodies, artists' rigged
//!   characters, skinning, soft tissue, the dataset);
//! - `learn`: training (eq. 12-13), evaluation (Table 1), the shared data folder.
//!
//! Conventions (units, axes, face frames) are those of the project's design notes: metres,
//! Y up, characters face +Z, feet on `y = 0`.
//!
//! Animating a mesh with the shipped weights, without Bevy: prepare it once, then turn
//! stick-figure frames into vertex positions (here a sphere raising the stick figure's left
//! arm; any mesh file goes through [`mesh::load`] the same way):
//!
//! ```
//! use glam::DQuat;
//! use std::sync::Arc;
//! use trj::mesh::{PrepareOptions, Surface, shapes};
//! use trj::motion::{Frame, Joint, Motion, Skeleton};
//! use trj::runtime::inference::Animator;
//! use trj::weights::Shipped;
//!
//! let (model, _) = Shipped::Trj.load(&candle_core::Device::Cpu)?;
//! let surface = Surface::prepare(&shapes::icosphere(2, 0.5), &PrepareOptions::default())?;
//! let mut animator = Animator::new(Arc::new(model), surface)?;
//!
//! let skeleton = Skeleton::canonical();
//! let frames: Vec<Frame> = (0..32)
//!     .map(|t| {
//!         let mut frame = Frame::rest(&skeleton);
//!         frame.rotations[Joint::LeftShoulder.index()] = DQuat::from_rotation_z(0.04 * t as f64);
//!         frame
//!     })
//!     .collect();
//! let motion = Motion::new(30.0, skeleton, frames)?;
//!
//! let positions = animator.animate(motion.frames())?; // one 32-frame window
//! assert_eq!(positions.len(), 32);
//! assert_eq!(positions[0].len(), animator.surface().positions.len());
//! assert!(positions.iter().flatten().all(|p| p.is_finite()));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod mesh;
pub mod motion;
pub mod nn;
pub mod runtime;
pub mod spatial;
pub mod weights;

#[cfg(feature = "tools")]
pub mod learn;
#[cfg(feature = "tools")]
pub mod synth;

pub(crate) use nn::model::outer_sum;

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
