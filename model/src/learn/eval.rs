//! Evaluation: roll a model over whole sequences and measure it the way the paper's Table 1
//! does, plus what games need (design notes, section 6).

use crate::learn::train::Sample;
use crate::motion::skeleton::{JOINT_COUNT, Joint};
use crate::nn::causal::CausalState;
use crate::nn::model::{ModelError, TrjModel};
use crate::spatial::geometry;
use candle_core::Tensor;
use glam::DVec3;

/// A model's predictions for a whole sequence.
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Positions per frame `(T, V, 3)`, centroid at the origin.
    pub positions: Tensor,
    /// Jacobians per frame `(T, F, 9)`.
    pub jacobians: Tensor,
    /// Frames per window it was computed in (a seam where windows meet falls at every
    /// multiple); 0 for predictions made without windows.
    pub window: usize,
}

/// Runs the model window after window over `poses (T, pose_dim)` with the state carried,
/// exactly as the engine does.
pub fn rollout(model: &TrjModel, sample: &Sample, poses: &Tensor) -> Result<Rollout, ModelError> {
    let ch = model.character(&sample.geometry)?;
    let mut state = model.start_state(&sample.geometry)?;
    let (mut xs, mut js) = (Vec::new(), Vec::new());
    let t = poses.dim(0)?;
    let w = model.config.window;
    for start in (0..t).step_by(w) {
        let len = (t - start).min(w);
        let (out, next) =
            model.forward_window(&sample.geometry, &ch, &poses.narrow(0, start, len)?, &state)?;
        xs.push(out.positions);
        js.push(out.jacobians);
        state = next;
    }
    Ok(Rollout {
        positions: Tensor::cat(&xs, 0)?,
        jacobians: Tensor::cat(&js, 0)?,
        window: w,
    })
}

/// Runs the model over `poses (T, pose_dim)` one frame at a time in the causal mode
/// ([`crate::nn::causal`]), as the engine follows a live skeleton: no frame reads a later
/// pose.
pub fn causal_rollout(
    model: &TrjModel,
    sample: &Sample,
    poses: &Tensor,
) -> Result<Rollout, ModelError> {
    let ch = model.character(&sample.geometry)?;
    let mut state = CausalState::start(model, &sample.geometry)?;
    let (mut xs, mut js) = (Vec::new(), Vec::new());
    for k in 0..poses.dim(0)? {
        let out = model.causal_frame(&sample.geometry, &ch, &poses.get(k)?, &mut state)?;
        xs.push(out.positions);
        js.push(out.jacobians);
    }
    Ok(Rollout {
        positions: Tensor::stack(&xs, 0)?,
        jacobians: Tensor::stack(&js, 0)?,
        window: model.config.window,
    })
}

/// The metrics of one sequence.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Mean vertex-to-vertex error, cm.
    pub v2v_cm: f64,
    /// Mean Frobenius norm of the Jacobian error.
    pub jacobian_l2: f64,
    /// Mean face-normal angle error, degrees.
    pub normal_deg: f64,
    /// Mean |acceleration(pred) - acceleration(GT)| per vertex, cm/frame^2.
    pub jitter: f64,
    /// The ground truth's own mean |acceleration| per vertex, cm/frame^2.
    pub gt_acceleration: f64,
    /// v2v over the last 10% of frames divided by v2v over the first 10%.
    pub drift_ratio: f64,
    /// Mean number of faces per frame whose normal points against the ground truth's.
    pub inverted_faces: f64,
    /// [`inverted_faces`](Self::inverted_faces) left when the faces the ground truth itself
    /// folds ([`geometry::folded_faces`]) are not counted: a prediction that keeps such a
    /// face smooth points against the ground truth's crease there.
    pub inverted_unfolded_faces: f64,
    /// Mean number of faces per frame folded over on themselves
    /// ([`geometry::folded_faces`]), which needs no reference.
    pub folded_faces: f64,
    /// The ground truth's own folded faces per frame.
    pub gt_folded_faces: f64,
    /// Mean |velocity(pred) - velocity(GT)| per vertex, cm/frame: how well the motion
    /// itself is followed, frame to frame ([`TimeErrors`]).
    pub velocity_cm: f64,
    /// v2v over the parts that swing on their own alone, cm (NaN without any).
    pub dynamic_v2v_cm: f64,
    /// [`velocity_cm`](Self::velocity_cm) over the swinging parts alone (NaN without any).
    pub dynamic_velocity_cm: f64,
    /// How far the vertices move from the last frame of a window to the first of the next,
    /// over how far the ground truth's move there (mean over vertices, summed over the
    /// seams): 1 when a seam moves like the motion itself, above 1 when it jumps. NaN for
    /// predictions without windows or sequences without a seam.
    pub seam_move_ratio: f64,
    /// Frames measured.
    pub frames: usize,
}

