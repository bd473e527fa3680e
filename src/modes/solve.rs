//! The lowest eigenpairs of K θ = λ M θ by shift-invert with faer (notes/ecosystem.md §5).
//!
//! With D = M^{-1/2} the problem becomes the standard K̃ y = λ y, K̃ = D K D, θ = D y. A free
//! specimen has six rigid-body zero modes, so K̃ is singular; K̃ − σI with σ < 0 is symmetric
//! positive definite and has a sparse Cholesky factor. The Krylov–Schur solver
//! (`partial_self_adjoint_eigen`) returns the largest eigenvalues μ of (K̃ − σI)⁻¹, which are
//! the smallest λ = σ + 1/μ. σ = −10⁻⁶ × the mean diagonal of K̃: small against the lowest elastic
//! eigenvalue (so the wanted μ are well separated), large enough that K̃ − σI has a condition
//! number near 10⁶·λ_max/mean, far from losing the factor.
//!
//! The six rigid-body modes (3 translations, 3 rotations about the centre of mass) are known in
//! closed form. A single-vector Krylov method cannot be trusted to resolve a 6-fold cluster
//! (exactly degenerate up to round-off), so they are deflated: the operator is P(K̃ − σI)⁻¹P with
//! P the projector off their span, and the solver sees only the elastic spectrum. Their
//! "eigenvalues" are reported as the eigenvalues of Rᵀ K̃ R (R their orthonormal basis), which
//! measure how near zero the assembled K leaves them; an extra zero mode (a loose particle, a
//! mechanism) is not deflated and shows as an elastic eigenvalue ≈ 0, which the report rejects.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::DenseSolveCore;
use faer::matrix_free::LinOp;
use faer::matrix_free::eigen::{PartialEigenParams, partial_self_adjoint_eigen, partial_self_adjoint_eigen_scratch};
use faer::perm::PermRef;
use faer::reborrow::ReborrowMut;
use faer::sparse::linalg::cholesky::{LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, MatMut, MatRef, Par, Side};

use super::RIGID_MODES as RIGID;
use super::stiffness::System;
use crate::engine::math::Vec3;

/// The shift as a multiple of the mean diagonal of K̃ (see the module note).
pub const SHIFT_OF_MEAN_DIAGONAL: f64 = -1e-6;

/// Elastic eigenpairs, ascending in λ, and the rigid-body check.
pub struct Eigen {
    /// Eigenvalues of Rᵀ K̃ R over the rigid-body basis R \[rad²/s²], ascending (≈ 0).
    pub rigid_eigenvalues: Vec<f64>,
    /// λ = ω² \[rad²/s²].
    pub eigenvalues: Vec<f64>,
    /// θ in physical coordinates (m, rad), one column per eigenvalue, M-orthonormal (θᵀMθ = 1).
    pub modes: Vec<Vec<f64>>,
    /// The shift σ \[rad²/s²].
    pub shift: f64,
    /// ‖Kθ − λMθ‖ / ‖Kθ‖ of each pair.
    pub residuals: Vec<f64>,
    /// Wall time of the Cholesky factorisation and of the eigensolve \[s].
    pub factor_time_s: f64,
    pub solve_time_s: f64,
    /// Nonzeros of the lower triangle of K, and of its sparse Cholesky factor (the fill);
    /// `None` where the dense path solved the system.
    pub nnz_lower: usize,
    pub factor_nnz: Option<usize>,
}

/// Why the eigensolve failed.
#[derive(Debug)]
pub enum SolveError {
    /// K̃ − σI was not positive definite (a beam law with negative stiffness, or a bad shift).
    NotPositiveDefinite(String),
    OutOfMemory(String),
    /// More modes than either solver can give for this system (see [`max_count`]).
    TooManyModes {
        requested: usize,
        max: usize,
        n_dof: usize,
    },
}

