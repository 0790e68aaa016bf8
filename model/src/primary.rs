//! Primary posing `f_P` (paper eq. 4-5): `J^P_t = J_0 + f_P(J_0, M_t, C)`, per frame and face,
//! no memory. This is also the NJF baseline when used alone.
//!
//! A 4-layer MLP (three ReLU layers, linear last layer initialised to zero so training starts
//! at the rest pose). Its first layer is split into a per-face part (`J_0`, `C`: fixed for a
//! character, computed once) and a per-frame part (`M_t`: shared by all faces), which is
//! exactly the same affine map as one layer over the concatenation.

use crate::layers::Dense;
use crate::outer_sum;
use candle_core::Module;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// The primary posing network.
#[derive(Debug, Clone)]
pub struct PrimaryNet {
    face_in: Dense,
    pose_in: Dense,
    hidden: [Dense; 2],
    out: Dense,
}

impl PrimaryNet {
    /// `face_dim` = 9 + |C|, `pose_dim` = |M_t|, `widths` the three hidden widths.
    pub fn new(
        face_dim: usize,
        pose_dim: usize,
        widths: [usize; 3],
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self {
            face_in: Dense::new(face_dim, widths[0], vb.pp("face_in"))?,
            pose_in: Dense::no_bias(pose_dim, widths[0], vb.pp("pose_in"))?,
            hidden: [
                Dense::new(widths[0], widths[1], vb.pp("h1"))?,
                Dense::new(widths[1], widths[2], vb.pp("h2"))?,
            ],
            out: Dense::zeros(widths[2], 9, vb.pp("out"))?,
        })
    }

    /// The per-face part of the first layer, `(F, face_dim) -> (F, width0)`: once per character.
    pub fn face_part(&self, face_inputs: &Tensor) -> Result<Tensor> {
        self.face_in.forward(face_inputs)
    }

    /// `J^P` for `T` frames: `face_part (F, w0)`, `poses (T, pose_dim)`, `j0 (F, 9)` ->
    /// `(T, F, 9)`.
    pub fn forward(&self, face_part: &Tensor, poses: &Tensor, j0: &Tensor) -> Result<Tensor> {
        let (t, f) = (poses.dim(0)?, face_part.dim(0)?);
        let pose = self.pose_in.forward(poses)?;
        let mut h = outer_sum(face_part, &pose)?.relu()?.reshape((t * f, ()))?;
        for l in &self.hidden {
            h = l.forward(&h)?.relu()?;
        }
        let delta = self.out.forward(&h)?.reshape((t, f, 9))?;
        delta.broadcast_add(&j0.unsqueeze(0)?)
    }
}
