//! MakeHuman's body model: mixing, its rig turned to the T-pose, the naming families of
//! rigs, and bad input. Reads the shared data folder; skips with a message without it.

use glam::DVec3;
use std::path::{Path, PathBuf};
use trj::motion::JointMap;
use trj::motion::{Joint, Skeleton};
use trj::synth::makehuman::Target;
use trj::synth::{MacroParams, MakeHuman, SplitMix64};

fn makehuman_dir() -> Option<PathBuf> {
    trj::learn::data::shared_file("makehuman/base.obj").map(|p| p.parent().unwrap().to_path_buf())
}

fn target_path(root: &Path, stem: &str) -> PathBuf {
    root.join(format!("targets/macrodetails/{stem}.target.gz"))
}

#[test]
fn a_single_macro_target_at_weight_one_moves_exactly_its_vertices() {
    let Some(root) = makehuman_dir() else { return };
    let mh = MakeHuman::load(&root).unwrap();
    // A young Caucasian man of average muscle, weight, height and proportions: the only
    // macro targets of non-zero weight are `caucasian-male-young` and the empty
    // `universal-male-young-averagemuscle-averageweight`, each at weight one.
    let params = MacroParams {
        gender: 1.0,
        ethnic: [0.0, 0.0, 1.0],
        ..MacroParams::default()
    };
    let weights = mh.macro_weights(&params);
    let names: Vec<&str> = weights.iter().map(|(n, _)| *n).collect();
    assert_eq!(
        names,
        [
            "caucasian-male-young",
            "universal-male-young-averagemuscle-averageweight"
        ]
    );
    assert!(weights.iter().all(|(_, w)| (*w - 1.0).abs() < 1e-12));
    let target = Target::load(
        &target_path(&root, "caucasian-male-young"),
        mh.vertex_count(),
    )
    .unwrap();
    let base = mh.base_skin().positions;
    let mixed = mh.mix(&params).unwrap();
    let mut moved = vec![None; base.len()];
    for &(v, d) in &target.offsets {
        moved[v as usize] = Some(d);
    }
    assert!(target.offsets.len() > 10_000);
    for (v, (m, b)) in mixed.iter().zip(&base).enumerate() {
        let expected = *b + moved[v].unwrap_or(DVec3::ZERO);
        assert!((*m - expected).length() < 1e-12, "vertex {v}");
    }
}

#[test]
fn macro_weights_of_each_combination_sum_to_one() {
    let Some(root) = makehuman_dir() else { return };
    let mh = MakeHuman::load(&root).unwrap();
    let mut rng = SplitMix64::new(7);
    for k in 0..50 {
        let mut params = MacroParams::sample(&mut rng);
        // Children and babies too: the age levels interpolate over the whole range.
        params.age = k as f64 / 49.0;
        let weights = mh.macro_weights(&params);
        let sum_of = |keep: &dyn Fn(&str) -> bool| -> f64 {
            weights
                .iter()
                .filter(|(n, _)| keep(n))
                .map(|(_, w)| w)
                .sum()
        };
        // Ethnic x gender x age, and gender x age x muscle x weight, are partitions of one.
        let ethnic = sum_of(&|n| {
            ["african", "asian", "caucasian"]
                .iter()
                .any(|e| n.starts_with(e))
        });
        let universal = sum_of(&|n| n.starts_with("universal"));
        assert!((ethnic - 1.0).abs() < 1e-9, "{params:?}: ethnic {ethnic}");
        assert!(
            (universal - 1.0).abs() < 1e-9,
            "{params:?}: universal {universal}"
        );
        // Height: the max and min levels together weigh |2h - 1|.
        let height = sum_of(&|n| n.ends_with("height"));
        assert!((height - (2.0 * params.height - 1.0).abs()).abs() < 1e-9);
    }
}

