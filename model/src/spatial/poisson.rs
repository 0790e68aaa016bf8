//! The Poisson solve (paper eq. 2): integrate per-face Jacobians into vertex positions, and
//! its adjoint for training.
//!
//! With `G_i` the two gradient rows of face `i` and `J_i[:, 0..2]` the first two Jacobian
//! columns, the solve minimises `sum_i A_i |G_i X - J_i[:, 0..2]^T|^2`, i.e. `L X = G^T A J`
//! with `L = G^T A G`. `L` is singular (one constant per connected component), so one vertex
//! per component is pinned and the reduced system is factorised once per mesh (sparse Cholesky
//! with an approximate-minimum-degree ordering). Windows of many frames use faer's solve (on
//! large meshes a supernodal factor); a single frame, simplicial, has a kernel of its own
//! for its three right-hand sides. The translation each component keeps free is then fixed
//! by [`Placement`]: every piece where it meets the pieces placed before it, and the whole
//! mesh's area-weighted centroid where the caller says (the source root).
//!
//! The whole map `J -> X` is linear, and [`PoissonSolver::adjoint`] is its exact transpose:
//! the same factorisation applied to the incoming gradient (`L` is symmetric).

use crate::mesh::{Components, MeshError};
use crate::spatial::geometry::{self, SparseMatrix};
use crate::spatial::placement::Placement;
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

/// The simplicial factor laid out for one frame's three right-hand sides, solved by a kernel
/// of its own: each unknown's x, y and z sit together (padded to four, one 256-bit vector),
/// so a factor entry costs one vector update where faer's column loops make three scalar
/// ones, and the fill-reducing ordering is folded into the caller's gather and placement
/// instead of two permuting copies (BENCHMARKS.md has the figures).
#[derive(Debug, Clone)]
struct FrameFactor {
    /// Factor row of each reduced row (the fill-reducing ordering).
    position: Vec<u32>,
    /// Column `j`'s strictly lower entries are `start[j]..start[j + 1]`.
    start: Vec<u32>,
    row: Vec<u32>,
    value: Vec<f64>,
    inv_diagonal: Vec<f64>,
}

impl FrameFactor {
    /// From a simplicial factorisation; `None` for a supernodal one.
    fn new(cholesky: &SparseCholesky) -> Option<Self> {
        let SymbolicCholeskyRaw::Simplicial(s) = cholesky.symbolic.raw() else {
            return None;
        };
        let n = cholesky.dim();
        let order = match cholesky.symbolic.perm() {
            Some(p) => p.arrays().0.to_vec(),
            None => (0..n as u32).collect(),
        };
        let mut position = vec![0u32; n];
        for (k, &r) in order.iter().enumerate() {
            position[r as usize] = k as u32;
        }
        let (col_ptr, row_idx) = (s.col_ptr(), s.row_idx());
        // The kernel indexes without bounds checks on the strength of this.
        assert!(
            row_idx.iter().all(|&i| (i as usize) < n),
            "factor rows in range"
        );
        let mut start = Vec::with_capacity(n + 1);
        let mut row = Vec::with_capacity(row_idx.len() - n);
        let mut value = Vec::with_capacity(row_idx.len() - n);
        let mut inv_diagonal = Vec::with_capacity(n);
        start.push(0);
        for j in 0..n {
            let (a, b) = (col_ptr[j] as usize, col_ptr[j + 1] as usize);
            // faer stores each column's diagonal first.
            debug_assert_eq!(row_idx[a] as usize, j);
            inv_diagonal.push(cholesky.values[a].recip());
            row.extend_from_slice(&row_idx[a + 1..b]);
            value.extend_from_slice(&cholesky.values[a + 1..b]);
            start.push(row.len() as u32);
        }
        Some(Self {
            position,
            start,
            row,
            value,
            inv_diagonal,
        })
    }

