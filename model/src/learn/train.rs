//! Training (paper eq. 12-13): `|X_t - X_t^GT|^2 + alpha |J_t - J_t^GT|^2` through the
//! differentiable Poisson solve, Adam, 32-frame windows in order with the residual state
//! carried (and detached) across windows, as the reference implementation does.

use crate::mesh::{PrepareOptions, Surface, TriMesh};
use crate::nn::model::{
    CharacterGeometry, ModelConfig, ModelError, ModelKind, TrjModel, WindowState, seed_variables,
};
use crate::spatial::poisson::mat3_to_row_major;
use crate::synth::Sequence;
use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use glam::DVec3;

/// One training or evaluation sequence, with everything precomputed that does not depend on
/// the weights.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Sequence name (body and clip).
    pub name: String,
    /// Motion category.
    pub category: String,
    /// The rest mesh with operators and features.
    pub geometry: CharacterGeometry,
    /// Pose features `(T, pose_dim)`.
    pub poses: Tensor,
    /// Ground-truth positions in surface order, centroid at the origin, `(T, V, 3)`.
    pub positions: Tensor,
    /// Ground-truth Jacobians `(T, F, 9)`.
    pub jacobians: Tensor,
    /// Ground-truth shape code `(1, beta)`, when known.
    pub beta: Option<Tensor>,
    /// How much each surface vertex belongs to a part that swings on its own
    /// ([`Sequence::dynamic`]); `None` when the sequence has none.
    pub dynamic: Option<Vec<f64>>,
}