impl std::fmt::Display for SolveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SolveError::NotPositiveDefinite(m) => write!(f, "K − σM is not positive definite: {m}"),
            SolveError::OutOfMemory(m) => write!(f, "out of memory in the eigensolver: {m}"),
            SolveError::TooManyModes { requested, max, n_dof } => write!(
                f,
                "--count = {requested}: expected 1 … {max} for this specimen ({n_dof} DOF; above {DENSE_MAX_DOF} DOF \
                 the sparse Krylov solver needs twice the modes plus guards below the DOF)"
            ),
        }
    }
}

impl std::error::Error for SolveError {}

/// P(K̃ − σI)⁻¹P as a linear operator, applied through the Cholesky factor (`symbolic`,
/// `l_values`); `rigid` holds the orthonormal rigid-body basis that P projects off.
struct ShiftInvert {
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    n: usize,
    rigid: Vec<Vec<f64>>,
}

impl ShiftInvert {
    fn project(&self, mut m: MatMut<'_, f64>) {
        for c in 0..m.ncols() {
            for r in &self.rigid {
                let dot: f64 = (0..self.n).map(|i| r[i] * m[(i, c)]).sum();
                for i in 0..self.n {
                    m[(i, c)] -= dot * r[i];
                }
            }
        }
    }
}

impl std::fmt::Debug for ShiftInvert {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShiftInvert(n = {})", self.n)
    }
}

impl LinOp<f64> for ShiftInvert {
    fn apply_scratch(&self, rhs_ncols: usize, par: Par) -> faer::dyn_stack::StackReq {
        self.symbolic.solve_in_place_scratch::<f64>(rhs_ncols, par)
    }
    fn nrows(&self) -> usize {
        self.n
    }
    fn ncols(&self) -> usize {
        self.n
    }
    fn apply(&self, out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, par: Par, stack: &mut MemStack) {
        let mut out = out;
        out.copy_from(rhs);
        self.project(out.rb_mut());
        LltRef::new(&self.symbolic, &self.l_values).solve_in_place_with_conj(Conj::No, out.rb_mut(), par, stack);
        self.project(out);
    }
    fn conj_apply(&self, out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, par: Par, stack: &mut MemStack) {
        // Real symmetric: the conjugate is the operator itself.
        self.apply(out, rhs, par, stack)
    }
}

/// The orthonormal rigid-body basis in the scaled coordinates y = M^{1/2} θ: translations
/// (θ = e_k on every centre) and rotations about the centre of mass (δ_p = e_k × (x_p − c),
/// rotation e_k), Gram–Schmidt twice for round-off.
pub fn rigid_basis(pos: &[Vec3], mass_diag: &[f64]) -> Vec<Vec<f64>> {
    let n_part = pos.len();
    let total: f64 = (0..n_part).map(|p| mass_diag[6 * p]).sum();
    let centre = (0..n_part).map(|p| pos[p] * mass_diag[6 * p]).sum::<Vec3>() / total;
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(6);
    for k in 0..6 {
        let mut theta = vec![0.0; 6 * n_part];
        for p in 0..n_part {
            if k < 3 {
                theta[6 * p + k] = 1.0;
            } else {
                let axis = Vec3::ith(k - 3, 1.0);
                let d = axis.cross(&(pos[p] - centre));
                theta[6 * p..6 * p + 3].copy_from_slice(d.as_slice());
                theta[6 * p + k] = 1.0;
            }
        }
        let mut y: Vec<f64> = theta.iter().zip(mass_diag).map(|(t, m)| t * m.sqrt()).collect();
        for _ in 0..2 {
            for b in &basis {
                let dot: f64 = y.iter().zip(b).map(|(a, b)| a * b).sum();
                y.iter_mut().zip(b).for_each(|(a, b)| *a -= dot * b);
            }
        }
        let norm = y.iter().map(|a| a * a).sum::<f64>().sqrt();
        y.iter_mut().for_each(|a| *a /= norm);
        basis.push(y);
    }
    basis
}

