//! The dynamic steps of model.md §7: a periodic gas (step 2), the collapse in a central field
//! (step 3) and the beam-stiffness ramp (step 5).
//!
//! Step 2 (the gas) runs in a compact loop of its own over structure-of-arrays, because the
//! engine has no periodic box. The loop reuses the engine's Hertz kernel ([`contact::pair_load`])
//! for every sphere–sphere force, so the packing contacts obey the same law as the impact contacts
//! (with their own, softer modulus: docs/decisions.md, "Specimen packing"). Contacts are
//! frictionless, so no torque arises and rotations are not integrated.
//!
//! Its neighbours come from a dense periodic cell grid of edge h ≥ 2·r_max, rebuilt every step by
//! a sequential counting sort in particle order; the engine's sort-based list is not periodic.
//! Each particle sums its own contacts in a fixed order (cells in a fixed order, particles in
//! index order within a cell), so the forces, and hence the packing, are the same for any thread
//! count; each pair is evaluated once from each side, which costs twice the kernel calls but needs
//! no scatter. The gas is dilute (1/8 solid), so this is cheap. Integration is semi-implicit Euler
//! (v += a·Δt, then x += v·Δt), symplectic and first-order: only the final rest state matters.
//!
//! Steps 3 and 5 run on the engine's [`Simulation`] (Verlet, its neighbour list, contacts between
//! bonded spheres too, a background drag), with the central field −m·g·x̂ as constant external
//! loads refreshed every [`FIELD_REFRESH_STEPS`] steps (collapse) or at each stage (ramp). The
//! engine is deterministic for any thread count, so the whole packing is.

use indicatif::ProgressBar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::SpecimenError;
use crate::engine::beam::BeamSection;
use crate::engine::contact::{self, ContactLaw, NormalDamping};
use crate::engine::guards::critical_time_step;
use crate::engine::integrate::{GearC0, Scheme};
use crate::engine::math::Vec3;
use crate::engine::simulation::{BeamPhysics, Loads, PairContactPhysics, Physics, Simulation};
use crate::engine::state::{Beams, Particles};

/// Parameters of the gas and collapse stages (model.md §7 steps 2–3).
#[derive(Clone, Debug, PartialEq)]
pub struct GasCollapseParams {
    /// Side of the periodic cube \[m], centred on the origin; all centres start inside it.
    pub box_side_m: f64,
    pub density_kg_per_m3: f64,
    /// E_eff of the packing contacts in the Hertz prefactor 4/3·E_eff·√R_eff \[Pa].
    pub contact_modulus_pa: f64,
    /// Speed of every particle at the start of the gas, in a uniformly random direction \[m/s].
    pub gas_speed_m_per_s: f64,
    pub gas_steps: u64,
    pub time_step_s: f64,
    /// Magnitude of the constant centripetal acceleration towards the box centre \[m/s²].
    pub field_acceleration_m_per_s2: f64,
    /// Damping ratio ζ of the contacts during the collapse (the gas is elastic).
    pub collapse_damping_ratio: f64,
    /// Viscous drag −c·m·v during the collapse \[1/s].
    pub collapse_background_damping_per_s: f64,
    /// The collapse ends when E_kin < this × N·m̄·g·D1 (the work of the field over one D1 per
    /// particle), or after `collapse_max_steps`.
    pub rest_kinetic_energy_ratio: f64,
    pub collapse_max_steps: u64,
    /// Seed of the initial velocity directions.
    pub seed: u64,
}

/// What the gas and collapse stages did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GasCollapseReport {
    pub gas_steps: u64,
    /// Mean distance travelled by a particle in the gas \[m] (unwrapped).
    pub gas_mean_travel_m: f64,
    pub collapse_steps: u64,
    /// Whether the kinetic-energy criterion was met before `collapse_max_steps`.
    pub collapse_came_to_rest: bool,
    /// E_kin / (N·m̄·g·D1) at the end of the collapse.
    pub final_kinetic_energy_ratio: f64,
    /// Largest overlap of two spheres at the end, over the larger diameter.
    pub max_overlap_over_d1: f64,
    pub time_step_s: f64,
}

