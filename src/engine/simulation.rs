//! One simulation: the state, the declared physics, and the step
//! predict → neighbours → forces (plate, contacts, beams, failures) → correct.
//!
//! Only declared physics runs: an absent plate, contact model or beam set is `None` and its pass
//! is skipped as a whole, never tested per particle.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::beam::{self, BeamDamping, BeamLoad, BeamSection, FailureRule};
use super::contact::{self, ContactLaw, PairLoad};
use super::energy::{Energies, EnergyLedger, Powers, Quadrature};
use super::integrate::{GearC0, Integrator, Scheme};
use super::lanes::{Lane, M3, V3};
use super::math::{Mat3, Vec3, rotation_matrix};
use super::neighbors::NeighborList;
use super::reduce::{BLOCK, block_sum};
use super::state::{BeamAdjacency, Beams, FailureMode, Particles};
use super::target::PlateMotion;

/// Beam physics of a scene.
#[derive(Clone, Copy, Debug)]
pub struct BeamPhysics {
    pub section: BeamSection,
    /// `None` when the scene declares the beams unbreakable.
    pub failure: Option<FailureRule>,
    /// `None` when the scene declares no beam damping: the beam pass then reads no velocity.
    pub damping: Option<BeamDamping>,
}

/// Sphere–sphere contact physics of a scene.
#[derive(Clone, Copy, Debug)]
pub struct PairContactPhysics {
    pub law: ContactLaw,
    /// Verlet skin of the neighbour list \[m].
    pub skin_m: f64,
    /// Whether two spheres joined by an intact beam also touch (model.md §11.7).
    pub between_bonded: bool,
}

/// The target plate of a scene.
#[derive(Clone, Copy, Debug)]
pub struct PlatePhysics {
    pub motion: PlateMotion,
    pub law: ContactLaw,
}

/// Everything the step needs to know about the scene's physics.
#[derive(Clone, Copy, Debug)]
pub struct Physics {
    pub time_step_s: f64,
    pub scheme: Scheme,
    pub gear_c0: GearC0,
    pub beams: Option<BeamPhysics>,
    pub pair_contact: Option<PairContactPhysics>,
    pub plate: Option<PlatePhysics>,
    /// Viscous drag −c·m·v and −c·I·ω on every particle \[1/s]; for relaxation, not in the paper.
    pub background_damping_per_s: Option<f64>,
}

/// Constant external loads and fixed particles: what analytic test scenes (a clamped cantilever
/// with a tip load) declare. Empty for impact scenes, and then never visited.
#[derive(Clone, Debug, Default)]
pub struct Loads {
    /// (particle, force \[N], torque \[N·m]), constant in time.
    pub external: Vec<(u32, Vec3, Vec3)>,
    /// Particles held at their initial position and orientation.
    pub fixed: Vec<u32>,
}

/// A beam that failed, with what the criterion saw (model.md §3).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct BeamFailure {
    pub step: u64,
    pub time_s: f64,
    pub beam: u32,
    pub ends: [u32; 2],
    pub midpoint_m: [f64; 3],
    pub strain: f64,
    pub theta_i_rad: f64,
    pub theta_j_rad: f64,
    pub strain_term: f64,
    pub bending_term: f64,
    pub mode: FailureMode,
    /// Strain energy released \[J].
    pub energy_j: f64,
}

/// Plate contact statistics over the run.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct PlateRecord {
    /// Total force of the plate on the sample at the last evaluation \[N].
    pub force_n: f64,
    pub touching_particles: u64,
    pub first_contact_s: Option<f64>,
    pub last_contact_s: Option<f64>,
    pub peak_force_n: f64,
    pub max_overlap_m: f64,
}

/// Wall time spent in each phase of the step.
#[derive(Clone, Copy, Debug, Default)]
pub struct PhaseTimes {
    pub predictor: Duration,
    pub neighbour_search: Duration,
    pub contacts: Duration,
    /// Plate, gather, external loads and powers.
    pub gather: Duration,
    pub beams: Duration,
    pub failure: Duration,
    pub corrector: Duration,
}

impl PhaseTimes {
    /// Each phase with the name the benches print, in the order of the step.
    pub fn named(&self) -> [(&'static str, Duration); 7] {
        [
            ("predictor", self.predictor),
            ("neighbour search", self.neighbour_search),
            ("contacts", self.contacts),
            ("plate + gather + powers", self.gather),
            ("beams", self.beams),
            ("failure commit", self.failure),
            ("corrector", self.corrector),
        ]
    }
}

/// A non-finite value in the state, found at the end of a step.
#[derive(Clone, Debug)]
pub struct NonFinite {
    pub step: u64,
    pub time_s: f64,
    pub particle: usize,
    pub position_m: [f64; 3],
    pub velocity_m_per_s: [f64; 3],
    pub angular_velocity_rad_per_s: [f64; 3],
    pub force_n: [f64; 3],
}

impl std::fmt::Display for NonFinite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "non-finite state at step {} (t = {:.6e} s), particle {}: position {:?} m, velocity {:?} m/s, \
             angular velocity {:?} rad/s, force {:?} N; the time step is probably too large or the scene \
             starts with overlapping particles",
            self.step,
            self.time_s,
            self.particle,
            self.position_m,
            self.velocity_m_per_s,
            self.angular_velocity_rad_per_s,
            self.force_n
        )
    }
}

impl std::error::Error for NonFinite {}

const NO_BEAM: u32 = u32::MAX;
/// Values of the private per-beam status (a step leaves only `BEAM_OK` and `BEAM_BROKEN`).
pub(crate) const BEAM_OK: u8 = 0;
const BEAM_BREAKING: u8 = 1;
pub(crate) const BEAM_BROKEN: u8 = 2;

