//! The Poisson solve (paper eq. 2): integrate per-face Jacobians into vertex positions, and
//! its adjoint for training.
//!
//! With `G_i` the two gradient rows of face `i` and `J_i[:, 0..2]` the first two Jacobian
//! columns, the solve minimises `sum_i A_i |G_i X - J_i[:, 0..2]^T|^2`, i.e. `L X = G^T A J`
//! with `L = G^T A G`. `L` is singular (one constant per connected component), so one vertex
//! per component is pinned and the reduced system is factorised once per mesh (sparse Cholesky
//! with an approximate-minimum-degree ordering); on large meshes it is kept in two forms,
//! simplicial for one frame and supernodal for windows of many. The translation is then fixed per component: the
//! main component's area-weighted centroid goes where the caller says (the source root);
//! every other component keeps its rest offset from the nearest point of the main component,
//! carried by that point's local deformation, so eyes and buttons stay attached.
//!
//! The whole map `J -> X` is linear, and [`PoissonSolver::adjoint`] is its exact transpose:
//! the same factorisation applied to the incoming gradient (`L` is symmetric).

use crate::geometry::{self, SparseMatrix};
use crate::mesh::{Components, MeshError};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::{Conj, MatMut, Par, Side};
use glam::{DMat3, DVec3};

/// Unknowns x right-hand sides from which the factorisation and the solve use threads.
const PARALLEL_WORK: usize = 200_000;

/// Right-hand sides one thread solves together: half a 32-frame window on two threads
/// (measured on 10k unknowns: 8.3 ms for the window against 10.8 ms in blocks of 12).
pub const SOLVE_BLOCK: usize = 48;

/// A sparse symmetric positive-definite factorisation `A = L L^T` (fill-reducing ordering).
#[derive(Debug, Clone)]
pub struct SparseCholesky {
    symbolic: std::sync::Arc<SymbolicCholesky<u32>>,
    values: Vec<f64>,
}

impl SparseCholesky {
    /// Factorises a symmetric positive-definite matrix (both triangles stored), supernodal
    /// where faer's flop estimate prefers it: the fast form for many right-hand sides.
    pub fn new(matrix: &SparseMatrix) -> Result<Self, MeshError> {
        Self::with_threshold(matrix, SupernodalThreshold::AUTO)
    }

    /// The same factorisation kept simplicial (one sparse column per unknown). It stores
    /// fewer entries and has no dense-block overhead, so it solves one to four right-hand
    /// sides faster than the supernodal form (0.8 against 1.2 ms for three on 10k
    /// unknowns), and many more slowly.
    pub fn simplicial(matrix: &SparseMatrix) -> Result<Self, MeshError> {
        Self::with_threshold(matrix, SupernodalThreshold::FORCE_SIMPLICIAL)
    }

    fn with_threshold(
        matrix: &SparseMatrix,
        threshold: SupernodalThreshold,
    ) -> Result<Self, MeshError> {
        let symbolic = factorize_symbolic_cholesky(
            matrix.symbolic(),
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: threshold,
                ..Default::default()
            },
        )
        .map_err(|e| MeshError::Factorisation(format!("{e:?}")))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let par = if matrix.nrows() >= PARALLEL_WORK {
            Par::rayon(0)
        } else {
            Par::Seq
        };
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| MeshError::Factorisation("out of memory".into()))?;
        symbolic
            .factorize_numeric_llt(
                &mut values,
                matrix.as_ref(),
                Side::Upper,
                LltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| MeshError::Factorisation(e.to_string()))?;
        Ok(Self {
            symbolic: std::sync::Arc::new(symbolic),
            values,
        })
    }

    /// Whether the factor is stored in dense supernodal blocks (else simplicial).
    pub fn is_supernodal(&self) -> bool {
        matches!(self.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_))
    }

    /// Dimension of the system.
    pub fn dim(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Non-zeros in the factor.
    pub fn factor_nonzeros(&self) -> usize {
        self.values.len()
    }

    /// Solves `A X = B` in place for every column of `rhs`: with several threads, the
    /// columns split between them, each block solved on one thread.
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>) {
        let threads = if self.dim() * rhs.ncols() >= PARALLEL_WORK {
            rayon::current_num_threads()
        } else {
            1
        };
        self.solve_split(rhs, threads);
    }

    fn solve_split(&self, rhs: MatMut<'_, f64>, threads: usize) {
        let cols = rhs.ncols();
        if threads <= 1 || cols < 2 {
            return self.solve_sequential(rhs);
        }
        let half = threads / 2;
        let (left, right) = rhs.split_at_col_mut(cols * half / threads);
        rayon::join(
            || self.solve_split(left, half),
            || self.solve_split(right, threads - half),
        );
    }

    fn solve_sequential(&self, mut rhs: MatMut<'_, f64>) {
        let mut mem = MemBuffer::new(
            self.symbolic
                .solve_in_place_scratch::<f64>(SOLVE_BLOCK.min(rhs.ncols()), Par::Seq),
        );
        let llt = LltRef::new(&self.symbolic, &self.values);
        let mut start = 0;
        while start < rhs.ncols() {
            let n = SOLVE_BLOCK.min(rhs.ncols() - start);
            llt.solve_in_place_with_conj(
                Conj::No,
                rhs.as_mut().subcols_mut(start, n),
                Par::Seq,
                MemStack::new(&mut mem),
            );
            start += n;
        }
    }
}

