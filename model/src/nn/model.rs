//! The TRJ model: per-face features, primary posing, the two attention encoders and the
//! residual ODE, wired as in paper eq. 4-11, plus the weights file format.
//!
//! One code path serves training, evaluation and the engine: prepare a character once
//! ([`CharacterGeometry`], weight-independent; [`CharacterTensors`], per set of weights), then
//! call [`TrjModel::forward_window`] on each 32-frame window of motion features with the
//! carried [`WindowState`].

use crate::mesh::{MeshError, Surface};
use crate::motion::Frame;
use crate::motion::features::{RotationEncoding, pose_features};
use crate::motion::rest_pose::{RestPose, Turn};
use crate::nn::attention::{WindowEncoder, time_encoding};
use crate::nn::layers::MatMul;
use crate::nn::pointnet::{BetaPredictor, PointNet, face_features};
use crate::nn::primary::{PrimaryNet, PrimaryOutput};
use crate::nn::residual_ode::{ResidualOde, integrate};
use crate::nn::vertex_ode::VertexOde;
use crate::spatial::geometry;
use crate::spatial::jacobians::JacobianOperator;
use crate::spatial::poisson::{PoissonOp, PoissonSolver, mat3_to_row_major};
use crate::spatial::wks::{self, WksOptions};
use candle_core::{D, DType, Device, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// Faces per chunk (at most) when inference runs a per-face stage chunk by chunk
/// (`over_face_chunks`): a chunk's widest activation, `32 x 512 x 64` floats, is 4 MiB.
/// 512 to 1,024 measured alike on 4,800 and 10,000 faces (BENCHMARKS.md); the whole surface
/// at once was 1.6x slower on two cores.
pub const FACE_CHUNK: usize = 512;

/// Runs a per-face stage over `0..faces`: at inference (nothing `tracked`) over chunks of
/// [`FACE_CHUNK`] faces in parallel, each output joined along its face axis `axes[i]`; in
/// one piece while gradients are tracked. Every stage before the Poisson solve treats faces
/// independently, so the result is the same; in chunks a chunk's activations stay in cache,
/// and candle's element-wise operations, which run on one thread, run on every core.
fn over_face_chunks<const N: usize>(
    faces: usize,
    tracked: bool,
    axes: [usize; N],
    stage: impl Fn(std::ops::Range<usize>) -> Result<[Tensor; N], ModelError> + Sync,
) -> Result<[Tensor; N], ModelError> {
    use rayon::prelude::*;
    if tracked || faces <= FACE_CHUNK {
        return stage(0..faces);
    }
    // Equal chunks, as many as a multiple of the threads, so none waits on a last short one.
    let pieces = faces
        .div_ceil(FACE_CHUNK)
        .next_multiple_of(rayon::current_num_threads());
    let size = faces.div_ceil(pieces);
    let starts: Vec<usize> = (0..faces).step_by(size).collect();
    let parts = starts
        .par_iter()
        .map(|&a| stage(a..(a + size).min(faces)))
        .collect::<Result<Vec<_>, ModelError>>()?;
    let mut joined = Vec::with_capacity(N);
    for (i, &axis) in axes.iter().enumerate() {
        let pieces: Vec<&Tensor> = parts.iter().map(|p| &p[i]).collect();
        joined.push(Tensor::cat(&pieces, axis)?);
    }
    Ok(joined.try_into().expect("N outputs"))
}

/// The largest width, window or count a [`ModelConfig`] may have ([`ModelConfig::check`]):
/// far past any model here (the widest layer is 512), and small enough that no layer of it
/// is a blow-up.
pub const MAX_WIDTH: usize = 1 << 14;

/// Version of the weights file layout; loading refuses any other.
pub const WEIGHTS_FORMAT_VERSION: u32 = 1;

/// Errors of the model: bad weights, bad shapes, bad meshes.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A tensor operation failed (shape mismatch and the like).
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
    /// The mesh could not be prepared.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The weights file is unusable.
    #[error("weights file {path}: {reason}")]
    Weights {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Inputs do not fit the model.
    #[error("invalid input: {0}")]
    Input(String),
}

/// Which network family: the full method or a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelKind {
    /// Primary posing plus the temporal residual (the method).
    Trj,
    /// The primary network alone, frame by frame (the NJF(M_t) baseline).
    Njf,
    /// Per-vertex velocities integrated with Euler, no Jacobians (the VertexODE baseline).
    VertexOde,
}

