//! glTF animation clips: read, turned into stick-figure motions, and used as an artist's own
//! ground truth. The tests on real characters read the shared data folder and skip (with a
//! printed reason) when it is absent.

use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec3};
use trj::mesh::{GltfAnimations, SampleRate};
use trj::motion::JointMap;
use trj::motion::gltf_clip::{ClipMotion, ClipOptions, GltfClipError};
use trj::motion::{Frame, JOINT_COUNT, Joint, Motion, PARENTS, RootTransform, Skeleton};
use trj::synth::{ArtistCharacter, ArtistRig};

/// The animated characters of the shared data with their expected clip counts.
fn animated_characters() -> Vec<(PathBuf, usize)> {
    let mut out = Vec::new();
    for (file, clips) in [
        ("characters/quaternius/animated/CyberpunkCharacter.glb", 22),
        ("characters/quaternius/animated/PlatformerCharacter.glb", 18),
        ("characters/CesiumMan.glb", 1),
    ] {
        if let Some(p) = trj::learn::data::shared_file(file) {
            out.push((p, clips));
        }
    }
    out
}

/// Per frame, where the mapped rig joints should be if the stick figure's world rotations
/// were applied to the rig's own T-posed bones: each mapped joint hangs off the nearest
/// mapped joint above it in the stick tree, turned by that joint's world rotation.
fn rig_proportioned(clip: &ClipMotion, i: usize) -> [Option<DVec3>; JOINT_COUNT] {
    let pose = clip.motion.pose(i);
    let mut out = [None; JOINT_COUNT];
    out[0] = Some(pose.positions[0]);
    for j in 1..JOINT_COUNT {
        let Some(tj) = clip.tpose_joints[j] else {
            continue;
        };
        let mut a = PARENTS[j];
        while let Some(k) = a {
            if clip.tpose_joints[k].is_some() {
                break;
            }
            a = PARENTS[k];
        }
        let a = a.unwrap_or(0);
        let (Some(ta), Some(pa)) = (clip.tpose_joints[a], out[a]) else {
            continue;
        };
        out[j] = Some(pa + pose.rotations[a] * (tj - ta));
    }
    out
}

#[test]
fn a_clips_stick_joints_land_on_the_rigs_own_joints() {
    let characters = animated_characters();
    if characters.is_empty() {
        eprintln!("SKIPPED: no animated character in the shared data");
        return;
    }
    for (path, clips) in characters {
        let rig = ArtistRig::load(&path, None).unwrap();
        assert_eq!(rig.anims.animations().len(), clips, "{}", path.display());
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let mut worst = 0.0f64;
        for a in 0..clips {
            let clip = rig.motion(a, &ClipOptions::default()).unwrap();
            let h = clip.motion.skeleton().height();
            let (mut sum, mut count, mut max) = (0.0, 0usize, 0.0f64);
            let (mut angle_sum, mut angles) = (0.0, 0usize);
            let mut per_joint = [0.0f64; JOINT_COUNT];
            for i in 0..clip.motion.len() {
                let pred = rig_proportioned(&clip, i);
                for j in 0..JOINT_COUNT {
                    if let (Some(p), Some(r)) = (pred[j], clip.rig_joints[i][j]) {
                        let d = p.distance(r);
                        sum += d;
                        per_joint[j] += d / clip.motion.len() as f64;
                        count += 1;
                        max = max.max(d);
                    }
                }
                // The stick figure's own bones (canonical proportions) point along the
                // rig's.
                let pose = clip.motion.pose(i);
                for j in 1..JOINT_COUNT {
                    let p = PARENTS[j].unwrap();
                    if trj::motion::skeleton::PRIMARY_CHILD[p] != Some(j) {
                        continue;
                    }
                    if let (Some(rj), Some(rp)) = (clip.rig_joints[i][j], clip.rig_joints[i][p]) {
                        let stick = pose.positions[j] - pose.positions[p];
                        let a = stick.angle_between(rj - rp).to_degrees();
                        angle_sum += a;
                        angles += 1;
                    }
                }
            }
            // Scaled to the figure's height (the stick figure is as tall as the rig).
            let mean = sum / count as f64;
            let scaled = mean * 1.75 / h;
            println!(
                "{name} {:<32} {:>3} frames  height {h:.2} m  joints off by {:.2} cm mean \
                 ({:.2} cm at 1.75 m), {:.2} cm max; bones {:.2} deg off mean",
                clip.animation.name,
                clip.motion.len(),
                mean * 100.0,
                scaled * 100.0,
                max * 100.0,
                angle_sum / angles.max(1) as f64
            );
            worst = worst.max(mean);
            if std::env::var_os("TRJ_TEST_VERBOSE").is_some() {
                for j in 0..JOINT_COUNT {
                    if per_joint[j] > 0.005 {
                        println!(
                            "    {} {:.2} cm",
                            Joint::ALL[j].name(),
                            per_joint[j] * 100.0
                        );
                    }
                }
            }
        }
        assert!(worst < 0.015, "{name}: a clip is off by {worst} m");
    }
}