/// How a secondary component is held to the main one.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Attachment {
    /// Main-component vertex nearest to the component.
    anchor: u32,
    /// A main-component face at the anchor, whose deformation carries the offset.
    face: u32,
    /// `B_face^T (rest centroid - rest anchor)`: the offset in the face's frame.
    local_offset: DVec3,
}

#[derive(Debug, Clone)]
struct ComponentFix {
    vertices: Vec<u32>,
    /// Lumped mass of each vertex over the component's total (centroid weights).
    weights: Vec<f64>,
    /// `None` for the main component.
    attachment: Option<Attachment>,
}

impl ComponentFix {
    /// The component's mass-weighted mean of `positions`.
    fn mean(&self, positions: &[DVec3]) -> DVec3 {
        self.vertices
            .iter()
            .zip(&self.weights)
            .map(|(&v, &w)| positions[v as usize] * w)
            .sum()
    }
}

/// Integrates Jacobians into positions on one mesh: factorised once (on large meshes in two
/// forms, one for a single frame and one for many), then one sparse solve per batch of
/// frames.
#[derive(Debug, Clone)]
pub struct PoissonSolver {
    vertex_count: usize,
    face_count: usize,
    /// `G^T A` by rows of the reduced system: row `r`'s face corners are
    /// `corner_start[r]..corner_start[r + 1]`, each a face and the weights of its Jacobian's
    /// first two columns, so a right-hand side is gathered row by row (and the adjoint
    /// scatters back the same way).
    corner_start: Vec<u32>,
    corners: Vec<(u32, [f64; 2])>,
    /// Row of each vertex in the reduced system; `None` for pinned vertices.
    reduced: Vec<Option<u32>>,
    /// `L` factorised for many frames at once (supernodal on large meshes).
    cholesky: SparseCholesky,
    /// The same `L` kept simplicial for one frame (faster for three right-hand sides), where
    /// `cholesky` is supernodal.
    single_frame: Option<SparseCholesky>,
    components: Vec<ComponentFix>,
}

