//! The dense layer every network here is made of.
//!
//! Same parameters and names as `candle_nn::Linear` (`weight` `(out, in)`, `bias` `(out)`),
//! but while gradients are tracked the bias is added through a rank-1 matrix product instead
//! of a broadcast: candle's backward of a broadcast over many rows is a strided reduction,
//! which dominated training time on `T x F`-row inputs; the product's backward is a matrix
//! product. At inference (nothing tracked) the plain broadcast add is a single pass.
//!
//! Also here, fused kernels for what candle would run as separate passes over `T x F`-row
//! tensors (tens of megabytes per pass on a 5k-face window): for inference, the bias and
//! ReLU after a matrix product ([`Dense::forward_relu`]) and the ReLU of an outer sum
//! ([`outer_sum_relu`]); for inference and training, a whole MLP after such an outer sum, a
//! tile of rows at a time, forward and backward ([`outer_sum_mlp`]). Debug builds use the
//! plain operations ([`fused_kernels`]): there the kernels' loops are unoptimised while
//! candle (a dependency) is built at full speed, so the plain operations are the faster path
//! for the test suite. The unit tests below run the kernels themselves, and check the tiled
//! MLP's gradients against candle's autograd on the plain operations.

static FUSED_KERNELS: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(cfg!(not(debug_assertions)));

/// Whether [`Dense::forward_relu`], [`outer_sum_relu`], [`outer_sum_mlp`] and `f_P`'s output
/// use the fused kernels: by default in release builds.
pub fn fused_kernels() -> bool {
    FUSED_KERNELS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Turns the fused kernels on or off for the whole process: a benchmark's baseline, or a way
/// to rule them out when debugging. Both paths give the same results to float rounding.
pub fn set_fused_kernels(on: bool) {
    FUSED_KERNELS.store(on, std::sync::atomic::Ordering::Relaxed);
}

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

/// `y = x W^T + b` over the last dimension of `x`.
#[derive(Debug, Clone)]
pub struct Dense {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Dense {
    /// Weights with candle's default initialisation (re-seeded by
    /// [`seed_variables`](crate::nn::model::seed_variables) for training).
    pub fn new(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        let bound = 1.0 / (input as f64).sqrt();
        let weight = vb.get_with_hints(
            (output, input),
            "weight",
            candle_nn::init::DEFAULT_KAIMING_NORMAL,
        )?;
        let bias = vb.get_with_hints(
            output,
            "bias",
            Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        Ok(Self {
            weight,
            bias: Some(bias),
        })
    }

    /// Without a bias.
    pub fn no_bias(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints(
                (output, input),
                "weight",
                candle_nn::init::DEFAULT_KAIMING_NORMAL,
            )?,
            bias: None,
        })
    }

    /// Weights and bias starting at zero (so a network's output starts at zero).
    pub fn zeros(input: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get_with_hints((output, input), "weight", Init::Const(0.0))?,
            bias: Some(vb.get_with_hints(output, "bias", Init::Const(0.0))?),
        })
    }
}

impl Dense {
    /// The weight `(out, in)`.
    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// The bias `(out)`, if any.
    pub fn bias(&self) -> Option<&Tensor> {
        self.bias.as_ref()
    }
}

impl Dense {
    /// `relu(x W^T + b)`: at inference the bias and the ReLU are one pass over the product.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_relu_with(x, fused_kernels())
    }

    fn forward_relu_with(&self, x: &Tensor, fused: bool) -> Result<Tensor> {
        let tracked = !fused
            || self.weight.track_op()
            || x.track_op()
            || self.bias.as_ref().is_some_and(|b| b.track_op());
        let Some(b) = self.bias.as_ref().filter(|_| !tracked) else {
            return self.forward(x)?.relu();
        };
        self.over_rows(x, |y, _| y.apply_op2_no_bwd(b, &BiasRelu))
    }

    /// `finish(x W^T, rows)` with `x` flattened to rows of its last dimension, and the
    /// result given `x`'s leading dimensions back.
    fn over_rows(
        &self,
        x: &Tensor,
        finish: impl FnOnce(Tensor, usize) -> Result<Tensor>,
    ) -> Result<Tensor> {
        let mut dims = x.dims().to_vec();
        let input = *dims.last().unwrap_or(&0);
        let rows = x.elem_count() / input.max(1);
        let y = finish(x.reshape((rows, input))?.mm(&self.weight.t()?)?, rows)?;
        if let Some(last) = dims.last_mut() {
            *last = self.weight.dim(0)?;
        }
        y.reshape(dims)
    }
}

