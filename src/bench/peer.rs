//! The same scene in LAMMPS with its BPM package (issue 7 item 3): `sonofrag bench lammps-export`
//! writes the built scene's particles and beams as a LAMMPS data file (`atom_style bpm/sphere`,
//! one bond per beam) and an input that runs it for a number of steps with `bond_style
//! bpm/rotational`, `pair_style granular` (Hertz) and a `fix wall/gran` plate (`wiggle` for a
//! vibrating one), at the same time step and Verlet skin. tools/peer/compare.sh runs both codes.
//!
//! The physics is as close as the two models allow; what differs is listed in
//! docs/performance.md ("Peer comparison") and in the header of the input file:
//! * bpm/rotational has one set of stiffnesses per bond type, so every bond gets the mean beam
//!   length's EA/l̄, 12EI/l̄³, GJ/l̄ and EI/l̄, where sonofrag uses each beam's own l0 (model.md §2.2);
//! * its breaking rule is a sum of four force and moment ratios with one threshold each, where
//!   sonofrag's is (ε/ε_th)² + θ/θ_th with Weibull thresholds per beam (§3): the mean thresholds
//!   are mapped to a critical axial force EA·ε̄_th and a critical bending moment EI/l̄·θ̄_th;
//! * LAMMPS integrates with velocity Verlet (`fix nve/bpm/sphere`), sonofrag's default is Gear-6;
//! * normal damping is `tsuji` with a restitution coefficient, sonofrag's is γ_n·m_eff·v_n (§4.2);
//!   friction is `linear_nohistory` (viscous, Coulomb-capped, no history) in both, and the
//!   plate is frictionless in both.

use std::fmt::Write as _;
use std::path::Path;

use super::{BenchError, Result, built, write_file};
use crate::engine::contact::NormalDamping;
use crate::engine::target::PlateMotion;
use crate::scene::Scene;

