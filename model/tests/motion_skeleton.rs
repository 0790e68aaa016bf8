//! The stick figure, forward kinematics, clip editing and network features.

mod motion_common;

use glam::{DQuat, DVec3};
use std::f64::consts::FRAC_PI_2;
use trj::motion::features::{
    self, RotationEncoding, frame_from_features, pose_features, rotation_from_6d, rotation_to_6d,
};
use trj::motion::{Frame, JOINT_COUNT, Joint, LoopOptions, Motion, PARENTS, Skeleton};

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    a.distance(b) < tol
}

#[test]
fn tree_is_smpl_order_with_parents_first() {
    let names: Vec<&str> = Joint::ALL.iter().map(|j| j.name()).collect();
    assert_eq!(names[0], "pelvis");
    assert_eq!(names[12], "neck");
    assert_eq!(names[21], "right_wrist");
    for (j, p) in PARENTS.iter().enumerate() {
        if let Some(p) = p {
            assert!(*p < j, "parent of {j} comes after it");
        }
    }
    assert_eq!(Joint::LeftElbow.parent(), Some(Joint::LeftShoulder));
    assert_eq!(Joint::LeftElbow.mirror(), Joint::RightElbow);
    assert_eq!(Joint::from_name("spine3"), Some(Joint::Spine3));
    let leaves: Vec<Joint> = Joint::ALL.into_iter().filter(|j| j.is_leaf()).collect();
    assert_eq!(
        leaves,
        vec![
            Joint::LeftFoot,
            Joint::RightFoot,
            Joint::Head,
            Joint::LeftWrist,
            Joint::RightWrist
        ]
    );
}

#[test]
fn rest_pose_is_a_t_pose_on_the_ground() {
    let sk = Skeleton::canonical();
    let p = sk.rest_positions();
    let at = |j: Joint| p[j.index()];
    // Legs straight down under the hips.
    for (h, k, a) in [
        (Joint::LeftHip, Joint::LeftKnee, Joint::LeftAnkle),
        (Joint::RightHip, Joint::RightKnee, Joint::RightAnkle),
    ] {
        assert!(close(at(k), at(h) - DVec3::Y * 0.40, 1e-12));
        assert!(close(at(a), at(k) - DVec3::Y * 0.40, 1e-12));
    }
    // Arms straight out along +-X at one height.
    for (s, e, w, sign) in [
        (Joint::LeftShoulder, Joint::LeftElbow, Joint::LeftWrist, 1.0),
        (
            Joint::RightShoulder,
            Joint::RightElbow,
            Joint::RightWrist,
            -1.0,
        ),
    ] {
        assert!(close(at(e), at(s) + DVec3::X * 0.26 * sign, 1e-12));
        assert!(close(at(w), at(e) + DVec3::X * 0.25 * sign, 1e-12));
    }
    // Left is +X, feet forward (+Z), balls of the feet just above y = 0.
    assert!(at(Joint::LeftHip).x > 0.0 && at(Joint::RightHip).x < 0.0);
    assert!(at(Joint::LeftFoot).z > at(Joint::LeftAnkle).z);
    assert!((at(Joint::LeftFoot).y - 0.025).abs() < 1e-12);
    // Hand-computed: pelvis 0.965, left wrist at x = 0.07 + 0.12 + 0.26 + 0.25.
    assert!(close(at(Joint::Pelvis), DVec3::new(0.0, 0.965, 0.0), 1e-12));
    assert!(close(
        at(Joint::LeftWrist),
        DVec3::new(
            0.70,
            0.965 + 0.10 + 0.13 + 0.06 + 0.12 + 0.03,
            -0.01 + 0.01 - 0.02
        ),
        1e-12
    ));
    // Height: top of the head.
    let pose = sk.forward_kinematics(&Frame::rest(&sk));
    let top = pose.end_point(&sk, Joint::Head);
    assert!((top.y - 1.75).abs() < 1e-12, "head top at {}", top.y);
}

