//! The spatial half of the method (paper section 3): the operators of a triangle mesh, the
//! per-face Jacobians of a deformation (eq. 1), the Poisson solve that integrates Jacobians
//! back into vertices (eq. 2), where that solve puts each separate piece, and the Wave Kernel
//! Signature of the per-face features.
//!
//! Eq. 1 and eq. 2 undo each other: the Jacobians of a deformation, integrated back, give the
//! deformed mesh again (up to where its centroid is put, which the solve is told):
//!
//! ```
//! use glam::{DMat3, DVec3};
//! use trj::mesh::{PrepareOptions, Surface, shapes};
//! use trj::spatial::{jacobians::JacobianOperator, poisson::PoissonSolver};
//!
//! let surface = Surface::prepare(&shapes::icosphere(2, 0.5), &PrepareOptions::default())?;
//! let rest = &surface.positions;
//! // Any linear map is a deformation whose Jacobians are exact: a stretch and a shear.
//! let map = DMat3::from_cols(DVec3::new(1.5, 0.0, 0.0), DVec3::new(0.3, 0.8, 0.0), DVec3::Z);
//! let deformed: Vec<DVec3> = rest.iter().map(|&x| map * x).collect();
//!
//! let jacobians = JacobianOperator::new(rest, &surface.faces).jacobians(&deformed); // eq. 1
//! let solver = PoissonSolver::new(rest, &surface.faces, &surface.components)?;
//! let centroid = deformed.iter().sum::<DVec3>() / deformed.len() as f64;
//! let integrated = solver.solve(&jacobians, centroid); // eq. 2
//!
//! let worst = integrated.iter().zip(&deformed).map(|(a, b)| a.distance(*b)).fold(0.0, f64::max);
//! assert!(worst < 1e-9, "{worst}");
//! # Ok::<(), trj::mesh::MeshError>(())
//! ```

pub mod geometry;
pub mod jacobians;
pub mod placement;
pub mod poisson;
pub mod wks;