/// A running simulation.
pub struct Simulation {
    pub physics: Physics,
    pub particles: Particles,
    pub beams: Beams,
    pub time_s: f64,
    pub step: u64,
    /// Beams that failed during the last step, in beam order.
    pub failures: Vec<BeamFailure>,
    pub plate: PlateRecord,
    pub ledger: EnergyLedger,
    pub times: PhaseTimes,
    pub loads: Loads,
    /// The specimen file's order, when the engine holds the particles in another one
    /// (`layout`): messages and outputs map back through it. None: engine order is file order.
    pub file_order: Option<std::sync::Arc<super::layout::FileOrder>>,
    integrator: Integrator,
    beam_adjacency: BeamAdjacency,
    beam_load: Vec<BeamLoad>,
    beam_status: Vec<u8>,
    /// Per beam, the damping time constants \[axial, bending, torsion] \[s]
    /// (`beam::damping_time_constants`); empty when the scene declares no beam damping.
    beam_damping_time_s: Vec<[f64; 3]>,
    /// Per block of `BLOCK` beams: the power of the beam damping \[W] at this evaluation.
    beam_block_power: Vec<f64>,
    neighbors: Option<NeighborList>,
    /// For each candidate pair, the beam joining it, or NO_BEAM.
    pair_beam: Vec<u32>,
    pair_load: Vec<PairLoad>,
    /// Whether each candidate pair touched at this evaluation; `pair_load` is stale where not, so
    /// that pairs apart (most of them) cost no store and the gather skips them.
    pair_active: Vec<u8>,
    /// Per block of `BLOCK` pairs: contact damping and friction power \[W].
    pair_block_power: Vec<[f64; 2]>,
    /// Per block of `BLOCK` particles: plate work and damping power \[W], plate force \[N],
    /// touching particles, deepest overlap \[m].
    plate_block: Vec<[f64; 5]>,
    powers: Powers,
    scratch: Vec<[f64; 4]>,
}

impl Simulation {
    /// Sets up the run from an initial state; evaluates the initial forces.
    pub fn new(physics: Physics, particles: Particles, beams: Beams, loads: Loads) -> Self {
        let n = particles.len();
        let beam_adjacency = BeamAdjacency::build(n, &beams);
        let beam_status = beams.intact.iter().map(|&ok| if ok { BEAM_OK } else { BEAM_BROKEN }).collect();
        let neighbors = physics.pair_contact.map(|c| NeighborList::new(n, c.skin_m));
        let beam_damping_time_s = beam_damping_times(&physics, &particles, &beams);
        let mut sim = Self {
            physics,
            beam_load: vec![BeamLoad::default(); beams.len()],
            beam_block_power: if beam_damping_time_s.is_empty() {
                Vec::new()
            } else {
                vec![0.0; beams.len().div_ceil(BLOCK)]
            },
            beam_damping_time_s,
            beam_status,
            particles,
            beams,
            time_s: 0.0,
            step: 0,
            failures: Vec::new(),
            plate: PlateRecord::default(),
            ledger: EnergyLedger::default(),
            times: PhaseTimes::default(),
            loads,
            file_order: None,
            // Replaced below once the initial forces are known.
            integrator: Integrator::Verlet(super::integrate::Verlet::new(&Particles::default())),
            beam_adjacency,
            neighbors,
            pair_beam: Vec::new(),
            pair_load: Vec::new(),
            pair_active: Vec::new(),
            pair_block_power: Vec::new(),
            plate_block: vec![[0.0; 5]; n.div_ceil(BLOCK)],
            powers: Powers::default(),
            scratch: Vec::new(),
        };
        sim.particles.update_rotations();
        sim.evaluate_forces(true);
        let dt = physics.time_step_s;
        sim.integrator = Integrator::new(physics.scheme, physics.gear_c0, &sim.particles, dt);
        let mut startup = None;
        if physics.scheme == Scheme::Gear6 {
            // Gear's higher derivatives are not known at t = 0; starting them at zero costs a
            // one-off error of order Δt³ (model.md §6.1). Central differences of the forces at
            // t = ±Δt/2 give the third and fourth derivatives instead.
            let s = 0.5 * dt;
            let (plus, power_plus) = sim.probe_forces(s);
            let (minus, power_minus) = sim.probe_forces(-s);
            if let Integrator::Gear6(gear) = &mut sim.integrator {
                gear.start_higher_derivatives(&sim.particles, dt, s, &plus, &minus);
            }
            startup = Some(((power_plus, power_minus), s));
        }
        let q = sim.integrator.quadrature();
        sim.ledger.start(q, &sim.powers, dt);
        if let Some(((plus, minus), s)) = startup {
            sim.ledger.start_derivatives(&sim.powers, &plus, &minus, dt, s);
        }
        // The set-up evaluations are not part of the run's phase timings.
        sim.times = PhaseTimes::default();
        sim
    }

    /// Forces and torques at the state extrapolated by a time `shift` along its velocity and
    /// acceleration (second order), with no side effect on the run: what the Gear start-up needs.
    fn probe_forces(&mut self, shift: f64) -> (super::integrate::ProbedLoads, Powers) {
        let p = &mut self.particles;
        let saved = (p.pos.clone(), p.vel.clone(), p.quat.clone(), p.angvel.clone(), p.force.clone(), p.torque.clone());
        let saved_status = self.beam_status.clone();
        let saved_time = self.time_s;
        for i in 0..p.len() {
            let a = saved.4[i] / p.mass[i];
            let alpha = saved.5[i] / p.inertia[i];
            p.pos[i] = saved.0[i] + saved.1[i] * shift + a * (0.5 * shift * shift);
            p.vel[i] = saved.1[i] + a * shift;
            let turn = saved.3[i] * shift + alpha * (0.5 * shift * shift);
            p.quat[i] = super::math::quat_from_rotation_vector(&turn) * saved.2[i];
            p.angvel[i] = saved.3[i] + alpha * shift;
        }
        p.update_rotations();
        self.time_s = shift;
        let saved_powers = self.powers;
        self.evaluate_forces(false);
        let powers = std::mem::replace(&mut self.powers, saved_powers);
        let p = &mut self.particles;
        let probed = super::integrate::ProbedLoads {
            quat: p.quat.clone(),
            angvel: p.angvel.clone(),
            force: std::mem::replace(&mut p.force, saved.4),
            torque: std::mem::replace(&mut p.torque, saved.5),
        };
        (p.pos, p.vel, p.quat, p.angvel) = (saved.0, saved.1, saved.2, saved.3);
        p.update_rotations();
        self.beam_status = saved_status;
        self.time_s = saved_time;
        (probed, powers)
    }

    /// Advances one time step.
    pub fn step(&mut self) -> Result<(), NonFinite> {
        let dt = self.physics.time_step_s;
        let q = self.integrator.quadrature();
        self.failures.clear();
        let t0 = Instant::now();
        self.integrator.predict(&mut self.particles, dt);
        self.ledger.predict(q);
        self.times.predictor += t0.elapsed();
        self.step += 1;
        self.time_s = self.step as f64 * dt;
        self.evaluate_forces(true);
        let t1 = Instant::now();
        self.integrator.correct(&mut self.particles, dt);
        if q == Quadrature::Trapezoid {
            // Verlet evaluated the forces before its closing half kick, at v_{n+½}; the trapezoid
            // rule needs F·v_{n+1}, or the external work errs at first order in Δt.
            self.powers.external_w = self.external_power();
        }
        self.ledger.correct(q, &self.powers, dt);
        self.times.corrector += t1.elapsed();
        self.check_finite()
    }

