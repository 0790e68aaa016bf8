//! Bone-heat weights and linear blend skinning on generated bodies.

use glam::{DQuat, DVec3};
use trj::motion::Frame;
use trj::motion::skeleton::{JOINT_COUNT, Joint};
use trj::synth::body::sample_beta;
use trj::synth::skin::linear_blend;
use trj::synth::{Body, BodyOptions, Variant};

fn body(seed: u64, variant: Variant) -> Body {
    Body::generate(&BodyOptions {
        beta: sample_beta(seed, 0),
        variant,
        faces: 900,
    })
    .unwrap()
}

fn rest_frame(body: &Body) -> Frame {
    Frame {
        root: body.rig.rest_root(),
        rotations: [DQuat::IDENTITY; JOINT_COUNT],
    }
}

#[test]
fn weights_sum_to_one_are_non_negative_and_smooth() {
    for (seed, variant) in [
        (1, Variant::Human),
        (2, Variant::FourArms),
        (3, Variant::Tail),
        (4, Variant::Stubby),
    ] {
        let b = body(seed, variant);
        let w = &b.weights;
        assert_eq!(w.bones, b.rig.len());
        assert_eq!(w.influences.len(), b.mesh.positions.len());
        for (v, inf) in w.influences.iter().enumerate() {
            assert!(!inf.is_empty(), "vertex {v} has no bone");
            let sum: f64 = inf.iter().map(|x| x.1).sum();
            assert!(
                (sum - 1.0).abs() < 1e-12,
                "vertex {v}: weights sum to {sum}"
            );
            for &(bone, weight) in inf {
                assert!(
                    weight > 0.0 && weight.is_finite(),
                    "vertex {v}: weight {weight}"
                );
                assert!((bone as usize) < b.rig.len());
            }
            assert!(
                inf.windows(2).all(|p| p[0].0 < p[1].0),
                "sorted, no repeats"
            );
        }
        // Smooth: a hard nearest-bone assignment jumps by 1 across bone borders; heat
        // diffusion spreads that over several edges even on these coarse meshes.
        for t in &b.mesh.triangles {
            for k in 0..3 {
                let (i, j) = (t[k] as usize, t[(k + 1) % 3] as usize);
                for bone in 0..w.bones {
                    let d = (w.weight(i, bone) - w.weight(j, bone)).abs();
                    assert!(d < 0.9, "{variant:?} edge {i}-{j} bone {bone}: jump {d}");
                }
            }
        }
        let blended = w
            .influences
            .iter()
            .filter(|inf| inf.iter().filter(|x| x.1 > 0.2).count() >= 2)
            .count();
        assert!(
            blended as f64 > 0.05 * w.influences.len() as f64,
            "{variant:?}: only {blended} vertices blend two bones"
        );
        // Extremities belong to their bones.
        let extreme = |f: &dyn Fn(DVec3) -> f64| {
            (0..b.mesh.positions.len())
                .max_by(|&i, &j| f(b.mesh.positions[i]).total_cmp(&f(b.mesh.positions[j])))
                .unwrap()
        };
        let crown = extreme(&|p| p.y);
        assert!(w.weight(crown, Joint::Head as usize) > 0.85);
        let left_tip = extreme(&|p| p.x);
        assert!(
            w.weight(left_tip, Joint::LeftWrist as usize) > 0.85,
            "{variant:?} {:?}",
            w.influences[left_tip]
        );
        let right_tip = extreme(&|p| -p.x);
        assert!(w.weight(right_tip, Joint::RightWrist as usize) > 0.85);
        let toe = extreme(&|p| p.z - 10.0 * p.y);
        let foot =
            w.weight(toe, Joint::LeftFoot as usize) + w.weight(toe, Joint::RightFoot as usize);
        assert!(foot > 0.5, "toe tip weight on the foot bones {foot}");
        if variant == Variant::FourArms || variant == Variant::Tail {
            let extra: f64 = (0..b.mesh.positions.len())
                .map(|v| {
                    (JOINT_COUNT..w.bones)
                        .map(|bone| w.weight(v, bone))
                        .sum::<f64>()
                })
                .fold(0.0, f64::max);
            assert!(
                extra > 0.95,
                "{variant:?}: the extra bones carry their limb"
            );
        }
    }
}

#[test]
fn rest_pose_skinning_returns_the_rest_mesh_exactly() {
    for (seed, variant) in [
        (5, Variant::Human),
        (6, Variant::FourArms),
        (7, Variant::Tail),
    ] {
        let b = body(seed, variant);
        let frame = rest_frame(&b);
        let pose = b.rig.pose(&frame, b.rig.rest_root());
        for (h, bone) in pose.heads.iter().zip(&b.rig.bones) {
            assert_eq!(*h, bone.head);
        }
        let skinned = linear_blend(&b.mesh.positions, &b.weights, &b.rig, &pose);
        assert_eq!(skinned, b.mesh.positions, "{variant:?}");
    }
}

#[test]
fn a_root_motion_moves_the_body_rigidly() {
    let b = body(8, Variant::Human);
    let mut frame = rest_frame(&b);
    let q = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), 0.9);
    frame.rotations[0] = q;
    let root = DVec3::new(1.5, 0.7, -2.0);
    let pose = b.rig.pose(&frame, root);
    let skinned = linear_blend(&b.mesh.positions, &b.weights, &b.rig, &pose);
    for (x, y) in b.mesh.positions.iter().zip(&skinned) {
        let expected = q * (*x - b.rig.rest_root()) + root;
        assert!(expected.distance(*y) < 1e-12);
    }
}

#[test]
fn bent_elbows_and_knees_do_not_collapse() {
    let b = body(9, Variant::Human);
    let mut frame = rest_frame(&b);
    let bend = std::f64::consts::FRAC_PI_2 * 1.1;
    frame.rotations[Joint::LeftElbow as usize] = DQuat::from_rotation_y(-bend);
    frame.rotations[Joint::RightElbow as usize] = DQuat::from_rotation_y(bend);
    frame.rotations[Joint::LeftKnee as usize] = DQuat::from_rotation_x(bend);
    frame.rotations[Joint::RightKnee as usize] = DQuat::from_rotation_x(bend);
    let pose = b.rig.pose(&frame, b.rig.rest_root());
    let skinned = linear_blend(&b.mesh.positions, &b.weights, &b.rig, &pose);
    let rest_areas = trj::spatial::geometry::face_areas(&b.mesh.positions, &b.mesh.triangles);
    let bent_areas = trj::spatial::geometry::face_areas(&skinned, &b.mesh.triangles);
    let worst = rest_areas
        .iter()
        .zip(&bent_areas)
        .map(|(r, s)| s / r)
        .fold(f64::INFINITY, f64::min);
    assert!(worst > 0.05, "a triangle shrank to {worst:.3} of its area");
    // The hands went forward and the feet back, as the joints say.
    let wrist = pose.heads[Joint::LeftWrist as usize];
    assert!(wrist.z > 0.15, "left wrist at {wrist}");
    let ankle = pose.heads[Joint::LeftAnkle as usize];
    assert!(ankle.z < -0.2, "left ankle at {ankle}");
}
