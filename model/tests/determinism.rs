//! The same mesh, clip and weights give the same vertices, bit for bit: run after run, and
//! whatever number of threads the windows are computed on (the per-face stages split the
//! surface into chunks by the thread count and the Poisson solve splits its right-hand
//! sides between threads; every face and every column is computed alone, so neither split
//! may show).

use std::sync::Arc;

use candle_core::Device;
use glam::{DQuat, DVec3};
use trj::mesh::{PrepareOptions, Surface};
use trj::motion::{Frame, Motion, Skeleton};
use trj::runtime::inference::Animator;
use trj::synth::{Beta, Body, BodyOptions, Variant};
use trj::weights::Shipped;

/// Two windows of arms and knees swinging, the body turning as it goes.
fn clip() -> Motion {
    let skeleton = Skeleton::canonical();
    let rest = Frame::rest(&skeleton);
    let frames = (0..40)
        .map(|k| {
            let t = k as f64 / 30.0;
            let mut f = rest;
            f.rotations[0] = DQuat::from_rotation_y(0.4 * t);
            for (j, amount) in [(16, 0.9), (17, -0.9), (4, 0.6), (5, -0.4)] {
                f.rotations[j] = DQuat::from_rotation_z(amount * (2.0 * t).sin());
            }
            f.root = rest.root + DVec3::new(0.0, 0.02 * (4.0 * t).sin(), 0.3 * t);
            f
        })
        .collect();
    Motion::new(30.0, skeleton, frames).unwrap()
}

/// Every vertex of every frame of the clip, from a fresh animator, as bits.
fn run(model: &Arc<trj::nn::model::TrjModel>, surface: &Surface, motion: &Motion) -> Vec<u64> {
    let mut animator = Animator::new(model.clone(), surface.clone()).unwrap();
    animator
        .animate(motion.frames())
        .unwrap()
        .iter()
        .flatten()
        .flat_map(|p| p.to_array())
        .map(f64::to_bits)
        .collect()
}

#[test]
fn the_same_inputs_give_the_same_bits_on_any_number_of_threads() {
    let (model, _) = Shipped::Trj.load(&Device::Cpu).unwrap();
    let model = Arc::new(model);
    // Over the chunk size, so the surface is split differently for each thread count.
    let body = Body::generate(&BodyOptions {
        beta: Beta::default(),
        variant: Variant::Human,
        faces: 900,
    })
    .unwrap();
    let surface = Surface::prepare(&body.mesh, &PrepareOptions::default()).unwrap();
    assert!(surface.faces.len() > trj::nn::model::FACE_CHUNK);
    let motion = clip();
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run(&model, &surface, &motion))
    };
    let first = on(1);
    assert_eq!(first.len(), motion.len() * surface.positions.len() * 3);
    assert!(first.iter().all(|&b| f64::from_bits(b).is_finite()));
    assert_eq!(on(1), first, "a second run on one thread");
    for threads in [2, 3] {
        assert!(on(threads) == first, "{threads} threads differ from one");
    }
}
