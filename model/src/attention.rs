//! The attention encoders `A^P` and `A^R` (paper eq. 10-11): each squeezes a window of a
//! face's Jacobians into one vector.
//!
//! One transformer encoder layer (2 heads, 32-d keys/values, a 32-wide feed-forward layer,
//! post-norm) over the face's sequence of 9-d Jacobians plus a sinusoidal encoding of the
//! time within the window; the output at the first frame is the encoding. Only that output
//! is used, so only its query is computed: the same value as the full layer's first row, at
//! a fraction of the cost.

use crate::layers::Dense;
use candle_core::Module;
use candle_core::{D, Result, Tensor};
use candle_nn::{LayerNorm, VarBuilder, layer_norm};

/// Sinusoidal encoding of times in `[0, 1)`: `[sin(2^k pi t), cos(2^k pi t)]`, `(T, width)`.
pub fn time_encoding(times: &[f32], width: usize, device: &candle_core::Device) -> Result<Tensor> {
    let half = width / 2;
    let mut v = Vec::with_capacity(times.len() * width);
    for &t in times {
        for k in 0..half {
            let a = std::f32::consts::PI * (1u32 << k) as f32 * t;
            v.push(a.sin());
            v.push(a.cos());
        }
        if width % 2 == 1 {
            v.push(t);
        }
    }
    Tensor::from_vec(v, (times.len(), width), device)
}

/// One attention encoder.
#[derive(Debug, Clone)]
pub struct WindowEncoder {
    input: Dense,
    q: Dense,
    k: Dense,
    v: Dense,
    o: Dense,
    norm1: LayerNorm,
    ff1: Dense,
    ff2: Dense,
    norm2: LayerNorm,
    heads: usize,
}

impl WindowEncoder {
    /// `input` per-frame width (9 + time encoding), `dim` model width (keys/values), `heads`,
    /// `ff` feed-forward width.
    pub fn new(input: usize, dim: usize, heads: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        if dim % heads != 0 {
            candle_core::bail!("attention width {dim} is not divisible by {heads} heads");
        }
        Ok(Self {
            input: Dense::new(input, dim, vb.pp("input"))?,
            q: Dense::new(dim, dim, vb.pp("q"))?,
            k: Dense::new(dim, dim, vb.pp("k"))?,
            v: Dense::new(dim, dim, vb.pp("v"))?,
            o: Dense::new(dim, dim, vb.pp("o"))?,
            norm1: layer_norm(dim, 1e-5, vb.pp("norm1"))?,
            ff1: Dense::new(dim, ff, vb.pp("ff1"))?,
            ff2: Dense::new(ff, dim, vb.pp("ff2"))?,
            norm2: layer_norm(dim, 1e-5, vb.pp("norm2"))?,
            heads,
        })
    }

    /// `jacobians (F, W, 9)`, `times (W, te)` -> encodings `(F, dim)`.
    pub fn forward(&self, jacobians: &Tensor, times: &Tensor) -> Result<Tensor> {
        let (f, w, _) = jacobians.dims3()?;
        let times = times.unsqueeze(0)?.broadcast_as((f, w, times.dim(1)?))?;
        let h = self
            .input
            .forward(&Tensor::cat(&[jacobians, &times.contiguous()?], D::Minus1)?)?;
        let dim = h.dim(2)?;
        let dh = dim / self.heads;
        let first = h.narrow(1, 0, 1)?;
        let split = |x: Tensor, n: usize| -> Result<Tensor> {
            x.reshape((f, n, self.heads, dh))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = split(self.q.forward(&first)?, 1)?;
        let k = split(self.k.forward(&h)?, w)?;
        let v = split(self.v.forward(&h)?, w)?;
        let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        let attn = candle_nn::ops::softmax_last_dim(&scores)?;
        let out = attn.matmul(&v)?.transpose(1, 2)?.reshape((f, dim))?;
        let x = self
            .norm1
            .forward(&(first.squeeze(1)? + self.o.forward(&out)?)?)?;
        let y = self.ff2.forward(&self.ff1.forward(&x)?.relu()?)?;
        self.norm2.forward(&(x + y)?)
    }
}
