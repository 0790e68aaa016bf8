//! The shipped TRJ on the held-out bodies of a dataset modelled in an A-pose, and on
//! CesiumMan in its own bind pose, with and without the measured rest pose
//! ([`RestPose`]): what a character not modelled in the T-pose costs, and how much of it
//! retargeting the motion wins back.
//!
//! `cargo run --release -p trj --example a_pose_eval -- [DATA] [DEGREES]` (defaults
//! `data/noise8` and 45): each test body is skinned by its own rig into an A-pose with
//! the arms `DEGREES` down and animated by its sequence's motion against the same ground
//! truth (the T-posed body's, the same skin).

use candle_core::Device;
use glam::DVec3;
use trj::eval::{metrics, rollout};
use trj::model::TrjModel;
use trj::motion::skeleton::JOINT_COUNT;
use trj::motion::{RestPose, Skeleton};
use trj::synth::{Body, BodyOptions, Dataset, RiggedCharacter, Sequence, Split};
use trj::train::{Sample, pose_tensor};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let data = args.next().unwrap_or_else(|| "data/noise8".into());
    let degrees: f64 = args.next().map_or(Ok(45.0), |s| s.parse())?;
    let device = Device::Cpu;
    let (model, _) = TrjModel::load("model/weights/trj.safetensors".as_ref(), &device)?;
    let dataset = Dataset::open(&data)?;
    let a_pose = RestPose::arms_down(degrees)?;
    let cesium = RiggedCharacter::load("assets/avatars/CesiumMan.glb", None)?;
    let measure = |seq: &Sequence| -> anyhow::Result<(f64, f64)> {
        let sample = Sample::from_sequence(seq, &model.config, &device)?;
        let poses = pose_tensor(seq, &model.config, &device)?;
        let pred = rollout(&model, &sample, &poses)?;
        let r = metrics(&sample, &sample.positions, &sample.jacobians, &pred)?;
        Ok((r.v2v_cm, r.inverted_faces))
    };
    println!(
        "v2v cm (inverted faces/frame): T-posed | modelled pose, motion as is | modelled pose, measured rest pose"
    );
    for split in [Split::Test, Split::TestRigged] {
        let mut sums = [0.0; 6];
        let mut count = 0.0;
        for entry in dataset.sequences(split) {
            let seq = dataset.load(entry)?;
            let rest: Vec<DVec3> = if split == Split::TestRigged {
                cesium.bind.clone()
            } else {
                let body = dataset
                    .manifest
                    .bodies
                    .iter()
                    .find(|b| b.id == entry.body)
                    .ok_or_else(|| anyhow::anyhow!("no body {}", entry.body))?;
                let body = Body::generate(&BodyOptions {
                    beta: body.beta,
                    variant: body.variant,
                    faces: dataset.manifest.faces,
                })?;
                anyhow::ensure!(
                    body.mesh.positions.len() == seq.rest_positions.len(),
                    "{}: the regenerated body is not the dataset's",
                    entry.body
                );
                body.posed(&a_pose.to_frame(&Skeleton::canonical()))
                    .positions
            };
            let rest_pose = RestPose::estimate(&rest);
            let mut modelled = seq.clone();
            modelled.rest_positions = rest.iter().map(|p| p.as_vec3().to_array()).collect();
            let mut retargeted = modelled.clone();
            for t in 0..seq.frames() {
                let frame = seq
                    .motion_frame(t)
                    .ok_or_else(|| anyhow::anyhow!("frame {t}"))?;
                let rotations = rest_pose.retarget(&frame).rotations;
                for (j, q) in rotations.iter().enumerate() {
                    retargeted.joint_rotations[t * JOINT_COUNT + j] = q.as_quat().to_array();
                }
            }
            let (a, b, c) = (measure(&seq)?, measure(&modelled)?, measure(&retargeted)?);
            for (s, x) in sums.iter_mut().zip([a.0, b.0, c.0, a.1, b.1, c.1]) {
                *s += x;
            }
            count += 1.0;
            let [l, r] = rest_pose.arm_degrees();
            println!(
                "{:<48} arms {l:4.1} {r:4.1}  {:.3} ({:.2}) | {:.3} ({:.2}) | {:.3} ({:.2})",
                entry.file, a.0, a.1, b.0, b.1, c.0, c.1
            );
        }
        let m = sums.map(|s| s / count);
        println!(
            "{}: {:.3} ({:.3}) | {:.3} ({:.3}) | {:.3} ({:.3})",
            split.name(),
            m[0],
            m[3],
            m[1],
            m[4],
            m[2],
            m[5]
        );
    }
    Ok(())
}
