//! `bevy_trj`: the Bevy plugin that animates unrigged meshes with Temporal Residual
//! Jacobians.
//!
//! Not built yet: the plugin (`TemporalJacobianPlugin`, `TemporalJacobianAnimator`) comes with
//! the plugin issue, on top of the `trj` crate's inference API. This crate deliberately
//! exports nothing until then, so nothing here pretends to work.
