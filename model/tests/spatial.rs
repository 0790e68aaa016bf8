//! The spatial integrator on closed-form and real meshes: Poisson round trips, the adjoint,
//! attached parts, WKS against a dense solver, and the malformed-mesh corpus.

use faer::Mat;
use glam::{DMat3, DVec3};
use trj::mesh::{self, MeshError, PrepareOptions, Surface, TriMesh, shapes};
use trj::spatial::geometry::{self, SparseMatrix};
use trj::spatial::jacobians::JacobianOperator;
use trj::spatial::poisson::PoissonSolver;
use trj::spatial::wks::{self, WksOptions};

/// A smooth non-rigid deformation: twist about Y, a bend in the XY plane, and a varying
/// anisotropic scale. Defined on the canonical frame (about 1.7 m tall).
fn deform(p: DVec3) -> DVec3 {
    let twist = DMat3::from_rotation_y(0.8 * p.y);
    let q = twist * p;
    let s = DVec3::new(
        1.0 + 0.2 * (2.0 * p.y).sin(),
        1.0 + 0.1 * p.x,
        1.0 - 0.15 * (1.5 * p.z).cos(),
    );
    let q = q * s;
    let bend = DMat3::from_rotation_z(0.4 * p.y * p.y);
    bend * q + DVec3::new(0.3, -0.2, 1.1)
}

fn prepared(mesh: &TriMesh) -> Surface {
    Surface::prepare(mesh, &PrepareOptions::default()).expect("prepares")
}

/// Relative error of the main component and the max error over the others.
fn round_trip(surface: &Surface) -> (f64, f64) {
    let solver =
        PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
    let op = JacobianOperator::new(&surface.positions, &surface.faces);
    let target: Vec<DVec3> = surface.positions.iter().map(|&p| deform(p)).collect();
    let rebuilt = solver.solve(&op.jacobians(&target), solver.centroid(&target));
    let c = solver.centroid(&target);
    let (mut err, mut norm, mut other) = (0.0, 0.0, 0.0f64);
    for (v, (&a, &b)) in rebuilt.iter().zip(&target).enumerate() {
        if surface.components.of_vertex[v] == 0 {
            err += a.distance_squared(b);
            norm += b.distance_squared(c);
        } else {
            other = other.max(a.distance(b));
        }
    }
    ((err / norm).sqrt(), other)
}

#[test]
fn jacobians_of_a_smooth_deformation_integrate_back_exactly() {
    let surface = prepared(&shapes::icosphere(3, 1.0));
    let (rel, _) = round_trip(&surface);
    assert!(rel < 1e-10, "relative error {rel}");
}

#[test]
fn real_meshes_round_trip_and_import_as_one_main_part() {
    let cases = [
        ("characters/CesiumMan.glb", None),
        ("characters/Fox.glb", None),
        ("characters/RiggedSimple.glb", None),
        ("meshes/spot.obj", None),
        ("meshes/bob_tri.obj", None),
        ("meshes/makehuman_base_hm08.obj", Some("body")),
    ];
    for (file, part) in cases {
        let Some(path) = trj::learn::data::shared_file(file) else {
            return;
        };
        let imported = mesh::load(&path).unwrap();
        let source = match part {
            Some(name) => imported.select_parts(|n| n == name).unwrap(),
            None => imported.mesh.clone(),
        };
        let surface = prepared(&source);
        let (rel, other) = round_trip(&surface);
        assert!(rel < 1e-5, "{file}: relative error {rel}");
        let total: f64 = surface.components.areas.iter().sum();
        let main_share = surface.components.areas[0] / total;
        // Characters with seams must weld to one body: the main component carries the mesh.
        assert!(
            main_share > 0.9,
            "{file}: main component only {main_share:.3} of the area"
        );
        assert!(other < 0.05, "{file}: a secondary part drifted {other} m");
        if file.contains("CesiumMan") || part.is_some() {
            assert_eq!(
                surface.components.count(),
                1,
                "{file} welds into one component"
            );
        }
        if file.contains("CesiumMan") {
            assert!(
                surface.report.welded_vertices < surface.report.imported_vertices,
                "{file} had seams to weld"
            );
        }
    }
}

