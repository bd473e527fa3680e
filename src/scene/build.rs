//! From a validated scene to the engine's initial state and physics.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::validate::{SceneError, SceneErrors, validate};
use super::{DampingSpec, HertzPrefactor, Scene, TargetKind};
use crate::engine::beam::{BeamSection, weibull_threshold};
use crate::engine::contact::{ContactLaw, Friction, NormalDamping};
use crate::engine::guards::critical_time_step;
use crate::engine::layout::{FileOrder, morton_order};
use crate::engine::math::Vec3;
use crate::engine::simulation::{BeamPhysics, Loads, PairContactPhysics, Physics, PlatePhysics};
use crate::engine::state::{Beams, Particles};
use crate::engine::target::PlateMotion;

/// A scene turned into what the engine runs.
pub struct BuiltScene {
    pub physics: Physics,
    pub particles: Particles,
    pub beams: Beams,
    pub loads: Loads,
    /// The critical time step of this state under the scene's integrator \[s].
    pub critical_time_step_s: f64,
    /// The verified content hash of the specimen, for a specimen source (`specimen::file`).
    pub specimen_hash: Option<u64>,
    /// For a specimen source without explicit spheres: the engine holds particles and beams in
    /// Morton order (`engine::layout`), and this maps them back to the file's order.
    pub file_order: Option<std::sync::Arc<FileOrder>>,
}

/// Sites of a simple cubic lattice inside a ball of diameter D, centred at the origin, and the
/// nearest-neighbour pairs between them.
fn lattice_ball(diameter_m: f64, spacing_m: f64) -> (Vec<Vec3>, Vec<[usize; 2]>) {
    let r_particle = 0.5 * spacing_m;
    let reach = 0.5 * diameter_m - r_particle;
    let n = (reach / spacing_m).floor() as i64;
    let side = (2 * n + 1) as usize;
    let mut index = vec![usize::MAX; side * side * side];
    let mut sites = Vec::new();
    let key = |a: i64, b: i64, c: i64| (((a + n) as usize * side) + (b + n) as usize) * side + (c + n) as usize;
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let p = Vec3::new(a as f64, b as f64, c as f64) * spacing_m;
                if p.norm() <= reach + 1e-12 * spacing_m {
                    index[key(a, b, c)] = sites.len();
                    sites.push(p);
                }
            }
        }
    }
    let mut pairs = Vec::new();
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let i = index[key(a, b, c)];
                if i == usize::MAX {
                    continue;
                }
                for (da, db, dc) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                    let (a2, b2, c2) = (a + da, b + db, c + dc);
                    if a2 > n || b2 > n || c2 > n {
                        continue;
                    }
                    let j = index[key(a2, b2, c2)];
                    if j != usize::MAX {
                        pairs.push([i, j]);
                    }
                }
            }
        }
    }
    (sites, pairs)
}

/// Mixed into the scene seed for the specimen's random rotation (an arbitrary odd constant, the
/// 64-bit golden ratio).
const ROTATION_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// Assembles and checks a scene: range checks, then the state (the specimen and its hash, the
/// beams, the overlaps at t = 0), then the critical time step. Every problem found is reported,
/// each with the file and line of its field when the scene was read from text.
pub fn build(scene: &Scene) -> Result<BuiltScene, SceneErrors> {
    build_unlocated(scene).map_err(|e| e.locate(scene.source.as_ref()))
}

/// Whether a range error leaves the particles themselves undefined (then no state is built and
/// only the range errors are reported). A bad gap or plate height misplaces the bulk sample: an
/// overlap found then would blame a key the user never set.
fn blocks_the_state(e: &SceneError) -> bool {
    e.field == "particles"
        || e.field.starts_with("particles.sphere")
        || e.field.starts_with("particles.lattice_ball")
        || e.field == "particles.random_rotation"
        || e.field == "particles.gap_m"
        || e.field == "target.height_m"
}

/// A bulk source of particles and beams: spheres (radius \[m], centre), the bonded pairs, and the
/// strain and bending thresholds stored with them, if any.
type BulkSource = (Vec<(f64, Vec3)>, Vec<[usize; 2]>, Option<(Vec<f64>, Vec<f64>)>);

