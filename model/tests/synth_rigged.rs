//! Ground truth for an artist-rigged character (CesiumMan, shipped in `assets/avatars`): the
//! skin imports, the T-pose matches the stick figure's, the character's own weights are
//! carried over intact, a posed bone moves its vertices rigidly, the sequence integrates
//! back through the Poisson solve, and rigs it cannot drive give errors.

use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};
use trj::motion::JointMap;
use trj::motion::skeleton::{JOINT_COUNT, Joint, PRIMARY_CHILD};
use trj::motion::{Frame, Motion, Skeleton};
use trj::synth::sequence::{SequenceIds, SequenceOptions};
use trj::synth::{RiggedCharacter, Sequence, SynthError};

fn avatar(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../assets/avatars")
        .join(name)
}

fn cesium_man() -> RiggedCharacter {
    RiggedCharacter::load(avatar("CesiumMan.glb"), None).expect("CesiumMan retargets")
}

#[test]
fn the_skin_imports_with_the_files_joints_and_weights() {
    let imported = trj::mesh::load(avatar("CesiumMan.glb")).unwrap();
    let skin = imported.skin.as_ref().expect("CesiumMan is skinned");
    assert_eq!(skin.joints.len(), 19);
    assert_eq!(skin.influences.len(), imported.mesh.positions.len());
    assert_eq!(skin.joints.iter().filter(|j| j.parent.is_none()).count(), 1);
    for inf in &skin.influences {
        let total: f64 = inf.iter().map(|(_, w)| w).sum();
        assert!((total - 1.0).abs() < 1e-6, "weights sum to {total}");
        assert!(inf.iter().all(|&(j, w)| w > 0.0 && (j as usize) < 19));
    }
    // Unskinned files have no skin.
    assert!(trj::mesh::load(avatar("spot.obj")).unwrap().skin.is_none());
}

