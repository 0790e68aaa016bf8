//! The networks (paper eq. 4-11), one file each, as candle modules: the dense [`layers`],
//! the per-face features and shape code ([`pointnet`]), primary posing `f_P` ([`primary`],
//! also the NJF baseline), the attention encoders ([`attention`]), the temporal residual
//! ([`residual_ode`]), the VertexODE baseline ([`vertex_ode`]), the whole TRJ model with
//! the differentiable Poisson op and the weights file format ([`model`]), and its causal
//! mode, one frame at a time for live sources ([`causal`]).

pub mod attention;
pub mod causal;
pub mod layers;
pub mod model;
pub mod pointnet;
pub mod primary;
pub mod residual_ode;
pub mod vertex_ode;
