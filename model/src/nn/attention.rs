//! The attention encoders `A^P` and `A^R` (paper eq. 10-11): each squeezes a window of a
//! face's Jacobians into one vector.
//!
//! One transformer encoder layer (2 heads, 32-d keys/values, a 32-wide feed-forward layer,
//! post-norm) over the face's sequence of 9-d Jacobians plus a sinusoidal encoding of the
//! time within the window; the output at the first frame is the encoding. Only that output
//! is used, so only its query is computed: the same value as the full layer's first row, at
//! a fraction of the cost.
//!
//! The keys and values are never formed (in release builds, training included). Both are affine in the 9-d Jacobians
//! (`K = J A_k + c_k(t)`, `A_k = W_in,J^T W_k^T`, `c_k` from the time encoding alone), so
//! the scores are `J . (A_k q) + c_k(t) . q` and the output `(sum_t a_t J_t) A_v + sum_t a_t
//! c_v(t)`: a few passes over the `F x W x 9` Jacobians instead of two `F W x 32 x 32`
//! products and their `F x W x 32` results. The one-pass kernel of that (`AttendFolded`) has
//! its own backward; debug builds train the plain form, whose candle operations are built
//! optimised there.

use crate::nn::layers::Dense;
use crate::nn::layers::MatMul;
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

    /// `jacobians (F, W, 9)` (any strides: a window stored time-major is read through a
    /// transposed view), `times (W, te)` -> encodings `(F, dim)`.
    pub fn forward(&self, jacobians: &Tensor, times: &Tensor) -> Result<Tensor> {
        if (self.is_trained() || jacobians.track_op()) && !crate::nn::layers::fused_kernels() {
            self.forward_plain(jacobians, times)
        } else {
            self.forward_folded(jacobians, &self.fold(times)?)
        }
    }

    /// Whether the weights track gradients (training): debug builds then take the plain
    /// form, whose candle operations are built optimised there while the folded kernel's
    /// loops are not.
    fn is_trained(&self) -> bool {
        [self.input.weight(), self.q.weight(), self.k.weight()]
            .iter()
            .any(|t| t.track_op())
    }

    /// The layer as written: input layer, keys and values on every frame.
    fn forward_plain(&self, jacobians: &Tensor, times: &Tensor) -> Result<Tensor> {
        let (f, w, _) = jacobians.dims3()?;
        let jacobians = &jacobians.contiguous()?;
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
        self.finish(&first.squeeze(1)?, &out)
    }

    /// What the folded layer (module docs) needs besides the Jacobians, for one window of
    /// `times (W, te)`: it depends on the times and the weights only.
    pub fn fold(&self, times: &Tensor) -> Result<FoldedWindow> {
        let input = self.input.weight();
        let (dim, w) = (input.dim(0)?, times.dim(0)?);
        let nj = input.dim(1)? - times.dim(1)?;
        let dh = dim / self.heads;
        let w_j = input.narrow(1, 0, nj)?;
        let mut time_part = times.mm(&input.narrow(1, nj, times.dim(1)?)?.t()?)?;
        if let Some(b) = self.input.bias() {
            time_part = time_part.broadcast_add(b)?;
        }
        // Affine maps from the Jacobians (`A`, `(9, dim)`) and per-time offsets (`c`, `(W, dim)`).
        let fold = |layer: &Dense| -> Result<(Tensor, Tensor)> {
            let a = w_j.t()?.mm(&layer.weight().t()?)?;
            let mut c = time_part.mm(&layer.weight().t()?)?;
            if let Some(b) = layer.bias() {
                c = c.broadcast_add(b)?;
            }
            Ok((a, c))
        };
        let ((a_k, c_k), (a_v, c_v)) = (fold(&self.k)?, fold(&self.v)?);
        let head = |m: &Tensor, h: usize| m.narrow(1, h * dh, dh);
        let per_head = |m: &Tensor| -> Result<Vec<Tensor>> {
            (0..self.heads).map(|h| head(m, h)?.t()).collect()
        };
        let values: Vec<Tensor> = (0..self.heads)
            .map(|h| Tensor::cat(&[head(&c_v, h)?, head(&a_v, h)?], 0))
            .collect::<Result<_>>()?;
        Ok(FoldedWindow {
            first_input: w_j.t()?.contiguous()?,
            first_offset: time_part.narrow(0, 0, 1)?,
            scores_by_jacobian: block_diagonal(&per_head(&a_k)?)?,
            scores_by_time: block_diagonal(&per_head(&c_k)?)?,
            values: block_diagonal(&values)?,
            window: w,
        })
    }

    /// The layer with the keys and values folded into the Jacobians (module docs), for a
    /// window prepared by [`fold`](Self::fold): `jacobians (F, W, 9)` (any strides) ->
    /// `(F, dim)`. Differentiable: the attention kernel has its own backward, and the rest
    /// are candle operations on `F`-row tensors and the weights.
    pub fn forward_folded(&self, jacobians: &Tensor, window: &FoldedWindow) -> Result<Tensor> {
        let (f, w, nj) = jacobians.dims3()?;
        if w != window.window {
            candle_core::bail!("a window of {w} frames folded for {}", window.window);
        }
        let dh = window.first_input.dim(1)? / self.heads;
        let first = jacobians
            .narrow(1, 0, 1)?
            .squeeze(1)?
            .contiguous()?
            .mm(&window.first_input)?
            .broadcast_add(&window.first_offset)?;
        let q = self.q.forward(&first)?;
        // Per head: g = A_k q (F, H, 9) and the time part of the scores c_k . q (F, H, W),
        // each one product with a block-diagonal matrix of the heads' maps.
        let g = q.mm(&window.scores_by_jacobian)?;
        let c = q.mm(&window.scores_by_time)?;
        let (g, c) = (
            g.reshape((f, self.heads, nj))?.contiguous()?,
            c.reshape((f, self.heads, w))?.contiguous()?,
        );
        let op = AttendFolded {
            scale: 1.0 / (dh as f32).sqrt(),
        };
        let attended = if jacobians.track_op() || g.track_op() || c.track_op() {
            jacobians.apply_op3(&g, &c, op)?
        } else {
            jacobians.apply_op3_no_bwd(&g, &c, &op)?
        };
        // out[f] per head = a c_v + (sum_t a J) A_v: one product with the heads' [c_v; A_v].
        let out = attended
            .reshape((f, self.heads * (w + nj)))?
            .mm(&window.values)?;
        self.finish(&first, &out)
    }

    /// Output projection, residual connections, feed-forward and the two norms.
    fn finish(&self, first: &Tensor, attended: &Tensor) -> Result<Tensor> {
        let x = norm(&self.norm1, &(first + self.o.forward(attended)?)?)?;
        let y = self.ff2.forward(&self.ff1.forward_relu(&x)?)?;
        norm(&self.norm2, &(x + y)?)
    }
}

