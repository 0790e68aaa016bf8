//! High-resolution surfaces through a proxy: the networks cost grows with faces x frames, so
//! above a face budget they run on a decimated copy of the surface (quadric simplification,
//! meshoptimizer) and a wrap deformer carries the proxy's motion to every full-resolution
//! vertex.
//!
//! Each full-resolution vertex is bound to its nearest proxy triangle: the barycentric
//! weights of the closest point on it, plus the offset from that point expressed in a frame
//! that follows the deformed surface (the interpolated vertex normal and the triangle's first
//! edge). Detail therefore rotates and stretches with the surface instead of sliding, and
//! because the normal is interpolated the frames agree across proxy edges (no creases).

use crate::mesh::{MeshError, PrepareOptions, Surface, TriMesh};
use crate::spatial::geometry::{face_normals, vertex_normals};
use glam::{DMat3, DVec3};
use rstar::{AABB, PointDistance, RTree, RTreeObject};

/// Candidate triangles examined per vertex before settling for the nearest one regardless of
/// orientation (they come in order of distance).
const CANDIDATES: usize = 24;

/// Where one full-resolution vertex sits on the proxy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Binding {
    /// The proxy triangle.
    pub face: u32,
    /// Barycentric weights of the closest point on that triangle.
    pub weights: [f64; 3],
    /// Offset from the closest point in the triangle's moving frame (tangent, bitangent,
    /// normal).
    pub local: DVec3,
}

/// A wrap deformer: full-resolution points bound to a coarse triangle mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Wrap {
    bindings: Vec<Binding>,
}

/// A proxy triangle in the search tree.
struct Tri {
    face: u32,
    corners: [DVec3; 3],
    normal: DVec3,
    component: u32,
}

impl RTreeObject for Tri {
    type Envelope = AABB<[f64; 3]>;

    fn envelope(&self) -> Self::Envelope {
        let [a, b, c] = self.corners;
        AABB::from_corners(a.min(b).min(c).to_array(), a.max(b).max(c).to_array())
    }
}

impl PointDistance for Tri {
    fn distance_2(&self, point: &[f64; 3]) -> f64 {
        let p = DVec3::from_array(*point);
        let w = closest_point(p, self.corners);
        p.distance_squared(interpolate(self.corners, w))
    }
}

fn interpolate(v: [DVec3; 3], w: [f64; 3]) -> DVec3 {
    v[0] * w[0] + v[1] * w[1] + v[2] * w[2]
}

/// Barycentric weights of the point of triangle `t` closest to `p` (Ericson, Real-Time
/// Collision Detection, 5.1.5). Degenerate triangles give a closest vertex or edge point.
pub fn closest_point(p: DVec3, t: [DVec3; 3]) -> [f64; 3] {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = va + vb + vc;
    if !(denom.abs() > f64::MIN_POSITIVE) {
        return [1.0, 0.0, 0.0];
    }
    let (v, w) = (vb / denom, vc / denom);
    [1.0 - v - w, v, w]
}

/// The moving frame at weights `w` of a triangle with corners `p` and vertex normals `n`:
/// columns tangent (the first edge, made orthogonal to the normal), bitangent, normal.
fn frame(p: [DVec3; 3], n: [DVec3; 3], w: [f64; 3]) -> DMat3 {
    let face = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or(DVec3::Y);
    let normal = interpolate(n, w).normalize_or(face);
    let edge = p[1] - p[0];
    let along = edge - normal * edge.dot(normal);
    let tangent = if along.length_squared() > 1e-30 {
        along.normalize()
    } else {
        normal.any_orthonormal_vector()
    };
    DMat3::from_cols(tangent, normal.cross(tangent), normal)
}