    /// Forces, torques and powers at the current (predicted) state and time; detects failures.
    /// With `record` false nothing of the run changes but the loads and powers: no failure is
    /// committed and the plate record is left alone (the Gear start-up probes).
    fn evaluate_forces(&mut self, record: bool) {
        let t = self.time_s;
        if let Some(bp) = self.physics.beams {
            let t0 = Instant::now();
            let breaking = self.beam_pass(&bp);
            self.times.beams += t0.elapsed();
            if let (Some(rule), true, true) = (bp.failure, record, breaking > 0) {
                let t1 = Instant::now();
                self.commit_failures(&bp.section, rule);
                self.times.failure += t1.elapsed();
            }
        }
        if let Some(pc) = self.physics.pair_contact {
            let t0 = Instant::now();
            self.update_neighbors();
            self.times.neighbour_search += t0.elapsed();
            let t1 = Instant::now();
            self.pair_pass(&pc);
            self.times.contacts += t1.elapsed();
        }
        let t2 = Instant::now();
        self.gather(t);
        self.apply_loads();
        self.sum_powers(record);
        self.times.gather += t2.elapsed();
    }

    /// Every intact beam's load into its own slot, in blocks of `BLOCK` beams; returns how many
    /// beams meet the failure criterion (flagged `BEAM_BREAKING`, with no load). A broken beam's
    /// slot keeps the zero load written when it broke.
    fn beam_pass(&mut self, bp: &BeamPhysics) -> usize {
        let p = &self.particles;
        let b = &self.beams;
        let (pos, rot) = (&p.pos[..], &p.rot[..]);
        if self.beam_damping_time_s.is_empty() {
            return self
                .beam_load
                .par_chunks_mut(BLOCK)
                .zip(self.beam_status.par_chunks_mut(BLOCK))
                .enumerate()
                .map(|(c, (loads, status))| {
                    beam_block(c * BLOCK, loads, status, BeamPassInput { pos, rot, beams: b, bp, damping: None }).0
                })
                .sum();
        }
        let damping = Some(DampingInput { vel: &p.vel, angvel: &p.angvel, time_s: &self.beam_damping_time_s });
        self.beam_load
            .par_chunks_mut(BLOCK)
            .zip(self.beam_status.par_chunks_mut(BLOCK))
            .zip(self.beam_block_power.par_iter_mut())
            .enumerate()
            .map(|(c, ((loads, status), power))| {
                let (breaking, p) =
                    beam_block(c * BLOCK, loads, status, BeamPassInput { pos, rot, beams: b, bp, damping });
                *power = p;
                breaking
            })
            .sum()
    }

    /// Turns this evaluation's breaking beams into failures, in beam order.
    fn commit_failures(&mut self, section: &BeamSection, rule: FailureRule) {
        let p = &self.particles;
        for b in 0..self.beams.len() {
            if self.beam_status[b] != BEAM_BREAKING {
                continue;
            }
            let [i, j] = self.beams.ends[b];
            let (iu, ju) = (i as usize, j as usize);
            let l0 = self.beams.rest_length[b];
            let def = beam::deformation(
                &p.pos[iu],
                &p.pos[ju],
                &p.rot[iu],
                &p.rot[ju],
                &self.beams.axis_body[b],
                &self.beams.ref_body[b],
                l0,
            );
            let terms =
                beam::failure_terms(&def, self.beams.strain_threshold[b], self.beams.bending_threshold[b], &rule);
            let energy = beam::strain_energy(section, &def, l0);
            let mid = 0.5 * (p.pos[iu] + p.pos[ju]);
            self.failures.push(BeamFailure {
                step: self.step,
                time_s: self.time_s,
                beam: b as u32,
                ends: [i, j],
                midpoint_m: [mid.x, mid.y, mid.z],
                strain: def.strain,
                theta_i_rad: def.phi[0].norm(),
                theta_j_rad: def.phi[1].norm(),
                strain_term: terms.strain_term,
                bending_term: terms.bending_term,
                mode: if terms.strain_term >= terms.bending_term { FailureMode::Strain } else { FailureMode::Bending },
                energy_j: energy,
            });
            self.ledger.breakage_j += energy;
            self.beam_adjacency.mark_broken(b, [i, j]);
            self.beams.intact[b] = false;
            self.beams.failure_time[b] = self.time_s;
            self.beam_status[b] = BEAM_BROKEN;
        }
    }

    fn update_neighbors(&mut self) {
        let nl = self.neighbors.as_mut().expect("pair contact declared");
        if nl.update(&self.particles.pos, &self.particles.radius) {
            self.refresh_pair_arrays();
        }
    }

    /// The per-pair arrays that follow from the candidate pairs: the beam of each pair, and the
    /// load, activity and block-power slots sized to the list.
    fn refresh_pair_arrays(&mut self) {
        if let Some(nl) = self.neighbors.as_ref() {
            let adj = &self.beam_adjacency;
            let beams = &self.beams;
            self.pair_beam.clear();
            self.pair_beam.extend(
                nl.pairs
                    .iter()
                    .map(|&[i, j]| adj.beam_between(beams, i as usize, j as usize).map_or(NO_BEAM, |b| b as u32)),
            );
            self.pair_load.resize(nl.pairs.len(), PairLoad::default());
            self.pair_active.resize(nl.pairs.len(), 0);
            self.pair_block_power.resize(nl.pairs.len().div_ceil(BLOCK), [0.0; 2]);
        }
    }

