//! The shipped TRJ on the held-out bodies of a dataset modelled in an A-pose, and on
//! CesiumMan in its own bind pose: what a character not modelled in the T-pose costs, and
//! how much of it the measured rest pose ([`RestPose`]) wins back, taken out of the
//! networks' inputs (the faces turned back to the T-pose, what [`trj::runtime::inference::Animator`]
//! does) or put into the motion ([`RestPose::retarget`]). The last column gives the
//! networks the true T-posed mesh's inputs: the most that turning the faces back can win.
//!
//! `cargo run --release -p trj --example a_pose_eval -- [DATA] [DEGREES]` (defaults
//! `data/noise8` and 45): each test body is skinned by its own rig into an A-pose with
//! the arms `DEGREES` down and animated by its sequence's motion against the same ground
//! truth (the T-posed body's, the same skin).

use candle_core::Device;
use glam::DVec3;
use trj::learn::eval::{metrics, rollout};
use trj::learn::train::{Sample, pose_tensor};
use trj::motion::skeleton::JOINT_COUNT;
use trj::motion::{RestPose, Skeleton};
use trj::synth::{Body, BodyOptions, Dataset, RiggedCharacter, Sequence, Split};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let data = args.next().unwrap_or_else(|| "data/noise8".into());
    let degrees: f64 = args.next().map_or(Ok(45.0), |s| s.parse())?;
    let device = Device::Cpu;
    let (model, _) = trj::weights::Shipped::Trj.load(&device)?;
    let dataset = Dataset::open(&data)?;
    let a_pose = RestPose::arms_down(degrees)?;
    let cesium = RiggedCharacter::load("assets/avatars/CesiumMan.glb", None)?;
    // `inputs`: the per-face inputs the networks read, if not the sequence's own mesh's.
    let measure = |seq: &Sequence, inputs: Inputs| -> anyhow::Result<(f64, f64)> {
        let mut sample = Sample::from_sequence(seq, &model.config, &device)?;
        match inputs {
            Inputs::Own => {}
            Inputs::TurnedBack(pose) => sample.geometry.set_rest_pose(&pose)?,
            Inputs::Of(other) => {
                let other = Sample::from_sequence(other, &model.config, &device)?;
                sample.geometry.points = other.geometry.points;
                sample.geometry.j0 = other.geometry.j0;
            }
        }
        let poses = pose_tensor(seq, &model.config, &device)?;
        let pred = rollout(&model, &sample, &poses)?;
        let r = metrics(&sample, &sample.positions, &sample.jacobians, &pred)?;
        Ok((r.v2v_cm, r.inverted_faces))
    };
    println!(
        "v2v cm (inverted faces/frame): T-posed | modelled pose: as is | motion retargeted | \
         faces turned back | true T-pose inputs"
    );
    for split in [Split::Test, Split::TestRigged] {
        let mut sums = [(0.0, 0.0); 5];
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
            // (Unknown reads the mesh as it is, as `Animator` does.)
            let rest_pose = RestPose::estimate(&rest, &seq.faces).pose();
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
            let own = Inputs::Own;
            let runs = [
                measure(&seq, own)?,
                measure(&modelled, own)?,
                measure(&retargeted, own)?,
                measure(&modelled, Inputs::TurnedBack(rest_pose))?,
                measure(&modelled, Inputs::Of(&seq))?,
            ];
            for (s, r) in sums.iter_mut().zip(&runs) {
                s.0 += r.0;
                s.1 += r.1;
            }
            count += 1.0;
            let [l, r] = rest_pose.arm_degrees();
            println!(
                "{:<48} arms {l:4.1} {r:4.1}  {}",
                entry.file,
                columns(&runs, 2)
            );
        }
        let means = sums.map(|(v, f)| (v / count, f / count));
        println!("{}: {}", split.name(), columns(&means, 3));
    }
    Ok(())
}

/// Which per-face inputs the networks read.
#[derive(Clone, Copy)]
enum Inputs<'a> {
    /// The mesh's own.
    Own,
    /// The mesh's faces turned back from this rest pose to the T-pose.
    TurnedBack(RestPose),
    /// Another mesh's of the same connectivity.
    Of(&'a Sequence),
}

/// `v2v (inverted)` runs, `|`-separated.
fn columns(runs: &[(f64, f64)], digits: usize) -> String {
    runs.iter()
        .map(|(v, f)| format!("{v:.3} ({f:.digits$})"))
        .collect::<Vec<_>>()
        .join(" | ")
}