/// Architecture sizes; stored in every weights file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Network family.
    pub kind: ModelKind,
    /// Width of the per-frame pose features `M_t`.
    pub pose_dim: usize,
    /// How `M_t` encodes the joint rotations (weights from before this field: Euler).
    #[serde(default)]
    pub pose_encoding: RotationEncoding,
    /// Width of the shape code `beta`.
    pub beta_dim: usize,
    /// WKS energies used as features.
    pub wks_energies: usize,
    /// Eigenpairs behind the WKS.
    pub wks_eigenpairs: usize,
    /// PointNet hidden width.
    pub pointnet_hidden: usize,
    /// PointNet per-face output width (the global feature has the same width).
    pub pointnet_out: usize,
    /// Hidden widths of `f_P`.
    pub primary_widths: [usize; 3],
    /// How `f_P`'s output makes `J^P` (weights from before this field: additive).
    #[serde(default)]
    pub primary_output: PrimaryOutput,
    /// Hidden widths of `f_R`.
    pub residual_widths: [usize; 2],
    /// Leak `lambda` of the residual ODE, `dJ^R/dt = f_R - lambda J^R`, per window of time:
    /// the carried state forgets over `1 / lambda` windows, so it cannot drift over a long
    /// sequence (weights from before this field: 0, the paper's ODE).
    #[serde(default)]
    pub residual_leak: f64,
    /// Attention keys/values width.
    pub attention_dim: usize,
    /// Attention heads.
    pub attention_heads: usize,
    /// Attention feed-forward width.
    pub attention_ff: usize,
    /// Time-encoding width.
    pub time_dim: usize,
    /// Frames per window.
    pub window: usize,
    /// Whether `f_R` also reads the pelvis' motion over the last 0.6 s
    /// ([`root_motion_features`](crate::motion::features::root_motion_features)) beside
    /// the time: a departure from the paper, whose `M_t` zeroes the root, for parts that
    /// swing behind the body's own motion. The window's inputs then carry these columns
    /// after `M_t` ([`input_dim`](Self::input_dim)). Weights from before this field: off.
    #[serde(default)]
    pub residual_root_motion: bool,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            kind: ModelKind::Trj,
            pose_dim: RotationEncoding::BodySixD.feature_len(),
            pose_encoding: RotationEncoding::BodySixD,
            beta_dim: 10,
            wks_energies: 16,
            wks_eigenpairs: 32,
            pointnet_hidden: 32,
            pointnet_out: 16,
            // Far narrower than the reference (512, 256, 128): the per-face MLP runs on
            // T x F rows every window, and this width keeps training within an hour on two
            // CPU cores and inference real-time.
            primary_widths: [64, 64, 32],
            primary_output: PrimaryOutput::LeftMultiplied,
            residual_widths: [32, 32],
            // The state forgets over about a window (a second): far longer than a soft-tissue
            // swing rings, far shorter than the minutes a game plays.
            residual_leak: 1.0,
            attention_dim: 32,
            attention_heads: 2,
            attention_ff: 32,
            time_dim: 8,
            window: 32,
            residual_root_motion: false,
        }
    }
}

impl ModelConfig {
    /// `M_t` of one motion frame in this model's encoding.
    pub fn pose_features(&self, frame: &Frame) -> Vec<f32> {
        pose_features(frame, self.pose_encoding)
    }

    fn features_dim(&self) -> usize {
        2 * self.pointnet_out + self.wks_energies
    }

    /// Refuses sizes no network can be built with, naming the field: a width, a window or a
    /// head count of zero, keys that do not split between the heads, a width past
    /// [`MAX_WIDTH`], a residual leak outside `[0, window]`. (A weights file's config is
    /// read from the file; one of zero heads divided by zero before this check, found by
    /// the `weights_load` fuzz target.)
    pub fn check(&self) -> Result<(), String> {
        let sizes = [
            ("pose_dim", self.pose_dim),
            ("beta_dim", self.beta_dim),
            ("wks_energies", self.wks_energies),
            ("wks_eigenpairs", self.wks_eigenpairs),
            ("pointnet_hidden", self.pointnet_hidden),
            ("pointnet_out", self.pointnet_out),
            ("primary_widths[0]", self.primary_widths[0]),
            ("primary_widths[1]", self.primary_widths[1]),
            ("primary_widths[2]", self.primary_widths[2]),
            ("residual_widths[0]", self.residual_widths[0]),
            ("residual_widths[1]", self.residual_widths[1]),
            ("attention_dim", self.attention_dim),
            ("attention_heads", self.attention_heads),
            ("attention_ff", self.attention_ff),
            ("time_dim", self.time_dim),
            ("window", self.window),
        ];
        for (name, n) in sizes {
            if n == 0 || n > MAX_WIDTH {
                return Err(format!(
                    "the model's {name} is {n}; it must lie in 1..={MAX_WIDTH}"
                ));
            }
        }
        if self.attention_dim % self.attention_heads != 0 {
            return Err(format!(
                "the model's attention_dim {} does not split between its {} heads",
                self.attention_dim, self.attention_heads
            ));
        }
        if !(0.0..=self.window as f64).contains(&self.residual_leak) {
            return Err(format!(
                "the model's residual_leak {} must lie in 0..={} (the steps in a window)",
                self.residual_leak, self.window
            ));
        }
        Ok(())
    }

    /// Width of one frame of a window's inputs: `M_t`, then the root's motion when the
    /// residual reads it ([`residual_root_motion`](Self::residual_root_motion)).
    pub fn input_dim(&self) -> usize {
        self.pose_dim + self.root_motion_dim()
    }

    /// Width of the root-motion columns of a window's inputs (0 when `f_R` does not read
    /// them).
    pub fn root_motion_dim(&self) -> usize {
        match self.residual_root_motion && self.kind == ModelKind::Trj {
            true => crate::motion::features::ROOT_MOTION_FEATURES,
            false => 0,
        }
    }
}