#[test]
fn a_makehuman_body_is_t_posed_through_its_rig_and_keeps_its_height() {
    let Some(root) = makehuman_dir() else { return };
    let mh = MakeHuman::load(&root).unwrap();
    let resolution = mh.resolution(3000).unwrap();
    assert!(resolution.triangles.len() <= 3000 && resolution.triangles.len() > 2500);
    let short = MacroParams {
        height: 0.25,
        gender: 0.0,
        ..MacroParams::default()
    };
    let tall = MacroParams {
        height: 0.75,
        gender: 1.0,
        ..MacroParams::default()
    };
    let a = mh.body("short", &short, &resolution).unwrap();
    let b = mh.body("tall", &tall, &resolution).unwrap();
    // One vertex subset, so one connectivity for every body.
    assert_eq!(a.character.mesh.triangles, b.character.mesh.triangles);
    let (ha, hb) = (a.character.height, b.character.height);
    assert!(
        (1.35..1.65).contains(&ha) && (1.8..2.2).contains(&hb),
        "{ha} {hb}"
    );
    // Outward triangles: a positive enclosed volume.
    let volume: f64 = b
        .character
        .mesh
        .triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| b.character.mesh.positions[v as usize]);
            p[0].dot(p[1].cross(p[2])) / 6.0
        })
        .sum();
    assert!(volume > 0.03, "volume {volume}");
    // Every mapped bone points the way the stick figure's T-pose points it (the modelled
    // arms are about 50 degrees below the horizontal).
    let stick = Skeleton::with_height(hb).unwrap().rest_positions();
    let heads: Vec<DVec3> = b.character.rig.bones.iter().map(|bone| bone.head).collect();
    for (from, to) in [
        (Joint::LeftShoulder, Joint::LeftElbow),
        (Joint::LeftElbow, Joint::LeftWrist),
        (Joint::RightShoulder, Joint::RightElbow),
        (Joint::RightElbow, Joint::RightWrist),
        (Joint::LeftHip, Joint::LeftKnee),
        (Joint::RightKnee, Joint::RightAnkle),
        (Joint::Spine3, Joint::Neck),
    ] {
        let (f, t) = (from.index(), to.index());
        let got = (heads[t] - heads[f]).normalize();
        let want = (stick[t] - stick[f]).normalize();
        let degrees = got.angle_between(want).to_degrees();
        assert!(
            degrees < 0.5,
            "{} -> {}: {degrees} degrees",
            from.name(),
            to.name()
        );
    }
    // Hands out at the sides, not down.
    let wrist = heads[Joint::LeftWrist.index()];
    let shoulder = heads[Joint::LeftShoulder.index()];
    assert!((wrist.y - shoulder.y).abs() < 0.03 && wrist.x - shoulder.x > 0.4);
    // The soft tissue: the belly soft, the head rigid.
    let s = &b.softness;
    let top = b
        .character
        .mesh
        .positions
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.y.total_cmp(&y.1.y))
        .unwrap()
        .0;
    assert!(s[top] < 0.05 && s.iter().cloned().fold(0.0, f64::max) > 0.8);
}

