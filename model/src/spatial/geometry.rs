//! Spatial operators of a triangle mesh (paper section 3, conventions of the design notes):
//! face frames `B_i = [e1, e2, n]`, face areas, the per-face tangent gradient `G` (2F x V),
//! the cotangent Laplacian `L = G^T A G` and the lumped vertex mass.
//!
//! Connectivity (`faces`) and geometry (`positions`) are passed separately, so the same
//! faces serve the rest pose and every deformed frame.

use faer::sparse::{SparseColMat, Triplet};
use glam::{DMat3, DVec3};

/// Sparse matrices of this crate: column-major, `u32` indices, `f64` values.
pub type SparseMatrix = SparseColMat<u32, f64>;

/// Corner positions of one face.
#[inline]
pub fn corners(positions: &[DVec3], face: [u32; 3]) -> [DVec3; 3] {
    face.map(|i| positions[i as usize])
}

/// Twice the signed-area vector (cross product of two edges) of a face.
#[inline]
fn area_vector(p: [DVec3; 3]) -> DVec3 {
    (p[1] - p[0]).cross(p[2] - p[0])
}

/// The frame `B_i = [e1, e2, n]` of each face: `e1` the unit edge `v0 -> v1`, `n` the unit
/// normal, `e2 = n x e1`. A rotation, and exactly the rest Jacobian `J_0`.
pub fn face_frames(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DMat3> {
    faces
        .iter()
        .map(|&f| frame(corners(positions, f)))
        .collect()
}

/// Frame of one face from its corners.
#[inline]
pub fn frame(p: [DVec3; 3]) -> DMat3 {
    let e1 = (p[1] - p[0]).normalize();
    let n = area_vector(p).normalize();
    DMat3::from_cols(e1, n.cross(e1), n)
}

/// Area of each face.
pub fn face_areas(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<f64> {
    faces
        .iter()
        .map(|&f| 0.5 * area_vector(corners(positions, f)).length())
        .collect()
}

/// Unit normal of each face.
pub fn face_normals(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DVec3> {
    faces
        .iter()
        .map(|&f| area_vector(corners(positions, f)).normalize())
        .collect()
}

/// The faces sharing an edge with each face (up to three on a manifold mesh; fewer on a
/// boundary).
pub fn face_neighbours(faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut first_face = std::collections::HashMap::with_capacity(3 * faces.len() / 2);
    let mut neighbours = vec![Vec::new(); faces.len()];
    for (i, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            match first_face.entry((a.min(b), a.max(b))) {
                std::collections::hash_map::Entry::Occupied(e) => {
                    let j: u32 = *e.get();
                    neighbours[i].push(j);
                    neighbours[j as usize].push(i as u32);
                }
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(i as u32);
                }
            }
        }
    }
    neighbours
}

/// How many faces are folded over on themselves: their normal (of `normals`, one per face)
/// points against the sum of their edge neighbours' (a triangle flipped within the surface,
/// or pinched into a crease sharper than a right angle). Needs no reference pose, so it
/// scores the ground truth the same way as a prediction.
pub fn folded_faces(normals: &[DVec3], neighbours: &[Vec<u32>]) -> usize {
    folded_mask(normals, neighbours).filter(|&f| f).count()
}

/// For each face, whether it is folded ([`folded_faces`]).
pub fn folded_mask<'a>(
    normals: &'a [DVec3],
    neighbours: &'a [Vec<u32>],
) -> impl Iterator<Item = bool> + 'a {
    normals.iter().zip(neighbours).map(move |(n, around)| {
        let sum: DVec3 = around.iter().map(|&j| normals[j as usize]).sum();
        n.dot(sum) < 0.0
    })
}