    /// Every touching candidate pair's load into its slot, in blocks of `BLOCK` pairs with their
    /// summed powers (the same fixed-order sum as `block_sum`).
    fn pair_pass(&mut self, pc: &PairContactPhysics) {
        let nl = self.neighbors.as_ref().expect("pair contact declared");
        let p = &self.particles;
        let intact = &self.beams.intact;
        let between_bonded = pc.between_bonded;
        let (pairs, pair_beam) = (&nl.pairs[..], &self.pair_beam[..]);
        (self.pair_load.par_chunks_mut(BLOCK), self.pair_active.par_chunks_mut(BLOCK), &mut self.pair_block_power)
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (loads, active, power))| {
                let (lo, hi) = (c * BLOCK, c * BLOCK + loads.len());
                let mut sum = [0.0; 2];
                for ((out, on), (&[i, j], &beam)) in
                    loads.iter_mut().zip(active.iter_mut()).zip(pairs[lo..hi].iter().zip(&pair_beam[lo..hi]))
                {
                    *on = 0;
                    if !between_bonded && beam != NO_BEAM && intact[beam as usize] {
                        continue;
                    }
                    let (i, j) = (i as usize, j as usize);
                    if let Some(load) = contact::pair_load(
                        &pc.law,
                        [&p.pos[i], &p.pos[j]],
                        [&p.vel[i], &p.vel[j]],
                        [&p.angvel[i], &p.angvel[j]],
                        [p.radius[i], p.radius[j]],
                        [p.mass[i], p.mass[j]],
                    ) {
                        sum[0] += load.damping_power_w;
                        sum[1] += load.friction_power_w;
                        *out = load;
                        *on = 1;
                    }
                }
                *power = sum;
            });
    }

    /// Sums every interaction into each particle's force and torque, in a fixed order, with the
    /// plate's load (one pass over the particles, in blocks of `BLOCK` that also sum the plate's
    /// powers in the fixed order of `block_sum`).
    fn gather(&mut self, t: f64) {
        let has_beams = self.physics.beams.is_some();
        let plate = self.physics.plate.map(|plate| (plate.law, plate.motion.height(t), plate.motion.velocity(t)));
        let background = self.physics.background_damping_per_s;
        let beam_adj = &self.beam_adjacency;
        let beam_load = &self.beam_load[..];
        let pair = self.neighbors.as_ref().map(|nl| (nl, &self.pair_load[..], &self.pair_active[..]));
        let p = &mut self.particles;
        let (vel, angvel, mass, inertia, pos, radius) = (&p.vel, &p.angvel, &p.mass, &p.inertia, &p.pos, &p.radius);
        (p.force.par_chunks_mut(BLOCK), p.torque.par_chunks_mut(BLOCK), &mut self.plate_block)
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (forces, torques, plate_sum))| {
                let lo = c * BLOCK;
                let mut acc = [0.0f64; 5];
                for (o, (f, t)) in forces.iter_mut().zip(torques.iter_mut()).enumerate() {
                    let k = lo + o;
                    let mut force = Vec3::zeros();
                    let mut torque = Vec3::zeros();
                    if has_beams {
                        for &e in beam_adj.live_of(k) {
                            let load = &beam_load[(e / 2) as usize];
                            let side = (e % 2) as usize;
                            // End i gets −F_j: a product by ∓1 instead of a branch, which the
                            // random sides would mispredict (the same bits: x·(−1) = −x).
                            force += load.force_j * (2.0 * side as f64 - 1.0);
                            torque += load.torque[side];
                        }
                    }
                    if let Some((nl, loads, active)) = pair {
                        for &e in &nl.adj[nl.adj_start[k] as usize..nl.adj_start[k + 1] as usize] {
                            if active[(e / 2) as usize] == 0 {
                                continue;
                            }
                            let load = &loads[(e / 2) as usize];
                            let side = (e % 2) as usize;
                            force += load.force_j * (2.0 * side as f64 - 1.0);
                            torque += load.torque[side];
                        }
                    }
                    if let Some((law, z_w, v_w)) = &plate {
                        let l = contact::plate_load(law, pos[k].z, vel[k].z, radius[k], mass[k], *z_w, *v_w);
                        force.z += l.force_z_n;
                        acc[0] += l.plate_power_w;
                        acc[1] += l.damping_power_w;
                        acc[2] += l.force_z_n;
                        acc[3] += (l.overlap_m > 0.0) as u8 as f64;
                        acc[4] = acc[4].max(l.overlap_m);
                    }
                    if let Some(drag) = background {
                        force -= vel[k] * (drag * mass[k]);
                        torque -= angvel[k] * (drag * inertia[k]);
                    }
                    *f = force;
                    *t = torque;
                }
                *plate_sum = acc;
            });
    }

    fn apply_loads(&mut self) {
        let p = &mut self.particles;
        for &(i, f, t) in &self.loads.external {
            p.force[i as usize] += f;
            p.torque[i as usize] += t;
        }
        // A fixed particle feels no net load, so the integrators never move it.
        for &i in &self.loads.fixed {
            p.force[i as usize] = Vec3::zeros();
            p.torque[i as usize] = Vec3::zeros();
        }
    }

    /// Powers of this evaluation, and the plate record, from the block sums of the passes.
    fn sum_powers(&mut self, record_plate: bool) {
        let mut powers = Powers { beam_damping_w: self.beam_block_power.iter().sum(), ..Default::default() };
        if self.neighbors.is_some() {
            for b in &self.pair_block_power {
                powers.contact_damping_w += b[0];
                powers.friction_w += b[1];
            }
        }
        if self.physics.plate.is_some() {
            let mut sum = [0.0; 5];
            for b in &self.plate_block {
                for k in 0..4 {
                    sum[k] += b[k];
                }
                sum[4] = sum[4].max(b[4]);
            }
            let [work, damping, force, touching, max_overlap] = sum;
            powers.plate_w = work;
            powers.plate_damping_w = damping;
            if !record_plate {
                return self.finish_powers(powers);
            }
            let rec = &mut self.plate;
            rec.force_n = force;
            rec.touching_particles = touching as u64;
            if touching > 0.0 {
                rec.first_contact_s.get_or_insert(self.time_s);
                rec.last_contact_s = Some(self.time_s);
            }
            rec.peak_force_n = rec.peak_force_n.max(force);
            rec.max_overlap_m = rec.max_overlap_m.max(max_overlap);
        }
        self.finish_powers(powers);
    }

    /// The powers that do not depend on the plate record.
    fn finish_powers(&mut self, mut powers: Powers) {
        if let Some(c) = self.physics.background_damping_per_s {
            let p = &self.particles;
            let [b, ..] = block_sum(&p.vel, &mut self.scratch, |i, v| {
                [c * (p.mass[i] * v.norm_squared() + p.inertia[i] * p.angvel[i].norm_squared()), 0.0, 0.0, 0.0]
            });
            powers.background_damping_w = b;
        }
        powers.external_w = self.external_power();
        self.powers = powers;
    }

    /// Power of the constant external loads at the current velocities, Σ F·v + T·ω \[W].
    fn external_power(&self) -> f64 {
        let p = &self.particles;
        self.loads.external.iter().map(|&(i, f, t)| f.dot(&p.vel[i as usize]) + t.dot(&p.angvel[i as usize])).sum()
    }

    fn check_finite(&mut self) -> Result<(), NonFinite> {
        let p = &self.particles;
        let bad = |i: usize| {
            !(p.pos[i].iter().all(|x| x.is_finite())
                && p.vel[i].iter().all(|x| x.is_finite())
                && p.angvel[i].iter().all(|x| x.is_finite()))
        };
        // Per block, Σ 0·x over every component is 0 unless some x is ±∞ or NaN (0·∞ is NaN, and
        // NaN survives the sum): one branch-free, vectorised pass; only a bad block is searched
        // particle by particle.
        let first_bad = (p.pos.par_chunks(BLOCK), p.vel.par_chunks(BLOCK), p.angvel.par_chunks(BLOCK))
            .into_par_iter()
            .position_first(|(x, v, w)| {
                let zero = |a: &[Vec3]| a.iter().fold(0.0, |s, a| s + (a.x * 0.0 + a.y * 0.0 + a.z * 0.0));
                zero(x) + zero(v) + zero(w) != 0.0
            })
            .and_then(|b| (b * BLOCK..p.len()).find(|&i| bad(i)));
        match first_bad {
            None => Ok(()),
            Some(i) => Err(NonFinite {
                step: self.step,
                time_s: self.time_s,
                particle: i,
                position_m: p.pos[i].into(),
                velocity_m_per_s: p.vel[i].into(),
                angular_velocity_rad_per_s: p.angvel[i].into(),
                force_n: p.force[i].into(),
            }),
        }
    }

    /// Every energy component at the current (corrected) state.
    pub fn energies(&mut self) -> Energies {
        let p = &self.particles;
        let [kt, kr, ..] = block_sum(&p.mass, &mut self.scratch, |i, m| {
            [0.5 * m * p.vel[i].norm_squared(), 0.5 * p.inertia[i] * p.angvel[i].norm_squared(), 0.0, 0.0]
        });
        let mut e = Energies {
            time_s: self.time_s,
            kinetic_translational_j: kt,
            kinetic_rotational_j: kr,
            ..Default::default()
        };
        if let Some(bp) = self.physics.beams {
            let b = &self.beams;
            let [u, ..] = block_sum(&b.ends, &mut self.scratch, |k, _| {
                if !b.intact[k] {
                    return [0.0; 4];
                }
                let def = beam_deformation_now(p, b, k);
                [beam::strain_energy(&bp.section, &def, b.rest_length[k]), 0.0, 0.0, 0.0]
            });
            e.beam_elastic_j = u;
        }
        if let (Some(pc), Some(nl)) = (self.physics.pair_contact, self.neighbors.as_ref()) {
            let intact = &self.beams.intact;
            let pair_beam = &self.pair_beam;
            let [u, ..] = block_sum(&nl.pairs, &mut self.scratch, |k, &[i, j]| {
                let beam = pair_beam[k];
                if !pc.between_bonded && beam != NO_BEAM && intact[beam as usize] {
                    return [0.0; 4];
                }
                let (i, j) = (i as usize, j as usize);
                let reach = p.radius[i] + p.radius[j];
                let overlap = reach - (p.pos[j] - p.pos[i]).norm();
                if overlap <= 0.0 {
                    return [0.0; 4];
                }
                let k_h = contact::hertz_prefactor(pc.law.effective_modulus_pa, p.radius[i] * p.radius[j] / reach);
                [contact::hertz_energy(k_h, overlap), 0.0, 0.0, 0.0]
            });
            e.contact_elastic_j = u;
        }
        if let Some(plate) = self.physics.plate {
            let z_w = plate.motion.height(self.time_s);
            let [u, ..] = block_sum(&p.pos, &mut self.scratch, |i, x| {
                let overlap = p.radius[i] - (x.z - z_w);
                if overlap <= 0.0 {
                    return [0.0; 4];
                }
                [
                    contact::hertz_energy(
                        contact::hertz_prefactor(plate.law.effective_modulus_pa, p.radius[i]),
                        overlap,
                    ),
                    0.0,
                    0.0,
                    0.0,
                ]
            });
            e.plate_contact_elastic_j = u;
        }
        let l = &self.ledger;
        e.plate_work_j = l.plate_work.value_j();
        e.external_work_j = l.external_work.value_j();
        e.contact_damping_dissipated_j = l.contact_damping.value_j();
        e.plate_damping_dissipated_j = l.plate_damping.value_j();
        e.friction_dissipated_j = l.friction.value_j();
        e.background_damping_dissipated_j = l.background_damping.value_j();
        e.beam_damping_dissipated_j = l.beam_damping.value_j();
        e.breakage_dissipated_j = l.breakage_j;
        e
    }

    /// Number of sphere–sphere pairs that overlap now (excluding bonded pairs unless they touch by
    /// declaration).
    pub fn touching_pairs(&self) -> usize {
        let (Some(pc), Some(nl)) = (self.physics.pair_contact, self.neighbors.as_ref()) else {
            return 0;
        };
        let p = &self.particles;
        nl.pairs
            .iter()
            .zip(&self.pair_beam)
            .filter(|&(&[i, j], &beam)| {
                if !pc.between_bonded && beam != NO_BEAM && self.beams.intact[beam as usize] {
                    return false;
                }
                let (i, j) = (i as usize, j as usize);
                (p.pos[j] - p.pos[i]).norm() < p.radius[i] + p.radius[j]
            })
            .count()
    }

    /// Total linear momentum \[kg·m/s] and angular momentum about the origin \[kg·m²/s].
    pub fn momenta(&self) -> (Vec3, Vec3) {
        let p = &self.particles;
        let mut lin = Vec3::zeros();
        let mut ang = Vec3::zeros();
        for i in 0..p.len() {
            let mv = p.vel[i] * p.mass[i];
            lin += mv;
            ang += p.pos[i].cross(&mv) + p.angvel[i] * p.inertia[i];
        }
        (lin, ang)
    }

    /// The private parts that evolve in time, for checkpoints (engine/checkpoint.rs): the
    /// integrator's history, the per-beam status, the powers of the last evaluation and the
    /// neighbour list.
    pub(crate) fn checkpoint_parts(&self) -> (&Integrator, &[u8], &Powers, Option<&NeighborList>) {
        (&self.integrator, &self.beam_status, &self.powers, self.neighbors.as_ref())
    }

    /// The same parts, to be overwritten by a checkpoint; [`Simulation::finish_restore`] must follow.
    pub(crate) fn checkpoint_parts_mut(
        &mut self,
    ) -> (&mut Integrator, &mut [u8], &mut Powers, Option<&mut NeighborList>) {
        (&mut self.integrator, &mut self.beam_status, &mut self.powers, self.neighbors.as_mut())
    }

    /// After a checkpoint was read in: the per-pair arrays from the restored pairs, zero loads in
    /// the slots of the broken beams (the beam pass skips them, `beam_pass`), no failures of a
    /// last step, and phase timings from zero. Every other array a step reads is either restored
    /// or overwritten by the step before it is read (intact beams' loads, pair loads where a pair
    /// touches, block sums, scratch).
    pub(crate) fn finish_restore(&mut self) {
        self.beam_adjacency = BeamAdjacency::build(self.particles.len(), &self.beams);
        self.refresh_pair_arrays();
        for (load, &status) in self.beam_load.iter_mut().zip(&self.beam_status) {
            if status != BEAM_OK {
                *load = BeamLoad::default();
            }
        }
        self.failures.clear();
        self.times = PhaseTimes::default();
    }

    /// Number of candidate pairs in the neighbour list (0 without pair contacts).
    pub fn candidate_pairs(&self) -> usize {
        self.neighbors.as_ref().map_or(0, |nl| nl.pairs.len())
    }

    /// Number of neighbour-list builds so far.
    pub fn neighbor_builds(&self) -> u64 {
        self.neighbors.as_ref().map_or(0, |nl| nl.builds)
    }
}