/// `out[t, f] = face[f] + time[t]`, `(F, w)` and `(T, w)` to `(T, F, w)`: the split first
/// layer of `f_P` and `f_R`. While gradients are tracked it is two rank-1 matrix products
/// rather than a broadcast add, because candle's backward of a broadcast is a strided
/// reduction that dominated training time (the products' backward are matrix products too);
/// at inference the broadcast add is one pass over the output instead of three.
pub(crate) fn outer_sum(face: &Tensor, time: &Tensor) -> candle_core::Result<Tensor> {
    let (f, w) = face.dims2()?;
    let t = time.dim(0)?;
    if !(face.track_op() || time.track_op()) {
        return face.unsqueeze(0)?.broadcast_add(&time.unsqueeze(1)?);
    }
    let ones_t = Tensor::ones((t, 1), face.dtype(), face.device())?;
    let a = ones_t.mm(&face.reshape((1, f * w))?)?.reshape((t, f, w))?;
    let ones_f = Tensor::ones((t, f, 1), time.dtype(), time.device())?;
    let b = ones_f.mm(&time.reshape((t, 1, w))?)?;
    a + b
}

/// The networks.
#[derive(Debug, Clone)]
pub struct TrjModel {
    /// Architecture.
    pub config: ModelConfig,
    pointnet: PointNet,
    beta: BetaPredictor,
    primary: Option<PrimaryNet>,
    vertex: Option<VertexOde>,
    encoder_p: Option<WindowEncoder>,
    encoder_r: Option<WindowEncoder>,
    residual: Option<ResidualOde>,
    device: Device,
}

/// Everything about a character that does not depend on the weights: the surface, its
/// operators and factorisation, and the precomputed geometric features.
#[derive(Debug, Clone)]
pub struct CharacterGeometry {
    /// The prepared surface (canonical frame).
    pub surface: Surface,
    /// Jacobians of deformations of the rest pose.
    pub jacobians: JacobianOperator,
    /// The factorised Poisson solver.
    pub solver: Arc<PoissonSolver>,
    /// Face centroids and normals `(F, 6)`.
    pub points: Tensor,
    /// Per-face WKS `(F, energies)`.
    pub wks: Tensor,
    /// Rest Jacobians, row-major `(F, 9)`.
    pub j0: Tensor,
    /// Rest positions with their area-weighted centroid at the origin, `(V, 3)`.
    pub rest: Tensor,
    /// One face incident to each vertex (the first in face order), `(V,)`: how per-face
    /// features reach the vertices.
    pub vertex_face: Tensor,
    /// The area-weighted centroid ([`PoissonSolver::centroid`]) as a linear map of the positions, `(1, V)`.
    pub centroid_weights: Tensor,
}

impl CharacterGeometry {
    /// Builds operators, factorisation and features for a surface.
    pub fn new(
        surface: Surface,
        config: &ModelConfig,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let (pos, faces) = (&surface.positions, &surface.faces);
        let jacobians = JacobianOperator::new(pos, faces);
        let solver = Arc::new(PoissonSolver::new(pos, faces, &surface.components)?);
        let turns = vec![Turn::IDENTITY; faces.len()];
        let (points, j0) = face_inputs(&surface, &jacobians, &turns, device)?;
        let k = config
            .wks_eigenpairs
            .min(pos.len().saturating_sub(surface.components.count() + 1));
        let options = WksOptions {
            eigenpairs: k.max(2),
            energies: config.wks_energies,
            ..Default::default()
        };
        // A character of several pieces reads as one body: its pieces conduct where they
        // meet (WKS per piece describes each piece alone, whatever body it belongs to).
        let w = if surface.components.count() > 1 {
            let couplings = solver.placement().couplings();
            wks::coupled_wks_faces(pos, faces, 1, &couplings, &options)?
        } else {
            wks::wks_faces(pos, faces, surface.components.count(), &options)?
        };
        let wks_flat: Vec<f32> = (0..w.nrows())
            .flat_map(|i| (0..w.ncols()).map(move |e| (i, e)))
            .map(|(i, e)| w[(i, e)] as f32)
            .collect();
        let f = faces.len();
        let v = pos.len();
        let c = solver.centroid(pos);
        let rest: Vec<f32> = pos
            .iter()
            .flat_map(|p| (*p - c).to_array().map(|x| x as f32))
            .collect();
        let vertex_face = geometry::first_faces(faces, v);
        // A vertex in no face (the surface drops none, but stay total) reads face 0.
        let vertex_face: Vec<u32> = vertex_face
            .into_iter()
            .map(|i| if i == u32::MAX { 0 } else { i })
            .collect();
        let mut centroid_weights = vec![0f32; v];
        for (k, w) in solver.centroid_weights() {
            centroid_weights[k as usize] = w as f32;
        }
        Ok(Self {
            rest: Tensor::from_vec(rest, (v, 3), device)?,
            vertex_face: Tensor::from_vec(vertex_face, v, device)?,
            centroid_weights: Tensor::from_vec(centroid_weights, (1, v), device)?,
            points,
            wks: Tensor::from_vec(wks_flat, (f, config.wks_energies), device)?,
            j0,
            surface,
            jacobians,
            solver,
        })
    }

    /// Faces of the character.
    pub fn face_count(&self) -> usize {
        self.surface.faces.len()
    }

