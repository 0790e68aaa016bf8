//! Sequences and the dataset: deterministic for a seed, root motion kept apart, the file
//! format round-trips and rejects damage, Jacobians integrate back through the Poisson
//! solve, and the dataset's splits hold out bodies and clips.

use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};
use trj::motion::features::{self, RotationEncoding};
use trj::motion::skeleton::{JOINT_COUNT, Joint};
use trj::motion::{Frame, Motion, Skeleton};
use trj::synth::dataset::{self, Dataset, DatasetOptions, Split};
use trj::synth::sequence::{SequenceIds, SequenceOptions};
use trj::synth::{Body, BodyOptions, Sequence, SplitMix64, SynthError, Variant};

/// The artist-rigged character that ships with the demo.
fn cesium_man() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/avatars/CesiumMan.glb")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trj_synth_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A procedural motion: walking forward with swinging arms, bending knees and a turn.
fn procedural(frames: usize) -> Motion {
    let skeleton = Skeleton::canonical();
    let rest = Frame::rest(&skeleton);
    let frames = (0..frames)
        .map(|t| {
            let s = t as f64 / 30.0;
            let mut f = rest;
            f.root += DVec3::new(0.1 * s, 0.04 * (6.0 * s).sin(), 1.2 * s);
            f.rotations[0] = DQuat::from_rotation_y(0.4 * s);
            let swing = 0.7 * (4.0 * s).sin();
            f.rotations[Joint::LeftShoulder as usize] = DQuat::from_rotation_z(-1.1 + swing);
            f.rotations[Joint::RightShoulder as usize] = DQuat::from_rotation_z(1.1 + swing);
            f.rotations[Joint::LeftKnee as usize] =
                DQuat::from_rotation_x(0.6 * (1.0 - (4.0 * s).cos()));
            f.rotations[Joint::LeftHip as usize] = DQuat::from_rotation_x(-0.5 * swing);
            f.rotations[Joint::Spine2 as usize] = DQuat::from_rotation_y(0.3 * swing);
            f
        })
        .collect();
    Motion::new(30.0, skeleton, frames).unwrap()
}

fn body(seed: u64, variant: Variant) -> Body {
    let plan = &dataset::plan_bodies(seed, 1, 0).unwrap()[0];
    Body::generate(&BodyOptions {
        beta: plan.beta,
        variant,
        faces: 700,
    })
    .unwrap()
}

fn ids() -> SequenceIds {
    SequenceIds {
        body: "body_000".into(),
        clip: "procedural".into(),
        category: "walk".into(),
        split: "train".into(),
    }
}

fn simulate(body: &Body, motion: &Motion) -> Sequence {
    Sequence::simulate(body, motion, ids(), &SequenceOptions::default()).unwrap()
}

