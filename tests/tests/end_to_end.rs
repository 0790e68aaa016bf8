//! End to end with the shipped weights: a body the model never saw, driven by a shipped clip,
//! measured against its ground truth; and a real glTF character animated through the
//! inference API.

use candle_core::Device;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use trj::learn::eval::{metrics, rollout};
use trj::learn::train::Sample;
use trj::mesh::{self, PrepareOptions, Surface};
use trj::motion::{ImportOptions, retarget::import_bvh_file};
use trj::nn::model::TrjModel;
use trj::runtime::inference::Animator;
use trj::synth::sequence::SequenceIds;
use trj::synth::{Body, BodyOptions, Sequence, SequenceOptions, Variant, body::sample_beta};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn shipped(name: &str) -> (TrjModel, PathBuf) {
    let path = root().join("model/weights").join(name);
    let (model, _) = TrjModel::load(&path, &Device::Cpu)
        .unwrap_or_else(|e| panic!("shipped weights must load: {e}"));
    (model, path)
}

/// Names of a test sequence whose category is its clip's.
fn ids(body: &str, clip: &str) -> SequenceIds {
    SequenceIds {
        body: body.into(),
        clip: clip.into(),
        category: clip.into(),
        split: "test".into(),
    }
}

fn walk() -> trj::motion::Motion {
    let clip = root().join("assets/motions/walk/cmu_02_01_walk.bvh");
    import_bvh_file(&clip, &ImportOptions::default())
        .expect("shipped clip imports")
        .motion
}

#[test]
fn shipped_weights_transfer_a_clip_to_an_unseen_body() {
    let (trj_model, _) = shipped("trj.safetensors");
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(4242, 0),
        variant: Variant::Human,
        faces: 1500,
    })
    .unwrap();
    let mut motion = walk();
    motion = motion.trim_frames(0, motion.len().min(96)).unwrap();
    let seq = Sequence::simulate(
        &body,
        &motion,
        ids("unseen", "walk"),
        &SequenceOptions::default(),
    )
    .unwrap();
    let sample = Sample::from_sequence(&seq, &trj_model.config, &Device::Cpu).unwrap();
    let pred = rollout(&trj_model, &sample, &sample.poses).unwrap();
    let m = metrics(&sample, &sample.positions, &sample.jacobians, &pred).unwrap();
    eprintln!("unseen body, shipped walk clip: {m:?}");
    // The rest pose itself is this far from the walking ground truth; the model must do
    // much better than standing still.
    let still = trj::learn::eval::Rollout {
        positions: sample
            .positions
            .get(0)
            .unwrap()
            .unsqueeze(0)
            .unwrap()
            .broadcast_as(sample.positions.shape())
            .unwrap()
            .contiguous()
            .unwrap(),
        jacobians: sample
            .jacobians
            .get(0)
            .unwrap()
            .unsqueeze(0)
            .unwrap()
            .broadcast_as(sample.jacobians.shape())
            .unwrap()
            .contiguous()
            .unwrap(),
        window: 0,
    };
    let baseline = metrics(&sample, &sample.positions, &sample.jacobians, &still).unwrap();
    eprintln!("holding the first frame: v2v {:.2} cm", baseline.v2v_cm);
    assert!(
        m.v2v_cm < 0.6 * baseline.v2v_cm,
        "no better than standing still"
    );
    assert!(
        m.v2v_cm.is_finite() && m.v2v_cm < V2V_BOUND_CM,
        "v2v {:.2} cm",
        m.v2v_cm
    );
}

/// Bound for the smoke test: the shipped weights measured 1.52 cm here (holding the first
/// frame: 12.3 cm; earlier TRJ weights, 1.41, 1.53, 2.18 and 5.4 cm); see also the evaluation
/// table in docs/.
const V2V_BOUND_CM: f64 = 3.0;