impl PoissonSolver {
    /// Builds and factorises the solver for a rest pose with the given components.
    pub fn new(
        rest: &[DVec3],
        faces: &[[u32; 3]],
        components: &Components,
    ) -> Result<Self, MeshError> {
        let n = rest.len();
        if components.of_vertex.len() != n {
            return Err(MeshError::InvalidOption(
                "components do not match the vertex count".into(),
            ));
        }
        let mass = geometry::lumped_mass(rest, faces);
        let mut fixes: Vec<ComponentFix> = (0..components.count())
            .map(|_| ComponentFix {
                vertices: Vec::new(),
                weights: Vec::new(),
                attachment: None,
            })
            .collect();
        for (v, &c) in components.of_vertex.iter().enumerate() {
            fixes[c as usize].vertices.push(v as u32);
        }
        let mut reduced = vec![None; n];
        let mut rows = 0u32;
        for fix in &mut fixes {
            let total: f64 = fix.vertices.iter().map(|&v| mass[v as usize]).sum();
            fix.weights = fix
                .vertices
                .iter()
                .map(|&v| mass[v as usize] / total)
                .collect();
            // The first vertex of each component is pinned.
            for &v in &fix.vertices[1..] {
                reduced[v as usize] = Some(rows);
                rows += 1;
            }
        }
        let laplacian = geometry::reduced_laplacian(rest, faces, &reduced, rows as usize);
        let cholesky = SparseCholesky::new(&laplacian)?;
        let single_frame = if cholesky.is_supernodal() {
            Some(SparseCholesky::simplicial(&laplacian)?)
        } else {
            None
        };

        // Attach every secondary component to the nearest main vertex (to its centroid).
        let frames = geometry::face_frames(rest, faces);
        let mut face_at = vec![u32::MAX; n];
        for (i, f) in faces.iter().enumerate() {
            for &v in f {
                if face_at[v as usize] == u32::MAX {
                    face_at[v as usize] = i as u32;
                }
            }
        }
        if let Some((main, rest_fixes)) = fixes.split_first_mut() {
            for fix in rest_fixes {
                let centroid = fix.mean(rest);
                let anchor = main
                    .vertices
                    .iter()
                    .copied()
                    .min_by(|&a, &b| {
                        rest[a as usize]
                            .distance_squared(centroid)
                            .total_cmp(&rest[b as usize].distance_squared(centroid))
                    })
                    .expect("the main component has vertices");
                let face = face_at[anchor as usize];
                let local_offset =
                    frames[face as usize].transpose() * (centroid - rest[anchor as usize]);
                fix.attachment = Some(Attachment {
                    anchor,
                    face,
                    local_offset,
                });
            }
        }
        let coeffs = geometry::gradient_coefficients(rest, faces);
        let areas = geometry::face_areas(rest, faces);
        let mut by_row: Vec<(u32, u32, [f64; 2])> = Vec::with_capacity(3 * faces.len());
        for (i, f) in faces.iter().enumerate() {
            for (k, &v) in f.iter().enumerate() {
                if let Some(r) = reduced[v as usize] {
                    let w = [coeffs[i][0][k] * areas[i], coeffs[i][1][k] * areas[i]];
                    by_row.push((r, i as u32, w));
                }
            }
        }
        by_row.sort_by_key(|c| c.0);
        let corner_start = (0..=rows)
            .map(|r| by_row.partition_point(|c| c.0 < r) as u32)
            .collect();
        let corners = by_row.into_iter().map(|(_, i, w)| (i, w)).collect();
        Ok(Self {
            vertex_count: n,
            face_count: faces.len(),
            corner_start,
            corners,
            reduced,
            cholesky,
            single_frame,
            components: fixes,
        })
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.face_count
    }

    /// Non-zeros of the many-frame Cholesky factor (a measure of solve cost).
    pub fn factor_nonzeros(&self) -> usize {
        self.cholesky.factor_nonzeros()
    }

    /// Non-zeros of the separate single-frame factor, where there is one: on meshes large
    /// enough that the many-frame factor is supernodal.
    pub fn single_frame_nonzeros(&self) -> Option<usize> {
        self.single_frame
            .as_ref()
            .map(SparseCholesky::factor_nonzeros)
    }

    /// Area-weighted centroid of the main component of `positions`.
    pub fn centroid(&self, positions: &[DVec3]) -> DVec3 {
        self.components[0].mean(positions)
    }

