//! Tiny models with every path live, shared by the network and causal-mode tests.
#![allow(dead_code)]

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use trj::nn::model::{ModelConfig, ModelKind, TrjModel, seed_variables};

/// Frames per window of [`tiny_config`].
pub const WINDOW: usize = 8;

/// A model small enough to run in a test in milliseconds.
pub fn tiny_config(kind: ModelKind) -> ModelConfig {
    ModelConfig {
        kind,
        pose_dim: 5,
        pose_encoding: Default::default(),
        beta_dim: 3,
        wks_energies: 4,
        wks_eigenpairs: 8,
        pointnet_hidden: 8,
        pointnet_out: 4,
        primary_widths: [16, 12, 8],
        primary_output: Default::default(),
        residual_widths: [8, 8],
        residual_leak: 1.0,
        attention_dim: 8,
        attention_heads: 2,
        attention_ff: 8,
        time_dim: 4,
        window: WINDOW,
        residual_root_motion: false,
    }
}

/// A seeded model whose zero-initialised output layers are randomised too, so every path
/// is live.
pub fn live(config: ModelConfig, seed: u64) -> (TrjModel, VarMap) {
    let varmap = VarMap::new();
    let model = TrjModel::new(
        config,
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )
    .unwrap();
    seed_variables(&varmap, seed).unwrap();
    for (name, var) in varmap.data().lock().unwrap().iter() {
        if name.ends_with("out.weight") {
            let t = (Tensor::ones(var.dims(), DType::F32, &Device::Cpu).unwrap() * 0.05).unwrap();
            let wiggle = Tensor::arange(0u32, t.elem_count() as u32, &Device::Cpu)
                .unwrap()
                .to_dtype(DType::F32)
                .unwrap()
                .reshape(var.dims())
                .unwrap()
                .sin()
                .unwrap();
            var.set(&(t * wiggle).unwrap()).unwrap();
        }
    }
    (model, varmap)
}

/// `t` frames of 5 pose features, different for each `offset`.
pub fn poses(t: usize, offset: f32) -> Tensor {
    let v: Vec<f32> = (0..t * 5)
        .map(|i| ((i as f32) * 0.37 + offset).sin())
        .collect();
    Tensor::from_vec(v, (t, 5), &Device::Cpu).unwrap()
}

/// The largest absolute difference between two tensors.
pub fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar()
        .unwrap()
}
