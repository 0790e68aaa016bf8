//! The proxy on a generated body in motion: the wrap deformer carries the ground truth of a
//! decimated copy back to the full surface within a few millimetres, far closer than letting
//! each vertex follow its nearest proxy vertex.

use glam::DVec3;
use trj::mesh::{PrepareOptions, Surface};
use trj::motion::{ImportOptions, retarget::import_bvh_file};
use trj::runtime::proxy::{Proxy, transfer_error};
use trj::synth::sequence::SequenceIds;
use trj::synth::{Body, BodyOptions, Sequence, SequenceOptions, Variant, body::sample_beta};

#[test]
fn proxy_transfer_of_ground_truth_stays_close_to_the_full_surface() {
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(99, 0),
        variant: Variant::Human,
        faces: 3000,
    })
    .unwrap();
    let clip = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../assets/motions/walk/cmu_02_01_walk.bvh");
    let motion = import_bvh_file(&clip, &ImportOptions::default())
        .expect("shipped clip imports")
        .motion;
    let motion = motion.trim_frames(0, 24).unwrap();
    let ids = SequenceIds {
        body: "proxy".into(),
        clip: "walk".into(),
        category: "walk".into(),
        split: "test".into(),
    };
    let seq = Sequence::simulate(&body, &motion, ids, &SequenceOptions::default()).unwrap();
    let options = PrepareOptions {
        height: None,
        ..PrepareOptions::default()
    };
    let full = Surface::prepare(&body.mesh, &options).unwrap();
    let frames: Vec<Vec<DVec3>> = (0..seq.frames())
        .step_by(4)
        .map(|t| full.gather(&seq.frame_positions_f64(t)))
        .collect();
    let proxy = Proxy::build(&full, 1000).unwrap();
    assert!(proxy.surface.faces.len() <= 1100);
    let wrap = transfer_error(&proxy, &full.faces, &frames);
    eprintln!("3,000-face body through a 1,000-face proxy: {wrap:?}");

    // The naive transfer: every vertex moves with its nearest proxy vertex.
    let nearest: Vec<usize> = full
        .positions
        .iter()
        .map(|p| {
            (0..proxy.surface.positions.len())
                .min_by(|&a, &b| {
                    let (da, db) = (
                        proxy.surface.positions[a].distance_squared(*p),
                        proxy.surface.positions[b].distance_squared(*p),
                    );
                    da.total_cmp(&db)
                })
                .unwrap()
        })
        .collect();
    let mut naive = 0.0;
    for frame in &frames {
        let moved = proxy.restrict(frame);
        for (i, p) in frame.iter().enumerate() {
            let k = nearest[i];
            let q = moved[k] + (full.positions[i] - proxy.surface.positions[k]);
            naive += q.distance(*p);
        }
    }
    let naive_cm = 100.0 * naive / (frames.len() * full.positions.len()) as f64;
    eprintln!("nearest proxy vertex: {naive_cm:.3} cm");
    // Measured: 0.10 cm mean, 1.5 cm at worst (an armpit fold), 1.1 degrees; nearest
    // vertex 0.8 cm.
    assert!(wrap.v2v_cm < 0.2, "wrap adds {:.3} cm", wrap.v2v_cm);
    assert!(wrap.max_cm < 3.0, "{wrap:?}");
    assert!(
        wrap.v2v_cm < 0.25 * naive_cm,
        "{wrap:?} vs naive {naive_cm}"
    );
    assert!(wrap.normal_deg < 3.0, "{wrap:?}");
}