/// Hertz collision time of two spheres closing at speed `v` \[s]: t = 2.87·(m_eff²/(R_eff·E²·v))^{1/5}
/// for F = 4/3·E·√R_eff·ξ^{3/2} (Johnson, Contact Mechanics §11.4). Packing time steps are a
/// fraction of it.
pub fn hertz_collision_time_s(m_eff_kg: f64, r_eff_m: f64, modulus_pa: f64, v_m_per_s: f64) -> f64 {
    2.87 * (m_eff_kg * m_eff_kg / (r_eff_m * modulus_pa * modulus_pa * v_m_per_s)).powf(0.2)
}

/// A dense periodic grid of cubic cells over [−L/2, L/2)³ with a counting-sort index.
struct PeriodicGrid {
    side_m: f64,
    cells: usize,
    cell_m: f64,
    start: Vec<u32>,
    items: Vec<u32>,
    cell_of: Vec<u32>,
    cursor: Vec<u32>,
}

impl PeriodicGrid {
    fn new(side_m: f64, min_cell_m: f64, n: usize) -> Self {
        let cells = ((side_m / min_cell_m).floor() as usize).max(1);
        Self {
            side_m,
            cells,
            cell_m: side_m / cells as f64,
            start: vec![0; cells * cells * cells + 1],
            items: vec![0; n],
            cell_of: vec![0; n],
            cursor: Vec::with_capacity(cells * cells * cells),
        }
    }

    #[inline]
    fn coord(&self, x: f64) -> usize {
        (((x + 0.5 * self.side_m) / self.cell_m) as usize).min(self.cells - 1)
    }

    /// Sequential counting sort of the (wrapped) positions into cells, in particle order.
    fn rebuild(&mut self, pos: &[Vec3]) {
        let c = self.cells;
        self.start.iter_mut().for_each(|s| *s = 0);
        for (k, p) in pos.iter().enumerate() {
            let id = (self.coord(p.x) * c + self.coord(p.y)) * c + self.coord(p.z);
            self.cell_of[k] = id as u32;
            self.start[id + 1] += 1;
        }
        for i in 0..c * c * c {
            self.start[i + 1] += self.start[i];
        }
        // Fill in particle order, so each cell lists its particles in increasing index.
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.start[..c * c * c]);
        for k in 0..pos.len() {
            let id = self.cell_of[k] as usize;
            self.items[self.cursor[id] as usize] = k as u32;
            self.cursor[id] += 1;
        }
    }
}

/// The minimum image of `d` in a periodic cube of side `l`.
#[inline]
fn minimum_image(mut d: Vec3, l: f64) -> Vec3 {
    for a in 0..3 {
        d[a] -= l * (d[a] / l).round();
    }
    d
}

