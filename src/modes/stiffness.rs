//! The beam law of `engine::beam` linearised at the rest state, assembled into a sparse
//! stiffness matrix with 6 degrees of freedom per particle, and the diagonal mass matrix.
//!
//! Degrees of freedom of particle p: 6p + 0..3 the centre displacement δ \[m], 6p + 3..6 the
//! lab-frame rotation vector θ \[rad], with R = exp([θ]×)·R0, the convention of the engine's
//! quaternion update (model.md §6.2). (δ, θ) are work-conjugate to the engine's lab-frame
//! (force, torque), so K = −∂(force, torque)/∂(δ, θ) and M = diag(m, m, m, I, I, I).
//!
//! Linearisation at the rest state (model.md §2.2, §2.4; every beam unstressed, as
//! `Beams::push_unstressed` makes them). With X the rest chord, l its length, Δ = δ_j − δ_i,
//! P = 1 − XXᵀ, Q = XXᵀ and S = [X]× (S v = X × v):
//!
//! * chord direction x̂ = X + PΔ/l, strain ε = X·Δ/l;
//! * end rotation relative to the chord φ_p = x̂ × (R_p n_p) = Pθ_p − SΔ/l;
//! * twist Δθˣ = X·(θ_j − θ_i) (the chord's own rotation moves both reference directions alike).
//!
//! Into `beam::load` (s the shear prefactor, b = EI/l, c = s·EI/l², g = GJ/l, a = EA/l):
//!
//!   F_i = −F_j = a QΔ + c S(θ_i + θ_j) + (2c/l) PΔ
//!   T_i = −b(αPθ_i + βPθ_j) + ((α+β)b/l) SΔ + g Q(θ_j − θ_i)
//!   T_j = −b(βPθ_i + αPθ_j) + ((α+β)b/l) SΔ − g Q(θ_j − θ_i)
//!
//! with (α, β) the section's end-moment coefficients, (4, 2) for Euler–Bernoulli. The force rows
//! carry s, the torque rows α + β, so K is symmetric only for a moment-balanced section,
//! s = α + β (Euler–Bernoulli s = 6, or any shear flexibility Φ); with the printed s = 3 and
//! (4, 2) the translation–rotation blocks differ by the factor 2 (the missing moment balance of
//! model.md §2.2). tests/modes.rs checks K·u against a central difference of `beam::deformation`
//! + `beam::load` for both prefactors and for a shear-flexible section.
//!
//! Only beams enter: contacts are not linearised (pair contacts between bonded particles and the
//! plate are off at rest; docs/decisions.md "Decisions: eigenmodes").

use nalgebra::SMatrix;

use crate::engine::beam::BeamSection;
use crate::engine::math::{Mat3, Vec3};
use crate::engine::state::{Beams, Particles};

/// One beam's 12×12 stiffness in the order (δ_i, θ_i, δ_j, θ_j), lab frame.
pub type BeamBlock = SMatrix<f64, 12, 12>;

/// The linearised stiffness of one beam with rest chord `axis` (unit) and rest length `l`.
pub fn beam_block(section: &BeamSection, axis: &Vec3, l: f64) -> BeamBlock {
    let x = *axis;
    let q = x * x.transpose();
    let p = Mat3::identity() - q;
    let s = x.cross_matrix();
    let a = section.axial_rigidity_n / l;
    let b = section.bending_rigidity_n_m2 / l;
    let c = section.shear_prefactor * section.bending_rigidity_n_m2 / (l * l);
    let g = section.torsional_rigidity_n_m2 / l;
    // K = −∂(F_i, T_i, F_j, T_j)/∂(δ_i, θ_i, δ_j, θ_j), block by block from the formulas above.
    let ftr = q * a + p * (2.0 * c / l); // force from translation
    let frot = s * c; // force from rotation
    let ttr = s * ((section.moment_near + section.moment_far) * b / l); // torque from translation
    let tdiag = p * (section.moment_near * b) + q * g;
    let toff = p * (section.moment_far * b) - q * g;
    let blocks: [[Mat3; 4]; 4] =
        [[ftr, -frot, -ftr, -frot], [ttr, tdiag, -ttr, toff], [-ftr, frot, ftr, frot], [ttr, toff, -ttr, tdiag]];
    let mut k = BeamBlock::zeros();
    for (r, row) in blocks.iter().enumerate() {
        for (c, blk) in row.iter().enumerate() {
            k.fixed_view_mut::<3, 3>(3 * r, 3 * c).copy_from(blk);
        }
    }
    k
}

/// The assembled system: the lower triangle of K in compressed columns, the diagonal of M, and
/// the particle data the report needs.
pub struct System {
    /// Number of degrees of freedom, 6 per particle.
    pub n_dof: usize,
    /// Column pointers of the lower triangle (row ≥ column) of K, length n_dof + 1.
    pub col_ptr: Vec<usize>,
    /// Row indices, ascending within each column.
    pub row_idx: Vec<usize>,
    /// Values \[N/m, N/rad, N·m/rad] by block.
    pub values: Vec<f64>,
    /// Diagonal of M: m \[kg] for translations, I = 2/5 m r² \[kg·m²] for rotations.
    pub mass_diag: Vec<f64>,
    /// ‖K̃ − K̃ᵀ‖_F / ‖K̃‖_F (K̃ = M^{-1/2} K M^{-1/2}) of the beam law before symmetrisation: 0 for s = 6.
    pub asymmetry: f64,
}