/// The deformation of beam `k` at the particles' current positions and quaternions. The frames
/// come from the quaternions, not from `Particles::rot`, which holds the frames of the last force
/// evaluation (the Gear predicted state) until the next predictor.
pub fn beam_deformation_now(p: &Particles, b: &Beams, k: usize) -> beam::BeamDeformation {
    let [i, j] = b.ends[k].map(|e| e as usize);
    beam::deformation(
        &p.pos[i],
        &p.pos[j],
        &rotation_matrix(&p.quat[i]),
        &rotation_matrix(&p.quat[j]),
        &b.axis_body[k],
        &b.ref_body[k],
        b.rest_length[k],
    )
}

/// The per-beam damping time constants of a scene's beams, or none if it declares no beam damping.
fn beam_damping_times(physics: &Physics, particles: &Particles, beams: &Beams) -> Vec<[f64; 3]> {
    let Some(BeamPhysics { section, damping: Some(damping), .. }) = physics.beams else {
        return Vec::new();
    };
    (0..beams.len())
        .map(|k| {
            let [i, j] = beams.ends[k].map(|e| e as usize);
            beam::damping_time_constants(
                &section,
                &damping,
                beams.rest_length[k],
                [particles.mass[i], particles.mass[j]],
                [particles.inertia[i], particles.inertia[j]],
            )
        })
        .collect()
}