/// Evolves the lattice in `pos_m` (centres inside the box) through the gas (model.md §7 step 2)
/// and the collapse (step 3); returns the final positions and what happened. `bars` are the
/// progress bars of the two stages.
// `!(a > b)` on purpose: a NaN box side is refused too.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub fn gas_and_collapse(
    radius_m: &[f64],
    pos_m: &[[f64; 3]],
    p: &GasCollapseParams,
    bars: [&ProgressBar; 2],
) -> Result<(Vec<[f64; 3]>, GasCollapseReport), SpecimenError> {
    let n = radius_m.len();
    let l = p.box_side_m;
    let r_max = radius_m.iter().copied().fold(0.0, f64::max);
    if !(l > 6.0 * r_max) {
        return Err(SpecimenError::invalid("box_side_m", l.to_string(), format!("> 6 × the largest radius ({r_max})")));
    }
    let mut pos: Vec<Vec3> = pos_m.iter().map(|q| Vec3::new(q[0], q[1], q[2])).collect();
    if pos.iter().any(|q| q.iter().any(|c| c.abs() > 0.5 * l)) {
        return Err(SpecimenError::invalid("pos_m", "a centre outside the box".to_string(), "inside [−L/2, L/2]³"));
    }
    let mass: Vec<f64> =
        radius_m.iter().map(|r| p.density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut vel: Vec<Vec3> = (0..n)
        .map(|_| {
            // Archimedes: z uniform on [−1, 1] and φ uniform give a uniform direction.
            let z: f64 = 2.0 * rng.random::<f64>() - 1.0;
            let phi = std::f64::consts::TAU * rng.random::<f64>();
            let rho = (1.0 - z * z).sqrt();
            Vec3::new(rho * phi.cos(), rho * phi.sin(), z) * p.gas_speed_m_per_s
        })
        .collect();
    // Zero total momentum, so that the gas does not drift as a whole.
    let total_mass: f64 = mass.iter().sum();
    let drift = vel.iter().zip(&mass).fold(Vec3::zeros(), |a, (v, m)| a + v * *m) / total_mass;
    vel.iter_mut().for_each(|v| *v -= drift);

    // Step 2: an elastic gas in the periodic box.
    let law = ContactLaw { effective_modulus_pa: p.contact_modulus_pa, damping: NormalDamping::Off, friction: None };
    let mut force = vec![Vec3::zeros(); n];
    let mut grid = PeriodicGrid::new(l, 2.0 * r_max * (1.0 + 1e-9), n);
    let mut travel = vec![0.0; n];
    let zero = Vec3::zeros();
    let dt = p.time_step_s;
    bars[0].set_length(p.gas_steps);
    for step in 0..p.gas_steps {
        grid.rebuild(&pos);
        let g = &grid;
        let c = g.cells;
        let (pos_r, vel_r) = (&pos, &vel);
        // With fewer than 3 cells per axis the 27 offsets would repeat cells; visit each once.
        let offsets: &[isize] = if c >= 3 {
            &[-1, 0, 1]
        } else if c == 2 {
            &[0, 1]
        } else {
            &[0]
        };
        force.par_iter_mut().enumerate().with_min_len(512).for_each(|(i, f)| {
            let xi = pos_r[i];
            let mut acc = Vec3::zeros();
            let ci = g.cell_of[i] as usize;
            let (cx, cy, cz) = (ci / (c * c), (ci / c) % c, ci % c);
            let wrap = |a: usize, d: isize| ((a as isize + d).rem_euclid(c as isize)) as usize;
            for &dx in offsets {
                for &dy in offsets {
                    for &dz in offsets {
                        let id = (wrap(cx, dx) * c + wrap(cy, dy)) * c + wrap(cz, dz);
                        for &j in &g.items[g.start[id] as usize..g.start[id + 1] as usize] {
                            let j = j as usize;
                            if j == i {
                                continue;
                            }
                            let xj = xi + minimum_image(pos_r[j] - xi, l);
                            if let Some(load) = contact::pair_load(
                                &law,
                                [&xi, &xj],
                                [&vel_r[i], &vel_r[j]],
                                [&zero, &zero],
                                [radius_m[i], radius_m[j]],
                                [mass[i], mass[j]],
                            ) {
                                acc -= load.force_j;
                            }
                        }
                    }
                }
            }
            *f = acc;
        });
        (&mut pos, &mut vel, &force, &mass, &mut travel).into_par_iter().for_each(|(x, v, f, m, t)| {
            *v += f * (dt / m);
            let dx = *v * dt;
            *t += dx.norm();
            *x += dx;
            for a in 0..3 {
                x[a] -= l * (x[a] / l).round();
            }
        });
        if step % 100 == 99 {
            if pos.iter().any(|q| !q.iter().all(|c| c.is_finite())) {
                return Err(SpecimenError::Dynamics(format!(
                    "non-finite position at gas step {step}: the time step is too large for the packing contacts"
                )));
            }
            bars[0].set_position(step + 1);
        }
    }
    bars[0].finish();
    let gas_mean_travel_m = travel.iter().sum::<f64>() / n as f64;

    // Step 3: the central field with dissipation until the kinetic energy is gone, on the
    // engine (the box is no longer periodic: the field gathers everything at its centre).
    let mut particles = Particles::default();
    for ((x, v), &r) in pos.iter().zip(&vel).zip(radius_m) {
        particles.push(r, p.density_kg_per_m3, *x, *v, Vec3::zeros());
    }
    let physics = Physics {
        time_step_s: dt,
        scheme: Scheme::Verlet,
        gear_c0: GearC0::ThreeSixteenths,
        beams: None,
        pair_contact: Some(PairContactPhysics {
            law: ContactLaw {
                effective_modulus_pa: p.contact_modulus_pa,
                damping: NormalDamping::Ratio { ratio: p.collapse_damping_ratio },
                friction: None,
            },
            skin_m: 0.1 * r_max,
            between_bonded: true,
        }),
        plate: None,
        background_damping_per_s: (p.collapse_background_damping_per_s > 0.0)
            .then_some(p.collapse_background_damping_per_s),
    };
    let g = p.field_acceleration_m_per_s2;
    let loads = field_loads(&particles, g);
    let mut sim = Simulation::new(physics, particles, Beams::default(), loads);
    let mean_mass = total_mass / n as f64;
    let energy_scale = n as f64 * mean_mass * g * 2.0 * r_max;
    let mut came_to_rest = false;
    let mut ke_ratio = f64::INFINITY;
    bars[1].set_length(p.collapse_max_steps);
    while sim.step < p.collapse_max_steps {
        // The field direction of each particle, refreshed every FIELD_REFRESH_STEPS steps (a
        // particle falls radially, so its direction hardly changes in between).
        sim.loads = field_loads(&sim.particles, g);
        for _ in 0..FIELD_REFRESH_STEPS {
            sim.step().map_err(|e| SpecimenError::Dynamics(e.to_string()))?;
        }
        let e = sim.energies();
        ke_ratio = e.kinetic_translational_j / energy_scale;
        bars[1].set_position(sim.step);
        if ke_ratio < p.rest_kinetic_energy_ratio {
            came_to_rest = true;
            break;
        }
    }
    // The bar's length was the step limit; at rest it ends where the collapse did.
    bars[1].set_length(sim.step);
    bars[1].finish();
    let pp = &sim.particles;
    let mut max_overlap: f64 = 0.0;
    grid.rebuild(&pp.pos);
    for (i, x) in pp.pos.iter().enumerate() {
        // Brute force over the 27 cells around i; the grid still covers the box.
        let c = grid.cells as isize;
        let ci = grid.cell_of[i] as isize;
        let (cx, cy, cz) = (ci / (c * c), (ci / c) % c, ci % c);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let w = |a: isize, d: isize| (a + d).rem_euclid(c);
                    let id = ((w(cx, dx) * c + w(cy, dy)) * c + w(cz, dz)) as usize;
                    for &j in &grid.items[grid.start[id] as usize..grid.start[id + 1] as usize] {
                        let j = j as usize;
                        if j != i {
                            max_overlap = max_overlap.max(pp.radius[i] + pp.radius[j] - (pp.pos[j] - x).norm());
                        }
                    }
                }
            }
        }
    }
    let out = pp.pos.iter().map(|q| [q.x, q.y, q.z]).collect();
    Ok((
        out,
        GasCollapseReport {
            gas_steps: p.gas_steps,
            gas_mean_travel_m,
            collapse_steps: sim.step,
            collapse_came_to_rest: came_to_rest,
            final_kinetic_energy_ratio: ke_ratio,
            max_overlap_over_d1: max_overlap / (2.0 * r_max),
            time_step_s: dt,
        },
    ))
}

