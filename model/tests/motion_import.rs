//! BVH import on real mocap: every family, plausibility, cross-skeleton consistency, export
//! round trip, unknown and partial skeletons.

mod motion_common;

use std::path::Path;

use motion_common::{angle_deg, mocap_files, shared_data, source_fps_override};
use trj::motion::export::to_bvh_string;
use trj::motion::retarget::{
    Family, ImportError, ImportOptions, Imported, import_bvh_file, import_bvh_str,
};
use trj::motion::{JOINT_COUNT, JOINT_NAMES, Joint, Motion, PARENTS};

fn import(path: &Path) -> Imported {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let options = ImportOptions {
        source_fps: source_fps_override(&name),
        ..ImportOptions::default()
    };
    import_bvh_file(path, &options).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Per frame, how far the lower of heels (ankles) and balls (foot joints) is above its rest
/// height: ~0 when a foot is planted.
fn contact_heights(m: &Motion) -> Vec<f64> {
    let rest = m.skeleton().rest_positions();
    (0..m.len())
        .map(|i| {
            let p = m.pose(i).positions;
            [
                Joint::LeftAnkle,
                Joint::RightAnkle,
                Joint::LeftFoot,
                Joint::RightFoot,
            ]
            .iter()
            .map(|j| p[j.index()].y - rest[j.index()].y)
            .fold(f64::INFINITY, f64::min)
        })
        .collect()
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q) as usize]
}

fn expected_family(name: &str) -> Family {
    if name.ends_with("_mb.bvh") {
        Family::MotionBuilder
    } else if name.ends_with("_daz.bvh") {
        Family::Daz
    } else if name.contains("_max") {
        Family::Max
    } else if name.contains("_amc") {
        Family::AmcNamed
    } else if name.starts_with("rokoko") {
        Family::Mixamo
    } else if name.starts_with("meta") {
        Family::Meta27
    } else {
        panic!("no expected family for {name}")
    }
}

#[test]
fn every_shared_clip_imports_plausibly() {
    let Some(data) = shared_data() else { return };
    let files = mocap_files(&data);
    assert!(files.len() >= 20, "expected the 24 shared clips");
    for path in files {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let category = path
            .parent()
            .and_then(|p| p.file_name())
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let imp = import(&path);
        let (m, r) = (&imp.motion, &imp.report);
        assert_eq!(r.family, expected_family(&name), "{name}");
        assert!(
            r.mapping.iter().all(|j| j.source.is_some()),
            "{name}: all 22 map"
        );
        assert_eq!(m.fps(), 30.0, "{name}");
        assert!(m.len() >= 30, "{name}: {} frames", m.len());
        // cgspeed files carry a T-pose reference frame 0 that must go.
        if matches!(r.family, Family::MotionBuilder) {
            assert!(
                r.dropped_reference_frame && r.rest_from_reference_frame,
                "{name}"
            );
        }
        // Units: a human, and the feet near the file's floor already.
        assert!(
            (1.4..2.1).contains(&r.source_height),
            "{name}: height {}",
            r.source_height
        );
        // cgspeed's DAZ figure stands lower than its legs are long, and the acLSTM copies
        // (salsa, oiduki) had their root height shifted: up to ~26 cm. Wrong units would be
        // off by metres.
        assert!(
            r.ground_lift.abs() < 0.3,
            "{name}: ground lift {}",
            r.ground_lift
        );
        // Feet touch the ground and do not sink into it.
        let h = contact_heights(m);
        // Rokoko's is a video-based capture whose feet dip through its floor now and then;
        // the 5th percentile lets a glitch frame pass (the first motion frame of some
        // cgspeed DAZ clips is ~10 cm off).
        let sink = if name.starts_with("rokoko") {
            -0.2
        } else {
            -0.05
        };
        assert!(
            percentile(&h, 0.05) > sink,
            "{name}: feet sink {}",
            percentile(&h, 0.05)
        );
        let planted = h.iter().filter(|&&x| x < 0.04).count() as f64 / h.len() as f64;
        let min_planted = if category == "jump" || category == "dance" {
            0.2
        } else {
            0.4
        };
        assert!(
            planted > min_planted,
            "{name}: feet planted in {planted:.2} of frames"
        );
        // The body stays upright-ish: head above pelvis on most frames.
        let upright = (0..m.len())
            .filter(|&i| {
                let p = m.pose(i).positions;
                p[Joint::Head.index()].y > p[Joint::Pelvis.index()].y
            })
            .count();
        assert!(upright * 10 > m.len() * 9, "{name}: upside down?");
        // Root speed.
        let speed = m.root_travel() / m.duration();
        let first = m.frames()[0].root;
        let last = m.frames()[m.len() - 1].root;
        match category.as_str() {
            "walk" => {
                assert!(
                    (0.5..2.0).contains(&speed),
                    "{name}: walk at {speed:.2} m/s"
                );
                // Forward: the clip starts facing +Z.
                assert!(last.z - first.z > 0.5 * (last - first).length(), "{name}");
            }
            "run" => assert!((2.0..6.0).contains(&speed), "{name}: run at {speed:.2} m/s"),
            _ => assert!(speed < 3.0, "{name}: {speed:.2} m/s"),
        }
    }
}

