//! The Wave Kernel Signature (Aubry et al. 2011), part of the per-face features `C`.
//!
//! From the first `k` non-trivial eigenpairs of `L phi = lambda M phi` (cotangent Laplacian,
//! lumped mass) on the mesh scaled to unit area:
//! `WKS(x, e) = sum_k phi_k(x)^2 exp(-(e - log lambda_k)^2 / 2 sigma^2) / sum_k exp(...)`
//! over energies `e` spread evenly on `[log lambda_1, log lambda_k]`, `sigma` a multiple of
//! the energy step. The eigenpairs come from shift-invert subspace iteration on
//! `M^{1/2} (L + s M)^{-1} M^{1/2}`, whose largest eigenvalues `1 / (lambda + s)` are the
//! smallest of the pencil; small meshes are solved densely.

use crate::mesh::MeshError;
use crate::spatial::geometry::{self, SparseMatrix};
use crate::spatial::poisson::SparseCholesky;
use faer::sparse::Triplet;
use faer::{Mat, MatMut, MatRef};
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
    /// Eigenvalues, ascending, zero modes (one per connected component) removed.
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

impl ShiftInvert {
    /// `out = M^{1/2} (L + s M)^{-1} M^{1/2} rhs`, every column.
    fn apply(&self, mut out: MatMut<'_, f64>, rhs: MatRef<'_, f64>) {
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

    /// The `wanted` largest eigenpairs (values descending, orthonormal vectors) by subspace
    /// iteration with Rayleigh-Ritz on a block of about twice as many columns: `Y = A X`,
    /// the Ritz pairs `(mu, W)` of `X^T Y`, then `X` = the orthonormalised `Y W` (the
    /// operator applied to the Ritz vectors). Stops when the wanted Ritz values change by
    /// under [`RITZ_TOLERANCE`] relatively (the vectors' error goes as its square root).
    /// Unlike Lanczos it has no re-orthogonalisation loop to stall, and a block handles
    /// repeated eigenvalues.
    ///
    /// The next `X` takes one tall product: with `Z = Y W D^{-1}` (`D = diag(mu)`, so its
    /// columns are of about unit length and nearly orthogonal), one pass of Cholesky QR
    /// `Z^T Z = R^T R` needs only `Y^T Y`, since `Z^T Z = (W D^{-1})^T (Y^T Y) (W D^{-1})`,
    /// and then `X = Z R^{-1} = Y (W D^{-1} R^{-1})`: the small factors are `p x p`. Three
    /// `n x p x p` products per iteration, two of them half (symmetric), instead of four.
    fn largest_eigenpairs(&self, wanted: usize) -> Result<(Vec<f64>, Mat<f64>), MeshError> {
        let n = self.sqrt_mass.len();
        let p = (2 * wanted).max(wanted + 16).min(n);
        // A deterministic start of full rank.
        let start = Mat::<f64>::from_fn(n, p, |i, j| {
            (i as f64 * 0.618_033_988_75 + j as f64 * 0.414_213_562_37 + (i * j) as f64 * 1e-3)
                .fract()
                - 0.5
        });
        let mut x = orthonormal_columns(start, 2)?;
        let mut y = Mat::<f64>::zeros(n, p);
        let mut previous: Option<Vec<f64>> = None;
        for _ in 0..SUBSPACE_ITERATIONS {
            self.apply(y.as_mut(), x.as_ref());
            // Symmetric in exact arithmetic (`A` is).
            let h = symmetric_product(x.as_ref(), y.as_ref());
            let evd = h.self_adjoint_eigen(faer::Side::Lower).map_err(|e| {
                MeshError::InvalidOption(format!("the Rayleigh-Ritz step failed: {e:?}"))
            })?;
            let (values, w) = (evd.S(), evd.U());
            let mut order: Vec<usize> = (0..p).collect();
            order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
            let mu: Vec<f64> = order.iter().map(|&k| values[k]).collect();
            let w = Mat::<f64>::from_fn(p, p, |i, j| w[(i, order[j])]);
            let converged = previous.as_ref().is_some_and(|old: &Vec<f64>| {
                (0..wanted).all(|k| (mu[k] - old[k]).abs() <= RITZ_TOLERANCE * mu[k].abs())
            });
            if converged {
                let vectors = product(x.as_ref(), w.subcols(0, wanted));
                return Ok((mu[..wanted].to_vec(), vectors));
            }
            // The Ritz vectors' images, scaled back to about unit length, are nearly
            // orthogonal, which is what one pass of Cholesky QR needs.
            let scaled = Mat::<f64>::from_fn(p, p, |i, j| {
                let m = mu[j];
                if m.abs() > f64::MIN_POSITIVE {
                    w[(i, j)] / m
                } else {
                    w[(i, j)]
                }
            });
            let gram = symmetric_product(y.as_ref(), y.as_ref());
            let gram = product(
                scaled.transpose(),
                product(gram.as_ref(), scaled.as_ref()).as_ref(),
            );
            let r_inverse = cholesky_inverse_transpose(gram)?;
            x = product(
                y.as_ref(),
                product(scaled.as_ref(), r_inverse.as_ref()).as_ref(),
            );
            previous = Some(mu);
        }
        Err(MeshError::InvalidOption(format!(
            "the eigensolver did not converge on {wanted} eigenpairs in {SUBSPACE_ITERATIONS} iterations"
        )))
    }
}

/// `a b` on every core (the eigensolver's dense products, `n x p x p`).
fn product(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(
        out.as_mut(),
        faer::Accum::Replace,
        a,
        b,
        1.0,
        faer::Par::rayon(0),
    );
    out
}

/// `a^T b` for a product known to be symmetric: the lower half computed (half the work of
/// a full product), the upper half mirrored from it.
fn symmetric_product(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::matmul::triangular::{self, BlockStructure};
    let p = a.ncols();
    let mut out = Mat::<f64>::zeros(p, b.ncols());
    triangular::matmul(
        out.as_mut(),
        BlockStructure::TriangularLower,
        faer::Accum::Replace,
        a.transpose(),
        BlockStructure::Rectangular,
        b,
        BlockStructure::Rectangular,
        1.0,
        faer::Par::rayon(0),
    );
    for j in 0..p {
        for i in 0..j {
            out[(i, j)] = out[(j, i)];
        }
    }
    out
}

/// `R^{-1}` for the Cholesky factor `g = R^T R` of a symmetric positive-definite matrix.
fn cholesky_inverse_transpose(g: Mat<f64>) -> Result<Mat<f64>, MeshError> {
    let p = g.nrows();
    let llt = g.llt(faer::Side::Lower).map_err(|e| {
        MeshError::InvalidOption(format!("the eigensolver's basis lost rank: {e:?}"))
    })?;
    // `R = L^T`, so `R^{-1} = (L^{-1})^T`.
    let mut inverse = Mat::<f64>::identity(p, p);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        llt.L(),
        inverse.as_mut(),
        faer::Par::Seq,
    );
    Ok(inverse.transpose().to_owned())
}