    /// Takes the mesh to be modelled in `rest_pose`: the networks' per-face inputs (the
    /// centroids and normals of [`points`](Self::points), the rest frames
    /// [`j0`](Self::j0)) become those of the faces turned back to the T-pose
    /// ([`RestPose::face_turns`]), the pose the networks were trained in, while the
    /// operators keep the mesh's own shape. A predicted Jacobian says where a face's own
    /// axes go, so the Poisson solve then puts each arm where the motion does without
    /// reshaping the mesh. [`RestPose::T_POSE`] gives back the mesh's own inputs; the
    /// WKS, intrinsic, does not change.
    pub fn set_rest_pose(&mut self, rest_pose: &RestPose) -> Result<(), ModelError> {
        let turns = rest_pose.face_turns(&self.surface.positions, &self.surface.faces);
        let device = self.j0.device().clone();
        (self.points, self.j0) = face_inputs(&self.surface, &self.jacobians, &turns, &device)?;
        Ok(())
    }
}

/// Each face's centroid and normal `(F, 6)` and rest frame `(F, 9)`, turned by `turns`.
fn face_inputs(
    surface: &Surface,
    jacobians: &JacobianOperator,
    turns: &[Turn],
    device: &Device,
) -> Result<(Tensor, Tensor), ModelError> {
    let (pos, faces) = (&surface.positions, &surface.faces);
    let normals = geometry::face_normals(pos, faces);
    let mut points = Vec::with_capacity(faces.len() * 6);
    let mut j0 = Vec::with_capacity(faces.len() * 9);
    for (((f, n), frame), turn) in faces.iter().zip(&normals).zip(jacobians.rest()).zip(turns) {
        let c = turn.apply(geometry::corners(pos, *f).iter().sum::<glam::DVec3>() / 3.0);
        let n = turn.rotation * *n;
        points.extend([c.x, c.y, c.z, n.x, n.y, n.z].map(|x| x as f32));
        j0.extend(mat3_to_row_major(
            &(glam::DMat3::from_quat(turn.rotation) * *frame),
        ));
    }
    let f = faces.len();
    Ok((
        Tensor::from_vec(points, (f, 6), device)?,
        Tensor::from_vec(j0, (f, 9), device)?,
    ))
}

/// Weight-dependent per-character tensors, computed once per character.
#[derive(Debug, Clone)]
pub struct CharacterTensors {
    /// Per-face features `C`, `(F, |C|)`.
    pub features: Tensor,
    /// Predicted shape code, `(1, beta)`.
    pub beta: Tensor,
    /// The per-element part of the first layer of the per-frame network: per face for
    /// `f_P`, `(F, w0)`; per vertex for the VertexODE baseline, `(V, w0)`.
    pub first_layer: Tensor,
}

/// The state carried from one window to the next.
#[derive(Debug, Clone)]
pub struct WindowState {
    /// `J^R` at the start of the next window, `(F, 9)`.
    pub carry: Tensor,
    /// The previous window's residuals `(W, F, 9)`, `None` at a sequence start.
    pub previous: Option<Tensor>,
}

impl WindowState {
    /// The state at the start of a sequence: no residual, no history.
    pub fn start(faces: usize, device: &Device) -> candle_core::Result<Self> {
        Ok(Self {
            carry: Tensor::zeros((faces, 9), DType::F32, device)?,
            previous: None,
        })
    }

    /// The same state with the autograd history cut (training truncates there).
    pub fn detach(&self) -> Self {
        Self {
            carry: self.carry.detach(),
            previous: self.previous.as_ref().map(Tensor::detach),
        }
    }
}

/// One window's predictions.
#[derive(Debug, Clone)]
pub struct WindowOutput {
    /// `J^P`, `(T, F, 9)`.
    pub primary: Tensor,
    /// `J^R`, `(T, F, 9)`.
    pub residual: Tensor,
    /// `J = J^P + J^R`, `(T, F, 9)`.
    pub jacobians: Tensor,
    /// Poisson positions, centroid at the origin, `(T, V, 3)`.
    pub positions: Tensor,
}

impl TrjModel {
    /// Builds the networks from a variable builder (a `VarMap` for training, a weights file
    /// for inference).
    pub fn new(config: ModelConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        config.check().map_err(ModelError::Input)?;
        let c = &config;
        let encoder_input = 9 + c.time_dim;
        let trj = c.kind == ModelKind::Trj;
        let vertex_ode = c.kind == ModelKind::VertexOde;
        let encoder = |name: &str| {
            WindowEncoder::new(
                encoder_input,
                c.attention_dim,
                c.attention_heads,
                c.attention_ff,
                vb.pp(name),
            )
        };
        Ok(Self {
            pointnet: PointNet::new(c.pointnet_hidden, c.pointnet_out, vb.pp("pointnet"))?,
            beta: BetaPredictor::new(c.pointnet_out, c.pointnet_hidden, c.beta_dim, vb.pp("beta"))?,
            primary: if vertex_ode {
                None
            } else {
                Some(PrimaryNet::new(
                    9 + c.features_dim(),
                    c.pose_dim,
                    c.primary_widths,
                    c.primary_output,
                    vb.pp("primary"),
                )?)
            },
            vertex: if vertex_ode {
                Some(VertexOde::new(
                    3 + c.features_dim() + c.beta_dim,
                    c.pose_dim,
                    c.primary_widths,
                    vb.pp("vertex_ode"),
                )?)
            } else {
                None
            },
            encoder_p: if trj {
                Some(encoder("attention_p")?)
            } else {
                None
            },
            encoder_r: if trj {
                Some(encoder("attention_r")?)
            } else {
                None
            },
            residual: if trj {
                Some(ResidualOde::new(
                    9 + 2 * c.attention_dim + c.beta_dim,
                    c.time_dim + c.root_motion_dim(),
                    c.residual_widths,
                    vb.pp("residual"),
                )?)
            } else {
                None
            },
            device: vb.device().clone(),
            config,
        })
    }