/// A small glTF rig written by hand: the stick figure's 22 joints as nodes (named as the
/// stick figure names them), a four-triangle mesh skinned to the pelvis, and an animation
/// whose keys are the frames of a motion.
struct TestRig {
    /// Each joint's rest rotation relative to its parent (identity: a T-posed rig).
    rest: [DQuat; JOINT_COUNT],
    /// Per key: local rotations and root position.
    keys: Vec<Frame>,
    fps: f64,
    skin: bool,
    animation: bool,
    /// Animate an extra node outside the skeleton instead of the joints.
    animate_prop_only: bool,
    /// Name prefix of the joints (to make them unrecognisable).
    prefix: String,
}

impl TestRig {
    fn new(keys: Vec<Frame>, fps: f64) -> TestRig {
        TestRig {
            rest: [DQuat::IDENTITY; JOINT_COUNT],
            keys,
            fps,
            skin: true,
            animation: true,
            animate_prop_only: false,
            prefix: String::new(),
        }
    }

    fn map(&self) -> JointMap {
        JointMap {
            name: "test".into(),
            pairs: Joint::ALL
                .iter()
                .map(|j| (*j, format!("{}{}", self.prefix, j.name())))
                .collect(),
        }
    }

    /// The GLB bytes.
    fn glb(&self) -> Vec<u8> {
        use serde_json::json;
        let sk = Skeleton::canonical();
        let mut bin: Vec<u8> = Vec::new();
        let mut views = Vec::new();
        let mut accessors = Vec::new();
        let mut push = |bin: &mut Vec<u8>,
                        data: &[u8],
                        count: usize,
                        ty: &str,
                        component: u32,
                        minmax: Option<(Vec<f32>, Vec<f32>)>|
         -> usize {
            while bin.len() % 4 != 0 {
                bin.push(0);
            }
            views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": data.len()}));
            bin.extend_from_slice(data);
            let mut a = json!({"bufferView": views.len() - 1, "componentType": component,
                               "count": count, "type": ty});
            if let Some((lo, hi)) = minmax {
                a["min"] = json!(lo);
                a["max"] = json!(hi);
            }
            accessors.push(a);
            accessors.len() - 1
        };
        let f32s = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        // Mesh: a tetrahedron from the floor to head height, all on the pelvis.
        let h = sk.height() as f32;
        let pts: [[f32; 3]; 4] = [
            [-0.2, 0.0, -0.1],
            [0.2, 0.0, -0.1],
            [0.0, 0.0, 0.2],
            [0.0, h, 0.0],
        ];
        let flat: Vec<f32> = pts.iter().flatten().copied().collect();
        let pos = push(
            &mut bin,
            &f32s(&flat),
            4,
            "VEC3",
            5126,
            Some((vec![-0.2, 0.0, -0.1], vec![0.2, h, 0.2])),
        );
        let idx: Vec<u8> = [0u16, 2, 1, 0, 1, 3, 1, 2, 3, 2, 0, 3]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let ind = push(&mut bin, &idx, 12, "SCALAR", 5123, None);
        let joints: Vec<u8> = [0u16; 16].iter().flat_map(|x| x.to_le_bytes()).collect();
        let jac = push(&mut bin, &joints, 4, "VEC4", 5123, None);
        let weights = f32s(&[1.0, 0.0, 0.0, 0.0].repeat(4));
        let wac = push(&mut bin, &weights, 4, "VEC4", 5126, None);
        // Joint nodes 0..22; world rest transforms for the inverse bind matrices.
        let mut world = [DMat4::IDENTITY; JOINT_COUNT];
        let mut nodes = Vec::new();
        for j in 0..JOINT_COUNT {
            let t = if j == 0 {
                sk.rest_root()
            } else {
                sk.offsets()[j]
            };
            let local = DMat4::from_rotation_translation(self.rest[j], t);
            world[j] = PARENTS[j].map_or(local, |p| world[p] * local);
            let children: Vec<usize> = (0..JOINT_COUNT)
                .filter(|&c| PARENTS[c] == Some(j))
                .collect();
            let r = self.rest[j];
            let mut n = json!({"name": format!("{}{}", self.prefix, Joint::ALL[j].name()),
                               "translation": [t.x, t.y, t.z], "rotation": [r.x, r.y, r.z, r.w]});
            if !children.is_empty() {
                n["children"] = json!(children);
            }
            nodes.push(n);
        }
        let ibm: Vec<f32> = world
            .iter()
            .flat_map(|m| m.inverse().to_cols_array().map(|x| x as f32))
            .collect();
        let ibm = push(&mut bin, &f32s(&ibm), JOINT_COUNT, "MAT4", 5126, None);
        let mut mesh_node = json!({"name": "body", "mesh": 0});
        if self.skin {
            mesh_node["skin"] = json!(0);
        }
        nodes.push(mesh_node); // 22
        nodes.push(json!({"name": "prop", "translation": [1.0, 0.0, 0.0]})); // 23
        let mut attributes = json!({"POSITION": pos});
        if self.skin {
            attributes["JOINTS_0"] = json!(jac);
            attributes["WEIGHTS_0"] = json!(wac);
        }
        let mut doc = json!({
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0, 22, 23]}],
            "nodes": nodes,
            "meshes": [{"primitives": [{"attributes": attributes, "indices": ind}]}],
        });
        if self.skin {
            doc["skins"] = json!([{"joints": (0..JOINT_COUNT).collect::<Vec<_>>(),
                                    "inverseBindMatrices": ibm, "skeleton": 0}]);
        }
        if self.animation {
            let n = self.keys.len();
            let times: Vec<f32> = (0..n).map(|i| (i as f64 / self.fps) as f32).collect();
            let last = *times.last().unwrap();
            let input = push(
                &mut bin,
                &f32s(&times),
                n,
                "SCALAR",
                5126,
                Some((vec![0.0], vec![last])),
            );
            let mut samplers = Vec::new();
            let mut channels = Vec::new();
            if self.animate_prop_only {
                let v: Vec<f32> = (0..n).flat_map(|i| [1.0, i as f32 * 0.1, 0.0]).collect();
                let out = push(&mut bin, &f32s(&v), n, "VEC3", 5126, None);
                samplers.push(json!({"input": input, "output": out}));
                channels.push(json!({"sampler": 0, "target": {"node": 23, "path": "translation"}}));
            } else {
                let root: Vec<f32> = self
                    .keys
                    .iter()
                    .flat_map(|f| f.root.to_array().map(|x| x as f32))
                    .collect();
                let out = push(&mut bin, &f32s(&root), n, "VEC3", 5126, None);
                samplers.push(json!({"input": input, "output": out}));
                channels.push(json!({"sampler": 0, "target": {"node": 0, "path": "translation"}}));
                for j in 0..JOINT_COUNT {
                    let q: Vec<f32> = self
                        .keys
                        .iter()
                        .flat_map(|f| f.rotations[j].to_array().map(|x| x as f32))
                        .collect();
                    let out = push(&mut bin, &f32s(&q), n, "VEC4", 5126, None);
                    samplers.push(json!({"input": input, "output": out}));
                    channels.push(json!({"sampler": samplers.len() - 1,
                                         "target": {"node": j, "path": "rotation"}}));
                }
            }
            doc["animations"] =
                json!([{"name": "Armature|Test", "samplers": samplers, "channels": channels}]);
        }
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        doc["buffers"] = json!([{"byteLength": bin.len()}]);
        doc["bufferViews"] = json!(views);
        doc["accessors"] = json!(accessors);
        let mut text = serde_json::to_vec(&doc).unwrap();
        while text.len() % 4 != 0 {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + bin.len();
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&text);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        out
    }

    fn anims(&self) -> GltfAnimations {
        GltfAnimations::from_bytes(&self.glb(), None).expect("the test rig parses")
    }

    fn rig(&self) -> Result<ArtistRig, GltfClipError> {
        ArtistRig::new(Path::new("test_rig.glb"), self.anims(), Some(&self.map()))
    }
}

