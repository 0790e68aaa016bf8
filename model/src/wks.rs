//! The Wave Kernel Signature (Aubry et al. 2011), part of the per-face features `C`.
//!
//! From the first `k` non-trivial eigenpairs of `L phi = lambda M phi` (cotangent Laplacian,
//! lumped mass) on the mesh scaled to unit area:
//! `WKS(x, e) = sum_k phi_k(x)^2 exp(-(e - log lambda_k)^2 / 2 sigma^2) / sum_k exp(...)`
//! over energies `e` spread evenly on `[log lambda_1, log lambda_k]`, `sigma` a multiple of
//! the energy step. The eigenpairs come from shift-invert Lanczos: faer's partial
//! self-adjoint eigensolver applied to `M^{1/2} (L + s M)^{-1} M^{1/2}`, whose largest
//! eigenvalues `1 / (lambda + s)` are the smallest of the pencil.

use crate::geometry::{self, SparseMatrix};
use crate::mesh::MeshError;
use crate::poisson::SparseCholesky;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::matrix_free::LinOp;
use faer::matrix_free::eigen::{
    PartialEigenParams, partial_self_adjoint_eigen, partial_self_adjoint_eigen_scratch,
};
use faer::sparse::Triplet;
use faer::{Col, Mat, MatMut, MatRef, Par};
use glam::DVec3;

/// Parameters of the signature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WksOptions {
    /// Non-trivial eigenpairs used.
    pub eigenpairs: usize,
    /// Number of energies (the feature dimension).
    pub energies: usize,
    /// `sigma` as a multiple of the energy step.
    pub sigma_steps: f64,
}

impl Default for WksOptions {
    fn default() -> Self {
        Self {
            eigenpairs: 64,
            energies: 100,
            sigma_steps: 7.0,
        }
    }
}

/// Smallest eigenpairs of `L phi = lambda M phi`.
#[derive(Debug, Clone)]
pub struct Eigenpairs {
    /// Eigenvalues, ascending, zero modes (one per connected component) removed. Fewer than
    /// asked when the solver could not converge on all within its restart budget (meshes with
    /// exactly repeated eigenvalues).
    pub values: Vec<f64>,
    /// `M`-orthonormal eigenvectors, one column per eigenvalue.
    pub vectors: Mat<f64>,
}

/// The shift-invert operator `M^{1/2} (L + s M)^{-1} M^{1/2}`.
#[derive(Debug)]
struct ShiftInvert {
    cholesky: SparseCholesky,
    sqrt_mass: Vec<f64>,
}

impl LinOp<f64> for ShiftInvert {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        self.sqrt_mass.len()
    }
    fn ncols(&self) -> usize {
        self.sqrt_mass.len()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        _par: Par,
        _stack: &mut MemStack,
    ) {
        for j in 0..rhs.ncols() {
            for i in 0..rhs.nrows() {
                out[(i, j)] = rhs[(i, j)] * self.sqrt_mass[i];
            }
        }
        self.cholesky.solve_in_place(out.as_mut());
        for j in 0..out.ncols() {
            for i in 0..out.nrows() {
                out[(i, j)] *= self.sqrt_mass[i];
            }
        }
    }
    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.apply(out, rhs, par, stack)
    }
}