#[test]
fn header_fps_override_and_reference_frame() {
    let Some(data) = shared_data() else { return };
    let salsa = data.join("mocap/dance/cmu_salsa_aclstm10_daz.bvh");
    let header = import_bvh_file(&salsa, &ImportOptions::default()).unwrap();
    let fixed = import(&salsa);
    assert_eq!(header.report.source_fps.round(), 120.0);
    assert_eq!(fixed.report.source_fps, 60.0);
    assert!((fixed.motion.duration() / header.motion.duration() - 2.0).abs() < 0.01);
    let mb = import(&data.join("mocap/walk/cmu_02_01_walk_mb.bvh"));
    assert!(mb.report.dropped_reference_frame);
    assert_eq!(mb.report.source_frames, 344);
    // 343 frames at 120 fps -> 2.85 s -> 86 frames at 30 fps.
    assert_eq!(mb.motion.len(), 86);
    let keep = ImportOptions {
        drop_reference_frame: Some(false),
        output_fps: None,
        ..ImportOptions::default()
    };
    let all = import_bvh_file(data.join("mocap/walk/cmu_02_01_walk_mb.bvh"), &keep).unwrap();
    assert_eq!(all.motion.len(), 344);
}

/// Mean angle (degrees) between the world bone directions of two imports, frame by frame.
fn mean_bone_angle(a: &Motion, b: &Motion) -> (f64, [f64; JOINT_COUNT]) {
    let n = a.len().min(b.len());
    let mut per = [0.0; JOINT_COUNT];
    for i in 0..n {
        let pa = a.pose(i).positions;
        let pb = b.pose(i).positions;
        for j in 1..JOINT_COUNT {
            let p = PARENTS[j].unwrap();
            per[j] += angle_deg(pa[j] - pa[p], pb[j] - pb[p]) / n as f64;
        }
    }
    (per.iter().sum::<f64>() / (JOINT_COUNT - 1) as f64, per)
}