/// `relu(face[f] + time[t])` for `face (F, w)` and `time (T, w)`, as `(T, F, w)`: the first
/// layer of an MLP split into a per-face and a per-time part. One pass at inference.
pub fn outer_sum_relu(face: &Tensor, time: &Tensor) -> Result<Tensor> {
    outer_sum_relu_with(face, time, fused_kernels())
}

fn outer_sum_relu_with(face: &Tensor, time: &Tensor, fused: bool) -> Result<Tensor> {
    if !fused || face.track_op() || time.track_op() {
        return crate::outer_sum(face, time)?.relu();
    }
    time.contiguous()?
        .apply_op2_no_bwd(&face.contiguous()?, &OuterSumRelu)
}

/// Rows of a tile of [`outer_sum_mlp`]: with layers up to 64 wide, a tile's activations
/// (two buffers of 128 KB) stay in the core's cache from the first layer to the last
/// (measured against 64, 128 and 256 rows: 512 was as fast or faster).
pub const TILE_ROWS: usize = 512;

/// `layers[last](... relu(layers[0](relu(face[f] + time[t]))) ...)` for every frame `t` and
/// face `f`, as `(T, F, out)`: an MLP whose first layer is split into a per-face part
/// `face (F, w)` and a per-time part `time (T, w)` (both already through their halves of
/// that layer). Every layer but the last is followed by a ReLU.
///
/// In release builds the rows go through all the layers a tile at a time ([`TILE_ROWS`]),
/// each product straight into a buffer the next layer reads while it is still in cache, with
/// bias and ReLU applied in place: layer by layer, every layer's output was a fresh, zeroed
/// `T x F`-row tensor (megabytes) written and read back from memory, and its bias and ReLU a
/// further pass. While gradients are tracked the tiles run as one candle operation whose
/// backward recomputes each tile's activations and takes them back through the layers while
/// they are in cache; as candle operations, every activation, ReLU mask and gradient (zeroed,
/// then added to) of the backward pass was such a tensor too.
pub fn outer_sum_mlp(face: &Tensor, time: &Tensor, layers: &[&Dense]) -> Result<Tensor> {
    outer_sum_mlp_with(face, time, layers, fused_kernels())
}

fn outer_sum_mlp_with(
    face: &Tensor,
    time: &Tensor,
    layers: &[&Dense],
    fused: bool,
) -> Result<Tensor> {
    let (Some(last), (t, f)) = (layers.last(), (time.dim(0)?, face.dim(0)?)) else {
        candle_core::bail!("outer_sum_mlp: no layers");
    };
    let tracked = face.track_op()
        || time.track_op()
        || layers
            .iter()
            .any(|l| l.weight.track_op() || l.bias.as_ref().is_some_and(|b| b.track_op()));
    if !fused {
        let mut h = outer_sum_relu_with(face, time, fused)?.reshape((t * f, ()))?;
        for l in &layers[..layers.len() - 1] {
            h = l.forward_relu_with(&h, fused)?;
        }
        return last.forward(&h)?.reshape((t, f, ()));
    }
    let op = TiledMlp::new(face.dim(1)?, time.dim(1)?, layers)?;
    // The parameters as one vector: a custom operation has at most three inputs, and the
    // concatenation's backward hands each layer its part of the gradient.
    let mut parts = Vec::with_capacity(2 * layers.len());
    for l in layers {
        parts.push(l.weight.flatten_all()?);
        parts.extend(l.bias.clone());
    }
    let params = Tensor::cat(&parts, 0)?;
    let (face, time) = (face.contiguous()?, time.contiguous()?);
    if tracked {
        face.apply_op3(&time, &params, op)
    } else {
        face.apply_op3_no_bwd(&time, &params, &op)
    }
}

/// [`outer_sum_mlp`]'s tiles as a candle operation on `face (F, w)`, `time (T, w)` and the
/// layers' parameters as one vector (each layer's row-major weight, then its bias).
#[derive(Debug, Clone)]
struct TiledMlp {
    /// `(out, input, has_bias)` per layer.
    layers: Vec<(usize, usize, bool)>,
}

impl TiledMlp {
    fn new(face_w: usize, time_w: usize, layers: &[&Dense]) -> Result<Self> {
        if face_w != time_w {
            candle_core::bail!("outer_sum_mlp: widths {face_w} and {time_w} differ");
        }
        let mut width = face_w;
        let mut shapes = Vec::with_capacity(layers.len());
        for l in layers {
            let (out, input) = l.weight.dims2()?;
            if input != width {
                candle_core::bail!("outer_sum_mlp: a layer of {input} inputs after {width}");
            }
            shapes.push((out, input, l.bias.is_some()));
            width = out;
        }
        Ok(Self { layers: shapes })
    }

