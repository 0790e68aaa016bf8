//! Generated bodies: clean closed surfaces for many seeds, the requested size and height,
//! their own topology each, typed errors for bad parameters; and the checks themselves
//! catch broken meshes. The rest pose a body is modelled in is measured from its arms.

use glam::DVec3;
use trj::mesh::{TriMesh, shapes};
use trj::synth::body::{MAX_FACES, MIN_FACES, sample_beta};
use trj::synth::check::{self, self_intersections, signed_volume, topology};
use trj::synth::{Beta, Body, BodyOptions, SynthError, Variant};

/// Small budget: the workspace crate runs at opt-level 0 in tests.
const FACES: usize = 900;

fn variant_for(seed: u64) -> Variant {
    match seed % 5 {
        0 => Variant::NON_HUMAN[(seed / 5) as usize % 4],
        _ => Variant::Human,
    }
}

#[test]
fn twenty_seeds_give_closed_oriented_genus_zero_bodies_of_the_right_size() {
    let mut previous: Option<Vec<[u32; 3]>> = None;
    for seed in 0..20u64 {
        let beta = sample_beta(seed, 0);
        let variant = variant_for(seed);
        let body = Body::generate(&BodyOptions {
            beta,
            variant,
            faces: FACES,
        })
        .unwrap_or_else(|e| panic!("seed {seed} ({variant:?}): {e}"));
        let mesh = &body.mesh;
        let report = topology(mesh);
        assert!(report.is_closed_manifold(), "seed {seed}: {report:?}");
        assert_eq!(report.boundary_edges, 0, "watertight");
        assert_eq!(report.nonmanifold_edges, 0, "2-manifold edges");
        assert_eq!(report.nonmanifold_vertices, 0, "2-manifold vertices");
        assert_eq!(report.misoriented_edges, 0, "consistent orientation");
        assert_eq!(report.components, 1);
        assert_eq!(report.euler_characteristic(), 2, "genus 0");
        assert!(signed_volume(mesh) > 0.0, "outward");
        assert_eq!(
            self_intersections(mesh),
            0,
            "seed {seed}: self-intersections"
        );
        // Size: at most the budget, not far below it.
        let f = mesh.triangles.len();
        assert!(
            f <= FACES && f as f64 >= 0.9 * FACES as f64,
            "seed {seed}: {f} faces"
        );
        // Conventions: feet on y = 0, exact height, centred in x, facing +Z (nose in front).
        let (lo, hi) = trj::mesh::bounds(&mesh.positions).unwrap();
        assert!(lo.y.abs() < 1e-12 && (hi.y - beta.height).abs() < 1e-9);
        assert!((lo.x + hi.x).abs() < 0.02, "seed {seed}: not centred in x");
        assert!(hi.x - lo.x > 1.2 * beta.height * 0.5, "arms out (T-pose)");
        let top = mesh
            .positions
            .iter()
            .copied()
            .max_by(|a, b| a.y.total_cmp(&b.y))
            .unwrap();
        assert!(top.x.abs() < 0.05, "the crown is on the midline");
        // Bodies are meshed on their own: different connectivity each time.
        if let Some(prev) = &previous {
            assert_ne!(
                prev, &mesh.triangles,
                "seed {seed}: same topology as before"
            );
        }
        previous = Some(mesh.triangles.clone());
        // The rig's stick joints lie inside the body's bounds.
        for j in body.rig.rest_joints() {
            assert!(j.cmpge(lo - DVec3::splat(1e-9)).all() && j.cmple(hi).all());
        }
    }
}