#[test]
fn ground_truth_is_deterministic_for_a_seed() {
    let motion = procedural(60);
    let a = simulate(&body(11, Variant::Human), &motion);
    let b = simulate(&body(11, Variant::Human), &motion);
    assert_eq!(a, b);
    let dir = temp_dir("determinism");
    a.save(&dir.join("a.safetensors")).unwrap();
    b.save(&dir.join("b.safetensors")).unwrap();
    assert_eq!(
        std::fs::read(dir.join("a.safetensors")).unwrap(),
        std::fs::read(dir.join("b.safetensors")).unwrap()
    );
    let c = simulate(&body(12, Variant::Human), &motion);
    assert_ne!(
        a.rest_positions, c.rest_positions,
        "another seed, another body"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn root_motion_is_kept_apart_and_the_world_is_recovered() {
    let b = body(13, Variant::Tail);
    let motion = procedural(45);
    let seq = simulate(&b, &motion);
    let rest_root = b.rig.rest_root();
    let plain = Sequence::simulate(
        &b,
        &motion,
        ids(),
        &SequenceOptions {
            soft_tissue: false,
            ..SequenceOptions::default()
        },
    )
    .unwrap();
    for t in 0..seq.frames() {
        // In place: the pelvis never leaves its rest position.
        let pelvis = seq.frame_joints(t)[0];
        let p = DVec3::new(pelvis[0] as f64, pelvis[1] as f64, pelvis[2] as f64);
        assert!(p.distance(rest_root) < 1e-6, "frame {t}: pelvis at {p}");
        // The world is the root transform of the in-place body; with plain skinning the
        // pelvis-driven vertices follow the root rigidly.
        let root = seq.root_transform(t);
        let world = plain.world_positions(t);
        let expected_root = rest_root
            + (motion.frames()[t].root - motion.skeleton().rest_root())
                * (rest_root.y / motion.skeleton().rest_root().y);
        assert!(root.translation.distance(expected_root) < 1e-5);
        let dominant = b.weights.dominant();
        for (v, x) in world.iter().enumerate() {
            if b.weights.weight(v, Joint::Pelvis as usize) > 0.999 && dominant[v] == 0 {
                let r = b.mesh.positions[v];
                let expected = root.orientation * (r - rest_root) + root.translation;
                assert!(x.distance(expected) < 1e-5, "frame {t} vertex {v}");
            }
        }
    }
    assert_eq!(seq.pose_features.len(), seq.frames() * 63);
    assert_eq!(seq.joint_rotations.len(), seq.frames() * JOINT_COUNT);
    // The stored rotations give back the motion's frames, so any encoding of M_t can be
    // computed from a dataset written with Euler features.
    for t in 0..seq.frames() {
        let f = seq.motion_frame(t).unwrap();
        for (a, b) in f.rotations.iter().zip(&motion.frames()[t].rotations) {
            assert!(a.angle_between(*b) < 1e-5);
        }
        let euler = features::pose_features(&f, RotationEncoding::Euler);
        for (a, b) in euler.iter().zip(seq.frame_features(t)) {
            assert!((a - b).abs() < 1e-4, "frame {t}: {a} vs {b}");
        }
    }
    assert!(seq.motion_frame(seq.frames()).is_none());
}

#[test]
fn jacobians_integrate_back_to_the_ground_truth() {
    for variant in [Variant::Human, Variant::FourArms] {
        let b = body(14, variant);
        let seq = simulate(&b, &procedural(40));
        let frames: Vec<usize> = (0..seq.frames()).step_by(7).collect();
        let error = seq.poisson_error(&frames).unwrap();
        assert!(
            error < 1e-5,
            "{variant:?}: Poisson round trip off by {error} m"
        );
        // The Jacobians are those of the stored positions, and at a moving frame they are
        // not the rest frames.
        let op = seq.jacobian_operator();
        let j = seq.jacobians(20);
        assert_eq!(j.len(), seq.face_count());
        let moved = j
            .iter()
            .zip(op.rest())
            .map(|(a, b)| (*a - *b).to_cols_array().iter().map(|x| x * x).sum::<f64>())
            .fold(0.0, f64::max);
        assert!(moved > 0.1);
        assert!(seq.poisson_error(&[seq.frames()]).is_err());
    }
}

#[test]
fn the_file_round_trips_and_damage_is_a_typed_error() {
    let seq = simulate(&body(15, Variant::Human), &procedural(20));
    let dir = temp_dir("roundtrip");
    let path = dir.join("s.safetensors");
    seq.save(&path).unwrap();
    let back = Sequence::load(&path).unwrap();
    assert!(back.max_soft_offset.is_nan());
    assert!(back.max_swing.is_nan());
    let mut expected = seq.clone();
    expected.max_soft_offset = back.max_soft_offset;
    expected.max_swing = back.max_swing;
    assert_eq!(format!("{back:?}"), format!("{expected:?}"));

    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(
        Sequence::load(&cut),
        Err(SynthError::Format { .. })
    ));
    std::fs::write(&cut, b"not a tensor file").unwrap();
    assert!(matches!(
        Sequence::load(&cut),
        Err(SynthError::Format { .. })
    ));
    assert!(matches!(
        Sequence::load(&dir.join("missing.safetensors")),
        Err(SynthError::Io { .. })
    ));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_dynamics_dataset_gives_every_human_a_swinging_tail_and_a_split_of_its_own() {
    let root = temp_dir("dynamics");
    let clips = root.join("clips");
    if !copy_clips(
        &clips,
        &["run/cmu_09_01_run_mb.bvh", "run/cmu_09_05_run_mb.bvh"],
    ) {
        return;
    }
    let options = |out: &str, dynamics| DatasetOptions {
        clips: clips.clone(),
        out: root.join(out),
        bodies: 3,
        variants: 0,
        seed: 5,
        faces: 600,
        max_clip_seconds: 3.0,
        check_frames: 2,
        dynamics,
        ..DatasetOptions::default()
    };
    let params = trj::synth::dangle::DangleParams::default();
    let manifest = dataset::build(&options("swing", Some(params))).unwrap();
    let splits: Vec<(Split, Variant)> = manifest
        .bodies
        .iter()
        .map(|b| (b.split, b.variant))
        .collect();
    assert_eq!(
        splits,
        [
            (Split::Train, Variant::Tail),
            (Split::Train, Variant::Tail),
            (Split::TestDynamics, Variant::Tail)
        ]
    );
    assert_eq!(manifest.dynamics, Some(params));
    // Every sequence swings (the clips run), within the saturated turn's reach.
    for s in &manifest.sequences {
        let swing = s.max_swing.unwrap();
        assert!(swing > 0.01 && swing < 2.0, "{}: {swing}", s.file);
    }
    let opened = Dataset::open(root.join("swing")).unwrap();
    let entry = opened.sequences(Split::TestDynamics).next().unwrap();
    let seq = opened.load(entry).unwrap();
    assert_eq!(seq.ids.split, "test_dynamics");
    assert_eq!(seq.dynamic.len(), seq.vertex_count());
    assert!(seq.dynamic.iter().any(|&w| w > 0.9));
    // Without the option nothing of it is written: no tails, no field in the manifest.
    let plain = dataset::build(&options("plain", None)).unwrap();
    assert!(plain.bodies.iter().all(|b| b.variant == Variant::Human));
    let text = std::fs::read_to_string(root.join("plain/manifest.json")).unwrap();
    assert!(!text.contains("dynamics") && !text.contains("max_swing"));
    let _ = std::fs::remove_dir_all(root);
}

/// Two builds of one dataset hold the same bytes: the manifest and every sequence file.
fn assert_same_bytes(a: &Path, b: &Path, manifest: &dataset::Manifest) {
    let read = |dir: &Path, file: &str| std::fs::read(dir.join(file)).unwrap();
    assert_eq!(read(a, "manifest.json"), read(b, "manifest.json"));
    for s in &manifest.sequences {
        assert_eq!(read(a, &s.file), read(b, &s.file), "{}", s.file);
    }
}

/// Copies shared clips into a clip folder; false (skip) when one is missing.
fn copy_clips(dir: &Path, clips: &[&str]) -> bool {
    for c in clips {
        let Some(src) = trj::learn::data::shared_file(&format!("mocap/{c}")) else {
            return false;
        };
        let dst = dir.join(c);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::copy(&src, &dst).unwrap();
    }
    true
}

#[test]
fn the_dataset_is_deterministic_and_holds_out_bodies_and_clips() {
    let root = temp_dir("dataset");
    let clips = root.join("clips");
    if !copy_clips(
        &clips,
        &[
            "run/cmu_09_01_run_mb.bvh",
            "run/cmu_09_05_run_mb.bvh",
            "jumping_jacks/cmu_jumping_jacks_max30.bvh",
        ],
    ) {
        return;
    }
    let options = |out: &str| DatasetOptions {
        clips: clips.clone(),
        out: root.join(out),
        bodies: 3,
        variants: 1,
        seed: 5,
        faces: 600,
        max_clip_seconds: 4.0,
        check_frames: 2,
        ..DatasetOptions::default()
    };
    let manifest = dataset::build(&options("a")).unwrap();
    // Bodies: one training human, one held-out human, one variant.
    let splits: Vec<Split> = manifest.bodies.iter().map(|b| b.split).collect();
    assert_eq!(splits, [Split::Train, Split::Test, Split::TestVariant]);
    assert_ne!(manifest.bodies[2].variant, Variant::Human);
    // Clips: every category has training and held-out clips, never the same ones.
    for category in ["run", "jumping_jacks"] {
        let of = |split: Split| -> Vec<&str> {
            manifest
                .clips
                .iter()
                .filter(|c| c.category == category && c.split == split)
                .map(|c| c.id.as_str())
                .collect()
        };
        let (train, test) = (of(Split::Train), of(Split::Test));
        assert!(!train.is_empty() && !test.is_empty(), "{category}");
        assert!(train.iter().all(|c| !test.contains(c)));
    }
    // Sequences: held-out bodies only see held-out clips.
    let clip_split = |id: &str| manifest.clips.iter().find(|c| c.id == id).unwrap().split;
    for s in &manifest.sequences {
        let expected = if s.split == Split::Train {
            Split::Train
        } else {
            Split::Test
        };
        assert_eq!(clip_split(&s.clip), expected, "{}", s.file);
        assert!(s.poisson_error < 1e-5, "{}: {}", s.file, s.poisson_error);
    }
    assert_eq!(
        manifest.splits.values().sum::<usize>(),
        manifest.sequences.len()
    );
    assert_eq!(manifest.splits.len(), 3);

    let opened = Dataset::open(root.join("a")).unwrap();
    // (JSON keeps floats to within an ulp, so compare what does not round.)
    assert_eq!(opened.manifest.sequences.len(), manifest.sequences.len());
    assert_eq!(opened.manifest.clips, manifest.clips);
    let entry = opened.sequences(Split::TestVariant).next().unwrap();
    let seq = opened.load(entry).unwrap();
    assert_eq!(seq.frames(), entry.frames);
    assert_eq!(seq.vertex_count(), entry.vertices);
    assert_eq!(seq.ids.split, "test_variant");

    // Same seed, same bytes; adding an artist-rigged character changes nothing else and
    // gives it the held-out clips.
    let mut with_rigged = options("b");
    with_rigged.rigged = vec![cesium_man()];
    let again = dataset::build(&with_rigged).unwrap();
    let (rigged, others): (Vec<_>, Vec<_>) = again
        .sequences
        .iter()
        .cloned()
        .partition(|s| s.split == Split::TestRigged);
    assert_eq!(others, manifest.sequences);
    assert_eq!(again.bodies, manifest.bodies);
    assert_eq!(again.characters.len(), 1);
    assert_eq!(again.characters[0].id, "rigged_cesiumman");
    let held_out = manifest
        .clips
        .iter()
        .filter(|c| c.split == Split::Test)
        .count();
    assert_eq!(rigged.len(), held_out);
    for s in &rigged {
        assert_eq!(clip_split(&s.clip), Split::Test);
        assert_eq!(s.body, "rigged_cesiumman");
        assert!(s.poisson_error < 1e-5, "{}: {}", s.file, s.poisson_error);
    }
    let seq = Dataset::open(root.join("b"))
        .unwrap()
        .load(&rigged[0])
        .unwrap();
    assert_eq!(seq.ids.split, "test_rigged");
    assert_eq!(seq.variant, "rigged");
    let again = dataset::build(&options("b")).unwrap();
    assert_eq!(again, manifest);
    assert_same_bytes(&root.join("a"), &root.join("b"), &manifest);
    // Mirroring adds every training clip reflected, only for training bodies, and leaves
    // every other sequence as it was.
    let mut mirrored = options("m");
    mirrored.mirror = true;
    let with_mirrors = dataset::build(&mirrored).unwrap();
    assert!(with_mirrors.mirror && !manifest.mirror);
    let (copies, originals): (Vec<_>, Vec<_>) =
        with_mirrors.clips.iter().cloned().partition(|c| c.mirrored);
    assert_eq!(originals, manifest.clips);
    let training: Vec<_> = manifest
        .clips
        .iter()
        .filter(|c| c.split == Split::Train)
        .collect();
    assert_eq!(copies.len(), training.len());
    for (copy, source) in copies.iter().zip(&training) {
        assert_eq!(copy.id, format!("{}_mirrored", source.id));
        assert_eq!(copy.split, Split::Train);
        assert_eq!(
            (copy.frames, copy.start_frame, &copy.source),
            (source.frames, source.start_frame, &source.source)
        );
    }
    let (reflected, unreflected): (Vec<_>, Vec<_>) = with_mirrors
        .sequences
        .iter()
        .cloned()
        .partition(|s| s.clip.ends_with("_mirrored"));
    assert_eq!(unreflected, manifest.sequences);
    let training_bodies = manifest
        .bodies
        .iter()
        .filter(|b| b.split == Split::Train)
        .count();
    assert_eq!(reflected.len(), training_bodies * training.len());
    // The stick figure of a mirrored sequence is the original's reflected through x = 0,
    // left and right swapped (the body's rig is symmetric).
    let opened = Dataset::open(root.join("m")).unwrap();
    let copy = opened.load(&reflected[0]).unwrap();
    let source_clip = reflected[0].clip.trim_end_matches("_mirrored");
    let source = with_mirrors
        .sequences
        .iter()
        .find(|s| s.body == reflected[0].body && s.clip == source_clip)
        .unwrap();
    let source = opened.load(source).unwrap();
    assert_eq!(copy.frames(), source.frames());
    let mut worst = 0.0f32;
    for t in 0..copy.frames() {
        for j in 0..JOINT_COUNT {
            let a = copy.frame_joints(t)[j];
            let b = source.frame_joints(t)[trj::motion::skeleton::MIRROR[j]];
            worst = worst
                .max((a[0] + b[0]).abs())
                .max((a[1] - b[1]).abs())
                .max((a[2] - b[2]).abs());
        }
    }
    assert!(worst < 1e-4, "mirrored joints off by {worst} m");
    assert!(
        source.frame_joints(source.frames() / 2)[Joint::LeftWrist.index()][0].abs() > 0.05,
        "the test needs a joint off the midline"
    );

    // Pose noise turns the joints of the training sequences and leaves the held-out
    // sequences, the clips and every root as they were.
    let mut noisy = options("n");
    noisy.pose_noise_degrees = 8.0;
    let with_noise = dataset::build(&noisy).unwrap();
    assert_eq!(with_noise.pose_noise_degrees, 8.0);
    assert_eq!(manifest.pose_noise_degrees, 0.0);
    assert_eq!(with_noise.clips, manifest.clips);
    for s in &manifest.sequences {
        let file = |dir: &str| std::fs::read(root.join(dir).join(&s.file)).unwrap();
        assert_eq!(
            file("a") == file("n"),
            s.split != Split::Train,
            "{}",
            s.file
        );
    }
    let entry = manifest
        .sequences
        .iter()
        .find(|s| s.split == Split::Train)
        .unwrap();
    let clean = Dataset::open(root.join("a")).unwrap().load(entry).unwrap();
    let turned = Dataset::open(root.join("n")).unwrap().load(entry).unwrap();
    let mut angles = vec![];
    for t in 0..clean.frames() {
        let (a, b) = (
            clean.motion_frame(t).unwrap(),
            turned.motion_frame(t).unwrap(),
        );
        assert!(
            (a.root - b.root).length() < 1e-6,
            "frame {t}: the root's path is kept"
        );
        assert!(a.rotations[0].abs_diff_eq(b.rotations[0], 1e-9));
        angles.extend((1..JOINT_COUNT).map(|j| a.rotations[j].angle_between(b.rotations[j])));
    }
    // Three axes of 8 degrees each: about 8 * sqrt(3) = 13.9 degrees rms.
    let rms = (angles.iter().map(|a| a * a).sum::<f64>() / angles.len() as f64).sqrt();
    assert!(
        (8f64..20.0).contains(&rms.to_degrees()),
        "{}",
        rms.to_degrees()
    );

    // Bad options are errors, not panics.
    let mut bad = options("n");
    bad.pose_noise_degrees = f64::NAN;
    let err = dataset::build(&bad).unwrap_err();
    assert!(err.to_string().contains("pose noise"), "{err}");
    let mut bad = options("c");
    bad.soft.soft_hz = 500.0;
    let err = dataset::build(&bad).unwrap_err();
    assert!(err.to_string().contains("soft_hz"), "{err}");
    let mut bad = options("c");
    bad.faces = 0;
    assert!(matches!(
        dataset::build(&bad),
        Err(SynthError::InvalidFaces(0))
    ));
    let mut bad = options("c");
    bad.clips = root.join("nowhere");
    assert!(dataset::build(&bad).is_err());
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn perturbed_joints_turn_smoothly_by_the_asked_spread_and_keep_the_root() {
    let skeleton = Skeleton::default();
    let frames: Vec<Frame> = (0..900)
        .map(|t| Frame {
            root: DVec3::new(0.01 * t as f64, 1.0, 0.0),
            rotations: std::array::from_fn(|j| DQuat::from_rotation_y(0.1 * j as f64)),
        })
        .collect();
    let motion = Motion::new(30.0, skeleton, frames).unwrap();
    let mut rng = SplitMix64::new(11);
    let same = dataset::perturb_joints(&motion, 0.0, &mut rng).unwrap();
    assert_eq!(same.frames(), motion.frames(), "0 degrees: as captured");

    let sigma = 6f64.to_radians();
    let turned = dataset::perturb_joints(&motion, 6.0, &mut rng).unwrap();
    let offset = |t: usize, j: usize| {
        (motion.frames()[t].rotations[j].inverse() * turned.frames()[t].rotations[j])
            .to_scaled_axis()
    };
    let (mut sum_sq, mut count, mut fastest) = (0.0, 0, 0.0f64);
    for t in 0..motion.len() {
        let (a, b) = (motion.frames()[t], turned.frames()[t]);
        assert_eq!(a.root, b.root);
        assert!(a.rotations[0].abs_diff_eq(b.rotations[0], 1e-12));
        for j in 1..JOINT_COUNT {
            let v = offset(t, j);
            sum_sq += v.length_squared();
            count += 3;
            if t > 0 {
                fastest = fastest.max((v - offset(t - 1, j)).length());
            }
        }
    }
    // Each axis' offset has the standard deviation sigma over time and joints (63 draws,
    // so within a fifth).
    let spread = (sum_sq / count as f64).sqrt();
    assert!(
        (0.8 * sigma..1.2 * sigma).contains(&spread),
        "{} degrees",
        spread.to_degrees()
    );
    // Sines of periods of at least 1.5 s: a frame moves an offset by a fraction of sigma
    // (a fresh draw every frame would move it by about 2.4 sigma).
    assert!(
        fastest > 0.0 && fastest < 0.5 * sigma,
        "{}",
        fastest / sigma
    );

    for bad in [f64::NAN, -1.0, 90.0] {
        assert!(
            dataset::perturb_joints(&motion, bad, &mut rng).is_err(),
            "{bad}"
        );
    }
}

#[test]
fn mending_the_pops_changes_only_the_glitched_frames_on() {
    // Of the shared clips only 05_20 (MotionBuilder) pops: its left thigh at frame 169.
    let root = temp_dir("pops");
    let clips = root.join("clips");
    if !copy_clips(
        &clips,
        &[
            "dance/cmu_05_20_modern_dance_mb.bvh",
            "dance/cmu_05_02_modern_dance_mb.bvh",
        ],
    ) {
        eprintln!("skipped: the shared mocap clips are absent");
        return;
    }
    let options = |out: &str, repair_pops| DatasetOptions {
        clips: clips.clone(),
        out: root.join(out),
        bodies: 2,
        variants: 0,
        seed: 5,
        faces: 600,
        max_clip_seconds: 6.0,
        check_frames: 2,
        repair_pops,
        ..DatasetOptions::default()
    };
    let captured = dataset::build(&options("captured", None)).unwrap();
    let mended = dataset::build(&options("mended", Some(60.0))).unwrap();
    assert_eq!(captured.repair_pops_degrees, None);
    assert_eq!(mended.repair_pops_degrees, Some(60.0));
    // Both list the pop; only the mended one drove the bodies without it.
    assert_eq!(captured.pops, mended.pops);
    assert_eq!(captured.pops.len(), 1, "{:?}", captured.pops);
    assert!(
        captured.pops[0].starts_with("dance/cmu_05_20_modern_dance_mb.bvh: frame 169 ")
            && captured.pops[0].contains("left_hip"),
        "{}",
        captured.pops[0]
    );
    assert_eq!(captured.sequences.len(), mended.sequences.len());
    assert!(matches!(
        dataset::build(&options("nan", Some(f64::NAN))),
        Err(SynthError::InvalidOption(_))
    ));

    let (a, b) = (
        Dataset::open(root.join("captured")).unwrap(),
        Dataset::open(root.join("mended")).unwrap(),
    );
    let mut glitched = 0;
    for (s, t) in captured.sequences.iter().zip(&mended.sequences) {
        assert_eq!((&s.file, s.frames), (&t.file, t.frames));
        let bytes = |d: &str| std::fs::read(root.join(d).join(&s.file)).unwrap();
        if s.clip != "cmu_05_20_modern_dance_mb" {
            assert_eq!(bytes("captured"), bytes("mended"), "{}", s.file);
            continue;
        }
        glitched += 1;
        let (x, y) = (a.load(s).unwrap(), b.load(t).unwrap());
        for f in 0..169 {
            assert_eq!(x.frame_positions(f), y.frame_positions(f), "{} {f}", s.file);
        }
        // The thigh's surface moves back by centimetres on the glitched frame.
        let moved = x
            .frame_positions(169)
            .iter()
            .zip(y.frame_positions(169))
            .map(|(p, q)| {
                let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .fold(0.0f32, f32::max);
        assert!(moved > 0.02, "{}: {moved} m", s.file);
    }
    assert_eq!(glitched, 1);
    let _ = std::fs::remove_dir_all(root);
}

/// The world a mesh sequence made elsewhere lives in: OBJ frames of `seq`'s body moving
/// with its root, and the BVH of `motion`, written to `dir`.
fn write_mesh_sequence(dir: &Path, b: &Body, seq: &Sequence, motion: &Motion) {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for t in 0..seq.frames() {
        let mesh = trj::mesh::TriMesh {
            positions: seq.world_positions(t),
            triangles: b.mesh.triangles.clone(),
        };
        // Unpadded numbers: the order must be by value (f2 before f10).
        std::fs::write(frames.join(format!("f{t}.obj")), mesh.to_obj()).unwrap();
    }
    std::fs::write(dir.join("rest.obj"), b.mesh.to_obj()).unwrap();
    std::fs::write(
        dir.join("motion.bvh"),
        trj::motion::export::to_bvh_string(motion),
    )
    .unwrap();
}

/// Each frame's vertices less their mean: what the metrics compare.
fn centred(seq: &Sequence, t: usize) -> Vec<DVec3> {
    let x = seq.frame_positions_f64(t);
    let c = x.iter().copied().sum::<DVec3>() / x.len() as f64;
    x.iter().map(|p| *p - c).collect()
}

#[test]
fn a_mesh_sequence_made_elsewhere_is_brought_in_place_like_the_generated_ones() {
    // A generated body's world frames and its motion, as another tool would hand them over;
    // brought back in place through the motion's own root they are the ground truth again
    // (up to a translation per frame, which the metrics remove: the body's pelvis is not
    // the motion's).
    let b = body(17, Variant::Human);
    let motion = procedural(40);
    let seq = Sequence::simulate(
        &b,
        &motion,
        ids(),
        &SequenceOptions {
            soft_tissue: false,
            ..SequenceOptions::default()
        },
    )
    .unwrap();
    let frames: Vec<Vec<DVec3>> = (0..seq.frames()).map(|t| seq.world_positions(t)).collect();
    // The motion may run on past the last mesh frame.
    let longer = procedural(50);
    let made = Sequence::from_mesh_frames(&b.mesh, &frames, &longer, ids()).unwrap();
    assert_eq!(made.frames(), seq.frames());
    assert_eq!(made.faces, seq.faces);
    assert_eq!(made.rest_positions, seq.rest_positions);
    assert_eq!(made.joint_rotations, seq.joint_rotations);
    assert_eq!(made.pose_features, seq.pose_features);
    for t in 0..seq.frames() {
        for (p, q) in centred(&made, t).iter().zip(centred(&seq, t)) {
            assert!(p.distance(q) < 1e-5, "frame {t}: {p} against {q}");
        }
        // In place, the stick figure's pelvis stays at its rest position.
        let pelvis = made.frame_joints(t)[0];
        let rest = motion.skeleton().rest_root();
        assert!(
            DVec3::new(pelvis[0] as f64, pelvis[1] as f64, pelvis[2] as f64).distance(rest) < 1e-5
        );
    }
    // Bad input is refused with the reason.
    let err = |frames: &[Vec<DVec3>], motion: &Motion| match Sequence::from_mesh_frames(
        &b.mesh,
        frames,
        motion,
        ids(),
    ) {
        Err(SynthError::InvalidOption(m)) => m,
        other => panic!("{other:?}"),
    };
    assert!(err(&frames, &procedural(30)).contains("the motion has 30 frames"));
    let mut short = frames.clone();
    short[3].pop();
    assert!(err(&short, &motion).contains("mesh frame 3 has"));
    let mut nan = frames.clone();
    nan[5][0].x = f64::NAN;
    assert!(err(&nan, &motion).contains("mesh frame 5"));
    assert!(err(&[], &motion).contains("at least one frame"));
}

#[test]
fn trj_sequence_and_eval_measure_a_mesh_sequence_from_files() {
    let dir = temp_dir("mesh_sequence");
    let b = body(18, Variant::Human);
    let motion = procedural(36);
    let seq = Sequence::simulate(&b, &motion, ids(), &SequenceOptions::default()).unwrap();
    write_mesh_sequence(&dir, &b, &seq, &motion);
    let trj = || std::process::Command::new(env!("CARGO_BIN_EXE_trj"));
    let out = trj()
        .arg("sequence")
        .arg("--rest")
        .arg(dir.join("rest.obj"))
        .arg("--frames")
        .arg(dir.join("frames"))
        .arg("--motion")
        .arg(dir.join("motion.bvh"))
        .args(["--category", "walk", "--out"])
        .arg(dir.join("made.safetensors"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("36 frames of"), "{text}");
    let made = Sequence::load(&dir.join("made.safetensors")).unwrap();
    assert_eq!(made.ids.category, "walk");
    assert_eq!(made.frames(), 36);
    // Through OBJ text and a BVH round trip (rotations as Euler angles in text).
    for t in 0..seq.frames() {
        for (p, q) in centred(&made, t).iter().zip(centred(&seq, t)) {
            assert!(p.distance(q) < 1e-4, "frame {t}: {p} against {q}");
        }
    }

    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/trj.safetensors");
    let out = trj()
        .arg("eval")
        .arg("--sequences")
        .arg(dir.join("made.safetensors"))
        .arg("--models")
        .arg(format!("TRJ={}", weights.display()))
        .args(["--no-rest", "--drift-frames", "64", "--out"])
        .arg(dir.join("eval"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(dir.join("eval/eval_sequences.md")).unwrap();
    assert!(md.starts_with("# Evaluation on sequence files"), "{md}");
    let v2v: f64 = md
        .lines()
        .skip_while(|l| !l.starts_with("## v2v"))
        .find(|l| l.starts_with("| walk |"))
        .and_then(|l| l.split('|').nth(2))
        .and_then(|c| c.trim().parse().ok())
        .unwrap_or_else(|| panic!("no walk row in\n{md}"));
    println!("v2v {v2v} cm");
    // A walk on a body like the training ones: the shipped weights are near their test score.
    assert!(v2v < 3.0, "v2v {v2v} cm");
    // The targets read the same numbers; with one model there is nothing to compare with.
    let met = if v2v < 2.0 { "yes" } else { "**no**" };
    let target = format!("| mean v2v under 2 cm | {v2v:.3} cm | {met} |");
    assert!(md.lines().any(|l| l == target), "no {target:?} in\n{md}");
    assert!(!md.contains("better than"), "{md}");
    // The oracle of one closed skin: the ground truth's Jacobians give it back to round-off
    // (the frames are written to files in f32, centimetres at most in the third place).
    let oracle: f64 = md
        .lines()
        .skip_while(|l| !l.starts_with("## Oracle"))
        .find(|l| l.starts_with("| walk |"))
        .and_then(|l| l.split('|').nth(2))
        .and_then(|c| c.trim().parse().ok())
        .unwrap_or_else(|| panic!("no oracle walk row in\n{md}"));
    assert!(oracle < 0.01, "oracle {oracle} cm");

    // Frames of another mesh are refused, naming the file.
    let other = body(19, Variant::Human);
    std::fs::write(dir.join("frames/f7.obj"), other.mesh.to_obj()).unwrap();
    let out = trj()
        .arg("sequence")
        .arg("--rest")
        .arg(dir.join("rest.obj"))
        .arg("--frames")
        .arg(dir.join("frames"))
        .arg("--motion")
        .arg(dir.join("motion.bvh"))
        .arg("--out")
        .arg(dir.join("bad.safetensors"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("f7.obj"), "{err}");
    assert!(!dir.join("bad.safetensors").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn artist_characters_and_makehuman_bodies_train_or_are_held_out_by_character() {
    let root = temp_dir("characters");
    let clips = root.join("clips");
    let (Some(beach), Some(makehuman)) = (
        trj::learn::data::shared_file("characters/quaternius/modular_men/Beach.glb"),
        trj::learn::data::shared_file("makehuman/base.obj"),
    ) else {
        return;
    };
    if !copy_clips(
        &clips,
        &[
            "run/cmu_09_01_run_mb.bvh",
            "run/cmu_09_05_run_mb.bvh",
            "jumping_jacks/cmu_jumping_jacks_max30.bvh",
        ],
    ) {
        return;
    }
    let base = DatasetOptions {
        clips: clips.clone(),
        out: root.join("base"),
        bodies: 2,
        variants: 0,
        seed: 5,
        faces: 600,
        max_clip_seconds: 3.0,
        check_frames: 2,
        rigged: vec![cesium_man()],
        ..DatasetOptions::default()
    };
    let plain = dataset::build(&base).unwrap();
    let options = |out: &str| DatasetOptions {
        out: root.join(out),
        rigged_train: vec![beach.clone()],
        makehuman: Some(makehuman.parent().unwrap().to_path_buf()),
        makehuman_bodies: 8,
        clips_per_character: Some(1),
        ..base.clone()
    };
    let manifest = dataset::build(&options("a")).unwrap();
    // The generated bodies' and CesiumMan's sequences are those of the dataset without
    // the new characters.
    let old: Vec<_> = manifest
        .sequences
        .iter()
        .filter(|s| !s.body.starts_with("makehuman") && s.body != "rigged_beach")
        .cloned()
        .collect();
    assert_eq!(old, plain.sequences);
    // The manifest says which character trains and which is held out.
    let split_of = |id: &str| {
        manifest
            .characters
            .iter()
            .find(|c| c.id == id)
            .unwrap()
            .split
    };
    assert_eq!(split_of("rigged_cesiumman"), Split::TestRigged);
    assert_eq!(split_of("rigged_beach"), Split::Train);
    let beach_entry = manifest
        .characters
        .iter()
        .find(|c| c.id == "rigged_beach")
        .unwrap();
    assert!(
        beach_entry.faces <= 660,
        "decimated to the budget: {}",
        beach_entry.faces
    );
    let (lo, hi) = dataset::MAKEHUMAN_HELD_OUT_WEIGHT;
    let mut held_out = 0;
    for h in &manifest.makehuman {
        let in_region = (lo..hi).contains(&h.params.weight);
        assert_eq!(h.split == Split::TestMakeHuman, in_region, "{}", h.id);
        assert!(h.split == Split::TestMakeHuman || h.split == Split::Train);
        held_out += in_region as usize;
    }
    assert!(
        held_out > 0 && held_out < manifest.makehuman.len(),
        "{held_out}"
    );
    let clip_split = |id: &str| manifest.clips.iter().find(|c| c.id == id).unwrap().split;
    let test_clips = manifest
        .clips
        .iter()
        .filter(|c| c.split == Split::Test)
        .count();
    for id in manifest
        .makehuman
        .iter()
        .map(|h| h.id.as_str())
        .chain(["rigged_beach"])
    {
        let of: Vec<_> = manifest.sequences.iter().filter(|s| s.body == id).collect();
        if of[0].split == Split::Train {
            // One training clip each (`clips_per_character`).
            assert_eq!(of.len(), 1, "{id}");
            assert_eq!(clip_split(&of[0].clip), Split::Train);
        } else {
            assert_eq!(of.len(), test_clips, "{id}");
            assert!(of.iter().all(|s| s.split == Split::TestMakeHuman));
        }
        // MakeHuman's skin is one closed piece: its Jacobians integrate back exactly.
        if id.starts_with("makehuman") {
            assert!(of.iter().all(|s| s.poisson_error < 1e-5), "{id}");
        }
    }
    let opened = Dataset::open(root.join("a")).unwrap();
    let entry = opened.sequences(Split::TestMakeHuman).next().unwrap();
    let seq = opened.load(entry).unwrap();
    assert_eq!(
        (seq.variant.as_str(), seq.ids.split.as_str()),
        ("makehuman", "test_makehuman")
    );
    // Deterministic for a seed, byte for byte.
    dataset::build(&options("b")).unwrap();
    assert_same_bytes(&root.join("a"), &root.join("b"), &manifest);
    // An animated character's own clips: a split of their own, a category per clip, and
    // nothing else changed.
    if let Some(platformer) =
        trj::learn::data::shared_file("characters/quaternius/animated/PlatformerCharacter.glb")
    {
        let with_clips = dataset::build(&DatasetOptions {
            animated: vec![platformer],
            ..options("d")
        })
        .unwrap();
        let (own, rest): (Vec<_>, Vec<_>) = with_clips
            .sequences
            .iter()
            .cloned()
            .partition(|s| s.split == Split::TestAnimated);
        assert_eq!(rest, manifest.sequences);
        assert!(own.len() >= 15, "{} clips", own.len());
        assert!(own.iter().all(|s| s.body == "animated_platformercharacter"));
        assert!(own.iter().any(|s| s.category == "platformercharacter_walk"));
        let mut categories: Vec<_> = own.iter().map(|s| s.category.as_str()).collect();
        categories.dedup();
        assert_eq!(categories.len(), own.len(), "one category per clip");
        assert_eq!(with_clips.splits["test_animated"], own.len());
    }
    // MakeHuman bodies without MakeHuman's folder: refused.
    let e = dataset::build(&DatasetOptions {
        makehuman: None,
        ..options("c")
    })
    .unwrap_err();
    assert!(e.to_string().contains("MakeHuman"), "{e}");
    let _ = std::fs::remove_dir_all(root);
}
