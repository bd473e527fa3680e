//! Quasi-static uniaxial tension of a bar (model.md §7 "Calibration checks", §10.6): E, ν, the
//! failure strain and the strength.
//!
//! * **Loading.** The particles within `clamp_thickness_m` of either end along the bar axis (the
//!   longest extent) are `Loads.fixed`: the engine gives them zero force and torque, so both
//!   integrators move them at their initial velocity (Gear: the scaled derivatives r2..r5 stay
//!   zero; Verlet: zero kicks). Every particle starts with v = ε̇·(x − x_c) along the axis, the
//!   velocity field of uniform straining, so no shock is sent in; the clamps keep it. [C08]'s
//!   0.004 s⁻¹ is out of reach in DEM time; the rate is an option and must keep the loading time
//!   ε_f/ε̇ long against the axial transit L/c (≈ 7 µs for 16 mm).
//! * **Strain** of the middle section (`gauge_fraction` of the length, centred): the least-squares
//!   slope of the axial displacement against the reference axial position of its particles, so the
//!   clamps' end effects stay out. The lateral strains are the same slopes across, averaged over
//!   the two lateral axes.
//! * **Stress**: the axial force that the beams crossing the mid-plane carry, recomputed from the
//!   corrected state with the engine's beam law, over the cross-section of the middle section
//!   (sphere surfaces included, so a simple cubic lattice of spacing a has area n·a per side).
//!   The particles are split by their reference position, so the partition is fixed. Contacts
//!   across the plane are left out: spheres sharing an intact beam do not touch (model.md §11.7,
//!   the default), and in tension unbonded neighbours separate.
//! * **E**: least-squares slope of stress against strain over strains in
//!   [`window[0]`, `window[1]`] × the failure strain; **ν**: −slope of lateral against axial strain
//!   over the same window; **failure strain and strength** at the peak stress.

use std::time::Instant;

use crate::engine::beam;
use crate::engine::math::Vec3;
use crate::engine::simulation::{Simulation, beam_deformation_now};
use crate::engine::state::FailureMode;
use crate::scene::BuiltScene;
use crate::specimen::quality::sphere_ball_overlap_m3;

use super::CalibrateError;
use super::fit::{Line, line};

/// Options of the tension test; SI units.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TensionOptions {
    /// Engineering strain rate ε̇ imposed by the clamps \[1/s].
    pub strain_rate_per_s: f64,
    /// Depth of each clamped end along the axis, measured from the outermost centre \[m].
    pub clamp_thickness_m: f64,
    /// Length of the middle (gauge) section as a fraction of the bar's centre-to-centre length.
    pub gauge_fraction: f64,
    /// Strain window of the E and ν fits, as fractions of the failure strain.
    pub window_fraction_of_failure_strain: [f64; 2],
    /// Stop at this gauge strain if the bar has not failed.
    pub max_strain: f64,
    /// The bar has failed once the stress fell below this fraction of its peak.
    pub failure_drop_fraction: f64,
    /// Steps between two samples of the stress–strain curve.
    pub sample_interval_steps: u64,
}

impl Default for TensionOptions {
    fn default() -> Self {
        Self {
            strain_rate_per_s: 200.0,
            clamp_thickness_m: 1.0e-3,
            gauge_fraction: 0.5,
            window_fraction_of_failure_strain: [0.2, 0.6],
            max_strain: 0.05,
            failure_drop_fraction: 0.5,
            sample_interval_steps: 20,
        }
    }
}

impl TensionOptions {
    pub fn validate(&self) -> Result<(), CalibrateError> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(CalibrateError::invalid(field, v, "a finite number > 0"))
            }
        };
        positive("--strain-rate-per-s (tension.strain_rate_per_s)", self.strain_rate_per_s)?;
        positive("tension.clamp_thickness_m", self.clamp_thickness_m)?;
        positive("tension.max_strain", self.max_strain)?;
        let unit = |field: &str, v: f64| {
            if v > 0.0 && v < 1.0 { Ok(()) } else { Err(CalibrateError::invalid(field, v, "a number in (0, 1)")) }
        };
        unit("tension.gauge_fraction", self.gauge_fraction)?;
        unit("tension.failure_drop_fraction", self.failure_drop_fraction)?;
        let [w0, w1] = self.window_fraction_of_failure_strain;
        if !(w0 >= 0.0 && w0 < w1 && w1 <= 1.0) {
            return Err(CalibrateError::invalid(
                "tension.window_fraction_of_failure_strain",
                format!("[{w0}, {w1}]"),
                "0 ≤ lower < upper ≤ 1",
            ));
        }
        if self.sample_interval_steps == 0 {
            return Err(CalibrateError::invalid("tension.sample_interval_steps", 0, "an integer ≥ 1"));
        }
        Ok(())
    }
}