/// faer's Krylov–Schur solver builds a basis of max(2·32, 2·k) vectors for k wanted pairs and
/// panics unless that is below the matrix size (faer 0.24, `partial_self_adjoint_eigen`).
const KRYLOV_MIN_DIM: usize = 32;

/// Systems up to this size are solved densely when the Krylov basis would not fit: the dense
/// matrix is n² × 8 bytes (72 MB at 3 000 DOF) and the eigensolve O(n³), seconds at this size.
pub const DENSE_MAX_DOF: usize = 3000;

/// Pairs handed to the Krylov solver for `count` wanted ones: the guard vectors of [`lowest`].
fn guarded_count(n_dof: usize, count: usize) -> usize {
    (count + (count / 2).max(8)).min(n_dof.saturating_sub(RIGID))
}

/// Whether the sparse shift-invert solver can deliver `count` elastic pairs of an `n_dof` system.
pub fn sparse_supports(n_dof: usize, count: usize) -> bool {
    (2 * KRYLOV_MIN_DIM).max(2 * guarded_count(n_dof, count)) < n_dof
}

/// The most elastic modes [`lowest`] can compute for an `n_dof` system: all n − 6 where the dense
/// solver takes the system, else what the Krylov basis allows (about a third of the DOF).
pub fn max_count(n_dof: usize) -> usize {
    if n_dof <= DENSE_MAX_DOF {
        return n_dof.saturating_sub(RIGID);
    }
    let mut c = n_dof / 3;
    while c > 0 && !sparse_supports(n_dof, c) {
        c -= 1;
    }
    c
}

/// The `count` smallest elastic eigenpairs of K θ = λ M θ (rigid-body modes deflated),
/// `count` ≤ [`max_count`]. `pos` are the rest positions (for the rigid rotations). The sparse
/// shift-invert solver where its Krylov basis fits below the matrix size, else (small systems, or
/// most of their modes) a dense eigendecomposition of the same deflated matrix.
pub fn lowest(system: &System, pos: &[Vec3], count: usize, tolerance: f64) -> Result<Eigen, SolveError> {
    lowest_with_progress(system, pos, count, tolerance, &indicatif::ProgressBar::hidden())
}

/// [`lowest`], saying on `bar` which stage (factorisation, eigensolve) is running.
pub fn lowest_with_progress(
    system: &System,
    pos: &[Vec3],
    count: usize,
    tolerance: f64,
    bar: &indicatif::ProgressBar,
) -> Result<Eigen, SolveError> {
    let n = system.n_dof;
    if count == 0 || count > max_count(n) {
        return Err(SolveError::TooManyModes { requested: count, max: max_count(n), n_dof: n });
    }
    if sparse_supports(n, count) {
        lowest_sparse(system, pos, count, tolerance, bar)
    } else {
        bar.set_message(format!("dense eigensolve of {n} DOF"));
        lowest_dense(system, pos, count)
    }
}

/// Eigenvalues of Rᵀ K̃ R = (DR)ᵀ K (DR) over the rigid basis R, ascending: how near zero the
/// assembled K leaves the rigid modes.
fn rigid_rayleigh(system: &System, d: &[f64], rigid: &[Vec<f64>]) -> Vec<f64> {
    let k_rigid: Vec<Vec<f64>> = rigid
        .iter()
        .map(|r| {
            let theta: Vec<f64> = r.iter().zip(d).map(|(a, b)| a * b).collect();
            system.mul(&theta).iter().zip(d).map(|(a, b)| a * b).collect()
        })
        .collect();
    let small =
        nalgebra::DMatrix::from_fn(6, 6, |a, b| rigid[a].iter().zip(&k_rigid[b]).map(|(x, y)| x * y).sum::<f64>());
    let mut rigid_eigenvalues: Vec<f64> =
        nalgebra::SymmetricEigen::new((&small + small.transpose()) * 0.5).eigenvalues.iter().copied().collect();
    rigid_eigenvalues.sort_by(f64::total_cmp);
    rigid_eigenvalues
}