/// The errors of a motion in time: of each vertex's frame-to-frame velocity, and on the
/// parts that swing on their own (tails: [`Sample::dynamic`]) apart, in cm and cm/frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeErrors {
    /// Mean |velocity(pred) - velocity(GT)| over vertices and frame pairs, cm/frame.
    pub velocity_cm: f64,
    /// Mean vertex-to-vertex error over the vertices at least half on swinging parts, cm;
    /// NaN when there are none.
    pub dynamic_v2v_cm: f64,
    /// Their velocity error, cm/frame; NaN when there are none.
    pub dynamic_velocity_cm: f64,
}

impl TimeErrors {
    /// Of predicted and ground-truth positions `[T * V]`, frame-major, with each vertex's
    /// share of swinging parts `dynamic` (`[V]`, or `None`).
    pub fn of(pred: &[DVec3], gt: &[DVec3], vertices: usize, dynamic: Option<&[f64]>) -> Self {
        let t = pred.len() / vertices.max(1);
        let velocity_error = |k: usize, i: usize| {
            let at = |p: &[DVec3]| p[k * vertices + i] - p[(k - 1) * vertices + i];
            (at(pred) - at(gt)).length()
        };
        let pairs = t.saturating_sub(1);
        let mean = |sum: f64, n: usize| match n {
            0 => f64::NAN,
            n => 100.0 * sum / n as f64,
        };
        let all: f64 = (1..t)
            .flat_map(|k| (0..vertices).map(move |i| (k, i)))
            .map(|(k, i)| velocity_error(k, i))
            .sum();
        let parts: Vec<usize> = dynamic
            .map(|w| (0..vertices).filter(|&i| w[i] >= 0.5).collect())
            .unwrap_or_default();
        let v2v: f64 = (0..t)
            .flat_map(|k| parts.iter().map(move |&i| k * vertices + i))
            .map(|j| pred[j].distance(gt[j]))
            .sum();
        let velocity: f64 = (1..t)
            .flat_map(|k| parts.iter().map(move |&i| (k, i)))
            .map(|(k, i)| velocity_error(k, i))
            .sum();
        TimeErrors {
            velocity_cm: mean(all, pairs * vertices),
            dynamic_v2v_cm: mean(v2v, t * parts.len()),
            dynamic_velocity_cm: mean(velocity, pairs * parts.len()),
        }
    }
}

/// Face-normal errors summed over frames ([`FaceCounts::add_frame`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaceCounts {
    /// Sum of the angles between predicted and ground-truth face normals, degrees.
    pub normal_deg: f64,
    /// Faces whose normal points against the ground truth's.
    pub inverted: usize,
    /// Of those, the ones the ground truth does not fold.
    pub inverted_unfolded: usize,
    /// Folded faces of the prediction ([`geometry::folded_faces`]).
    pub folded: usize,
    /// Folded faces of the ground truth.
    pub gt_folded: usize,
}

impl FaceCounts {
    /// Adds one frame's face normals, predicted and ground truth, on faces with
    /// `neighbours` ([`geometry::face_neighbours`]).
    pub fn add_frame(&mut self, pred: &[DVec3], gt: &[DVec3], neighbours: &[Vec<u32>]) {
        self.folded += geometry::folded_faces(pred, neighbours);
        let gt_mask = geometry::folded_mask(gt, neighbours);
        for ((a, b), gt_fold) in pred.iter().zip(gt).zip(gt_mask) {
            let c = a.dot(*b).clamp(-1.0, 1.0);
            self.normal_deg += c.acos().to_degrees();
            self.gt_folded += usize::from(gt_fold);
            if c < 0.0 {
                self.inverted += 1;
                self.inverted_unfolded += usize::from(!gt_fold);
            }
        }
    }
}