impl Wrap {
    /// Binds `points` (with their `point_normals`, and `point_components` when the proxy's
    /// triangles carry the same component numbering) to the triangles `faces` over
    /// `positions`. A point prefers the nearest triangle facing its own way within its own
    /// component, so the inner sides of legs or fingers that nearly touch stay apart.
    pub fn bind(
        positions: &[DVec3],
        faces: &[[u32; 3]],
        face_components: Option<&[u32]>,
        points: &[DVec3],
        point_normals: &[DVec3],
        point_components: Option<&[u32]>,
    ) -> Result<Wrap, MeshError> {
        if faces.is_empty() {
            return Err(MeshError::Empty {
                detail: " in the proxy".into(),
            });
        }
        let normals = face_normals(positions, faces);
        let tris: Vec<Tri> = faces
            .iter()
            .enumerate()
            .map(|(i, f)| Tri {
                face: i as u32,
                corners: f.map(|v| positions[v as usize]),
                normal: normals[i],
                component: face_components.map_or(0, |c| c[i]),
            })
            .collect();
        let tree = RTree::bulk_load(tris);
        let vertex_n = vertex_normals(positions, faces);
        let bindings = points
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let component = point_components.map(|c| c[i]);
                let normal = point_normals.get(i).copied().unwrap_or(DVec3::ZERO);
                let mut first = None;
                let mut same_part = None;
                let mut chosen = None;
                for tri in tree.nearest_neighbor_iter(&p.to_array()).take(CANDIDATES) {
                    first.get_or_insert(tri);
                    if component.is_some_and(|c| c != tri.component) {
                        continue;
                    }
                    same_part.get_or_insert(tri);
                    if tri.normal.dot(normal) > 0.0 {
                        chosen = Some(tri);
                        break;
                    }
                }
                // The tree is not empty, so the nearest triangle always exists.
                let tri = chosen.or(same_part).or(first).expect("non-empty tree");
                let face = faces[tri.face as usize];
                let w = closest_point(p, tri.corners);
                let f = frame(tri.corners, face.map(|v| vertex_n[v as usize]), w);
                Binding {
                    face: tri.face,
                    weights: w,
                    local: f.transpose() * (p - interpolate(tri.corners, w)),
                }
            })
            .collect();
        Ok(Wrap { bindings })
    }

    /// The bound points carried along with the triangles' new `positions`.
    pub fn deform(&self, positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DVec3> {
        let n = vertex_normals(positions, faces);
        self.bindings
            .iter()
            .map(|b| {
                let face = faces[b.face as usize];
                let p = face.map(|v| positions[v as usize]);
                let f = frame(p, face.map(|v| n[v as usize]), b.weights);
                interpolate(p, b.weights) + f * b.local
            })
            .collect()
    }

    /// One binding per bound point.
    pub fn bindings(&self) -> &[Binding] {
        &self.bindings
    }
}

/// A decimated stand-in for a surface and the wrap that carries its motion back.
#[derive(Debug, Clone)]
pub struct Proxy {
    /// The decimated surface, in the full surface's canonical frame (what the networks see).
    pub surface: Surface,
    /// Every full-surface vertex bound to the proxy.
    pub wrap: Wrap,
    /// For each proxy vertex, the full-surface vertex it is (decimation keeps a subset).
    pub full_vertex: Vec<u32>,
    /// Relative geometric error meshoptimizer reports for the decimation.
    pub error: f32,
}