/// ‖Kθ − λMθ‖ / ‖Kθ‖ of each pair.
fn residuals(system: &System, pairs: &[(f64, Vec<f64>)]) -> Vec<f64> {
    pairs
        .iter()
        .map(|(lambda, theta)| {
            let k_theta = system.mul(theta);
            let (mut r2, mut k2) = (0.0, 0.0);
            for i in 0..system.n_dof {
                let r = k_theta[i] - lambda * system.mass_diag[i] * theta[i];
                r2 += r * r;
                k2 += k_theta[i] * k_theta[i];
            }
            if k2 > 0.0 { (r2 / k2).sqrt() } else { f64::INFINITY }
        })
        .collect()
}

/// Rayleigh–Ritz on an orthonormal basis V (columns, in the scaled coordinates y): H = Vᵀ K̃ V,
/// H = Q Λ Qᵀ, modes V Q; the `wanted` lowest pairs (λ, θ = D y), ascending. It separates
/// near-degenerate pairs that the eigensolver returned mixed.
fn rayleigh_ritz(system: &System, d: &[f64], vecs: MatRef<'_, f64>, wanted: usize) -> Vec<(f64, Vec<f64>)> {
    let (n, count) = (vecs.nrows(), vecs.ncols());
    let kv: Vec<Vec<f64>> = (0..count)
        .map(|k| {
            let theta: Vec<f64> = (0..n).map(|i| vecs[(i, k)] * d[i]).collect();
            system.mul(&theta).iter().zip(d).map(|(a, b)| a * b).collect()
        })
        .collect();
    let h = nalgebra::DMatrix::from_fn(count, count, |a, b| (0..n).map(|i| vecs[(i, a)] * kv[b][i]).sum::<f64>());
    let eig = nalgebra::SymmetricEigen::new((&h + h.transpose()) * 0.5);
    let mut pairs: Vec<(f64, Vec<f64>)> = (0..count)
        .map(|c| {
            let y: Vec<f64> =
                (0..n).map(|i| (0..count).map(|a| vecs[(i, a)] * eig.eigenvectors[(a, c)]).sum::<f64>()).collect();
            (eig.eigenvalues[c], y.iter().zip(d).map(|(a, b)| a * b).collect::<Vec<f64>>())
        })
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    pairs.truncate(wanted);
    pairs
}

/// What either path knows before its Rayleigh–Ritz step.
struct Solved {
    rigid_eigenvalues: Vec<f64>,
    shift: f64,
    factor_time_s: f64,
    solve_time_s: f64,
    factor_nnz: Option<usize>,
}

/// The end of both paths: Rayleigh–Ritz on the solver's basis, and the residual of each pair.
fn finish(system: &System, d: &[f64], basis: MatRef<'_, f64>, wanted: usize, solved: Solved) -> Eigen {
    let pairs = rayleigh_ritz(system, d, basis, wanted);
    let residuals = residuals(system, &pairs);
    let (eigenvalues, modes) = pairs.into_iter().unzip();
    let Solved { rigid_eigenvalues, shift, factor_time_s, solve_time_s, factor_nnz } = solved;
    Eigen {
        rigid_eigenvalues,
        eigenvalues,
        modes,
        shift,
        residuals,
        factor_time_s,
        solve_time_s,
        nnz_lower: system.row_idx.len(),
        factor_nnz,
    }
}

