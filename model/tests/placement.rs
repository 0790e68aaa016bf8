//! The placement of a character's separate pieces (`trj::spatial::placement`), through the oracle:
//! the ground truth's own Jacobians through the Poisson solve and the placement must give
//! the ground truth back. A generated body cut into pieces at its joints (pieces moving with
//! the skin, and pieces moving rigidly as a robot's), a piece that touches nothing, and a
//! real multi-part character from shared/data driven by its own skin.

use glam::{DMat3, DQuat, DVec3};
use trj::mesh::{PrepareOptions, Surface, TriMesh, shapes};
use trj::motion::skeleton::Joint;
use trj::motion::{Frame, Motion, Skeleton};
use trj::spatial::jacobians::JacobianOperator;
use trj::spatial::poisson::PoissonSolver;
use trj::synth::sequence::SequenceIds;
use trj::synth::skin::cut_at_joints;
use trj::synth::{Body, BodyOptions, RiggedCharacter, Sequence, SequenceOptions};

/// A motion from the rest pose through `poses`, each a function setting one frame.
fn motion(height: f64, poses: &[&dyn Fn(&mut Frame)]) -> Motion {
    let skeleton = Skeleton::with_height(height).unwrap();
    let mut frames = vec![Frame::rest(&skeleton)];
    for pose in poses {
        let mut f = Frame::rest(&skeleton);
        pose(&mut f);
        frames.push(f);
    }
    Motion::new(30.0, skeleton, frames).unwrap()
}

/// Known turns of the limbs, spine and head.
fn poses() -> Vec<Box<dyn Fn(&mut Frame)>> {
    vec![
        Box::new(|f: &mut Frame| {
            f.rotations[Joint::LeftShoulder.index()] = DQuat::from_rotation_z(-1.1);
            f.rotations[Joint::LeftElbow.index()] = DQuat::from_rotation_y(1.2);
            f.rotations[Joint::RightKnee.index()] = DQuat::from_rotation_x(1.0);
            f.rotations[Joint::Spine3.index()] = DQuat::from_rotation_y(0.4);
        }),
        Box::new(|f: &mut Frame| {
            f.rotations[Joint::RightShoulder.index()] = DQuat::from_rotation_x(-1.3);
            f.rotations[Joint::LeftHip.index()] = DQuat::from_rotation_x(-0.9);
            f.rotations[Joint::LeftKnee.index()] = DQuat::from_rotation_x(1.3);
            f.rotations[Joint::Head.index()] = DQuat::from_rotation_y(0.6);
            f.rotations[Joint::Spine1.index()] = DQuat::from_rotation_x(0.5);
        }),
    ]
}

fn ids(body: &str) -> SequenceIds {
    SequenceIds {
        body: body.into(),
        clip: "known_turns".into(),
        category: "test".into(),
        split: "test".into(),
    }
}

#[test]
fn a_body_cut_into_separated_pieces_is_reassembled_by_the_oracle() {
    let body = Body::generate(&BodyOptions {
        faces: 2000,
        ..Default::default()
    })
    .unwrap();
    let poses = poses();
    let poses: Vec<&dyn Fn(&mut Frame)> = poses.iter().map(|p| p.as_ref()).collect();
    let motion = motion(body.height(), &poses);
    for rigid in [false, true] {
        // Pieces pulled 1 % towards their centres: a few millimetres apart along the cuts.
        let cut = cut_at_joints(&body.mesh, &body.weights, rigid, 0.01);
        let driven = cut.driven(&body);
        let options = SequenceOptions {
            soft_tissue: false,
            ..Default::default()
        };
        let seq = Sequence::drive(&driven, &motion, ids("cut"), &options).unwrap();
        let o = seq.oracle().unwrap();
        let pieces = o.pieces;
        assert!(pieces >= 15, "the cut body has only {pieces} pieces");
        // The pieces really move apart from where their rest offsets would hold them: the
        // posed frames differ from the rest pose by tens of centimetres.
        let rest = seq.rest_positions_f64();
        let moved = seq
            .frame_positions_f64(1)
            .iter()
            .zip(&rest)
            .map(|(a, b)| a.distance(*b))
            .fold(0.0, f64::max);
        assert!(moved > 0.3, "the pose moves vertices only {moved} m");
        // Pieces that deform with the skin meet the bound. Rigid ones slide against
        // each other at the joints, and where a piece touches a neighbour along a seam far
        // from the pivot they turn about (an upper arm along the torso, its collar a sliver
        // between them), the seam's mean moves with neither: 2.4 cm on these turns (over the
        // shared clips, example parts_oracle: 5.8 cm, against 20.7 with every piece held to
        // the biggest one).
        let (mean, worst) = if rigid { (3.0, 5.0) } else { (0.5, 1.0) };
        assert!(
            o.v2v_cm < mean && o.worst_frame_cm < worst,
            "rigid {rigid}: the oracle is {:.3} cm mean, {:.3} cm on its worst frame",
            o.v2v_cm,
            o.worst_frame_cm
        );
    }
}

