//! The VertexODE baseline of the paper's comparisons: an MLP predicts the velocity of every
//! vertex, `dX/dt = f_V(X_t - X_0, X_0, C_v, beta, M_t)`, integrated with explicit Euler
//! from the rest pose at a sequence start. No Jacobians and no Poisson solve: the vertices are
//! displaced directly, which is what the paper shows distorting the shape and losing the
//! motion over time.
//!
//! A 4-layer MLP with the widths of `f_P` (three ReLU layers, linear last layer initialised
//! to zero so the mesh starts at rest). Its first layer is split like `f_P`'s: a per-vertex
//! part (rest position, the features `C` of one incident face, `beta`; computed once per
//! character), a per-frame part (`M_t`) and the part of the current offset from rest, the
//! only input that changes from step to step. Time runs as in the residual ODE: `dt = 1 / W`
//! per frame, the state carried across window boundaries.

use crate::nn::layers::Dense;
use candle_core::Module;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// The per-vertex velocity network `f_V`.
#[derive(Debug, Clone)]
pub struct VertexOde {
    vertex_in: Dense,
    pose_in: Dense,
    offset_in: Dense,
    hidden: [Dense; 2],
    out: Dense,
}

impl VertexOde {
    /// `vertex_dim` = 3 + |C| + |beta|, `pose_dim` = |M_t|, `widths` the three hidden widths.
    pub fn new(
        vertex_dim: usize,
        pose_dim: usize,
        widths: [usize; 3],
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self {
            vertex_in: Dense::new(vertex_dim, widths[0], vb.pp("vertex_in"))?,
            pose_in: Dense::no_bias(pose_dim, widths[0], vb.pp("pose_in"))?,
            offset_in: Dense::no_bias(3, widths[0], vb.pp("offset_in"))?,
            hidden: [
                Dense::new(widths[0], widths[1], vb.pp("h1"))?,
                Dense::new(widths[1], widths[2], vb.pp("h2"))?,
            ],
            out: Dense::zeros(widths[2], 3, vb.pp("out"))?,
        })
    }

    /// The per-vertex part of the first layer, `(V, vertex_dim) -> (V, width0)`: once per
    /// character.
    pub fn vertex_part(&self, vertex_inputs: &Tensor) -> Result<Tensor> {
        self.vertex_in.forward(vertex_inputs)
    }

    /// Integrates one window: `poses (T, pose_dim)`, the state `carry (V, 3)` (positions
    /// before the window's first step), `rest (V, 3)`. Returns the positions after each step
    /// `(T, V, 3)` (frame `k` is the state after the step driven by `M_k`) and the state for
    /// the next window.
    pub fn integrate(
        &self,
        vertex_part: &Tensor,
        poses: &Tensor,
        rest: &Tensor,
        carry: &Tensor,
        dt: f64,
    ) -> Result<(Tensor, Tensor)> {
        let pose = self.pose_in.forward(poses)?;
        let mut x = carry.clone();
        let mut states = Vec::with_capacity(poses.dim(0)?);
        for k in 0..poses.dim(0)? {
            let offset = self.offset_in.forward(&(&x - rest)?)?;
            let mut h = (vertex_part + offset)?
                .broadcast_add(&pose.narrow(0, k, 1)?)?
                .relu()?;
            for l in &self.hidden {
                h = l.forward_relu(&h)?;
            }
            x = (x + (self.out.forward(&h)? * dt)?)?;
            states.push(x.clone());
        }
        Ok((Tensor::stack(&states, 0)?, x))
    }
}