    /// Solves `L L^T x = b` in place; `x[position[r]]` holds reduced row `r` (its fourth
    /// lane is carried along).
    fn solve(&self, x: &mut [[f64; 4]]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature just checked.
            return unsafe { self.solve_avx2(x) };
        }
        self.solve_portable(x)
    }

    /// The kernel compiled for 256-bit vectors (the build targets baseline x86-64, whose
    /// 128-bit form takes 0.88 against 0.67 ms for a 10k-unknown frame).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn solve_avx2(&self, x: &mut [[f64; 4]]) {
        self.solve_portable(x)
    }

    #[inline(always)]
    fn solve_portable(&self, x: &mut [[f64; 4]]) {
        let n = x.len();
        assert_eq!(n, self.inv_diagonal.len(), "one value per unknown");
        let (start, row, value) = (&self.start[..], &self.row[..], &self.value[..]);
        // Forward, `L y = b`, by columns: scatter each solved unknown into the rows below.
        for j in 0..n {
            let d = self.inv_diagonal[j];
            let xj = x[j].map(|v| v * d);
            x[j] = xj;
            let (a, b) = (start[j] as usize, start[j + 1] as usize);
            for (&i, &l) in row[a..b].iter().zip(&value[a..b]) {
                // SAFETY: row indices are below `n` (asserted in `new`) and `x.len() == n`.
                let xi = unsafe { x.get_unchecked_mut(i as usize) };
                for k in 0..4 {
                    xi[k] -= l * xj[k];
                }
            }
        }
        // Backward, `L^T x = y`, by rows of `L^T`: a dot product per unknown, in four
        // accumulators to shorten the chain of dependent subtractions.
        for j in (0..n).rev() {
            let (a, b) = (start[j] as usize, start[j + 1] as usize);
            let (rows, values) = (&row[a..b], &value[a..b]);
            let mut acc = [x[j], [0.0; 4], [0.0; 4], [0.0; 4]];
            let (r4, rr) = rows.split_at(rows.len() / 4 * 4);
            let (v4, vr) = values.split_at(r4.len());
            for (quad_r, quad_v) in r4.chunks_exact(4).zip(v4.chunks_exact(4)) {
                for s in 0..4 {
                    // SAFETY: as above.
                    let xi = unsafe { x.get_unchecked(quad_r[s] as usize) };
                    for k in 0..4 {
                        acc[s][k] -= quad_v[s] * xi[k];
                    }
                }
            }
            for (&i, &l) in rr.iter().zip(vr) {
                // SAFETY: as above.
                let xi = unsafe { x.get_unchecked(i as usize) };
                for k in 0..4 {
                    acc[1][k] -= l * xi[k];
                }
            }
            let d = self.inv_diagonal[j];
            x[j] = std::array::from_fn(|k| ((acc[0][k] + acc[1][k]) + (acc[2][k] + acc[3][k])) * d);
        }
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
    /// `L`'s simplicial factor laid out for one frame (three right-hand sides), solved by its
    /// own kernel: on large meshes a second factorisation, since `cholesky` is supernodal.
    single_frame: FrameFactor,
    /// `G^T A` by faces for the single-frame factor: each corner's row of that factor (a
    /// spare row past the end for pinned vertices) and its two weights. One frame's
    /// right-hand side is scattered face by face, reading the Jacobians in order.
    frame_corners: Vec<[(u32, [f64; 2]); 3]>,
    /// Where each component goes: the translation the solve leaves free.
    placement: Placement,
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
        // The first vertex of each component is pinned.
        let mut pinned = vec![false; components.count()];
        let mut reduced = vec![None; n];
        let mut rows = 0u32;
        for (v, &c) in components.of_vertex.iter().enumerate() {
            if std::mem::replace(&mut pinned[c as usize], true) {
                reduced[v] = Some(rows);
                rows += 1;
            }
        }
        let laplacian = geometry::reduced_laplacian(rest, faces, &reduced, rows as usize);
        let cholesky = SparseCholesky::new(&laplacian)?;
        let single_frame = match FrameFactor::new(&cholesky) {
            Some(f) => f,
            None => FrameFactor::new(&SparseCholesky::simplicial(&laplacian)?)
                .expect("a simplicial factorisation"),
        };
        let placement = Placement::new(rest, faces, components);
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
        let spare = rows;
        let frame_corners = faces
            .iter()
            .enumerate()
            .map(|(i, f)| {
                std::array::from_fn(|k| {
                    let row =
                        reduced[f[k] as usize].map_or(spare, |r| single_frame.position[r as usize]);
                    (
                        row,
                        [coeffs[i][0][k] * areas[i], coeffs[i][1][k] * areas[i]],
                    )
                })
            })
            .collect();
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
            frame_corners,
            placement,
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
        self.cholesky
            .is_supernodal()
            .then(|| self.single_frame.value.len() + self.single_frame.inv_diagonal.len())
    }

    /// Area-weighted centroid of `positions`, every component counted: the point the
    /// solve places ([`Placement`]).
    pub fn centroid(&self, positions: &[DVec3]) -> DVec3 {
        self.placement.centroid(positions)
    }

    /// The weights of [`centroid`](Self::centroid): `(vertex, weight)`.
    pub fn centroid_weights(&self) -> impl Iterator<Item = (u32, f64)> + '_ {
        self.placement.centroid_weights()
    }

    /// How the components are placed.
    pub fn placement(&self) -> &Placement {
        &self.placement
    }

    /// Positions for one frame of Jacobians (one per face), the centroid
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
        let mut out = vec![DVec3::ZERO; t * self.vertex_count];
        if t == 1 {
            // One thread: splitting a frame between two was slower on 10k unknowns, since
            // waking a thread costs about as much. One row past the end takes the pinned
            // corners.
            let frame = &self.single_frame;
            let mut x = vec![[0.0f64; 4]; n + 1];
            for (face, corners) in self.frame_corners.iter().enumerate() {
                let j = jacobian(0, face);
                for &(row, [w0, w1]) in corners {
                    let g = j.x_axis * w0 + j.y_axis * w1;
                    let x = &mut x[row as usize];
                    x[0] += g.x;
                    x[1] += g.y;
                    x[2] += g.z;
                }
            }
            frame.solve(&mut x[..n]);
            for (v, r) in self.reduced.iter().enumerate() {
                if let Some(r) = r {
                    let [a, b, c, _] = x[frame.position[*r as usize] as usize];
                    out[v] = DVec3::new(a, b, c);
                }
            }
            self.placement
                .apply(&mut out, centroids[0], |face| jacobian(0, face));
            return out;
        }
        // Column-major right-hand sides, three columns (x, y, z) per frame.
        let mut rhs = vec![0.0f64; n * 3 * t];
        rhs.par_chunks_exact_mut(3 * n)
            .enumerate()
            .for_each(|(frame, cols)| {
                let (cx, rest) = cols.split_at_mut(n);
                let (cy, cz) = rest.split_at_mut(n);
                for (row, ((x, y), z)) in cx.iter_mut().zip(cy).zip(cz).enumerate() {
                    let g = self.gather_row(row, |face| jacobian(frame, face));
                    (*x, *y, *z) = (g.x, g.y, g.z);
                }
            });
        self.cholesky
            .solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, n, 3 * t));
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
                self.placement
                    .apply(x, centroids[frame], |face| jacobian(frame, face));
            });
        out
    }

    /// Row `row` of one frame's right-hand side `G^T A J`, for the many-frame layout.
    #[inline]
    fn gather_row(&self, row: usize, jacobian: impl Fn(usize) -> DMat3) -> DVec3 {
        let mut g = DVec3::ZERO;
        for &(face, [w0, w1]) in self.row_corners(row) {
            let j = jacobian(face as usize);
            g += j.x_axis * w0 + j.y_axis * w1;
        }
        g
    }

    /// Row `row`'s face corners in `G^T A`: `(face, weights of its Jacobian's first two
    /// columns)`.
    fn row_corners(&self, row: usize) -> &[(u32, [f64; 2])] {
        &self.corners[self.corner_start[row] as usize..self.corner_start[row + 1] as usize]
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
        if frames == 1 {
            // The single-frame factor's layout, as in the forward pass.
            let mut g = grad_positions.to_vec();
            self.placement.adjoint(&mut g, &mut grad_j);
            let frame = &self.single_frame;
            let mut x = vec![[0.0f64; 4]; m + 1];
            for (v, r) in self.reduced.iter().enumerate() {
                if let Some(r) = r {
                    x[frame.position[*r as usize] as usize] = [g[v].x, g[v].y, g[v].z, 0.0];
                }
            }
            frame.solve(&mut x[..m]);
            // `(G^T A)^T`, face by face; the spare row past the end is zero.
            for (out, corners) in grad_j.iter_mut().zip(&self.frame_corners) {
                for &(row, [w0, w1]) in corners {
                    let [a, b, c, _] = x[row as usize];
                    let b = DVec3::new(a, b, c);
                    out.x_axis += b * w0;
                    out.y_axis += b * w1;
                }
            }
            return grad_j;
        }
        let mut rhs = vec![0.0f64; m * 3 * frames];
        for frame in 0..frames {
            let mut g = grad_positions[frame * n..(frame + 1) * n].to_vec();
            self.placement
                .adjoint(&mut g, &mut grad_j[frame * f..(frame + 1) * f]);
            let cols = &mut rhs[frame * 3 * m..(frame + 1) * 3 * m];
            for (v, r) in self.reduced.iter().enumerate() {
                if let Some(r) = r {
                    for d in 0..3 {
                        cols[d * m + *r as usize] = g[v][d];
                    }
                }
            }
        }
        self.cholesky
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
/// image of `e1`, `e2`, `n`). Output: positions `(T, V, 3)` with the area-weighted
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    /// The reduced Laplacian of an icosphere with its first vertex pinned.
    fn pinned_laplacian(subdivisions: u32) -> SparseMatrix {
        let mesh = shapes::icosphere(subdivisions, 1.0);
        let n = mesh.positions.len();
        let keep: Vec<Option<u32>> = (0..n).map(|v| v.checked_sub(1).map(|r| r as u32)).collect();
        geometry::reduced_laplacian(&mesh.positions, &mesh.triangles, &keep, n - 1)
    }

    #[test]
    fn the_frame_kernel_solves_as_faer_does() {
        let laplacian = pinned_laplacian(3);
        let m = laplacian.nrows();
        let cholesky = SparseCholesky::simplicial(&laplacian).unwrap();
        let frame = FrameFactor::new(&cholesky).expect("a simplicial factor");
        let b = |r: usize, d: usize| ((r * 7 + d * 13) as f64 * 0.37).sin();
        let mut cols: Vec<f64> = (0..3 * m).map(|i| b(i % m, i / m)).collect();
        cholesky.solve_in_place(MatMut::from_column_major_slice_mut(&mut cols, m, 3));
        let mut x = vec![[0.0f64; 4]; m];
        for r in 0..m {
            x[frame.position[r] as usize] = [b(r, 0), b(r, 1), b(r, 2), 0.0];
        }
        let mut portable = x.clone();
        frame.solve(&mut x);
        frame.solve_portable(&mut portable);
        let scale = cols.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for r in 0..m {
            let k = frame.position[r] as usize;
            for d in 0..3 {
                let (ours, faer) = (x[k][d], cols[d * m + r]);
                assert!(
                    (ours - faer).abs() < 1e-12 * scale,
                    "row {r} axis {d}: {ours} vs {faer}"
                );
                assert!(
                    (portable[k][d] - ours).abs() < 1e-12 * scale,
                    "both compiled forms"
                );
            }
            assert_eq!(x[k][3], 0.0, "the zero pad stays zero");
        }
    }

    #[test]
    fn only_a_simplicial_factor_has_a_frame_layout() {
        // 10,241 unknowns, which faer factorises supernodally.
        let supernodal = SparseCholesky::new(&pinned_laplacian(5)).unwrap();
        assert!(supernodal.is_supernodal());
        assert!(FrameFactor::new(&supernodal).is_none());
    }
}
