//! The causal mode (one frame at a time, for live sources) on tiny models with every path
//! live: it reads no later pose, it equals the clip mode wherever the two must agree, and it
//! carries the residual across windows.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use glam::DVec3;
use std::sync::Arc;
use trj::learn::eval::{causal_rollout, rollout};
use trj::learn::train::Sample;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::causal::CausalState;
use trj::nn::model::{CharacterGeometry, ModelKind, TrjModel};
use trj::runtime::inference::Animator;

mod tiny_model;
use tiny_model::{WINDOW, max_diff, poses, tiny_config};

/// A tiny model with every path live, so that the residual moves.
fn model(kind: ModelKind) -> (TrjModel, VarMap) {
    tiny_model::live(tiny_config(kind), 11)
}

fn sample(model: &TrjModel, poses: &Tensor) -> Sample {
    let mut mesh = shapes::icosphere(1, 0.5);
    for p in &mut mesh.positions {
        *p = DVec3::new(p.x * 1.2, p.y + 0.1 * p.x * p.x, p.z * 0.9);
    }
    let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
    let geometry = CharacterGeometry::new(surface, &model.config, &Device::Cpu).unwrap();
    let t = poses.dim(0).unwrap();
    let (v, f) = (geometry.surface.positions.len(), geometry.face_count());
    Sample {
        name: "body__clip".into(),
        category: "clip".into(),
        poses: poses.clone(),
        positions: Tensor::zeros((t, v, 3), DType::F32, &Device::Cpu).unwrap(),
        jacobians: Tensor::zeros((t, f, 9), DType::F32, &Device::Cpu).unwrap(),
        geometry,
        beta: None,
        dynamic: None,
    }
}

fn frames(t: &Tensor, range: std::ops::Range<usize>) -> Tensor {
    t.narrow(0, range.start, range.len()).unwrap()
}

/// Frames up to `k` are the same, bit for bit, whatever the poses after `k` are; the clip
/// mode, which reads its whole window, does change within the window (so the check has
/// teeth).
#[test]
fn no_frame_reads_a_later_pose() {
    let (model, _vm) = model(ModelKind::Trj);
    let a = poses(3 * WINDOW, 0.2);
    let k = WINDOW + 3;
    let later = (poses(3 * WINDOW, 2.9).narrow(0, k + 1, 3 * WINDOW - k - 1)).unwrap();
    let b = Tensor::cat(&[&a.narrow(0, 0, k + 1).unwrap(), &later], 0).unwrap();
    let s = sample(&model, &a);
    let (ca, cb) = (
        causal_rollout(&model, &s, &a).unwrap(),
        causal_rollout(&model, &s, &b).unwrap(),
    );
    assert_eq!(
        max_diff(
            &frames(&ca.positions, 0..k + 1),
            &frames(&cb.positions, 0..k + 1)
        ),
        0.0
    );
    assert!(
        max_diff(&ca.positions, &cb.positions) > 1e-4,
        "later frames differ"
    );
    let (wa, wb) = (
        rollout(&model, &s, &a).unwrap(),
        rollout(&model, &s, &b).unwrap(),
    );
    assert!(
        max_diff(
            &frames(&wa.positions, WINDOW..k + 1),
            &frames(&wb.positions, WINDOW..k + 1)
        ) > 1e-6,
        "the clip mode reads its window's later poses"
    );
}

/// A motion standing still encodes the same in both modes (every window of it is the same
/// frame repeated), so the two give the same frames; so do weights without a residual (NJF)
/// on any motion. (A clip's last window may be short, and the clip mode then encodes fewer
/// frames; a live source has no last window, so whole windows are compared.)
#[test]
fn the_causal_mode_equals_the_clip_mode_where_nothing_later_is_read() {
    let (trj, _a) = model(ModelKind::Trj);
    let still = poses(1, 0.7)
        .broadcast_as((3 * WINDOW, 5))
        .unwrap()
        .contiguous()
        .unwrap();
    let s = sample(&trj, &still);
    let (c, w) = (
        causal_rollout(&trj, &s, &still).unwrap(),
        rollout(&trj, &s, &still).unwrap(),
    );
    assert!(max_diff(&c.positions, &w.positions) < 1e-5);
    assert!(max_diff(&c.jacobians, &w.jacobians) < 1e-5);
    assert_eq!((c.window, w.window), (WINDOW, WINDOW));

    let (njf, _b) = model(ModelKind::Njf);
    let moving = poses(2 * WINDOW + 5, 0.4);
    let s = sample(&njf, &moving);
    let (c, w) = (
        causal_rollout(&njf, &s, &moving).unwrap(),
        rollout(&njf, &s, &moving).unwrap(),
    );
    assert!(max_diff(&c.positions, &w.positions) < 1e-5);
}

/// The residual starts at zero, is carried into the next window (not reset there) and
/// differs from the clip mode's on a moving motion, whose windows' own poses the causal
/// mode does not read.
#[test]
fn the_residual_is_carried_across_windows() {
    let (model, _vm) = model(ModelKind::Trj);
    let p = poses(2 * WINDOW + 1, 0.1);
    let s = sample(&model, &p);
    let ch = model.character(&s.geometry).unwrap();
    let mut state = CausalState::start(&model, &s.geometry).unwrap();
    let mut residuals = Vec::new();
    for k in 0..p.dim(0).unwrap() {
        assert_eq!(state.phase(), k % WINDOW);
        let frame = p.get(k).unwrap();
        let out = model
            .causal_frame(&s.geometry, &ch, &frame, &mut state)
            .unwrap();
        let primary = model
            .primary_jacobians(&s.geometry, &ch, &frame.unsqueeze(0).unwrap())
            .unwrap()
            .squeeze(0)
            .unwrap();
        residuals.push((out.jacobians - primary).unwrap());
    }
    let size = |t: &Tensor| -> f32 { t.abs().unwrap().sum_all().unwrap().to_scalar().unwrap() };
    assert!(size(&residuals[0]) < 1e-7, "J^R = 0 at the start");
    assert!(size(&residuals[WINDOW]) > 1e-4, "carried into window 2");
    // Across the seam J^R moves by one Euler step, like any other step.
    let step = |a: usize| size(&(&residuals[a + 1] - &residuals[a]).unwrap());
    assert!(step(WINDOW - 1) < 3.0 * step(WINDOW - 2) + 1e-6);
    let w = rollout(&model, &s, &p).unwrap();
    let c = causal_rollout(&model, &s, &p).unwrap();
    assert!(max_diff(&c.jacobians, &w.jacobians) > 1e-6);
}