/// A layer norm that gradients pass through: candle's fused kernel, which it takes for any
/// contiguous input, has no backward and would cut the graph in training (it did, before
/// this, for every encoder weight and for the primary Jacobians' path into the residual).
fn norm(ln: &LayerNorm, x: &Tensor) -> Result<Tensor> {
    match ln.bias() {
        Some(bias) if x.track_op() || ln.weight().track_op() => {
            candle_nn::ops::layer_norm_slow(x, ln.weight(), bias, ln.eps() as f32)
        }
        _ => ln.forward(x),
    }
}

/// The softmax over the last dimension; differentiable while tracked (candle's one-pass
/// kernel has no backward).
fn softmax_last(x: &Tensor) -> Result<Tensor> {
    if x.track_op() {
        candle_nn::ops::softmax(x, candle_core::D::Minus1)
    } else {
        candle_nn::ops::softmax_last_dim(x)
    }
}

/// An encoder's folded maps for one window's times ([`WindowEncoder::fold`]).
#[derive(Debug, Clone)]
pub struct FoldedWindow {
    /// The input layer's Jacobian columns, transposed `(9, dim)`.
    first_input: Tensor,
    /// The input layer's time part and bias at the first frame `(1, dim)`.
    first_offset: Tensor,
    /// Per head `A_k`, block-diagonal `(dim, H x 9)`.
    scores_by_jacobian: Tensor,
    /// Per head `c_k^T`, block-diagonal `(dim, H x W)`.
    scores_by_time: Tensor,
    /// Per head `[c_v; A_v]`, block-diagonal `(H x (W + 9), dim)`.
    values: Tensor,
    window: usize,
}