#[test]
fn skeleton_scales_with_height() {
    let sk = Skeleton::with_height(1.40).unwrap();
    let c = Skeleton::canonical();
    let s = 1.40 / 1.75;
    for j in 0..JOINT_COUNT {
        assert!(close(
            sk.rest_positions()[j],
            c.rest_positions()[j] * s,
            1e-12
        ));
    }
    assert!((sk.leg_length() - 0.8 * s).abs() < 1e-12);
    assert!(Skeleton::with_height(f64::NAN).is_err());
    assert!(Skeleton::with_height(-1.0).is_err());
    assert!(Skeleton::with_height(100.0).is_err());
}

#[test]
fn fk_of_known_rotations_matches_hand_computation() {
    let sk = Skeleton::canonical();
    let mut f = Frame::rest(&sk);
    // Left shoulder +90 degrees about Z: the upper arm (+X) turns to point up (+Y).
    f.rotations[Joint::LeftShoulder.index()] = DQuat::from_rotation_z(FRAC_PI_2);
    // Left elbow +90 about Y in the shoulder's frame: the forearm (+X local) goes to -Z
    // locally, which the shoulder's Z turn leaves at -Z.
    f.rotations[Joint::LeftElbow.index()] = DQuat::from_rotation_y(FRAC_PI_2);
    // Right knee bent 90 degrees backwards (+X rotation takes -Y to -Z).
    f.rotations[Joint::RightKnee.index()] = DQuat::from_rotation_x(FRAC_PI_2);
    let rest = sk.rest_positions();
    let p = sk.forward_kinematics(&f).positions;
    let sh = rest[Joint::LeftShoulder.index()];
    assert!(close(
        p[Joint::LeftElbow.index()],
        sh + DVec3::new(0.0, 0.26, 0.0),
        1e-12
    ));
    assert!(close(
        p[Joint::LeftWrist.index()],
        sh + DVec3::new(0.0, 0.26, -0.25),
        1e-12
    ));
    let knee = rest[Joint::RightKnee.index()];
    assert!(close(
        p[Joint::RightAnkle.index()],
        knee + DVec3::new(0.0, 0.0, -0.40),
        1e-12
    ));
    assert!(close(
        p[Joint::RightFoot.index()],
        knee + DVec3::new(0.0, 0.0, -0.40) + DVec3::new(0.0, -0.12, -0.06),
        1e-12
    ));
    // Root: turn the whole body 90 degrees about Y and move it; the left hip (+X) goes to -Z.
    let mut g = Frame::rest(&sk);
    g.root = DVec3::new(1.0, 0.9, 2.0);
    g.rotations[0] = DQuat::from_rotation_y(FRAC_PI_2);
    let q = sk.forward_kinematics(&g).positions;
    assert!(close(
        q[Joint::LeftHip.index()],
        DVec3::new(1.0, 0.9, 2.0) + DVec3::new(0.0, -0.08, -0.09),
        1e-12
    ));
}

fn wavy_motion(n: usize, fps: f64) -> Motion {
    let sk = Skeleton::canonical();
    let frames = (0..n)
        .map(|i| {
            let t = i as f64 / fps;
            let mut f = Frame::rest(&sk);
            f.root += DVec3::new(0.1 * t, 0.02 * (t * 3.0).sin(), 1.2 * t);
            f.rotations[0] = DQuat::from_rotation_y(0.2 * (t * 2.0).sin());
            for j in 1..JOINT_COUNT {
                let a = 0.5 * (t * 2.0 + j as f64).sin();
                f.rotations[j] = DQuat::from_euler(glam::EulerRot::ZYX, a, 0.3 * a, -0.5 * a);
            }
            f
        })
        .collect();
    Motion::new(fps, sk, frames).unwrap()
}