#[test]
fn heights_span_the_human_range_and_shapes_vary() {
    let betas: Vec<Beta> = (0..200).map(|i| sample_beta(7, i)).collect();
    let heights: Vec<f64> = betas.iter().map(|b| b.height).collect();
    let (lo, hi) = heights
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    assert!(lo >= 1.45 && hi <= 2.0, "{lo}..{hi}");
    assert!(lo < 1.6 && hi > 1.85, "the range is used: {lo}..{hi}");
    let weights: Vec<f64> = betas.iter().map(|b| b.weight).collect();
    assert!(weights.iter().any(|&w| w < 0.1) && weights.iter().any(|&w| w > 0.8));
    for b in &betas {
        b.validate().unwrap();
        assert!(b.normalized().iter().all(|x| (-1.0..=1.0).contains(x)));
    }
    // Sampling is a pure function of (seed, index).
    assert_eq!(sample_beta(7, 3), betas[3]);
    assert_ne!(sample_beta(8, 3), betas[3]);
}

#[test]
fn bad_parameters_are_typed_errors() {
    let generate = |beta: Beta, faces: usize| {
        Body::generate(&BodyOptions {
            beta,
            variant: Variant::Human,
            faces,
        })
    };
    let ok = Beta::default();
    let negative = Beta { height: -1.7, ..ok };
    assert!(matches!(
        generate(negative, FACES),
        Err(SynthError::InvalidBeta { name: "height", .. })
    ));
    let nan = Beta {
        weight: f64::NAN,
        ..ok
    };
    assert!(matches!(
        generate(nan, FACES),
        Err(SynthError::InvalidBeta { name: "weight", .. })
    ));
    let huge_head = Beta {
        head_size: 50.0,
        ..ok
    };
    assert!(matches!(
        generate(huge_head, FACES),
        Err(SynthError::InvalidBeta { .. })
    ));
    for faces in [0, MIN_FACES - 1, MAX_FACES + 1] {
        let e = generate(ok, faces).unwrap_err();
        assert!(matches!(e, SynthError::InvalidFaces(f) if f == faces));
        assert!(e.to_string().contains("face count"), "{e}");
    }
    assert!(matches!(
        trj::synth::dataset::plan_bodies(0, 0, 0),
        Err(SynthError::InvalidOption(_))
    ));
    assert!(matches!(
        trj::synth::dataset::plan_bodies(0, 2, 3),
        Err(SynthError::InvalidOption(_))
    ));
}

#[test]
fn the_checks_catch_holes_flips_pinches_handles_and_crossings() {
    let sphere = shapes::icosphere(2, 1.0);
    check::validate_closed_surface(&sphere).unwrap();

    let mut holed = sphere.clone();
    holed.triangles.pop();
    assert!(topology(&holed).boundary_edges > 0);
    assert!(check::validate_closed_surface(&holed).is_err());

    let mut flipped = sphere.clone();
    flipped.triangles[5].swap(1, 2);
    assert!(topology(&flipped).misoriented_edges > 0);
    assert!(check::validate_closed_surface(&flipped).is_err());

    let mut inside_out = sphere.clone();
    for t in &mut inside_out.triangles {
        t.swap(1, 2);
    }
    assert!(topology(&inside_out).is_closed_manifold());
    assert!(signed_volume(&inside_out) < 0.0);
    assert!(check::validate_closed_surface(&inside_out).is_err());

    // Two spheres touching at one shared vertex: a pinch.
    let a = sphere.clone();
    let top = (0..a.positions.len())
        .max_by(|&i, &j| a.positions[i].y.total_cmp(&a.positions[j].y))
        .unwrap();
    let shift = a.positions[top] * 2.0;
    let mut b = shapes::translated(&a, shift);
    // Mirror b vertically so its bottom vertex lands on a's top, then share that vertex.
    for p in &mut b.positions {
        p.y = 2.0 * a.positions[top].y - (p.y - shift.y) - a.positions[top].y + a.positions[top].y;
    }
    for t in &mut b.triangles {
        t.swap(1, 2);
    }
    let mut pinched = shapes::concat(&[a.clone(), b]);
    let n = a.positions.len() as u32;
    for t in pinched.triangles.iter_mut().skip(a.triangles.len()) {
        for i in t.iter_mut() {
            if *i == n + top as u32 {
                *i = top as u32;
            }
        }
    }
    let r = topology(&pinched);
    assert!(r.nonmanifold_vertices > 0 || r.unused_vertices > 0, "{r:?}");
    assert!(check::validate_closed_surface(&pinched).is_err());

    // A torus: closed and manifold, but genus 1.
    let torus = torus(24, 12, 1.0, 0.3);
    let r = topology(&torus);
    assert!(r.is_closed_manifold(), "{r:?}");
    assert_eq!(r.euler_characteristic(), 0);
    assert!(check::validate_closed_surface(&torus).is_err());

    // Two overlapping spheres: two components that cross each other.
    let crossing = shapes::concat(&[
        sphere.clone(),
        shapes::translated(&sphere, DVec3::new(0.43, 0.17, 0.09)),
    ]);
    assert!(self_intersections(&crossing) > 0);
    assert_eq!(self_intersections(&sphere), 0);
    assert!(check::validate_closed_surface(&crossing).is_err());
}