    /// The weights of [`centroid`](Self::centroid): `(vertex, weight)` of the main component.
    pub fn centroid_weights(&self) -> impl Iterator<Item = (u32, f64)> + '_ {
        let main = &self.components[0];
        main.vertices
            .iter()
            .copied()
            .zip(main.weights.iter().copied())
    }

    /// Positions for one frame of Jacobians (one per face), the main component's centroid
    /// placed at `centroid`.
    pub fn solve(&self, jacobians: &[DMat3], centroid: DVec3) -> Vec<DVec3> {
        self.solve_frames(jacobians, &[centroid])
    }

    /// Positions for `T = centroids.len()` frames at once (one solve with `3T` right-hand
    /// sides). `jacobians` holds the frames one after another (`T * F` matrices); the result
    /// holds `T * V` positions, frame-major.
    pub fn solve_frames(&self, jacobians: &[DMat3], centroids: &[DVec3]) -> Vec<DVec3> {
        let (f, t) = (self.face_count, centroids.len());
        assert_eq!(
            jacobians.len(),
            f * t,
            "expected {t} frames of {f} Jacobians"
        );
        self.solve_frames_with(centroids, |frame, face| jacobians[frame * f + face])
    }

    /// [`solve_frames`](Self::solve_frames) reading Jacobian `face` of frame `frame` through
    /// `jacobian`, so a caller holding another layout (the network's row-major `f32`) needs
    /// no copy. Frames are assembled and placed in parallel.
    pub fn solve_frames_with(
        &self,
        centroids: &[DVec3],
        jacobian: impl Fn(usize, usize) -> DMat3 + Sync,
    ) -> Vec<DVec3> {
        use rayon::prelude::*;
        let (t, n) = (centroids.len(), self.cholesky.dim());
        // Column-major right-hand sides, three columns (x, y, z) per frame.
        let mut rhs = vec![0.0f64; n * 3 * t];
        rhs.par_chunks_exact_mut(3 * n)
            .enumerate()
            .for_each(|(frame, cols)| {
                let (cx, rest) = cols.split_at_mut(n);
                let (cy, cz) = rest.split_at_mut(n);
                self.gather_rows([cx, cy, cz], |face| jacobian(frame, face));
            });
        self.factor_for(t)
            .solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, n, 3 * t));
        let mut out = vec![DVec3::ZERO; t * self.vertex_count];
        out.par_chunks_exact_mut(self.vertex_count)
            .enumerate()
            .for_each(|(frame, x)| {
                let cols = &rhs[frame * 3 * n..(frame + 1) * 3 * n];
                for (v, r) in self.reduced.iter().enumerate() {
                    if let Some(r) = r {
                        let r = *r as usize;
                        x[v] = DVec3::new(cols[r], cols[n + r], cols[2 * n + r]);
                    }
                }
                for fix in &self.components {
                    let mean = fix.mean(x);
                    let target = match fix.attachment {
                        None => centroids[frame],
                        Some(a) => {
                            x[a.anchor as usize] + jacobian(frame, a.face as usize) * a.local_offset
                        }
                    };
                    // Components come main first, so anchors are final before they are read.
                    for &v in &fix.vertices {
                        x[v as usize] += target - mean;
                    }
                }
            });
        out
    }

    /// One frame's right-hand side `G^T A J` into its columns `x`, `y`, `z`. (Splitting one
    /// frame between threads was slower on 10k unknowns: waking a thread costs about as much.)
    fn gather_rows(&self, [x, y, z]: [&mut [f64]; 3], jacobian: impl Fn(usize) -> DMat3) {
        for (row, ((x, y), z)) in x.iter_mut().zip(y).zip(z).enumerate() {
            let mut g = DVec3::ZERO;
            for &(face, [w0, w1]) in self.row_corners(row) {
                let j = jacobian(face as usize);
                g += j.x_axis * w0 + j.y_axis * w1;
            }
            (*x, *y, *z) = (g.x, g.y, g.z);
        }
    }

    /// Row `row`'s face corners in `G^T A`: `(face, weights of its Jacobian's first two
    /// columns)`.
    fn row_corners(&self, row: usize) -> &[(u32, [f64; 2])] {
        &self.corners[self.corner_start[row] as usize..self.corner_start[row + 1] as usize]
    }

    /// The factorisation that solves `frames` frames (three right-hand sides each) fastest.
    fn factor_for(&self, frames: usize) -> &SparseCholesky {
        match &self.single_frame {
            Some(single) if frames == 1 => single,
            _ => &self.cholesky,
        }
    }

    /// The adjoint (transpose) of [`solve`](Self::solve) with respect to the Jacobians: given
    /// `dLoss/dX` (one vector per vertex) returns `dLoss/dJ` (one matrix per face). The
    /// centroid enters additively, so its gradient is the sum of `dLoss/dX` over the main
    /// component.
    pub fn adjoint(&self, grad_positions: &[DVec3]) -> Vec<DMat3> {
        self.adjoint_frames(grad_positions, 1)
    }

    /// [`adjoint`](Self::adjoint) for `frames` frames at once (frame-major in and out).
    pub fn adjoint_frames(&self, grad_positions: &[DVec3], frames: usize) -> Vec<DMat3> {
        let (n, f) = (self.vertex_count, self.face_count);
        assert_eq!(
            grad_positions.len(),
            n * frames,
            "expected {frames} frames of {n} gradients"
        );
        let mut grad_j = vec![DMat3::ZERO; f * frames];
        let m = self.cholesky.dim();
        let mut rhs = vec![0.0f64; m * 3 * frames];
        for frame in 0..frames {
            let mut g = grad_positions[frame * n..(frame + 1) * n].to_vec();
            let gj = &mut grad_j[frame * f..(frame + 1) * f];
            // Secondary components last in the forward pass, so first here.
            for fix in self.components.iter().rev() {
                let total: DVec3 = fix.vertices.iter().map(|&v| g[v as usize]).sum();
                if let Some(a) = fix.attachment {
                    g[a.anchor as usize] += total;
                    let q = a.local_offset;
                    gj[a.face as usize] += DMat3::from_cols(total * q.x, total * q.y, total * q.z);
                }
                for (&v, &w) in fix.vertices.iter().zip(&fix.weights) {
                    g[v as usize] -= total * w;
                }
            }
            let cols = &mut rhs[frame * 3 * m..(frame + 1) * 3 * m];
            for (v, r) in self.reduced.iter().enumerate() {
                if let Some(r) = r {
                    for d in 0..3 {
                        cols[d * m + *r as usize] = g[v][d];
                    }
                }
            }
        }
        self.factor_for(frames)
            .solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, m, 3 * frames));
        // `(G^T A)^T`: each row's solution goes back to the faces at its corners.
        for (frame, gj) in grad_j.chunks_exact_mut(f).enumerate() {
            let cols = &rhs[frame * 3 * m..(frame + 1) * 3 * m];
            for row in 0..m {
                let b = DVec3::new(cols[row], cols[m + row], cols[2 * m + row]);
                for &(face, [w0, w1]) in self.row_corners(row) {
                    let out = &mut gj[face as usize];
                    out.x_axis += b * w0;
                    out.y_axis += b * w1;
                }
            }
        }
        grad_j
    }
}

