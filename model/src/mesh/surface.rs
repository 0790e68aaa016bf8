//! The welded, cleaned surface that operators are built on, and its map back to the
//! imported vertex buffer.

use super::{AxisConvention, CANONICAL_HEIGHT, MeshError, Normalization, TriMesh, bounds};
use glam::DVec3;
use std::collections::HashMap;

/// How to turn an imported mesh into a [`Surface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrepareOptions {
    /// Which file axes are up and forward.
    pub convention: AxisConvention,
    /// Height of the canonical frame in metres; `None` keeps the mesh as it is (no rotation,
    /// scale or translation: for data already canonical, such as generated bodies).
    pub height: Option<f64>,
    /// Vertices closer than this fraction of the bounding-box diagonal are one vertex.
    pub weld_tolerance: f64,
    /// Triangles with area below this fraction of the squared diagonal are degenerate.
    pub degenerate_area: f64,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        Self {
            convention: AxisConvention::default(),
            height: Some(CANONICAL_HEIGHT),
            weld_tolerance: 1e-6,
            degenerate_area: 1e-14,
        }
    }
}

/// Where an imported vertex lives on the surface: a surface vertex plus a rest offset
/// (zero for vertices that were welded; the rest offset for vertices that only belonged
/// to degenerate triangles and now follow their nearest neighbour).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VertexLink {
    /// Index of the surface vertex.
    pub vertex: u32,
    /// Rest-pose offset from that vertex, in the canonical frame.
    pub offset: DVec3,
}

/// Connected components of a surface.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Components {
    /// Component of each surface vertex; components are numbered by decreasing area, so
    /// component 0 is the main one.
    pub of_vertex: Vec<u32>,
    /// Total area of each component.
    pub areas: Vec<f64>,
}

impl Components {
    /// Number of components.
    pub fn count(&self) -> usize {
        self.areas.len()
    }
}

/// What preparation found and changed, for people to read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PrepareReport {
    /// Vertices in the imported buffer.
    pub imported_vertices: usize,
    /// Triangles in the imported buffer.
    pub imported_triangles: usize,
    /// Distinct positions after welding seams.
    pub welded_vertices: usize,
    /// Triangles dropped from the operators for zero or near-zero area.
    pub degenerate_triangles: usize,
    /// Welded vertices used by no remaining triangle (they follow their nearest neighbour).
    pub unreferenced_vertices: usize,
    /// Edges with one triangle (holes and open borders).
    pub boundary_edges: usize,
    /// Edges with more than two triangles.
    pub nonmanifold_edges: usize,
}

/// A clean triangle surface in the canonical frame: welded, without degenerate triangles,
/// every vertex used, with components and the way back to the imported buffer.
#[derive(Debug, Clone)]
pub struct Surface {
    /// Vertex positions in the canonical frame.
    pub positions: Vec<DVec3>,
    /// Triangles over `positions`.
    pub faces: Vec<[u32; 3]>,
    /// One link per imported vertex.
    pub links: Vec<VertexLink>,
    /// Connected components.
    pub components: Components,
    /// The map from the file's frame into the canonical one.
    pub normalization: Normalization,
    /// What preparation did.
    pub report: PrepareReport,
}

impl Surface {
    /// Prepares an imported mesh: normalise, weld, drop degenerate triangles, find components.
    pub fn prepare(mesh: &TriMesh, options: &PrepareOptions) -> Result<Self, MeshError> {
        mesh.validate()?;
        if !(options.weld_tolerance >= 0.0 && options.degenerate_area >= 0.0) {
            return Err(MeshError::InvalidOption(
                "tolerances must be non-negative".into(),
            ));
        }
        let normalization = match options.height {
            Some(h) => Normalization::fit(&mesh.positions, options.convention, h)?,
            None => Normalization::IDENTITY,
        };
        let canonical: Vec<DVec3> = mesh
            .positions
            .iter()
            .map(|&p| normalization.apply_point(p))
            .collect();
        let (lo, hi) = bounds(&canonical).ok_or(MeshError::Empty {
            detail: String::new(),
        })?;
        let diagonal = (hi - lo).length();
        if !(diagonal.is_finite() && diagonal > 0.0) {
            return Err(MeshError::DegenerateExtent {
                extent: (hi - lo).to_array(),
            });
        }

        let welded_of = weld(&canonical, options.weld_tolerance * diagonal);
        let welded_count = welded_of.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
        let mut welded_pos = vec![DVec3::ZERO; welded_count];
        // The first imported vertex of a weld class gives its position (they agree to within
        // the tolerance); walking backwards leaves the first one written last.
        for (i, &w) in welded_of.iter().enumerate().rev() {
            welded_pos[w as usize] = canonical[i];
        }

        let min_area = options.degenerate_area * diagonal * diagonal;
        let mut kept = Vec::with_capacity(mesh.triangles.len());
        let mut degenerate = 0;
        for t in &mesh.triangles {
            let f = t.map(|i| welded_of[i as usize]);
            let [a, b, c] = f.map(|i| welded_pos[i as usize]);
            let area = 0.5 * (b - a).cross(c - a).length();
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] || !(area > min_area) {
                degenerate += 1;
            } else {
                kept.push(f);
            }
        }
        if kept.is_empty() {
            return Err(MeshError::AllDegenerate(mesh.triangles.len()));
        }