    /// The layers' slices of `params`, checking its length.
    fn views<'a>(&self, params: &'a [f32]) -> Result<Vec<LayerData<'a>>> {
        let mut rest = params;
        let mut views = Vec::with_capacity(self.layers.len());
        for &(out, input, has_bias) in &self.layers {
            let len = out * input + if has_bias { out } else { 0 };
            if rest.len() < len {
                candle_core::bail!("outer_sum_mlp: {} parameters is too few", params.len());
            }
            let (weight, tail) = rest.split_at(out * input);
            let (bias, tail) = tail.split_at(len - out * input);
            views.push(LayerData {
                weight,
                bias: has_bias.then_some(bias),
                out,
                input,
            });
            rest = tail;
        }
        if !rest.is_empty() {
            candle_core::bail!("outer_sum_mlp: {} parameters is too many", params.len());
        }
        Ok(views)
    }

    fn out_width(&self) -> usize {
        self.layers.last().map_or(0, |l| l.0)
    }

    fn widest(&self, w: usize) -> usize {
        self.layers
            .iter()
            .map(|l| l.0)
            .chain([w])
            .max()
            .unwrap_or(w)
    }
}

/// The f32 slice of a tensor the caller made contiguous (the backward pass's inputs).
fn tensor_f32<R>(t: &Tensor, read: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        candle_core::Storage::Cpu(cpu) => read(contiguous_f32("outer_sum_mlp", cpu, layout)?),
        _ => candle_core::bail!("outer_sum_mlp: fused kernels run on the CPU"),
    }
}

impl candle_core::CustomOp3 for TiledMlp {
    fn name(&self) -> &'static str {
        "outer_sum_mlp"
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
        let face = contiguous_f32("outer_sum_mlp", s1, l1)?;
        let time = contiguous_f32("outer_sum_mlp", s2, l2)?;
        let views = self.views(contiguous_f32("outer_sum_mlp", s3, l3)?)?;
        let ((f, w), (t, _)) = (l1.shape().dims2()?, l2.shape().dims2()?);
        let out_w = self.out_width();
        let mut out = vec![0f32; t * f * out_w];
        use rayon::prelude::*;
        let widest = self.widest(w);
        out.par_chunks_mut(TILE_ROWS * out_w)
            .enumerate()
            .for_each_init(
                || {
                    (
                        vec![0f32; TILE_ROWS * widest],
                        vec![0f32; TILE_ROWS * widest],
                    )
                },
                |(a, b), (tile, o)| {
                    let rows = o.len() / out_w;
                    outer_sum_tile(face, time, f, w, tile * TILE_ROWS, rows, a);
                    for (l, layer) in views.iter().enumerate() {
                        let is_last = l + 1 == views.len();
                        let dst: &mut [f32] = if is_last { &mut *o } else { &mut *b };
                        dense_tile(layer, a, rows, dst, !is_last);
                        if !is_last {
                            std::mem::swap(a, b);
                        }
                    }
                },
            );
        Ok((candle_core::CpuStorage::F32(out), (t, f, out_w).into()))
    }

    fn bwd(
        &self,
        face: &Tensor,
        time: &Tensor,
        params: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let ((f, w), (t, _)) = (face.dims2()?, time.dims2()?);
        let (d_face, d_time, d_params) = tensor_f32(face, |fs| {
            tensor_f32(time, |ts| {
                tensor_f32(params, |ps| {
                    tensor_f32(&grad, |gs| {
                        self.backward(fs, ts, &self.views(ps)?, (t, f, w), gs)
                    })
                })
            })
        })?;
        let device = face.device();
        Ok((
            Some(Tensor::from_vec(d_face, (f, w), device)?),
            Some(Tensor::from_vec(d_time, (t, w), device)?),
            Some(Tensor::from_vec(d_params, params.elem_count(), device)?),
        ))
    }
}

/// Fixed groups of tiles whose gradients are summed apart and then in order, so the result
/// does not depend on the number of threads or on which thread ran what.
const GRADIENT_GROUPS: usize = 8;

