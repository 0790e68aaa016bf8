//! Scratch: v2v of the shipped TRJ on the test splits with the rest meshes in another pose.
use candle_core::Device;
use glam::DQuat;
use trj::eval::{metrics, rollout};
use trj::model::TrjModel;
use trj::motion::skeleton::{JOINT_COUNT, Joint};
use trj::motion::{Frame, RestPose, Skeleton};
use trj::synth::{Body, BodyOptions, Dataset, RiggedCharacter, Sequence, Split, dataset, skin};
use trj::train::{Sample, pose_tensor};

fn main() {
    let device = Device::Cpu;
    let (model, _) = TrjModel::load("model/weights/trj.safetensors".as_ref(), &device).unwrap();
    let data = Dataset::open("data/noise8").unwrap();
    let theta: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(45.0);
    let plans = dataset::plan_bodies(1, 12, 2).unwrap();
    let cesium = RiggedCharacter::load("assets/avatars/CesiumMan.glb", None).unwrap();
    let v2v = |seq: &Sequence| {
        let sample = Sample::from_sequence(seq, &model.config, &device).unwrap();
        let poses = pose_tensor(seq, &model.config, &device).unwrap();
        let pred = rollout(&model, &sample, &poses).unwrap();
        let r = metrics(&sample, &sample.positions, &sample.jacobians, &pred).unwrap();
        (r.v2v_cm, r.inverted_faces)
    };
    for split in [Split::Test, Split::TestRigged] {
        let mut sums = [0.0f64; 6];
        let mut n = 0.0;
        let mut measured = Vec::new();
        for e in data.sequences(split) {
            let seq = data.load(e).unwrap();
            let rest: Vec<glam::DVec3> = if split == Split::TestRigged {
                cesium.bind.clone()
            } else {
                let plan = plans.iter().find(|p| p.id == e.body).unwrap();
                let body = Body::generate(&BodyOptions {
                    beta: plan.beta,
                    variant: plan.variant,
                    faces: 1500,
                })
                .unwrap();
                assert_eq!(body.mesh.positions.len(), seq.rest_positions.len());
                let mut a = Frame::rest(&Skeleton::canonical());
                let t = theta.to_radians();
                a.rotations[Joint::LeftShoulder as usize] = DQuat::from_rotation_z(-t);
                a.rotations[Joint::RightShoulder as usize] = DQuat::from_rotation_z(t);
                let pose = body.rig.pose(&a, body.rig.rest_root());
                skin::linear_blend(&body.mesh.positions, &body.weights, &body.rig, &pose)
            };
            let estimate = RestPose::estimate(&rest);
            measured.push(estimate.arm_degrees()[0]);
            let mut posed = seq.clone();
            posed.rest_positions = rest
                .iter()
                .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect();
            let mut remapped = posed.clone();
            for k in 0..seq.frames() {
                let f = estimate.retarget(&seq.motion_frame(k).unwrap());
                for j in 0..JOINT_COUNT {
                    let q = f.rotations[j];
                    remapped.joint_rotations[k * JOINT_COUNT + j] =
                        [q.x as f32, q.y as f32, q.z as f32, q.w as f32];
                }
            }
            // Re-pose the rest mesh to the T-pose with the networks themselves: 32 frames of the
            // T-pose rewritten for the measured rest pose, the last frame's output.
            let t_frame = Frame::rest(&Skeleton::canonical());
            let mut still = posed.clone();
            let frames = 32usize;
            still.joint_rotations = (0..frames)
                .flat_map(|_| {
                    let f = estimate.retarget(&t_frame);
                    f.rotations
                        .map(|q| [q.x as f32, q.y as f32, q.z as f32, q.w as f32])
                })
                .collect();
            still.root_translation = vec![seq.root_translation[0]; frames];
            still.root_orientation = vec![[0.0, 0.0, 0.0, 1.0]; frames];
            still.positions = posed.positions[..frames * rest.len()].to_vec();
            let sample = Sample::from_sequence(&still, &model.config, &device).unwrap();
            let poses = pose_tensor(&still, &model.config, &device).unwrap();
            let pred = rollout(&model, &sample, &poses).unwrap();
            let last = pred
                .positions
                .get(frames - 1)
                .unwrap()
                .to_vec2::<f32>()
                .unwrap();
            let mut tposed = seq.clone();
            // (the sample's surface order is the welded one; these meshes weld nothing)
            tposed.rest_positions = last.iter().map(|p| [p[0], p[1], p[2]]).collect();
            let d = (v2v(&tposed), 0.0);
            println!(
                "   re-posed by the networks, then the motion as is: {:.3} (inverted {:.2})",
                d.0.0, d.0.1
            );
            let (a, b, c) = (v2v(&seq), v2v(&posed), v2v(&remapped));
            for (s, x) in sums.iter_mut().zip([a.0, b.0, c.0, a.1, b.1, c.1]) {
                *s += x;
            }
            n += 1.0;
            println!(
                "{:<50} {:.3} {:.3} {:.3}   inverted {:.2} {:.2} {:.2}",
                e.file, a.0, b.0, c.0, a.1, b.1, c.1
            );
        }
        println!(
            "{split:?} mean v2v: T-posed {:.3}, re-posed as is {:.3}, re-posed with the rest pose {:.3}; inverted {:.3} {:.3} {:.3}; arms measured {:?}",
            sums[0] / n,
            sums[1] / n,
            sums[2] / n,
            sums[3] / n,
            sums[4] / n,
            sums[5] / n,
            measured
                .iter()
                .map(|x| (x * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
}