/// Writes `specimen.data` and `in.sonofrag` (a run of `steps` steps) into `out`; returns a note
/// of what was written.
pub fn lammps_export(scene: &Scene, steps: u64, out: &Path) -> Result<String> {
    let b = built(scene)?;
    let p = &b.particles;
    let physics = b.physics;
    let n = p.len();
    let nb = b.beams.len();
    if n == 0 {
        return Err(BenchError("the scene has no particles".into()));
    }
    // LAMMPS read_data refuses "0 bonds" with a Bonds section, and bpm/rotational needs a bond
    // length: an export without beams would not run there.
    if nb == 0 || physics.beams.is_none() {
        return Err(BenchError(format!(
            "--scene: {} has {}; the LAMMPS BPM export needs bonded particles (a specimen with beams and \
             interactions.beams = true)",
            scene.name,
            if nb == 0 { "no beams".to_string() } else { format!("{nb} beams but interactions.beams = false") }
        )));
    }
    let density = p.mass[0] / (4.0 / 3.0 * std::f64::consts::PI * p.radius[0].powi(3));
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for x in &p.pos {
        for a in 0..3 {
            lo[a] = lo[a].min(x[a]);
            hi[a] = hi[a].max(x[a]);
        }
    }
    let r_max = p.radius.iter().copied().fold(0.0, f64::max);
    let size = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let plate_z = match physics.plate.map(|pl| pl.motion) {
        Some(PlateMotion::Static { height_m }) | Some(PlateMotion::Vibrating { height_m, .. }) => Some(height_m),
        None => None,
    };
    // A box two specimen sizes wide on each side; LAMMPS drops atoms that leave it (`lost ignore`).
    let margin = 2.0 * size;
    let zlo = plate_z.map_or(lo[2] - margin, |z| z - 4.0 * r_max);
    let mut data = format!(
        "LAMMPS data file: sonofrag scene {} ({n} particles, {nb} beams), sonofrag bench lammps-export\n\n\
         {n} atoms\n1 atom types\n{nb} bonds\n1 bond types\n\n\
         {:e} {:e} xlo xhi\n{:e} {:e} ylo yhi\n{:e} {:e} zlo zhi\n\n",
        scene.name,
        lo[0] - margin,
        hi[0] + margin,
        lo[1] - margin,
        hi[1] + margin,
        zlo,
        hi[2] + margin
    );
    data.push_str("Atoms # bpm/sphere\n\n");
    for i in 0..n {
        let x = p.pos[i];
        // atom-ID molecule-ID atom-type diameter density x y z
        let _ = writeln!(data, "{} 1 1 {:e} {:e} {:e} {:e} {:e}", i + 1, 2.0 * p.radius[i], density, x.x, x.y, x.z);
    }
    data.push_str("\nVelocities\n\n");
    for i in 0..n {
        let (v, w) = (p.vel[i], p.angvel[i]);
        let _ = writeln!(data, "{} {:e} {:e} {:e} {:e} {:e} {:e}", i + 1, v.x, v.y, v.z, w.x, w.y, w.z);
    }
    data.push_str("\nBonds\n\n");
    for (k, &[i, j]) in b.beams.ends.iter().enumerate() {
        let _ = writeln!(data, "{} 1 {} {}", k + 1, i + 1, j + 1);
    }
    write_file(out, "specimen.data", &data)?;

    let mean = |v: &[f64]| {
        let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if finite.is_empty() { f64::INFINITY } else { finite.iter().sum::<f64>() / finite.len() as f64 }
    };
    let l_mean = mean(&b.beams.rest_length);
    let l_max = b.beams.rest_length.iter().copied().fold(0.0, f64::max);
    let mut input = String::new();
    let _ = writeln!(
        input,
        "# sonofrag scene {} in LAMMPS BPM: {n} atoms, {nb} bonds, dt = {:e} s, {steps} steps.\n\
         # Written by `sonofrag bench lammps-export`; what differs from sonofrag: src/bench/peer.rs.",
        scene.name, physics.time_step_s
    );
    input.push_str("units si\ndimension 3\nboundary f f f\natom_style bpm/sphere\nnewton on off\n");
    // Ghost atoms must reach the far end of the longest bond, and the pair cut-off plus skin.
    let skin = physics.pair_contact.map_or(50e-6, |c| c.skin_m);
    let _ = writeln!(input, "comm_modify vel yes cutoff {:e}", (l_max * 1.2).max(2.0 * r_max + skin));
    // Bonded pairs do not touch (sonofrag's contact.between_bonded = false, model.md §11.7).
    input.push_str("special_bonds lj 0.0 1.0 1.0 coul 1.0 1.0 1.0\n");
    input.push_str("read_data specimen.data extra/special/per/atom 64\n");
    let _ = writeln!(input, "neighbor {skin:e} bin\nneigh_modify every 1 delay 0 check yes");
    let restitution = 0.5;
    let mu_nu = |modulus_eff: f64| {
        // hertz/material takes E and ν and forms E_eff = E/(2(1 − ν²)) for two equal materials.
        let nu = scene.material.particle_poisson_ratio;
        (2.0 * (1.0 - nu * nu) * modulus_eff, nu)
    };
    match physics.pair_contact {
        Some(c) => {
            let (e, nu) = mu_nu(c.law.effective_modulus_pa);
            let tangential = match c.law.friction {
                Some(f) => format!("tangential linear_nohistory 1.0 {}", f.coefficient),
                None => "tangential linear_nohistory 0.0 0.0".into(),
            };
            let damping = match c.law.damping {
                NormalDamping::Off => "damping viscoelastic".to_string(),
                _ => "damping tsuji".to_string(),
            };
            let eta = if matches!(c.law.damping, NormalDamping::Off) { 0.0 } else { restitution };
            let _ = writeln!(
                input,
                "pair_style granular\npair_coeff * * hertz/material {e:e} {eta} {nu} {tangential} {damping}"
            );
        }
        None => input.push_str("pair_style zero 1e-3 nocoeff\npair_coeff * *\n"),
    }
    if let Some(bp) = physics.beams {
        let s = bp.section;
        let (eps, theta) = (mean(&b.beams.strain_threshold), mean(&b.beams.bending_threshold));
        let big = 1e30;
        let (fcr, tcb) = if bp.failure.is_some() && eps.is_finite() && theta.is_finite() {
            (s.axial_rigidity_n * eps, s.bending_rigidity_n_m2 / l_mean * theta)
        } else {
            (big, big)
        };
        let _ = writeln!(
            input,
            "bond_style bpm/rotational\n\
             # Kr = EA/l, Ks = 2·s·EI/l³, Kt = GJ/l, Kb = EI/l at the mean beam length l = {l_mean:e} m;\n\
             # critical axial force EA·mean(ε_th), critical bending moment EI/l·mean(θ_th), no shear or torsion limit.\n\
             bond_coeff 1 {:e} {:e} {:e} {:e} {fcr:e} {big:e} {big:e} {tcb:e} 0.0 0.0 0.0 0.0",
            s.axial_rigidity_n / l_mean,
            2.0 * s.shear_prefactor * s.bending_rigidity_n_m2 / l_mean.powi(3),
            s.torsional_rigidity_n_m2 / l_mean,
            s.bending_rigidity_n_m2 / l_mean,
        );
    }
    input.push_str("fix integrate all nve/bpm/sphere\n");
    if let Some(plate) = physics.plate {
        let t = &scene.target;
        let (e, nu) = (t.youngs_modulus_pa, t.poisson_ratio);
        let wiggle = match plate.motion {
            PlateMotion::Vibrating { amplitude_m, period_s, .. } => format!(" wiggle z {amplitude_m:e} {period_s:e}"),
            PlateMotion::Static { .. } => String::new(),
        };
        let _ = writeln!(
            input,
            "fix plate all wall/gran granular hertz/material {e:e} {restitution} {nu} tangential linear_nohistory 0.0 0.0 \
             damping tsuji zplane {:e} NULL{wiggle}",
            plate_z.unwrap_or(0.0)
        );
    }
    let _ = writeln!(
        input,
        "compute nbond all nbond/atom\ncompute bonds all reduce sum c_nbond\n\
         thermo_style custom step ke c_bonds cpu\nthermo_modify lost ignore lost/bond ignore\nthermo {}\n\
         timestep {:e}\nrun {steps}",
        (steps / 10).max(1),
        physics.time_step_s
    );
    write_file(out, "in.sonofrag", &input)?;
    Ok(format!(
        "wrote {}/specimen.data ({n} atoms, {nb} bonds) and {}/in.sonofrag ({steps} steps of {:e} s)\n",
        out.display(),
        out.display(),
        physics.time_step_s
    ))
}