/// A head with two eyes: separate components that must stay attached.
fn head_with_eyes() -> TriMesh {
    let head = shapes::icosphere(3, 0.5);
    let eye = shapes::icosphere(1, 0.06);
    shapes::concat(&[
        shapes::translated(&head, DVec3::new(0.0, 1.0, 0.0)),
        shapes::translated(&eye, DVec3::new(0.18, 1.1, 0.5)),
        shapes::translated(&eye, DVec3::new(-0.18, 1.1, 0.5)),
    ])
}

/// The head with eyes as a surface, kept in its own frame (no normalisation).
fn head_with_eyes_surface() -> Surface {
    let options = PrepareOptions {
        height: None,
        ..Default::default()
    };
    Surface::prepare(&head_with_eyes(), &options).unwrap()
}

#[test]
fn separate_parts_stay_attached_to_the_head() {
    let surface = head_with_eyes_surface();
    assert_eq!(surface.components.count(), 3);
    let solver =
        PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
    let op = JacobianOperator::new(&surface.positions, &surface.faces);
    // A rigid motion moves the eyes exactly with the head.
    let r = DMat3::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.9);
    let rigid: Vec<DVec3> = surface
        .positions
        .iter()
        .map(|&p| r * p + DVec3::new(1.0, 0.5, -2.0))
        .collect();
    let x = solver.solve(&op.jacobians(&rigid), solver.centroid(&rigid));
    let worst = x
        .iter()
        .zip(&rigid)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "rigid motion error {worst}");
    // Under a smooth non-rigid deformation they stay close to where it takes them.
    let target: Vec<DVec3> = surface.positions.iter().map(|&p| deform(p)).collect();
    let x = solver.solve(&op.jacobians(&target), solver.centroid(&target));
    for (v, (a, b)) in x.iter().zip(&target).enumerate() {
        if surface.components.of_vertex[v] > 0 {
            assert!(
                a.distance(*b) < 0.02,
                "eye vertex {v} off by {}",
                a.distance(*b)
            );
        }
    }
}

/// A deterministic pseudo-random sequence in [-1, 1].
fn noise(i: usize) -> f64 {
    let x = ((i as f64 + 1.0) * 12.9898).sin() * 43758.5453;
    2.0 * (x - x.floor()) - 1.0
}

#[test]
fn adjoint_is_the_transpose_and_matches_finite_differences() {
    let surface = head_with_eyes_surface();
    let solver =
        PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
    let op = JacobianOperator::new(&surface.positions, &surface.faces);
    let f = op.face_count();
    let j: Vec<DMat3> = op.jacobians(
        &surface
            .positions
            .iter()
            .map(|&p| deform(p))
            .collect::<Vec<_>>(),
    );
    let dj: Vec<DMat3> = (0..f)
        .map(|i| DMat3::from_cols_array(&std::array::from_fn(|k| noise(9 * i + k))))
        .collect();
    let g: Vec<DVec3> = (0..solver.vertex_count())
        .map(|v| DVec3::new(noise(3 * v + 7), noise(3 * v + 8), noise(3 * v + 9)))
        .collect();
    // Linear part: <g, S dJ> = <S^T g, dJ>.
    let sdj = solver.solve(&dj, DVec3::ZERO);
    let lhs: f64 = g.iter().zip(&sdj).map(|(a, b)| a.dot(*b)).sum();
    let adj = solver.adjoint(&g);
    let rhs: f64 = adj.iter().zip(&dj).map(|(a, b)| dot(a, b)).sum();
    assert!(
        (lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0),
        "{lhs} vs {rhs}"
    );
    // A nonlinear loss: |X - T|^2 against a target, by central differences.
    let target: Vec<DVec3> = surface.positions.iter().map(|&p| p * 1.1).collect();
    let loss = |j: &[DMat3]| -> f64 {
        let x = solver.solve(j, DVec3::new(0.0, 1.0, 0.0));
        x.iter()
            .zip(&target)
            .map(|(a, b)| a.distance_squared(*b))
            .sum()
    };
    let x = solver.solve(&j, DVec3::new(0.0, 1.0, 0.0));
    let grad_x: Vec<DVec3> = x
        .iter()
        .zip(&target)
        .map(|(a, b)| 2.0 * (*a - *b))
        .collect();
    let grad_j = solver.adjoint(&grad_x);
    // The loss is quadratic in J, so central differences are exact up to rounding: a large
    // step keeps rounding small.
    let h = 1e-2;
    for probe in 0..12 {
        let face = (probe * 7919) % f;
        let (col, row) = (probe % 3, (probe / 3) % 3);
        let mut plus = j.clone();
        let mut minus = j.clone();
        plus[face].col_mut(col)[row] += h;
        minus[face].col_mut(col)[row] -= h;
        let fd = (loss(&plus) - loss(&minus)) / (2.0 * h);
        let an = grad_j[face].col(col)[row];
        assert!(
            (fd - an).abs() < 1e-7 * an.abs().max(1e-3),
            "face {face} ({row},{col}): fd {fd} vs adjoint {an}"
        );
    }
}