/// One point of the stress–strain curve.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct TensionSample {
    pub time_s: f64,
    pub axial_strain: f64,
    pub lateral_strain: f64,
    pub stress_pa: f64,
    pub broken_beams: usize,
}

/// What the tension test measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TensionMeasurement {
    /// The bar axis, the longest extent: 0, 1, 2 for x, y, z.
    pub axis_index: usize,
    /// Centre-to-centre length along the axis \[m].
    pub length_m: f64,
    /// Cross-section of the middle section, sphere surfaces included \[m²]. E and the stress
    /// curve use it (exact for a simple cubic lattice).
    pub area_m2: f64,
    /// The cross-section of a continuum bar with the same mass per length at the bar's own bulk
    /// density: V_spheres/(φ_bulk·(length + 2 r̄)) \[m²]. On a trimmed random packing the rough
    /// surface makes `area_m2` the larger (a sphere that sticks out sets the box); the ball's
    /// wave speed and contact time are dynamic checks at the bulk density, so this is the area
    /// that makes E comparable with them (docs/decisions.md "Calibration").
    pub mass_equivalent_area_m2: f64,
    /// Solid fraction of a probe sphere at the bar's centre (radius 0.8 × the smaller lateral
    /// half-width, spheres cut by it counted exactly).
    pub bulk_solid_fraction: f64,
    /// E with the stress over `mass_equivalent_area_m2`: `youngs_modulus_pa`·area/that \[Pa].
    pub youngs_modulus_mass_equivalent_pa: f64,
    pub clamped_particles: usize,
    pub gauge_particles: usize,
    pub mid_plane_beams: usize,
    pub youngs_modulus_pa: f64,
    /// Stress against strain over the window (slope E \[Pa]).
    #[serde(skip)]
    pub modulus_fit: Line,
    pub modulus_fit_intercept_pa: f64,
    pub modulus_fit_r_squared: f64,
    /// Samples in the window.
    pub fit_samples: usize,
    pub poisson_ratio: f64,
    /// Lateral against axial strain over the window (slope −ν).
    #[serde(skip)]
    pub poisson_fit: Line,
    pub poisson_fit_r_squared: f64,
    /// Axial strains over which E and ν were fitted.
    pub fit_strain_window: [f64; 2],
    pub failure_strain: f64,
    pub strength_pa: f64,
    /// Whether the stress fell below `failure_drop_fraction` × peak (else `max_strain` ended it).
    pub failed: bool,
    pub broken_beams: usize,
    /// Of those, the beams whose strain term of the criterion (model.md §3) was the larger; the
    /// rest broke mainly by bending.
    pub broken_by_strain: usize,
    pub steps: u64,
    pub simulated_time_s: f64,
    pub wall_time_s: f64,
    pub curve: Vec<TensionSample>,
}

/// Fixed geometry of the measurement.
struct Gauge {
    axis: usize,
    lateral: [usize; 2],
    centre: Vec3,
    /// Gauge particles and their reference positions.
    members: Vec<(usize, Vec3)>,
    /// Mid-plane beams, with +1 if end j is on the far side, −1 if end i is.
    crossing: Vec<(usize, f64)>,
    area_m2: f64,
}

impl Gauge {
    /// Least-squares slope of displacement against reference position along `a`.
    fn strain(&self, sim: &Simulation, a: usize) -> f64 {
        let p = &sim.particles;
        line(self.members.iter().map(|(i, x0)| (x0[a] - self.centre[a], p.pos[*i][a] - x0[a]))).map_or(0.0, |l| l.slope)
    }