fn build_unlocated(scene: &Scene) -> Result<BuiltScene, SceneErrors> {
    let mut errors = validate(scene).err().map_or_else(Vec::new, |e| e.0);
    if errors.iter().any(blocks_the_state) {
        return Err(SceneErrors(errors));
    }
    let m = &scene.material;
    let mut particles = Particles::default();
    // A bulk source: spheres (radius, centre), bonded pairs, and thresholds stored with them.
    let mut specimen_hash = None;
    let mut spatial_order = None;
    let mut bulk: Option<BulkSource> = None;
    if let Some(lb) = &scene.particles.lattice_ball {
        let (sites, pairs) = lattice_ball(lb.diameter_m, lb.spacing_m);
        bulk = Some((sites.into_iter().map(|s| (0.5 * lb.spacing_m, s)).collect(), pairs, None));
    }
    if let Some(dir) = &scene.particles.specimen {
        let path = scene.base_dir.join(dir);
        let file = match crate::specimen::file::read_specimen(&path) {
            Ok(f) => f,
            Err(e) => {
                errors.push(SceneError::new(
                    "particles.specimen",
                    path.display().to_string(),
                    format!("a readable specimen ({e})"),
                ));
                return Err(SceneErrors(errors));
            }
        };
        if let Some(expected) = &scene.particles.specimen_hash {
            let found = crate::specimen::file::hash_string(file.content_hash);
            if crate::specimen::file::parse_hash(expected).is_some_and(|h| h != file.content_hash) {
                errors.push(SceneError::new(
                    "particles.specimen_hash",
                    expected.clone(),
                    format!(
                        "the content hash of the specimen {} ({found}): the files are another specimen",
                        path.display()
                    ),
                ));
            }
        }
        specimen_hash = Some(file.content_hash);
        let mut s = file.specimen;
        // From the file's positions, before any rotation: one order for every realization.
        if scene.particles.sphere.is_empty() {
            spatial_order = Some(morton_order(&s.pos_m.iter().map(|&x| Vec3::from(x)).collect::<Vec<_>>()));
        }
        if scene.particles.random_rotation {
            // Its own stream, so that the rotation and the thresholds (drawn from `seed` below)
            // are independent draws of one realization.
            s = crate::specimen::transform::rotate_random(&s, scene.seed ^ ROTATION_STREAM).0;
        }
        let spheres = s.radius_m.iter().zip(&s.pos_m).map(|(&r, &x)| (r, Vec3::from(x))).collect();
        let pairs = s.beams.iter().map(|&[i, j]| [i as usize, j as usize]).collect();
        bulk = Some((spheres, pairs, s.strain_threshold.zip(s.bending_threshold_rad)));
    }
    let mut bonded_pairs = Vec::new();
    let mut stored_thresholds = None;
    if let Some((spheres, pairs, thresholds)) = bulk {
        // Rest the lowest sphere `gap_m` above the plate and send the whole sample down at v.
        let lowest = spheres.iter().map(|(r, x)| x.z - r).fold(f64::INFINITY, f64::min);
        let lift = Vec3::new(0.0, 0.0, scene.target.height_m + scene.particles.gap_m - lowest);
        let v = Vec3::new(0.0, 0.0, -scene.particles.impact_velocity_m_per_s);
        for (r, x) in spheres {
            particles.push(r, m.particle_density_kg_per_m3, x + lift, v, Vec3::zeros());
        }
        bonded_pairs = pairs;
        stored_thresholds = thresholds;
    }
    let mut loads = Loads::default();
    for s in &scene.particles.sphere {
        let index = particles.len() as u32;
        if s.fixed {
            loads.fixed.push(index);
        }
        if s.force_n != [0.0; 3] || s.torque_n_m != [0.0; 3] {
            loads.external.push((index, s.force_n.into(), s.torque_n_m.into()));
        }
        particles.push(
            s.radius_m,
            m.particle_density_kg_per_m3,
            s.position_m.into(),
            s.velocity_m_per_s.into(),
            s.angular_velocity_rad_per_s.into(),
        );
    }
    if particles.is_empty() {
        errors.push(SceneError::new("particles", "no particles", "at least one particle"));
        return Err(SceneErrors(errors));
    }
    errors.extend(overlap_errors(&particles, scene.particles.max_initial_overlap_fraction));

    let f = &scene.failure;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    // U in (0, 1]: 1 − U' with U' in [0, 1).
    let mut draw = |scale: f64| weibull_threshold(scale, f.weibull_shape, 1.0 - rng.random::<f64>());
    let breakable = scene.interactions.beam_failure;
    let mut beams = Beams::default();
    let n_bulk = bonded_pairs.len();
    let all_pairs: Vec<[u32; 2]> = bonded_pairs
        .iter()
        .map(|&[i, j]| [i as u32, j as u32])
        .chain(scene.beams.beam.iter().map(|b| [b.i, b.j]))
        .collect();
    let bulk_field = if scene.particles.specimen.is_some() { "particles.specimen" } else { "particles.lattice_ball" };
    let mut bad_beam = vec![false; all_pairs.len()];
    for p in crate::specimen::check::beam_problems(particles.len(), &all_pairs) {
        use crate::specimen::check::BeamProblem;
        let k = p.beam();
        bad_beam[k] = true;
        let (value, allowed) = p.value_and_allowed();
        // `validate` already reported the problems of the [[beams.beam]] list on its own; what
        // is left is a bulk source's beam, an explicit beam repeating a bulk one, and an explicit
        // index past the bulk particles.
        let reported = match p {
            _ if k < n_bulk => false,
            BeamProblem::Repeat { first, .. } => first >= n_bulk,
            BeamProblem::MissingParticle { .. } => {
                n_bulk == 0 && scene.particles.lattice_ball.is_none() && scene.particles.specimen.is_none()
            }
            BeamProblem::SelfLoop { .. } => true,
        };
        if !reported {
            let field =
                if k < n_bulk { format!("{bulk_field} beams[{k}]") } else { format!("beams.beam[{}]", k - n_bulk) };
            errors.push(SceneError::new(field, value, allowed));
        }
    }
    let explicit =
        scene.beams.beam.iter().map(|b| ([b.i as usize, b.j as usize], b.strain_threshold, b.bending_threshold_rad));
    let bulk_pairs = bonded_pairs.into_iter().enumerate().map(|(k, p)| match &stored_thresholds {
        Some((eps, theta)) => (p, Some(eps[k]), Some(theta[k])),
        None => (p, None, None),
    });
    for (k, ([i, j], eps, theta)) in bulk_pairs.chain(explicit).enumerate() {
        if bad_beam[k] {
            continue;
        }
        // Draw both thresholds for every beam, so that the sequence does not depend on which
        // thresholds a scene fixes.
        let (eps_draw, theta_draw) = (draw(f.strain_scale), draw(f.bending_scale_rad));
        let (eps, theta) = if breakable {
            (eps.unwrap_or(eps_draw), theta.unwrap_or(theta_draw))
        } else {
            (f64::INFINITY, f64::INFINITY)
        };
        beams.push_unstressed(&particles, i, j, eps, theta);
    }
    if !errors.is_empty() {
        return Err(SceneErrors(errors));
    }
    let file_order =
        spatial_order.map(|order| std::sync::Arc::new(FileOrder::apply(order, &mut particles, &mut beams, &mut loads)));

    let physics = physics_of(scene);
    let critical = critical_time_step(&physics, &particles, &beams);
    if scene.integrator.time_step_s > critical {
        return Err(SceneErrors::single(SceneError::new(
            "integrator.time_step_s",
            format!("{:e}", scene.integrator.time_step_s),
            format!(
                "at most the critical time step {critical:.4e} s of this scene under {:?}",
                scene.integrator.scheme
            ),
        )));
    }
    Ok(BuiltScene { physics, particles, beams, loads, critical_time_step_s: critical, specimen_hash, file_order })
}