/// Compares predictions with ground truth `(T, V, 3)` / `(T, F, 9)`.
pub fn metrics(
    sample: &Sample,
    gt_positions: &Tensor,
    gt_jacobians: &Tensor,
    pred: &Rollout,
) -> Result<Metrics, ModelError> {
    let to3 = |t: &Tensor| -> Result<Vec<DVec3>, ModelError> {
        let v: Vec<f32> = t.flatten_all()?.to_vec1()?;
        Ok(v.chunks_exact(3)
            .map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64))
            .collect())
    };
    let (x, g) = (to3(&pred.positions)?, to3(gt_positions)?);
    let v = sample.geometry.surface.positions.len();
    let t = x.len() / v;
    if g.len() != x.len() || t == 0 {
        return Err(ModelError::Input(
            "prediction and ground truth differ in size".into(),
        ));
    }
    let faces = &sample.geometry.surface.faces;
    let frame_v2v: Vec<f64> = (0..t)
        .map(|k| {
            (0..v)
                .map(|i| x[k * v + i].distance(g[k * v + i]))
                .sum::<f64>()
                / v as f64
        })
        .collect();
    let neighbours = geometry::face_neighbours(faces);
    let mut counts = FaceCounts::default();
    for k in 0..t {
        let np = geometry::face_normals(&x[k * v..(k + 1) * v], faces);
        let ng = geometry::face_normals(&g[k * v..(k + 1) * v], faces);
        counts.add_frame(&np, &ng, &neighbours);
    }
    let (mut jitter, mut acc_gt) = (0.0, 0.0);
    for k in 1..t.saturating_sub(1) {
        for i in 0..v {
            let acc = |p: &[DVec3]| p[(k + 1) * v + i] - 2.0 * p[k * v + i] + p[(k - 1) * v + i];
            jitter += (acc(&x) - acc(&g)).length();
            acc_gt += acc(&g).length();
        }
    }
    let inner = (t.saturating_sub(2) * v).max(1) as f64;
    let jd: f64 = (pred.jacobians.clone() - gt_jacobians)?
        .sqr()?
        .sum(2)?
        .sqrt()?
        .mean_all()?
        .to_scalar::<f32>()? as f64;
    let tenth = (t / 10).max(1);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let time = TimeErrors::of(&x, &g, v, sample.dynamic.as_deref());
    let seam_move_ratio = match pred.window {
        0 => f64::NAN,
        w => {
            let moved = |p: &[DVec3], k: usize| -> f64 {
                (0..v)
                    .map(|i| p[k * v + i].distance(p[(k - 1) * v + i]))
                    .sum()
            };
            let seams: Vec<usize> = (w..t).step_by(w).collect();
            let gt: f64 = seams.iter().map(|&k| moved(&g, k)).sum();
            match seams.is_empty() || gt <= 0.0 {
                true => f64::NAN,
                false => seams.iter().map(|&k| moved(&x, k)).sum::<f64>() / gt,
            }
        }
    };
    Ok(Metrics {
        seam_move_ratio,
        velocity_cm: time.velocity_cm,
        dynamic_v2v_cm: time.dynamic_v2v_cm,
        dynamic_velocity_cm: time.dynamic_velocity_cm,
        v2v_cm: 100.0 * mean(&frame_v2v),
        jacobian_l2: jd,
        normal_deg: counts.normal_deg / (t * faces.len()) as f64,
        jitter: 100.0 * jitter / inner,
        gt_acceleration: 100.0 * acc_gt / inner,
        drift_ratio: mean(&frame_v2v[t - tenth..]) / mean(&frame_v2v[..tenth]).max(1e-12),
        inverted_faces: counts.inverted as f64 / t as f64,
        inverted_unfolded_faces: counts.inverted_unfolded as f64 / t as f64,
        folded_faces: counts.folded as f64 / t as f64,
        gt_folded_faces: counts.gt_folded as f64 / t as f64,
        frames: t,
    })
}