/// The dense path, the sparse one's computation with dense matrices: the eigenpairs of
/// B = P(K̃ − σI)⁻¹P with the same shift σ and the same deflation P of the rigid modes (which
/// B maps to 0), the largest μ giving the smallest λ = σ + 1/μ, then the same Rayleigh–Ritz
/// step. Inverting keeps the relative accuracy of the lowest modes, which a dense solve of K̃
/// itself loses to ε·λ_max of the stiff rotations (~1e-6 of λ₁ on a 366-particle ball).
fn lowest_dense(system: &System, pos: &[Vec3], count: usize) -> Result<Eigen, SolveError> {
    let n = system.n_dof;
    let d: Vec<f64> = system.mass_diag.iter().map(|m| 1.0 / m.sqrt()).collect();
    let rigid = rigid_basis(pos, &system.mass_diag);
    let rigid_eigenvalues = rigid_rayleigh(system, &d, &rigid);
    let t0 = std::time::Instant::now();
    let mut k = Mat::<f64>::zeros(n, n);
    for col in 0..n {
        for idx in system.col_ptr[col]..system.col_ptr[col + 1] {
            let row = system.row_idx[idx];
            let v = system.values[idx] * d[row] * d[col];
            k[(row, col)] = v;
            k[(col, row)] = v;
        }
    }
    let mean_diag = (0..n).map(|c| k[(c, c)]).sum::<f64>() / n as f64;
    let shift = SHIFT_OF_MEAN_DIAGONAL * mean_diag;
    for c in 0..n {
        k[(c, c)] -= shift;
    }
    let inverse = k.llt(Side::Lower).map_err(|e| SolveError::NotPositiveDefinite(format!("{e:?}")))?.inverse();
    drop(k);
    // P B P = B − R(RᵀB) − (BR)Rᵀ + R(RᵀBR)Rᵀ, as two one-sided projections.
    let r = Mat::<f64>::from_fn(n, RIGID, |i, j| rigid[j][i]);
    let bp = &inverse - (&inverse * &r) * r.transpose();
    drop(inverse);
    let b = &bp - &r * (r.transpose() * &bp);
    drop(bp);
    let factor_time_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let evd = b
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| SolveError::NotPositiveDefinite(format!("dense eigensolve did not converge: {e:?}")))?;
    let solve_time_s = t1.elapsed().as_secs_f64();
    // μ ascending: the largest (the lowest λ) are the last columns; the guard vectors as in
    // the sparse path.
    let u = evd.U();
    let g = guarded_count(n, count);
    let basis = Mat::<f64>::from_fn(n, g, |i, j| u[(i, n - 1 - j)]);
    let solved = Solved { rigid_eigenvalues, shift, factor_time_s, solve_time_s, factor_nnz: None };
    Ok(finish(system, &d, basis.as_ref(), count, solved))
}