/// `Z R^{-1}` for `Z = Q R` by `passes` of Cholesky QR (`G = Z^T Z = L L^T`, then
/// `Z L^{-T}`): one pass is orthonormal to rounding when `Z`'s columns are nearly orthogonal
/// already, two when they are merely independent. A fraction of a Householder QR's time.
fn orthonormal_columns(mut z: Mat<f64>, passes: usize) -> Result<Mat<f64>, MeshError> {
    for _ in 0..passes {
        let r_inverse = cholesky_inverse_transpose(symmetric_product(z.as_ref(), z.as_ref()))?;
        z = product(z.as_ref(), r_inverse.as_ref());
    }
    Ok(z)
}

/// Iterations of the subspace eigensolver before it gives up (the bench's meshes take 16).
const SUBSPACE_ITERATIONS: usize = 400;

/// Relative change of every wanted Ritz value at which the eigensolver stops.
const RITZ_TOLERANCE: f64 = 1e-9;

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
    coupled_eigenpairs(positions, faces, count, components, &[])
}

/// Weight of each coupling of [`coupled_eigenpairs`], as an edge of the cotangent Laplacian
/// (whose weights are `(cot a + cot b) / 2`, about 0.6 on a regular mesh): several contacts
/// along a seam then conduct about as the welded surface would.
pub const COUPLING_WEIGHT: f64 = 1.0;