/// The matrices `blocks` on the diagonal of one, zeros elsewhere.
fn block_diagonal(blocks: &[Tensor]) -> Result<Tensor> {
    let cols: usize = blocks.iter().map(|b| b.dim(1)).sum::<Result<_>>()?;
    let mut left = 0;
    let mut rows = Vec::with_capacity(blocks.len());
    for b in blocks {
        let width = b.dim(1)?;
        rows.push(b.pad_with_zeros(1, left, cols - left - width)?);
        left += width;
    }
    Tensor::cat(&rows, 0)
}

/// The folded attention's per-face work in one pass: for every face `f` and head `h`, the
/// scores `J[f, t] . g[f, h] + c[f, h, t]` over the window, their softmax `a` and the
/// weighted sum `sum_t a_t J[f, t]`. Its backward is one pass too: as candle operations in
/// training, the plain layer's keys, values and their gradients were `F x W x dim` tensors.
///
/// Inputs: the Jacobians `(F, W, 9)` with any strides (a time-major window is read through a
/// transposed view, with no copy), `g (F, H, 9)` and `c (F, H, W)` contiguous, all f32.
/// Output `(F, H, W + 9)`: the weights, then the weighted sum. Each face's Jacobians are
/// gathered once into nine rows over the window, which serve every head; every loop then
/// runs along the window, contiguous, so it vectorises. In parallel over faces.
#[derive(Debug, Clone, Copy)]
struct AttendFolded {
    scale: f32,
}