#[test]
fn each_naming_family_is_detected_on_a_real_rig_and_others_refused() {
    let Some(root) = makehuman_dir() else { return };
    let names_of = |rig: &str| -> Vec<String> {
        let text = std::fs::read_to_string(root.join(format!("rigs/rig.{rig}.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v.as_object().unwrap().keys().cloned().collect()
    };
    let detect = |names: &[String]| {
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        JointMap::detect_names(&names)
    };
    assert_eq!(
        detect(&names_of("cmu_mb")).unwrap().name,
        "CMU MotionBuilder"
    );
    assert_eq!(
        detect(&names_of("game_engine")).unwrap().name,
        "game engine (Unreal)"
    );
    // Mixamo's names, from a real capture that uses them (with and without the prefix).
    if let Some(bvh) = trj::learn::data::shared_file("mocap/dance/rokoko_jesse_dance.bvh") {
        let bvh = trj::motion::bvh::Bvh::from_file(bvh).unwrap();
        let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
        let map = detect(&names).unwrap();
        assert_eq!(map.name, "Mixamo");
        let prefixed: Vec<String> = names.iter().map(|n| format!("mixamorig:{n}")).collect();
        let map = detect(&prefixed).unwrap();
        assert!(map.pairs.iter().all(|(_, n)| n.starts_with("mixamorig:")));
    }
    if let Some(cesium) = trj::learn::data::shared_file("characters/CesiumMan.glb") {
        let imported = trj::mesh::load(cesium).unwrap();
        let map = JointMap::detect(imported.skin.as_ref().unwrap()).unwrap();
        assert_eq!(map.name, "CesiumMan");
    }
    // A quadruped: refused, naming the stick joints the closest map misses and the rig's
    // own joints.
    if let Some(fox) = trj::learn::data::shared_file("characters/Fox.glb") {
        let imported = trj::mesh::load(fox).unwrap();
        let skin = imported.skin.as_ref().unwrap();
        let names: Vec<String> = skin.joints.iter().map(|j| j.name.clone()).collect();
        let e = detect(&names).unwrap_err();
        assert!(
            e.contains("finds no joint for") && e.contains("left_elbow"),
            "{e}"
        );
        assert!(e.contains(&names[1]), "{e}");
    }
}

/// A copy of the MakeHuman folder (links to its files) with one file replaced.
fn folder_with(root: &Path, replaced: &str, text: &str) -> tempdir::Dir {
    let dir = tempdir::Dir::new();
    for entry in [
        "base.obj",
        "targets",
        "rigs/rig.cmu_mb.json",
        "rigs/weights.cmu_mb.json",
    ] {
        let to = dir.path.join(entry);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        if entry == replaced {
            std::fs::write(&to, text).unwrap();
        } else {
            std::os::unix::fs::symlink(root.join(entry), &to).unwrap();
        }
    }
    dir
}

mod tempdir {
    /// A folder removed when dropped.
    pub struct Dir {
        pub path: std::path::PathBuf,
    }
    impl Dir {
        pub fn new() -> Dir {
            use std::sync::atomic::{AtomicUsize, Ordering};
            static N: AtomicUsize = AtomicUsize::new(0);
            let path = std::env::temp_dir().join(format!(
                "trj-makehuman-{}-{}",
                std::process::id(),
                N.fetch_add(1, Ordering::Relaxed)
            ));
            std::fs::create_dir_all(&path).unwrap();
            Dir { path }
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

#[test]
fn bad_weights_and_targets_are_refused_naming_the_file() {
    let Some(root) = makehuman_dir() else { return };
    for (weights, says) in [
        (r#"{"weights": {"Hips": [[0, -0.5]]}}"#, "weight -0.5"),
        (
            r#"{"weights": {"Hips": [[0, NaN]]}}"#,
            "weights.cmu_mb.json",
        ),
        (r#"{"weights": {"Hips": [[99999, 1.0]]}}"#, "vertex 99999"),
        (
            r#"{"weights": {"Tail": [[0, 1.0]]}}"#,
            "\"Tail\", which the rig lacks",
        ),
        (r#"{"weights": {"Hips": [[0, 0.2]]}}"#, "sum to 0.2"),
    ] {
        let dir = folder_with(&root, "rigs/weights.cmu_mb.json", weights);
        let e = MakeHuman::load(&dir.path).unwrap_err().to_string();
        assert!(e.contains("weights.cmu_mb.json") && e.contains(says), "{e}");
    }
    // Weights that leave a skin vertex without any: refused when a body is made.
    let dir = folder_with(
        &root,
        "rigs/weights.cmu_mb.json",
        r#"{"weights": {"Hips": [[0, 1.0]]}}"#,
    );
    let mh = MakeHuman::load(&dir.path).unwrap();
    let resolution = mh.resolution(2000).unwrap();
    let e = mh
        .body("b", &MacroParams::default(), &resolution)
        .unwrap_err();
    assert!(e.to_string().contains("has no weights"), "{e}");
    // A target naming a vertex the mesh lacks, or a malformed line.
    let e = Target::parse("0 0.1 0.2 0.3\n20000 0 0 0\n", 19_158).unwrap_err();
    assert!(e.contains("line 2") && e.contains("vertex 20000"), "{e}");
    let e = Target::parse("0 0.1 zero 0.3\n", 19_158).unwrap_err();
    assert!(e.contains("line 1"), "{e}");
    let e = Target::load(Path::new("no/such.target.gz"), 10).unwrap_err();
    assert!(e.to_string().contains("no/such.target.gz"), "{e}");
    // A rig whose bone names a helper cube the mesh lacks.
    let rig =
        r#"{"Hips": {"parent": "", "head": {"strategy": "CUBE", "cube_name": "joint-nowhere"}}}"#;
    let dir = folder_with(&root, "rigs/rig.cmu_mb.json", rig);
    let e = MakeHuman::load(&dir.path).unwrap_err().to_string();
    assert!(
        e.contains("rig.cmu_mb.json") && e.contains("joint-nowhere"),
        "{e}"
    );
    // Parameters out of range.
    let mh = MakeHuman::load(&root).unwrap();
    let e = mh
        .mix(&MacroParams {
            weight: 1.5,
            ..MacroParams::default()
        })
        .unwrap_err();
    assert!(e.to_string().contains("weight"), "{e}");
}
