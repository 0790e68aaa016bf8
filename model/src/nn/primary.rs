//! Primary posing `f_P` (paper eq. 4-5): `J^P_t = J_0 + f_P(J_0, M_t, C)`, per frame and face,
//! no memory. This is also the NJF baseline when used alone.
//!
//! A 4-layer MLP (three ReLU layers, linear last layer initialised to zero so training starts
//! at the rest pose). Its first layer is split into a per-face part (`J_0`, `C`: fixed for a
//! character, computed once) and a per-frame part (`M_t`: shared by all faces), which is
//! exactly the same affine map as one layer over the concatenation.
//!
//! Where the MLP's output goes is a choice ([`PrimaryOutput`]): added to `J_0` as it
//! stands (the paper's literal form, and the shipped weights' before the choice existed),
//! or taken as a 3x3 matrix `D` and applied to the rest frame, `J^P = J_0 + D J_0`. The
//! second is still a function of `J_0`, `M_t` and `C`, but it lets the MLP say how each
//! face turns in body coordinates (for a face that follows one bone, `D = R_bone - I`)
//! instead of having to multiply its pose inputs with its `J_0` inputs itself, which a
//! narrow ReLU MLP learns slowly.

use crate::nn::layers::{Dense, outer_sum_mlp};
use candle_core::Module;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// How the output of `f_P` makes `J^P` (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrimaryOutput {
    /// `J^P = J_0 + f`, the nine outputs read as a row-major 3x3.
    #[default]
    Additive,
    /// `J^P = J_0 + D J_0`, `D` the nine outputs read as a row-major 3x3.
    LeftMultiplied,
}

/// The primary posing network.
#[derive(Debug, Clone)]
pub struct PrimaryNet {
    face_in: Dense,
    pose_in: Dense,
    hidden: [Dense; 2],
    out: Dense,
    output: PrimaryOutput,
}

impl PrimaryNet {
    /// `face_dim` = 9 + |C|, `pose_dim` = |M_t|, `widths` the three hidden widths.
    pub fn new(
        face_dim: usize,
        pose_dim: usize,
        widths: [usize; 3],
        output: PrimaryOutput,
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
            output,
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
        let [h1, h2] = &self.hidden;
        let delta = outer_sum_mlp(face_part, &pose, &[h1, h2, &self.out])?;
        debug_assert_eq!(delta.dims(), &[t, f, 9]);
        if crate::nn::layers::fused_kernels() || !delta.track_op() {
            // `D J_0` and `+ J_0` in one pass.
            return finish_output(&delta, j0, self.output);
        }
        let delta = match self.output {
            PrimaryOutput::Additive => delta,
            PrimaryOutput::LeftMultiplied => left_multiply(&delta, j0)?,
        };
        delta.broadcast_add(&j0.unsqueeze(0)?)
    }
}

/// `D J_0` per frame and face: `d (T, F, 9)` and `j0 (F, 9)`, both row-major 3x3, to
/// `(T, F, 9)`. Three broadcast products over the inner index rather than `T F` tiny matrix
/// products.
pub fn left_multiply(d: &Tensor, j0: &Tensor) -> Result<Tensor> {
    let (t, f, _) = d.dims3()?;
    let d = d.reshape((t, f, 3, 3))?;
    let j = j0.reshape((1, f, 3, 3))?;
    let mut out: Option<Tensor> = None;
    for k in 0..3 {
        // out[i][j] += d[i][k] * j0[k][j]
        let term = d.narrow(3, k, 1)?.broadcast_mul(&j.narrow(2, k, 1)?)?;
        out = Some(match out {
            None => term,
            Some(o) => (o + term)?,
        });
    }
    out.expect("three terms").reshape((t, f, 9))
}