/// The sparse path: shift-invert Krylov–Schur on P(K̃ − σI)⁻¹P (the module note).
fn lowest_sparse(
    system: &System,
    pos: &[Vec3],
    count: usize,
    tolerance: f64,
    bar: &indicatif::ProgressBar,
) -> Result<Eigen, SolveError> {
    let n = system.n_dof;
    let d: Vec<f64> = system.mass_diag.iter().map(|m| 1.0 / m.sqrt()).collect();
    let rigid = rigid_basis(pos, &system.mass_diag);
    let rigid_eigenvalues = rigid_rayleigh(system, &d, &rigid);
    // K̃ = D K D on the lower triangle; the diagonal entry is the first of each column.
    let mut values: Vec<f64> = Vec::with_capacity(system.values.len());
    for col in 0..n {
        for k in system.col_ptr[col]..system.col_ptr[col + 1] {
            values.push(system.values[k] * d[system.row_idx[k]] * d[col]);
        }
    }
    let mean_diag = (0..n).map(|c| values[system.col_ptr[c]]).sum::<f64>() / n as f64;
    let shift = SHIFT_OF_MEAN_DIAGONAL * mean_diag;
    for col in 0..n {
        values[system.col_ptr[col]] -= shift;
    }
    let symbolic = SymbolicSparseColMatRef::new_checked(n, n, &system.col_ptr, None, &system.row_idx);
    let matrix = SparseColMatRef::new(symbolic, &values);
    let t0 = std::time::Instant::now();
    bar.set_message(format!("sparse Cholesky factorisation of {n} DOF"));
    let par = Par::Seq;
    // Nested dissection on the particle graph, each particle's 6 DOF together (ordering.rs);
    // fwd[new] = old, as faer's AMD returns it.
    let adjacency = particle_graph(system);
    let order = super::ordering::nested_dissection(pos, &adjacency);
    let fwd: Vec<usize> = order.iter().flat_map(|&p| (0..6).map(move |c| 6 * p + c)).collect();
    let mut inv = vec![0usize; n];
    for (new, &old) in fwd.iter().enumerate() {
        inv[old] = new;
    }
    let symbolic = factorize_symbolic_cholesky(
        matrix.symbolic(),
        Side::Lower,
        SymmetricOrdering::Custom(PermRef::new_checked(&fwd, &inv, n)),
        Default::default(),
    )
    .map_err(|e| SolveError::OutOfMemory(format!("symbolic Cholesky: {e:?}")))?;
    let mut l_values = Vec::new();
    l_values.try_reserve_exact(symbolic.len_val()).map_err(|e| SolveError::OutOfMemory(format!("{e}")))?;
    l_values.resize(symbolic.len_val(), 0.0);
    {
        let mut mem = MemBuffer::try_new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()))
            .map_err(|e| SolveError::OutOfMemory(format!("{e:?}")))?;
        symbolic
            .factorize_numeric_llt(
                &mut l_values,
                matrix,
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| SolveError::NotPositiveDefinite(format!("{e:?}")))?;
    }
    let factor_time_s = t0.elapsed().as_secs_f64();
    let factor_nnz = l_values.len();
    drop(values);
    let op = ShiftInvert { symbolic, l_values, n, rigid };

    let t1 = std::time::Instant::now();
    bar.inc(1);
    bar.set_message(format!("Krylov–Schur eigensolve of {count} modes (Cholesky took {factor_time_s:.1} s)"));
    let params = PartialEigenParams::default();
    // Guard vectors: the Krylov–Schur iteration converges the outermost μ first and may return a
    // mix of two near-degenerate eigenvectors at the edge of the wanted set; the guards move that
    // edge past the reported modes, and a Rayleigh–Ritz step on the whole returned basis below
    // separates mixed pairs inside it.
    let wanted = count;
    let count = guarded_count(n, count);
    let mut buffer = MemBuffer::try_new(partial_self_adjoint_eigen_scratch(&op, count, par, params))
        .map_err(|e| SolveError::OutOfMemory(format!("{e:?}")))?;
    let stack = MemStack::new(&mut buffer);
    let mut vecs = Mat::<f64>::zeros(n, count);
    let mut mu = vec![0.0; count];
    // A fixed start vector (a deterministic scramble, no RNG): the result does not depend on the
    // run. Every component nonzero, so no mode is orthogonal to it by symmetry.
    let v0 = faer::Col::<f64>::from_fn(n, |i| {
        let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11;
        0.5 + (h as f64) / ((1u64 << 53) as f64)
    });
    let norm = v0.norm_l2();
    let mut v0 = (v0 / norm).as_mat().to_owned();
    op.project(v0.as_mut());
    let norm = v0.col(0).norm_l2();
    let v0 = v0.col(0) / norm;
    partial_self_adjoint_eigen(vecs.as_mut(), &mut mu, &op, v0.as_ref(), tolerance, par, stack, params);
    let solve_time_s = t1.elapsed().as_secs_f64();

    drop(mu);
    let solved = Solved { rigid_eigenvalues, shift, factor_time_s, solve_time_s, factor_nnz: Some(factor_nnz) };
    Ok(finish(system, &d, vecs.as_ref(), wanted, solved))
}

/// The particle graph of the stiffness: particle q is a neighbour of p when they share a block.
fn particle_graph(system: &System) -> Vec<Vec<usize>> {
    let n_part = system.n_dof / 6;
    let mut adj = vec![Vec::new(); n_part];
    for p in 0..n_part {
        let col = 6 * p;
        for k in system.col_ptr[col]..system.col_ptr[col + 1] {
            let q = system.row_idx[k] / 6;
            if q != p && adj[p].last() != Some(&q) {
                adj[p].push(q);
                adj[q].push(p);
            }
        }
    }
    adj
}