impl TiledMlp {
    /// Gradients of `face`, `time` and the parameters from the output's gradient `grad`.
    fn backward(
        &self,
        face: &[f32],
        time: &[f32],
        views: &[LayerData],
        (t, f, w): (usize, usize, usize),
        grad: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        use rayon::prelude::*;
        let out_w = self.out_width();
        if grad.len() != t * f * out_w {
            candle_core::bail!("outer_sum_mlp: a gradient of {} values", grad.len());
        }
        let n_params: usize = views
            .iter()
            .map(|v| v.weight.len() + v.bias.map_or(0, <[f32]>::len))
            .sum();
        let tiles = (t * f).div_ceil(TILE_ROWS);
        let widest = self.widest(w);
        let groups: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = (0..GRADIENT_GROUPS)
            .into_par_iter()
            .map(|g| {
                let (mut d_face, mut d_time) = (vec![0f32; f * w], vec![0f32; t * w]);
                let mut d_params = vec![0f32; n_params];
                // Activations of every layer's input (the first: relu(face + time)).
                let mut acts: Vec<Vec<f32>> = std::iter::once(w)
                    .chain(views.iter().map(|v| v.out))
                    .take(views.len())
                    .map(|width| vec![0f32; TILE_ROWS * width])
                    .collect();
                let (mut g_cur, mut g_prev) = (
                    vec![0f32; TILE_ROWS * widest],
                    vec![0f32; TILE_ROWS * widest],
                );
                for tile in (g * tiles / GRADIENT_GROUPS)..((g + 1) * tiles / GRADIENT_GROUPS) {
                    let first = tile * TILE_ROWS;
                    let rows = TILE_ROWS.min(t * f - first);
                    outer_sum_tile(face, time, f, w, first, rows, &mut acts[0]);
                    for l in 0..views.len() - 1 {
                        let (src, dst) = acts.split_at_mut(l + 1);
                        dense_tile(&views[l], &src[l], rows, &mut dst[0], true);
                    }
                    g_cur[..rows * out_w]
                        .copy_from_slice(&grad[first * out_w..(first + rows) * out_w]);
                    let mut offset = n_params;
                    for (l, layer) in views.iter().enumerate().rev() {
                        let (n, k) = (layer.out, layer.input);
                        offset -= layer.weight.len() + layer.bias.map_or(0, <[f32]>::len);
                        let (d_w, d_b) = d_params[offset..].split_at_mut(n * k);
                        let (g, a) = (&g_cur[..rows * n], &acts[l][..rows * k]);
                        // SAFETY (both products): `g` is `rows x n`, `a` `rows x k`, the
                        // weight `n x k`, `d_w` `n x k` and `g_prev` at least `rows x k`, all
                        // row-major; the destinations overlap no input.
                        unsafe {
                            // dW += g^T a
                            gemm::gemm(
                                n,
                                k,
                                rows,
                                d_w.as_mut_ptr(),
                                1,
                                k as isize,
                                true,
                                g.as_ptr(),
                                n as isize,
                                1,
                                a.as_ptr(),
                                1,
                                k as isize,
                                1.0,
                                1.0,
                                false,
                                false,
                                false,
                                gemm::Parallelism::None,
                            );
                            // the layer's input gradient g W
                            gemm::gemm(
                                rows,
                                k,
                                n,
                                g_prev.as_mut_ptr(),
                                1,
                                k as isize,
                                false,
                                g.as_ptr(),
                                1,
                                n as isize,
                                layer.weight.as_ptr(),
                                1,
                                k as isize,
                                0.0,
                                1.0,
                                false,
                                false,
                                false,
                                gemm::Parallelism::None,
                            );
                        }
                        if layer.bias.is_some() {
                            for row in g.chunks_exact(n) {
                                d_b[..n].iter_mut().zip(row).for_each(|(d, g)| *d += g);
                            }
                        }
                        // Every layer's input is a ReLU's output: no gradient where it is 0.
                        // A select rather than a branch, so that the loop vectorises (the
                        // branch was a fifth of an NJF training step).
                        for (d, a) in g_prev[..rows * k].iter_mut().zip(a) {
                            *d = if *a <= 0.0 { 0.0 } else { *d };
                        }
                        std::mem::swap(&mut g_cur, &mut g_prev);
                    }
                    for (i, g0) in g_cur[..rows * w].chunks_exact(w).enumerate() {
                        let (tk, fk) = ((first + i) / f, (first + i) % f);
                        let df = &mut d_face[fk * w..(fk + 1) * w];
                        df.iter_mut().zip(g0).for_each(|(d, g)| *d += g);
                        let dt = &mut d_time[tk * w..(tk + 1) * w];
                        dt.iter_mut().zip(g0).for_each(|(d, g)| *d += g);
                    }
                }
                (d_face, d_time, d_params)
            })
            .collect();
        let mut sums = groups.into_iter();
        let mut total = sums.next().unwrap_or_default();
        for (a, b, c) in sums {
            let add =
                |x: &mut Vec<f32>, y: Vec<f32>| x.iter_mut().zip(y).for_each(|(x, y)| *x += y);
            add(&mut total.0, a);
            add(&mut total.1, b);
            add(&mut total.2, c);
        }
        Ok(total)
    }
}