#[test]
fn a_real_character_animates_through_the_inference_api() {
    let Some(path) = trj::learn::data::shared_file("characters/CesiumMan.glb") else {
        return;
    };
    let (model, _) = shipped("trj.safetensors");
    let imported = mesh::load(&path).unwrap();
    let surface = Surface::prepare(&imported.mesh, &PrepareOptions::default()).unwrap();
    let mut animator = Animator::new(Arc::new(model), surface).unwrap();
    let motion = walk();
    let frames = animator.animate(&motion.frames()[..64]).unwrap();
    assert_eq!(frames.len(), 64);
    let moved = frames[0]
        .iter()
        .zip(&frames[40])
        .map(|(a, b)| a.distance(*b))
        .fold(0.0, f64::max);
    assert!(moved > 0.02, "the character moves ({moved} m)");
    let buffer = animator.to_imported(&frames[10], None);
    assert_eq!(buffer.len(), imported.mesh.positions.len());
    assert!(buffer.iter().all(|p| p.is_finite()));
}

/// Mean distance in cm between the animator's frames and the ground truth, each frame
/// centred (the animator places its output at the rest centroid).
fn centred_v2v_cm(animator: &Animator, seq: &Sequence, frames: &[Vec<glam::DVec3>]) -> f64 {
    let centre = |x: &[glam::DVec3]| x.iter().copied().sum::<glam::DVec3>() / x.len() as f64;
    let mut sum = 0.0;
    for (t, pred) in frames.iter().enumerate() {
        let gt = animator.surface().gather(&seq.frame_positions_f64(t));
        let (cp, cg) = (centre(pred), centre(&gt));
        sum += pred
            .iter()
            .zip(&gt)
            .map(|(p, g)| (*p - cp).distance(*g - cg))
            .sum::<f64>()
            / gt.len() as f64;
    }
    100.0 * sum / frames.len() as f64
}

#[test]
fn a_body_modelled_in_an_a_pose_is_animated_from_that_pose() {
    use trj::motion::{RestPose, Skeleton};
    let (model, _) = shipped("trj.safetensors");
    let model = Arc::new(model);
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(4243, 0),
        variant: Variant::Human,
        faces: 1500,
    })
    .unwrap();
    // The same body modelled with its arms 45 degrees down, skinned by its own rig.
    let a_pose = RestPose::arms_down(45.0).unwrap();
    let modelled = body.posed(&a_pose.to_frame(&Skeleton::canonical()));
    let clip = root().join("assets/motions/jumping_jacks/cmu_jumping_jacks.bvh");
    let motion = import_bvh_file(&clip, &ImportOptions::default())
        .expect("shipped clip imports")
        .motion;
    let motion = motion.trim_frames(0, motion.len().min(96)).unwrap();
    // The ground truth of the T-posed body: the same skin, so the same poses.
    let ids = ids("a_pose", "jumping_jacks");
    let seq = Sequence::simulate(&body, &motion, ids, &SequenceOptions::default()).unwrap();
    let run = |rest_pose: Option<RestPose>| {
        let options = PrepareOptions {
            height: None,
            ..PrepareOptions::default()
        };
        let surface = Surface::prepare(&modelled, &options).unwrap();
        let mut animator = Animator::new(model.clone(), surface).unwrap();
        if let Some(p) = rest_pose {
            animator.set_rest_pose(p).unwrap();
        }
        let frames = animator.animate(motion.frames()).unwrap();
        let v2v = centred_v2v_cm(&animator, &seq, &frames);
        (v2v, *animator.rest_pose())
    };
    let (measured, rest_pose) = run(None);
    let (as_t_pose, _) = run(Some(RestPose::T_POSE));
    eprintln!(
        "A-posed body, jumping jacks: {measured:.2} cm with its faces turned back from the \
         measured rest pose (arms {:?} degrees down), {as_t_pose:.2} cm taken as the T-pose",
        rest_pose.arm_degrees()
    );
    for d in rest_pose.arm_degrees() {
        assert!((d - 45.0).abs() < 4.0, "arm measured {d} degrees down");
    }
    // (Rewriting the motion for the pose instead, as before, gave 2.82 cm.)
    assert!(
        measured < 2.5 && measured < 0.4 * as_t_pose,
        "{measured:.2} cm against {as_t_pose:.2} taken as the T-pose"
    );
}