/// The engine's physics switches and constants for a scene.
pub fn physics_of(scene: &Scene) -> Physics {
    let m = &scene.material;
    let it = &scene.interactions;
    let ct = &scene.contact;
    let damping = if !it.damping {
        NormalDamping::Off
    } else {
        match ct.damping {
            DampingSpec::Rate { gamma_n_per_s } => NormalDamping::Rate { gamma_n_per_s },
            DampingSpec::Ratio { ratio } => NormalDamping::Ratio { ratio },
        }
    };
    let nu_p = m.particle_poisson_ratio;
    let pair_modulus = match m.hertz_prefactor {
        HertzPrefactor::AsPrinted => m.particle_youngs_modulus_pa / (1.0 - nu_p * nu_p),
        HertzPrefactor::Standard => m.particle_youngs_modulus_pa / (2.0 * (1.0 - nu_p * nu_p)),
    };
    let friction =
        it.friction.then_some(Friction { gamma_t_per_s: ct.gamma_t_per_s, coefficient: ct.friction_coefficient });
    let t = &scene.target;
    let plate = (it.plate_contact && t.kind != TargetKind::None).then(|| {
        let motion = match t.kind {
            TargetKind::Vibrating => PlateMotion::Vibrating {
                height_m: t.height_m,
                amplitude_m: t.amplitude_m,
                period_s: t.period_s,
                phase_rad: t.phase_rad,
            },
            _ => PlateMotion::Static { height_m: t.height_m },
        };
        // 1/E* = (1−ν_p²)/E_p + (1−ν_w²)/E_w (model.md §4.1); the plate is frictionless.
        let modulus = 1.0
            / ((1.0 - nu_p * nu_p) / m.particle_youngs_modulus_pa
                + (1.0 - t.poisson_ratio.powi(2)) / t.youngs_modulus_pa);
        PlatePhysics { motion, law: ContactLaw { effective_modulus_pa: modulus, damping, friction: None } }
    });
    Physics {
        time_step_s: scene.integrator.time_step_s,
        scheme: scene.integrator.scheme,
        gear_c0: scene.integrator.gear_c0,
        beams: it.beams.then(|| BeamPhysics {
            section: BeamSection::circular(
                m.beam_diameter_m,
                m.beam_youngs_modulus_pa,
                m.beam_shear_modulus_pa,
                m.beam_shear_prefactor,
            )
            .with_shear_flexibility(m.beam_shear_flexibility),
            failure: it.beam_failure.then(|| scene.failure.rule()),
            damping: m.beam_damping(),
        }),
        pair_contact: it.particle_contact.then_some(PairContactPhysics {
            law: ContactLaw { effective_modulus_pa: pair_modulus, damping, friction },
            skin_m: ct.skin_m,
            between_bonded: ct.between_bonded,
        }),
        plate,
        background_damping_per_s: (it.background_damping_per_s > 0.0).then_some(it.background_damping_per_s),
    }
}