fn torus(nu: u32, nv: u32, big: f64, small: f64) -> TriMesh {
    let mut positions = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            let (u, v) = (
                i as f64 / nu as f64 * std::f64::consts::TAU,
                j as f64 / nv as f64 * std::f64::consts::TAU,
            );
            let r = big + small * v.cos();
            positions.push(DVec3::new(r * u.cos(), small * v.sin(), r * u.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % nu) * nv + (j % nv);
    let mut triangles = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            triangles.push([id(i, j), id(i, j + 1), id(i + 1, j)]);
            triangles.push([id(i + 1, j), id(i, j + 1), id(i + 1, j + 1)]);
        }
    }
    TriMesh {
        positions,
        triangles,
    }
}

#[test]
fn the_rest_pose_of_the_arms_is_measured_without_a_rig() {
    use trj::mesh::{PrepareOptions, Surface};
    use trj::motion::{RestPose, Skeleton};
    // Bodies skinned by their own rigs into A-poses, then prepared as the engine prepares a
    // mesh (scaled to the canonical height, feet on the ground).
    for seed in [3, 8, 21] {
        let body = Body::generate(&BodyOptions {
            beta: sample_beta(seed, 0),
            variant: Variant::Human,
            faces: 1500,
        })
        .unwrap();
        for degrees in [0.0f64, 30.0, 50.0] {
            let a_pose = RestPose::arms_down(degrees).unwrap();
            let mesh = body.posed(&a_pose.to_frame(&Skeleton::canonical()));
            let surface = Surface::prepare(&mesh, &PrepareOptions::default()).unwrap();
            let estimate = RestPose::estimate(&surface.positions, &surface.faces);
            let measured = estimate
                .measured()
                .unwrap_or_else(|| panic!("seed {seed}, {degrees}: the arms were not measured"));
            if degrees == 0.0 {
                assert!(
                    measured.is_t_pose(),
                    "seed {seed}: {:?}",
                    measured.arm_degrees()
                );
            }
            for d in measured.arm_degrees() {
                assert!((d - degrees).abs() < 4.0, "seed {seed}, {degrees}: {d}");
            }
        }
    }
    // What is not a human with its arms down keeps the T-pose: a duck, a cow, a fox. The
    // artist's CesiumMan is modelled with its arms some 23 degrees down.
    let assets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/avatars");
    for (file, down) in [
        ("bob.obj", None),
        ("spot.obj", None),
        ("Fox.glb", None),
        ("CesiumMan.glb", Some(23.0)),
    ] {
        let imported = trj::mesh::load(assets.join(file)).unwrap();
        let options = PrepareOptions {
            convention: imported.convention,
            ..PrepareOptions::default()
        };
        let surface = Surface::prepare(&imported.mesh, &options).unwrap();
        // (Finding no arms, the estimate says it cannot tell, and the mesh is read as it is.)
        let measured = RestPose::estimate(&surface.positions, &surface.faces).pose();
        match down {
            None => assert!(measured.is_t_pose(), "{file}: {:?}", measured.arm_degrees()),
            Some(expected) => {
                for d in measured.arm_degrees() {
                    assert!((d - expected).abs() < 3.0, "{file}: {d}");
                }
            }
        }
    }
}