/// The Poisson solve as a differentiable candle operation (paper eq. 2 inside the network).
///
/// Input: Jacobians `(T, F, 9)`, each row-major 3x3 (`[3 r + c] = J[r][c]`, column `c` the
/// image of `e1`, `e2`, `n`). Output: positions `(T, V, 3)` with the main component's
/// centroid at the origin (callers add the root trajectory). The backward pass is
/// [`PoissonSolver::adjoint_frames`]: the same factorisation on the incoming gradient.
#[derive(Debug, Clone)]
pub struct PoissonOp {
    /// The factorised solver of the mesh.
    pub solver: std::sync::Arc<PoissonSolver>,
}

/// Row-major 3x3 values to a matrix.
pub fn mat3_from_row_major(v: &[f32]) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(v[0] as f64, v[3] as f64, v[6] as f64),
        DVec3::new(v[1] as f64, v[4] as f64, v[7] as f64),
        DVec3::new(v[2] as f64, v[5] as f64, v[8] as f64),
    )
}

/// A matrix to row-major 3x3 values.
pub fn mat3_to_row_major(m: &DMat3) -> [f32; 9] {
    let r = m.transpose().to_cols_array();
    r.map(|x| x as f32)
}

impl PoissonOp {
    fn frames_of(&self, dims: &[usize]) -> candle_core::Result<usize> {
        match dims {
            [t, f, 9] if *f == self.solver.face_count() => Ok(*t),
            _ => candle_core::bail!(
                "poisson: expected Jacobians of shape (T, {}, 9), got {dims:?}",
                self.solver.face_count()
            ),
        }
    }
}

impl candle_core::CustomOp1 for PoissonOp {
    fn name(&self) -> &'static str {
        "poisson"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let t = self.frames_of(layout.dims())?;
        let data = match storage {
            candle_core::CpuStorage::F32(d) => d,
            _ => candle_core::bail!("poisson: Jacobians must be f32"),
        };
        let data = match layout.contiguous_offsets() {
            Some((a, b)) => &data[a..b],
            None => candle_core::bail!("poisson: Jacobians must be contiguous"),
        };
        let f = self.solver.face_count();
        let x = self
            .solver
            .solve_frames_with(&vec![DVec3::ZERO; t], |frame, face| {
                mat3_from_row_major(&data[(frame * f + face) * 9..][..9])
            });
        let out: Vec<f32> = x
            .iter()
            .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect();
        Ok((
            candle_core::CpuStorage::F32(out),
            (t, self.solver.vertex_count(), 3).into(),
        ))
    }

    fn bwd(
        &self,
        arg: &candle_core::Tensor,
        _res: &candle_core::Tensor,
        grad_res: &candle_core::Tensor,
    ) -> candle_core::Result<Option<candle_core::Tensor>> {
        let t = self.frames_of(arg.dims())?;
        let g: Vec<f32> = grad_res
            .flatten_all()?
            .to_dtype(candle_core::DType::F32)?
            .to_vec1()?;
        let g: Vec<DVec3> = g
            .chunks_exact(3)
            .map(|v| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect();
        let gj = self.solver.adjoint_frames(&g, t);
        let flat: Vec<f32> = gj.iter().flat_map(mat3_to_row_major).collect();
        Ok(Some(candle_core::Tensor::from_vec(
            flat,
            arg.dims(),
            arg.device(),
        )?))
    }
}