fn dot(a: &DMat3, b: &DMat3) -> f64 {
    a.to_cols_array()
        .iter()
        .zip(b.to_cols_array())
        .map(|(x, y)| x * y)
        .sum()
}

#[test]
fn batched_frames_and_adjoints_equal_single_ones() {
    // Batches go through faer's solve and single frames through the solver's own kernel.
    // 4 frames of a small mesh; a whole window (32 frames) of 2,562 vertices, 96 right-hand
    // sides: large enough that the columns split across threads (where there are several);
    // 10,242 vertices, whose frames are solved with a supernodal factor and single frames
    // with a second, simplicial one.
    for (subdivisions, count, step) in [(2, 4, 0.1), (4, 32, 0.02), (5, 3, 0.1)] {
        let surface = prepared(&shapes::icosphere(subdivisions, 1.0));
        let solver =
            PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
        assert_eq!(
            solver.single_frame_nonzeros().is_some(),
            subdivisions == 5,
            "a separate single-frame factor on the large mesh only"
        );
        let op = JacobianOperator::new(&surface.positions, &surface.faces);
        let frames: Vec<Vec<DVec3>> = (0..count)
            .map(|t| {
                surface
                    .positions
                    .iter()
                    .map(|&p| deform(p * (1.0 + step * t as f64)))
                    .collect()
            })
            .collect();
        let js: Vec<DMat3> = frames.iter().flat_map(|x| op.jacobians(x)).collect();
        let cs: Vec<DVec3> = frames.iter().map(|x| solver.centroid(x)).collect();
        let batch = solver.solve_frames(&js, &cs);
        for (t, x) in frames.iter().enumerate() {
            let single = solver.solve(&op.jacobians(x), cs[t]);
            let n = solver.vertex_count();
            for (i, (a, b)) in batch[t * n..(t + 1) * n].iter().zip(&single).enumerate() {
                assert!(a.distance(*b) < 1e-12, "frame {t} vertex {i}");
            }
            assert!(single[0].distance(x[0]) < 1e-6, "frame {t} round trip");
        }
        let (n, f) = (solver.vertex_count(), solver.face_count());
        let grads: Vec<DVec3> = (0..count * n)
            .map(|i| DVec3::new(noise(i), noise(i + 1), noise(i + 2)))
            .collect();
        let batch = solver.adjoint_frames(&grads, count);
        for t in 0..count {
            let single = solver.adjoint(&grads[t * n..(t + 1) * n]);
            for (i, (a, b)) in batch[t * f..(t + 1) * f].iter().zip(&single).enumerate() {
                assert!(a.abs_diff_eq(*b, 1e-10), "adjoint frame {t} face {i}");
            }
        }
    }
}