/// Steps between refreshes of the field direction in the collapse.
pub const FIELD_REFRESH_STEPS: u64 = 20;

/// The central field −m·g·x̂ on every particle off the origin, as constant external loads.
fn field_loads(particles: &Particles, g: f64) -> Loads {
    let external = (0..particles.len())
        .filter_map(|i| {
            let x = particles.pos[i];
            let r = x.norm();
            (g > 0.0 && r > 0.0).then(|| (i as u32, x * (-particles.mass[i] * g / r), Vec3::zeros()))
        })
        .collect();
    Loads { external, fixed: Vec::new() }
}

/// Parameters of the stiffness ramp (model.md §7 step 5).
#[derive(Clone, Debug, PartialEq)]
pub struct RampParams {
    pub density_kg_per_m3: f64,
    /// E_eff of the packing contacts \[Pa] (as in [`GasCollapseParams`]).
    pub contact_modulus_pa: f64,
    pub contact_damping_ratio: f64,
    /// Beam Young's modulus at the end of the ramp \[Pa]; it rises linearly from 0 over the stages.
    pub final_beam_modulus_pa: f64,
    /// Beam diameter \[m] of the ramp beams (the paper's beams are one D1 thick).
    pub beam_diameter_m: f64,
    /// Field at the start of the ramp \[m/s²]; it falls linearly to 0 over the stages.
    pub field_acceleration_m_per_s2: f64,
    pub stages: u32,
    pub steps_per_stage: u64,
    /// Upper bound on the time step \[s]; the step used is also ≤ ½ of the engine's critical step
    /// at the final beam stiffness.
    pub max_time_step_s: f64,
    pub background_damping_per_s: f64,
}