#[test]
fn motionbuilder_and_daz_conversions_agree() {
    let Some(data) = shared_data() else { return };
    // Same placement for both so only the poses are compared.
    let options = ImportOptions {
        face_forward: false,
        recenter: false,
        ..ImportOptions::default()
    };
    for (mb, daz) in [
        ("walk/cmu_02_01_walk_mb.bvh", "walk/cmu_02_01_walk_daz.bvh"),
        (
            "dance/cmu_05_20_modern_dance_mb.bvh",
            "dance/cmu_05_20_modern_dance_daz.bvh",
        ),
    ] {
        let a = import_bvh_file(data.join("mocap").join(mb), &options).unwrap();
        let b = import_bvh_file(data.join("mocap").join(daz), &options).unwrap();
        assert_eq!(a.report.family, Family::MotionBuilder);
        assert_eq!(b.report.family, Family::Daz);
        assert_eq!(
            a.motion.len(),
            b.motion.len(),
            "{mb}: same trial, same frames"
        );
        let (mean, per) = mean_bone_angle(&a.motion, &b.motion);
        println!("{mb} vs {daz}: mean bone-direction angle {mean:.2} deg; per bone {per:.1?}");
        assert!(mean < 3.0, "{mb} vs {daz}: mean {mean:.2} deg");
        for (j, a) in per.iter().enumerate() {
            assert!(
                *a < 12.0,
                "{mb}: bone {} off by {a:.1} deg",
                Joint::ALL[j].name()
            );
        }
        // The root moves the same way (units converted right); the two figures place their
        // root joints a few centimetres apart, so compare displacements from frame 0.
        let n = a.motion.len();
        let (a0, b0) = (a.motion.frames()[0].root, b.motion.frames()[0].root);
        let mut d = 0.0;
        for i in 0..n {
            let p = a.motion.frames()[i].root - a0;
            let q = b.motion.frames()[i].root - b0;
            d += ((p.x - q.x).powi(2) + (p.z - q.z).powi(2)).sqrt() / n as f64;
        }
        println!("{mb}: root displacements differ by {d:.3} m on average");
        assert!(
            d < 0.05,
            "{mb}: root displacements differ by {d:.3} m on average"
        );
    }
}

#[test]
fn export_then_import_reproduces_the_motion() {
    let Some(data) = shared_data() else { return };
    for file in [
        "walk/cmu_02_01_walk_mb.bvh",
        "jump/meta_fair1_jumping.bvh",
        "dance/rokoko_jesse_dance.bvh",
    ] {
        let a = import(&data.join("mocap").join(file)).motion;
        let text = to_bvh_string(&a);
        // Placement is already done; re-grounding would re-estimate the floor.
        let options = ImportOptions {
            ground: false,
            ..ImportOptions::default()
        };
        let b = import_bvh_str(&text, &options).unwrap();
        assert_eq!(b.report.family, Family::Trj, "{file}");
        assert!(!b.report.dropped_reference_frame);
        assert!(
            b.report.warnings.is_empty(),
            "{file}: {:?}",
            b.report.warnings
        );
        let b = b.motion;
        assert_eq!(a.len(), b.len());
        assert!((a.skeleton().height() - b.skeleton().height()).abs() < 1e-5);
        for (i, (fa, fb)) in a.frames().iter().zip(b.frames()).enumerate() {
            assert!(
                fa.root.distance(fb.root) < 1e-5,
                "{file} frame {i} root {} vs {}",
                fa.root,
                fb.root
            );
            for j in 0..JOINT_COUNT {
                let e = fa.rotations[j].angle_between(fb.rotations[j]);
                assert!(e < 1e-5, "{file} frame {i} joint {j}: {e}");
            }
        }
    }
}

#[test]
fn export_round_trip_without_shared_data() {
    // A synthetic motion so this runs everywhere.
    use glam::{DQuat, DVec3, EulerRot};
    use trj::motion::{Frame, Skeleton};
    let sk = Skeleton::with_height(1.6).unwrap();
    let frames: Vec<Frame> = (0..40)
        .map(|i| {
            let t = i as f64 / 30.0;
            let mut f = Frame::rest(&sk);
            f.root += DVec3::new(0.0, 0.0, t);
            for j in 1..JOINT_COUNT {
                let a = 0.4 * (3.0 * t + j as f64).sin();
                f.rotations[j] = DQuat::from_euler(EulerRot::XYZ, a, -0.5 * a, 0.3 * a);
            }
            f
        })
        .collect();
    let m = Motion::new(30.0, sk, frames).unwrap();
    let options = ImportOptions {
        ground: false,
        ..ImportOptions::default()
    };
    let b = import_bvh_str(&to_bvh_string(&m), &options).unwrap().motion;
    assert_eq!(b.len(), m.len());
    for (fa, fb) in m.frames().iter().zip(b.frames()) {
        assert!(fa.root.distance(fb.root) < 1e-5);
        for j in 0..JOINT_COUNT {
            assert!(fa.rotations[j].angle_between(fb.rotations[j]) < 1e-5);
        }
    }
}