/// The pencil `wks::eigenpairs` solves, on the mesh scaled to unit area: `L`, the lumped
/// mass and the dense `M^{-1/2} L M^{-1/2}`, with the latter's eigenvalues ascending.
fn dense_pencil(pos: &[DVec3], faces: &[[u32; 3]]) -> (SparseMatrix, Vec<f64>, Vec<f64>) {
    let area: f64 = geometry::face_areas(pos, faces).iter().sum();
    let scaled: Vec<DVec3> = pos.iter().map(|&p| p / area.sqrt()).collect();
    let l = geometry::cotan_laplacian(&scaled, faces);
    let mass = geometry::lumped_mass(&scaled, faces);
    let n = pos.len();
    let mut a = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for (i, v) in l.as_ref().row_idx_of_col(j).zip(l.as_ref().val_of_col(j)) {
            a[(i, j)] += v / (mass[i] * mass[j]).sqrt();
        }
    }
    let mut values = a
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .unwrap()
        .to_vec();
    values.sort_by(f64::total_cmp);
    (l, mass, values)
}

/// An irregular blob: a sphere with a smooth random radial bump, so no eigenvalue is exactly
/// repeated. 642 vertices: the eigensolver's dense path.
fn blob() -> TriMesh {
    let mut m = shapes::icosphere(3, 1.0);
    for p in &mut m.positions {
        let bump = 1.0 + 0.15 * (3.0 * p.x + 1.0).sin() * (2.0 * p.y).cos() + 0.1 * p.z * p.z;
        *p = DVec3::new(1.3 * p.x, 0.8 * p.y, p.z) * bump;
    }
    m
}

#[test]
fn wks_eigenvalues_match_a_dense_solver() {
    let m = blob();
    let (pos, faces) = (&m.positions, &m.triangles);
    let k = 20;
    let sparse = wks::eigenpairs(pos, faces, k, 1).unwrap();
    // Dense reference on the same unit-area scaling: M^{-1/2} L M^{-1/2}.
    let (_, mass, dense) = dense_pencil(pos, faces);
    let n = pos.len();
    assert!(dense[0].abs() < 1e-9);
    for i in 0..k {
        let (s, d) = (sparse.values[i], dense[i + 1]);
        assert!(
            (s - d).abs() < 1e-6 * d,
            "eigenvalue {i}: sparse {s} dense {d}"
        );
    }
    // M-orthonormal eigenvectors.
    for i in 0..3 {
        let norm: f64 = (0..n)
            .map(|v| mass[v] * sparse.vectors[(v, i)].powi(2))
            .sum();
        assert!(
            (norm - 1.0).abs() < 1e-6,
            "eigenvector {i} has M-norm {norm}"
        );
    }
}

#[test]
fn wks_is_invariant_under_rigid_motion_and_uniform_scale() {
    let m = blob();
    let opts = WksOptions {
        eigenpairs: 24,
        energies: 32,
        ..Default::default()
    };
    let a = wks::wks_faces(&m.positions, &m.triangles, 1, &opts).unwrap();
    let r = DMat3::from_axis_angle(DVec3::new(1.0, -0.4, 0.3).normalize(), 2.1);
    let moved: Vec<DVec3> = m
        .positions
        .iter()
        .map(|&p| 3.7 * (r * p) + DVec3::new(5.0, -2.0, 9.0))
        .collect();
    let b = wks::wks_faces(&moved, &m.triangles, 1, &opts).unwrap();
    let mut worst = 0.0f64;
    for i in 0..a.nrows() {
        for e in 0..a.ncols() {
            worst = worst.max((a[(i, e)] - b[(i, e)]).abs() / a[(i, e)].abs().max(1e-12));
        }
    }
    assert!(worst < 1e-6, "relative WKS change {worst}");
    // The signature is informative: it varies over the surface.
    let col: Vec<f64> = (0..a.nrows()).map(|i| a[(i, 5)]).collect();
    let (lo, hi) = col
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
    assert!(hi > 1.1 * lo, "WKS is flat: {lo}..{hi}");
}