/// Scales positions to unit total area about their centroid (WKS is then scale-invariant).
fn unit_area(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DVec3> {
    let area: f64 = geometry::face_areas(positions, faces).iter().sum();
    let centre = positions.iter().copied().sum::<DVec3>() / positions.len() as f64;
    let s = 1.0 / area.sqrt();
    positions.iter().map(|&p| (p - centre) * s).collect()
}

/// The `count` smallest non-trivial eigenpairs of the mesh scaled to unit area.
/// `components` is the number of connected components (their zero modes are skipped).
pub fn eigenpairs(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    count: usize,
    components: usize,
) -> Result<Eigenpairs, MeshError> {
    let n = positions.len();
    let wanted = count + components;
    if wanted > n {
        return Err(MeshError::InvalidOption(format!(
            "{count} eigenpairs asked of a mesh with {n} vertices and {components} components"
        )));
    }
    let p = unit_area(positions, faces);
    let l = geometry::cotan_laplacian(&p, faces);
    let mass = geometry::lumped_mass(&p, faces);
    // Lanczos needs a Krylov space smaller than the matrix (faer panics otherwise); small
    // meshes are solved densely, which is also exact.
    if n <= DENSE_LIMIT.max(KRYLOV_FACTOR * wanted + 33) {
        return dense_eigenpairs(&l, &mass, count, components);
    }
    // A shift well below lambda_1 (about 25 for a unit-area sphere) keeps L + sM definite
    // without blurring the small eigenvalues.
    let shift = 1e-3;
    let shifted = add_diagonal(&l, &mass, shift);
    let op = ShiftInvert {
        cholesky: SparseCholesky::new(&shifted)?,
        sqrt_mass: mass.iter().map(|m| m.sqrt()).collect(),
    };
    let params = PartialEigenParams {
        max_dim: (KRYLOV_FACTOR * wanted).max(wanted + 32).min(n),
        ..Default::default()
    };
    let par = Par::Seq;
    let mut mem = MemBuffer::try_new(partial_self_adjoint_eigen_scratch(&op, wanted, par, params))
        .map_err(|_| MeshError::InvalidOption("out of memory for the eigensolver".into()))?;
    let mut vectors = Mat::<f64>::zeros(n, wanted);
    let mut mu = vec![0.0; wanted];
    // A deterministic, non-degenerate start vector.
    let v0 = Col::<f64>::from_fn(n, |i| 1.0 + 0.5 * ((i as f64) * 0.618_033_988_75).fract());
    let info = partial_self_adjoint_eigen(
        vectors.as_mut(),
        &mut mu,
        &op,
        v0.as_ref(),
        1e-10,
        par,
        MemStack::new(&mut mem),
        params,
    );
    if info.n_converged_eigen < wanted {
        return Err(MeshError::InvalidOption(format!(
            "the eigensolver converged on {} of {wanted} eigenpairs",
            info.n_converged_eigen
        )));
    }
    let mut pairs: Vec<(f64, usize)> = mu
        .iter()
        .enumerate()
        .map(|(i, &m)| (1.0 / m - shift, i))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let kept = &pairs[components..];
    let values = kept.iter().map(|&(l, _)| l.max(0.0)).collect();
    // y = M^{1/2} phi, so phi = M^{-1/2} y is M-orthonormal.
    let vectors = Mat::from_fn(n, kept.len(), |i, j| {
        vectors[(i, kept[j].1)] / op.sqrt_mass[i]
    });
    Ok(Eigenpairs { values, vectors })
}

/// Krylov space size of the Lanczos solver, in multiples of the eigenpairs wanted. With
/// twice (the usual choice) faer's re-orthogonalisation loop never ended for 33 eigenpairs
/// (the model's 32 plus the constant mode) on every bumpy ellipsoid tried from 2,400 to
/// 10,000 vertices, whatever the shift; three times converged on all of them, in 30 to
/// 300 ms.
const KRYLOV_FACTOR: usize = 3;

/// Meshes up to this many vertices take the dense eigensolver. Besides being exact, it avoids
/// a case seen on one generated 750-vertex body where faer's Lanczos re-orthogonalisation
/// loop never terminated.
const DENSE_LIMIT: usize = 1500;

fn dense_eigenpairs(
    l: &SparseMatrix,
    mass: &[f64],
    count: usize,
    components: usize,
) -> Result<Eigenpairs, MeshError> {
    let n = mass.len();
    let mut a = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for (i, v) in l.as_ref().row_idx_of_col(j).zip(l.as_ref().val_of_col(j)) {
            a[(i, j)] += v / (mass[i] * mass[j]).sqrt();
        }
    }
    let evd = a
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| MeshError::InvalidOption(format!("dense eigensolver failed: {e:?}")))?;
    let (s, u) = (evd.S(), evd.U());
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| s[i].total_cmp(&s[j]));
    let kept = &order[components..(components + count).min(n)];
    Ok(Eigenpairs {
        values: kept.iter().map(|&i| s[i].max(0.0)).collect(),
        vectors: Mat::from_fn(n, kept.len(), |r, c| u[(r, kept[c])] / mass[r].sqrt()),
    })
}

fn add_diagonal(l: &SparseMatrix, diag: &[f64], s: f64) -> SparseMatrix {
    let mut triplets = Vec::with_capacity(l.compute_nnz() + diag.len());
    for j in 0..l.ncols() {
        for (i, v) in l.as_ref().row_idx_of_col(j).zip(l.as_ref().val_of_col(j)) {
            triplets.push(Triplet::new(i as u32, j as u32, *v));
        }
    }
    triplets.extend(
        diag.iter()
            .enumerate()
            .map(|(i, &m)| Triplet::new(i as u32, i as u32, s * m)),
    );
    SparseMatrix::try_new_from_triplets(l.nrows(), l.ncols(), &triplets).expect("same shape as L")
}

/// Per-vertex WKS (`V x energies`) from eigenpairs.
pub fn wks_vertices(pairs: &Eigenpairs, options: &WksOptions) -> Mat<f64> {
    let n = pairs.vectors.nrows();
    let logs: Vec<f64> = pairs.values.iter().map(|l| l.max(1e-12).ln()).collect();
    let (lo, hi) = (logs[0], *logs.last().unwrap_or(&logs[0]));
    let e_count = options.energies.max(1);
    let step = if e_count > 1 {
        (hi - lo) / (e_count - 1) as f64
    } else {
        1.0
    };
    let sigma = (options.sigma_steps * step).max(1e-6);
    let mut out = Mat::<f64>::zeros(n, e_count);
    for e in 0..e_count {
        let energy = lo + step * e as f64;
        let w: Vec<f64> = logs
            .iter()
            .map(|l| (-(energy - l).powi(2) / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = w.iter().sum();
        for (k, wk) in w.iter().enumerate() {
            let c = wk / total;
            for i in 0..n {
                let phi = pairs.vectors[(i, k)];
                out[(i, e)] += c * phi * phi;
            }
        }
    }
    out
}

/// Per-face WKS (`F x energies`): the mean of the face's three vertices.
pub fn wks_faces(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    components: usize,
    options: &WksOptions,
) -> Result<Mat<f64>, MeshError> {
    let pairs = eigenpairs(positions, faces, options.eigenpairs, components)?;
    let per_vertex = wks_vertices(&pairs, options);
    Ok(Mat::from_fn(faces.len(), per_vertex.ncols(), |f, e| {
        faces[f]
            .iter()
            .map(|&v| per_vertex[(v as usize, e)])
            .sum::<f64>()
            / 3.0
    }))
}