/// The engine's entry point gives the rollout's frames placed at the rest centroid, refuses
/// bad poses without losing its state, and starts over on `reset`.
#[test]
fn the_animator_plays_frames_as_the_causal_rollout_does() {
    let (model, _vm) = model(ModelKind::Trj);
    let p = poses(WINDOW + 4, 0.5);
    let s = sample(&model, &p);
    let reference = causal_rollout(&model, &s, &p).unwrap().positions;
    let model = Arc::new(model);
    let mut animator = Animator::new(model.clone(), s.geometry.surface.clone()).unwrap();
    let c = s.geometry.solver.centroid(&s.geometry.surface.positions);
    let rows: Vec<Vec<f32>> = p.to_vec2().unwrap();
    let check = |k: usize, x: &[DVec3]| {
        let r: Vec<f32> = reference
            .get(k)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (i, q) in x.iter().enumerate() {
            for d in 0..3 {
                assert!(
                    ((q[d] - c[d]) as f32 - r[i * 3 + d]).abs() < 1e-5,
                    "frame {k}"
                );
            }
        }
    };
    for (k, row) in rows.iter().enumerate() {
        if k == 5 {
            assert!(animator.next_frame(&[0.0; 4]).is_err());
            assert!(animator.next_frame(&[f32::NAN; 5]).is_err());
        }
        check(k, &animator.next_frame(row).unwrap());
    }
    animator.reset().unwrap();
    check(0, &animator.next_frame(&rows[0]).unwrap());

    let (vode, _v) = self::model(ModelKind::VertexOde);
    let s = sample(&vode, &p);
    let e = causal_rollout(&vode, &s, &p).unwrap_err().to_string();
    assert!(e.contains("causal mode"), "{e}");
}

/// The shipped TRJ on a real clip: played causally, a body-sized mesh lands close to where
/// the clip mode puts it (the causal mode's tolerance, which INTEGRATION.md states from the
/// held-out test split: 0.3 % more v2v there), and the first window, whose primary encoding
/// is the first frame repeated, is where they differ most.
#[test]
fn the_shipped_trj_plays_a_walk_causally_within_its_tolerance() {
    use trj::motion::{ImportOptions, retarget::import_bvh_file};
    let (model, _) = trj::weights::Shipped::Trj.load(&Device::Cpu).unwrap();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/motions/walk/cmu_02_01_walk.bvh"
    );
    let motion = import_bvh_file(path, &ImportOptions::default())
        .unwrap()
        .motion;
    // The walk as a seamless loop, four windows of it.
    let looped = motion.as_loop(trj::motion::LoopOptions::default().blend_frames);
    let frames: Vec<_> = (0..4 * model.config.window)
        .map(|k| looped.sample(k as f64 / looped.fps()))
        .collect();
    let mut mesh = shapes::icosphere(3, 1.0);
    for p in &mut mesh.positions {
        *p = DVec3::new(p.x * 0.25, p.y * 0.85 + 0.85, p.z * 0.15);
    }
    let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
    let model = Arc::new(model);
    let mut clip = Animator::new(model.clone(), surface.clone()).unwrap();
    let mut live = Animator::new(model, surface).unwrap();
    let windows = clip.animate(&frames).unwrap();
    let w = clip.window();
    let mut per_window = vec![0.0; frames.len() / w];
    for (k, f) in frames.iter().enumerate() {
        let x = live.next_frame(&live.pose_features(f)).unwrap();
        let d: f64 = x
            .iter()
            .zip(&windows[k])
            .map(|(a, b)| a.distance(*b))
            .sum::<f64>()
            / x.len() as f64;
        per_window[k / w] += 100.0 * d / w as f64;
    }
    eprintln!("causal against clip mode, mean cm per window: {per_window:.3?}");
    let mean = per_window.iter().sum::<f64>() / per_window.len() as f64;
    // Measured: 0.062, 0.048, 0.039, 0.032 cm.
    assert!(mean < 0.2, "{mean} cm");
    assert!(per_window.iter().all(|&d| d < 0.3), "{per_window:?}");
}

/// A rollout entered some frames into its first window has that much shorter a first window
/// and whole ones after it.
#[test]
fn a_rollout_can_start_part_way_into_its_first_window() {
    let (model, _vm) = model(ModelKind::Trj);
    let p = poses(2 * WINDOW, 0.3);
    let s = sample(&model, &p);
    let ch = model.character(&s.geometry).unwrap();
    let mut state = CausalState::start_at(&model, &s.geometry, 3 + WINDOW).unwrap();
    assert_eq!(state.phase(), 3);
    for k in 0..2 * WINDOW {
        assert_eq!(state.phase(), (k + 3) % WINDOW, "frame {k}");
        model
            .causal_frame(&s.geometry, &ch, &p.get(k).unwrap(), &mut state)
            .unwrap();
    }
}