/// What every block of the beam pass reads.
#[derive(Clone, Copy)]
struct BeamPassInput<'a> {
    pos: &'a [Vec3],
    rot: &'a [Mat3],
    beams: &'a Beams,
    bp: &'a BeamPhysics,
    /// Only for a scene with beam damping.
    damping: Option<DampingInput<'a>>,
}

/// What the damped beam pass reads besides [`BeamPassInput`]: the ends' velocities at the state
/// of the evaluation and each beam's time constants.
#[derive(Clone, Copy)]
struct DampingInput<'a> {
    vel: &'a [Vec3],
    angvel: &'a [Vec3],
    time_s: &'a [[f64; 3]],
}

/// One block of the beam pass (`Simulation::beam_pass`), four beams at a time where the CPU has
/// AVX2: the lanes give the same bits on either path (`engine::lanes`), so the choice is free.
/// Returns how many beams meet the failure criterion, and the damping power of the block \[W].
///
/// The kernel indexes without bounds checks: they were a tenth of its instructions (12 compare
/// and branch pairs a beam, counted with callgrind; docs/performance.md). What makes that sound
/// is checked here, once a block: the block lies inside every per-beam array, and every end of
/// its beams inside the particle arrays. (`Simulation`'s state is public, so nothing checked
/// earlier could be relied on.) The ends are scanned with one branch-free maximum, which
/// vectorises, over 16 KB that the kernel reads next anyway.
fn beam_block(lo: usize, loads: &mut [BeamLoad], status: &mut [u8], input: BeamPassInput) -> (usize, f64) {
    let BeamPassInput { pos, rot, beams: b, damping, .. } = input;
    let hi = lo + status.len();
    let n_beams = b.ends.len();
    assert!(
        loads.len() == status.len()
            && hi <= n_beams
            && [
                b.rest_length.len(),
                b.axis_body.len(),
                b.ref_body.len(),
                b.strain_threshold.len(),
                b.bending_threshold.len()
            ]
            .iter()
            .all(|&len| len == n_beams)
            && damping.is_none_or(|d| d.time_s.len() == n_beams),
        "beam block {lo}..{hi}: the beam arrays disagree in length with {n_beams} beams"
    );
    let mut n_particles = pos.len().min(rot.len());
    if let Some(d) = damping {
        n_particles = n_particles.min(d.vel.len()).min(d.angvel.len());
    }
    let largest_end = b.ends[lo..hi].iter().fold(0u32, |m, e| m.max(e[0]).max(e[1]));
    assert!(
        (largest_end as usize) < n_particles || lo == hi,
        "beam block {lo}..{hi}: a beam end {largest_end} is not one of the {n_particles} particles"
    );
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked on the line above; the bounds, above.
        return unsafe {
            if damping.is_some() {
                beam_block_avx2::<true>(lo, loads, status, input)
            } else {
                beam_block_avx2::<false>(lo, loads, status, input)
            }
        };
    }
    // SAFETY: the bounds, checked above.
    unsafe {
        if damping.is_some() {
            beam_block_lanes::<f64, true>(lo, loads, status, input)
        } else {
            beam_block_lanes::<f64, false>(lo, loads, status, input)
        }
    }
}

/// # Safety
/// The CPU has AVX2, and the bounds hold as for [`beam_block_lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn beam_block_avx2<const DAMPED: bool>(
    lo: usize,
    loads: &mut [BeamLoad],
    status: &mut [u8],
    input: BeamPassInput,
) -> (usize, f64) {
    // SAFETY: passed on from the caller.
    unsafe { beam_block_lanes::<super::lanes::F4, DAMPED>(lo, loads, status, input) }
}