    /// Axial stress from the mid-plane beams, tension positive \[Pa].
    fn stress(&self, sim: &Simulation) -> f64 {
        let (p, b) = (&sim.particles, &sim.beams);
        let Some(bp) = sim.physics.beams else {
            return 0.0;
        };
        let mut force = 0.0;
        for &(k, side) in &self.crossing {
            if !b.intact[k] {
                continue;
            }
            let def = beam_deformation_now(p, b, k);
            // Force on the far part from the near part: pulled back (negative) in tension.
            force += side * beam::load(&bp.section, &def, b.rest_length[k]).force_j[self.axis];
        }
        -force / self.area_m2
    }

    fn sample(&self, sim: &Simulation, broken_beams: usize) -> TensionSample {
        TensionSample {
            time_s: sim.time_s,
            axial_strain: self.strain(sim, self.axis),
            lateral_strain: 0.5 * (self.strain(sim, self.lateral[0]) + self.strain(sim, self.lateral[1])),
            stress_pa: self.stress(sim),
            broken_beams,
        }
    }
}

/// The bulk solid fraction at the bar's centre and the cross-section of a continuum bar with the
/// bar's mass per length at that density. The length gets one mean diameter for the two end
/// faces, so that a simple cubic lattice of n spheres along the axis has length n·a.
fn mass_equivalent_area(pos: &[Vec3], radius: &[f64], centre: Vec3, axis: usize) -> (f64, f64) {
    let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
    for (x, &r) in pos.iter().zip(radius) {
        lo = lo.inf(&x.add_scalar(-r));
        hi = hi.sup(&x.add_scalar(r));
    }
    let half_width = (0..3).filter(|&a| a != axis).map(|a| 0.5 * (hi[a] - lo[a])).fold(f64::INFINITY, f64::min);
    let probe_r = 0.8 * half_width;
    let ball = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let solid: f64 =
        pos.iter().zip(radius).map(|(x, &r)| sphere_ball_overlap_m3(r, probe_r, (x - centre).norm())).sum();
    let phi = solid / ball(probe_r);
    let volume: f64 = radius.iter().map(|&r| ball(r)).sum();
    let mean_r = radius.iter().sum::<f64>() / radius.len() as f64;
    let (c_lo, c_hi) =
        pos.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x[axis]), b.max(x[axis])));
    (phi, volume / (phi * (c_hi - c_lo + 2.0 * mean_r)))
}