#[test]
fn a_joint_turned_away_for_one_frame_is_a_pop_and_a_fast_turn_is_not() {
    use glam::DQuat;
    use trj::motion::{Frame, Pop, Skeleton};
    let sk = Skeleton::with_height(1.7).unwrap();
    let frames: Vec<Frame> = (0..30)
        .map(|i| {
            let mut f = Frame::rest(&sk);
            // A steady 70 degrees a frame: fast, but always the same way.
            f.rotations[3] = DQuat::from_rotation_y((70.0 * i as f64).to_radians());
            f.rotations[4] = DQuat::from_rotation_x((2.0 * i as f64).to_radians());
            if i == 12 {
                f.rotations[4] = DQuat::from_rotation_z(150f64.to_radians()) * f.rotations[4];
            }
            f
        })
        .collect();
    let motion = Motion::new(30.0, sk, frames).unwrap();
    let pops = motion.pops(60.0);
    assert_eq!(pops.len(), 1, "{pops:?}");
    let Pop {
        frame,
        joint,
        degrees,
    } = pops[0];
    assert_eq!((frame, joint), (12, 4));
    assert!(
        degrees.iter().all(|d| (140.0..160.0).contains(d)),
        "{degrees:?}"
    );

    // Mended, the frame holds the halfway turn of its neighbours and nothing else moves.
    let mended = motion.without_pops(&pops);
    assert!(mended.pops(60.0).is_empty());
    for (k, (a, b)) in motion.frames().iter().zip(mended.frames()).enumerate() {
        for j in 0..JOINT_COUNT {
            if (k, j) == (12, 4) {
                let halfway = DQuat::from_rotation_x(24f64.to_radians());
                assert!(b.rotations[j].angle_between(halfway) < 1e-9);
            } else {
                assert_eq!(a.rotations[j], b.rotations[j], "frame {k}, joint {j}");
            }
        }
    }
    // Pops that name no frame inside the clip, or no joint, change nothing.
    let outside = [0, motion.len() - 1, motion.len() + 5].map(|frame| Pop {
        frame,
        joint: 4,
        degrees: [90.0; 2],
    });
    assert_eq!(motion.without_pops(&outside), motion);
    let no_joint = Pop {
        joint: JOINT_COUNT,
        ..pops[0]
    };
    assert_eq!(motion.without_pops(&[no_joint]), motion);
    // Through the import: warned of as captured, or mended when asked.
    let text = to_bvh_string(&motion);
    let options = |repair_pops| ImportOptions {
        ground: false,
        repair_pops,
        ..ImportOptions::default()
    };
    let kept = import_bvh_str(&text, &options(None)).unwrap();
    assert_eq!(kept.motion.pops(60.0).len(), 1);
    assert!(
        kept.report
            .warnings
            .iter()
            .any(|w| w.contains("frame 12") && w.contains("kept")),
        "{:?}",
        kept.report.warnings
    );
    let fixed = import_bvh_str(&text, &options(Some(60.0))).unwrap();
    assert!(fixed.motion.pops(60.0).is_empty());
    assert!(fixed.report.warnings.iter().any(|w| w.contains("mended")));
    assert!(import_bvh_str(&text, &options(Some(f64::NAN))).is_err());
}

