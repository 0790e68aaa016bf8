//! The networks on tiny inputs: shapes, Euler integration, window = frame-by-frame reference,
//! the Poisson op's gradient, seeded determinism, weights round trip and their errors.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use glam::DVec3;
use trj::mesh::{PrepareOptions, Surface, shapes};
use trj::motion::RotationEncoding;
use trj::nn::model::{
    CharacterGeometry, ModelConfig, ModelKind, TrjModel, WeightsMetadata, WindowState, save_weights,
};
use trj::nn::primary::PrimaryOutput;
use trj::nn::residual_ode::integrate;

mod tiny_model;
use tiny_model::{live, max_diff, poses, tiny_config};

fn geometry(config: &ModelConfig) -> CharacterGeometry {
    let mut mesh = shapes::icosphere(1, 0.5);
    for p in &mut mesh.positions {
        *p = DVec3::new(p.x * 1.2, p.y + 0.1 * p.x * p.x, p.z * 0.9);
    }
    let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
    CharacterGeometry::new(surface, config, &Device::Cpu).unwrap()
}

/// A model whose zero-initialised output layers are randomised too, so every path is live.
fn live_model(kind: ModelKind, seed: u64) -> (TrjModel, VarMap) {
    live(tiny_config(kind), seed)
}

/// Sum of absolute values.
fn abs_sum(t: &Tensor) -> f32 {
    t.abs().unwrap().sum_all().unwrap().to_scalar().unwrap()
}

#[test]
fn euler_integration_of_a_constant_velocity_is_linear() {
    let v = Tensor::ones((4, 2, 9), DType::F32, &Device::Cpu).unwrap();
    let carry = (Tensor::ones((2, 9), DType::F32, &Device::Cpu).unwrap() * 3.0).unwrap();
    let (states, next) = integrate(&v, &carry, 0.25, 0.0).unwrap();
    let s: Vec<f32> = states
        .narrow(1, 0, 1)
        .unwrap()
        .narrow(2, 0, 1)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(s, vec![3.0, 3.25, 3.5, 3.75], "J^R_k = carry + dt * k");
    let n: Vec<f32> = next.flatten_all().unwrap().to_vec1().unwrap();
    assert!(n.iter().all(|&x| (x - 4.0).abs() < 1e-6));
}