/// What the Poisson solve and the placement of parts add on their own (the oracle): the
/// ground truth's own Jacobians put through them, against the ground truth. On one closed
/// skin this is round-off; on a character of several pieces it is the placement's error,
/// which no network can win back.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct OracleError {
    /// Mean vertex-to-vertex error over vertices and frames, cm.
    pub v2v_cm: f64,
    /// The largest of the frames' mean vertex-to-vertex errors, cm.
    pub worst_frame_cm: f64,
    /// The largest single vertex error over all frames, cm.
    pub worst_vertex_cm: f64,
    /// Frames measured.
    pub frames: usize,
    /// Separate pieces the mesh is placed as.
    pub pieces: usize,
}

/// The oracle of a sequence ([`OracleError`]): its ground-truth Jacobians through the
/// sample's solver, both sides centred alike.
pub fn oracle(sample: &Sample) -> Result<OracleError, ModelError> {
    let (t, f) = (sample.frames(), sample.geometry.face_count());
    let v = sample.geometry.solver.vertex_count();
    let j: Vec<f32> = sample.jacobians.flatten_all()?.to_vec1()?;
    let gt: Vec<f32> = sample.positions.flatten_all()?.to_vec1()?;
    if j.len() != t * f * 9 || gt.len() != t * v * 3 {
        return Err(ModelError::Input(
            "the sample's ground truth does not match its mesh".into(),
        ));
    }
    let frames = (0..t).map(|k| {
        let js = j[k * f * 9..(k + 1) * f * 9]
            .chunks_exact(9)
            .map(crate::spatial::poisson::mat3_from_row_major)
            .collect();
        let xs = gt[k * v * 3..(k + 1) * v * 3]
            .chunks_exact(3)
            .map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64))
            .collect();
        (js, xs)
    });
    Ok(oracle_frames(&sample.geometry.solver, frames))
}

/// The oracle over frames given as `(ground-truth Jacobians, ground-truth positions)`, each
/// frame solved with its centroid where the ground truth's is.
pub fn oracle_frames(
    solver: &crate::spatial::poisson::PoissonSolver,
    frames: impl Iterator<Item = (Vec<glam::DMat3>, Vec<DVec3>)>,
) -> OracleError {
    let mut out = OracleError {
        pieces: solver.placement().piece_count(),
        ..Default::default()
    };
    let mut sum = 0.0;
    for (j, gt) in frames {
        let x = solver.solve(&j, solver.centroid(&gt));
        let mut frame = 0.0;
        for (a, b) in x.iter().zip(&gt) {
            let d = 100.0 * a.distance(*b);
            frame += d;
            out.worst_vertex_cm = out.worst_vertex_cm.max(d);
        }
        frame /= gt.len().max(1) as f64;
        sum += frame;
        out.worst_frame_cm = out.worst_frame_cm.max(frame);
        out.frames += 1;
    }
    out.v2v_cm = sum / out.frames.max(1) as f64;
    out
}

/// Mean v2v the method must stay under on held-out data, cm.
pub const V2V_TARGET_CM: f64 = 2.0;
/// How far the jitter may exceed the ground truth's own acceleration: at most this many
/// times it.
pub const JITTER_TARGET: f64 = 1.5;
/// The most the drift ratio (the last tenth's v2v over the first's) may reach.
pub const DRIFT_TARGET: f64 = 1.3;

/// A model's metrics over a whole split: the mean of each over the sequences, and the drift
/// of the long sequence.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Mean of [`Metrics::v2v_cm`].
    pub v2v_cm: f64,
    /// Mean of [`Metrics::jacobian_l2`].
    pub jacobian_l2: f64,
    /// Mean of [`Metrics::normal_deg`].
    pub normal_deg: f64,
    /// Mean of [`Metrics::jitter`].
    pub jitter: f64,
    /// Mean of [`Metrics::gt_acceleration`].
    pub gt_acceleration: f64,
    /// Mean of [`Metrics::inverted_faces`].
    pub inverted_faces: f64,
    /// Mean of [`Metrics::inverted_unfolded_faces`].
    pub inverted_unfolded_faces: f64,
    /// Mean of [`Metrics::velocity_cm`].
    pub velocity_cm: f64,
    /// Mean of [`Metrics::dynamic_v2v_cm`] over the sequences with swinging parts (NaN
    /// without any).
    pub dynamic_v2v_cm: f64,
    /// The drift ratio of the long sequence ([`drift_sequence`]).
    pub drift_ratio: f64,
}