/// An upper arm (the biggest piece), a forearm touching it, and a bead floating off the
/// forearm's far end, touching nothing; the forearm turns 90 degrees about the elbow.
fn arm() -> (TriMesh, Vec<DVec3>) {
    let box_along_x = |from: f64, to: f64, r: f64, n: u32| {
        let mut m = shapes::cube_sphere(n, 1.0);
        for p in &mut m.positions {
            // A sphere squashed into a rod along x.
            *p = DVec3::new(
                (from + to) / 2.0 + p.x * (to - from) / 2.0,
                p.y * r,
                p.z * r,
            );
        }
        m
    };
    // 2 mm apart at the elbow: pieces that met vertex for vertex would weld into one.
    let upper = box_along_x(0.0, 0.30, 0.06, 8);
    let fore = box_along_x(0.302, 0.55, 0.04, 6);
    let bead = shapes::translated(&shapes::icosphere(1, 0.01), DVec3::new(0.58, 0.0, 0.0));
    let still = upper.positions.len();
    let mesh = shapes::concat(&[upper, fore, bead]);
    let elbow = DVec3::new(0.301, 0.0, 0.0);
    let turn = DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2);
    let moved = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            if i < still {
                p
            } else {
                elbow + turn * (p - elbow)
            }
        })
        .collect();
    (mesh, moved)
}

#[test]
fn a_piece_that_touches_nothing_follows_the_part_it_sits_on() {
    let (mesh, moved) = arm();
    let options = PrepareOptions {
        height: None,
        ..Default::default()
    };
    let surface = Surface::prepare(&mesh, &options).unwrap();
    assert_eq!(surface.components.count(), 3);
    let moved = surface.gather(&moved);
    let solver =
        PoissonSolver::new(&surface.positions, &surface.faces, &surface.components).unwrap();
    let op = JacobianOperator::new(&surface.positions, &surface.faces);
    let x = solver.solve(&op.jacobians(&moved), solver.centroid(&moved));
    let worst = x
        .iter()
        .zip(&moved)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0, f64::max);
    // Placed by its distance to the biggest piece, the bead would stay by the elbow's old
    // line, 30 cm from where the forearm takes it.
    assert!(worst < 0.01, "a vertex lands {worst} m off");
    assert_eq!(solver.placement().piece_count(), 3);
}

#[test]
fn the_placement_is_exact_under_a_rigid_motion_and_its_adjoint_is_the_transpose() {
    let (mesh, _) = arm();
    let options = PrepareOptions {
        height: None,
        ..Default::default()
    };
    let s = Surface::prepare(&mesh, &options).unwrap();
    let solver = PoissonSolver::new(&s.positions, &s.faces, &s.components).unwrap();
    let op = JacobianOperator::new(&s.positions, &s.faces);
    let r = DMat3::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.9);
    let rigid: Vec<DVec3> = s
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
    // <adjoint(g), J> = <g, solve(J)> for arbitrary J and g (centroid at the origin).
    let noise = |i: usize| ((i as f64 * 12.9898).sin() * 43758.5453).fract();
    let j: Vec<DMat3> = (0..s.faces.len())
        .map(|i| DMat3::from_cols_array(&std::array::from_fn(|k| noise(9 * i + k))))
        .collect();
    let g: Vec<DVec3> = (0..s.positions.len())
        .map(|i| DVec3::new(noise(3 * i + 1), noise(3 * i + 2), noise(3 * i + 3)))
        .collect();
    let x = solver.solve(&j, DVec3::ZERO);
    let lhs: f64 = x.iter().zip(&g).map(|(a, b)| a.dot(*b)).sum();
    let back = solver.adjoint(&g);
    let rhs: f64 = back
        .iter()
        .zip(&j)
        .map(|(a, b)| {
            let (a, b) = (a.to_cols_array(), b.to_cols_array());
            a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>()
        })
        .sum();
    assert!(
        (lhs - rhs).abs() < 1e-8 * lhs.abs().max(1.0),
        "{lhs} against {rhs}"
    );
}