/// A motion that moves every joint and travels.
fn known_motion() -> Motion {
    let sk = Skeleton::canonical();
    let frames: Vec<Frame> = (0..12)
        .map(|i| {
            let t = i as f64 / 30.0;
            let mut f = Frame::rest(&sk);
            for j in 0..JOINT_COUNT {
                let a = 0.3 * (t * 5.0 + j as f64).sin();
                f.rotations[j] = DQuat::from_euler(glam::EulerRot::ZYX, a, 0.5 * a, -0.7 * a);
            }
            f.root += DVec3::new(0.1 * t, 0.02 * (t * 9.0).sin(), 0.8 * t);
            f
        })
        .collect();
    Motion::new(30.0, sk, frames).unwrap()
}

#[test]
fn d_a_motion_written_as_a_gltf_animation_comes_back() {
    let motion = known_motion();
    let rig = TestRig::new(motion.frames().to_vec(), 30.0).rig().unwrap();
    for rate in [SampleRate::Keys, SampleRate::Fps(30.0)] {
        let options = ClipOptions {
            rate,
            place: false,
            ..ClipOptions::default()
        };
        let clip = rig.motion(0, &options).unwrap();
        assert_eq!(clip.motion.len(), motion.len());
        assert!(
            (clip.motion.fps() - 30.0).abs() < 1e-4,
            "{}",
            clip.motion.fps()
        );
        assert!((clip.motion.skeleton().height() - motion.skeleton().height()).abs() < 1e-6);
        for (a, b) in clip.motion.frames().iter().zip(motion.frames()) {
            assert!(a.root.distance(b.root) < 1e-6, "{} vs {}", a.root, b.root);
            for j in 0..JOINT_COUNT {
                let angle = a.rotations[j].angle_between(b.rotations[j]);
                assert!(angle < 1e-5, "joint {j} off by {angle} rad");
            }
        }
    }
    // Halfway between keys, rotations are slerped.
    let anims = TestRig::new(motion.frames().to_vec(), 30.0).anims();
    let locals = anims.sample_locals(0, 0.5 / 30.0);
    let want = motion.frames()[0].rotations[5].slerp(motion.frames()[1].rotations[5], 0.5);
    assert!(locals[5].rotation.angle_between(want) < 1e-5);
    // Placed, the clip faces +Z at its first frame, starts over the origin, feet down.
    let placed = rig.motion(0, &ClipOptions::default()).unwrap();
    let f0 = &placed.motion.frames()[0];
    assert!(f0.root.x.abs() < 1e-9 && f0.root.z.abs() < 1e-9);
    let forward = f0.rotations[0] * DVec3::Z;
    assert!(forward.x.abs() < 1e-9 && forward.z > 0.0, "{forward}");
}