#[test]
fn resample_keeps_the_motion() {
    let m = wavy_motion(121, 120.0);
    let r = m.resample(30.0).unwrap();
    assert_eq!(r.len(), 31);
    assert!((r.duration() - 1.0).abs() < 1e-9);
    // Every 4th source frame is a 30 fps sample: identical.
    for k in 0..r.len() {
        let a = r.frames()[k];
        let b = m.frames()[4 * k];
        assert!(close(a.root, b.root, 1e-12));
        for j in 0..JOINT_COUNT {
            // acos near 1 resolves ~1e-8 rad.
            assert!(a.rotations[j].angle_between(b.rotations[j]) < 1e-7);
        }
    }
    // Upsampling interpolates between neighbours.
    let up = r.resample(60.0).unwrap();
    assert_eq!(up.len(), 61);
    let mid = up.frames()[1];
    let expect = r.frames()[0].interpolate(&r.frames()[1], 0.5);
    assert!(close(mid.root, expect.root, 1e-12));
    assert!(m.resample(0.0).is_err());
    assert!(m.resample(f64::NAN).is_err());
}

#[test]
fn trim_and_errors() {
    let m = wavy_motion(31, 30.0);
    let t = m.trim(0.5, 0.8).unwrap();
    assert_eq!(t.len(), 10);
    assert!(close(t.frames()[0].root, m.frames()[15].root, 1e-12));
    assert!(t.frames()[0].rotations[5].angle_between(m.frames()[15].rotations[5]) < 1e-7);
    assert!(m.trim_frames(5, 5).is_err());
    assert!(m.trim_frames(0, 32).is_err());
    assert!(m.trim(0.9, 0.1).is_err());
    assert!(Motion::new(30.0, Skeleton::canonical(), vec![]).is_err());
    let mut bad = Frame::rest(&Skeleton::canonical());
    bad.root.x = f64::NAN;
    assert!(Motion::new(30.0, Skeleton::canonical(), vec![bad]).is_err());
}

#[test]
fn mirror_reflects_positions_and_swaps_sides() {
    let m = wavy_motion(20, 30.0);
    let mm = m.mirrored();
    for i in 0..m.len() {
        let a = m.pose(i).positions;
        let b = mm.pose(i).positions;
        for j in 0..JOINT_COUNT {
            let mj = Joint::ALL[j].mirror().index();
            let reflected = DVec3::new(-a[mj].x, a[mj].y, a[mj].z);
            assert!(close(b[j], reflected, 1e-9), "frame {i} joint {j}");
        }
    }
    // Mirroring twice is the identity.
    let back = mm.mirrored();
    for (a, b) in back.frames().iter().zip(m.frames()) {
        assert!(close(a.root, b.root, 1e-12));
    }
}

/// A walk-like cycle with period 1 s moving forward 1.3 m per cycle.
fn cyclic_motion(seconds: f64) -> Motion {
    let sk = Skeleton::canonical();
    let fps = 30.0;
    let n = (seconds * fps) as usize + 1;
    let frames = (0..n)
        .map(|i| {
            let t = i as f64 / fps;
            let ph = t * std::f64::consts::TAU;
            let mut f = Frame::rest(&sk);
            f.root += DVec3::new(0.0, 0.02 * (2.0 * ph).cos(), 1.3 * t);
            f.rotations[Joint::LeftHip.index()] = DQuat::from_rotation_x(0.4 * ph.sin());
            f.rotations[Joint::RightHip.index()] = DQuat::from_rotation_x(-0.4 * ph.sin());
            f.rotations[Joint::LeftShoulder.index()] =
                DQuat::from_rotation_z(-1.2 + 0.2 * ph.sin());
            f
        })
        .collect();
    Motion::new(fps, sk, frames).unwrap()
}