#[test]
fn fresh_model_starts_at_the_rest_pose_with_the_right_shapes() {
    let config = tiny_config(ModelKind::Trj);
    let geo = geometry(&config);
    let varmap = VarMap::new();
    let model = TrjModel::new(
        config,
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let ch = model.character(&geo).unwrap();
    let state = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let (out, next) = model
        .forward_window(&geo, &ch, &poses(6, 0.0), &state)
        .unwrap();
    let (f, v) = (geo.face_count(), geo.surface.positions.len());
    assert_eq!(out.jacobians.dims(), &[6, f, 9]);
    assert_eq!(out.positions.dims(), &[6, v, 3]);
    assert_eq!(next.carry.dims(), &[f, 9]);
    // Zero-initialised output layers: J = J_0 and the positions are the (centred) rest pose.
    assert!(
        max_diff(
            &out.jacobians,
            &geo.j0
                .unsqueeze(0)
                .unwrap()
                .broadcast_as((6, f, 9))
                .unwrap()
        ) < 1e-6
    );
    let c = geo.solver.centroid(&geo.surface.positions);
    let rest: Vec<f32> = geo
        .surface
        .positions
        .iter()
        .flat_map(|p| (*p - c).to_array().map(|x| x as f32))
        .collect();
    let rest = Tensor::from_vec(rest, (1, v, 3), &Device::Cpu).unwrap();
    assert!(max_diff(&out.positions, &rest.broadcast_as((6, v, 3)).unwrap()) < 1e-5);
    // Bad input is an error, not a panic.
    assert!(
        model
            .forward_window(&geo, &ch, &poses(9, 0.0), &state)
            .is_err()
    );
}

#[test]
fn window_equals_the_frame_by_frame_reference() {
    for output in [PrimaryOutput::Additive, PrimaryOutput::LeftMultiplied] {
        let config = ModelConfig {
            primary_output: output,
            ..tiny_config(ModelKind::Trj)
        };
        window_equals_the_frame_by_frame_reference_for(config);
    }
}

fn window_equals_the_frame_by_frame_reference_for(config: ModelConfig) {
    let (model, _vm) = live(config, 7);
    let geo = geometry(&model.config);
    let ch = model.character(&geo).unwrap();
    let p = poses(8, 0.3);
    let start = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let (out, next) = model.forward_window(&geo, &ch, &p, &start).unwrap();
    // Primary: frame by frame.
    for k in 0..8 {
        let (single, _) = model
            .forward_window(&geo, &ch, &p.narrow(0, k, 1).unwrap(), &start)
            .unwrap();
        assert!(
            max_diff(&single.primary, &out.primary.narrow(0, k, 1).unwrap()) < 1e-5,
            "J^P frame {k}"
        );
    }
    // Residual: J^R_0 is zero at a sequence start and increments are dt * f_R.
    assert!(abs_sum(&out.residual.get(0).unwrap()) < 1e-7);
    let increments =
        (out.residual.narrow(0, 1, 7).unwrap() - out.residual.narrow(0, 0, 7).unwrap()).unwrap();
    assert!(abs_sum(&increments) > 1e-4, "the residual moves");
    // Positions are the Poisson solve of J^P + J^R, frame by frame in f64.
    let jac: Vec<f32> = out.jacobians.flatten_all().unwrap().to_vec1().unwrap();
    let pos: Vec<f32> = out.positions.flatten_all().unwrap().to_vec1().unwrap();
    let (f, v) = (geo.face_count(), geo.surface.positions.len());
    for k in 0..8 {
        let js: Vec<_> = jac[k * f * 9..(k + 1) * f * 9]
            .chunks_exact(9)
            .map(trj::spatial::poisson::mat3_from_row_major)
            .collect();
        let x = geo.solver.solve(&js, DVec3::ZERO);
        for (i, p) in x.iter().enumerate() {
            for d in 0..3 {
                assert!((p[d] as f32 - pos[(k * v + i) * 3 + d]).abs() < 1e-5);
            }
        }
    }
    // Continuity: the next window starts from the carried residual, not from zero.
    let (second, _) = model
        .forward_window(&geo, &ch, &poses(8, 1.0), &next)
        .unwrap();
    assert!(max_diff(&second.residual.get(0).unwrap(), &next.carry) < 1e-6);
}

#[test]
fn inference_in_face_chunks_equals_the_whole_surface() {
    // More faces than a chunk, so inference (weights without gradients) splits them.
    let config = tiny_config(ModelKind::Trj);
    let (trained, varmap) = live(config.clone(), 11);
    let surface = Surface::prepare(&shapes::icosphere(3, 0.5), &PrepareOptions::default()).unwrap();
    let geo = CharacterGeometry::new(surface, &config, &Device::Cpu).unwrap();
    assert!(geo.face_count() > trj::nn::model::FACE_CHUNK);
    let weights: std::collections::HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
        .collect();
    let inference = TrjModel::new(
        config,
        VarBuilder::from_tensors(weights, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let (whole_ch, chunked_ch) = (
        trained.character(&geo).unwrap(),
        inference.character(&geo).unwrap(),
    );
    assert!(whole_ch.first_layer.track_op() && !chunked_ch.first_layer.track_op());
    let mut whole = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let mut chunked = whole.clone();
    // Two windows: the second one's encoder reads the first one's residuals.
    for offset in [0.0, 1.0] {
        let p = poses(8, offset);
        let (a, next_a) = trained.forward_window(&geo, &whole_ch, &p, &whole).unwrap();
        let (b, next_b) = inference
            .forward_window(&geo, &chunked_ch, &p, &chunked)
            .unwrap();
        assert!(
            abs_sum(&a.residual.get(7).unwrap()) > 1e-3,
            "the residual moves"
        );
        for (name, x, y) in [
            ("J^P", &a.primary, &b.primary),
            ("J^R", &a.residual, &b.residual),
            ("positions", &a.positions, &b.positions),
            ("carry", &next_a.carry, &next_b.carry),
        ] {
            assert_eq!(x.dims(), y.dims(), "{name}");
            assert!(max_diff(x, y) < 1e-4, "{name}: {}", max_diff(x, y));
        }
        (whole, chunked) = (next_a, next_b);
    }
}

#[test]
fn njf_baseline_has_no_residual() {
    let (model, _vm) = live_model(ModelKind::Njf, 3);
    let geo = geometry(&model.config);
    let ch = model.character(&geo).unwrap();
    let state = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let (out, _) = model
        .forward_window(&geo, &ch, &poses(4, 0.0), &state)
        .unwrap();
    assert_eq!(abs_sum(&out.residual), 0.0);
    assert!(
        max_diff(
            &out.primary,
            &geo.j0
                .unsqueeze(0)
                .unwrap()
                .broadcast_as(out.primary.shape())
                .unwrap()
        ) > 1e-3
    );
}

#[test]
fn without_its_residual_a_trj_model_poses_with_its_primary_network_alone() {
    let (model, _vm) = live_model(ModelKind::Trj, 5);
    let geo = geometry(&model.config);
    let ch = model.character(&geo).unwrap();
    let state = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let p = poses(6, 0.3);
    // A second window, so the residual has a carried state and a history to read.
    let (_, state) = model.forward_window(&geo, &ch, &p, &state).unwrap();
    let (full, _) = model.forward_window(&geo, &ch, &p, &state).unwrap();
    assert!(
        abs_sum(&full.residual) > 1e-3,
        "the live model's residual acts"
    );

    let ablated = model.clone().without_residual();
    assert_eq!(ablated.config.kind, ModelKind::Njf);
    let (out, _) = ablated.forward_window(&geo, &ch, &p, &state).unwrap();
    assert_eq!(abs_sum(&out.residual), 0.0);
    assert_eq!(max_diff(&out.primary, &full.primary), 0.0, "the same J^P");
    assert_eq!(max_diff(&out.jacobians, &full.primary), 0.0, "J = J^P");
    assert!(max_diff(&out.positions, &full.positions) > 1e-4);
}

#[test]
fn poisson_op_gradient_matches_finite_differences() {
    let config = tiny_config(ModelKind::Njf);
    let geo = geometry(&config);
    let f = geo.face_count();
    let j = Var::from_tensor(
        &geo.j0
            .unsqueeze(0)
            .unwrap()
            .broadcast_as((2, f, 9))
            .unwrap()
            .contiguous()
            .unwrap(),
    )
    .unwrap();
    let v = geo.surface.positions.len();
    let w: Vec<f32> = (0..2 * v * 3).map(|i| ((i as f32) * 0.731).cos()).collect();
    let w = Tensor::from_vec(w, (2, v, 3), &Device::Cpu).unwrap();
    let loss_of = |j: &Tensor| -> Tensor {
        let x = j
            .apply_op1(trj::spatial::poisson::PoissonOp {
                solver: geo.solver.clone(),
            })
            .unwrap();
        (x * &w).unwrap().sqr().unwrap().sum_all().unwrap()
    };
    let loss = loss_of(j.as_tensor());
    let grads = loss.backward().unwrap();
    let g: Vec<f32> = grads
        .get(j.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let base: Vec<f32> = j.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    let h = 1e-2f32;
    for probe in [0usize, 5, 13, 9 * f + 4, 9 * f + 100, 2 * 9 * f - 1] {
        let bump = |s: f32| {
            let mut b = base.clone();
            b[probe] += s;
            loss_of(&Tensor::from_vec(b, (2, f, 9), &Device::Cpu).unwrap())
                .to_scalar::<f32>()
                .unwrap() as f64
        };
        let fd = (bump(h) - bump(-h)) / (2.0 * h as f64);
        assert!(
            (fd - g[probe] as f64).abs() < 2e-3 * (g[probe] as f64).abs().max(0.05),
            "entry {probe}: fd {fd} vs {}",
            g[probe]
        );
    }
}

#[test]
fn same_seed_same_model_and_weights_round_trip() {
    let (a, vm_a) = live_model(ModelKind::Trj, 11);
    let (b, _vm_b) = live_model(ModelKind::Trj, 11);
    let (c, _vm_c) = live_model(ModelKind::Trj, 12);
    let geo = geometry(&a.config);
    let run = |m: &TrjModel| {
        let ch = m.character(&geo).unwrap();
        let s = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
        m.forward_window(&geo, &ch, &poses(8, 0.5), &s)
            .unwrap()
            .0
            .positions
    };
    let (xa, xb, xc) = (run(&a), run(&b), run(&c));
    assert_eq!(max_diff(&xa, &xb), 0.0, "same seed, same numbers");
    assert!(max_diff(&xa, &xc) > 1e-4, "another seed differs");

    let dir = std::env::temp_dir().join(format!("trj-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.safetensors");
    let meta = WeightsMetadata {
        format_version: trj::nn::model::WEIGHTS_FORMAT_VERSION,
        config: a.config.clone(),
        training: serde_json::json!({"test": true}),
    };
    save_weights(&vm_a, &meta, &path).unwrap();
    let (loaded, read) = TrjModel::load(&path, &Device::Cpu).unwrap();
    assert_eq!(read, meta);
    // Loaded weights are plain tensors, so the attention takes its inference formulation
    // (elementwise sums instead of batched products): the same up to rounding.
    assert!(
        max_diff(&run(&loaded), &xa) < 1e-6,
        "loaded weights give the same output"
    );

    // A truncated file and a wrong version are clear errors.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = TrjModel::load(&cut, &Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("cut.safetensors"), "{err}");
    let old = dir.join("old.safetensors");
    save_weights(
        &vm_a,
        &WeightsMetadata {
            format_version: 0,
            ..meta.clone()
        },
        &old,
    )
    .unwrap();
    let err = TrjModel::load(&old, &Device::Cpu).unwrap_err().to_string();
    assert!(err.contains("format version 0"), "{err}");
    let mut other = meta.clone();
    other.config.primary_widths = [32, 12, 8];
    let wrong = dir.join("wrong.safetensors");
    save_weights(&vm_a, &other, &wrong).unwrap();
    let err = TrjModel::load(&wrong, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("does not match its architecture"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn animator_windows_equal_the_rollout() {
    let (model, _vm) = live_model(ModelKind::Trj, 21);
    let geo = geometry(&model.config);
    let model = std::sync::Arc::new(model);
    let mut animator =
        trj::runtime::inference::Animator::new(model.clone(), geo.surface.clone()).unwrap();
    let poses = poses(20, 0.2);
    let sample = trj::learn::train::Sample {
        name: "x".into(),
        category: "x".into(),
        geometry: geo.clone(),
        poses: poses.clone(),
        positions: Tensor::zeros(
            (20, geo.surface.positions.len(), 3),
            DType::F32,
            &Device::Cpu,
        )
        .unwrap(),
        jacobians: Tensor::zeros((20, geo.face_count(), 9), DType::F32, &Device::Cpu).unwrap(),
        beta: None,
        dynamic: None,
    };
    let reference: Vec<f32> = trj::learn::eval::rollout(&model, &sample, &poses)
        .unwrap()
        .positions
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let rows: Vec<Vec<f32>> = poses.to_vec2().unwrap();
    let c = geo.solver.centroid(&geo.surface.positions);
    let v = geo.surface.positions.len();
    let mut frame = 0;
    for chunk in rows.chunks(8) {
        for x in animator.next_window(chunk).unwrap() {
            for (i, p) in x.iter().enumerate() {
                for d in 0..3 {
                    assert!(
                        ((p[d] - c[d]) as f32 - reference[(frame * v + i) * 3 + d]).abs() < 1e-5
                    );
                }
            }
            frame += 1;
        }
    }
    assert_eq!(frame, 20);
    // Bad poses are refused without touching the state.
    assert!(animator.next_window(&[vec![0.0; 4]]).is_err());
    assert!(animator.next_window(&[vec![f32::NAN; 5]]).is_err());
}

#[test]
fn animator_over_the_face_budget_runs_on_a_proxy_and_returns_the_whole_surface() {
    let (model, _vm) = live_model(ModelKind::Trj, 22);
    let model = std::sync::Arc::new(model);
    let options = PrepareOptions {
        height: None,
        ..PrepareOptions::default()
    };
    let full = Surface::prepare(&shapes::icosphere(3, 0.5), &options).unwrap();
    let faces = full.faces.len();
    let rows: Vec<Vec<f32>> = poses(6, 0.3).to_vec2().unwrap();
    // Within the budget: no proxy, the same output as `new`.
    let mut plain = trj::runtime::inference::Animator::new(model.clone(), full.clone()).unwrap();
    let mut within =
        trj::runtime::inference::Animator::with_face_budget(model.clone(), full.clone(), faces)
            .unwrap();
    assert!(within.proxy().is_none());
    assert_eq!(
        plain.next_window(&rows).unwrap(),
        within.next_window(&rows).unwrap()
    );
    // Over it: the networks see about 300 faces, the caller still gets every vertex, and
    // the output is the proxy's own output carried by the wrap.
    let mut proxied =
        trj::runtime::inference::Animator::with_face_budget(model.clone(), full.clone(), 300)
            .unwrap();
    let proxy = proxied.proxy().unwrap().clone();
    assert!(proxied.geometry().face_count() <= 330);
    assert_eq!(proxied.surface().faces.len(), faces);
    let mut on_proxy =
        trj::runtime::inference::Animator::new(model, proxy.surface.clone()).unwrap();
    let out = proxied.next_window(&rows).unwrap();
    let expected = on_proxy.next_window(&rows).unwrap();
    assert_eq!(out.len(), 6);
    for (x, y) in out.iter().zip(&expected) {
        assert_eq!(x.len(), full.positions.len());
        let carried = proxy.transfer(y);
        for (a, b) in x.iter().zip(&carried) {
            assert!(a.distance(*b) < 1e-12);
        }
    }
    let imported = proxied.to_imported(&out[0], None);
    assert_eq!(imported.len(), full.links.len());
}

#[test]
fn vertex_ode_baseline_starts_at_rest_and_carries_its_state_across_windows() {
    let config = tiny_config(ModelKind::VertexOde);
    let varmap = VarMap::new();
    let fresh = TrjModel::new(
        config.clone(),
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let geo = geometry(&config);
    let ch = fresh.character(&geo).unwrap();
    let start = fresh.start_state(&geo).unwrap();
    let (out, _) = fresh
        .forward_window(&geo, &ch, &poses(8, 0.0), &start)
        .unwrap();
    let v = geo.surface.positions.len();
    assert_eq!(out.positions.dims(), &[8, v, 3]);
    let rest = geo
        .rest
        .unsqueeze(0)
        .unwrap()
        .broadcast_as((8, v, 3))
        .unwrap();
    assert!(
        max_diff(&out.positions, &rest) < 1e-6,
        "zero output layer: at rest"
    );
    let j0 = geo
        .j0
        .unsqueeze(0)
        .unwrap()
        .broadcast_as(out.jacobians.shape())
        .unwrap();
    assert!(
        max_diff(&out.jacobians, &j0) < 1e-4,
        "measured Jacobians of the rest pose"
    );

    let (model, _vm) = live_model(ModelKind::VertexOde, 5);
    let ch = model.character(&geo).unwrap();
    let start = model.start_state(&geo).unwrap();
    let p = poses(8, 0.3);
    let (whole, _) = model.forward_window(&geo, &ch, &p, &start).unwrap();
    assert!(
        max_diff(&whole.positions, &rest) > 1e-3,
        "a live model moves the vertices"
    );
    // The same eight frames as two windows of four: the state carries over exactly.
    let (a, mid) = model
        .forward_window(&geo, &ch, &p.narrow(0, 0, 4).unwrap(), &start)
        .unwrap();
    let (b, _) = model
        .forward_window(&geo, &ch, &p.narrow(0, 4, 4).unwrap(), &mid)
        .unwrap();
    let chained = Tensor::cat(&[&a.positions, &b.positions], 0).unwrap();
    assert!(max_diff(&whole.positions, &chained) < 1e-5);
    // The output is centred like the Poisson solve's: main centroid at the origin.
    let c = geo.solver.centroid(
        &whole
            .positions
            .get(7)
            .unwrap()
            .to_vec2::<f32>()
            .unwrap()
            .iter()
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect::<Vec<_>>(),
    );
    assert!(c.length() < 1e-5, "centroid {c}");
    // A primary-only entry point has nothing to run.
    assert!(model.primary_jacobians(&geo, &ch, &p).is_err());
}

#[test]
fn a_residual_that_reads_the_root_takes_it_after_the_pose_and_only_its_residual_changes() {
    use trj::motion::features::ROOT_MOTION_FEATURES;
    let config = ModelConfig {
        residual_root_motion: true,
        ..tiny_config(ModelKind::Trj)
    };
    assert_eq!(config.input_dim(), 5 + ROOT_MOTION_FEATURES);
    let (model, _vm) = live(config, 5);
    let geo = geometry(&model.config);
    let ch = model.character(&geo).unwrap();
    let state = WindowState::start(geo.face_count(), &Device::Cpu).unwrap();
    let root = |scale: f32| {
        let v: Vec<f32> = (0..6 * ROOT_MOTION_FEATURES)
            .map(|i| scale * (i as f32 * 0.11).cos())
            .collect();
        Tensor::from_vec(v, (6, ROOT_MOTION_FEATURES), &Device::Cpu).unwrap()
    };
    let inputs = |scale: f32| Tensor::cat(&[&poses(6, 0.3), &root(scale)], 1).unwrap();
    let (still, _) = model
        .forward_window(&geo, &ch, &inputs(0.0), &state)
        .unwrap();
    let (moving, _) = model
        .forward_window(&geo, &ch, &inputs(1.0), &state)
        .unwrap();
    // The root's motion reaches the residual and nothing else.
    assert_eq!(max_diff(&still.primary, &moving.primary), 0.0);
    assert!(max_diff(&still.residual, &moving.residual) > 1e-4);
    // The pose alone is refused with the widths named, not read as something else.
    let err = model
        .forward_window(&geo, &ch, &poses(6, 0.3), &state)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("{} input features", 5 + ROOT_MOTION_FEATURES)),
        "{err}"
    );
    // Only TRJ reads it: the same flag on NJF changes nothing.
    let njf = ModelConfig {
        residual_root_motion: true,
        ..tiny_config(ModelKind::Njf)
    };
    assert_eq!(njf.input_dim(), 5);
    // The engine refuses such weights with the reason, rather than feeding them wrong.
    let surface = geo.surface.clone();
    let refused = trj::runtime::inference::Animator::new(std::sync::Arc::new(model), surface);
    assert!(refused.unwrap_err().to_string().contains("root's motion"));
}

#[test]
fn configs_written_before_these_choices_read_as_euler_additive_and_without_leak() {
    let mut json = serde_json::to_value(ModelConfig::default()).unwrap();
    let map = json.as_object_mut().unwrap();
    map.remove("pose_encoding");
    map.remove("primary_output");
    map.remove("residual_leak");
    map.remove("residual_root_motion");
    map.insert("pose_dim".into(), 63.into());
    let old: ModelConfig = serde_json::from_value(json).unwrap();
    assert_eq!(old.pose_encoding, RotationEncoding::Euler);
    assert_eq!(old.primary_output, PrimaryOutput::Additive);
    assert_eq!(
        old.residual_leak, 0.0,
        "the paper's ODE, as those weights were trained"
    );
    assert!(!old.residual_root_motion, "the paper's inputs");
    // The default for new training: body-frame 6-D rotations, left-multiplied output.
    let new = ModelConfig::default();
    assert_eq!(new.pose_encoding, RotationEncoding::BodySixD);
    assert_eq!(new.pose_dim, new.pose_encoding.feature_len());
    assert_eq!(new.primary_output, PrimaryOutput::LeftMultiplied);
    assert!(new.residual_leak > 0.0);
}

#[test]
fn the_drift_sequence_replays_its_first_tenth_at_the_end_without_jumps() {
    use trj::learn::eval::drift_sequence;
    for (frames, length) in [(688, 2000), (180, 2000), (36, 2000), (2, 2000), (101, 1000)] {
        let idx = drift_sequence(frames, length);
        assert_eq!(idx.len(), length);
        assert!(idx.iter().all(|&i| i < frames), "{frames}: in the clip");
        assert!(
            idx.windows(2).all(|w| w[0].abs_diff(w[1]) == 1),
            "{frames}: one frame on at a time, no jump at the turns"
        );
        let tenth = length / 10;
        assert_eq!(
            idx[..tenth],
            idx[length - tenth..],
            "{frames}: the last tenth replays the first"
        );
    }
    // As much of the clip as fits: a 200-frame tenth takes a period of 200, 101 frames.
    assert_eq!(drift_sequence(688, 2000).iter().max(), Some(&100));
    assert_eq!(drift_sequence(36, 2000).iter().max(), Some(&25));
    assert_eq!(drift_sequence(1, 20), vec![0; 20]);
}

#[test]
fn v2v_by_region_groups_vertices_by_their_nearest_joint_and_averages_each_region() {
    use trj::learn::eval::{REGIONS, joint_region, region_v2v, vertex_regions};
    use trj::motion::skeleton::Joint;
    // Joints one metre apart on a line, a vertex 0.3 m past each: each takes its joint's
    // region.
    let joints: Vec<DVec3> = (0..22).map(|j| DVec3::new(j as f64, 0.0, 0.0)).collect();
    let rest: Vec<DVec3> = (0..22)
        .map(|j| DVec3::new(j as f64 + 0.3, 0.2, 0.0))
        .collect();
    let regions = vertex_regions(&rest, &joints).unwrap();
    let expected: Vec<usize> = Joint::ALL.into_iter().map(joint_region).collect();
    assert_eq!(regions, expected);
    assert_eq!(REGIONS[joint_region(Joint::Head)], "head");
    assert_eq!(REGIONS[joint_region(Joint::LeftWrist)], "arm");
    assert_eq!(REGIONS[joint_region(Joint::LeftFoot)], "shin_foot");
    assert_eq!(REGIONS[joint_region(Joint::RightKnee)], "thigh");
    // A figure that is not the 22-joint stick figure is refused.
    assert!(vertex_regions(&rest, &joints[..21]).is_err());
    // Each vertex off by (region + 1) cm, in a direction that turns from frame to frame.
    let (t, v) = (3, rest.len());
    let mut gt = Vec::new();
    let mut pred = Vec::new();
    for k in 0..t {
        for (i, p) in rest.iter().enumerate() {
            let dir = DVec3::new((i + k) as f64, 1.0, -2.0).normalize();
            let q = *p + dir * 0.01 * (regions[i] + 1) as f64;
            gt.extend([p.x as f32, p.y as f32, p.z as f32]);
            pred.extend([q.x as f32, q.y as f32, q.z as f32]);
        }
    }
    let gt = Tensor::from_vec(gt, (t, v, 3), &Device::Cpu).unwrap();
    let pred = Tensor::from_vec(pred, (t, v, 3), &Device::Cpu).unwrap();
    let per = region_v2v(&gt, &pred, &regions).unwrap();
    for (r, cm) in per.iter().enumerate() {
        assert!((cm - (r + 1) as f64).abs() < 1e-4, "{}: {cm}", REGIONS[r]);
    }
    // A region without vertices is NaN, not zero; mismatched inputs are errors.
    let no_arms: Vec<usize> = regions
        .iter()
        .map(|&r| if r == 2 { 1 } else { r })
        .collect();
    assert!(region_v2v(&gt, &pred, &no_arms).unwrap()[2].is_nan());
    assert!(region_v2v(&gt, &pred, &regions[1..]).is_err());
    assert!(region_v2v(&gt, &pred.narrow(0, 0, 2).unwrap(), &regions).is_err());
    assert!(region_v2v(&gt, &pred, &vec![REGIONS.len(); v]).is_err());
}

#[test]
fn sizes_no_network_can_have_are_refused_with_the_field_named() {
    assert!(ModelConfig::default().check().is_ok());
    assert!(tiny_config(ModelKind::Trj).check().is_ok());
    let refused = |c: ModelConfig| {
        let varmap = VarMap::new();
        TrjModel::new(
            c,
            VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
        )
        .unwrap_err()
        .to_string()
    };
    // Zero heads divided by zero before the check (the weights_load fuzz target).
    let e = refused(ModelConfig {
        attention_heads: 0,
        ..ModelConfig::default()
    });
    assert!(e.contains("attention_heads is 0"), "{e}");
    let e = refused(ModelConfig {
        attention_heads: 3,
        ..ModelConfig::default()
    });
    assert!(e.contains("does not split"), "{e}");
    let e = refused(ModelConfig {
        primary_widths: [64, 1 << 20, 32],
        ..ModelConfig::default()
    });
    assert!(e.contains("primary_widths[1]"), "{e}");
    let e = refused(ModelConfig {
        residual_leak: f64::NAN,
        ..ModelConfig::default()
    });
    assert!(e.contains("residual_leak"), "{e}");
}