impl Proxy {
    /// Decimates `full` to at most about `faces` triangles and binds every full vertex to the
    /// result. Small parts may vanish in the decimation; their vertices then follow the
    /// nearest surviving triangle.
    pub fn build(full: &Surface, faces: usize) -> Result<Proxy, MeshError> {
        if faces < 4 {
            return Err(MeshError::InvalidOption(format!(
                "a proxy needs a budget of at least 4 faces, not {faces}"
            )));
        }
        let (decimated, error) = simplify(&full.positions, &full.faces, faces);
        let mesh = TriMesh {
            positions: full.positions.clone(),
            triangles: decimated,
        };
        if mesh.triangles.is_empty() {
            return Err(MeshError::Empty {
                detail: " after decimation".into(),
            });
        }
        let options = PrepareOptions {
            height: None,
            ..PrepareOptions::default()
        };
        let surface = Surface::prepare(&mesh, &options)?;
        // The proxy's vertices are full vertices: its links name, for every full vertex, the
        // proxy vertex it is (offset zero) or lies nearest to.
        let mut full_of = vec![u32::MAX; surface.positions.len()];
        for (i, l) in surface.links.iter().enumerate() {
            if l.offset == DVec3::ZERO && full_of[l.vertex as usize] == u32::MAX {
                full_of[l.vertex as usize] = i as u32;
            }
        }
        if full_of.contains(&u32::MAX) {
            // Only if preparing the proxy welded two full vertices into one.
            return Err(MeshError::InvalidOption(
                "the decimated proxy merged vertices of the surface".into(),
            ));
        }
        let of_vertex = &full.components.of_vertex;
        let face_components: Vec<u32> = surface
            .faces
            .iter()
            .map(|f| of_vertex[full_of[f[0] as usize] as usize])
            .collect();
        let point_normals = vertex_normals(&full.positions, &full.faces);
        let wrap = Wrap::bind(
            &surface.positions,
            &surface.faces,
            Some(&face_components),
            &full.positions,
            &point_normals,
            Some(of_vertex),
        )?;
        Ok(Proxy {
            surface,
            wrap,
            full_vertex: full_of,
            error,
        })
    }

    /// The proxy's share of full-surface positions (e.g. ground truth on the proxy).
    pub fn restrict(&self, full_positions: &[DVec3]) -> Vec<DVec3> {
        self.full_vertex
            .iter()
            .map(|&i| full_positions[i as usize])
            .collect()
    }

    /// Full-surface positions from proxy-surface positions.
    pub fn transfer(&self, proxy_positions: &[DVec3]) -> Vec<DVec3> {
        self.wrap.deform(proxy_positions, &self.surface.faces)
    }
}

/// Triangles of `faces` decimated to at most about `budget` of them over the same vertices
/// (meshoptimizer keeps a subset of them), with the relative geometric error it reports.
pub fn simplify(positions: &[DVec3], faces: &[[u32; 3]], budget: usize) -> (Vec<[u32; 3]>, f32) {
    let points: Vec<[f32; 3]> = positions.iter().map(|p| p.as_vec3().to_array()).collect();
    let indices: Vec<u32> = faces.iter().flatten().copied().collect();
    let target = (3 * budget).min(indices.len());
    let mut error = 0.0f32;
    // Error bound 1 (the whole extent): the budget decides, not the error. Even triangle
    // sizes matter more than the rest shape here: a large flat triangle in an armpit
    // cannot follow the fold the motion makes there.
    let mut decimated = meshopt::simplify_decoder(
        &indices,
        &points,
        target,
        1.0,
        meshopt::SimplifyOptions::Regularize,
        Some(&mut error),
    );
    // Topology can stop edge collapses short of the budget; the sloppy simplifier
    // (vertex clustering) always reaches it.
    if decimated.len() > target + target / 10 {
        decimated =
            meshopt::simplify_sloppy_decoder(&indices, &points, target, 1.0, Some(&mut error));
    }
    let triangles = decimated
        .chunks_exact(3)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    (triangles, error)
}

/// A mesh decimated to a vertex subset of itself: the vertices kept, in their order, and
/// the triangles over them. Whatever is defined per vertex of the full mesh (skin weights,
/// shape targets) holds for vertex `i` of the result at `kept[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Subset {
    /// For each kept vertex, its index in the full mesh (increasing).
    pub kept: Vec<u32>,
    /// Triangles over the kept vertices.
    pub triangles: Vec<[u32; 3]>,
}