    /// The same model with the temporal residual removed (`J^R = 0`, paper eq. 7 without its
    /// second term): a TRJ model's primary network alone, run as NJF is. The ablation that
    /// measures what the residual adds; other kinds come back unchanged.
    pub fn without_residual(mut self) -> Self {
        if self.config.kind == ModelKind::Trj {
            self.config.kind = ModelKind::Njf;
            (self.encoder_p, self.encoder_r, self.residual) = (None, None, None);
        }
        self
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Features, shape code and the per-face (or, for VertexODE, per-vertex) part of the
    /// per-frame network's first layer for a character.
    pub fn character(&self, geometry: &CharacterGeometry) -> Result<CharacterTensors, ModelError> {
        let (local, global) = self.pointnet.forward(&geometry.points)?;
        let features = face_features(&local, &global, &geometry.wks)?;
        let beta = self.beta.forward(&global)?;
        let first_layer = match (&self.primary, &self.vertex) {
            (Some(primary), _) => {
                primary.face_part(&Tensor::cat(&[&geometry.j0, &features], D::Minus1)?)?
            }
            (None, Some(vertex)) => {
                let v = geometry.rest.dim(0)?;
                let inputs = Tensor::cat(
                    &[
                        &geometry.rest,
                        &features.index_select(&geometry.vertex_face, 0)?,
                        &beta.broadcast_as((v, self.config.beta_dim))?,
                    ],
                    D::Minus1,
                )?;
                vertex.vertex_part(&inputs)?
            }
            (None, None) => return Err(ModelError::Input("a model without a network".into())),
        };
        Ok(CharacterTensors {
            features,
            beta,
            first_layer,
        })
    }

    /// The state at the start of a sequence: no residual and no history for TRJ and NJF,
    /// the rest pose for VertexODE.
    pub fn start_state(&self, geometry: &CharacterGeometry) -> Result<WindowState, ModelError> {
        Ok(match self.config.kind {
            ModelKind::VertexOde => WindowState {
                carry: geometry.rest.clone(),
                previous: None,
            },
            _ => WindowState::start(geometry.face_count(), &self.device)?,
        })
    }

    /// Times of the frames of a window, `(T, time_dim)`.
    fn window_times(&self, frames: usize) -> candle_core::Result<Tensor> {
        let w = self.config.window as f32;
        let t: Vec<f32> = (0..frames).map(|k| k as f32 / w).collect();
        time_encoding(&t, self.config.time_dim, &self.device)
    }

    /// One window: `poses (T, pose_dim)` with `T <= window`. Returns the predictions and the
    /// state for the next window.
    pub fn forward_window(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        poses: &Tensor,
        state: &WindowState,
    ) -> Result<(WindowOutput, WindowState), ModelError> {
        let (t, p) = poses.dims2()?;
        if p != self.config.input_dim() || t == 0 || t > self.config.window {
            return Err(ModelError::Input(format!(
                "expected 1..={} frames of {} input features, got ({t}, {p})",
                self.config.window,
                self.config.input_dim()
            )));
        }
        let (poses, root) = self.split_inputs(poses)?;
        if let Some(vertex) = &self.vertex {
            return self.vertex_window(vertex, geometry, character, &poses, state);
        }
        let primary = self.primary_jacobians(geometry, character, &poses)?;
        self.window_from_primary(geometry, character, primary, root.as_ref(), state)
    }

    /// A window's inputs `(T, input_dim)` split into `M_t (T, pose_dim)` and the root's
    /// motion `(T, root_motion_dim)`, `None` when the model does not read it.
    pub fn split_inputs(&self, inputs: &Tensor) -> Result<(Tensor, Option<Tensor>), ModelError> {
        let (p, r) = (self.config.pose_dim, self.config.root_motion_dim());
        if r == 0 {
            return Ok((inputs.clone(), None));
        }
        Ok((
            inputs.narrow(1, 0, p)?.contiguous()?,
            Some(inputs.narrow(1, p, r)?.contiguous()?),
        ))
    }

    /// The rest of a window once `J^P (T, F, 9)` is known: the residual (paper eq. 6-9),
    /// `J = J^P + J^R` (eq. 7) and the Poisson solve. Training with the primary network held
    /// passes a detached `J^P` here.
    pub fn window_from_primary(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        primary: Tensor,
        root: Option<&Tensor>,
        state: &WindowState,
    ) -> Result<(WindowOutput, WindowState), ModelError> {
        let (residual, next) =
            self.residual_jacobians(geometry, character, &primary, root, state)?;
        let jacobians = (&primary + &residual)?;
        let positions = self.poisson_positions(geometry, &jacobians)?;
        Ok((
            WindowOutput {
                primary,
                residual,
                jacobians,
                positions,
            },
            next,
        ))
    }

    /// Stage 1 of a window, primary posing (paper eq. 4-5): `J^P (T, F, 9)`.
    pub fn primary_jacobians(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        poses: &Tensor,
    ) -> Result<Tensor, ModelError> {
        let primary = self.primary.as_ref().ok_or_else(|| {
            ModelError::Input("the VertexODE baseline has no primary network".into())
        })?;
        let tracked = character.first_layer.track_op();
        let [jp] = over_face_chunks(geometry.face_count(), tracked, [1], |faces| {
            let first_layer = character.first_layer.narrow(0, faces.start, faces.len())?;
            let j0 = geometry.j0.narrow(0, faces.start, faces.len())?;
            Ok([primary.forward(&first_layer, poses, &j0)?])
        })?;
        Ok(jp)
    }

    /// A window of the VertexODE baseline: the Euler-integrated vertices, centred like the
    /// Poisson output; its Jacobians are measured from the positions (they carry no
    /// gradient: the baseline trains on the vertex term alone).
    fn vertex_window(
        &self,
        vertex: &VertexOde,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        poses: &Tensor,
        state: &WindowState,
    ) -> Result<(WindowOutput, WindowState), ModelError> {
        let dt = 1.0 / self.config.window as f64;
        let (states, carry) = vertex.integrate(
            &character.first_layer,
            poses,
            &geometry.rest,
            &state.carry,
            dt,
        )?;
        let t = states.dim(0)?;
        let centroids = geometry
            .centroid_weights
            .unsqueeze(0)?
            .broadcast_as((t, 1, geometry.rest.dim(0)?))?
            .mm(&states)?;
        let positions = states.broadcast_sub(&centroids)?;
        let frames = positions.detach().to_vec3::<f32>()?;
        let mut jacobians = Vec::with_capacity(t * geometry.face_count() * 9);
        for frame in &frames {
            let x: Vec<glam::DVec3> = frame
                .iter()
                .map(|p| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect();
            jacobians.extend(
                geometry
                    .jacobians
                    .jacobians(&x)
                    .iter()
                    .flat_map(mat3_to_row_major),
            );
        }
        let jacobians = Tensor::from_vec(jacobians, (t, geometry.face_count(), 9), &self.device)?;
        Ok((
            WindowOutput {
                primary: jacobians.clone(),
                residual: jacobians.zeros_like()?,
                jacobians,
                positions,
            },
            WindowState {
                carry,
                previous: None,
            },
        ))
    }

    /// Stage 2, the temporal residual (paper eq. 6-11): the encoders of this window's primary
    /// Jacobians and the previous window's residuals, the ODE's velocities and their Euler
    /// integration. `J^R (T, F, 9)` and the state for the next window; zeros for NJF.
    pub fn residual_jacobians(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        primary: &Tensor,
        root: Option<&Tensor>,
        state: &WindowState,
    ) -> Result<(Tensor, WindowState), ModelError> {
        self.residual_jacobians_encoded(geometry, character, primary, root, state, None)
    }

    /// `E^R_{W-1}` of every face `(F, encoder width)`: the encoding of the residuals that
    /// `state` carries from its window into the next (zeros at a sequence start), which
    /// [`residual_jacobians_encoded`](Self::residual_jacobians_encoded) reads. It depends on
    /// nothing of the next window, so it can be made before that window starts. `None` for
    /// NJF.
    pub fn encode_previous(
        &self,
        geometry: &CharacterGeometry,
        state: &WindowState,
    ) -> Result<Option<Tensor>, ModelError> {
        let Some(enc_r) = &self.encoder_r else {
            return Ok(None);
        };
        let f = geometry.face_count();
        let previous = match &state.previous {
            Some(prev) => prev.clone(),
            None => Tensor::zeros((self.config.window, f, 9), DType::F32, &self.device)?,
        };
        let previous_times = self.window_times(previous.dim(0)?)?;
        let tracked = previous.track_op();
        let [encoded] = over_face_chunks(f, tracked, [0], |faces| {
            let (a, n) = (faces.start, faces.len());
            Ok([enc_r.forward(&previous.narrow(1, a, n)?.transpose(0, 1)?, &previous_times)?])
        })?;
        Ok(Some(encoded))
    }

    /// [`residual_jacobians`](Self::residual_jacobians) with `E^R_{W-1}` already made
    /// ([`encode_previous`](Self::encode_previous) of `state`), or made first when `None`.
    /// The causal mode makes it in the middle of the window before, so no one frame pays for
    /// both encoders.
    pub fn residual_jacobians_encoded(
        &self,
        geometry: &CharacterGeometry,
        character: &CharacterTensors,
        primary: &Tensor,
        root: Option<&Tensor>,
        state: &WindowState,
        previous_encoded: Option<&Tensor>,
    ) -> Result<(Tensor, WindowState), ModelError> {
        let (Some(enc_p), Some(_), Some(ode)) = (&self.encoder_p, &self.encoder_r, &self.residual)
        else {
            return Ok((primary.zeros_like()?, state.clone()));
        };
        let (t, f) = (primary.dim(0)?, geometry.face_count());
        let times = self.window_times(t)?;
        let e_r = match previous_encoded {
            Some(e) => e.clone(),
            None => self
                .encode_previous(geometry, state)?
                .expect("the residual has its encoder"),
        };
        // `f_R`'s per-time input: the time, and the root's motion when it reads it.
        let ode_times = match (self.config.root_motion_dim(), root) {
            (0, _) => times.clone(),
            (r, Some(root)) if root.dims() == [t, r] => Tensor::cat(&[&times, root], 1)?,
            (r, _) => {
                return Err(ModelError::Input(format!(
                    "this residual reads {r} root-motion features per frame for {t} frames"
                )));
            }
        };
        let tracked = primary.track_op() || character.beta.track_op();
        // Both windows are time-major `(T, F, 9)`; the encoders read them through transposed
        // views and copy each chunk once, into the layout they need.
        let [states, carry] = over_face_chunks(f, tracked, [1, 0], |faces| {
            let (a, n) = (faces.start, faces.len());
            let e_p = enc_p.forward(&primary.narrow(1, a, n)?.transpose(0, 1)?, &times)?;
            let e_r = e_r.narrow(0, a, n)?;
            let beta = character.beta.broadcast_as((n, self.config.beta_dim))?;
            let j0 = geometry.j0.narrow(0, a, n)?;
            let face_inputs = Tensor::cat(&[&j0, &e_p, &e_r, &beta], D::Minus1)?;
            let velocity = ode.velocity(&face_inputs, &ode_times)?;
            let carry = state.carry.narrow(0, a, n)?;
            let dt = 1.0 / self.config.window as f64;
            Ok(integrate(&velocity, &carry, dt, self.config.residual_leak)?.into())
        })?;
        Ok((
            states.clone(),
            WindowState {
                carry,
                previous: Some(states),
            },
        ))
    }

    /// Stage 3, the Poisson solve (paper eq. 2): positions `(T, V, 3)` from Jacobians.
    pub fn poisson_positions(
        &self,
        geometry: &CharacterGeometry,
        jacobians: &Tensor,
    ) -> Result<Tensor, ModelError> {
        Ok(jacobians.apply_op1(PoissonOp {
            solver: geometry.solver.clone(),
        })?)
    }

    /// Floating-point operations of one window of `frames` frames on `faces` faces in the
    /// dense layers and attention products (multiply and add counted apart; activations,
    /// norms and the Poisson solve left out: they are linear in the size and small). The
    /// figure a GFLOP/s rate is computed from.
    pub fn window_flops(&self, faces: usize, frames: usize) -> u64 {
        let c = &self.config;
        let (t, f) = (frames as u64, faces as u64);
        let rows = t * f;
        let dense = |n: u64, i: usize, o: usize| 2 * n * (i as u64) * (o as u64);
        let [w0, w1, w2] = c.primary_widths;
        if c.kind == ModelKind::VertexOde {
            // Per step and vertex: the offset's share of the first layer, two hidden layers
            // with biases, the output layer; `faces` stands for the vertices here.
            return dense(t, c.pose_dim, w0)
                + dense(rows, 3, w0)
                + dense(rows, w0, w1)
                + dense(rows, 1, w1)
                + dense(rows, w1, w2)
                + dense(rows, 1, w2)
                + dense(rows, w2, 3)
                + dense(rows, 1, 3);
        }
        // f_P: the per-frame half of the split first layer, the outer sum (two rank-1
        // products), the hidden layers with their rank-1 biases, the output layer.
        let mut total = dense(t, c.pose_dim, w0)
            + 2 * dense(rows, 1, w0)
            + dense(rows, w0, w1)
            + dense(rows, 1, w1)
            + dense(rows, w1, w2)
            + dense(rows, 1, w2)
            + dense(rows, w2, 9)
            + dense(rows, 1, 9);
        if c.kind == ModelKind::Trj {
            let (d, w) = (c.attention_dim, c.window as u64);
            // One encoder over `n` frames per face, in the folded form inference runs
            // (attention module docs): the first frame's input layer and query; per head the
            // folded query, both score terms, the weighted Jacobians and values; then the
            // output, feed-forward and norms on one row per face. The per-time offsets and
            // folded weights are independent of the faces and left out.
            let encoder = |n: u64| {
                let (heads, dh) = (c.attention_heads as u64, (d / c.attention_heads) as u64);
                let per_head = dense(f, dh as usize, 9)
                    + 2 * f * n * 9
                    + dense(f, dh as usize, n as usize)
                    + 2 * f * n * 9
                    + dense(f, 9, dh as usize)
                    + dense(f, n as usize, dh as usize);
                dense(f, 9, d)
                    + dense(f, d, d)
                    + heads * per_head
                    + dense(f, d, d)
                    + dense(f, d, c.attention_ff)
                    + dense(f, c.attention_ff, d)
            };
            let [r0, r1] = c.residual_widths;
            let face_dim = 9 + 2 * d + c.beta_dim;
            total += encoder(t)
                + encoder(w)
                + dense(f, face_dim, r0)
                + dense(t, c.time_dim, r0)
                + 2 * dense(rows, 1, r0)
                + dense(rows, r0, r1)
                + dense(rows, 1, r1)
                + dense(rows, r1, 9)
                + dense(rows, 1, 9);
        }
        total
    }

    /// Loads weights written by [`save_weights`], checking the format version and that every
    /// tensor is present with the right shape.
    pub fn load(path: &Path, device: &Device) -> Result<(Self, WeightsMetadata), ModelError> {
        let bytes = std::fs::read(path).map_err(|e| ModelError::Weights {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_bytes(bytes, &path.display().to_string(), device)
    }

    /// Loads weights from the bytes of a file written by [`save_weights`]; `name` says where
    /// they came from in errors (an asset path, "embedded").
    pub fn from_bytes(
        bytes: Vec<u8>,
        name: &str,
        device: &Device,
    ) -> Result<(Self, WeightsMetadata), ModelError> {
        let bad = |reason: String| ModelError::Weights {
            path: name.to_string(),
            reason,
        };
        let metadata = read_metadata(&bytes).map_err(bad)?;
        let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, device)
            .map_err(|e| bad(format!("unreadable tensors: {e}")))?;
        let model = Self::new(metadata.config.clone(), vb)
            .map_err(|e| bad(format!("does not match its architecture: {e}")))?;
        Ok((model, metadata))
    }
}

/// What a weights file says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsMetadata {
    /// Layout version ([`WEIGHTS_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Architecture.
    pub config: ModelConfig,
    /// Free-form training record: command, data hash, epochs, time, losses (JSON object).
    pub training: serde_json::Value,
}

fn read_metadata(bytes: &[u8]) -> Result<WeightsMetadata, String> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| format!("not a safetensors file ({e})"))?;
    let map = header
        .metadata()
        .as_ref()
        .ok_or("no metadata: not a TRJ weights file")?;
    let version: u32 = map
        .get("format_version")
        .ok_or("no format_version: not a TRJ weights file")?
        .parse()
        .map_err(|_| "unreadable format_version")?;
    if version != WEIGHTS_FORMAT_VERSION {
        return Err(format!(
            "format version {version}, this build reads version {WEIGHTS_FORMAT_VERSION}"
        ));
    }
    let config = serde_json::from_str(map.get("config").ok_or("no config")?)
        .map_err(|e| format!("bad config: {e}"))?;
    let training = map
        .get("training")
        .map(|t| serde_json::from_str(t))
        .transpose()
        .map_err(|e| format!("bad training record: {e}"))?;
    Ok(WeightsMetadata {
        format_version: version,
        config,
        training: training.unwrap_or(serde_json::Value::Null),
    })
}