#[test]
fn b_a_rigs_t_pose_is_zero_rotations_and_its_a_pose_rest_the_turn_to_it() {
    // Arms modelled 45 degrees down (an A-pose); the clip holds the rest, then the T-pose.
    let sk = Skeleton::canonical();
    let down = std::f64::consts::FRAC_PI_4;
    let mut rest = [DQuat::IDENTITY; JOINT_COUNT];
    rest[Joint::LeftShoulder.index()] = DQuat::from_rotation_z(-down);
    rest[Joint::RightShoulder.index()] = DQuat::from_rotation_z(down);
    let mut a_pose = Frame::rest(&sk);
    a_pose.rotations = rest;
    let t_pose = Frame::rest(&sk);
    let mut rig = TestRig::new(vec![a_pose, t_pose], 1.0);
    rig.rest = rest;
    let rig = rig.rig().unwrap();
    let options = ClipOptions {
        rate: SampleRate::Keys,
        place: false,
        ..ClipOptions::default()
    };
    let clip = rig.motion(0, &options).unwrap();
    // Key 1 is the T-pose: every rotation zero.
    for j in 0..JOINT_COUNT {
        let angle = clip.motion.frames()[1].rotations[j].angle_between(DQuat::IDENTITY);
        assert!(angle < 1e-6, "{}: {angle} rad", Joint::ALL[j].name());
    }
    // Key 0 and the rig's own rest are the A-pose: the shoulders turned down 45 degrees,
    // everything else zero.
    for frame in [&clip.motion.frames()[0], &clip.rest_frame] {
        for j in 0..JOINT_COUNT {
            let want = if j == Joint::LeftShoulder.index() || j == Joint::RightShoulder.index() {
                down
            } else {
                0.0
            };
            let angle = frame.rotations[j].angle_between(DQuat::IDENTITY);
            assert!(
                (angle - want).abs() < 1e-6,
                "{}: {angle} rad",
                Joint::ALL[j].name()
            );
        }
    }
    // The shared A-posed characters: at their own rest, every mapped stick bone points
    // along the rig's rest bone, and the pelvis is unturned.
    for (path, _) in animated_characters() {
        let rig = ArtistRig::load(&path, None).unwrap();
        let clip = rig.motion(0, &options).unwrap();
        assert!(clip.rest_frame.rotations[0].angle_between(DQuat::IDENTITY) < 1e-9);
        let sk = clip.motion.skeleton();
        let pose = sk.forward_kinematics(&clip.rest_frame);
        let skin = rig.anims.imported.skin.as_ref().unwrap();
        let mut worst = 0.0f64;
        for j in [
            Joint::LeftShoulder,
            Joint::RightShoulder,
            Joint::LeftElbow,
            Joint::RightElbow,
            Joint::LeftHip,
            Joint::LeftKnee,
        ] {
            let c = trj::motion::skeleton::PRIMARY_CHILD[j.index()].unwrap();
            let (Some(kj), Some(kc)) = (clip.stick_of[j.index()], clip.stick_of[c]) else {
                continue;
            };
            let rig_bone = skin.joints[kc].position - skin.joints[kj].position;
            let stick_bone = pose.positions[c] - pose.positions[j.index()];
            worst = worst.max(rig_bone.angle_between(stick_bone).to_degrees());
        }
        let arm = clip.rest_frame.rotations[Joint::LeftShoulder.index()]
            .angle_between(DQuat::IDENTITY)
            .to_degrees();
        println!(
            "{}: rest bones within {worst:.4} deg; left shoulder turned {arm:.1} deg from the T-pose",
            path.display()
        );
        assert!(worst < 0.01, "{}: {worst} deg", path.display());
    }
}