        // Compact to the vertices some kept triangle uses.
        let mut surface_of = vec![u32::MAX; welded_count];
        let mut positions = Vec::new();
        for f in &kept {
            for &w in f {
                if surface_of[w as usize] == u32::MAX {
                    surface_of[w as usize] = positions.len() as u32;
                    positions.push(welded_pos[w as usize]);
                }
            }
        }
        let faces: Vec<[u32; 3]> = kept
            .iter()
            .map(|f| f.map(|w| surface_of[w as usize]))
            .collect();
        let unreferenced: Vec<usize> = (0..welded_count)
            .filter(|&w| surface_of[w] == u32::MAX)
            .collect();
        let mut welded_link: Vec<VertexLink> = surface_of
            .iter()
            .map(|&s| VertexLink {
                vertex: s,
                offset: DVec3::ZERO,
            })
            .collect();
        for &w in &unreferenced {
            let p = welded_pos[w];
            let (nearest, _) = positions
                .iter()
                .enumerate()
                .map(|(i, q)| (i, q.distance_squared(p)))
                .fold(
                    (0, f64::INFINITY),
                    |best, x| if x.1 < best.1 { x } else { best },
                );
            welded_link[w] = VertexLink {
                vertex: nearest as u32,
                offset: p - positions[nearest],
            };
        }
        let links = welded_of.iter().map(|&w| welded_link[w as usize]).collect();

        let components = components(&positions, &faces);
        let (boundary_edges, nonmanifold_edges) = edge_counts(&faces);
        let report = PrepareReport {
            imported_vertices: mesh.positions.len(),
            imported_triangles: mesh.triangles.len(),
            welded_vertices: welded_count,
            degenerate_triangles: degenerate,
            unreferenced_vertices: unreferenced.len(),
            boundary_edges,
            nonmanifold_edges,
        };
        Ok(Self {
            positions,
            faces,
            links,
            components,
            normalization,
            report,
        })
    }

    /// Surface positions expanded to the imported vertex buffer, in the canonical frame.
    /// `deformed` gives one position per surface vertex.
    pub fn expand(&self, deformed: &[DVec3]) -> Vec<DVec3> {
        self.links
            .iter()
            .map(|l| deformed[l.vertex as usize] + l.offset)
            .collect()
    }

    /// The inverse of [`expand`](Self::expand): per surface vertex, the position of an
    /// imported vertex welded to it (e.g. ground truth given in the imported order).
    pub fn gather(&self, imported: &[DVec3]) -> Vec<DVec3> {
        let mut out = vec![None; self.positions.len()];
        for (i, l) in self.links.iter().enumerate() {
            if l.offset == DVec3::ZERO && out[l.vertex as usize].is_none() {
                out[l.vertex as usize] = Some(imported[i]);
            }
        }
        // Every surface vertex has a welded imported vertex (offsets are only for vertices
        // that lost all their triangles), so the fallback is never taken.
        out.iter()
            .zip(&self.positions)
            .map(|(p, rest)| p.unwrap_or(*rest))
            .collect()
    }
}

/// Weld classes: for every point, the index of its class (numbered by first appearance).
fn weld(points: &[DVec3], tolerance: f64) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..points.len() as u32).collect();
    if tolerance > 0.0 {
        let key = |p: DVec3| {
            let q = (p / tolerance).floor();
            (q.x as i64, q.y as i64, q.z as i64)
        };
        let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
        for (i, &p) in points.iter().enumerate() {
            let (x, y, z) = key(p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(cell) = grid.get(&(x + dx, y + dy, z + dz)) {
                            for &j in cell {
                                if points[j as usize].distance(p) <= tolerance {
                                    union(&mut parent, i as u32, j);
                                }
                            }
                        }
                    }
                }
            }
            grid.entry((x, y, z)).or_default().push(i as u32);
        }
    } else {
        let mut exact: HashMap<[u64; 3], u32> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            let j = *exact
                .entry(p.to_array().map(f64::to_bits))
                .or_insert(i as u32);
            union(&mut parent, i as u32, j);
        }
    }
    let mut class = vec![u32::MAX; points.len()];
    let mut next = 0;
    (0..points.len())
        .map(|i| {
            let root = find(&mut parent, i as u32) as usize;
            if class[root] == u32::MAX {
                class[root] = next;
                next += 1;
            }
            class[root]
        })
        .collect()
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        parent[x as usize] = parent[parent[x as usize] as usize];
        x = parent[x as usize];
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb) as usize] = ra.min(rb);
    }
}

/// Connected components by shared vertices, numbered by decreasing area.
fn components(positions: &[DVec3], faces: &[[u32; 3]]) -> Components {
    let mut parent: Vec<u32> = (0..positions.len() as u32).collect();
    for f in faces {
        union(&mut parent, f[0], f[1]);
        union(&mut parent, f[1], f[2]);
    }
    let roots: Vec<u32> = (0..positions.len() as u32)
        .map(|v| find(&mut parent, v))
        .collect();
    let mut area_of_root: HashMap<u32, f64> = HashMap::new();
    for f in faces {
        let [a, b, c] = f.map(|i| positions[i as usize]);
        *area_of_root.entry(roots[f[0] as usize]).or_default() +=
            0.5 * (b - a).cross(c - a).length();
    }
    let mut order: Vec<(u32, f64)> = area_of_root.into_iter().collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let index: HashMap<u32, u32> = order
        .iter()
        .enumerate()
        .map(|(i, &(r, _))| (r, i as u32))
        .collect();
    Components {
        of_vertex: roots.iter().map(|r| index[r]).collect(),
        areas: order.iter().map(|&(_, a)| a).collect(),
    }
}

/// Counts of boundary edges (one triangle) and non-manifold edges (three or more).
fn edge_counts(faces: &[[u32; 3]]) -> (usize, usize) {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let boundary = count.values().filter(|&&c| c == 1).count();
    let nonmanifold = count.values().filter(|&&c| c > 2).count();
    (boundary, nonmanifold)
}