#[test]
fn the_t_pose_points_every_mapped_bone_the_stick_figures_way() {
    let c = cesium_man();
    let stick = Skeleton::with_height(c.height).unwrap().rest_positions();
    let heads: Vec<DVec3> = c.rig.bones.iter().map(|b| b.head).collect();
    for j in [
        Joint::LeftShoulder,
        Joint::LeftElbow,
        Joint::RightShoulder,
        Joint::RightElbow,
        Joint::LeftHip,
        Joint::LeftKnee,
        Joint::RightHip,
        Joint::RightKnee,
        Joint::Neck,
    ] {
        let child = PRIMARY_CHILD[j.index()].unwrap();
        let ours = (heads[child] - heads[j.index()]).normalize();
        let theirs = (stick[child] - stick[j.index()]).normalize();
        let degrees = ours.angle_between(theirs).to_degrees();
        assert!(degrees < 1e-6, "{}: {degrees} degrees off", j.name());
    }
    // The character's left is the stick figure's left (+X when facing +Z).
    for j in [Joint::LeftShoulder, Joint::LeftHip, Joint::LeftWrist] {
        assert!(
            heads[j.index()].x > 0.05,
            "{} at {}",
            j.name(),
            heads[j.index()]
        );
        assert!(heads[j.mirror().index()].x < -0.05);
    }
    // Arms out: the wrists are as high as the shoulders and far apart.
    let (lw, rw) = (
        heads[Joint::LeftWrist.index()],
        heads[Joint::RightWrist.index()],
    );
    assert!((lw.y - heads[Joint::LeftShoulder.index()].y).abs() < 0.01);
    assert!(lw.x - rw.x > 0.6 * c.height, "arm span {}", lw.x - rw.x);
    // Standing on the ground, the height kept (the canonical 1.7 m, give or take the swing).
    let lo = c
        .mesh
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    assert!(lo.abs() < 1e-9);
    assert!((c.height - 1.7).abs() < 0.05, "height {}", c.height);
    // Still one closed surface.
    let surface = trj::mesh::Surface::prepare(
        &c.mesh,
        &trj::mesh::PrepareOptions {
            height: None,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(surface.components.count(), 1);
    assert_eq!(surface.report.boundary_edges, 0);
}

#[test]
fn the_characters_weights_are_carried_over_to_the_stick_bones() {
    let c = cesium_man();
    assert_eq!(c.weights.bones, JOINT_COUNT);
    assert_eq!(c.weights.influences.len(), c.mesh.positions.len());
    for inf in &c.weights.influences {
        let total: f64 = inf.iter().map(|(_, w)| w).sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert!(
            inf.iter()
                .all(|&(b, w)| w > 0.0 && (b as usize) < JOINT_COUNT)
        );
        assert!(
            inf.windows(2).all(|p| p[0].0 < p[1].0),
            "sorted, no repeats"
        );
    }
    // CesiumMan has no clavicles: nothing is weighted to the collars or spine2.
    let dominant = c.weights.dominant();
    for j in [Joint::LeftCollar, Joint::RightCollar, Joint::Spine2] {
        assert!(!dominant.contains(&j.index()), "{}", j.name());
    }
    // Every limb bone moves some vertices.
    for j in [
        Joint::LeftElbow,
        Joint::RightKnee,
        Joint::Head,
        Joint::LeftWrist,
    ] {
        assert!(dominant.contains(&j.index()), "{}", j.name());
    }
}

fn one_frame_motion(c: &RiggedCharacter, pose: impl Fn(&mut Frame)) -> Motion {
    let skeleton = Skeleton::with_height(c.height).unwrap();
    let mut frame = Frame::rest(&skeleton);
    pose(&mut frame);
    Motion::new(
        30.0,
        skeleton,
        vec![
            Frame::rest(&Skeleton::with_height(c.height).unwrap()),
            frame,
        ],
    )
    .unwrap()
}

fn ids() -> SequenceIds {
    SequenceIds {
        body: "rigged_cesiumman".into(),
        clip: "test".into(),
        category: "test".into(),
        split: "test_rigged".into(),
    }
}

#[test]
fn the_rest_frame_gives_the_t_pose_and_a_bent_elbow_turns_the_forearm_rigidly() {
    let c = cesium_man();
    let turn = DQuat::from_rotation_y(1.2);
    let motion = one_frame_motion(&c, |f| f.rotations[Joint::LeftElbow.index()] = turn);
    let seq = Sequence::drive(&c.driven(), &motion, ids(), &SequenceOptions::default()).unwrap();
    assert_eq!(
        seq.max_soft_offset, 0.0,
        "an artist's skin gets no generated springs"
    );
    assert_eq!(seq.variant, "rigged");
    // Frame 0 is the rest pose: the T-posed mesh.
    for (p, q) in seq.frame_positions(0).iter().zip(&c.mesh.positions) {
        assert!((DVec3::from(p.map(f64::from)) - *q).length() < 1e-5);
    }
    // Frame 1: vertices weighted only to the left forearm and hand turn about the elbow
    // (the wrist turns with it); vertices the left arm does not touch stay.
    let elbow = c.rig.bones[Joint::LeftElbow.index()].head;
    let arm = [Joint::LeftShoulder, Joint::LeftElbow, Joint::LeftWrist].map(|j| j.index() as u16);
    let (mut forearm, mut still) = (0, 0);
    for (v, inf) in c.weights.influences.iter().enumerate() {
        let rest = c.mesh.positions[v];
        let posed = DVec3::from(seq.frame_positions(1)[v].map(f64::from));
        if inf.iter().all(|(b, _)| arm[1..].contains(b)) {
            let expected = elbow + turn * (rest - elbow);
            assert!((posed - expected).length() < 1e-5, "vertex {v}");
            forearm += 1;
        } else if inf.iter().all(|(b, _)| !arm.contains(b)) {
            assert!((posed - rest).length() < 1e-5, "vertex {v}");
            still += 1;
        }
    }
    assert!(
        forearm > 20 && still > 1000,
        "{forearm} forearm, {still} still vertices"
    );
}

#[test]
fn a_clip_on_the_character_integrates_back_through_the_poisson_solve() {
    let c = cesium_man();
    let motion = one_frame_motion(&c, |f| {
        f.rotations[Joint::LeftShoulder.index()] = DQuat::from_rotation_z(-1.0);
        f.rotations[Joint::RightKnee.index()] = DQuat::from_rotation_x(0.9);
        f.rotations[Joint::Spine3.index()] = DQuat::from_rotation_y(0.4);
        f.root += DVec3::new(0.3, 0.0, 0.5);
    });
    let seq = Sequence::drive(&c.driven(), &motion, ids(), &SequenceOptions::default()).unwrap();
    let error = seq.poisson_error(&[0, 1]).unwrap();
    assert!(error < 1e-5, "Poisson round trip off by {error} m");
    // The root's travel is kept apart: the in-place pelvis stays at the rest pelvis.
    let pelvis = seq.frame_joints(1)[0];
    let rest = c.rig.rest_root();
    assert!((DVec3::from(pelvis.map(f64::from)) - rest).length() < 1e-5);
    assert!(seq.root_translation[1][2] > seq.root_translation[0][2] + 0.3);
}

#[test]
fn rigs_it_cannot_drive_give_errors_that_say_why() {
    // Skinned, but no known map fits the Fox's quadruped rig.
    let e = RiggedCharacter::load(avatar("Fox.glb"), None).unwrap_err();
    assert!(e.to_string().contains("no known joint map"), "{e}");
    // Not skinned at all.
    let e = RiggedCharacter::load(avatar("bob.obj"), None).unwrap_err();
    assert!(e.to_string().contains("no skin"), "{e}");
    // A map naming a joint the rig lacks, or leaving out a limb.
    let mut map = JointMap::cesium_man();
    map.pairs[3].1 = "no_such_joint".into();
    let e = RiggedCharacter::load(avatar("CesiumMan.glb"), Some(&map)).unwrap_err();
    assert!(matches!(e, SynthError::InvalidOption(_)));
    assert!(e.to_string().contains("no_such_joint"), "{e}");
    let mut map = JointMap::cesium_man();
    map.pairs.retain(|(j, _)| *j != Joint::LeftElbow);
    let e = RiggedCharacter::load(avatar("CesiumMan.glb"), Some(&map)).unwrap_err();
    assert!(e.to_string().contains("left_elbow must be mapped"), "{e}");
    // A missing file.
    assert!(RiggedCharacter::load(avatar("nowhere.glb"), None).is_err());
}

#[test]
fn quaternius_characters_of_several_skins_and_pieces_are_retargeted() {
    let root = "characters/quaternius";
    let (Some(casual), Some(platformer), Some(adventurer)) = (
        trj::learn::data::shared_file(&format!("{root}/modular_men/Casual.glb")),
        trj::learn::data::shared_file(&format!("{root}/animated/PlatformerCharacter.glb")),
        trj::learn::data::shared_file(&format!("{root}/modular_women/Adventurer.glb")),
    ) else {
        eprintln!("skipped: shared/data/characters/quaternius is absent");
        return;
    };
    // Each mesh has its own skin over the same joints: every vertex keeps its weights.
    let imported = trj::mesh::load(&casual).unwrap();
    let skin = imported.skin.as_ref().unwrap();
    assert!(skin.influences.iter().all(|inf| !inf.is_empty()));
    let detected = JointMap::detect(skin).expect("a Quaternius rig");
    assert_eq!(detected.name, "Quaternius");
    assert!(
        detected
            .pairs
            .iter()
            .any(|(j, n)| *j == Joint::Spine3 && n == "Chest")
    );
    // One without a chest joint, its hands named Fist: the map adapts to the rig.
    let imported = trj::mesh::load(&platformer).unwrap();
    let map = JointMap::detect(imported.skin.as_ref().unwrap()).expect("a Quaternius rig");
    assert!(
        map.pairs
            .iter()
            .any(|(j, n)| *j == Joint::LeftWrist && n == "Fist.L")
    );
    assert!(!map.pairs.iter().any(|(j, _)| *j == Joint::Spine3));
    // The women's Adventurer leaves 170 vertices of six accessories unweighted. They stay
    // with their mesh's node (scaled 100 times), where a viewer shows them: in the file's own
    // coordinates they would collapse into a point at the feet.
    let imported = trj::mesh::load(&adventurer).unwrap();
    let unweighted: Vec<usize> = (0..imported.mesh.positions.len())
        .filter(|&v| imported.skin.as_ref().unwrap().influences[v].is_empty())
        .collect();
    assert!(unweighted.len() >= 100, "{} unweighted", unweighted.len());
    let (lo, hi) = unweighted.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &v| {
            let p = imported.mesh.positions[v];
            (lo.min(p), hi.max(p))
        },
    );
    let (body_lo, body_hi) = trj::mesh::bounds(&imported.mesh.positions).unwrap();
    assert!(
        (hi - lo).max_element() > 0.05 * (body_hi - body_lo).max_element(),
        "the unweighted accessories span only {:?}",
        hi - lo
    );
    // Several pieces, some of whose vertices the file leaves unweighted: every surface vertex
    // ends with weights summing to one.
    for file in [&casual, &platformer, &adventurer] {
        let c = RiggedCharacter::load(file, None).unwrap();
        for inf in &c.weights.influences {
            let total: f64 = inf.iter().map(|(_, w)| w).sum();
            assert!(
                (total - 1.0).abs() < 1e-6,
                "{}: weights sum to {total}",
                c.name
            );
        }
    }
}

/// CesiumMan's GLB with one node's rotation set to `rotation` (x, y, z, w).
fn with_node_rotation(bytes: &[u8], node: &str, rotation: [f64; 4]) -> Vec<u8> {
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    let json_len = u32_at(12);
    let mut json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    let nodes = json["nodes"].as_array_mut().unwrap();
    let n = nodes
        .iter_mut()
        .find(|n| n["name"] == node)
        .unwrap_or_else(|| panic!("no node {node}"));
    n["rotation"] = serde_json::json!(rotation);
    let mut text = serde_json::to_vec(&json).unwrap();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    let bin = &bytes[20 + json_len..];
    let total = 12 + 8 + text.len() + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&bytes[0..8]);
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(bin);
    out
}