impl Sample {
    /// Prepares a synthetic sequence.
    pub fn from_sequence(
        seq: &Sequence,
        config: &ModelConfig,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let d3 = |p: &[f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let rest = TriMesh {
            positions: seq.rest_positions.iter().map(d3).collect(),
            triangles: seq.faces.clone(),
        };
        let surface = Surface::prepare(
            &rest,
            &PrepareOptions {
                height: None,
                ..Default::default()
            },
        )?;
        let geometry = CharacterGeometry::new(surface, config, device)?;
        let t = seq.frames();
        let (v, f) = (geometry.surface.positions.len(), geometry.face_count());
        let mut positions = Vec::with_capacity(t * v * 3);
        let mut jacobians = Vec::with_capacity(t * f * 9);
        for k in 0..t {
            let frame = geometry.surface.gather(&seq.frame_positions_f64(k));
            let c = geometry.solver.centroid(&frame);
            positions.extend(
                frame
                    .iter()
                    .flat_map(|p| (*p - c).to_array().map(|x| x as f32)),
            );
            jacobians.extend(
                geometry
                    .jacobians
                    .jacobians(&frame)
                    .iter()
                    .flat_map(mat3_to_row_major),
            );
        }
        // Only generated bodies know their shape code: a rigged character's or a MakeHuman
        // body's stored beta is the average body's, which would teach the predictor wrong.
        let known = !matches!(seq.variant.as_str(), "rigged" | "makehuman");
        let beta = (known && seq.beta_normalized.len() == config.beta_dim)
            .then(|| Tensor::from_vec(seq.beta_normalized.to_vec(), (1, config.beta_dim), device))
            .transpose()?;
        // Gathered like positions, so the weights follow the welded surface.
        let dynamic = (!seq.dynamic.is_empty()).then(|| {
            let as_points: Vec<DVec3> = seq.dynamic.iter().map(|&w| DVec3::X * w as f64).collect();
            geometry
                .surface
                .gather(&as_points)
                .iter()
                .map(|p| p.x)
                .collect()
        });
        Ok(Self {
            dynamic,
            name: format!("{}__{}", seq.ids.body, seq.ids.clip),
            category: seq.ids.category.clone(),
            poses: pose_tensor(seq, config, device)?,
            positions: Tensor::from_vec(positions, (t, v, 3), device)?,
            jacobians: Tensor::from_vec(jacobians, (t, f, 9), device)?,
            beta,
            geometry,
        })
    }

    /// Frames.
    pub fn frames(&self) -> usize {
        self.poses.dim(0).unwrap_or(0)
    }
}

/// A window's inputs `(T, input_dim)` for a sequence: its motion's pose features in
/// `config`'s encoding, then the root's motion when the residual reads it
/// ([`ModelConfig::input_dim`]).
pub fn pose_tensor(
    seq: &Sequence,
    config: &ModelConfig,
    device: &Device,
) -> Result<Tensor, ModelError> {
    if config.pose_dim != config.pose_encoding.feature_len() {
        return Err(ModelError::Input(format!(
            "the model takes {} pose features, {:?} gives {}",
            config.pose_dim,
            config.pose_encoding,
            config.pose_encoding.feature_len()
        )));
    }
    let t = seq.frames();
    let width = config.input_dim();
    let root = match config.root_motion_dim() {
        0 => Vec::new(),
        _ => {
            let d3 = |p: &[f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let q4 = |q: &[f32; 4]| {
                glam::DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64)
                    .normalize()
            };
            let translation: Vec<DVec3> = seq.root_translation.iter().map(d3).collect();
            let orientation: Vec<glam::DQuat> = seq.root_orientation.iter().map(q4).collect();
            crate::motion::features::root_motion_features(&translation, &orientation, seq.fps)
        }
    };
    let mut poses = Vec::with_capacity(t * width);
    for k in 0..t {
        let frame = seq.motion_frame(k).ok_or_else(|| {
            ModelError::Input(format!("sequence has no joint rotations for frame {k}"))
        })?;
        poses.extend(config.pose_features(&frame));
        if let Some(r) = root.get(k) {
            poses.extend_from_slice(r);
        }
    }
    if poses.len() != t * width {
        return Err(ModelError::Input(format!(
            "the sequence's root motion does not cover its {t} frames"
        )));
    }
    Ok(Tensor::from_vec(poses, (t, width), device)?)
}

/// Training settings; recorded in the weights' metadata.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainOptions {
    /// Passes over the training sequences.
    pub epochs: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Weight `alpha` of the Jacobian term (paper: 0.05).
    pub jacobian_weight: f64,
    /// Weight of the shape-code term (the beta predictor's supervision).
    pub beta_weight: f64,
    /// Seed of the initialisation and of the sequence order.
    pub seed: u64,
    /// Stop after this many seconds (the run still ends on a finished window).
    pub time_limit_s: Option<f64>,
    /// Cosine decay of the learning rate over the planned `epochs`, window by window, down
    /// to [`COSINE_FLOOR`] of it (deterministic: it counts windows, not seconds). Off: the
    /// rate stays where [`Trainer::set_learning_rate`] puts it.
    #[serde(default)]
    pub cosine: bool,
    /// TRJ only: the first this many epochs train the primary network alone (`J^R = 0`, at
    /// the cost of an NJF step), so the residual starts learning from poses that are
    /// already roughly right.
    #[serde(default)]
    pub primary_epochs: usize,
    /// TRJ only: train the encoders and the residual alone, the shared networks
    /// ([`PRIMARY_PREFIXES`], from a warm start) held as they are.
    #[serde(default)]
    pub freeze_primary: bool,
    /// Train on one stretch of this many frames per sequence and epoch, starting where the
    /// seed and the epoch say, instead of on whole sequences: an epoch costs no more than on
    /// clips cut to this length, while over the epochs every frame of the longer clips is
    /// seen. `None`: whole sequences.
    #[serde(default)]
    pub crop_frames: Option<usize>,
    /// TRJ trained jointly: the shared networks ([`PRIMARY_PREFIXES`]) learn at this rate
    /// while the encoders and the residual learn at `learning_rate`, both under the same
    /// schedule, so a warm-started `f_P` can go on fitting at the gentle rate of a resumed
    /// NJF run while the fresh residual learns at a fresh network's. `None`: one rate for all.
    #[serde(default)]
    pub primary_learning_rate: Option<f64>,
}

/// The variables a TRJ model shares with an NJF model: the per-face features, the shape-code
/// predictor and the primary network `f_P` (paper eq. 4-5).
pub const PRIMARY_PREFIXES: [&str; 3] = ["pointnet.", "beta.", "primary."];