impl Summary {
    /// The means of `per_sequence` (all NaN when it is empty), with the long sequence's
    /// `drift_ratio`.
    pub fn of(per_sequence: &[Metrics], drift_ratio: f64) -> Self {
        let mean = |f: fn(&Metrics) -> f64| {
            per_sequence.iter().map(f).sum::<f64>() / per_sequence.len() as f64
        };
        Self {
            v2v_cm: mean(|m| m.v2v_cm),
            jacobian_l2: mean(|m| m.jacobian_l2),
            normal_deg: mean(|m| m.normal_deg),
            jitter: mean(|m| m.jitter),
            gt_acceleration: mean(|m| m.gt_acceleration),
            inverted_faces: mean(|m| m.inverted_faces),
            inverted_unfolded_faces: mean(|m| m.inverted_unfolded_faces),
            velocity_cm: mean(|m| m.velocity_cm),
            dynamic_v2v_cm: {
                let with: Vec<f64> = per_sequence
                    .iter()
                    .map(|m| m.dynamic_v2v_cm)
                    .filter(|d| !d.is_nan())
                    .collect();
                with.iter().sum::<f64>() / with.len() as f64
            },
            drift_ratio,
        }
    }

    /// The metrics a method must beat its baselines on, lower being better in each:
    /// `(name, value)`.
    pub fn compared(&self) -> [(&'static str, f64); 7] {
        [
            ("v2v", self.v2v_cm),
            ("velocity", self.velocity_cm),
            ("Jacobian L2", self.jacobian_l2),
            ("normal", self.normal_deg),
            ("jitter", self.jitter),
            ("inverted faces", self.inverted_faces),
            ("drift", self.drift_ratio),
        ]
    }
}

/// One target on held-out data, measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TargetCheck {
    /// What is asked.
    pub target: String,
    /// What was measured, in words and numbers.
    pub measured: String,
    /// Whether the measurement meets it.
    pub met: bool,
}

/// The targets the method is held to on held-out data, measured on `method`'s summary
/// against each of `baselines`: lower than every baseline on every metric of
/// [`Summary::compared`] (the paper's claim), mean v2v under [`V2V_TARGET_CM`], jitter under
/// [`JITTER_TARGET`] times the ground truth's own acceleration, drift at most
/// [`DRIFT_TARGET`], and no inverted faces. A NaN never meets a target.
pub fn check_targets(method: &Summary, baselines: &[(&str, Summary)]) -> Vec<TargetCheck> {
    let mut checks: Vec<TargetCheck> = baselines
        .iter()
        .map(|(name, baseline)| {
            let (ahead, behind): (Vec<_>, Vec<_>) = method
                .compared()
                .into_iter()
                .zip(baseline.compared())
                .partition(|((_, a), (_, b))| a < b);
            let measured = if behind.is_empty() {
                "ahead on every metric".to_string()
            } else {
                let behind: Vec<String> = behind
                    .iter()
                    .map(|((metric, a), (_, b))| format!("{metric} ({a:.3} against {b:.3})"))
                    .collect();
                let ahead: Vec<&str> = ahead.iter().map(|((metric, _), _)| *metric).collect();
                let ahead = match ahead.is_empty() {
                    true => String::new(),
                    false => format!("; ahead on {}", ahead.join(", ")),
                };
                format!("not ahead on {}{ahead}", behind.join(", "))
            };
            TargetCheck {
                target: format!("better than {name} on every metric"),
                measured,
                met: behind.is_empty(),
            }
        })
        .collect();
    let jitter_bound = JITTER_TARGET * method.gt_acceleration;
    checks.extend([
        TargetCheck {
            target: format!("mean v2v under {V2V_TARGET_CM} cm"),
            measured: format!("{:.3} cm", method.v2v_cm),
            met: method.v2v_cm < V2V_TARGET_CM,
        },
        TargetCheck {
            target: format!("jitter under {JITTER_TARGET}x the ground truth's acceleration"),
            measured: format!(
                "{:.3} against {JITTER_TARGET} x {:.3} = {jitter_bound:.3} cm/frame^2",
                method.jitter, method.gt_acceleration
            ),
            met: method.jitter < jitter_bound,
        },
        TargetCheck {
            target: format!(
                "drift (last / first 10 % of the long sequence) at most {DRIFT_TARGET}"
            ),
            measured: format!("{:.3}", method.drift_ratio),
            met: method.drift_ratio <= DRIFT_TARGET,
        },
        TargetCheck {
            target: "no inverted faces".into(),
            measured: format!(
                "{:.3} per frame ({:.3} where the ground truth does not fold)",
                method.inverted_faces, method.inverted_unfolded_faces
            ),
            met: method.inverted_faces == 0.0,
        },
    ]);
    checks
}

