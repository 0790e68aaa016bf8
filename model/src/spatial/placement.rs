//! Placement of a character's separate pieces: the translation the Poisson solve leaves free.
//!
//! The solve (paper eq. 2) fixes each connected component only up to a translation. A mesh of
//! one skin needs just one, and its area-weighted centroid follows the source root. Game
//! characters are often many pieces (a robot's limbs, a head and its hair, a body and its
//! clothes, eyes), and no one piece carries the others: a robot's head shell may hold 40 % of
//! its area. So each piece is placed where it meets the pieces placed before it:
//!
//! - **Contacts.** A vertex of a piece within [`CONTACT_RADIUS`] of another piece (touching,
//!   or nearly, in the rest pose) is a contact. Its rest offset from the nearest vertex of the
//!   other piece is carried by the deformation of a face there (`J_f B_f^T d`: the offset in
//!   that face's frame, turned and stretched with it), exactly as a skinned joint carries a
//!   child bone.
//! - **Order.** Pieces are placed one at a time, growing from the largest: next the piece with
//!   the most contacts with those already placed (a tree like Prim's), so a forearm is placed
//!   at the elbow of the upper arm it touches, not by the head. A piece that touches nothing
//!   (an eye in its socket, a floating gem) is carried by the vertex pair closest to what is
//!   already placed: it follows the part it sits on.
//! - **Translation.** A piece moves by the weighted mean, over its contacts, of where the
//!   contact should be less where it is; a contact weighs its vertex's lumped mass times
//!   `(1 - d / radius)^2`, so the seam where pieces touch counts most. Then the whole mesh
//!   moves so its area-weighted centroid lands where the caller says (the source root); for
//!   one skin that is the one translation it ever had.
//!
//! The radius and the weighting were chosen on the oracle of 23 artist characters and a cut
//! body (docs/PARTS.md).
//!
//! Every step is linear in the solved positions and the Jacobians, so the placement has an
//! exact transpose ([`Placement::adjoint`]) and training runs through it. With the ground
//! truth's own Jacobians, pieces that touch are placed exactly wherever they move alike at the
//! contact; [`crate::learn::eval`]'s oracle measures what remains.

use crate::mesh::Components;
use crate::spatial::geometry;
use glam::{DMat3, DVec3};
use rstar::RTree;
use rstar::primitives::GeomWithData;

/// Distance, as a share of the mesh's largest extent, within which a vertex of one piece is
/// in contact with another piece (3.4 cm on a 1.7 m character).
pub const CONTACT_RADIUS: f64 = 0.02;

/// One contact of a piece with a piece placed before it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Link {
    /// The piece's vertex.
    vertex: u32,
    /// The nearest vertex of the piece it meets.
    anchor: u32,
    /// A face at the anchor, whose deformation carries the offset.
    face: u32,
    /// `B_face^T (rest vertex - rest anchor)`: the offset in the face's frame.
    local_offset: DVec3,
    /// The vertex's lumped mass over the piece's contacts' total.
    weight: f64,
}

/// How one piece is placed: by its links to the pieces placed before it.
#[derive(Debug, Clone, PartialEq)]
struct Piece {
    vertices: Vec<u32>,
    links: Vec<Link>,
}

/// The placement of every component of a mesh (see the module notes).
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Pieces in placement order; the first (the largest) has no links.
    pieces: Vec<Piece>,
    /// Every vertex with its lumped mass over the total: the centroid's weights.
    centroid: Vec<(u32, f64)>,
}

/// A point of a piece in its spatial index.
type Indexed = GeomWithData<[f64; 3], u32>;