#[test]
fn malformed_meshes_give_their_errors() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mesh_bad");
    let expect: &[(&str, fn(&MeshError) -> bool)] = &[
        ("empty.obj", |e| matches!(e, MeshError::Empty { .. })),
        ("index_out_of_range.obj", |e| {
            matches!(e, MeshError::IndexOutOfRange { .. } | MeshError::Obj(_))
        }),
        ("nan_position.obj", |e| {
            matches!(e, MeshError::NonFinite { .. } | MeshError::Obj(_))
        }),
        ("inf_position.obj", |e| {
            matches!(e, MeshError::NonFinite { .. } | MeshError::Obj(_))
        }),
        (
            "lines_only.obj",
            |e| matches!(e, MeshError::Empty { detail } if detail.contains("lines")),
        ),
        ("all_degenerate.obj", |e| {
            matches!(e, MeshError::AllDegenerate(1))
        }),
        ("garbage_number.obj", |e| matches!(e, MeshError::Obj(_))),
        ("single_point.obj", |e| {
            matches!(e, MeshError::DegenerateExtent { .. })
        }),
        ("huge_claim.gltf", |e| {
            matches!(
                e,
                MeshError::Truncated {
                    claimed: 2_000_000_000,
                    ..
                }
            )
        }),
        ("truncated_json.gltf", |e| matches!(e, MeshError::Gltf(_))),
        ("bad_header.glb", |e| matches!(e, MeshError::Gltf(_))),
        ("not_a_mesh.gltf", |e| {
            matches!(e, MeshError::NotGltf { .. })
        }),
        ("accessor_overrun.gltf", |e| {
            matches!(e, MeshError::Truncated { .. })
        }),
        ("index_out_of_range.gltf", |e| {
            matches!(e, MeshError::IndexOutOfRange { index: 9, .. })
        }),
        (
            "points_only.gltf",
            |e| matches!(e, MeshError::Empty { detail } if detail.contains("point")),
        ),
        ("missing_buffer.gltf", |e| matches!(e, MeshError::Gltf(_))),
        // Found by the gltf_clip fuzz target: the parser itself panicked on it.
        (
            "position_accessor_out_of_range.gltf",
            |e| matches!(e, MeshError::Gltf(m) if m.contains("accessor 5")),
        ),
        ("short_bin_chunk.glb", |e| {
            matches!(e, MeshError::Truncated { .. })
        }),
        ("unsupported.stl", |e| {
            matches!(
                e,
                MeshError::Io { .. } | MeshError::UnsupportedFormat { .. }
            )
        }),
    ];
    for (name, check) in expect {
        let result = mesh::load(dir.join(name))
            .and_then(|m| Surface::prepare(&m.mesh, &PrepareOptions::default()));
        match result {
            Ok(s) => panic!("{name}: accepted ({} faces)", s.faces.len()),
            Err(e) => {
                assert!(check(&e), "{name}: unexpected error {e:?}");
                assert!(!e.to_string().is_empty());
                eprintln!("{name}: {e}");
            }
        }
    }
}