/// Frame indices of the drift sequence of `length` frames from a clip of `frames`: the
/// clip's first frames played forwards and backwards ([`ping_pong`]), as many of them as let
/// the last tenth of the sequence replay exactly the frames of the first tenth (the turn's
/// period divides the tenth, which [`metrics`] compares). A model without state then scores
/// a drift of exactly 1 whatever the clip shows, so the ratio measures the carried state,
/// not which poses the two tenths happen to hold.
pub fn drift_sequence(frames: usize, length: usize) -> Vec<usize> {
    let tenth = (length / 10).max(1);
    let longest = 2 * frames.saturating_sub(1);
    // Periods are even (there and back); the longest that fits the clip and divides both
    // the tenth and the start of the last tenth.
    let period = (2..=longest.min(tenth))
        .rev()
        .find(|p| p % 2 == 0 && tenth % p == 0 && (length - tenth) % p == 0);
    match period {
        Some(p) => ping_pong(p / 2 + 1, length),
        None => ping_pong(frames, length),
    }
}

/// Frame indices of a long sequence made from a short one played forwards and backwards
/// (no jump at the turns), for drift measurements over thousands of frames.
pub fn ping_pong(frames: usize, length: usize) -> Vec<usize> {
    if frames < 2 {
        return vec![0; length];
    }
    let period = 2 * (frames - 1);
    (0..length)
        .map(|i| {
            let p = i % period;
            if p < frames { p } else { period - p }
        })
        .collect()
}

/// The body regions of [`region_v2v`], each a group of stick-figure joints.
pub const REGIONS: [&str; 5] = ["head", "torso", "arm", "thigh", "shin_foot"];

/// The region (an index into [`REGIONS`]) of a stick-figure joint.
pub fn joint_region(joint: Joint) -> usize {
    use Joint::*;
    match joint {
        Neck | Head => 0,
        Pelvis | Spine1 | Spine2 | Spine3 | LeftCollar | RightCollar => 1,
        LeftShoulder | RightShoulder | LeftElbow | RightElbow | LeftWrist | RightWrist => 2,
        LeftHip | RightHip | LeftKnee | RightKnee => 3,
        LeftAnkle | RightAnkle | LeftFoot | RightFoot => 4,
    }
}

/// Each vertex's region: that of the rest joint nearest to it. `rest` and `joints` must be in
/// the same frame (a sequence's rest mesh and rest stick figure, `joints[i]` being joint `i`).
pub fn vertex_regions(rest: &[DVec3], joints: &[DVec3]) -> Result<Vec<usize>, ModelError> {
    if joints.len() != JOINT_COUNT {
        return Err(ModelError::Input(format!(
            "a stick figure has {JOINT_COUNT} joints, not {}",
            joints.len()
        )));
    }
    Ok(rest
        .iter()
        .map(|p| {
            let nearest = Joint::ALL
                .into_iter()
                .min_by(|&a, &b| {
                    p.distance(joints[a.index()])
                        .total_cmp(&p.distance(joints[b.index()]))
                })
                .unwrap_or(Joint::Pelvis);
            joint_region(nearest)
        })
        .collect())
}