#[test]
fn loops_wrap_seamlessly_and_advance() {
    let m = cyclic_motion(3.2);
    let l = m.make_loop(&LoopOptions::default()).unwrap();
    let info = *l.looping().unwrap();
    assert!(info.seam_error < 0.01, "seam {}", info.seam_error);
    // The period is a whole number of cycles.
    let cycles = l.duration();
    assert!((cycles - cycles.round()).abs() < 0.05, "period {cycles}");
    assert!((info.advance.z - 1.3 * cycles.round()).abs() < 0.05);
    // Sampling across the wrap is continuous: last frame -> first frame of the next cycle.
    let dt = 1.0 / l.fps();
    let before = l.sample(l.duration() - dt);
    let after = l.sample(l.duration());
    let step = l.frames()[1].root - l.frames()[0].root;
    assert!((after.root - before.root - step).length() < 0.01);
    for j in 0..JOINT_COUNT {
        assert!(after.rotations[j].angle_between(l.frames()[0].rotations[j]) < 1e-6);
    }
    // Far in the future the root keeps going forward.
    let far = l.sample(10.0 * l.duration());
    assert!((far.root.z - l.frames()[0].root.z - 10.0 * info.advance.z).abs() < 1e-6);
    // A clip shorter than the minimum period cannot loop.
    assert!(
        cyclic_motion(0.3)
            .make_loop(&LoopOptions::default())
            .is_err()
    );
}

#[test]
fn a_whole_clip_played_as_a_loop_carries_on_past_its_end_without_a_jump() {
    // 1.25 s of a 1 s cycle: the last frame is a quarter-cycle from the first pose (the
    // hips at their widest), so wrapping back to frame 0 jumps.
    let m = cyclic_motion(1.25);
    let n = m.len();
    let sk = m.skeleton();
    // Joints relative to the root: the pose, wherever the body is.
    let pose = |f: &Frame| {
        let fk = sk.forward_kinematics(f);
        fk.positions.map(|p| p - f.root)
    };
    let step = |a: &Frame, b: &Frame| {
        let (a, b) = (pose(a), pose(b));
        a.iter().zip(&b).map(|(p, q)| p.distance(*q)).sum::<f64>() / JOINT_COUNT as f64
    };
    let own = m
        .frames()
        .windows(2)
        .map(|w| step(&w[0], &w[1]))
        .fold(0.0, f64::max);
    let hard = step(&m.frames()[n - 1], &m.frames()[0]);
    assert!(hard > 3.0 * own, "hard wrap {hard} against steps of {own}");

    let l = m.as_loop(6);
    let info = *l.looping().unwrap();
    // The last frame became the next cycle's first: one frame shorter, and the frames before
    // the blend are the clip's own.
    assert_eq!(l.len(), n - 1);
    assert_eq!(&l.frames()[..n - 1 - 6], &m.frames()[..n - 1 - 6]);
    assert!(
        (info.seam_error - hard).abs() < 0.2 * hard,
        "{info:?} against {hard}"
    );
    // The cycle travels as far as the clip does from its first frame to its last.
    let travel = m.frames()[n - 1].root - m.frames()[0].root;
    assert!((info.advance.z - travel.z).abs() < 1e-9, "{info:?}");
    // Two cycles frame by frame: no step much larger than the clip's own, and the root
    // moves on across the wrap instead of going back.
    let frames: Vec<Frame> = (0..2 * l.len())
        .map(|k| l.sample(k as f64 / l.fps()))
        .collect();
    for (k, w) in frames.windows(2).enumerate() {
        let s = step(&w[0], &w[1]);
        assert!(s < 1.5 * own, "frame {k}: a step of {s} against {own}");
        let dz = w[1].root.z - w[0].root.z;
        assert!(
            (dz - 1.3 / 30.0).abs() < 0.01,
            "frame {k}: the root moved {dz}"
        );
    }
    // A clip that loops already, and one too short to blend, are kept as they are.
    let made = cyclic_motion(3.2)
        .make_loop(&LoopOptions::default())
        .unwrap();
    assert_eq!(made.as_loop(6), made);
    let two = Motion::new(30.0, *sk, m.frames()[..2].to_vec()).unwrap();
    assert_eq!(two.as_loop(6), two);
}