/// Rows `first..first + rows` of `relu(face[f] + time[t])` (rows ordered frame-major) into
/// `dst`.
fn outer_sum_tile(
    face: &[f32],
    time: &[f32],
    f: usize,
    w: usize,
    first: usize,
    rows: usize,
    dst: &mut [f32],
) {
    for (i, x) in dst.chunks_exact_mut(w).take(rows).enumerate() {
        let (tk, fk) = ((first + i) / f, (first + i) % f);
        let (fr, tr) = (&face[fk * w..(fk + 1) * w], &time[tk * w..(tk + 1) * w]);
        for ((x, p), q) in x.iter_mut().zip(fr).zip(tr) {
            *x = (p + q).max(0.0);
        }
    }
}

/// `dst = src W^T + b` for `rows` rows, followed by the ReLU if `relu`.
fn dense_tile(layer: &LayerData, src: &[f32], rows: usize, dst: &mut [f32], relu: bool) {
    let (n, k) = (layer.out, layer.input);
    assert!(src.len() >= rows * k && dst.len() >= rows * n && layer.weight.len() == n * k);
    // SAFETY: `src` holds `rows x k` values, the weight is `n x k` and `dst` at least
    // `rows x n`, all row-major (checked above); `dst` overlaps neither input.
    unsafe {
        gemm::gemm(
            rows,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            src.as_ptr(),
            1,
            k as isize,
            layer.weight.as_ptr(),
            k as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    for y in dst[..rows * n].chunks_exact_mut(n) {
        match (layer.bias, relu) {
            (Some(bias), true) => y
                .iter_mut()
                .zip(bias)
                .for_each(|(y, b)| *y = (*y + b).max(0.0)),
            (Some(bias), false) => y.iter_mut().zip(bias).for_each(|(y, b)| *y += b),
            (None, true) => y.iter_mut().for_each(|y| *y = y.max(0.0)),
            (None, false) => {}
        }
    }
}

/// A dense layer's parameters as slices, for [`outer_sum_mlp`]'s tiles.
struct LayerData<'a> {
    /// `(out, input)`, row-major.
    weight: &'a [f32],
    bias: Option<&'a [f32]>,
    out: usize,
    input: usize,
}

/// A vector of `len` values written in parallel, `chunk` at a time, by `fill(k, chunk_k)`,
/// which must write every element of its chunk: the output of a fused kernel, without
/// zeroing it first (zeroing was a sixth of the primary stage).
pub(crate) fn par_fill(
    len: usize,
    chunk: usize,
    fill: impl Fn(usize, &mut [std::mem::MaybeUninit<f32>]) + Sync,
) -> Vec<f32> {
    use rayon::prelude::*;
    let mut out = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(k, c)| fill(k, c));
    // SAFETY: the chunks cover `0..len` and `fill` writes every element of each.
    unsafe { out.set_len(len) };
    out
}

/// The f32 data of a contiguous CPU tensor (the inputs of a fused kernel); `op` names the
/// kernel in the error.
pub(crate) fn contiguous_f32<'a>(
    op: &str,
    s: &'a candle_core::CpuStorage,
    l: &candle_core::Layout,
) -> Result<&'a [f32]> {
    match (s, l.contiguous_offsets()) {
        (candle_core::CpuStorage::F32(d), Some((a, b))) => Ok(&d[a..b]),
        _ => candle_core::bail!("{op}: inputs must be contiguous f32 tensors"),
    }
}

/// `relu(y + b)` over the rows of `y (rows, n)`, `b (n)`.
struct BiasRelu;