/// Unit normal of each vertex: the area-weighted mean of its faces' normals (zero for a
/// vertex on no face of non-zero area).
pub fn vertex_normals(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DVec3> {
    let mut normals = vec![DVec3::ZERO; positions.len()];
    for &f in faces {
        let a = area_vector(corners(positions, f));
        for v in f {
            normals[v as usize] += a;
        }
    }
    for n in &mut normals {
        *n = n.normalize_or_zero();
    }
    normals
}

/// The first face (in face order) at each of `vertices` vertices; `u32::MAX` for a vertex in
/// no face.
pub fn first_faces(faces: &[[u32; 3]], vertices: usize) -> Vec<u32> {
    let mut first = vec![u32::MAX; vertices];
    for (i, f) in faces.iter().enumerate() {
        for &v in f {
            if first[v as usize] == u32::MAX {
                first[v as usize] = i as u32;
            }
        }
    }
    first
}

/// Lumped (barycentric) mass: a third of the area of every incident face.
pub fn lumped_mass(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<f64> {
    let mut mass = vec![0.0; positions.len()];
    for (f, a) in faces.iter().zip(face_areas(positions, faces)) {
        for &v in f {
            mass[v as usize] += a / 3.0;
        }
    }
    mass
}

/// Gradients of the three hat functions of a face, in 3-D (they lie in the face's plane).
#[inline]
pub fn hat_gradients(p: [DVec3; 3]) -> [DVec3; 3] {
    let twice_area = area_vector(p);
    let n = twice_area.normalize();
    let inv = 1.0 / twice_area.length();
    [
        n.cross(p[2] - p[1]) * inv,
        n.cross(p[0] - p[2]) * inv,
        n.cross(p[1] - p[0]) * inv,
    ]
}

/// The per-face gradient coefficients along the face's tangent axes: `[e1 row, e2 row]`,
/// each with one entry per corner. Row `2i` of `G` is `coeffs[i][0]`, row `2i+1` is
/// `coeffs[i][1]`.
pub fn gradient_coefficients(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<[[f64; 3]; 2]> {
    faces
        .iter()
        .map(|&f| {
            let p = corners(positions, f);
            let b = frame(p);
            let g = hat_gradients(p);
            [g.map(|gk| gk.dot(b.x_axis)), g.map(|gk| gk.dot(b.y_axis))]
        })
        .collect()
}

/// The gradient operator `G` (2F x V): rows `2i` and `2i+1` differentiate a piecewise-linear
/// function along `e1` and `e2` of face `i`.
pub fn gradient(positions: &[DVec3], faces: &[[u32; 3]]) -> SparseMatrix {
    let coeffs = gradient_coefficients(positions, faces);
    let mut triplets = Vec::with_capacity(6 * faces.len());
    for (i, (f, c)) in faces.iter().zip(&coeffs).enumerate() {
        for r in 0..2 {
            for k in 0..3 {
                triplets.push(Triplet::new((2 * i + r) as u32, f[k], c[r][k]));
            }
        }
    }
    SparseMatrix::try_new_from_triplets(2 * faces.len(), positions.len(), &triplets)
        .expect("gradient triplets are in range by construction")
}

/// The cotangent Laplacian `L = G^T A G` (V x V, symmetric positive semi-definite), assembled
/// from per-face stiffness `A_i g_k . g_l`, which equals `(cot a + cot b) / 2` off the diagonal.
pub fn cotan_laplacian(positions: &[DVec3], faces: &[[u32; 3]]) -> SparseMatrix {
    let identity: Vec<Option<u32>> = (0..positions.len() as u32).map(Some).collect();
    reduced_laplacian(positions, faces, &identity, positions.len())
}

/// `L` restricted to the vertices for which `keep[v]` is `Some(index)`: the Poisson system
/// with pinned vertices removed.
pub(crate) fn reduced_laplacian(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    keep: &[Option<u32>],
    n: usize,
) -> SparseMatrix {
    let mut triplets = Vec::with_capacity(9 * faces.len());
    for &f in faces {
        let p = corners(positions, f);
        let g = hat_gradients(p);
        let area = 0.5 * area_vector(p).length();
        for k in 0..3 {
            for l in 0..3 {
                if let (Some(r), Some(c)) = (keep[f[k] as usize], keep[f[l] as usize]) {
                    triplets.push(Triplet::new(r, c, area * g[k].dot(g[l])));
                }
            }
        }
    }
    SparseMatrix::try_new_from_triplets(n, n, &triplets).expect("indices in range by construction")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn dense(m: &SparseMatrix) -> Vec<Vec<f64>> {
        let mut d = vec![vec![0.0; m.ncols()]; m.nrows()];
        for j in 0..m.ncols() {
            for (i, v) in m.as_ref().row_idx_of_col(j).zip(m.as_ref().val_of_col(j)) {
                d[i][j] += v;
            }
        }
        d
    }

    #[test]
    fn a_face_folded_past_a_right_angle_counts_as_folded() {
        // A unit square split along its diagonal 0-2; vertex 3 turns about that diagonal,
        // so the angle between the two faces' normals is `angle`.
        let faces = [[0, 1, 2], [0, 2, 3]];
        let neighbours = face_neighbours(&faces);
        assert_eq!(neighbours, vec![vec![1], vec![0]]);
        let folded_at = |angle: f64| {
            let axis = DVec3::new(1.0, 1.0, 0.0).normalize();
            let turned = glam::DQuat::from_axis_angle(axis, -angle) * DVec3::new(0.0, 1.0, 0.0);
            let positions = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), turned];
            let normals = face_normals(&positions, &faces);
            assert!((normals[0].dot(normals[1]) - angle.cos()).abs() < 1e-12);
            folded_faces(&normals, &neighbours)
        };
        assert_eq!(folded_at(0.0), 0);
        assert_eq!(folded_at(60f64.to_radians()), 0);
        assert_eq!(folded_at(120f64.to_radians()), 2);
        assert_eq!(folded_at(180f64.to_radians() - 1e-3), 2);
        let sphere = shapes::icosphere(2, 1.0);
        let around = face_neighbours(&sphere.triangles);
        assert!(around.iter().all(|n| n.len() == 3), "a closed mesh");
        let normals = face_normals(&sphere.positions, &sphere.triangles);
        assert_eq!(folded_faces(&normals, &around), 0);
    }

    #[test]
    fn vertex_normals_of_a_sphere_point_outwards() {
        let mesh = shapes::icosphere(3, 2.0);
        let normals = vertex_normals(&mesh.positions, &mesh.triangles);
        for (p, n) in mesh.positions.iter().zip(&normals) {
            assert!((n.length() - 1.0).abs() < 1e-12);
            assert!(n.dot(p.normalize()) > 0.995, "{n} at {p}");
        }
    }

    #[test]
    fn gradient_of_a_linear_function_is_exact() {
        let mesh = shapes::icosphere(2, 1.3);
        let (pos, faces) = (&mesh.positions, &mesh.triangles);
        let a = DVec3::new(0.3, -1.7, 2.2);
        let f: Vec<f64> = pos.iter().map(|p| a.dot(*p) + 4.0).collect();
        let g = dense(&gradient(pos, faces));
        let frames = face_frames(pos, faces);
        for (i, b) in frames.iter().enumerate() {
            let gf: [f64; 2] =
                [0, 1].map(|r| g[2 * i + r].iter().zip(&f).map(|(x, y)| x * y).sum());
            assert!((gf[0] - a.dot(b.x_axis)).abs() < 1e-12, "face {i}");
            assert!((gf[1] - a.dot(b.y_axis)).abs() < 1e-12, "face {i}");
        }
    }

    #[test]
    fn laplacian_matches_the_cotangent_formula_and_g_transpose_a_g() {
        let mesh = shapes::icosphere(1, 1.0);
        let (pos, faces) = (&mesh.positions, &mesh.triangles);
        let n = pos.len();
        let mut cot = vec![vec![0.0; n]; n];
        for &f in faces {
            for k in 0..3 {
                let (o, a, b) = (
                    f[k] as usize,
                    f[(k + 1) % 3] as usize,
                    f[(k + 2) % 3] as usize,
                );
                let (u, v) = (pos[a] - pos[o], pos[b] - pos[o]);
                let w = 0.5 * u.dot(v) / u.cross(v).length();
                cot[a][b] -= w;
                cot[b][a] -= w;
                cot[a][a] += w;
                cot[b][b] += w;
            }
        }
        let l = dense(&cotan_laplacian(pos, faces));
        let g = dense(&gradient(pos, faces));
        let areas = face_areas(pos, faces);
        for i in 0..n {
            for j in 0..n {
                assert!((l[i][j] - cot[i][j]).abs() < 1e-12, "L[{i}][{j}]");
                let gtag: f64 = (0..g.len()).map(|r| g[r][i] * areas[r / 2] * g[r][j]).sum();
                assert!((l[i][j] - gtag).abs() < 1e-12);
            }
            assert!(
                l[i].iter().sum::<f64>().abs() < 1e-12,
                "rows of L sum to zero"
            );
        }
    }

    #[test]
    fn rest_frames_are_rotations_and_mass_is_the_area() {
        let mesh = shapes::icosphere(2, 0.7);
        for b in face_frames(&mesh.positions, &mesh.triangles) {
            assert!((b.transpose() * b - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-12));
            assert!((b.determinant() - 1.0).abs() < 1e-12);
        }
        let total: f64 = lumped_mass(&mesh.positions, &mesh.triangles).iter().sum();
        let area: f64 = face_areas(&mesh.positions, &mesh.triangles).iter().sum();
        assert!((total - area).abs() < 1e-12);
        // An icosphere's area approaches the sphere's from below.
        assert!(
            area < 4.0 * std::f64::consts::PI * 0.49
                && area > 0.95 * 4.0 * std::f64::consts::PI * 0.49
        );
    }
}