/// Warm start: sets every variable of `varmap` whose name starts with one of `prefixes` to
/// its value in the weights file `path` (the rest keep their initialisation), and returns
/// their names. Each must be in the file with the same shape; an error says which is not.
pub fn warm_start(
    varmap: &VarMap,
    path: &std::path::Path,
    prefixes: &[&str],
) -> Result<Vec<String>, ModelError> {
    let weights_error = |reason: String| ModelError::Weights {
        path: path.display().to_string(),
        reason,
    };
    let file = candle_core::safetensors::load(path, &Device::Cpu)
        .map_err(|e| weights_error(e.to_string()))?;
    let data = variables(varmap)?;
    let mut names: Vec<String> = data
        .keys()
        .filter(|name| prefixes.iter().any(|p| name.starts_with(p)))
        .cloned()
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(ModelError::Input(format!(
            "the model has no variables under {prefixes:?} to start from"
        )));
    }
    for name in &names {
        let value = file
            .get(name)
            .ok_or_else(|| weights_error(format!("it has no variable {name}")))?;
        let var = &data[name];
        if value.dims() != var.dims() {
            return Err(weights_error(format!(
                "{name} is {:?} there and {:?} in this model",
                value.dims(),
                var.dims()
            )));
        }
        var.set(&value.to_dtype(var.dtype())?.to_device(var.device())?)?;
    }
    Ok(names)
}

/// The variables of `varmap` by name, locked.
fn variables(
    varmap: &VarMap,
) -> Result<
    std::sync::MutexGuard<'_, std::collections::HashMap<String, candle_core::Var>>,
    ModelError,
> {
    varmap
        .data()
        .lock()
        .map_err(|_| ModelError::Input("the variables' lock is poisoned".into()))
}

/// Where the cosine schedule ends, as a fraction of the starting learning rate.
pub const COSINE_FLOOR: f64 = 0.05;

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 10,
            learning_rate: 1e-3,
            jacobian_weight: 0.05,
            beta_weight: 0.1,
            seed: 1,
            time_limit_s: None,
            cosine: false,
            primary_epochs: 0,
            freeze_primary: false,
            crop_frames: None,
            primary_learning_rate: None,
        }
    }
}

/// Loss terms of one window.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WindowLoss {
    /// Mean squared vertex error, m^2.
    pub vertex: f64,
    /// Mean squared Jacobian error.
    pub jacobian: f64,
    /// Mean squared shape-code error.
    pub beta: f64,
}

/// What training reports as it goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Epoch (from 0).
    pub epoch: usize,
    /// Windows done in this epoch.
    pub window: usize,
    /// Windows per epoch.
    pub windows: usize,
    /// The window's loss.
    pub loss: WindowLoss,
}

/// A trainer: the model, its variables and the optimiser.
pub struct Trainer {
    /// The networks.
    pub model: TrjModel,
    /// Their variables.
    pub varmap: VarMap,
    optimizer: AdamW,
    /// The shared networks' own optimiser, with [`TrainOptions::primary_learning_rate`].
    primary_optimizer: Option<AdamW>,
    options: TrainOptions,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("config", &self.model.config)
            .field("options", &self.options)
            .finish()
    }
}