#[test]
fn six_d_and_euler_round_trip() {
    let m = wavy_motion(10, 30.0);
    for f in m.frames() {
        for enc in [
            RotationEncoding::Euler,
            RotationEncoding::SixD,
            RotationEncoding::BodySixD,
        ] {
            let v = pose_features(f, enc);
            assert_eq!(v.len(), enc.feature_len());
            let g = frame_from_features(&v, enc, f.root).unwrap();
            assert_eq!(g.rotations[0], DQuat::IDENTITY);
            for j in 1..JOINT_COUNT {
                // f32 features: ~1e-6 rad.
                assert!(g.rotations[j].angle_between(f.rotations[j]) < 1e-5);
            }
        }
    }
    assert_eq!(RotationEncoding::Euler.feature_len(), 63);
    assert_eq!(RotationEncoding::SixD.feature_len(), 126);
    assert!(frame_from_features(&[0.0; 5], RotationEncoding::Euler, DVec3::ZERO).is_err());
    let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 2.5);
    assert!(rotation_from_6d(rotation_to_6d(q)).angle_between(q) < 1e-12);
    assert_eq!(rotation_from_6d([0.0; 6]), DQuat::IDENTITY);
    // The root orientation never enters M_t.
    let mut f = m.frames()[0];
    let a = pose_features(&f, RotationEncoding::SixD);
    f.rotations[0] = DQuat::from_rotation_y(2.0);
    assert_eq!(a, pose_features(&f, RotationEncoding::SixD));
    let b = pose_features(&f, RotationEncoding::BodySixD);
    f.rotations[0] = DQuat::from_rotation_x(-1.0);
    assert_eq!(b, pose_features(&f, RotationEncoding::BodySixD));
}

#[test]
fn body_rotations_compose_down_the_tree() {
    let m = wavy_motion(3, 30.0);
    let f = m.frames()[2];
    let body = features::body_rotations(&f);
    // left_wrist (20) <- left_elbow (18) <- left_shoulder (16) <- left_collar (13) <-
    // spine3 (9) <- spine2 (6) <- spine1 (3) <- pelvis (root, zeroed).
    let chain = [3, 6, 9, 13, 16, 18, 20];
    let composed = chain
        .iter()
        .fold(DQuat::IDENTITY, |acc, &j| acc * f.rotations[j]);
    assert!(body[20].angle_between(composed) < 1e-12);
    assert_eq!(body[0], DQuat::IDENTITY);
    // A bent elbow turns the wrist's body-frame entry but not the shoulder's.
    let mut g = f;
    g.rotations[18] = DQuat::from_rotation_z(0.7) * g.rotations[18];
    let (a, b) = (features::body_rotations(&g), body);
    assert!(a[16].angle_between(b[16]) < 1e-12);
    assert!(a[20].angle_between(b[20]) > 0.1);
}

#[test]
fn root_transform_scales_with_target_height() {
    let m = wavy_motion(10, 30.0);
    let h = m.skeleton().height();
    let rt = features::root_transform(&m, 5, h * 2.0);
    assert!(close(rt.translation, m.frames()[5].root * 2.0, 1e-12));
    assert_eq!(rt.orientation, m.frames()[5].rotations[0]);
    assert!(close(
        rt.rest_translation,
        m.skeleton().rest_root() * 2.0,
        1e-12
    ));
    // Applying it to the zero-root body gives the posed body (same height: same positions).
    let same = features::root_transform(&m, 5, h);
    let zero = features::zero_root(&m.frames()[5]);
    let mut zf = zero;
    zf.root = m.skeleton().rest_root();
    let p0 = m.skeleton().forward_kinematics(&zf).positions;
    let p = m.pose(5).positions;
    for j in 0..JOINT_COUNT {
        assert!(close(same.apply(p0[j]), p[j], 1e-9));
    }
    assert_eq!(features::root_transforms(&m, h).len(), m.len());
}
