//! Checks that a generated body is a clean closed surface: watertight, 2-manifold,
//! consistently outward-oriented, one component of genus 0, without degenerate triangles
//! or self-intersections. The generator retries until these hold; tests assert them.

use std::collections::{HashMap, HashSet};

use glam::DVec3;

use crate::mesh::TriMesh;

/// What [`topology`] found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TopologyReport {
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub faces: usize,
    /// Undirected edges.
    pub edges: usize,
    /// Edges with one triangle (holes).
    pub boundary_edges: usize,
    /// Edges with more than two triangles.
    pub nonmanifold_edges: usize,
    /// Edges whose two triangles traverse them in the same direction (inconsistent
    /// orientation).
    pub misoriented_edges: usize,
    /// Vertices whose triangles do not form a single fan (pinch points).
    pub nonmanifold_vertices: usize,
    /// Vertices used by no triangle.
    pub unused_vertices: usize,
    /// Triangles with a repeated corner index.
    pub repeated_corners: usize,
    /// Connected components (over triangles).
    pub components: usize,
}

impl TopologyReport {
    /// Watertight, edge- and vertex-manifold and consistently oriented.
    pub fn is_closed_manifold(&self) -> bool {
        self.boundary_edges == 0
            && self.nonmanifold_edges == 0
            && self.misoriented_edges == 0
            && self.nonmanifold_vertices == 0
            && self.unused_vertices == 0
            && self.repeated_corners == 0
            && self.faces > 0
    }

    /// Euler characteristic `V - E + F`.
    pub fn euler_characteristic(&self) -> i64 {
        self.vertices as i64 - self.edges as i64 + self.faces as i64
    }
}

/// Counts boundary, non-manifold and misoriented edges, pinch vertices and components.
pub fn topology(mesh: &TriMesh) -> TopologyReport {
    let n = mesh.positions.len();
    let mut report = TopologyReport {
        vertices: n,
        faces: mesh.triangles.len(),
        ..Default::default()
    };
    // Directed edge -> count; undirected edge -> triangle count.
    let mut directed: HashMap<(u32, u32), u32> = HashMap::with_capacity(3 * mesh.triangles.len());
    let mut undirected: HashMap<(u32, u32), u32> = HashMap::with_capacity(3 * mesh.triangles.len());
    let mut used = vec![false; n];
    for t in &mesh.triangles {
        if t.iter().any(|&i| i as usize >= n) {
            report.repeated_corners += 1;
            continue;
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            report.repeated_corners += 1;
        }
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            used[a as usize] = true;
            *directed.entry((a, b)).or_default() += 1;
            *undirected.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    report.edges = undirected.len();
    for (&(a, b), &c) in &undirected {
        match c {
            1 => report.boundary_edges += 1,
            2 => {
                let ab = directed.get(&(a, b)).copied().unwrap_or(0);
                if ab != 1 {
                    report.misoriented_edges += 1;
                }
            }
            _ => report.nonmanifold_edges += 1,
        }
    }
    report.unused_vertices = used.iter().filter(|u| !**u).count();

    // Vertex fans: around v, each triangle (v, a, b) links a -> b; a manifold vertex's
    // links form one cycle through all its triangles.
    let mut fan: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        if t.iter().any(|&i| i as usize >= n) {
            continue;
        }
        for k in 0..3 {
            fan[t[k] as usize].push((t[(k + 1) % 3], t[(k + 2) % 3]));
        }
    }
    for links in &fan {
        if links.is_empty() {
            continue;
        }
        let next: HashMap<u32, u32> = links.iter().copied().collect();
        let start = links[0].0;
        let mut cur = start;
        let mut steps = 0;
        while let Some(&b) = next.get(&cur) {
            cur = b;
            steps += 1;
            if cur == start || steps > links.len() {
                break;
            }
        }
        if cur != start || steps != links.len() || next.len() != links.len() {
            report.nonmanifold_vertices += 1;
        }
    }

    // Components by union-find over triangle corners.
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in &mesh.triangles {
        if t.iter().any(|&i| i as usize >= n) {
            continue;
        }
        let r0 = find(&mut parent, t[0]);
        for &i in &t[1..] {
            let r = find(&mut parent, i);
            parent[r as usize] = r0;
        }
    }
    let mut roots = HashSet::new();
    for v in 0..n as u32 {
        if used[v as usize] {
            roots.insert(find(&mut parent, v));
        }
    }
    report.components = roots.len();
    report
}