/// `J_0 + D` or `J_0 + D J_0` for `D (T, F, 9)` and `j0 (F, 9)` (row-major 3x3s) in one
/// pass: [`PrimaryNet::forward`]'s last step, which as candle operations was six passes over
/// `T x F x 9` forward, and broadcast products and strided sums backward (a tenth of an NJF
/// training step). The gradient reaches `D` only: `J_0` is the rest pose's, not learned.
fn finish_output(delta: &Tensor, j0: &Tensor, mode: PrimaryOutput) -> Result<Tensor> {
    let (delta, j0) = (delta.contiguous()?, j0.contiguous()?);
    if delta.track_op() {
        delta.apply_op2(&j0, FinishOutput(mode))
    } else {
        delta.apply_op2_no_bwd(&j0, &FinishOutput(mode))
    }
}

struct FinishOutput(PrimaryOutput);

impl candle_core::CustomOp2 for FinishOutput {
    fn name(&self) -> &'static str {
        "primary_output"
    }

    fn cpu_fwd(
        &self,
        s1: &candle_core::CpuStorage,
        l1: &candle_core::Layout,
        s2: &candle_core::CpuStorage,
        l2: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let data = |s, l| crate::nn::layers::contiguous_f32("primary_output", s, l);
        let (delta, j0) = (data(s1, l1)?, data(s2, l2)?);
        let (t, f, nine) = l1.shape().dims3()?;
        if nine != 9 || j0.len() != f * 9 {
            candle_core::bail!(
                "primary_output: shapes {:?}, {:?} do not match",
                l1.shape(),
                l2.shape()
            );
        }
        let mode = self.0;
        let out = crate::nn::layers::par_fill(t * f * 9, f * 9, |frame, o| {
            let r = &delta[frame * f * 9..(frame + 1) * f * 9];
            for ((o, d), j) in o
                .chunks_exact_mut(9)
                .zip(r.chunks_exact(9))
                .zip(j0.chunks_exact(9))
            {
                for row in 0..3 {
                    for col in 0..3 {
                        let v = match mode {
                            PrimaryOutput::Additive => d[3 * row + col],
                            PrimaryOutput::LeftMultiplied => {
                                (0..3).map(|k| d[3 * row + k] * j[3 * k + col]).sum::<f32>()
                            }
                        };
                        o[3 * row + col].write(j[3 * row + col] + v);
                    }
                }
            }
        });
        Ok((candle_core::CpuStorage::F32(out), (t, f, 9).into()))
    }

    fn bwd(
        &self,
        _delta: &Tensor,
        j0: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let d_delta = match self.0 {
            PrimaryOutput::Additive => grad.clone(),
            // d(D J_0) / dD applied to G: G J_0^T per frame and face.
            PrimaryOutput::LeftMultiplied => {
                let (t, f, _) = grad.dims3()?;
                let (g, j) = (grad.contiguous()?.flatten_all()?, j0.flatten_all()?);
                let (g, j) = (g.to_vec1::<f32>()?, j.to_vec1::<f32>()?);
                let out = crate::nn::layers::par_fill(t * f * 9, f * 9, |frame, o| {
                    let g = &g[frame * f * 9..(frame + 1) * f * 9];
                    for ((o, g), j) in o
                        .chunks_exact_mut(9)
                        .zip(g.chunks_exact(9))
                        .zip(j.chunks_exact(9))
                    {
                        for row in 0..3 {
                            for k in 0..3 {
                                let v = (0..3).map(|c| g[3 * row + c] * j[3 * k + c]).sum::<f32>();
                                o[3 * row + k].write(v);
                            }
                        }
                    }
                });
                Tensor::from_vec(out, (t, f, 9), grad.device())?
            }
        };
        Ok((Some(d_delta), None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::poisson::{mat3_from_row_major, mat3_to_row_major};
    use candle_core::Device;
    use glam::{DMat3, DVec3};

    #[test]
    fn the_fused_output_at_inference_equals_the_training_graph() {
        let d = Device::Cpu;
        for output in [PrimaryOutput::Additive, PrimaryOutput::LeftMultiplied] {
            let varmap = candle_nn::VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &d);
            let tracked = PrimaryNet::new(12, 6, [8, 8, 4], output, vb).unwrap();
            // The last layer starts at zero; give every variable random values.
            let mut plain = std::collections::HashMap::new();
            for (name, var) in varmap.data().lock().unwrap().iter() {
                let value = Tensor::randn(0f32, 0.5, var.dims(), &d).unwrap();
                var.set(&value).unwrap();
                plain.insert(name.clone(), value);
            }
            let vb = VarBuilder::from_tensors(plain, candle_core::DType::F32, &d);
            let untracked = PrimaryNet::new(12, 6, [8, 8, 4], output, vb).unwrap();
            let inputs = Tensor::randn(0f32, 1.0, (5, 12), &d).unwrap();
            let poses = Tensor::randn(0f32, 1.0, (3, 6), &d).unwrap();
            let j0 = Tensor::randn(0f32, 1.0, (5, 9), &d).unwrap();
            let a = tracked
                .forward(&tracked.face_part(&inputs).unwrap(), &poses, &j0)
                .unwrap();
            let b = untracked
                .forward(&untracked.face_part(&inputs).unwrap(), &poses, &j0)
                .unwrap();
            assert_eq!(b.dims(), &[3, 5, 9]);
            let diff = crate::max_abs_diff(&a, &b);
            assert!(diff < 1e-5, "{output:?}: {diff}");
            assert!(
                b.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    > 1.0
            );
        }
    }

    #[test]
    fn the_fused_outputs_gradient_equals_autograds() {
        let d = Device::Cpu;
        let delta = candle_core::Var::randn(0f32, 1.0, (3, 5, 9), &d).unwrap();
        let j0 = Tensor::randn(0f32, 1.0, (5, 9), &d).unwrap();
        let weights = Tensor::randn(0f32, 1.0, (3, 5, 9), &d).unwrap();
        for mode in [PrimaryOutput::Additive, PrimaryOutput::LeftMultiplied] {
            let plain = match mode {
                PrimaryOutput::Additive => delta.as_tensor().clone(),
                PrimaryOutput::LeftMultiplied => left_multiply(&delta, &j0).unwrap(),
            }
            .broadcast_add(&j0.unsqueeze(0).unwrap())
            .unwrap();
            let fused = finish_output(&delta, &j0, mode).unwrap();
            assert!(crate::max_abs_diff(&fused, &plain) < 1e-5);
            let grad = |y: &Tensor| {
                let loss = (y * &weights).unwrap().sum_all().unwrap();
                loss.backward().unwrap().get(&delta).unwrap().clone()
            };
            let (a, b) = (grad(&fused), grad(&plain));
            assert!(crate::max_abs_diff(&a, &b) < 1e-5, "{mode:?}");
            assert!(crate::max_abs(&b) > 0.1);
        }
    }

    #[test]
    fn left_multiply_is_the_matrix_product_per_frame_and_face() {
        let m = |s: f64| {
            DMat3::from_cols(
                DVec3::new(1.0 + s, 0.3 * s, -0.2),
                DVec3::new(0.5, -s, 0.7 * s),
                DVec3::new(-0.4 * s, 0.1, 2.0 - s),
            )
        };
        let (t, f) = (2, 3);
        let ds: Vec<DMat3> = (0..t * f).map(|i| m(i as f64 * 0.37)).collect();
        let js: Vec<DMat3> = (0..f)
            .map(|i| m(1.0 - i as f64 * 0.61).transpose())
            .collect();
        let flat = |v: &[DMat3]| v.iter().flat_map(mat3_to_row_major).collect::<Vec<f32>>();
        let d = Tensor::from_vec(flat(&ds), (t, f, 9), &Device::Cpu).unwrap();
        let j = Tensor::from_vec(flat(&js), (f, 9), &Device::Cpu).unwrap();
        let out = left_multiply(&d, &j).unwrap().to_vec3::<f32>().unwrap();
        for k in 0..t {
            for i in 0..f {
                let want = ds[k * f + i] * js[i];
                let got = mat3_from_row_major(&out[k][i]);
                assert!((got - want).abs().to_cols_array().iter().all(|e| *e < 1e-5));
            }
        }
    }
}
