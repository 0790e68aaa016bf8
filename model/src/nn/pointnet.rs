//! Per-face features `C` (paper section 3.2) and the shape code `beta`.
//!
//! A shallow PointNet over face centroids and normals (three ReLU layers and a linear layer,
//! shared across faces), max-pooled into a global feature that is concatenated back to every
//! face, together with the precomputed Wave Kernel Signature. The shape code `beta` is
//! predicted from the global feature, so any mesh gets one.

use crate::nn::layers::Dense;
use candle_core::Module;
use candle_core::{D, Result, Tensor};
use candle_nn::VarBuilder;

/// The PointNet feature network.
#[derive(Debug, Clone)]
pub struct PointNet {
    layers: [Dense; 3],
    out: Dense,
}

impl PointNet {
    /// Input is 6-d (centroid, normal); `hidden` wide; `out` the per-face feature width.
    pub fn new(hidden: usize, out: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            layers: [
                Dense::new(6, hidden, vb.pp("l0"))?,
                Dense::new(hidden, hidden, vb.pp("l1"))?,
                Dense::new(hidden, hidden, vb.pp("l2"))?,
            ],
            out: Dense::new(hidden, out, vb.pp("out"))?,
        })
    }

    /// Per-face local features `(F, out)` and the max-pooled global feature `(1, out)`.
    pub fn forward(&self, points: &Tensor) -> Result<(Tensor, Tensor)> {
        let mut h = points.clone();
        for l in &self.layers {
            h = l.forward_relu(&h)?;
        }
        let local = self.out.forward(&h)?;
        let global = local.max_keepdim(0)?;
        Ok((local, global))
    }
}

/// Predicts the shape code `beta` from the PointNet global feature.
#[derive(Debug, Clone)]
pub struct BetaPredictor {
    hidden: Dense,
    out: Dense,
}

impl BetaPredictor {
    /// `input` the global feature width, `beta` the shape-code width.
    pub fn new(input: usize, hidden: usize, beta: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            hidden: Dense::new(input, hidden, vb.pp("hidden"))?,
            out: Dense::new(hidden, beta, vb.pp("out"))?,
        })
    }

    /// `(1, input) -> (1, beta)`.
    pub fn forward(&self, global: &Tensor) -> Result<Tensor> {
        self.out.forward(&self.hidden.forward(global)?.relu()?)
    }
}

/// `C = [local, global broadcast, wks]`, `(F, 2 out + wks)`.
pub fn face_features(local: &Tensor, global: &Tensor, wks: &Tensor) -> Result<Tensor> {
    let global = global.broadcast_as(local.shape())?;
    Tensor::cat(&[local, &global, wks], D::Minus1)
}
