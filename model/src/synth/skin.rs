//! Bone-heat skinning weights and linear blend skinning.
//!
//! Bone heat (Baran and Popovic 2007): the weight of bone `b` is the equilibrium
//! temperature when `b` is held at 1 and every other bone at 0, each vertex coupled to its
//! nearest bone with strength `1 / d^2`. In weak form over the surface, with `L` the
//! project's cotangent Laplacian (`G^T A G`, positive semi-definite) and `M` the lumped mass,
//!
//! `(L + M H) w_b = M H p_b`, with `H = diag(c / d_j^2)` and `p_b[j] = 1` where bone `b`
//! is vertex `j`'s nearest bone.
//!
//! The matrix is the same for every bone, so it is factorised once and solved with one
//! right-hand side per bone. Because `L 1 = 0`, the raw weights of a vertex sum to exactly
//! one; tiny and negative values (from obtuse triangles) are then dropped and the rest
//! renormalised, so every vertex has a few non-negative weights that sum to one.

use faer::Mat;
use faer::sparse::Triplet;
use glam::{DMat3, DQuat, DVec3};

use super::SynthError;
use super::body::{Rig, RigPose};
use crate::mesh::TriMesh;
use crate::spatial::geometry::{self, SparseMatrix};
use crate::spatial::poisson::SparseCholesky;

/// Weights below this are dropped before renormalising (they only cost time).
pub const MIN_WEIGHT: f64 = 0.01;

/// Coupling strength `c` of the heat equation. Baran and Popovic use 1; half that gives
/// smoother joints on the coarse meshes of the dataset, and the nearest bone still dominates.
const HEAT_COUPLING: f64 = 0.5;

/// Skinning weights: for every vertex, the bones that move it and how much.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinWeights {
    /// Number of bones the weights refer to.
    pub bones: usize,
    /// Per vertex: `(bone, weight)` pairs sorted by bone; weights positive, summing to one.
    pub influences: Vec<Vec<(u16, f64)>>,
}

impl SkinWeights {
    /// The weight of `bone` at `vertex` (zero if it has none).
    pub fn weight(&self, vertex: usize, bone: usize) -> f64 {
        self.influences[vertex]
            .iter()
            .find(|(b, _)| *b as usize == bone)
            .map_or(0.0, |(_, w)| *w)
    }

    /// The bone with the largest weight at each vertex.
    pub fn dominant(&self) -> Vec<usize> {
        self.influences
            .iter()
            .map(|inf| {
                inf.iter()
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(0, |(b, _)| *b as usize)
            })
            .collect()
    }
}

/// Distance from `p` to the segment `a b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = if ab.length_squared() > 0.0 {
        ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * t)
}

/// Bone-heat weights of `mesh` for the bones of `rig`; `nearest[v]` is vertex `v`'s
/// nearest bone (the generator knows it from the primitive the vertex lies on).
pub fn bone_heat(mesh: &TriMesh, rig: &Rig, nearest: &[usize]) -> Result<SkinWeights, SynthError> {
    let n = mesh.positions.len();
    let bones = rig.len();
    if nearest.len() != n || nearest.iter().any(|&b| b >= bones) {
        return Err(SynthError::InvalidOption(
            "bone assignment does not match the mesh and rig".into(),
        ));
    }
    let laplacian = geometry::cotan_laplacian(&mesh.positions, &mesh.triangles);
    let mass = geometry::lumped_mass(&mesh.positions, &mesh.triangles);
    // Coupling per vertex, m_j c / d_j^2, with d floored so vertices on a bone stay finite.
    let coupling: Vec<f64> = (0..n)
        .map(|j| {
            let bone = &rig.bones[nearest[j]];
            let d = segment_distance(mesh.positions[j], bone.head, bone.tail).max(0.005);
            mass[j] * HEAT_COUPLING / (d * d)
        })
        .collect();
    let mut triplets = Vec::with_capacity(laplacian.compute_nnz() + n);
    let l = laplacian.as_ref();
    for (c, &h) in coupling.iter().enumerate() {
        for (r, v) in l.row_idx_of_col(c).zip(l.val_of_col(c)) {
            triplets.push(Triplet::new(r as u32, c as u32, *v));
        }
        triplets.push(Triplet::new(c as u32, c as u32, h));
    }
    let system = SparseMatrix::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| SynthError::Solver(format!("bone heat matrix: {e:?}")))?;
    let cholesky =
        SparseCholesky::new(&system).map_err(|e| SynthError::Solver(format!("bone heat: {e}")))?;
    let mut rhs = Mat::<f64>::zeros(n, bones);
    for j in 0..n {
        rhs[(j, nearest[j])] = coupling[j];
    }
    cholesky.solve_in_place(rhs.as_mut());
    let influences = (0..n)
        .map(|j| {
            let mut inf: Vec<(u16, f64)> = (0..bones)
                .filter_map(|b| {
                    let w = rhs[(j, b)];
                    (w.is_finite() && w >= MIN_WEIGHT).then_some((b as u16, w))
                })
                .collect();
            let total: f64 = inf.iter().map(|x| x.1).sum();
            if inf.is_empty() || total.is_nan() || total <= 0.0 {
                // Cannot happen for a connected mesh; keep the vertex on its own bone.
                return vec![(nearest[j] as u16, 1.0)];
            }
            for x in &mut inf {
                x.1 /= total;
            }
            inf
        })
        .collect();
    Ok(SkinWeights { bones, influences })
}