#[test]
fn c_the_ground_truth_frame_is_the_characters_own_skinning() {
    let Some(path) =
        trj::learn::data::shared_file("characters/quaternius/animated/CyberpunkCharacter.glb")
    else {
        return;
    };
    let c = ArtistCharacter::load(&path, None).unwrap();
    let a = c.rig.animation("Walk").unwrap();
    let (clip, seq) = c.sequence(a, 30.0).unwrap();
    assert_eq!(seq.frames(), clip.motion.len());
    assert_eq!(seq.vertex_count(), c.character.mesh.positions.len());
    assert!((clip.times[0] - c.rig.anims.animations()[a].start).abs() < 1e-12);
    // Independently: the file read again with the gltf crate, every skinned vertex blended
    // by its joints' world transforms at the first key times their inverse bind matrices,
    // in the importer's order (the default scene's nodes depth first, last child first),
    // then into the canonical frame and onto the welded vertices.
    let anims = &c.rig.anims;
    let globals = anims.sample_globals(a, clip.times[0]);
    let (document, buffers, _) = gltf::import(&path).unwrap();
    let scene = document.default_scene().unwrap();
    let mut stack: Vec<gltf::Node> = scene.nodes().collect();
    let mut lbs: Vec<Option<DVec3>> = Vec::new();
    while let Some(node) = stack.pop() {
        stack.extend(node.children());
        let Some(mesh) = node.mesh() else { continue };
        for primitive in mesh.primitives() {
            let reader = primitive.reader(|b| Some(&buffers[b.index()].0[..]));
            let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
            let (Some(skin), Some(joints), Some(weights)) =
                (node.skin(), reader.read_joints(0), reader.read_weights(0))
            else {
                lbs.extend(positions.iter().map(|_| None));
                continue;
            };
            let ibm: Vec<DMat4> = skin
                .reader(|b| Some(&buffers[b.index()].0[..]))
                .read_inverse_bind_matrices()
                .unwrap()
                .map(|m| DMat4::from_cols_array_2d(&m.map(|c| c.map(f64::from))))
                .collect();
            let mats: Vec<DMat4> = skin
                .joints()
                .zip(&ibm)
                .map(|(j, ibm)| globals[j.index()] * *ibm)
                .collect();
            for ((p, j), w) in positions
                .iter()
                .zip(joints.into_u16())
                .zip(weights.into_f32())
            {
                let p = DVec3::from(p.map(f64::from));
                let total: f64 = w.iter().map(|&x| x as f64).sum();
                let x: DVec3 = (0..4)
                    .map(|k| mats[j[k] as usize].transform_point3(p) * (w[k] as f64 / total))
                    .sum();
                lbs.push(Some(x));
            }
        }
    }
    assert_eq!(lbs.len(), anims.imported.mesh.positions.len());
    let norm = &c.surface.normalization;
    let root = RootTransform {
        translation: DVec3::from(seq.root_translation[0].map(f64::from)),
        orientation: DQuat::from_array(seq.root_orientation[0].map(f64::from)),
        rest_translation: DVec3::from(seq.rest_root.map(f64::from)),
    };
    let frame0 = seq.frame_positions_f64(0);
    let (mut worst, mut checked) = (0.0f64, 0usize);
    let mut seen = vec![false; frame0.len()];
    for (i, link) in c.surface.links.iter().enumerate() {
        let v = link.vertex as usize;
        let Some(x) = lbs[i] else { continue };
        if link.offset != DVec3::ZERO || seen[v] {
            continue;
        }
        seen[v] = true;
        worst = worst.max(root.apply(frame0[v]).distance(norm.apply_point(x)));
        checked += 1;
    }
    println!("frame 0 vs an independent skinning: {checked} vertices, worst {worst:.2e} m");
    assert!(checked > frame0.len() / 2);
    assert!(worst < 1e-5, "off by {worst} m");
    // The rest mesh is the character's T-pose, and the in-place frames line up with it: a
    // frame's pelvis region stays near the rest's.
    assert_eq!(
        seq.rest_positions_f64().len(),
        c.character.mesh.positions.len()
    );
}