impl Subset {
    /// Decimates `mesh` to at most about `budget` triangles ([`simplify`]); unchanged when it
    /// has no more than that.
    pub fn decimate(mesh: &TriMesh, budget: usize) -> Result<Subset, MeshError> {
        let triangles = if mesh.triangles.len() <= budget {
            mesh.triangles.clone()
        } else {
            simplify(&mesh.positions, &mesh.triangles, budget).0
        };
        if triangles.is_empty() {
            return Err(MeshError::Empty {
                detail: " after decimation".into(),
            });
        }
        let mut new_of = vec![u32::MAX; mesh.positions.len()];
        for &v in triangles.iter().flatten() {
            new_of[v as usize] = 0;
        }
        let mut kept = Vec::new();
        for (v, slot) in new_of.iter_mut().enumerate() {
            if *slot == 0 {
                *slot = kept.len() as u32;
                kept.push(v as u32);
            }
        }
        let triangles = triangles
            .iter()
            .map(|t| t.map(|v| new_of[v as usize]))
            .collect();
        Ok(Subset { kept, triangles })
    }

    /// The kept entries of a per-vertex list of the full mesh.
    pub fn restrict<T: Clone>(&self, full: &[T]) -> Vec<T> {
        self.kept
            .iter()
            .map(|&v| full[v as usize].clone())
            .collect()
    }
}

/// How far a proxy's transfer lands from the full surface's own motion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TransferError {
    /// Mean vertex distance, cm (surfaces in metres).
    pub v2v_cm: f64,
    /// Largest vertex distance over all frames, cm.
    pub max_cm: f64,
    /// Mean angle between vertex normals, degrees.
    pub normal_deg: f64,
}

