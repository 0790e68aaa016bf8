//! Simple closed-form meshes for tests, benchmarks and examples.

use super::TriMesh;
use glam::DVec3;
use std::collections::HashMap;

/// An icosphere of the given radius: the icosahedron with each triangle split into four
/// `subdivisions` times (20 * 4^s triangles), vertices projected onto the sphere.
pub fn icosphere(subdivisions: u32, radius: f64) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut positions: Vec<DVec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
        let mut mid = |a: u32, b: u32, positions: &mut Vec<DVec3>| {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                positions.push(((positions[a as usize] + positions[b as usize]) * 0.5).normalize());
                positions.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let ab = mid(a, b, &mut positions);
                let bc = mid(b, c, &mut positions);
                let ca = mid(c, a, &mut positions);
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    for p in &mut positions {
        *p *= radius;
    }
    TriMesh {
        positions,
        triangles,
    }
}

/// A flat `nx` x `nz` grid of quads (two triangles each) over `[0, sx] x [0, sz]` in the
/// `y = 0` plane, normals along +Y: an open surface with a boundary.
pub fn grid(nx: u32, nz: u32, sx: f64, sz: f64) -> TriMesh {
    let mut positions = Vec::new();
    for j in 0..=nz {
        for i in 0..=nx {
            positions.push(DVec3::new(
                sx * i as f64 / nx as f64,
                0.0,
                sz * j as f64 / nz as f64,
            ));
        }
    }
    let id = |i: u32, j: u32| j * (nx + 1) + i;
    let mut triangles = Vec::new();
    for j in 0..nz {
        for i in 0..nx {
            triangles.push([id(i, j), id(i, j + 1), id(i + 1, j)]);
            triangles.push([id(i + 1, j), id(i, j + 1), id(i + 1, j + 1)]);
        }
    }
    TriMesh {
        positions,
        triangles,
    }
}

/// Several meshes as one (parts stay separate components).
pub fn concat(parts: &[TriMesh]) -> TriMesh {
    let mut out = TriMesh::default();
    for part in parts {
        let base = out.positions.len() as u32;
        out.positions.extend(&part.positions);
        out.triangles
            .extend(part.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    out
}

/// The mesh moved by `offset`.
pub fn translated(mesh: &TriMesh, offset: DVec3) -> TriMesh {
    TriMesh {
        positions: mesh.positions.iter().map(|&p| p + offset).collect(),
        triangles: mesh.triangles.clone(),
    }
}