#[test]
fn an_a_posed_body_turned_back_face_by_face_lands_on_its_t_pose() {
    use candle_core::Device;
    use trj::mesh::{PrepareOptions, Surface};
    use trj::motion::{RestPose, Skeleton};
    use trj::nn::model::{CharacterGeometry, ModelConfig};
    let body = Body::generate(&BodyOptions {
        beta: sample_beta(5, 0),
        variant: Variant::Human,
        faces: 1500,
    })
    .unwrap();
    let faces = &body.mesh.triangles;
    let centroids = |p: &[DVec3]| -> Vec<DVec3> {
        faces
            .iter()
            .map(|f| f.iter().map(|&k| p[k as usize]).sum::<DVec3>() / 3.0)
            .collect()
    };
    let t_pose = centroids(&body.mesh.positions);
    for degrees in [30.0, 45.0, 60.0] {
        let a_pose = RestPose::arms_down(degrees).unwrap();
        let posed = body
            .posed(&a_pose.to_frame(&Skeleton::canonical()))
            .positions;
        let turns = a_pose.face_turns(&posed, faces);
        let (mut moved, mut before, mut after) = (0, 0.0, 0.0);
        for ((c, t), turn) in centroids(&posed).iter().zip(&t_pose).zip(&turns) {
            let (b, a) = (c.distance(*t), turn.apply(*c).distance(*t));
            if b > 0.02 {
                moved += 1;
                before += b;
                after += a;
            } else {
                // What the A-pose leaves in place stays there.
                assert!(a < b + 0.01, "{degrees}: a still face moved {a} m");
            }
        }
        let (before, after) = (before / moved as f64, after / moved as f64);
        eprintln!("{degrees} degrees: {moved} faces moved {before:.3} m, turned back {after:.3} m");
        assert!(moved > 100, "{moved}");
        assert!(after < 0.15 * before, "{degrees}: {after} against {before}");
    }
    // The T-pose turns nothing, and nor does an empty mesh.
    let still = RestPose::T_POSE.face_turns(&body.mesh.positions, faces);
    assert!(still.iter().all(|t| t.apply(DVec3::ONE) == DVec3::ONE));
    assert!(
        RestPose::arms_down(40.0)
            .unwrap()
            .face_turns(&[], &[])
            .is_empty()
    );

    // The networks' inputs: turned back, then the T-pose again gives the mesh's own.
    let config = ModelConfig::default();
    let options = PrepareOptions {
        height: None,
        ..PrepareOptions::default()
    };
    let a_pose = RestPose::arms_down(45.0).unwrap();
    let posed = body.posed(&a_pose.to_frame(&Skeleton::canonical()));
    let surface = Surface::prepare(&posed, &options).unwrap();
    let mut geometry = CharacterGeometry::new(surface, &config, &Device::Cpu).unwrap();
    let own = |g: &CharacterGeometry| {
        let p: Vec<f32> = g.points.flatten_all().unwrap().to_vec1().unwrap();
        let j: Vec<f32> = g.j0.flatten_all().unwrap().to_vec1().unwrap();
        (p, j)
    };
    let original = own(&geometry);
    geometry.set_rest_pose(&a_pose).unwrap();
    let turned = own(&geometry);
    assert_ne!(turned.1, original.1);
    // Every rest frame is still a rotation.
    for m in turned.1.chunks(9) {
        let m = glam::DMat3::from_cols_array(&std::array::from_fn(|i| m[i] as f64));
        let e = (m * m.transpose() - glam::DMat3::IDENTITY).to_cols_array();
        assert!(e.iter().all(|x| x.abs() < 1e-5), "{m}");
    }
    geometry.set_rest_pose(&RestPose::T_POSE).unwrap();
    assert_eq!(own(&geometry), original);
}