#[test]
fn a_skinned_mesh_is_imported_in_the_pose_of_the_files_nodes() {
    // docs/INTEGRATION.md and `trj inspect` say so: the pose a viewer shows with no animation playing,
    // not the bind pose the inverse bind matrices record.
    let bytes = std::fs::read(avatar("CesiumMan.glb")).unwrap();
    let dir = std::env::temp_dir().join(format!("trj_node_pose_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let turned = dir.join("turned.glb");
    let quarter = std::f64::consts::FRAC_1_SQRT_2;
    std::fs::write(
        &turned,
        with_node_rotation(
            &bytes,
            "Skeleton_arm_joint_L__3_",
            [0.0, 0.0, quarter, quarter],
        ),
    )
    .unwrap();
    let a = trj::mesh::load(avatar("CesiumMan.glb")).unwrap();
    let b = trj::mesh::load(&turned).unwrap();
    let moved: Vec<f64> = a
        .mesh
        .positions
        .iter()
        .zip(&b.mesh.positions)
        .map(|(p, q)| p.distance(*q))
        .collect();
    let far = moved.iter().filter(|&&d| d > 0.05).count();
    let still = moved.iter().filter(|&&d| d < 1e-9).count();
    // The elbow's new rest turn moves the forearm and hand, and nothing else.
    assert!(far > 50, "only {far} vertices moved");
    assert!(still > moved.len() / 2, "{still} of {} held", moved.len());
    // The joints are reported in the same pose as the vertices.
    let wrist = |m: &trj::mesh::ImportedMesh| {
        let s = m.skin.as_ref().unwrap();
        s.joints
            .iter()
            .find(|j| j.name == "Skeleton_arm_joint_L__2_")
            .unwrap()
            .position
    };
    assert!(wrist(&a).distance(wrist(&b)) > 0.05);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_character_decimated_to_a_budget_keeps_its_vertices_weights_and_size() {
    let full = RiggedCharacter::load(avatar("CesiumMan.glb"), None).unwrap();
    let small = full.decimated(1500).unwrap();
    let faces = small.mesh.triangles.len();
    assert!((1200..=1500).contains(&faces), "{faces} faces");
    assert!(small.mesh.positions.len() < full.mesh.positions.len() / 2);
    // Every kept vertex is one of the full mesh's, with its weights and bind position.
    for (k, p) in small.mesh.positions.iter().enumerate() {
        let v = full
            .mesh
            .positions
            .iter()
            .position(|q| q == p)
            .expect("a vertex of the full mesh");
        assert_eq!(small.weights.influences[k], full.weights.influences[v]);
        assert_eq!(small.bind[k], full.bind[v]);
    }
    assert!((small.height - full.height).abs() < 0.02);
    // Under the budget already: unchanged.
    let same = full.decimated(100_000).unwrap();
    assert_eq!(same.mesh, full.mesh);
}

#[test]
fn an_ik_foot_parented_to_the_rig_root_follows_the_shin_to_the_t_pose() {
    let Some(path) =
        trj::learn::data::shared_file("characters/quaternius/animated/CyberpunkCharacter.glb")
    else {
        return;
    };
    // Its Foot.L/Foot.R hang off the rig's Root, not off the shins.
    let imported = trj::mesh::load(&path).unwrap();
    let skin = imported.skin.as_ref().unwrap();
    let foot = skin.joints.iter().find(|j| j.name == "Foot.L").unwrap();
    assert_ne!(
        skin.joints[foot.parent.unwrap()].name,
        "LowerLeg.L",
        "the IK case this test is about"
    );
    let c = RiggedCharacter::load(&path, None).unwrap();
    let stick = Skeleton::with_height(c.height).unwrap().rest_positions();
    let head = |j: Joint| c.rig.bones[j.index()].head;
    for (knee, ankle) in [
        (Joint::LeftKnee, Joint::LeftAnkle),
        (Joint::RightKnee, Joint::RightAnkle),
    ] {
        let got = (head(ankle) - head(knee)).normalize();
        let want = (stick[ankle.index()] - stick[knee.index()]).normalize();
        let degrees = got.angle_between(want).to_degrees();
        assert!(degrees < 0.5, "{}: shin {degrees} degrees off", knee.name());
    }
}