impl candle_core::CustomOp2 for BiasRelu {
    fn name(&self) -> &'static str {
        "bias_relu"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let (y, b) = (
            contiguous_f32("bias_relu", s1, l1)?,
            contiguous_f32("bias_relu", s2, l2)?,
        );
        let (rows, n) = l1.shape().dims2()?;
        if b.len() != n {
            candle_core::bail!("bias_relu: a bias of {} for rows of {n}", b.len());
        }
        let block = n * 256;
        let out = par_fill(rows * n, block, |k, o| {
            let y = &y[k * block..(k * block + o.len())];
            for (o, y) in o.chunks_exact_mut(n).zip(y.chunks_exact(n)) {
                for ((o, y), b) in o.iter_mut().zip(y).zip(b) {
                    o.write((y + b).max(0.0));
                }
            }
        });
        Ok((candle_core::CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `relu(face[f] + time[t])`: first argument `time (T, w)`, second `face (F, w)`.
struct OuterSumRelu;

impl candle_core::CustomOp2 for OuterSumRelu {
    fn name(&self) -> &'static str {
        "outer_sum_relu"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let (time, face) = (
            contiguous_f32("outer_sum_relu", s1, l1)?,
            contiguous_f32("outer_sum_relu", s2, l2)?,
        );
        let ((t, w), (f, wf)) = (l1.shape().dims2()?, l2.shape().dims2()?);
        if w != wf {
            candle_core::bail!("outer_sum_relu: widths {w} and {wf} differ");
        }
        let out = par_fill(t * f * w, f * w, |k, o| {
            let tk = &time[k * w..(k + 1) * w];
            for (o, fr) in o.chunks_exact_mut(w).zip(face.chunks_exact(w)) {
                for ((o, a), b) in o.iter_mut().zip(fr).zip(tk) {
                    o.write((a + b).max(0.0));
                }
            }
        });
        Ok((candle_core::CpuStorage::F32(out), (t, f, w).into()))
    }
}

/// Matrix products for inference that need nothing of the process environment.
///
/// Candle's CPU matmul asks for the number of physical cores before every product unless
/// `RAYON_NUM_THREADS` is set (on Linux, a read of `/proc/cpuinfo`): with 8 characters on 2
/// cores that made a window 110 ms where it takes 82-91 with the variable set
/// (BENCHMARKS.md), and a library cannot set a variable for a game without `unsafe`. So
/// untracked products go straight to candle's own kernels (`gemm`) with the thread count of
/// the rayon pool they run in; while gradients are tracked it is candle's matmul as it is,
/// so training does not change.
pub trait MatMul {
    /// `self.matmul(rhs)`: batched `(..., m, k) x (..., k, n)`, the same batch dims on both.
    fn mm(&self, rhs: &Tensor) -> Result<Tensor>;
}

impl MatMul for Tensor {
    fn mm(&self, rhs: &Tensor) -> Result<Tensor> {
        let plain = |t: &Tensor| t.device().is_cpu() && t.dtype() == candle_core::DType::F32;
        if self.track_op() || rhs.track_op() || !plain(self) || !plain(rhs) {
            return self.matmul(rhs);
        }
        let collapsed = |t: &Tensor| -> Result<Tensor> {
            Ok(if batch_stride(t.layout()).is_some() {
                t.clone()
            } else {
                t.contiguous()?
            })
        };
        collapsed(self)?.apply_op2_no_bwd(&collapsed(rhs)?, &Product)
    }
}

/// The one stride that steps from matrix to matrix over all the batch dims of a layout of
/// rank 2 or more, if there is one (0 for no batch).
fn batch_stride(layout: &candle_core::Layout) -> Option<usize> {
    let (dims, strides) = (layout.dims(), layout.stride());
    let r = dims.len();
    if r < 2 {
        return None;
    }
    let mut step: Option<(usize, usize)> = None; // (stride, count so far)
    for i in (0..r - 2).rev() {
        if dims[i] == 1 {
            continue;
        }
        step = match step {
            None => Some((strides[i], dims[i])),
            Some((s, count)) if strides[i] == s * count => Some((s, count * dims[i])),
            Some(_) => return None,
        };
    }
    Some(step.map_or(0, |(s, _)| s))
}

/// The product of [`MatMul::mm`].
struct Product;

impl candle_core::CustomOp2 for Product {
    fn name(&self) -> &'static str {
        "matmul"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let (candle_core::CpuStorage::F32(a), candle_core::CpuStorage::F32(b)) = (s1, s2) else {
            candle_core::bail!("matmul: f32 tensors only");
        };
        let (da, db) = (l1.dims(), l2.dims());
        let r = da.len();
        if r < 2 || db.len() != r || da[..r - 2] != db[..r - 2] || da[r - 1] != db[r - 2] {
            candle_core::bail!(
                "matmul: shapes {:?} and {:?} do not multiply",
                l1.shape(),
                l2.shape()
            );
        }
        let (m, k, n) = (da[r - 2], da[r - 1], db[r - 1]);
        let batch: usize = da[..r - 2].iter().product();
        let (Some(ba), Some(bb)) = (batch_stride(l1), batch_stride(l2)) else {
            candle_core::bail!("matmul: batch dims that do not collapse to one stride");
        };
        let (sa, sb) = (l1.stride(), l2.stride());
        // The last element each operand's matrices reach, checked against its storage.
        let last = |offset: usize, bs: usize, rows: usize, cols: usize, s: &[usize]| {
            offset + (batch - 1) * bs + (rows - 1) * s[r - 2] + (cols - 1) * s[r - 1]
        };
        let mut dims = da[..r - 1].to_vec();
        dims.push(n);
        let mut out = vec![0f32; batch * m * n];
        if batch * m * n == 0 || k == 0 {
            return Ok((candle_core::CpuStorage::F32(out), dims.into()));
        }
        if last(l1.start_offset(), ba, m, k, sa) >= a.len()
            || last(l2.start_offset(), bb, k, n, sb) >= b.len()
        {
            candle_core::bail!("matmul: a layout past its storage");
        }
        let threads = rayon::current_num_threads();
        let parallelism = if threads > 1 {
            gemm::Parallelism::Rayon(threads)
        } else {
            gemm::Parallelism::None
        };
        for (i, dst) in out.chunks_exact_mut(m * n).enumerate() {
            let (lhs, rhs) = (
                &a[l1.start_offset() + i * ba..],
                &b[l2.start_offset() + i * bb..],
            );
            // SAFETY: `dst` is `m x n` row-major; every element of `lhs` (`m x k` at strides
            // `sa`) and `rhs` (`k x n` at `sb`) is within its storage (checked above); `dst`
            // is a fresh buffer overlapping neither.
            unsafe {
                gemm::gemm(
                    m,
                    n,
                    k,
                    dst.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    lhs.as_ptr(),
                    sa[r - 1] as isize,
                    sa[r - 2] as isize,
                    rhs.as_ptr(),
                    sb[r - 1] as isize,
                    sb[r - 2] as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    parallelism,
                );
            }
        }
        Ok((candle_core::CpuStorage::F32(out), dims.into()))
    }
}

impl Module for Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.over_rows(x, |y, rows| {
            let Some(b) = &self.bias else { return Ok(y) };
            if self.weight.track_op() || b.track_op() || x.track_op() {
                // Training: a rank-1 product, whose backward is fast (see the module docs).
                let ones = Tensor::ones((rows, 1), x.dtype(), x.device())?;
                y + ones.matmul(&b.unsqueeze(0)?)?
            } else {
                y.broadcast_add(b)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::max_abs_diff;
    use candle_core::{DType, Device};
    use std::collections::HashMap;

    #[test]
    fn the_product_equals_candles_matmul_on_every_layout() {
        let d = Device::Cpu;
        let r = |dims: &[usize]| Tensor::randn(0f32, 1.0, dims, &d).unwrap();
        let a4 = r(&[2, 3, 5, 7]);
        let cases: Vec<(Tensor, Tensor)> = vec![
            (r(&[5, 7]), r(&[7, 4])),
            // A transposed right side, as a dense layer's weight is used.
            (r(&[5, 7]), r(&[4, 7]).t().unwrap()),
            (r(&[3, 5, 7]), r(&[3, 7, 4])),
            // Attention's scores: transposed last dims of a 4-D tensor.
            (
                a4.clone(),
                a4.transpose(2, 3).unwrap().contiguous().unwrap(),
            ),
            (a4.clone(), r(&[2, 3, 5, 7]).transpose(2, 3).unwrap()),
            // A batch dim cut out of a bigger one: strides that do not collapse.
            (r(&[2, 6, 5, 7]).narrow(1, 1, 3).unwrap(), r(&[2, 3, 7, 4])),
            (r(&[1, 5, 7]), r(&[1, 7, 1])),
        ];
        for (a, b) in &cases {
            let ours = a.mm(b).unwrap();
            let theirs = a.contiguous().unwrap().matmul(b).unwrap();
            assert_eq!(ours.dims(), theirs.dims());
            assert!(
                max_abs_diff(&ours, &theirs) < 1e-5,
                "{:?} x {:?}",
                a.dims(),
                b.dims()
            );
        }
        assert!(
            r(&[5, 7]).mm(&r(&[6, 4])).is_err(),
            "shapes that do not multiply"
        );
        // Tracked: candle's own product, so gradients flow.
        let v = candle_core::Var::from_tensor(&r(&[5, 7])).unwrap();
        let b = r(&[7, 4]);
        let grads = v
            .as_tensor()
            .mm(&b)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g = grads.get(v.as_tensor()).unwrap();
        let expected = b
            .sum(1)
            .unwrap()
            .unsqueeze(0)
            .unwrap()
            .broadcast_as((5, 7))
            .unwrap();
        assert!(max_abs_diff(g, &expected.contiguous().unwrap()) < 1e-5);
    }

    #[test]
    fn the_fused_kernels_equal_the_plain_operations() {
        let d = Device::Cpu;
        let tensors: HashMap<String, Tensor> = [
            ("weight", Tensor::randn(0f32, 1.0, (7, 5), &d).unwrap()),
            ("bias", Tensor::randn(0f32, 1.0, 7, &d).unwrap()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let dense = Dense::new(5, 7, VarBuilder::from_tensors(tensors, DType::F32, &d)).unwrap();
        // More rows than one parallel block, and a leading batch dimension.
        let x = Tensor::randn(0f32, 1.0, (3, 301, 5), &d).unwrap();
        let fused = dense.forward_relu_with(&x, true).unwrap();
        assert_eq!(fused.dims(), &[3, 301, 7]);
        let plain = dense.forward(&x).unwrap().relu().unwrap();
        assert!(max_abs_diff(&fused, &plain) < 1e-6);
        // About half the values are clamped, so the ReLU is really applied.
        let zeros = fused.eq(0f32).unwrap().to_dtype(DType::F32).unwrap();
        let share = zeros.mean_all().unwrap().to_scalar::<f32>().unwrap();
        assert!((0.2..0.8).contains(&share), "{share}");

        let face = Tensor::randn(0f32, 1.0, (11, 4), &d).unwrap();
        let time = Tensor::randn(0f32, 1.0, (3, 4), &d).unwrap();
        let fused = outer_sum_relu_with(&face, &time, true).unwrap();
        let plain = face
            .unsqueeze(0)
            .unwrap()
            .broadcast_add(&time.unsqueeze(1).unwrap())
            .unwrap()
            .relu()
            .unwrap();
        assert_eq!(fused.dims(), &[3, 11, 4]);
        assert!(max_abs_diff(&fused, &plain) < 1e-6);
    }

    #[test]
    fn the_tiled_mlps_gradients_equal_autograds() {
        let d = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
        let layers = [
            Dense::new(6, 10, vb.pp("a")).unwrap(),
            Dense::no_bias(10, 7, vb.pp("b")).unwrap(),
            Dense::new(7, 9, vb.pp("c")).unwrap(),
        ];
        let refs: Vec<&Dense> = layers.iter().collect();
        // 3 x 301 rows: a tile and a part, in two of the gradient groups, and frames that
        // start inside a tile.
        let face = candle_core::Var::randn(0f32, 1.0, (301, 6), &d).unwrap();
        let time = candle_core::Var::randn(0f32, 1.0, (3, 6), &d).unwrap();
        let weights = Tensor::randn(0f32, 1.0, (3, 301, 9), &d).unwrap();
        let grads = |fused: bool| {
            let out = outer_sum_mlp_with(face.as_tensor(), time.as_tensor(), &refs, fused).unwrap();
            let loss = (&out * &weights).unwrap().sum_all().unwrap();
            (out, loss.backward().unwrap())
        };
        let ((tiled, g_tiled), (plain, g_plain)) = (grads(true), grads(false));
        assert!(max_abs_diff(&tiled, &plain) < 1e-5);
        let mut checked = vec![face.as_tensor().clone(), time.as_tensor().clone()];
        for l in &layers {
            checked.push(l.weight.clone());
            checked.extend(l.bias.clone());
        }
        assert_eq!(checked.len(), 7);
        for x in &checked {
            let (a, b) = (g_tiled.get(x).unwrap(), g_plain.get(x).unwrap());
            let scale = crate::max_abs(b);
            assert!(scale > 1e-3, "a parameter without gradient");
            assert!(max_abs_diff(a, b) < 1e-4 * scale.max(1.0), "{:?}", x.dims());
        }
    }

    #[test]
    fn the_tiled_mlp_equals_the_layers_one_by_one() {
        let d = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &d);
        let layers = [
            Dense::new(6, 10, vb.pp("a")).unwrap(),
            Dense::no_bias(10, 7, vb.pp("b")).unwrap(),
            Dense::new(7, 9, vb.pp("c")).unwrap(),
        ];
        // The last layer's bias starts non-zero, so adding it is checked too.
        let layers: Vec<Dense> = layers
            .into_iter()
            .map(|l| Dense {
                weight: l.weight.detach(),
                bias: l.bias.map(|b| (b.detach() + 0.5).unwrap()),
            })
            .collect();
        let refs: Vec<&Dense> = layers.iter().collect();
        // 3 x 301 rows: one full tile and a part of a second.
        let face = Tensor::randn(0f32, 1.0, (301, 6), &d).unwrap();
        let time = Tensor::randn(0f32, 1.0, (3, 6), &d).unwrap();
        let tiled = outer_sum_mlp_with(&face, &time, &refs, true).unwrap();
        let plain = outer_sum_mlp_with(&face, &time, &refs, false).unwrap();
        assert_eq!(tiled.dims(), &[3, 301, 9]);
        assert_eq!(plain.dims(), &[3, 301, 9]);
        let scale = plain
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(scale > 0.1, "{scale}");
        assert!(max_abs_diff(&tiled, &plain) < 1e-5 * scale);
        // A row by hand: frame 2, face 300.
        let x = (face.get(300).unwrap() + time.get(2).unwrap())
            .unwrap()
            .relu()
            .unwrap();
        let mut h = x.unsqueeze(0).unwrap();
        for (i, l) in layers.iter().enumerate() {
            h = l.forward(&h).unwrap();
            if i < 2 {
                h = h.relu().unwrap();
            }
        }
        let row = tiled
            .get(2)
            .unwrap()
            .get(300)
            .unwrap()
            .unsqueeze(0)
            .unwrap();
        assert!(max_abs_diff(&row, &h) < 1e-5 * scale);
    }
}