impl Trainer {
    /// A freshly initialised model (seeded) and its optimiser.
    pub fn new(
        config: ModelConfig,
        options: TrainOptions,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let varmap = VarMap::new();
        let model = TrjModel::new(config, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
        seed_variables(&varmap, options.seed)?;
        Self::with_model(model, varmap, options)
    }

    /// Continues from existing variables (resume: the optimiser's moments restart).
    pub fn with_model(
        model: TrjModel,
        varmap: VarMap,
        options: TrainOptions,
    ) -> Result<Self, ModelError> {
        let params = ParamsAdamW {
            lr: options.learning_rate,
            weight_decay: 0.0,
            ..Default::default()
        };
        if options.freeze_primary && options.primary_learning_rate.is_some() {
            return Err(ModelError::Input(
                "a held primary network has no learning rate of its own".into(),
            ));
        }
        let is_primary = |name: &str| PRIMARY_PREFIXES.iter().any(|p| name.starts_with(p));
        // In name order, so the optimisers' state is laid out the same on every run.
        let group = |primary: bool| -> Result<Vec<candle_core::Var>, ModelError> {
            let data = variables(&varmap)?;
            let mut vars: Vec<_> = data
                .iter()
                .filter(|(name, _)| is_primary(name) == primary)
                .collect();
            vars.sort_by(|a, b| a.0.cmp(b.0));
            Ok(vars.into_iter().map(|(_, v)| v.clone()).collect())
        };
        let (vars, primary_optimizer) = match options.primary_learning_rate {
            _ if options.freeze_primary => (group(false)?, None),
            Some(lr) => {
                let primary = AdamW::new(
                    group(true)?,
                    ParamsAdamW {
                        lr,
                        ..params.clone()
                    },
                )?;
                (group(false)?, Some(primary))
            }
            None => (varmap.all_vars(), None),
        };
        let optimizer = AdamW::new(vars, params)?;
        Ok(Self {
            model,
            varmap,
            optimizer,
            primary_optimizer,
            options,
        })
    }

    /// One optimiser step of every trained variable on `loss`'s gradient.
    fn step(&mut self, loss: &Tensor) -> Result<(), ModelError> {
        let grads = loss.backward()?;
        self.optimizer.step(&grads)?;
        if let Some(primary) = &mut self.primary_optimizer {
            primary.step(&grads)?;
        }
        Ok(())
    }

    /// The loss of one window and the state after it (no optimiser step).
    pub fn window_loss(
        &self,
        sample: &Sample,
        start: usize,
        state: &WindowState,
    ) -> Result<(Tensor, WindowLoss, WindowState), ModelError> {
        self.window_loss_with(sample, start, sample.frames(), state, false)
    }

    /// [`window_loss`](Self::window_loss) of the window from `start`, cut at `end`, with
    /// `primary_only` running the primary network alone (no residual, the state passed
    /// through).
    fn window_loss_with(
        &self,
        sample: &Sample,
        start: usize,
        end: usize,
        state: &WindowState,
        primary_only: bool,
    ) -> Result<(Tensor, WindowLoss, WindowState), ModelError> {
        let len = (end - start).min(self.model.config.window);
        let mut ch = self.model.character(&sample.geometry)?;
        if self.options.freeze_primary {
            ch = crate::nn::model::CharacterTensors {
                features: ch.features.detach(),
                beta: ch.beta.detach(),
                first_layer: ch.first_layer.detach(),
            };
        }
        let inputs = sample.poses.narrow(0, start, len)?;
        let (poses, root) = self.model.split_inputs(&inputs)?;
        let (out, next) = if primary_only {
            let j = self
                .model
                .primary_jacobians(&sample.geometry, &ch, &poses)?;
            let positions = self.model.poisson_positions(&sample.geometry, &j)?;
            let out = crate::nn::model::WindowOutput {
                primary: j.clone(),
                residual: j.zeros_like()?,
                jacobians: j,
                positions,
            };
            (out, state.clone())
        } else if self.options.freeze_primary {
            // Held networks need no graph: `J^P` enters the residual as a constant.
            let primary = self
                .model
                .primary_jacobians(&sample.geometry, &ch, &poses)?
                .detach();
            self.model
                .window_from_primary(&sample.geometry, &ch, primary, root.as_ref(), state)?
        } else {
            self.model
                .forward_window(&sample.geometry, &ch, &inputs, state)?
        };
        let gt_x = sample.positions.narrow(0, start, len)?;
        let gt_j = sample.jacobians.narrow(0, start, len)?;
        // Squared error summed over xyz, mean over vertices and frames (eq. 12).
        let vertex = (out.positions - gt_x)?.sqr()?.sum(2)?.mean_all()?;
        let jacobian = (out.jacobians - gt_j)?.sqr()?.sum(2)?.mean_all()?;
        // The VertexODE baseline's Jacobians are measured, not predicted: no gradient.
        let mut loss = if self.model.config.kind == ModelKind::VertexOde {
            vertex.clone()
        } else {
            (&vertex + (&jacobian * self.options.jacobian_weight)?)?
        };
        let mut beta_loss = 0.0;
        if let Some(beta) = &sample.beta {
            let b = (&ch.beta - beta)?.sqr()?.mean_all()?;
            beta_loss = b.to_scalar::<f32>()? as f64;
            loss = (loss + (b * self.options.beta_weight)?)?;
        }
        let terms = WindowLoss {
            vertex: vertex.to_scalar::<f32>()? as f64,
            jacobian: jacobian.to_scalar::<f32>()? as f64,
            beta: beta_loss,
        };
        Ok((loss, terms, next.detach()))
    }

    /// One pass over `samples` in a seeded order, one optimiser step per window. Returns the
    /// mean loss terms over the windows, or `None` for the epoch if the time limit struck
    /// before any window.
    pub fn epoch(
        &mut self,
        samples: &[Sample],
        epoch: usize,
        deadline: Option<std::time::Instant>,
        mut progress: impl FnMut(Progress),
    ) -> Result<Option<WindowLoss>, ModelError> {
        let w = self.model.config.window;
        let seed = self.options.seed.wrapping_add(epoch as u64);
        let stretches: Vec<(usize, usize)> = samples
            .iter()
            .enumerate()
            .map(|(i, s)| crop(s.frames(), self.options.crop_frames, seed, i))
            .collect();
        let windows: usize = stretches.iter().map(|(a, b)| (b - a).div_ceil(w)).sum();
        let order = shuffled(samples.len(), seed);
        let (mut sum, mut count) = (WindowLoss::default(), 0usize);
        for &i in &order {
            let sample = &samples[i];
            let (first, end) = stretches[i];
            let mut state = self.model.start_state(&sample.geometry)?;
            for start in (first..end).step_by(w) {
                if deadline.is_some_and(|d| std::time::Instant::now() >= d) {
                    return Ok((count > 0).then(|| scale(sum, count)));
                }
                if self.options.cosine {
                    let total = (windows * self.options.epochs).max(1) as f64;
                    let done = (epoch * windows + count) as f64 / total;
                    let cos = 0.5 * (1.0 + (std::f64::consts::PI * done.min(1.0)).cos());
                    self.set_learning_rate(
                        self.options.learning_rate * (COSINE_FLOOR + (1.0 - COSINE_FLOOR) * cos),
                    );
                }
                let primary_only =
                    self.model.config.kind == ModelKind::Trj && epoch < self.options.primary_epochs;
                let (loss, terms, next) =
                    self.window_loss_with(sample, start, end, &state, primary_only)?;
                self.step(&loss)?;
                state = next;
                sum.vertex += terms.vertex;
                sum.jacobian += terms.jacobian;
                sum.beta += terms.beta;
                count += 1;
                progress(Progress {
                    epoch,
                    window: count,
                    windows,
                    loss: terms,
                });
            }
        }
        Ok((count > 0).then(|| scale(sum, count)))
    }

    /// The training options.
    pub fn options(&self) -> &TrainOptions {
        &self.options
    }

    /// The learning rate of the last step.
    pub fn learning_rate(&self) -> f64 {
        self.optimizer.learning_rate()
    }

    /// Changes the learning rate (for a plateau schedule); the shared networks' own rate,
    /// if they have one, keeps its ratio to it.
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.optimizer.set_learning_rate(lr);
        if let (Some(primary), Some(base)) = (
            &mut self.primary_optimizer,
            self.options.primary_learning_rate,
        ) {
            primary.set_learning_rate(lr * base / self.options.learning_rate);
        }
    }
}

