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

/// A UV sphere with `rings` latitude bands and `segments` longitude segments:
/// `2 * segments * (rings - 1)` triangles, any size (for benchmarks of a given face count).
pub fn uv_sphere(rings: u32, segments: u32, radius: f64) -> TriMesh {
    let (rings, segments) = (rings.max(2), segments.max(3));
    let mut positions = vec![DVec3::new(0.0, radius, 0.0)];
    for r in 1..rings {
        let theta = std::f64::consts::PI * r as f64 / rings as f64;
        for s in 0..segments {
            let phi = std::f64::consts::TAU * s as f64 / segments as f64;
            positions.push(
                radius
                    * DVec3::new(
                        theta.sin() * phi.cos(),
                        theta.cos(),
                        -theta.sin() * phi.sin(),
                    ),
            );
        }
    }
    positions.push(DVec3::new(0.0, -radius, 0.0));
    let south = positions.len() as u32 - 1;
    let ring = |r: u32, s: u32| 1 + (r - 1) * segments + s % segments;
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, ring(1, s), ring(1, s + 1)]);
        triangles.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r + 1, s + 1),
            );
            triangles.push([a, c, b]);
            triangles.push([b, c, d]);
        }
    }
    TriMesh {
        positions,
        triangles,
    }
}

/// A cube with each face split into `n x n` quads (two triangles each), projected onto a
/// sphere: `12 n^2` triangles of nearly even size and valence (a realistic sparsity pattern,
/// unlike a UV sphere's poles).
pub fn cube_sphere(n: u32, radius: f64) -> TriMesh {
    let n = n.max(1);
    let mut parts = Vec::new();
    let axes = [
        (DVec3::X, DVec3::Y, DVec3::Z),
        (DVec3::NEG_X, DVec3::Z, DVec3::Y),
        (DVec3::Y, DVec3::Z, DVec3::X),
        (DVec3::NEG_Y, DVec3::X, DVec3::Z),
        (DVec3::Z, DVec3::X, DVec3::Y),
        (DVec3::NEG_Z, DVec3::Y, DVec3::X),
    ];
    for (normal, u, v) in axes {
        // Orient each face so its triangles wind outward.
        let (u, v) = if u.cross(v).dot(normal) > 0.0 {
            (u, v)
        } else {
            (v, u)
        };
        let mut positions = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (a, b) = (
                    2.0 * i as f64 / n as f64 - 1.0,
                    2.0 * j as f64 / n as f64 - 1.0,
                );
                positions.push(normal + a * u + b * v);
            }
        }
        let id = |i: u32, j: u32| j * (n + 1) + i;
        let mut triangles = Vec::new();
        for j in 0..n {
            for i in 0..n {
                triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        parts.push(TriMesh {
            positions,
            triangles,
        });
    }
    let mut mesh = concat(&parts);
    for p in &mut mesh.positions {
        *p = p.normalize() * radius;
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::geometry::face_normals;

    #[test]
    fn closed_shapes_have_outward_normals_and_the_advertised_size() {
        for (mesh, faces) in [
            (icosphere(2, 1.0), 320),
            (uv_sphere(10, 12, 1.0), 2 * 12 * 9),
        ] {
            assert_eq!(mesh.triangles.len(), faces);
            let centroids = mesh
                .triangles
                .iter()
                .map(|t| t.iter().map(|&i| mesh.positions[i as usize]).sum::<DVec3>() / 3.0);
            for (n, c) in face_normals(&mesh.positions, &mesh.triangles)
                .iter()
                .zip(centroids)
            {
                assert!(n.dot(c) > 0.0, "normal points outward");
            }
        }
    }
}

/// A bumpy ellipsoid of `12 n^2` triangles (a [`cube_sphere`] squashed and rippled): the
/// benchmarks' stand-in for a character, since a sphere's exactly repeated Laplacian
/// eigenvalues are not what characters have and make the eigensolver crawl. The cube's face
/// seams are split, as an imported mesh's UV seams would be.
pub fn blob(n: u32) -> TriMesh {
    let mut mesh = cube_sphere(n, 1.0);
    for p in &mut mesh.positions {
        let bump = 1.0 + 0.15 * (3.0 * p.x + 1.0).sin() * (2.0 * p.y).cos() + 0.1 * p.z * p.z;
        *p = DVec3::new(1.3 * p.x, 0.8 * p.y, p.z) * bump;
    }
    mesh
}