#[test]
fn of_the_shared_clips_only_the_modern_dance_capture_pops() {
    let Some(data) = shared_data() else { return };
    let mut found = Vec::new();
    for file in mocap_files(&data) {
        let name = file.file_stem().unwrap().to_string_lossy().into_owned();
        for p in import(&file).motion.pops(60.0) {
            found.push((name.clone(), p.frame, JOINT_NAMES[p.joint]));
        }
    }
    // The MotionBuilder file holds its left thigh another way round for frames 677-679 of
    // 120 fps (frame 169 at 30 fps once the reference frame 0 is dropped).
    assert_eq!(
        found,
        [("cmu_05_20_modern_dance_mb".to_string(), 169, "left_hip")]
    );
}

const UNKNOWN: &str = "HIERARCHY
ROOT body
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT wing_l
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 10 0 0
    }
  }
  JOINT tail
  {
    OFFSET 0 0 -10
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 0 -10
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 10 0 0 0 0 0 0 0 0 0 0
0 10 0 0 0 0 0 0 0 0 0 0
";

#[test]
fn unknown_skeleton_lists_what_did_not_map() {
    let err = import_bvh_str(UNKNOWN, &ImportOptions::default()).unwrap_err();
    assert!(matches!(err, ImportError::UnknownSkeleton { .. }));
    let msg = err.to_string();
    assert!(msg.contains("unknown skeleton"), "{msg}");
    assert!(msg.contains("left_knee"), "{msg}");
    assert!(msg.contains("wing_l") && msg.contains("tail"), "{msg}");
}

#[test]
fn partial_skeleton_holds_missing_joints_at_rest() {
    use glam::DQuat;
    use trj::motion::{Frame, Skeleton};
    let sk = Skeleton::canonical();
    let mut f = Frame::rest(&sk);
    f.rotations[Joint::LeftWrist.index()] = DQuat::from_rotation_z(0.7);
    f.rotations[Joint::LeftElbow.index()] = DQuat::from_rotation_y(0.5);
    let m = Motion::new(30.0, sk, vec![f; 10]).unwrap();
    // Rename the wrists so they are not recognised.
    let text = to_bvh_string(&m)
        .replace("JOINT left_wrist", "JOINT gadget_l")
        .replace("JOINT right_wrist", "JOINT gadget_r");
    let imp = import_bvh_str(&text, &ImportOptions::default()).unwrap();
    assert_eq!(imp.report.family, Family::Trj);
    let warn = imp.report.warnings.join("; ");
    assert!(
        warn.contains("held at rest: left_wrist, right_wrist"),
        "{warn}"
    );
    assert!(warn.contains("gadget_l"), "{warn}");
    let g = imp.motion.frames()[0];
    assert_eq!(g.rotations[Joint::LeftWrist.index()], DQuat::IDENTITY);
    let e = g.rotations[Joint::LeftElbow.index()].angle_between(DQuat::from_rotation_y(0.5));
    assert!(
        e < 1e-5,
        "elbow off by {e}: {:?}",
        g.rotations[Joint::LeftElbow.index()]
    );
    assert!(
        imp.report.mapping[Joint::LeftWrist.index()]
            .source
            .is_none()
    );
}

#[test]
fn mapping_report_names_merged_and_dropped_joints() {
    let Some(data) = shared_data() else { return };
    let r = import(&data.join("mocap/walk/cmu_02_01_walk_mb.bvh")).report;
    let hip = &r.mapping[Joint::LeftHip.index()];
    assert_eq!(hip.source.as_deref(), Some("LeftUpLeg"));
    assert_eq!(hip.merged, vec!["LHipJoint".to_string()]);
    assert!(r.dropped.iter().any(|d| d == "LeftHandIndex1"));
    assert!(r.unrecognised.is_empty());
    let meta = import(&data.join("mocap/jump/meta_fair1_jumping.bvh")).report;
    assert_eq!(meta.up_axis, "+Z");
    assert_eq!(
        meta.mapping[Joint::Spine3.index()].merged,
        vec!["Spine2".to_string()]
    );
}

/// A T-posed humanoid BVH in centimetres, Y up, Mixamo-style names: `spine` is the chain
/// from the hips to the neck, `hand_end` adds Meta27's `LeftHandEnd`/`RightHandEnd` leaves.
/// Every frame bends the last spine joint 30 degrees forward about X.
fn humanoid_bvh(spine: &[&str], hand_end: bool) -> String {
    use std::fmt::Write as _;
    let mut h = String::from("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 100 0\n");
    h += "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n";
    // Joints in the order written: the order of their channels in a frame.
    let mut order: Vec<String> = Vec::new();
    fn joint(h: &mut String, order: &mut Vec<String>, name: &str, off: [f64; 3]) {
        let _ = write!(
            h,
            "JOINT {name}\n{{\nOFFSET {} {} {}\nCHANNELS 3 Zrotation Xrotation Yrotation\n",
            off[0], off[1], off[2]
        );
        order.push(name.to_string());
    }
    fn end(h: &mut String, off: [f64; 3]) {
        let _ = writeln!(
            h,
            "End Site\n{{\nOFFSET {} {} {}\n}}",
            off[0], off[1], off[2]
        );
    }
    for s in spine {
        joint(&mut h, &mut order, s, [0.0, 10.0, 0.0]);
    }
    joint(&mut h, &mut order, "Neck", [0.0, 15.0, 0.0]);
    joint(&mut h, &mut order, "Head", [0.0, 10.0, 0.0]);
    end(&mut h, [0.0, 15.0, 0.0]);
    h += "}\n}\n";
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        joint(
            &mut h,
            &mut order,
            &format!("{side}Shoulder"),
            [5.0 * x, 12.0, 0.0],
        );
        joint(
            &mut h,
            &mut order,
            &format!("{side}Arm"),
            [12.0 * x, 0.0, 0.0],
        );
        joint(
            &mut h,
            &mut order,
            &format!("{side}ForeArm"),
            [28.0 * x, 0.0, 0.0],
        );
        joint(
            &mut h,
            &mut order,
            &format!("{side}Hand"),
            [25.0 * x, 0.0, 0.0],
        );
        if hand_end {
            joint(
                &mut h,
                &mut order,
                &format!("{side}HandEnd"),
                [10.0 * x, 0.0, 0.0],
            );
            end(&mut h, [2.0 * x, 0.0, 0.0]);
            h += "}\n";
        } else {
            end(&mut h, [10.0 * x, 0.0, 0.0]);
        }
        h += "}\n}\n}\n}\n";
    }
    h += &"}\n".repeat(spine.len());
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        joint(
            &mut h,
            &mut order,
            &format!("{side}UpLeg"),
            [9.0 * x, -5.0, 0.0],
        );
        joint(&mut h, &mut order, &format!("{side}Leg"), [0.0, -45.0, 0.0]);
        joint(
            &mut h,
            &mut order,
            &format!("{side}Foot"),
            [0.0, -42.0, 0.0],
        );
        joint(
            &mut h,
            &mut order,
            &format!("{side}ToeBase"),
            [0.0, -7.0, 12.0],
        );
        end(&mut h, [0.0, 0.0, 5.0]);
        h += "}\n}\n}\n}\n";
    }
    h += "}\n";
    let bent = spine.last().unwrap();
    let frame: Vec<String> = ["0", "100", "0", "0", "0", "0"]
        .into_iter()
        .map(String::from)
        .chain(order.iter().flat_map(|n| {
            let x = if n == bent { "30" } else { "0" };
            ["0".to_string(), x.to_string(), "0".to_string()]
        }))
        .collect();
    let frame = frame.join(" ");
    h += "MOTION\nFrames: 4\nFrame Time: 0.0333333\n";
    for _ in 0..4 {
        h += &frame;
        h += "\n";
    }
    h
}