fn scale(l: WindowLoss, n: usize) -> WindowLoss {
    let n = n as f64;
    WindowLoss {
        vertex: l.vertex / n,
        jacobian: l.jacobian / n,
        beta: l.beta / n,
    }
}

/// A seeded permutation of `0..n` (SplitMix64 keys, so it is stable across platforms).
pub fn shuffled(n: usize, seed: u64) -> Vec<usize> {
    let mut keyed: Vec<(u64, usize)> = (0..n).map(|i| (mix(seed, i), i)).collect();
    keyed.sort();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// The stretch `[first, end)` of a sequence of `frames` that an epoch with `seed` trains on:
/// `crop_frames` of them at a seeded start (a fixed hash of the seed and the sequence's
/// index), or the whole sequence when it is no longer or no crop is asked for.
pub fn crop(frames: usize, crop_frames: Option<usize>, seed: u64, index: usize) -> (usize, usize) {
    match crop_frames {
        Some(n) if n > 0 && n < frames => {
            // Another stream than the order's, so the start is not tied to the position.
            let first =
                (mix(seed ^ 0xC3A5_C85C_97CB_3127, index) % (frames - n + 1) as u64) as usize;
            (first, first + n)
        }
        _ => (0, frames),
    }
}

/// SplitMix64 of `seed` and `i`: a fixed, well-spread hash.
fn mix(seed: u64, i: usize) -> u64 {
    let mut z = seed.wrapping_add((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