/// Runs the tension test on a built bar (its particles at rest; the plate should be off).
pub fn run(
    built: BuiltScene,
    o: &TensionOptions,
    bar: &indicatif::ProgressBar,
) -> Result<TensionMeasurement, CalibrateError> {
    o.validate()?;
    let BuiltScene { physics, mut particles, beams, mut loads, .. } = built;
    let n = particles.len();
    let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
    for x in &particles.pos {
        lo = lo.inf(x);
        hi = hi.sup(x);
    }
    let extent = hi - lo;
    let axis = (0..3).max_by(|&a, &b| extent[a].total_cmp(&extent[b]).then(b.cmp(&a))).unwrap_or(0);
    let lateral = [(axis + 1) % 3, (axis + 2) % 3];
    let length_m = extent[axis];
    if length_m.is_nan() || length_m <= 2.0 * o.clamp_thickness_m {
        return Err(CalibrateError::invalid(
            "tension.clamp_thickness_m",
            o.clamp_thickness_m,
            format!("less than half the bar's centre-to-centre length {length_m:e} m"),
        ));
    }
    let centre = 0.5 * (lo + hi);
    let mut clamped = Vec::new();
    let mut members = Vec::new();
    let (mut slo, mut shi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for i in 0..n {
        let x = particles.pos[i];
        let s = x[axis] - centre[axis];
        if s.abs() >= 0.5 * length_m - o.clamp_thickness_m {
            clamped.push(i as u32);
        }
        if s.abs() <= 0.5 * o.gauge_fraction * length_m {
            members.push((i, x));
            for (k, &a) in lateral.iter().enumerate() {
                slo[k] = slo[k].min(x[a] - particles.radius[i]);
                shi[k] = shi[k].max(x[a] + particles.radius[i]);
            }
        }
        let mut v = Vec3::zeros();
        v[axis] = o.strain_rate_per_s * s;
        particles.vel[i] = v;
        particles.angvel[i] = Vec3::zeros();
    }
    if members.len() < 2 {
        return Err(CalibrateError::Measurement(format!(
            "the middle section (gauge_fraction {}) holds {} particles; at least 2 are needed",
            o.gauge_fraction,
            members.len()
        )));
    }
    let area_m2 = (shi[0] - slo[0]) * (shi[1] - slo[1]);
    let (bulk_solid_fraction, mass_equivalent_area_m2) =
        mass_equivalent_area(&particles.pos, &particles.radius, centre, axis);
    let far = |i: u32| particles.pos[i as usize][axis] >= centre[axis];
    let crossing: Vec<(usize, f64)> = beams
        .ends
        .iter()
        .enumerate()
        .filter_map(|(k, &[i, j])| match (far(i), far(j)) {
            (false, true) => Some((k, 1.0)),
            (true, false) => Some((k, -1.0)),
            _ => None,
        })
        .collect();
    if crossing.is_empty() {
        return Err(CalibrateError::Measurement("no beam crosses the bar's mid-plane".into()));
    }
    let gauge = Gauge { axis, lateral, centre, members, crossing, area_m2 };
    loads.fixed = clamped;
    let clamped_particles = loads.fixed.len();
    let wall = Instant::now();
    let mut sim = Simulation::new(physics, particles, beams, loads);
    let dt = physics.time_step_s;
    let max_steps = (1.2 * o.max_strain / o.strain_rate_per_s / dt).ceil() as u64;
    bar.set_length(max_steps);
    let mut curve = vec![gauge.sample(&sim, 0)];
    let (mut peak, mut broken, mut by_strain, mut failed) = (0usize, 0usize, 0usize, false);
    while sim.step < max_steps {
        sim.step().map_err(CalibrateError::NonFinite)?;
        broken += sim.failures.len();
        by_strain += sim.failures.iter().filter(|f| f.mode == FailureMode::Strain).count();
        if !sim.step.is_multiple_of(o.sample_interval_steps) {
            continue;
        }
        let s = gauge.sample(&sim, broken);
        curve.push(s);
        if s.stress_pa > curve[peak].stress_pa {
            peak = curve.len() - 1;
        }
        bar.set_position(sim.step);
        bar.set_message(format!("tension: strain {:.4}, stress {:.1} MPa", s.axial_strain, s.stress_pa * 1e-6));
        if s.stress_pa < o.failure_drop_fraction * curve[peak].stress_pa && broken > 0 {
            failed = true;
            break;
        }
        if s.axial_strain >= o.max_strain {
            break;
        }
    }
    let top = curve[peak];
    let [w0, w1] = o.window_fraction_of_failure_strain.map(|f| f * top.axial_strain);
    let window: Vec<TensionSample> =
        curve[..=peak].iter().copied().filter(|s| s.axial_strain >= w0 && s.axial_strain <= w1).collect();
    let too_few = || {
        CalibrateError::Measurement(format!(
            "only {} samples in the strain window [{w0:.3e}, {w1:.3e}]; lower sample_interval_steps or strain_rate_per_s",
            window.len()
        ))
    };
    if window.len() < 3 {
        return Err(too_few());
    }
    let modulus_fit = line(window.iter().map(|s| (s.axial_strain, s.stress_pa))).ok_or_else(too_few)?;
    let poisson_fit = line(window.iter().map(|s| (s.axial_strain, s.lateral_strain))).ok_or_else(too_few)?;
    Ok(TensionMeasurement {
        axis_index: axis,
        modulus_fit_intercept_pa: modulus_fit.intercept,
        modulus_fit_r_squared: modulus_fit.r_squared,
        fit_samples: modulus_fit.points,
        poisson_fit_r_squared: poisson_fit.r_squared,
        length_m,
        area_m2,
        mass_equivalent_area_m2,
        bulk_solid_fraction,
        youngs_modulus_mass_equivalent_pa: modulus_fit.slope * area_m2 / mass_equivalent_area_m2,
        clamped_particles,
        gauge_particles: gauge.members.len(),
        mid_plane_beams: gauge.crossing.len(),
        youngs_modulus_pa: modulus_fit.slope,
        modulus_fit,
        poisson_ratio: -poisson_fit.slope,
        poisson_fit,
        fit_strain_window: [w0, w1],
        failure_strain: top.axial_strain,
        strength_pa: top.stress_pa,
        failed,
        broken_beams: broken,
        broken_by_strain: by_strain,
        steps: sim.step,
        simulated_time_s: sim.time_s,
        wall_time_s: wall.elapsed().as_secs_f64(),
        curve,
    })
}