/// Linear blend skinning of `rest` by a pose of `rig`:
/// `x' = x + sum_b w_b ((R_b - I)(x - h_b) + (h'_b - h_b))`, with `h_b` the rest head and
/// `h'_b`, `R_b` the posed head and rotation. Written as a correction to `x` so that the
/// rest pose (identity rotations, heads unmoved) returns `rest` bit for bit.
pub fn linear_blend(
    rest: &[DVec3],
    weights: &SkinWeights,
    rig: &Rig,
    pose: &RigPose,
) -> Vec<DVec3> {
    let mats: Vec<DMat3> = pose
        .rotations
        .iter()
        .map(|&q| DMat3::from_quat(q) - DMat3::IDENTITY)
        .collect();
    let moves: Vec<DVec3> = pose
        .heads
        .iter()
        .zip(&rig.bones)
        .map(|(&h, b)| h - b.head)
        .collect();
    rest.iter()
        .zip(&weights.influences)
        .map(|(&x, inf)| {
            let mut delta = DVec3::ZERO;
            for &(b, w) in inf {
                let b = b as usize;
                delta += (mats[b] * (x - rig.bones[b].head) + moves[b]) * w;
            }
            x + delta
        })
        .collect()
}

/// The weight-blended orientation of every vertex (normalised quaternion average, signs
/// aligned with the dominant bone): the frame soft tissue moves in.
pub fn blended_rotations(weights: &SkinWeights, pose: &RigPose) -> Vec<DQuat> {
    weights
        .influences
        .iter()
        .map(|inf| {
            let reference = inf
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(DQuat::IDENTITY, |(b, _)| pose.rotations[*b as usize]);
            let mut acc = glam::DVec4::ZERO;
            for &(b, w) in inf {
                let q = pose.rotations[b as usize];
                let q = if q.dot(reference) < 0.0 { -q } else { q };
                acc += glam::DVec4::from(q) * w;
            }
            let len = acc.length();
            if len > 1e-12 {
                DQuat::from_vec4(acc / len)
            } else {
                reference
            }
        })
        .collect()
}

/// A skinned mesh cut into separate pieces at its joints, the way a low-poly robot or an
/// armoured figure is built: each face goes to the bone that dominates most of its corners,
/// and a vertex shared by faces of several bones is copied once per bone, so the pieces
/// touch along their cuts but share nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct CutMesh {
    /// The pieces as one mesh (one connected component per piece, or more where a bone's
    /// faces are not connected).
    pub mesh: TriMesh,
    /// The weights carried to every copy.
    pub weights: SkinWeights,
    /// The bone of each piece's faces, per face.
    pub face_bones: Vec<usize>,
}

impl CutMesh {
    /// What [`Sequence::drive`](super::Sequence::drive) moves: the pieces on `body`'s rig,
    /// without soft tissue (the pieces are the body's skin cut, not a body of their own).
    pub fn driven<'a>(&'a self, body: &'a super::Body) -> super::Driven<'a> {
        super::Driven {
            mesh: &self.mesh,
            rig: &body.rig,
            weights: &self.weights,
            softness: None,
            variant: "cut",
            height: body.height(),
            beta: body.beta,
        }
    }
}

/// Cuts `mesh` at its joints ([`CutMesh`]). With `rigid`, every piece follows its bone alone
/// (weights one-hot): each piece moves by a rigid transform, the pieces slide against each
/// other at the joints as a robot's do. Otherwise each copy keeps its vertex's weights, and
/// the pieces deform with the skin and stay in contact. `shrink` pulls each piece towards
/// its centroid by that share of its size, opening a gap along the cuts (pieces that meet
/// only vertex for vertex would weld back into one).
pub fn cut_at_joints(mesh: &TriMesh, weights: &SkinWeights, rigid: bool, shrink: f64) -> CutMesh {
    let dominant = weights.dominant();
    let face_bones: Vec<usize> = mesh
        .triangles
        .iter()
        .map(|f| {
            let b = f.map(|v| dominant[v as usize]);
            if b[1] == b[2] { b[1] } else { b[0] }
        })
        .collect();
    let mut copy: std::collections::HashMap<(u32, usize), u32> = Default::default();
    let mut bone_of: Vec<usize> = Vec::new();
    let mut out = CutMesh {
        mesh: TriMesh::default(),
        weights: SkinWeights {
            bones: weights.bones,
            influences: Vec::new(),
        },
        face_bones: face_bones.clone(),
    };
    for (f, &bone) in mesh.triangles.iter().zip(&face_bones) {
        let tri = f.map(|v| {
            *copy.entry((v, bone)).or_insert_with(|| {
                out.mesh.positions.push(mesh.positions[v as usize]);
                bone_of.push(bone);
                out.weights.influences.push(if rigid {
                    vec![(bone as u16, 1.0)]
                } else {
                    weights.influences[v as usize].clone()
                });
                out.mesh.positions.len() as u32 - 1
            })
        });
        out.mesh.triangles.push(tri);
    }
    let mut centre = vec![(DVec3::ZERO, 0usize); bone_of.iter().max().map_or(0, |b| b + 1)];
    for (p, &b) in out.mesh.positions.iter().zip(&bone_of) {
        centre[b].0 += *p;
        centre[b].1 += 1;
    }
    for (p, b) in out.mesh.positions.iter_mut().zip(bone_of) {
        let c = centre[b].0 / centre[b].1 as f64;
        *p = c + (*p - c) * (1.0 - shrink);
    }
    out
}