/// Signed volume enclosed by the triangles (positive when they face outward).
pub fn signed_volume(mesh: &TriMesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Smallest triangle area relative to the mean triangle area.
pub fn min_relative_area(mesh: &TriMesh) -> f64 {
    let areas: Vec<f64> = crate::spatial::geometry::face_areas(&mesh.positions, &mesh.triangles);
    let mean = areas.iter().sum::<f64>() / areas.len().max(1) as f64;
    areas.iter().copied().fold(f64::INFINITY, f64::min) / mean
}

/// Number of pairs of triangles that cross each other (adjacent triangles only count when
/// their non-shared parts cross). A uniform grid keeps this near-linear.
pub fn self_intersections(mesh: &TriMesh) -> usize {
    let tris = &mesh.triangles;
    if tris.is_empty() {
        return 0;
    }
    let p = &mesh.positions;
    let mean_edge: f64 = tris
        .iter()
        .map(|t| p[t[0] as usize].distance(p[t[1] as usize]))
        .sum::<f64>()
        / tris.len() as f64;
    let cell = (2.0 * mean_edge).max(1e-9);
    let mut grid: HashMap<(i32, i32, i32), Vec<u32>> = HashMap::new();
    for (i, t) in tris.iter().enumerate() {
        let c = t.map(|k| p[k as usize]);
        let lo = ((c[0].min(c[1]).min(c[2])) / cell).floor();
        let hi = ((c[0].max(c[1]).max(c[2])) / cell).floor();
        for x in lo.x as i32..=hi.x as i32 {
            for y in lo.y as i32..=hi.y as i32 {
                for z in lo.z as i32..=hi.z as i32 {
                    grid.entry((x, y, z)).or_default().push(i as u32);
                }
            }
        }
    }
    let mut tested: HashSet<(u32, u32)> = HashSet::new();
    let mut count = 0;
    for members in grid.values() {
        for (k, &a) in members.iter().enumerate() {
            for &b in &members[k + 1..] {
                let key = (a.min(b), a.max(b));
                if !tested.insert(key) {
                    continue;
                }
                if triangles_cross(p, tris[a as usize], tris[b as usize]) {
                    count += 1;
                }
            }
        }
    }
    count
}

fn triangles_cross(p: &[DVec3], a: [u32; 3], b: [u32; 3]) -> bool {
    let shared: Vec<u32> = a.iter().copied().filter(|i| b.contains(i)).collect();
    let ta = a.map(|i| p[i as usize]);
    let tb = b.map(|i| p[i as usize]);
    match shared.len() {
        0 => {
            (0..3).any(|k| segment_hits(ta[k], ta[(k + 1) % 3], tb))
                || (0..3).any(|k| segment_hits(tb[k], tb[(k + 1) % 3], ta))
        }
        1 => {
            // Only the edges opposite the shared corner can cross the other triangle.
            let s = shared[0];
            let opposite = |t: [u32; 3], c: [DVec3; 3]| {
                let k = t.iter().position(|&i| i == s).unwrap_or(0);
                (c[(k + 1) % 3], c[(k + 2) % 3])
            };
            let (a0, a1) = opposite(a, ta);
            let (b0, b1) = opposite(b, tb);
            segment_hits(a0, a1, tb) || segment_hits(b0, b1, ta)
        }
        _ => false,
    }
}

/// Whether the open segment `p q` crosses the interior of triangle `t` (touching does not
/// count: the tolerances keep shared boundaries from reading as crossings).
fn segment_hits(p: DVec3, q: DVec3, t: [DVec3; 3]) -> bool {
    let d = q - p;
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let h = d.cross(e2);
    let det = e1.dot(h);
    let scale = d.length() * e1.length() * e2.length();
    if det.abs() <= 1e-12 * scale {
        return false;
    }
    let inv = 1.0 / det;
    let s = p - t[0];
    let u = inv * s.dot(h);
    let qv = s.cross(e1);
    let v = inv * d.dot(qv);
    let w = inv * e2.dot(qv);
    let eps = 1e-9;
    u > eps && v > eps && u + v < 1.0 - eps && w > eps && w < 1.0 - eps
}

/// Everything a generated body must satisfy, as one error message when it does not.
pub fn validate_closed_surface(mesh: &TriMesh) -> Result<(), String> {
    let report = topology(mesh);
    if !report.is_closed_manifold() {
        return Err(format!("not a closed oriented manifold: {report:?}"));
    }
    if report.components != 1 {
        return Err(format!("{} components", report.components));
    }
    if report.euler_characteristic() != 2 {
        return Err(format!(
            "genus {} (expected a sphere)",
            (2 - report.euler_characteristic()) / 2
        ));
    }
    if signed_volume(mesh) <= 0.0 {
        return Err("faces point inward".into());
    }
    let min_area = min_relative_area(mesh);
    // Written so that NaN fails too.
    if min_area.partial_cmp(&1e-4) != Some(std::cmp::Ordering::Greater) {
        return Err(format!(
            "degenerate triangle (area {min_area:.2e} of the mean)"
        ));
    }
    let crossings = self_intersections(mesh);
    if crossings > 0 {
        return Err(format!("{crossings} self-intersecting triangle pairs"));
    }
    Ok(())
}