impl Placement {
    /// The placement of `components` on the rest mesh.
    pub fn new(rest: &[DVec3], faces: &[[u32; 3]], components: &Components) -> Self {
        let mass = geometry::lumped_mass(rest, faces);
        let count = components.count();
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); count];
        for (v, &c) in components.of_vertex.iter().enumerate() {
            members[c as usize].push(v as u32);
        }
        let total: f64 = mass.iter().sum();
        let centroid = (0..rest.len() as u32)
            .map(|v| (v, mass[v as usize] / total))
            .collect();
        if count <= 1 {
            return Self {
                pieces: vec![Piece {
                    vertices: members.pop().unwrap_or_default(),
                    links: Vec::new(),
                }],
                centroid,
            };
        }

        let extent = crate::mesh::bounds(rest).map_or(0.0, |(lo, hi)| (hi - lo).max_element());
        let radius = CONTACT_RADIUS * extent;
        let trees: Vec<RTree<Indexed>> = members
            .iter()
            .map(|vs| {
                RTree::bulk_load(
                    vs.iter()
                        .map(|&v| Indexed::new(rest[v as usize].to_array(), v))
                        .collect(),
                )
            })
            .collect();
        let boxes: Vec<(DVec3, DVec3)> = members
            .iter()
            .map(|vs| {
                vs.iter().fold(
                    (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
                    |(lo, hi), &v| (lo.min(rest[v as usize]), hi.max(rest[v as usize])),
                )
            })
            .collect();
        let near = |c: usize, p: usize| {
            let ((a0, a1), (b0, b1)) = (boxes[c], boxes[p]);
            (a0 - radius).cmple(b1).all() && (b0 - radius).cmple(a1).all()
        };
        // contacts[c]: per other piece p near it, c's vertices within the radius of p, each
        // with its nearest vertex in p.
        let nearest = |v: u32, p: usize| -> (u32, f64) {
            let x = rest[v as usize];
            let hit = trees[p]
                .nearest_neighbor(&x.to_array())
                .expect("every component has vertices");
            (hit.data, x.distance(rest[hit.data as usize]))
        };
        let mut contacts: Vec<Vec<(usize, Vec<(u32, u32, f64)>)>> = vec![Vec::new(); count];
        for (c, found) in contacts.iter_mut().enumerate() {
            for p in (0..count).filter(|&p| p != c && near(c, p)) {
                let pairs: Vec<(u32, u32, f64)> = members[c]
                    .iter()
                    .filter_map(|&v| {
                        let (b, d) = nearest(v, p);
                        (d < radius).then_some((v, b, d))
                    })
                    .collect();
                if !pairs.is_empty() {
                    found.push((p, pairs));
                }
            }
        }
        // Who touches whom, the other way round: placing p adds to the counts of these.
        let mut touched_by: Vec<Vec<(usize, usize)>> = vec![Vec::new(); count];
        for (c, found) in contacts.iter().enumerate() {
            for (p, pairs) in found {
                touched_by[*p].push((c, pairs.len()));
            }
        }
        // Every vertex, with its piece, for the closest placed vertex of a piece that touches
        // nothing placed.
        let all: RTree<Indexed> = RTree::bulk_load(
            (0..rest.len() as u32)
                .map(|v| Indexed::new(rest[v as usize].to_array(), v))
                .collect(),
        );

        let frames = geometry::face_frames(rest, faces);
        let face_at = geometry::first_faces(faces, rest.len());
        let link = |(vertex, anchor): (u32, u32), weight: f64| {
            let face = face_at[anchor as usize];
            Link {
                vertex,
                anchor,
                face,
                local_offset: frames[face as usize].transpose()
                    * (rest[vertex as usize] - rest[anchor as usize]),
                weight,
            }
        };

        let mut placed = vec![false; count];
        // Contacts of each piece with the pieces placed so far.
        let mut touching = vec![0usize; count];
        let place = |p: usize, placed: &mut [bool], touching: &mut [usize]| {
            placed[p] = true;
            for &(c, n) in &touched_by[p] {
                touching[c] += n;
            }
        };
        place(0, &mut placed, &mut touching);
        let mut pieces = vec![Piece {
            vertices: std::mem::take(&mut members[0]),
            links: Vec::new(),
        }];
        for _ in 1..count {
            let best = (0..count)
                .filter(|&c| !placed[c])
                .max_by_key(|&c| (touching[c], std::cmp::Reverse(c)))
                .expect("a piece is left");
            let pairs: Vec<(u32, u32, f64)> = if touching[best] > 0 {
                contacts[best]
                    .iter()
                    .filter(|(p, _)| placed[*p])
                    .flat_map(|(_, pairs)| pairs.iter().copied())
                    .collect()
            } else {
                // Touches nothing placed: the closest vertex pair to what is.
                let of = &components.of_vertex;
                let closest = members[best]
                    .iter()
                    .filter_map(|&v| {
                        let x = rest[v as usize];
                        all.nearest_neighbor_iter(&x.to_array())
                            .find(|hit| placed[of[hit.data as usize] as usize])
                            .map(|hit| (x.distance(rest[hit.data as usize]), v, hit.data))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                    .expect("a piece has vertices and another is placed");
                vec![(closest.1, closest.2, 0.0)]
            };
            // Touching vertices count most: a seam moves with both sides, a layer a little
            // apart (a collar round a neck) may slide.
            let weight =
                |&(v, _, d): &(u32, u32, f64)| mass[v as usize] * (1.0 - d / radius).powi(2);
            // Every weight is positive: contacts lie inside the radius, vertices have area.
            let total: f64 = pairs.iter().map(weight).sum();
            let links = pairs
                .iter()
                .map(|pair| link((pair.0, pair.1), weight(pair) / total))
                .collect();
            place(best, &mut placed, &mut touching);
            pieces.push(Piece {
                vertices: std::mem::take(&mut members[best]),
                links,
            });
        }
        Self { pieces, centroid }
    }

    /// Number of pieces placed.
    pub fn piece_count(&self) -> usize {
        self.pieces.len()
    }

    /// Every contact by which a piece is placed, as `(vertex, anchor)` pairs: where the
    /// pieces meet, and so where the character's surface continues from one to the next.
    pub fn couplings(&self) -> Vec<(u32, u32)> {
        self.pieces
            .iter()
            .flat_map(|p| p.links.iter().map(|l| (l.vertex, l.anchor)))
            .collect()
    }

    /// The area-weighted centroid of `positions` (every piece).
    pub fn centroid(&self, positions: &[DVec3]) -> DVec3 {
        self.centroid
            .iter()
            .map(|&(v, w)| positions[v as usize] * w)
            .sum()
    }

    /// The weights of [`centroid`](Self::centroid): `(vertex, weight)`.
    pub fn centroid_weights(&self) -> impl Iterator<Item = (u32, f64)> + '_ {
        self.centroid.iter().copied()
    }

    /// Places the pieces of one frame's solved positions `x` (each correct up to its own
    /// translation) with that frame's Jacobians, then the centroid at `centroid`.
    pub fn apply(&self, x: &mut [DVec3], centroid: DVec3, jacobian: impl Fn(usize) -> DMat3) {
        for piece in self.pieces.iter().skip(1) {
            // Anchors lie in pieces placed before this one, so they are final.
            let shift: DVec3 = piece
                .links
                .iter()
                .map(|l| {
                    let target = x[l.anchor as usize] + jacobian(l.face as usize) * l.local_offset;
                    (target - x[l.vertex as usize]) * l.weight
                })
                .sum();
            for &v in &piece.vertices {
                x[v as usize] += shift;
            }
        }
        let shift = centroid - self.centroid(x);
        for p in x.iter_mut() {
            *p += shift;
        }
    }

    /// The transpose of [`apply`](Self::apply) for one frame: takes `dLoss/dX` in `g` back
    /// through the placement (the centroid's gradient is the sum of `g`), adding the contact
    /// faces' share to `grad_j`.
    pub fn adjoint(&self, g: &mut [DVec3], grad_j: &mut [DMat3]) {
        let total: DVec3 = g.iter().copied().sum();
        for &(v, w) in &self.centroid {
            g[v as usize] -= total * w;
        }
        // Later pieces read earlier ones, so they go back first.
        for piece in self.pieces.iter().skip(1).rev() {
            let total: DVec3 = piece.vertices.iter().map(|&v| g[v as usize]).sum();
            for l in &piece.links {
                let t = total * l.weight;
                g[l.anchor as usize] += t;
                g[l.vertex as usize] -= t;
                let q = l.local_offset;
                grad_j[l.face as usize] += DMat3::from_cols(t * q.x, t * q.y, t * q.z);
            }
        }
    }
}