/// [`eigenpairs`] of a mesh whose pieces are joined by `couplings`, vertex pairs that conduct
/// like edges of weight [`COUPLING_WEIGHT`]: the spectrum of the character as one body rather
/// than of each piece on its own. `zero_modes` is the number of groups the pieces form once
/// coupled (their zero modes are skipped).
pub fn coupled_eigenpairs(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    count: usize,
    zero_modes: usize,
    couplings: &[(u32, u32)],
) -> Result<Eigenpairs, MeshError> {
    let components = zero_modes;
    let n = positions.len();
    let wanted = count + components;
    if wanted > n {
        return Err(MeshError::InvalidOption(format!(
            "{count} eigenpairs asked of a mesh with {n} vertices and {components} components"
        )));
    }
    let p = unit_area(positions, faces);
    let mut l = geometry::cotan_laplacian(&p, faces);
    if !couplings.is_empty() {
        l = add_couplings(&l, couplings, COUPLING_WEIGHT);
    }
    let mass = geometry::lumped_mass(&p, faces);
    // Small meshes are solved densely, which is also exact.
    if n <= DENSE_LIMIT.max(2 * wanted + 16) {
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
    let (mu, vectors) = op.largest_eigenpairs(wanted)?;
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

/// Meshes up to this many vertices take the dense eigensolver (exact, and faster there).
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

/// `L + w sum (e_a - e_b)(e_a - e_b)^T` over the coupled pairs.
fn add_couplings(l: &SparseMatrix, couplings: &[(u32, u32)], w: f64) -> SparseMatrix {
    with_entries(
        l,
        couplings.iter().flat_map(|&(a, b)| {
            [
                Triplet::new(a, a, w),
                Triplet::new(b, b, w),
                Triplet::new(a, b, -w),
                Triplet::new(b, a, -w),
            ]
        }),
    )
}

/// `L` with `extra` entries added (duplicates sum).
fn with_entries(
    l: &SparseMatrix,
    extra: impl IntoIterator<Item = Triplet<u32, u32, f64>>,
) -> SparseMatrix {
    let extra = extra.into_iter();
    let mut triplets = Vec::with_capacity(l.compute_nnz() + extra.size_hint().0);
    for j in 0..l.ncols() {
        for (i, v) in l.as_ref().row_idx_of_col(j).zip(l.as_ref().val_of_col(j)) {
            triplets.push(Triplet::new(i as u32, j as u32, *v));
        }
    }
    triplets.extend(extra);
    SparseMatrix::try_new_from_triplets(l.nrows(), l.ncols(), &triplets).expect("same shape as L")
}

fn add_diagonal(l: &SparseMatrix, diag: &[f64], s: f64) -> SparseMatrix {
    with_entries(
        l,
        diag.iter()
            .enumerate()
            .map(|(i, &m)| Triplet::new(i as u32, i as u32, s * m)),
    )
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
    // WKS = Phi^2 C^T: squared eigenvectors (V x k) times each energy's normalised weights.
    let k = logs.len();
    let mut weights = Mat::<f64>::zeros(k, e_count);
    for e in 0..e_count {
        let energy = lo + step * e as f64;
        let w: Vec<f64> = logs
            .iter()
            .map(|l| (-(energy - l).powi(2) / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = w.iter().sum();
        for (j, wj) in w.iter().enumerate() {
            weights[(j, e)] = wj / total;
        }
    }
    let squares = Mat::<f64>::from_fn(n, k, |i, j| pairs.vectors[(i, j)].powi(2));
    product(squares.as_ref(), weights.as_ref())
}

/// Per-face WKS (`F x energies`): the mean of the face's three vertices.
pub fn wks_faces(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    components: usize,
    options: &WksOptions,
) -> Result<Mat<f64>, MeshError> {
    coupled_wks_faces(positions, faces, components, &[], options)
}

/// [`wks_faces`] from [`coupled_eigenpairs`]: a character's pieces read as one body.
pub fn coupled_wks_faces(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    zero_modes: usize,
    couplings: &[(u32, u32)],
    options: &WksOptions,
) -> Result<Mat<f64>, MeshError> {
    let pairs = coupled_eigenpairs(positions, faces, options.eigenpairs, zero_modes, couplings)?;
    let per_vertex = wks_vertices(&pairs, options);
    Ok(Mat::from_fn(faces.len(), per_vertex.ncols(), |f, e| {
        faces[f]
            .iter()
            .map(|&v| per_vertex[(v as usize, e)])
            .sum::<f64>()
            / 3.0
    }))
}