#[test]
fn a_clothed_multi_part_character_driven_by_its_skin_is_reassembled_by_the_oracle() {
    let Some(file) = trj::learn::data::shared_file("characters/quaternius/modular_men/Casual.glb")
    else {
        eprintln!("skipped: shared/data/characters/quaternius is absent");
        return;
    };
    let c = RiggedCharacter::load(&file, None).unwrap();
    let poses = poses();
    let poses: Vec<&dyn Fn(&mut Frame)> = poses.iter().map(|p| p.as_ref()).collect();
    let motion = motion(c.height, &poses);
    let seq = Sequence::drive(
        &c.driven(),
        &motion,
        ids("casual"),
        &SequenceOptions::default(),
    )
    .unwrap();
    let o = seq.oracle().unwrap();
    let pieces = o.pieces;
    assert!(pieces >= 4, "Casual has only {pieces} pieces");
    assert!(
        o.v2v_cm < 0.5 && o.worst_frame_cm < 1.0,
        "the oracle is {:.3} cm mean, {:.3} cm on its worst frame",
        o.v2v_cm,
        o.worst_frame_cm
    );
}

/// A blob (a sphere with bumps) cut in two along a plane, the halves 1 mm apart.
fn blob_in_halves() -> (TriMesh, Surface) {
    let options = PrepareOptions {
        height: None,
        ..Default::default()
    };
    // Welded first: the blob's cube seams are split, as an imported mesh's would be.
    let welded = Surface::prepare(&shapes::blob(8), &options).unwrap();
    let whole = TriMesh {
        positions: welded.positions,
        triangles: welded.faces,
    };
    let influences = whole
        .positions
        .iter()
        .map(|p| vec![(u16::from(p.y > 0.0), 1.0)])
        .collect();
    let weights = trj::synth::SkinWeights {
        bones: 2,
        influences,
    };
    let cut = cut_at_joints(&whole, &weights, true, 0.002);
    (whole, Surface::prepare(&cut.mesh, &options).unwrap())
}

#[test]
fn pieces_coupled_where_they_meet_have_the_whole_bodys_wave_kernel_signature() {
    use trj::spatial::wks::{WksOptions, coupled_wks_faces, wks_faces};
    let (whole, halves) = blob_in_halves();
    assert_eq!(halves.components.count(), 2);
    assert_eq!(halves.faces.len(), whole.triangles.len());
    let options = WksOptions {
        eigenpairs: 24,
        energies: 16,
        ..Default::default()
    };
    let reference = wks_faces(&whole.positions, &whole.triangles, 1, &options).unwrap();
    let solver = PoissonSolver::new(&halves.positions, &halves.faces, &halves.components).unwrap();
    let couplings = solver.placement().couplings();
    assert!(couplings.len() > 10, "{} couplings", couplings.len());
    let coupled =
        coupled_wks_faces(&halves.positions, &halves.faces, 1, &couplings, &options).unwrap();
    let apart = wks_faces(&halves.positions, &halves.faces, 2, &options).unwrap();
    // Faces keep their order through the cut, so they compare row for row.
    let off = |m: &faer::Mat<f64>| {
        let (mut d, mut r) = (0.0, 0.0);
        for i in 0..m.nrows() {
            for e in 0..m.ncols() {
                d += (m[(i, e)] - reference[(i, e)]).powi(2);
                r += reference[(i, e)].powi(2);
            }
        }
        (d / r).sqrt()
    };
    let (coupled, apart) = (off(&coupled), off(&apart));
    println!("relative WKS error: coupled {coupled:.3}, piece by piece {apart:.3}");
    assert!(
        coupled < 0.1 && coupled < apart / 3.0,
        "coupled {coupled}, piece by piece {apart}"
    );
}