/// Pairs of spheres that overlap by more than `max_fraction` of the smaller radius at t = 0, as
/// one error naming the first pairs (by index) and counting the rest. Candidate pairs come from the
/// engine's cell list with a skin of a thousandth of the smallest radius (pairs that touch or
/// nearly do), so the check is O(N) and takes milliseconds for a paper-size specimen.
fn overlap_errors(particles: &Particles, max_fraction: f64) -> Option<SceneError> {
    use crate::specimen::check::LISTED;
    let r_min = particles.radius.iter().copied().fold(f64::INFINITY, f64::min);
    if particles.len() < 2 || !(r_min.is_finite() && r_min > 0.0) {
        return None;
    }
    let mut list = crate::engine::neighbors::NeighborList::new(particles.len(), 1e-3 * r_min);
    list.rebuild(&particles.pos, &particles.radius);
    let mut deep = Vec::new();
    for &[i, j] in &list.pairs {
        let (i, j) = (i as usize, j as usize);
        let (ri, rj) = (particles.radius[i], particles.radius[j]);
        let overlap = ri + rj - (particles.pos[i] - particles.pos[j]).norm();
        let fraction = overlap / ri.min(rj);
        if fraction > max_fraction {
            deep.push((i, j, fraction));
        }
    }
    if deep.is_empty() {
        return None;
    }
    let worst = deep.iter().map(|d| d.2).fold(0.0, f64::max);
    let mut listed: Vec<String> =
        deep.iter().take(LISTED).map(|(i, j, f)| format!("({i}, {j}) by {f:.4} R_min")).collect();
    if deep.len() > LISTED {
        listed.push(format!("and {} more", deep.len() - LISTED));
    }
    Some(SceneError::new(
        "particles.max_initial_overlap_fraction",
        format!(
            "{} exceeded by {} pair(s) at t = 0 (deepest {worst:.4} R_min): {}",
            super::fmt_number(max_fraction),
            deep.len(),
            listed.join(", ")
        ),
        "no pair of spheres overlapping by more than this fraction of the smaller radius R_min \
         (move the spheres apart, or raise the fraction if the overlap is meant)",
    ))
}
