//! A few training steps on a tiny pose-driven deformation reduce the loss, deterministically;
//! a TRJ model warm-started from NJF weights starts where NJF ended, and with its primary
//! network frozen only the residual trains.

use candle_core::{Device, Tensor};
use glam::{DMat3, DVec3};
use trj::learn::train::{PRIMARY_PREFIXES, Sample, TrainOptions, Trainer, warm_start};
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::nn::model::{
    CharacterGeometry, ModelConfig, ModelKind, WEIGHTS_FORMAT_VERSION, WeightsMetadata,
    save_weights,
};
use trj::spatial::poisson::mat3_to_row_major;

fn config() -> ModelConfig {
    ModelConfig {
        kind: ModelKind::Trj,
        pose_dim: 2,
        pose_encoding: Default::default(),
        beta_dim: 2,
        wks_energies: 4,
        wks_eigenpairs: 8,
        pointnet_hidden: 16,
        pointnet_out: 8,
        primary_widths: [32, 32, 16],
        primary_output: Default::default(),
        residual_widths: [16, 16],
        residual_leak: 1.0,
        attention_dim: 8,
        attention_heads: 2,
        attention_ff: 8,
        time_dim: 4,
        window: 8,
        residual_root_motion: false,
    }
}

/// A blob that bends and squashes with the two pose values.
fn sample(config: &ModelConfig) -> Sample {
    let mut mesh = shapes::icosphere(2, 0.3);
    for p in &mut mesh.positions {
        *p = DVec3::new(p.x, p.y * 2.5, p.z);
    }
    let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
    let geometry = CharacterGeometry::new(surface, config, &Device::Cpu).unwrap();
    let frames = 16;
    let (mut poses, mut xs, mut js) = (vec![], vec![], vec![]);
    for t in 0..frames {
        let (a, b) = ((t as f32 * 0.4).sin(), (t as f32 * 0.25).cos());
        poses.extend([a, b]);
        let x: Vec<DVec3> = geometry
            .surface
            .positions
            .iter()
            .map(|&p| {
                DMat3::from_rotation_z(0.6 * a as f64 * (p.y - 0.85))
                    * DVec3::new(p.x * (1.0 + 0.2 * b as f64), p.y, p.z)
            })
            .collect();
        let c = geometry.solver.centroid(&x);
        xs.extend(x.iter().flat_map(|p| (*p - c).to_array().map(|v| v as f32)));
        js.extend(
            geometry
                .jacobians
                .jacobians(&x)
                .iter()
                .flat_map(mat3_to_row_major),
        );
    }
    let (v, f) = (geometry.surface.positions.len(), geometry.face_count());
    Sample {
        name: "blob".into(),
        category: "bend".into(),
        poses: Tensor::from_vec(poses, (frames, 2), &Device::Cpu).unwrap(),
        positions: Tensor::from_vec(xs, (frames, v, 3), &Device::Cpu).unwrap(),
        jacobians: Tensor::from_vec(js, (frames, f, 9), &Device::Cpu).unwrap(),
        beta: Some(Tensor::from_vec(vec![0.5f32, -0.5], (1, 2), &Device::Cpu).unwrap()),
        dynamic: None,
        geometry,
    }
}

fn run(seed: u64, epochs: usize) -> Vec<f64> {
    run_kind(ModelKind::Trj, seed, epochs)
}

fn run_kind(kind: ModelKind, seed: u64, epochs: usize) -> Vec<f64> {
    let c = ModelConfig { kind, ..config() };
    let s = vec![sample(&c)];
    let mut trainer = Trainer::new(
        c,
        TrainOptions {
            seed,
            learning_rate: 1e-2,
            ..Default::default()
        },
        &Device::Cpu,
    )
    .unwrap();
    (0..epochs)
        .map(|e| trainer.epoch(&s, e, None, |_| {}).unwrap().unwrap().vertex)
        .collect()
}

#[test]
fn training_reduces_the_loss_and_is_deterministic() {
    let a = run(5, 20);
    assert!(a[19] < 0.5 * a[0], "vertex loss went {:?}", a);
    let b = run(5, 3);
    assert_eq!(a[..3], b[..], "same seed, same losses");
}

#[test]
fn the_baselines_train_too() {
    for kind in [ModelKind::Njf, ModelKind::VertexOde] {
        let a = run_kind(kind, 3, 20);
        assert!(a[19] < 0.5 * a[0], "{kind:?}: vertex loss went {a:?}");
    }
}

