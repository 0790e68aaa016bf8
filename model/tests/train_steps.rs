//! A few training steps on a tiny pose-driven deformation reduce the loss, deterministically.

use candle_core::{Device, Tensor};
use glam::{DMat3, DVec3};
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::model::{CharacterGeometry, ModelConfig, ModelKind};
use trj::poisson::mat3_to_row_major;
use trj::train::{Sample, TrainOptions, Trainer};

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
        attention_dim: 8,
        attention_heads: 2,
        attention_ff: 8,
        time_dim: 4,
        window: 8,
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