/// Writes the variables of a `VarMap` with the metadata to a safetensors file (atomically:
/// a temporary file renamed into place, so a crash never leaves a truncated file).
pub fn save_weights(
    varmap: &candle_nn::VarMap,
    metadata: &WeightsMetadata,
    path: &Path,
) -> Result<(), ModelError> {
    let bad = |reason: String| ModelError::Weights {
        path: path.display().to_string(),
        reason,
    };
    let data = varmap
        .data()
        .lock()
        .map_err(|_| bad("variable map poisoned".into()))?;
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, var) in data.iter() {
        let t = var.as_tensor().to_dtype(DType::F32)?;
        let values: Vec<f32> = t.flatten_all()?.to_vec1()?;
        tensors.push((
            name.clone(),
            t.dims().to_vec(),
            values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ));
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, s, b)| {
            Ok((
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                    .map_err(|e| bad(e.to_string()))?,
            ))
        })
        .collect::<Result<_, ModelError>>()?;
    let mut meta = HashMap::new();
    meta.insert(
        "format_version".to_string(),
        metadata.format_version.to_string(),
    );
    meta.insert(
        "config".to_string(),
        serde_json::to_string(&metadata.config).map_err(|e| bad(e.to_string()))?,
    );
    meta.insert("training".to_string(), metadata.training.to_string());
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(views, Some(meta), &tmp).map_err(|e| bad(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| bad(e.to_string()))?;
    Ok(())
}

/// Re-initialises every variable of a freshly built model from a seeded generator, so training
/// is reproducible (candle's CPU generator cannot be seeded). Dense weights get Xavier-normal
/// values and biases zero; layers built as zero (the last layers of `f_P` and `f_R`) and layer
/// norms keep their values.
pub fn seed_variables(varmap: &candle_nn::VarMap, seed: u64) -> Result<(), ModelError> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ModelError::Input("variable map poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    for name in names {
        let var = &data[name];
        let t = var.as_tensor();
        let is_zero = t.abs()?.sum_all()?.to_scalar::<f32>()? == 0.0;
        if name.contains("norm") || is_zero {
            continue;
        }
        let values: Vec<f32> = match t.dims() {
            [out, input] => {
                let std = (2.0 / (*out + *input) as f64).sqrt();
                let normal = Normal::new(0.0, std).map_err(|e| ModelError::Input(e.to_string()))?;
                (0..out * input)
                    .map(|_| normal.sample(&mut rng) as f32)
                    .collect()
            }
            dims => vec![0.0; dims.iter().product()],
        };
        var.set(&Tensor::from_vec(values, t.dims(), t.device())?)?;
    }
    Ok(())
}