/// The intact beams of a block, `L::WIDTH` at a time; a last, partial group repeats its final
/// beam in the spare lanes and drops their results. `DAMPED`: `input.damping` is `Some`, and the
/// damping load is added (a scene without beam damping runs the kernel without it).
///
/// # Safety
/// `loads` is as long as `status`; beams `lo..lo + status.len()` exist in every per-beam array of
/// `input.beams` (and of `input.damping`); and both ends of each of them are below the lengths of
/// the particle arrays of `input` (what `beam_block` checks).
#[inline(always)]
unsafe fn beam_block_lanes<L: Lane, const DAMPED: bool>(
    lo: usize,
    loads: &mut [BeamLoad],
    status: &mut [u8],
    input: BeamPassInput,
) -> (usize, f64) {
    const { assert!(L::WIDTH <= 4, "a lane group holds at most four beams") };
    let mut group = [0usize; 4];
    let (mut filled, mut breaking, mut power) = (0, 0, 0.0);
    for o in 0..status.len() {
        if status[o] != BEAM_OK {
            continue;
        }
        group[filled] = o;
        filled += 1;
        if filled == L::WIDTH {
            // SAFETY: every offset in `group` is below `status.len()`; the rest from the caller.
            let (b, p) = unsafe { beam_group::<L, DAMPED>(lo, &group, L::WIDTH, loads, status, input) };
            breaking += b;
            power += p;
            filled = 0;
        }
    }
    if filled > 0 {
        let last = group[filled - 1];
        group[filled..].fill(last);
        // SAFETY: as above.
        let (b, p) = unsafe { beam_group::<L, DAMPED>(lo, &group, filled, loads, status, input) };
        breaking += b;
        power += p;
    }
    (breaking, power)
}