/// Mean vertex-to-vertex error (cm) per region over all frames of `(T, V, 3)` positions, so
/// that a researcher sees where on the body the error is; NaN for a region with no vertex.
pub fn region_v2v(
    gt_positions: &Tensor,
    pred_positions: &Tensor,
    regions: &[usize],
) -> Result<[f64; REGIONS.len()], ModelError> {
    let (_, v, _) = gt_positions.dims3()?;
    if pred_positions.dims() != gt_positions.dims()
        || regions.len() != v
        || regions.iter().any(|&r| r >= REGIONS.len())
    {
        return Err(ModelError::Input(format!(
            "region_v2v: positions {:?} and {:?} with {} regions do not match",
            gt_positions.dims(),
            pred_positions.dims(),
            regions.len()
        )));
    }
    let g: Vec<f32> = gt_positions.flatten_all()?.to_vec1()?;
    let x: Vec<f32> = pred_positions.flatten_all()?.to_vec1()?;
    let (mut sum, mut count) = ([0.0f64; REGIONS.len()], [0usize; REGIONS.len()]);
    for (k, (a, b)) in x.chunks_exact(3).zip(g.chunks_exact(3)).enumerate() {
        let r = regions[k % v];
        let d = (0..3).map(|i| ((a[i] - b[i]) as f64).powi(2)).sum::<f64>();
        sum[r] += d.sqrt();
        count[r] += 1;
    }
    Ok(std::array::from_fn(|r| {
        if count[r] == 0 {
            f64::NAN
        } else {
            100.0 * sum[r] / count[r] as f64
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(v2v_cm: f64, inverted_faces: f64, drift_ratio: f64) -> Summary {
        Summary {
            v2v_cm,
            jacobian_l2: 0.25,
            normal_deg: 6.0,
            jitter: 0.5,
            gt_acceleration: 1.0,
            inverted_faces,
            inverted_unfolded_faces: inverted_faces / 2.0,
            velocity_cm: 0.3,
            dynamic_v2v_cm: f64::NAN,
            drift_ratio,
        }
    }

    #[test]
    fn targets_are_met_only_where_the_numbers_meet_them() {
        let met = |checks: &[TargetCheck]| checks.iter().map(|c| c.met).collect::<Vec<_>>();
        // Ahead of the baseline on everything, under every bound.
        let good = Summary {
            jacobian_l2: 0.2,
            normal_deg: 5.0,
            jitter: 0.4,
            velocity_cm: 0.2,
            ..summary(1.5, 0.0, 1.0)
        };
        let baseline = summary(1.6, 0.5, 1.01);
        let checks = check_targets(&good, &[("NJF", baseline)]);
        assert_eq!(met(&checks), [true; 5]);
        assert_eq!(checks[0].target, "better than NJF on every metric");
        assert_eq!(checks[0].measured, "ahead on every metric");

        // Level on one metric is not ahead; each bound is checked on its own number.
        let level = Summary {
            normal_deg: 6.0,
            ..good
        };
        let worse = Summary {
            normal_deg: 7.0,
            ..summary(2.1, 0.25, 1.31)
        };
        let checks = check_targets(&level, &[("NJF", baseline), ("VertexODE", worse)]);
        assert_eq!(met(&checks), [false, true, true, true, true, true]);
        assert_eq!(
            checks[0].measured,
            "not ahead on normal (6.000 against 6.000); \
             ahead on v2v, velocity, Jacobian L2, jitter, inverted faces, drift"
        );
        let checks = check_targets(&worse, &[]);
        assert_eq!(met(&checks), [false, true, false, false]);
        assert_eq!(
            checks[1].measured,
            "0.500 against 1.5 x 1.000 = 1.500 cm/frame^2"
        );
        assert_eq!(
            checks[3].measured,
            "0.250 per frame (0.125 where the ground truth does not fold)"
        );
        // Jitter at the bound does not meet it; a NaN meets nothing.
        let loud = Summary {
            jitter: 1.5,
            ..good
        };
        assert!(!check_targets(&loud, &[])[1].met);
        let nan = Summary::of(&[], f64::NAN);
        assert!(nan.v2v_cm.is_nan() && nan.gt_acceleration.is_nan());
        assert_eq!(met(&check_targets(&nan, &[("NJF", baseline)])), [false; 5]);
        // The summary is the mean over sequences, with the long sequence's drift.
        let per = [
            Metrics {
                v2v_cm: 1.0,
                inverted_faces: 2.0,
                ..Metrics::default()
            },
            Metrics {
                v2v_cm: 3.0,
                ..Metrics::default()
            },
        ];
        let s = Summary::of(&per, 1.2);
        assert_eq!((s.v2v_cm, s.inverted_faces, s.drift_ratio), (2.0, 1.0, 1.2));
    }

    #[test]
    fn time_errors_of_a_known_displacement() {
        // Two vertices over three frames, the ground truth still. The prediction moves
        // vertex 0 by 1 cm a frame along x (velocity error 1 cm/frame on it) and holds
        // vertex 1, a swinging part, 2 cm off (v2v 2 cm there, no velocity error).
        let gt = vec![DVec3::ZERO; 6];
        let pred: Vec<DVec3> = (0..3)
            .flat_map(|k| [DVec3::X * 0.01 * k as f64, DVec3::Y * 0.02])
            .collect();
        let e = TimeErrors::of(&pred, &gt, 2, Some(&[0.0, 1.0]));
        assert!((e.velocity_cm - 0.5).abs() < 1e-12, "{e:?}");
        assert!((e.dynamic_v2v_cm - 2.0).abs() < 1e-12, "{e:?}");
        assert!(e.dynamic_velocity_cm.abs() < 1e-12, "{e:?}");
        // Without swinging parts, or with weights under one half, those are NaN.
        let none = TimeErrors::of(&pred, &gt, 2, None);
        assert!(none.dynamic_v2v_cm.is_nan() && none.dynamic_velocity_cm.is_nan());
        assert_eq!(none.velocity_cm, e.velocity_cm);
        assert!(
            TimeErrors::of(&pred, &gt, 2, Some(&[0.4, 0.4]))
                .dynamic_v2v_cm
                .is_nan()
        );
        // The summary's swinging-part v2v leaves out sequences without any.
        let per = [
            Metrics {
                dynamic_v2v_cm: 3.0,
                ..Metrics::default()
            },
            Metrics {
                dynamic_v2v_cm: f64::NAN,
                ..Metrics::default()
            },
        ];
        assert_eq!(Summary::of(&per, 1.0).dynamic_v2v_cm, 3.0);
    }

    fn counts(c: &FaceCounts) -> (usize, usize, usize, usize) {
        (c.inverted, c.inverted_unfolded, c.folded, c.gt_folded)
    }

    #[test]
    fn inverted_faces_are_counted_apart_where_the_ground_truth_folds() {
        // A unit square split along its diagonal 0-2, vertex 3 turned 120 degrees about
        // that diagonal: both faces fold (`geometry::folded_faces`), face 1 flips.
        let faces = [[0, 1, 2], [0, 2, 3]];
        let neighbours = geometry::face_neighbours(&faces);
        let axis = DVec3::new(1.0, 1.0, 0.0).normalize();
        let turned = glam::DQuat::from_axis_angle(axis, -120f64.to_radians()) * DVec3::Y;
        let flat = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        let folded = [flat[0], flat[1], flat[2], turned];
        let flat = geometry::face_normals(&flat, &faces);
        let folded = geometry::face_normals(&folded, &faces);

        // A smooth prediction of a folded ground truth: face 1 points against it, but the
        // ground truth folds there, so it is not counted the second time.
        let mut smooth = FaceCounts::default();
        smooth.add_frame(&flat, &folded, &neighbours);
        assert_eq!(counts(&smooth), (1, 0, 0, 2));
        assert!(
            (smooth.normal_deg - 120.0).abs() < 1e-9,
            "{}",
            smooth.normal_deg
        );
        // A prediction that folds what the ground truth keeps smooth counts both times.
        let mut creased = FaceCounts::default();
        creased.add_frame(&folded, &flat, &neighbours);
        assert_eq!(counts(&creased), (1, 1, 2, 0));
        // Frames add up.
        creased.add_frame(&flat, &flat, &neighbours);
        assert_eq!((creased.inverted, creased.gt_folded), (1, 0));
        assert!((creased.normal_deg - 120.0).abs() < 1e-9);
    }
}