/// What the ramp did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RampReport {
    pub steps: u64,
    pub time_step_s: f64,
    /// E_kin at the end over the work of the initial field over one D1, as for the collapse.
    pub final_kinetic_energy_ratio: f64,
    /// Number of sphere pairs still overlapping at the end, and the largest overlap over D1.
    pub touching_pairs: usize,
    pub max_overlap_over_d1: f64,
}

/// Bonds the packed spheres with unstressed beams on `edges`, raises the beam stiffness while the
/// field goes to zero (model.md §7 step 5), and returns the relaxed positions.
pub fn stiffness_ramp(
    radius_m: &[f64],
    pos_m: &[[f64; 3]],
    edges: &[[u32; 2]],
    p: &RampParams,
    bar: &ProgressBar,
) -> Result<(Vec<[f64; 3]>, RampReport), SpecimenError> {
    let mut particles = Particles::default();
    for (q, &r) in pos_m.iter().zip(radius_m) {
        particles.push(r, p.density_kg_per_m3, Vec3::new(q[0], q[1], q[2]), Vec3::zeros(), Vec3::zeros());
    }
    particles.update_rotations();
    let mut beams = Beams::default();
    for &[i, j] in edges {
        // Thresholds are irrelevant: these beams cannot fail (failure: None).
        beams.push_unstressed(&particles, i as usize, j as usize, 1.0, 1.0);
    }
    // Shear modulus E/(2(1+ν)) with ν = 0.25; only the packing's rest state depends on it.
    let section = |e: f64| BeamSection::circular(p.beam_diameter_m, e, e / 2.5, 6.0);
    let mut physics = Physics {
        time_step_s: p.max_time_step_s,
        scheme: Scheme::Verlet,
        gear_c0: GearC0::ThreeSixteenths,
        beams: Some(BeamPhysics { section: section(p.final_beam_modulus_pa), failure: None, damping: None }),
        pair_contact: Some(PairContactPhysics {
            law: ContactLaw {
                effective_modulus_pa: p.contact_modulus_pa,
                damping: NormalDamping::Ratio { ratio: p.contact_damping_ratio },
                friction: None,
            },
            skin_m: 0.05 * 2.0 * radius_m.iter().copied().fold(0.0, f64::max),
            between_bonded: true,
        }),
        plate: None,
        background_damping_per_s: (p.background_damping_per_s > 0.0).then_some(p.background_damping_per_s),
    };
    // The beams' critical step (the engine's bound, contacts left out: its contact term assumes an
    // overlap of one radius, far above the packing's; their step is `max_time_step_s`).
    let beams_only = Physics { pair_contact: None, ..physics };
    let dt = p.max_time_step_s.min(0.5 * critical_time_step(&beams_only, &particles, &beams));
    physics.time_step_s = dt;
    let g0 = p.field_acceleration_m_per_s2;
    let stages = p.stages.max(1);
    let first = |k: u32| (k as f64 / stages as f64, g0 * (1.0 - k as f64 / stages as f64));
    let (frac, g) = first(1);
    physics.beams =
        Some(BeamPhysics { section: section(frac * p.final_beam_modulus_pa), failure: None, damping: None });
    let loads = field_loads(&particles, g);
    let mut sim = Simulation::new(physics, particles, beams, loads);
    bar.set_length(stages as u64 * p.steps_per_stage);
    for k in 1..=stages {
        let (frac, g) = first(k);
        sim.physics.beams =
            Some(BeamPhysics { section: section(frac * p.final_beam_modulus_pa), failure: None, damping: None });
        sim.loads = field_loads(&sim.particles, g);
        for _ in 0..p.steps_per_stage {
            sim.step().map_err(|e| SpecimenError::Dynamics(e.to_string()))?;
        }
        bar.inc(p.steps_per_stage);
    }
    bar.finish();
    let e = sim.energies();
    let touching = sim.touching_pairs();
    let pp = &sim.particles;
    let n = pp.len();
    let mean_mass = pp.total_mass() / n as f64;
    let d1 = 2.0 * pp.radius.iter().copied().fold(0.0, f64::max);
    // Largest overlap among the contact candidates (bonded pairs included: they touch here).
    let mut max_ov: f64 = 0.0;
    for &[i, j] in edges {
        let (i, j) = (i as usize, j as usize);
        max_ov = max_ov.max(pp.radius[i] + pp.radius[j] - (pp.pos[j] - pp.pos[i]).norm());
    }
    let out = pp.pos.iter().map(|q| [q.x, q.y, q.z]).collect();
    Ok((
        out,
        RampReport {
            steps: sim.step,
            time_step_s: dt,
            final_kinetic_energy_ratio: (e.kinetic_translational_j + e.kinetic_rotational_j)
                / (n as f64 * mean_mass * g0.max(f64::MIN_POSITIVE) * d1),
            touching_pairs: touching,
            max_overlap_over_d1: max_ov / d1,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The counting sort puts every particle in the cell of its coordinates, in index order.
    #[test]
    fn periodic_grid_is_a_partition_in_index_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let pos: Vec<Vec3> = (0..500)
            .map(|_| Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5))
            .collect();
        let mut g = PeriodicGrid::new(1.0, 0.15, pos.len());
        g.rebuild(&pos);
        assert_eq!(g.cells, 6);
        let mut seen = vec![false; pos.len()];
        for id in 0..g.cells.pow(3) {
            let items = &g.items[g.start[id] as usize..g.start[id + 1] as usize];
            assert!(items.windows(2).all(|w| w[0] < w[1]));
            for &k in items {
                assert_eq!(g.cell_of[k as usize] as usize, id);
                assert!(!seen[k as usize]);
                seen[k as usize] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn minimum_image_folds_into_half_box() {
        let d = minimum_image(Vec3::new(0.7, -0.6, 0.2), 1.0);
        assert!((d - Vec3::new(-0.3, 0.4, 0.2)).norm() < 1e-15);
    }

    /// Johnson's collision time against a direct integration of the Hertz impact of two spheres:
    /// m_eff ẍ = −k x^{3/2} from x = 0 at speed v until x returns to 0. 1 % covers the 2.87
    /// rounding of the closed-form constant (2.868…) and the integration error at 1e5 steps.
    #[test]
    fn hertz_collision_time_matches_integration() {
        let (m, r, e, v) = (1e-7, 1.25e-4, 1e8, 3.0);
        let t = hertz_collision_time_s(m, r, e, v);
        let k = contact::hertz_prefactor(e, r);
        let dt = t / 1e5;
        let (mut x, mut u, mut time) = (0.0f64, v, 0.0);
        while x >= 0.0 {
            u -= k * x.max(0.0).powf(1.5) / m * dt;
            x += u * dt;
            time += dt;
        }
        assert!((time - t).abs() < 0.01 * t, "integrated {time}, closed form {t}");
    }
}