/// `a . b` in eight independent sums, which the compiler keeps in one vector register.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in a8.zip(b8) {
        for l in 0..8 {
            lanes[l] += x[l] * y[l];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

impl candle_core::CustomOp3 for AttendFolded {
    fn name(&self) -> &'static str {
        "attend_folded"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
        s3: &candle_core::CpuStorage,
        l3: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        use rayon::prelude::*;
        let slice = |s, l| crate::nn::layers::contiguous_f32("attend_folded", s, l);
        let (g, c) = (slice(s2, l2)?, slice(s3, l3)?);
        let candle_core::CpuStorage::F32(j) = s1 else {
            candle_core::bail!("attend_folded: Jacobians must be f32");
        };
        let (f, w, nj) = l1.shape().dims3()?;
        let (offset, [sf, st, sk]) = match l1.stride() {
            &[a, b, c] => (l1.start_offset(), [a, b, c]),
            _ => candle_core::bail!("attend_folded: Jacobians must be 3-d"),
        };
        let (fg, h, ng) = l2.shape().dims3()?;
        if (fg, ng) != (f, nj) || l3.shape().dims3()? != (f, h, w) {
            candle_core::bail!(
                "attend_folded: shapes {:?}, {:?}, {:?} do not match",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let row = w + nj;
        let mut out = vec![0f32; f * h * row];
        out.par_chunks_mut(h * row).enumerate().for_each_init(
            || vec![0f32; nj * w],
            |jf, (face, o)| {
                // Frame by frame: each frame's nine values lie together in the input.
                for t in 0..w {
                    let at = offset + face * sf + t * st;
                    for k in 0..nj {
                        jf[k * w + t] = j[at + k * sk];
                    }
                }
                for (head, o) in o.chunks_exact_mut(row).enumerate() {
                    let gf = &g[(face * h + head) * nj..(face * h + head + 1) * nj];
                    let (a, sum) = o.split_at_mut(w);
                    a.copy_from_slice(&c[(face * h + head) * w..(face * h + head + 1) * w]);
                    for (&gk, jk) in gf.iter().zip(jf.chunks_exact(w)) {
                        for (x, &y) in a.iter_mut().zip(jk) {
                            *x += gk * y;
                        }
                    }
                    let max = a.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
                    let mut total = 0.0;
                    for x in a.iter_mut() {
                        *x = ((*x - max) * self.scale).exp();
                        total += *x;
                    }
                    let inv = 1.0 / total;
                    for x in a.iter_mut() {
                        *x *= inv;
                    }
                    for (s, jk) in sum.iter_mut().zip(jf.chunks_exact(w)) {
                        *s = dot(a, jk);
                    }
                }
            },
        );
        Ok((candle_core::CpuStorage::F32(out), (f, h, row).into()))
    }

    /// With `z_t = scale (J_t . g + c_t)`, `a = softmax(z)`, `s = sum_t a_t J_t` and the
    /// output's gradients `da`, `ds`: the weights' total gradient `e_t = da_t + ds . J_t`,
    /// `dz_t = a_t (e_t - sum_u a_u e_u)`, then `dc = scale dz`, `dg = scale sum_t dz_t J_t`
    /// and `dJ_t = sum over heads of scale dz_t g + a_t ds`.
    fn bwd(
        &self,
        jacobians: &Tensor,
        g: &Tensor,
        _c: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        use rayon::prelude::*;
        let (f, w, nj) = jacobians.dims3()?;
        let h = g.dim(1)?;
        let row = w + nj;
        // The Jacobians face-major and contiguous (a time-major window is copied once here).
        let j = jacobians.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let g = g.flatten_all()?.to_vec1::<f32>()?;
        let out = res.flatten_all()?.to_vec1::<f32>()?;
        let grad = grad.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let (mut dj, mut dg, mut dc) = (
            vec![0f32; f * w * nj],
            vec![0f32; f * h * nj],
            vec![0f32; f * h * w],
        );
        let scale = self.scale;
        dj.par_chunks_mut(w * nj)
            .zip(dg.par_chunks_mut(h * nj))
            .zip(dc.par_chunks_mut(h * w))
            .enumerate()
            .for_each_init(
                || vec![0f32; w],
                |dz, (face, ((dj, dg), dc))| {
                    let jf = &j[face * w * nj..(face + 1) * w * nj];
                    for head in 0..h {
                        let at = (face * h + head) * row;
                        let (a, (da, ds)) = (&out[at..at + w], grad[at..at + row].split_at(w));
                        let gh = &g[(face * h + head) * nj..(face * h + head + 1) * nj];
                        let mut mean = 0.0;
                        for ((dz, jt), (&a, &da)) in
                            dz.iter_mut().zip(jf.chunks_exact(nj)).zip(a.iter().zip(da))
                        {
                            *dz = da + dot(ds, jt);
                            mean += a * *dz;
                        }
                        for (dz, &a) in dz.iter_mut().zip(a) {
                            *dz = a * (*dz - mean);
                        }
                        let (dgh, dch) = (
                            &mut dg[head * nj..(head + 1) * nj],
                            &mut dc[head * w..(head + 1) * w],
                        );
                        for (t, (jt, djt)) in
                            jf.chunks_exact(nj).zip(dj.chunks_exact_mut(nj)).enumerate()
                        {
                            let (s, at) = (scale * dz[t], a[t]);
                            dch[t] = s;
                            for k in 0..nj {
                                dgh[k] += s * jt[k];
                                djt[k] += s * gh[k] + at * ds[k];
                            }
                        }
                    }
                },
            );
        let device = jacobians.device();
        Ok((
            Some(Tensor::from_vec(dj, (f, w, nj), device)?),
            Some(Tensor::from_vec(dg, (f, h, nj), device)?),
            Some(Tensor::from_vec(dc, (f, h, w), device)?),
        ))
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
    let scores = (q.mm(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
    let attn = softmax_last(&scores)?;
    attn.mm(&v)?.transpose(1, 2)?.reshape((f, dim))
}

/// The same as [`attend_products`] with elementwise products and sums: at inference this
/// avoids `F x heads` tiny matrix products (1 x dh by dh x W), whose per-call overhead
/// dominated the encoders.
fn attend_sums(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    let (f, w, dim) = k.dims3()?;
    let dh = dim / heads;
    let scores = (k.broadcast_mul(q)?.reshape((f, w, heads, dh))?.sum(3)? / (dh as f64).sqrt())?;
    let attn = softmax_last(&scores.transpose(1, 2)?.contiguous()?)?;
    let weights = attn.transpose(1, 2)?.unsqueeze(3)?;
    v.reshape((f, w, heads, dh))?
        .broadcast_mul(&weights)?
        .sum(1)?
        .reshape((f, dim))
}

#[cfg(test)]
mod attend_tests {
    use super::*;
    use crate::max_abs_diff;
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
        let diff = max_abs_diff(&a, &b);
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn the_folded_encoder_equals_the_plain_layer() {
        let d = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &d);
        let enc = WindowEncoder::new(9 + 8, 16, 2, 12, vb).unwrap();
        for (f, w) in [(6, 5), (3, 1)] {
            let jac = Tensor::randn(0f32, 1.0, (f, w, 9), &d).unwrap();
            let t: Vec<f32> = (0..w).map(|k| k as f32 / 8.0).collect();
            let times = time_encoding(&t, 8, &d).unwrap();
            let a = enc.forward_plain(&jac, &times).unwrap();
            let b = enc
                .forward_folded(&jac, &enc.fold(&times).unwrap())
                .unwrap();
            assert_eq!(b.dims(), &[f, 16]);
            let diff = max_abs_diff(&a, &b);
            assert!(diff < 1e-4, "{diff}");
            // The same window stored time-major `(W, F, 9)` and read through a view.
            let time_major = jac.transpose(0, 1).unwrap().contiguous().unwrap();
            let view = time_major.transpose(0, 1).unwrap();
            assert!(!view.is_contiguous() || w == 1 || f == 1);
            let c = enc
                .forward_folded(&view, &enc.fold(&times).unwrap())
                .unwrap();
            let diff = max_abs_diff(&a, &c);
            assert!(diff < 1e-4, "{diff}");
        }
        // Variables track gradients: `forward` takes either form while training.
        let jac = Tensor::randn(0f32, 1.0, (4, 3, 9), &d).unwrap();
        let times = time_encoding(&[0.0, 0.1, 0.2], 8, &d).unwrap();
        let plain = enc.forward_plain(&jac, &times).unwrap();
        let via = enc.forward(&jac, &times).unwrap();
        assert!(max_abs_diff(&plain, &via) < 1e-4);
    }

    #[test]
    fn the_folded_encoders_gradients_equal_the_plain_layers() {
        let d = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &d);
        let enc = WindowEncoder::new(9 + 8, 16, 2, 12, vb).unwrap();
        let (f, w) = (6, 5);
        // Time-major, read through a view, as the residual stage does.
        let jac = candle_core::Var::randn(0f32, 1.0, (w, f, 9), &d).unwrap();
        let view = jac.transpose(0, 1).unwrap();
        let t: Vec<f32> = (0..w).map(|k| k as f32 / 8.0).collect();
        let times = time_encoding(&t, 8, &d).unwrap();
        let weights = Tensor::randn(0f32, 1.0, (f, 16), &d).unwrap();
        let grads = |out: Tensor| {
            assert!(out.track_op(), "the encoder's output carries no gradient");
            let loss = (out * &weights).unwrap().sum_all().unwrap();
            loss.backward().unwrap()
        };
        let plain = grads(enc.forward_plain(&view, &times).unwrap());
        let folded = grads(
            enc.forward_folded(&view, &enc.fold(&times).unwrap())
                .unwrap(),
        );
        let vars = varmap.all_vars();
        assert!(vars.len() > 10);
        for x in vars.iter().map(|v| v.as_tensor()).chain([jac.as_tensor()]) {
            let (Some(a), Some(b)) = (folded.get(x), plain.get(x)) else {
                panic!(
                    "{:?}: {} {}",
                    x.dims(),
                    folded.get(x).is_some(),
                    plain.get(x).is_some()
                );
            };
            let scale = crate::max_abs(b);
            let diff = max_abs_diff(a, b);
            assert!(
                diff < 1e-4 * scale.max(1.0),
                "{:?}: {diff} of {scale}",
                x.dims()
            );
        }
    }
}