fn njf_options() -> TrainOptions {
    TrainOptions {
        seed: 3,
        learning_rate: 1e-2,
        ..Default::default()
    }
}

/// An NJF model trained a few epochs on `s`, and its weights file (named for `name`).
fn trained_njf(s: &[Sample], name: &str) -> (Trainer, std::path::PathBuf) {
    let njf_config = ModelConfig {
        kind: ModelKind::Njf,
        ..config()
    };
    let mut njf = Trainer::new(njf_config.clone(), njf_options(), &Device::Cpu).unwrap();
    for e in 0..5 {
        njf.epoch(s, e, None, |_| {}).unwrap();
    }
    let path = std::env::temp_dir().join(format!("trj_{name}_{}.safetensors", std::process::id()));
    let metadata = WeightsMetadata {
        format_version: WEIGHTS_FORMAT_VERSION,
        config: njf_config,
        training: serde_json::json!({}),
    };
    save_weights(&njf.varmap, &metadata, &path).unwrap();
    (njf, path)
}

fn values(t: &Trainer, name: &str) -> Vec<f32> {
    t.varmap.data().lock().unwrap()[name]
        .as_tensor()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

#[test]
fn a_trj_model_warm_started_from_njf_weights_starts_where_njf_ended() {
    let s = vec![sample(&config())];
    let (njf, path) = trained_njf(&s, "warm_start");
    let options = TrainOptions {
        seed: 9,
        ..njf_options()
    };
    let trj = Trainer::new(config(), options, &Device::Cpu).unwrap();
    let residual_before = values(&trj, "residual.h1.weight");
    let names = warm_start(&trj.varmap, &path, &PRIMARY_PREFIXES).unwrap();
    assert!(names.iter().any(|n| n.starts_with("primary.")), "{names:?}");
    assert!(
        names
            .iter()
            .all(|n| PRIMARY_PREFIXES.iter().any(|p| n.starts_with(p)))
    );
    for name in &names {
        assert_eq!(values(&trj, name), values(&njf, name), "{name}");
    }
    assert_eq!(
        values(&trj, "residual.h1.weight"),
        residual_before,
        "the residual starts fresh"
    );
    // f_R's last layer starts at zero, so J^R = 0 and the first window is NJF's own.
    let loss = |t: &Trainer| {
        let state = t.model.start_state(&s[0].geometry).unwrap();
        t.window_loss(&s[0], 0, &state).unwrap().1.vertex
    };
    let (a, b) = (loss(&njf), loss(&trj));
    assert!((a - b).abs() <= 1e-6 * a, "NJF {a}, warm-started TRJ {b}");

    // Another architecture is refused, naming the variable that does not fit.
    let narrow = Trainer::new(
        ModelConfig {
            primary_widths: [16, 16, 16],
            ..config()
        },
        TrainOptions::default(),
        &Device::Cpu,
    )
    .unwrap();
    let err = warm_start(&narrow.varmap, &path, &PRIMARY_PREFIXES).unwrap_err();
    assert!(err.to_string().contains("primary."), "{err}");
    let _ = std::fs::remove_file(path);
}

#[test]
fn a_frozen_primary_stays_as_it_was_while_the_residual_learns() {
    let s = vec![sample(&config())];
    let (njf, path) = trained_njf(&s, "freeze");
    let options = TrainOptions {
        seed: 9,
        freeze_primary: true,
        ..njf_options()
    };
    let mut trj = Trainer::new(config(), options, &Device::Cpu).unwrap();
    let names = warm_start(&trj.varmap, &path, &PRIMARY_PREFIXES).unwrap();
    let residual_before = values(&trj, "residual.out.weight");
    let losses: Vec<f64> = (0..8)
        .map(|e| trj.epoch(&s, e, None, |_| {}).unwrap().unwrap().vertex)
        .collect();
    for name in &names {
        assert_eq!(values(&trj, name), values(&njf, name), "{name} is held");
    }
    assert_ne!(
        values(&trj, "residual.out.weight"),
        residual_before,
        "f_R trains"
    );
    assert!(
        losses[7] < losses[0],
        "the residual lowers the loss: {losses:?}"
    );
    let _ = std::fs::remove_file(path);
}

/// All variables of `t`, by name.
fn all_values(t: &Trainer) -> std::collections::BTreeMap<String, Vec<f32>> {
    let names: Vec<String> = t.varmap.data().lock().unwrap().keys().cloned().collect();
    names
        .into_iter()
        .map(|n| (n.clone(), values(t, &n)))
        .collect()
}

#[test]
fn a_primary_rate_of_its_own_splits_the_step_and_nothing_else() {
    let s = vec![sample(&config())];
    let train = |primary_learning_rate: Option<f64>| {
        let options = TrainOptions {
            seed: 4,
            cosine: true,
            epochs: 4,
            primary_learning_rate,
            ..njf_options()
        };
        let mut t = Trainer::new(config(), options, &Device::Cpu).unwrap();
        let before = all_values(&t);
        for e in 0..4 {
            t.epoch(&s, e, None, |_| {}).unwrap();
        }
        (before, all_values(&t))
    };
    // Adam's step is per variable, so two optimisers at the one rate are the one optimiser.
    let (_, one) = train(None);
    let (_, same) = train(Some(njf_options().learning_rate));
    assert_eq!(one, same);
    // At a rate of 0 the shared networks hold while the encoders and the residual learn.
    let (before, held) = train(Some(0.0));
    let mut residual_moved = false;
    for (name, value) in &held {
        if PRIMARY_PREFIXES.iter().any(|p| name.starts_with(p)) {
            assert_eq!(value, &before[name], "{name} learns at the primary rate");
        } else {
            residual_moved |= value != &before[name];
        }
    }
    assert!(residual_moved, "the residual learns at its own rate");
    assert!(
        Trainer::new(
            config(),
            TrainOptions {
                freeze_primary: true,
                primary_learning_rate: Some(1e-4),
                ..njf_options()
            },
            &Device::Cpu
        )
        .is_err(),
        "a held primary network has no rate"
    );
}

#[test]
fn a_crop_is_a_seeded_stretch_of_the_asked_length_and_covers_the_clip_over_epochs() {
    use trj::learn::train::crop;
    assert_eq!(crop(100, None, 7, 3), (0, 100));
    assert_eq!(
        crop(100, Some(100), 7, 3),
        (0, 100),
        "no longer than the clip"
    );
    assert_eq!(crop(60, Some(180), 7, 3), (0, 60));
    assert_eq!(crop(100, Some(0), 7, 3), (0, 100));
    let mut seen = vec![false; 100];
    for seed in 0..200u64 {
        let (first, end) = crop(100, Some(30), seed, 3);
        assert_eq!(end - first, 30);
        assert!(end <= 100);
        assert_eq!(crop(100, Some(30), seed, 3), (first, end), "deterministic");
        seen[first..end].iter_mut().for_each(|s| *s = true);
    }
    assert!(
        seen.iter().all(|&s| s),
        "every frame is trained on over the epochs"
    );
    let starts: std::collections::HashSet<usize> =
        (0..20).map(|i| crop(100, Some(30), 1, i).0).collect();
    assert!(
        starts.len() > 10,
        "sequences of one epoch start at different frames"
    );
}

#[test]
fn a_cropped_epoch_trains_on_the_stretch_it_chose() {
    let c = config();
    let s = vec![sample(&c)];
    let options = TrainOptions {
        seed: 11,
        learning_rate: 0.0,
        crop_frames: Some(c.window),
        ..Default::default()
    };
    let mut t = Trainer::new(c.clone(), options, &Device::Cpu).unwrap();
    let mut moved = 0;
    for epoch in 0..6 {
        let (first, end) = trj::learn::train::crop(16, Some(c.window), 11 + epoch as u64, 0);
        assert_eq!(end - first, c.window);
        moved += usize::from(first > 0);
        let mut windows = 0;
        let loss = t
            .epoch(&s, epoch, None, |p| windows = p.windows)
            .unwrap()
            .unwrap();
        assert_eq!(windows, 1, "one window of the crop, not the clip's two");
        let state = t.model.start_state(&s[0].geometry).unwrap();
        let direct = t.window_loss(&s[0], first, &state).unwrap().1;
        assert!(
            (loss.vertex - direct.vertex).abs() <= 1e-9 * direct.vertex,
            "epoch {epoch}: {} against the window at {first}: {}",
            loss.vertex,
            direct.vertex
        );
    }
    assert!(moved > 0, "some crops start after the first frame");
}