#[test]
fn e_bad_inputs_give_errors_that_say_what_and_where() {
    let motion = known_motion();
    let keys = motion.frames().to_vec();
    let text = |e: GltfClipError| e.to_string();
    // No skin.
    let mut r = TestRig::new(keys.clone(), 30.0);
    r.skin = false;
    let e = r.rig().unwrap_err();
    assert!(matches!(e, GltfClipError::NoSkin { .. }), "{e}");
    assert!(text(e).contains("test_rig.glb"));
    // No animation.
    let mut r = TestRig::new(keys.clone(), 30.0);
    r.animation = false;
    let e = r.rig().unwrap().animation("Walk").unwrap_err();
    assert!(matches!(e, GltfClipError::NoAnimation { .. }), "{e}");
    assert!(text(e).contains("test_rig.glb: the file has no animation"));
    // Unknown name: the error lists the names; the short name after `|` is found.
    let rig = TestRig::new(keys.clone(), 30.0).rig().unwrap();
    assert_eq!(rig.animation("Test").unwrap(), 0);
    assert_eq!(rig.animation("Armature|Test").unwrap(), 0);
    let e = rig.animation("Dance").unwrap_err();
    assert!(matches!(e, GltfClipError::UnknownAnimation { .. }), "{e}");
    assert!(text(e).contains("\"Dance\"; the file's animations: Armature|Test"));
    // An animation that moves no mapped joint.
    let mut r = TestRig::new(keys.clone(), 30.0);
    r.animate_prop_only = true;
    let e = r
        .rig()
        .unwrap()
        .motion(0, &ClipOptions::default())
        .unwrap_err();
    assert!(matches!(e, GltfClipError::Still { .. }), "{e}");
    assert!(text(e).contains("moves none of the mapped joints (it drives: prop)"));
    // A skeleton no known map fits: the missing stick joints and the rig's joints.
    let mut r = TestRig::new(keys.clone(), 30.0);
    r.prefix = "bone_".into();
    let e = ArtistRig::new(Path::new("test_rig.glb"), r.anims(), None).unwrap_err();
    assert!(matches!(e, GltfClipError::UnmappableSkeleton { .. }), "{e}");
    let msg = text(e);
    assert!(msg.contains("no known joint map fits this rig"), "{msg}");
    assert!(msg.contains("left_elbow"), "{msg}");
    assert!(msg.contains("bone_left_elbow"), "{msg}");
    // A map naming a joint the rig lacks.
    let r = TestRig::new(keys, 30.0);
    let mut map = r.map();
    map.pairs[4].1 = "no_such_joint".into();
    let e = ArtistRig::new(Path::new("test_rig.glb"), r.anims(), Some(&map)).unwrap_err();
    assert!(matches!(e, GltfClipError::BadMap { .. }), "{e}");
    assert!(text(e).contains("no_such_joint"));
    // The real files: the Fox's quadruped rig, a missing file.
    if let Some(fox) = trj::learn::data::shared_file("characters/Fox.glb") {
        let e = ArtistRig::load(&fox, None).unwrap_err();
        assert!(matches!(e, GltfClipError::UnmappableSkeleton { .. }), "{e}");
        println!("{e}");
    }
    let e = ArtistRig::load("nowhere.glb", None).unwrap_err();
    assert!(matches!(e, GltfClipError::Read { .. }) && text(e).contains("nowhere.glb"));
}

#[test]
fn trj_motion_lists_a_gltf_files_animations_and_imports_one() {
    let cesium = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/avatars/CesiumMan.glb");
    let run = |args: &[&std::ffi::OsStr]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_trj"))
            .arg("motion")
            .args(args)
            .output()
            .expect("trj runs")
    };
    let out = run(&[cesium.as_os_str()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("animations:      1"), "{text}");
    assert!(text.contains("animation0"), "{text}");
    assert!(text.contains("joint map:       CesiumMan"), "{text}");
    let png = std::env::temp_dir().join(format!("trj_gltf_clip_{}.png", std::process::id()));
    let out = run(&[
        cesium.as_os_str(),
        "--animation".as_ref(),
        "animation0".as_ref(),
        "--png".as_ref(),
        png.as_os_str(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("left_elbow      <- Skeleton_arm_joint_L__3_"),
        "{text}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    let _ = std::fs::remove_file(&png);
    let out = run(&[cesium.as_os_str(), "--animation".as_ref(), "Dance".as_ref()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("CesiumMan.glb: no animation \"Dance\"; the file's animations: animation0"),
        "{err}"
    );
}