impl System {
    /// K·u with the symmetric K stored as its lower triangle (for residuals and tests).
    pub fn mul(&self, u: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n_dof];
        for col in 0..self.n_dof {
            for k in self.col_ptr[col]..self.col_ptr[col + 1] {
                let (row, v) = (self.row_idx[k], self.values[k]);
                out[row] += v * u[col];
                if row != col {
                    out[col] += v * u[row];
                }
            }
        }
        out
    }

    /// The dense symmetric K (small systems only: tests).
    pub fn dense(&self) -> nalgebra::DMatrix<f64> {
        let mut k = nalgebra::DMatrix::zeros(self.n_dof, self.n_dof);
        for col in 0..self.n_dof {
            for e in self.col_ptr[col]..self.col_ptr[col + 1] {
                let row = self.row_idx[e];
                k[(row, col)] = self.values[e];
                k[(col, row)] = self.values[e];
            }
        }
        k
    }
}

/// Assembles the symmetric part (K + Kᵀ)/2 of the linearised beam law (K itself for s = 6, the
/// only prefactor the eigensolve accepts; `asymmetry` says how far off s ≠ 6 is) over the intact beams, at the rest state given by `particles.pos` and the beams' rest lengths.
pub fn assemble(particles: &Particles, beams: &Beams, section: &BeamSection) -> System {
    let n = particles.len();
    // Block sparsity of the lower triangle: for particle p the particles q ≥ p it shares a beam
    // with, and p itself, ascending.
    let mut nbr: Vec<Vec<usize>> = (0..n).map(|p| vec![p]).collect();
    let intact: Vec<usize> = (0..beams.len()).filter(|&b| beams.intact[b]).collect();
    for &b in &intact {
        let [i, j] = beams.ends[b];
        let (lo, hi) = if i < j { (i as usize, j as usize) } else { (j as usize, i as usize) };
        nbr[lo].push(hi);
    }
    for list in &mut nbr {
        list.sort_unstable();
        list.dedup();
    }
    // 6×6 blocks, block (q ≥ p) of column-particle p at block_start[p] + rank of q in nbr[p].
    let mut block_start = vec![0usize; n + 1];
    for p in 0..n {
        block_start[p + 1] = block_start[p] + nbr[p].len();
    }
    let mut blocks = vec![SMatrix::<f64, 6, 6>::zeros(); block_start[n]];
    let slot = |p: usize, q: usize| block_start[p] + nbr[p].binary_search(&q).expect("neighbour listed");
    let (mut skew2, mut norm2) = (0.0, 0.0);
    for &b in &intact {
        let [i, j] = beams.ends[b].map(|e| e as usize);
        let d = particles.pos[j] - particles.pos[i];
        let l = beams.rest_length[b];
        let kb = beam_block(section, &(d / d.norm()), l);
        // Asymmetry measured on M^{-1/2} K M^{-1/2}, whose entries share one unit (1/s²); K's own
        // blocks mix N/m, N/rad and N·m/rad.
        let scale = |a: usize| {
            let p = if a < 6 { i } else { j };
            1.0 / if a % 6 < 3 { particles.mass[p] } else { particles.inertia[p] }.sqrt()
        };
        let scaled = BeamBlock::from_fn(|r, c| kb[(r, c)] * scale(r) * scale(c));
        skew2 += (scaled - scaled.transpose()).norm_squared();
        norm2 += scaled.norm_squared();
        let ks = (kb + kb.transpose()) * 0.5;
        let sub = |r: usize, c: usize| -> SMatrix<f64, 6, 6> { ks.fixed_view::<6, 6>(6 * r, 6 * c).into_owned() };
        blocks[slot(i, i)] += sub(0, 0);
        blocks[slot(j, j)] += sub(1, 1);
        // Block (row particle, column particle) with row > column.
        if j > i {
            blocks[slot(i, j)] += sub(1, 0);
        } else {
            blocks[slot(j, i)] += sub(0, 1);
        }
    }
    let n_dof = 6 * n;
    let mut col_ptr = Vec::with_capacity(n_dof + 1);
    let mut row_idx = Vec::new();
    let mut values = Vec::new();
    col_ptr.push(0);
    for p in 0..n {
        for c in 0..6 {
            for (rank, &q) in nbr[p].iter().enumerate() {
                let blk = &blocks[block_start[p] + rank];
                let first = if q == p { c } else { 0 };
                for r in first..6 {
                    row_idx.push(6 * q + r);
                    values.push(blk[(r, c)]);
                }
            }
            col_ptr.push(row_idx.len());
        }
    }
    let mut mass_diag = Vec::with_capacity(n_dof);
    for p in 0..n {
        mass_diag.extend([particles.mass[p]; 3]);
        mass_diag.extend([particles.inertia[p]; 3]);
    }
    let asymmetry = if norm2 > 0.0 { (skew2 / norm2).sqrt() } else { 0.0 };
    System { n_dof, col_ptr, row_idx, values, mass_diag, asymmetry }
}
