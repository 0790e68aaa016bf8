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
        let first = h.narrow(1, 0, 1)?;
        let q = self.q.forward(&first)?;
        let k = self.k.forward(&h)?;
        let v = self.v.forward(&h)?;
        let out = if q.track_op() || k.track_op() {
            attend_products(&q, &k, &v, self.heads)?
        } else {
            attend_sums(&q, &k, &v, self.heads)?
        };
        debug_assert_eq!(out.dims(), &[f, dim]);
        let x = self
            .norm1
            .forward(&(first.squeeze(1)? + self.o.forward(&out)?)?)?;
        let y = self.ff2.forward(&self.ff1.forward(&x)?.relu()?)?;
        self.norm2.forward(&(x + y)?)
    }
}

/// Multi-head attention of one query per face over that face's `W` keys and values:
/// `q (F, 1, dim)`, `k`, `v (F, W, dim)` -> `(F, dim)`. As batched matrix products, whose
/// backward is fast in candle (training).
fn attend_products(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    let (f, w, dim) = k.dims3()?;
    let dh = dim / heads;
    let split = |x: &Tensor, n: usize| -> Result<Tensor> {
        x.reshape((f, n, heads, dh))?.transpose(1, 2)?.contiguous()
    };
    let (q, k, v) = (split(q, 1)?, split(k, w)?, split(v, w)?);
    let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
    let attn = candle_nn::ops::softmax_last_dim(&scores)?;
    attn.matmul(&v)?.transpose(1, 2)?.reshape((f, dim))
}

/// The same as [`attend_products`] with elementwise products and sums: at inference this
/// avoids `F x heads` tiny matrix products (1 x dh by dh x W), whose per-call overhead
/// dominated the encoders.
fn attend_sums(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    let (f, w, dim) = k.dims3()?;
    let dh = dim / heads;
    let scores = (k.broadcast_mul(q)?.reshape((f, w, heads, dh))?.sum(3)? / (dh as f64).sqrt())?;
    let attn = candle_nn::ops::softmax_last_dim(&scores.transpose(1, 2)?.contiguous()?)?;
    let weights = attn.transpose(1, 2)?.unsqueeze(3)?;
    v.reshape((f, w, heads, dh))?
        .broadcast_mul(&weights)?
        .sum(1)?
        .reshape((f, dim))
}

#[cfg(test)]
mod attend_tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn both_formulations_of_attention_agree() {
        let d = Device::Cpu;
        let (f, w, dim, heads) = (7, 5, 8, 2);
        let q = Tensor::randn(0f32, 1.0, (f, 1, dim), &d).unwrap();
        let k = Tensor::randn(0f32, 1.0, (f, w, dim), &d).unwrap();
        let v = Tensor::randn(0f32, 1.0, (f, w, dim), &d).unwrap();
        let a = attend_products(&q, &k, &v, heads).unwrap();
        let b = attend_sums(&q, &k, &v, heads).unwrap();
        assert_eq!(a.dims(), &[f, dim]);
        let diff: f32 = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!(diff < 1e-5, "{diff}");
    }
}
