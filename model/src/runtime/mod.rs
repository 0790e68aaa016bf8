//! What an engine calls at run time: prepare a character once and animate it window after
//! window ([`inference`]), dense surfaces through a decimated [`proxy`], how inference shares
//! the cores ([`threads`]), and baking an animation into a glTF file anyone can play
//! ([`bake`]).

pub mod bake;
pub mod inference;
pub mod proxy;
pub mod threads;