#[test]
fn welding_merges_seams_and_keeps_the_map_back() {
    // A grid whose two halves are split along a seam (duplicated vertices).
    let left = shapes::grid(4, 4, 1.0, 1.0);
    let right = shapes::translated(&shapes::grid(4, 4, 1.0, 1.0), DVec3::X);
    let mut seamed = shapes::concat(&[left, right]);
    // Lift it so the normalisation has a height to work with.
    for (i, p) in seamed.positions.iter_mut().enumerate() {
        p.y = 0.1 * (p.x * 3.0).sin() + 0.01 * (i % 2) as f64 * 0.0;
    }
    let surface = Surface::prepare(
        &seamed,
        &PrepareOptions {
            height: None,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(surface.report.imported_vertices, 50);
    assert_eq!(
        surface.report.welded_vertices, 45,
        "the five seam vertices merge"
    );
    assert_eq!(surface.components.count(), 1);
    let expanded = surface.expand(&surface.positions);
    for (a, b) in expanded.iter().zip(&seamed.positions) {
        assert!(a.distance(*b) < 1e-12);
    }
    // Degenerate triangles drop out, and their lone vertex follows its neighbour.
    let mut with_sliver = seamed.clone();
    // A vertex on the edge 0-1: the triangle through it has no area.
    with_sliver
        .positions
        .push(seamed.positions[0].lerp(seamed.positions[1], 1e-3));
    let extra = (with_sliver.positions.len() - 1) as u32;
    with_sliver.triangles.push([0, 1, extra]);
    with_sliver.triangles.push([0, 0, 1]);
    let s = Surface::prepare(
        &with_sliver,
        &PrepareOptions {
            height: None,
            weld_tolerance: 1e-12,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(s.report.degenerate_triangles, 2);
    assert_eq!(s.report.unreferenced_vertices, 1);
    let link = s.links[extra as usize];
    assert!(
        (s.positions[link.vertex as usize] + link.offset - with_sliver.positions[extra as usize])
            .length()
            < 1e-15
    );
}

/// The iterative path (over 1,500 vertices) against a dense solve of the same pencil: the
/// eigenvalues, and the vectors' M-orthonormality and residuals.
#[test]
fn the_iterative_eigensolver_matches_a_dense_one() {
    // Just over the dense limit: the dense reference is slow in debug builds.
    let surface = prepared(&shapes::blob(16));
    let (pos, faces) = (&surface.positions, &surface.faces);
    let n = pos.len();
    assert!(n > 1500, "{n} vertices take the dense path");
    let k = 32;
    let pairs = wks::eigenpairs(pos, faces, k, 1).unwrap();
    let (l, mass, reference) = dense_pencil(pos, faces);
    for i in 0..k {
        let (s, d) = (pairs.values[i], reference[i + 1]);
        assert!(
            (s - d).abs() < 1e-7 * d,
            "eigenvalue {i}: iterative {s} dense {d}"
        );
        // L phi = lambda M phi, and phi^T M phi = 1.
        let phi: Vec<f64> = (0..n).map(|r| pairs.vectors[(r, i)]).collect();
        let mut lphi = vec![0.0; n];
        for j in 0..n {
            for (r, v) in l.as_ref().row_idx_of_col(j).zip(l.as_ref().val_of_col(j)) {
                lphi[r] += v * phi[j];
            }
        }
        let (mut residual, mut norm, mut mass_norm) = (0.0, 0.0, 0.0);
        for r in 0..n {
            residual += (lphi[r] - s * mass[r] * phi[r]).powi(2) / mass[r];
            norm += (s * mass[r] * phi[r]).powi(2) / mass[r];
            mass_norm += mass[r] * phi[r] * phi[r];
        }
        assert!(
            (mass_norm - 1.0).abs() < 1e-8,
            "vector {i}: M-norm {mass_norm}"
        );
        assert!(
            (residual / norm).sqrt() < 1e-3,
            "vector {i}: relative residual {}",
            (residual / norm).sqrt()
        );
    }
}

/// The iterative path for the model's 32 eigenpairs on two larger meshes (faer's Lanczos,
/// used before, never returned on these with a Krylov space of twice the pairs). Run on a
/// thread so that a hang is a failure, not a stuck test run.
#[test]
fn the_eigensolver_returns_for_the_models_eigenpair_count() {
    for n in [20u32, 29] {
        let surface = prepared(&shapes::blob(n));
        let vertices = surface.positions.len();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(wks::eigenpairs(&surface.positions, &surface.faces, 32, 1));
        });
        let pairs = rx
            .recv_timeout(std::time::Duration::from_secs(120))
            .unwrap_or_else(|_| panic!("no eigenpairs after 2 minutes for {vertices} vertices"))
            .unwrap();
        assert_eq!(pairs.values.len(), 32);
        assert!(pairs.values.windows(2).all(|w| w[0] <= w[1] + 1e-9));
        // The first non-trivial eigenvalue of a unit-area ellipsoid-like surface.
        assert!(
            (10.0..40.0).contains(&pairs.values[0]),
            "{:?}",
            &pairs.values[..3]
        );
    }
}

/// A glTF document of one tetrahedron, its buffer given by `uri` (none for a GLB's own),
/// whose default scene is the second: the first lists no `nodes`, as the spec allows.
fn tetrahedron_gltf(uri: Option<&str>) -> (String, Vec<u8>) {
    let positions: [[f32; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.7, 0.0],
        [0.0, 0.0, 0.5],
    ];
    let indices: [u16; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];
    let mut bin: Vec<u8> = positions
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    bin.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let uri = uri
        .map(|u| format!(r#""uri": "{u}", "#))
        .unwrap_or_default();
    let json = format!(
        r#"{{"asset": {{"version": "2.0"}}, "scene": 1, "scenes": [{{"name": "empty"}}, {{"nodes": [0]}}],
  "nodes": [{{"mesh": 0}}], "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1}}]}}],
  "buffers": [{{{uri}"byteLength": {len}}}],
  "bufferViews": [{{"buffer": 0, "byteLength": 48}}, {{"buffer": 0, "byteOffset": 48, "byteLength": 24}}],
  "accessors": [
    {{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1.7, 0.5]}},
    {{"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}}]}}"#,
        len = bin.len()
    );
    (json, bin)
}

#[test]
fn a_scene_without_nodes_is_read_and_files_that_are_not_gltf_are_named() {
    // Text glTF, the buffer in a file beside it.
    let dir = std::env::temp_dir().join(format!("trj_empty_scene_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, bin) = tetrahedron_gltf(Some("tetrahedron.bin"));
    std::fs::write(dir.join("tetrahedron.bin"), &bin).unwrap();
    let text = mesh::load_gltf_bytes(json.as_bytes(), Some(&dir)).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(
        text.mesh.triangles.len(),
        4,
        "the default scene's tetrahedron"
    );
    // Binary glTF: header, JSON chunk padded with spaces, BIN chunk.
    let (json, bin) = tetrahedron_gltf(None);
    let mut json = json.into_bytes();
    json.resize(json.len().next_multiple_of(4), b' ');
    let mut glb = b"glTF".to_vec();
    glb.extend(2u32.to_le_bytes());
    glb.extend(((12 + 8 + json.len() + 8 + bin.len()) as u32).to_le_bytes());
    glb.extend((json.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(&json);
    glb.extend((bin.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(&bin);
    let binary = mesh::load_gltf_bytes(&glb, None).unwrap();
    assert_eq!(binary.mesh.positions, text.mesh.positions);
    assert_eq!(binary.mesh.triangles, text.mesh.triangles);

    // A web page saved under a glTF name is said to be no glTF at all.
    let page = b"<!DOCTYPE html>\n<html><head><title>Download</title>";
    match mesh::load_gltf_bytes(page, None) {
        Err(e @ MeshError::NotGltf { .. }) => {
            assert!(e.to_string().contains("<!DOCTYPE html>"), "{e}")
        }
        other => panic!("a web page gave {other:?}"),
    }
    // Broken JSON is still malformed glTF, not "not glTF".
    assert!(matches!(
        mesh::load_gltf_bytes(br#"{"asset": {"version": "2.0"}, "scenes": [{}"#, None),
        Err(MeshError::Gltf(_))
    ));
}

#[test]
fn a_flat_card_is_refused_as_flat() {
    // The tetrahedron's front face alone, every z zero: a card, not a character.
    let card = TriMesh {
        positions: vec![DVec3::ZERO, DVec3::X, DVec3::new(0.0, 1.7, 0.0)],
        triangles: vec![[0, 1, 2]],
    };
    match Surface::prepare(&card, &PrepareOptions::default()) {
        Err(e @ MeshError::Flat { .. }) => assert!(e.to_string().contains("flat"), "{e}"),
        other => panic!("a card gave {:?}", other.map(|s| s.faces.len())),
    }
}