#[test]
fn a_bare_mixamo_skeleton_is_mixamo_not_meta() {
    // Exactly the 22 Mixamo joints, no HeadTop_End or toe ends: Meta27's table knows every
    // one of these names too, and used to win the tie by coming first, dropping Spine2 and
    // guessing the units from the legs.
    let spine = ["Spine", "Spine1", "Spine2"];
    let text = humanoid_bvh(&spine, false);
    let options = ImportOptions {
        output_fps: None,
        ..ImportOptions::default()
    };
    let imp = import_bvh_str(&text, &options).unwrap();
    let r = &imp.report;
    assert_eq!(r.family, Family::Mixamo, "{:?}", r.warnings);
    assert!(
        r.mapping.iter().all(|j| j.source.is_some()),
        "all 22 map: {:?}",
        r.mapping
    );
    assert_eq!(
        r.mapping[Joint::Spine3.index()].source.as_deref(),
        Some("Spine2")
    );
    assert!(r.dropped.is_empty(), "{:?}", r.dropped);
    // Mixamo's centimetres, not a guess from the legs.
    assert_eq!(r.metres_per_unit, 0.01);
    assert!(
        !r.warnings
            .iter()
            .any(|w| w.contains("units unknown") || w.contains("equally well")),
        "{:?}",
        r.warnings
    );
    assert!(
        (1.5..2.0).contains(&r.source_height),
        "height {}",
        r.source_height
    );
    // Spine2's bend drives the stick's spine3: its bone (to the neck) leans 30 degrees
    // forward as the source's does, while the bone below it stays upright.
    let p = imp.motion.pose(1).positions;
    let bone = |a: Joint, b: Joint| p[b.index()] - p[a.index()];
    let bent = glam::DQuat::from_rotation_x(30f64.to_radians()) * glam::DVec3::Y;
    let lean = angle_deg(bone(Joint::Spine3, Joint::Neck), bent);
    assert!(
        lean < 1.0,
        "spine3's bone is {lean} degrees off the source's"
    );
    let upright = angle_deg(bone(Joint::Spine2, Joint::Spine3), glam::DVec3::Y);
    assert!(upright < 1.0, "spine2's bone leans {upright} degrees");

    // The same body with Meta27's own joints (Spine3, the hand ends) is Meta27.
    let meta = humanoid_bvh(&["Spine", "Spine1", "Spine2", "Spine3"], true);
    let r = import_bvh_str(&meta, &options).unwrap().report;
    assert_eq!(r.family, Family::Meta27, "{:?}", r.warnings);
    assert_eq!(
        r.mapping[Joint::Spine3.index()].source.as_deref(),
        Some("Spine3")
    );

    // Without Spine2 nothing tells MotionBuilder, Meta27 and Mixamo apart: the import says
    // which it took.
    let bare = humanoid_bvh(&["Spine", "Spine1"], false);
    let r = import_bvh_str(&bare, &options).unwrap().report;
    let warning = r
        .warnings
        .iter()
        .find(|w| w.contains("equally well"))
        .unwrap_or_else(|| panic!("no tie warning in {:?}", r.warnings));
    for family in [Family::MotionBuilder, Family::Meta27, Family::Mixamo] {
        assert!(warning.contains(family.name()), "{warning}");
    }
    assert!(
        warning.ends_with(&format!("imported as {}", r.family.name())),
        "{warning}"
    );
}

#[test]
fn shared_meta_and_rokoko_clips_keep_their_families() {
    let Some(data) = shared_data() else { return };
    for (file, family) in [
        ("mocap/jump/meta_fair1_jumping.bvh", Family::Meta27),
        ("mocap/dance/rokoko_jesse_dance.bvh", Family::Mixamo),
    ] {
        let r = import(&data.join(file)).report;
        assert_eq!(r.family, family, "{file}");
        assert!(
            !r.warnings.iter().any(|w| w.contains("equally well")),
            "{file}: {:?}",
            r.warnings
        );
    }
}