/// Measures a proxy against frames of the full surface (e.g. ground truth): each frame's
/// proxy share is carried back by the wrap and compared with the whole frame, so the
/// result is the error the proxy adds to a perfect prediction.
pub fn transfer_error(
    proxy: &Proxy,
    full_faces: &[[u32; 3]],
    frames: &[Vec<DVec3>],
) -> TransferError {
    let (mut sum, mut max, mut angle, mut count) = (0.0, 0.0f64, 0.0, 0usize);
    for frame in frames {
        let carried = proxy.transfer(&proxy.restrict(frame));
        let (na, nb) = (
            vertex_normals(&carried, full_faces),
            vertex_normals(frame, full_faces),
        );
        for i in 0..frame.len() {
            let d = carried[i].distance(frame[i]);
            sum += d;
            max = max.max(d);
            angle += na[i].dot(nb[i]).clamp(-1.0, 1.0).acos();
        }
        count += frame.len();
    }
    let n = count.max(1) as f64;
    TransferError {
        v2v_cm: 100.0 * sum / n,
        max_cm: 100.0 * max,
        normal_deg: angle.to_degrees() / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;
    use glam::DQuat;

    fn prepared(mesh: &TriMesh) -> Surface {
        let options = PrepareOptions {
            height: None,
            ..PrepareOptions::default()
        };
        Surface::prepare(mesh, &options).unwrap()
    }

    #[test]
    fn closest_point_matches_a_dense_search() {
        let t = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.2, 0.0),
            DVec3::new(0.3, 1.0, 0.4),
        ];
        let mut worst: f64 = 0.0;
        for k in 0..200 {
            let s = k as f64;
            let p = DVec3::new(
                (s * 0.37).sin() * 1.5,
                (s * 0.71).cos() * 1.5,
                (s * 0.13).sin(),
            );
            let w = closest_point(p, t);
            assert!(w.iter().all(|x| (-1e-12..=1.0 + 1e-12).contains(x)));
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let exact = p.distance(interpolate(t, w));
            let mut best = f64::INFINITY;
            for i in 0..=200 {
                for j in 0..=(200 - i) {
                    let (u, v) = (i as f64 / 200.0, j as f64 / 200.0);
                    best = best.min(p.distance(interpolate(t, [1.0 - u - v, u, v])));
                }
            }
            assert!(exact <= best + 1e-12, "found {exact}, grid has {best}");
            worst = worst.max(best - exact);
        }
        assert!(worst < 0.01, "grid spacing bounds the gap: {worst}");
    }

    #[test]
    fn a_rigid_motion_of_the_proxy_moves_the_full_mesh_rigidly() {
        let full = prepared(&shapes::icosphere(4, 0.5));
        let proxy = Proxy::build(&full, 200).unwrap();
        assert!(
            proxy.surface.faces.len() <= 220,
            "{}",
            proxy.surface.faces.len()
        );
        // At rest the wrap reproduces the full mesh.
        let rest = proxy.transfer(&proxy.surface.positions);
        for (a, b) in rest.iter().zip(&full.positions) {
            assert!(a.distance(*b) < 1e-9, "{a} vs {b}");
        }
        let turn = DQuat::from_euler(glam::EulerRot::YXZ, 0.7, -0.4, 0.2);
        let shift = DVec3::new(0.3, -1.0, 2.0);
        let moved: Vec<DVec3> = proxy
            .surface
            .positions
            .iter()
            .map(|&p| turn * p + shift)
            .collect();
        let out = proxy.transfer(&moved);
        for (a, b) in out.iter().zip(&full.positions) {
            assert!(a.distance(turn * *b + shift) < 1e-9);
        }
    }

    #[test]
    fn detail_follows_a_bend_instead_of_sliding() {
        // A fine strip bound to a coarse one; bending the coarse strip about a line carries
        // the fine vertices (exactly on the coarse surface) onto the bent surface.
        let fine = shapes::grid(40, 4, 2.0, 0.2);
        let coarse = shapes::grid(10, 1, 2.0, 0.2);
        let up = vec![DVec3::Y; fine.positions.len()];
        let wrap = Wrap::bind(
            &coarse.positions,
            &coarse.triangles,
            None,
            &fine.positions,
            &up,
            None,
        )
        .unwrap();
        let bend = |p: DVec3| {
            // A cylinder of radius 1 about the z axis at y = 1: arc length x.
            let a = p.x - 1.0;
            DVec3::new(a.sin(), 1.0 - a.cos(), p.z)
        };
        let bent: Vec<DVec3> = coarse.positions.iter().map(|&p| bend(p)).collect();
        let out = wrap.deform(&bent, &coarse.triangles);
        let mut worst: f64 = 0.0;
        for (o, p) in out.iter().zip(&fine.positions) {
            // Near the cylinder, and at the same arc length up to the chord error.
            let r = DVec3::new(o.x, o.y - 1.0, 0.0).length();
            worst = worst.max((r - 1.0).abs());
            assert!(o.distance(bend(*p)) < 0.03, "{o} vs {}", bend(*p));
            assert!((o.z - p.z).abs() < 1e-9);
        }
        assert!(worst < 0.02, "chord error of the coarse strip: {worst}");
    }

    #[test]
    fn parts_bind_to_their_own_part() {
        // Two spheres almost touching: vertices of one never bind to triangles of the other.
        let a = shapes::icosphere(3, 0.5);
        let b = shapes::translated(&a, DVec3::new(1.002, 0.0, 0.0));
        let full = prepared(&shapes::concat(&[a, b]));
        assert_eq!(full.components.count(), 2);
        let proxy = Proxy::build(&full, 300).unwrap();
        let moved: Vec<DVec3> = proxy
            .surface
            .positions
            .iter()
            .map(|&p| if p.x > 0.501 { p + DVec3::X } else { p })
            .collect();
        let out = proxy.transfer(&moved);
        for (o, p) in out.iter().zip(&full.positions) {
            let expected = if p.x > 0.501 { *p + DVec3::X } else { *p };
            assert!(o.distance(expected) < 1e-9, "{p} went to {o}");
        }
    }

    #[test]
    fn a_budget_too_small_is_refused() {
        let full = prepared(&shapes::icosphere(2, 1.0));
        assert!(matches!(
            Proxy::build(&full, 2),
            Err(MeshError::InvalidOption(_))
        ));
    }
}