/// Deformation, failure check and load of one lane group of beams (block offsets `group`, the
/// first `live` of them real); returns the beams that fail and the damping power of the others.
///
/// # Safety
/// Every offset in `group` is below `status.len()`, and the bounds of [`beam_block_lanes`] hold.
#[inline(always)]
unsafe fn beam_group<L: Lane, const DAMPED: bool>(
    lo: usize,
    group: &[usize; 4],
    live: usize,
    loads: &mut [BeamLoad],
    status: &mut [u8],
    input: BeamPassInput,
) -> (usize, f64) {
    let BeamPassInput { pos, rot, beams, bp, damping } = input;
    // SAFETY (every `get_unchecked` below): k[l] = lo + group[l] < lo + status.len(), inside every
    // per-beam array, and each end of beam k[l] is below the particle arrays' lengths (the
    // contract). Only the first `L::WIDTH` entries are read; the rest stay 0 (a constant the
    // compiler drops). Written out, not `std::array::from_fn` (only `#[inline]`; see `M3::gather`).
    let index = |l: usize| if l < L::WIDTH { lo + group[l] } else { 0 };
    let k: [usize; 4] = [index(0), index(1), index(2), index(3)];
    let at = |v: &[f64], l: usize| unsafe { *v.get_unchecked(k[l]) };
    let end_of =
        |l: usize| if l < L::WIDTH { unsafe { beams.ends.get_unchecked(k[l]) }.map(|e| e as usize) } else { [0; 2] };
    let ends: [[usize; 2]; 4] = [end_of(0), end_of(1), end_of(2), end_of(3)];
    let gather_end = |v: &[Vec3], side: usize| V3::<L>::gather(|l| unsafe { *v.get_unchecked(ends[l][side]) });
    let frame = |side: usize| M3::<L>::gather(|l| unsafe { *rot.get_unchecked(ends[l][side]) });
    let body = |v: &[[Vec3; 2]], side: usize| V3::<L>::gather(|l| unsafe { v.get_unchecked(k[l])[side] });
    let def = beam::deformation_lanes(
        &gather_end(pos, 0),
        &gather_end(pos, 1),
        &frame(0),
        &frame(1),
        &[body(&beams.axis_body, 0), body(&beams.axis_body, 1)],
        &[body(&beams.ref_body, 0), body(&beams.ref_body, 1)],
        L::from_fn(|l| at(&beams.rest_length, l)),
    );
    let terms = bp.failure.map(|rule| {
        beam::failure_terms_lanes(
            &def,
            L::from_fn(|l| at(&beams.strain_threshold, l)),
            L::from_fn(|l| at(&beams.bending_threshold, l)),
            &rule,
        )
    });
    let mut load = beam::load_lanes(&bp.section, &def);
    let mut power = L::splat(0.0);
    if DAMPED && let Some(d) = damping {
        let tau = |m: usize| L::from_fn(|l| unsafe { d.time_s.get_unchecked(k[l])[m] });
        let (vel, angvel) =
            ([gather_end(d.vel, 0), gather_end(d.vel, 1)], [gather_end(d.angvel, 0), gather_end(d.angvel, 1)]);
        let (damp, p) = beam::damping_load_lanes(
            &bp.section,
            &def,
            [&vel[0], &vel[1]],
            [&angvel[0], &angvel[1]],
            [tau(0), tau(1), tau(2)],
        );
        load = beam::BeamLoadLanes {
            force_j: load.force_j + damp.force_j,
            torque: [load.torque[0] + damp.torque[0], load.torque[1] + damp.torque[1]],
        };
        power = p;
    }
    let failing = terms.map_or(0, |t| t.fails_mask());
    let (mut breaking, mut dissipated) = (0, 0.0);
    for (l, &o) in group.iter().enumerate().take(live) {
        // SAFETY: o < status.len() == loads.len() (the contract).
        let (st, ld) = unsafe { (status.get_unchecked_mut(o), loads.get_unchecked_mut(o)) };
        if (failing >> l) & 1 == 1 {
            *st = BEAM_BREAKING;
            *ld = BeamLoad::default();
            breaking += 1;
        } else {
            *ld = load.lane(l);
            if DAMPED {
                dissipated += power.get(l);
            }
        }
    }
    (breaking, dissipated)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::engine::math::quat_from_rotation_vector;

    /// Verlet at Δt = 1 ns with only the given beam physics: the engine tests' plainest scene.
    fn verlet_physics(beams: Option<BeamPhysics>) -> Physics {
        Physics {
            time_step_s: 1e-9,
            scheme: Scheme::Verlet,
            gear_c0: GearC0::ThreeSixteenths,
            beams,
            pair_contact: None,
            plate: None,
            background_damping_per_s: None,
        }
    }

    /// The finiteness check names the first particle with a non-finite position, velocity or
    /// angular velocity, in whichever block it lies, and lets huge finite values pass.
    #[test]
    fn finiteness_check_finds_the_first_bad_particle() {
        let mut particles = Particles::default();
        for i in 0..5000 {
            particles.push(2.5e-4, 3000.0, Vec3::new(i as f64 * 1e-3, 0.0, 0.0), Vec3::zeros(), Vec3::zeros());
        }
        let physics = verlet_physics(None);
        let mut sim = Simulation::new(physics, particles, Beams::default(), Loads::default());
        sim.particles.vel[10].x = 1e300;
        sim.particles.angvel[4000].z = -1e300;
        assert!(sim.check_finite().is_ok());
        sim.particles.angvel[4321].y = f64::NAN;
        assert_eq!(sim.check_finite().map_err(|e| e.particle), Err(4321));
        sim.particles.pos[2100].z = f64::INFINITY;
        assert_eq!(sim.check_finite().map_err(|e| e.particle), Err(2100));
        sim.particles.vel[2099].x = f64::NEG_INFINITY;
        assert_eq!(sim.check_finite().map_err(|e| e.particle), Err(2099));
    }

    /// The beam pass reads without bounds checks only after checking, per block, what makes that
    /// sound: a beam end that is no particle (possible, since the state is public) stops it with
    /// a message naming the end, instead of reading out of bounds.
    #[test]
    #[should_panic(expected = "a beam end 7 is not one of the 2 particles")]
    fn beam_pass_refuses_an_end_outside_the_particles() {
        let mut particles = Particles::default();
        for i in 0..2 {
            particles.push(2.5e-4, 3000.0, Vec3::new(i as f64 * 5e-4, 0.0, 0.0), Vec3::zeros(), Vec3::zeros());
        }
        let mut beams = Beams::default();
        beams.push_unstressed(&particles, 0, 1, 0.02, 0.05);
        let bp = BeamPhysics { section: BeamSection::circular(5e-4, 6e9, 6e9, 6.0), failure: None, damping: None };
        let physics = verlet_physics(Some(bp));
        let mut sim = Simulation::new(physics, particles, beams, Loads::default());
        sim.beams.ends[0] = [0, 7];
        sim.beam_pass(&bp);
    }

    /// The vector beam pass gives, beam by beam, the bits of the scalar `beam::deformation`,
    /// `failure_terms` and `load`: on lanes that take the series and lanes redone with `atan2`
    /// (end rotations up to 0.2 rad, beyond the series' 0.05), on breaking beams, and in a last,
    /// partial group (203 beams, 41 of them already broken: 162 intact, two beams past the last full
    /// group).
    #[test]
    fn beam_pass_matches_the_scalar_kernel_bitwise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut particles = Particles::default();
        for _ in 0..60 {
            let x = Vec3::new(rng.random(), rng.random(), rng.random()) * 2e-3;
            particles.push(2.5e-4, 3000.0, x, Vec3::zeros(), Vec3::zeros());
        }
        let mut beams = Beams::default();
        while beams.len() < 203 {
            let (i, j) = (rng.random_range(0..60), rng.random_range(0..60));
            if i != j {
                // Every third beam bends far (0.5 rad) before it breaks, so that intact beams take
                // the atan2 path too.
                let theta_th = if beams.len() % 3 == 0 { 0.5 } else { rng.random_range(0.01..0.1) };
                beams.push_unstressed(&particles, i, j, rng.random_range(0.002..0.04), theta_th);
            }
        }
        for k in (0..203).step_by(5) {
            beams.intact[k] = false;
        }
        assert_eq!(beams.intact.iter().filter(|&&ok| ok).count() % 4, 2, "a partial last group");
        for i in 0..60 {
            particles.pos[i] += Vec3::new(rng.random(), rng.random(), rng.random()) * 1e-5;
            let angle = if i % 3 == 0 { 0.2 } else { 0.02 };
            let axis = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            particles.quat[i] = quat_from_rotation_vector(&(axis.normalize() * angle));
            particles.rot[i] = rotation_matrix(&particles.quat[i]);
        }
        let section = BeamSection::circular(5e-4, 6e9, 6e9, 6.0).with_shear_flexibility(1.0);
        let bp = BeamPhysics { section, failure: Some(FailureRule::AS_PRINTED), damping: None };
        let physics = verlet_physics(Some(bp));
        let intact = beams.intact.clone();
        // `new` evaluates the forces once and so breaks beams already; undo that.
        let mut sim = Simulation::new(physics, particles, beams, Loads::default());
        sim.beams.intact = intact;
        for (k, s) in sim.beam_status.iter_mut().enumerate() {
            *s = if sim.beams.intact[k] { BEAM_OK } else { BEAM_BROKEN };
        }
        sim.beam_load.fill(BeamLoad::default());
        let breaking = sim.beam_pass(&bp);
        let (p, b) = (&sim.particles, &sim.beams);
        let bits = |v: Vec3| [v.x, v.y, v.z].map(f64::to_bits);
        let (mut expected_breaking, mut exact_kept) = (0, 0);
        for k in 0..b.len() {
            let [i, j] = b.ends[k].map(|e| e as usize);
            let def = beam::deformation(
                &p.pos[i],
                &p.pos[j],
                &p.rot[i],
                &p.rot[j],
                &b.axis_body[k],
                &b.ref_body[k],
                b.rest_length[k],
            );
            let exact = def.theta_sq_rad2.iter().any(|&t2| t2 > 0.05f64.powi(2));
            let fails =
                beam::failure_terms(&def, b.strain_threshold[k], b.bending_threshold[k], &FailureRule::AS_PRINTED)
                    .fails();
            let got = &sim.beam_load[k];
            if !b.intact[k] {
                assert_eq!(sim.beam_status[k], BEAM_BROKEN);
                assert_eq!(bits(got.force_j), [0; 3], "beam {k} broken before");
            } else if fails {
                expected_breaking += 1;
                assert_eq!(sim.beam_status[k], BEAM_BREAKING, "beam {k}");
                assert_eq!(bits(got.force_j), [0; 3]);
            } else {
                assert_eq!(sim.beam_status[k], BEAM_OK, "beam {k}");
                exact_kept += exact as usize;
                let want = beam::load(&section, &def, b.rest_length[k]);
                assert_eq!(bits(got.force_j), bits(want.force_j), "force of beam {k}");
                assert_eq!(bits(got.torque[0]), bits(want.torque[0]), "torque i of beam {k}");
                assert_eq!(bits(got.torque[1]), bits(want.torque[1]), "torque j of beam {k}");
            }
        }
        assert_eq!(breaking, expected_breaking);
        // The cases above all occur.
        assert!(breaking > 0 && breaking < 150, "{breaking} breaking");
        assert!(exact_kept > 0, "no intact beam took the atan2 path");
    }
}
