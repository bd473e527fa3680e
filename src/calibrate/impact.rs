//! The impact checks of model.md §9–§10: the unbreakable ball hitting a static plate, the
//! duration of its plate contact (§10.3; target 31.4 µs [C08], ≈ 31 µs at 145 m/s [SEED]) and the
//! speed of the compression front along the impact axis (§10.4; target 2210 ± 100 m/s).
//!
//! Both are read from one run. The trackers only observe the simulation after each step, so the
//! tests drive them on analytic systems (one sphere on the plate, a straight beam chain).

use crate::engine::simulation::Simulation;

use super::fit::{Line, line};

/// 2√π·Γ(7/5)/Γ(9/10): the Hertz contact time t_c = HERTZ_TIME_FACTOR·δ_max/v (tests/hertz.rs
/// derives it and checks it by quadrature).
pub const HERTZ_TIME_FACTOR: f64 = 2.943_275_184;

/// Duration of an undamped Hertz impact, F = (4/3)·E*·√R·ξ^{3/2}, of a mass `mass_kg` at
/// `speed_m_per_s` (model.md §10.3): t_c = 2.943·δ_max/v with δ_max = (5 m v²/(4k))^{2/5},
/// i.e. 2.868·(m²/(R E*² v))^{1/5} \[s].
pub fn hertz_contact_time_s(mass_kg: f64, radius_m: f64, effective_modulus_pa: f64, speed_m_per_s: f64) -> f64 {
    let k = 4.0 / 3.0 * effective_modulus_pa * radius_m.sqrt();
    let delta = (5.0 * mass_kg * speed_m_per_s * speed_m_per_s / (4.0 * k)).powf(0.4);
    HERTZ_TIME_FACTOR * delta / speed_m_per_s
}

/// What the plate contact looked like.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ContactMeasurement {
    /// From the first to the last force evaluation with a non-zero plate force \[s].
    pub contact_time_s: f64,
    pub first_contact_s: f64,
    pub last_contact_s: f64,
    /// Time with a non-zero plate force inside that span \[s]; below `contact_time_s` only if the
    /// sample lost contact and touched again (chatter).
    pub touching_time_s: f64,
    pub peak_force_n: f64,
    pub max_overlap_m: f64,
}

/// Follows the plate force of the engine's `PlateRecord` after each step.
#[derive(Clone, Debug, Default)]
pub struct ContactTracker {
    first_s: Option<f64>,
    last_s: Option<f64>,
    touching_steps: u64,
}

impl ContactTracker {
    pub fn observe(&mut self, sim: &Simulation) {
        if sim.plate.force_n > 0.0 {
            self.first_s.get_or_insert(sim.time_s);
            self.last_s = Some(sim.time_s);
            self.touching_steps += 1;
        }
    }

    /// True once the contact began and no force has acted for `release_s`.
    pub fn ended(&self, time_s: f64, release_s: f64) -> bool {
        self.last_s.is_some_and(|last| time_s - last >= release_s)
    }

    /// `None` if the sample never touched the plate.
    pub fn result(&self, sim: &Simulation) -> Option<ContactMeasurement> {
        let (first, last) = (self.first_s?, self.last_s?);
        Some(ContactMeasurement {
            contact_time_s: last - first,
            first_contact_s: first,
            last_contact_s: last,
            touching_time_s: self.touching_steps.saturating_sub(1) as f64 * sim.physics.time_step_s,
            peak_force_n: sim.plate.peak_force_n,
            max_overlap_m: sim.plate.max_overlap_m,
        })
    }
}

/// A group of particles at one height along the axis, whose mean axial velocity shows the front.
#[derive(Clone, Debug)]
struct Station {
    height_m: f64,
    members: Vec<u32>,
    start_velocity_m_per_s: f64,
    last_change_m_per_s: f64,
    arrival_s: Option<f64>,
}

/// Arrival of the front at one station.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Arrival {
    pub height_m: f64,
    pub particles: usize,
    /// NaN if the front never reached the station.
    pub arrival_s: f64,
}

/// The front's arrivals and the speed fitted to them.
#[derive(Clone, Debug, serde::Serialize)]
pub struct WaveMeasurement {
    /// The arrival criterion: |Δv_z| of a station's mean velocity ≥ this \[m/s].
    pub threshold_m_per_s: f64,
    pub arrivals: Vec<Arrival>,
    /// Stations with height in this range enter the fit \[m].
    pub fit_heights_m: [f64; 2],
    /// Height against arrival time: the slope is the speed \[m/s].
    #[serde(skip)]
    pub fit: Line,
    pub speed_m_per_s: f64,
    pub fit_intercept_m: f64,
    pub fit_r_squared: f64,
    pub fit_stations: usize,
}

/// Detects the arrival of a velocity front at stations along z: a station's front arrives when the
/// change of its particles' mean z velocity since the start first reaches `threshold_m_per_s`,
/// the time interpolated linearly between the two steps around the crossing. Before the front, a
/// rigidly moving sample has exactly its start velocity, so a small threshold is not noise.
#[derive(Clone, Debug)]
pub struct FrontTracker {
    stations: Vec<Station>,
    threshold_m_per_s: f64,
    last_time_s: f64,
}

impl FrontTracker {
    /// `stations`: (height \[m], particle indices) of each station, in any order; empty stations
    /// are dropped.
    pub fn new(sim: &Simulation, stations: Vec<(f64, Vec<u32>)>, threshold_m_per_s: f64) -> Self {
        let stations = stations
            .into_iter()
            .filter(|(_, m)| !m.is_empty())
            .map(|(height_m, members)| {
                let v = mean_vz(sim, &members);
                Station { height_m, members, start_velocity_m_per_s: v, last_change_m_per_s: 0.0, arrival_s: None }
            })
            .collect();
        Self { stations, threshold_m_per_s, last_time_s: sim.time_s }
    }

    pub fn observe(&mut self, sim: &Simulation) {
        let (t0, t1) = (self.last_time_s, sim.time_s);
        for s in self.stations.iter_mut().filter(|s| s.arrival_s.is_none()) {
            let change = (mean_vz(sim, &s.members) - s.start_velocity_m_per_s).abs();
            if change >= self.threshold_m_per_s {
                let f = (self.threshold_m_per_s - s.last_change_m_per_s) / (change - s.last_change_m_per_s);
                s.arrival_s = Some(t0 + f * (t1 - t0));
            }
            s.last_change_m_per_s = change;
        }
        self.last_time_s = t1;
    }

    pub fn all_arrived(&self) -> bool {
        self.stations.iter().all(|s| s.arrival_s.is_some())
    }

    /// Fits height against arrival time over the stations with height in `fit_heights_m`.
    /// `None` if fewer than three of them saw the front.
    pub fn result(&self, fit_heights_m: [f64; 2]) -> Option<WaveMeasurement> {
        let used: Vec<(f64, f64)> = self
            .stations
            .iter()
            .filter(|s| s.height_m >= fit_heights_m[0] && s.height_m <= fit_heights_m[1])
            .filter_map(|s| s.arrival_s.map(|t| (t, s.height_m)))
            .collect();
        if used.len() < 3 {
            return None;
        }
        let fit = line(used.iter().copied())?;
        let mut arrivals: Vec<Arrival> = self
            .stations
            .iter()
            .map(|s| Arrival {
                height_m: s.height_m,
                particles: s.members.len(),
                arrival_s: s.arrival_s.unwrap_or(f64::NAN),
            })
            .collect();
        arrivals.sort_by(|a, b| a.height_m.total_cmp(&b.height_m));
        Some(WaveMeasurement {
            threshold_m_per_s: self.threshold_m_per_s,
            arrivals,
            fit_heights_m,
            speed_m_per_s: fit.slope,
            fit_intercept_m: fit.intercept,
            fit_r_squared: fit.r_squared,
            fit_stations: fit.points,
            fit,
        })
    }
}

fn mean_vz(sim: &Simulation, members: &[u32]) -> f64 {
    members.iter().map(|&i| sim.particles.vel[i as usize].z).sum::<f64>() / members.len() as f64
}

/// Stations along the vertical axis through the sample's centre: particles within `axis_radius_m`
/// of the axis, binned by the height of their centre above the sample's lowest point in bins of
/// `bin_height_m`; each station's height is its bin centre.
pub fn axis_stations(sim: &Simulation, axis_radius_m: f64, bin_height_m: f64) -> Vec<(f64, Vec<u32>)> {
    stations_of(&sim.particles, axis_radius_m, bin_height_m)
}

/// [`axis_stations`] of particles at rest.
fn stations_of(p: &crate::engine::state::Particles, axis_radius_m: f64, bin_height_m: f64) -> Vec<(f64, Vec<u32>)> {
    let n = p.len() as f64;
    let (cx, cy) = (p.pos.iter().map(|x| x.x).sum::<f64>() / n, p.pos.iter().map(|x| x.y).sum::<f64>() / n);
    let bottom = (0..p.len()).map(|i| p.pos[i].z - p.radius[i]).fold(f64::INFINITY, f64::min);
    let mut bins: Vec<Vec<u32>> = Vec::new();
    for (i, x) in p.pos.iter().enumerate() {
        if (x.x - cx).hypot(x.y - cy) > axis_radius_m {
            continue;
        }
        let k = ((x.z - bottom) / bin_height_m).floor() as usize;
        if bins.len() <= k {
            bins.resize(k + 1, Vec::new());
        }
        bins[k].push(i as u32);
    }
    bins.into_iter().enumerate().map(|(k, m)| ((k as f64 + 0.5) * bin_height_m, m)).collect()
}

/// The stations that can enter the wave-speed fit, known from the geometry before the run.
#[derive(Clone, Copy, Debug)]
pub struct FitBand {
    /// Non-empty stations with their height in `heights_m`.
    pub stations: usize,
    pub heights_m: [f64; 2],
    pub sample_height_m: f64,
}

/// The fit band of a sample: `fit_margin_m` from its bottom and its top (as [`run`] fits).
pub fn fit_band(p: &crate::engine::state::Particles, o: &ImpactOptions) -> FitBand {
    let sample_height_m = sample_height(p);
    let heights_m = [o.fit_margin_m, sample_height_m - o.fit_margin_m];
    let stations = stations_of(p, o.axis_radius_m, o.bin_height_m)
        .iter()
        .filter(|(h, m)| !m.is_empty() && *h >= heights_m[0] && *h <= heights_m[1])
        .count();
    FitBand { stations, heights_m, sample_height_m }
}

/// Lowest to highest sphere surface \[m].
fn sample_height(p: &crate::engine::state::Particles) -> f64 {
    let bottom = (0..p.len()).map(|i| p.pos[i].z - p.radius[i]).fold(f64::INFINITY, f64::min);
    let top = (0..p.len()).map(|i| p.pos[i].z + p.radius[i]).fold(f64::NEG_INFINITY, f64::max);
    top - bottom
}

/// Options of the impact run; SI units.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImpactOptions {
    /// Speed of the ball towards the static plate \[m/s] (the seed's 145 m/s).
    pub impact_velocity_m_per_s: f64,
    /// Stations take the particles within this distance of the vertical axis \[m].
    pub axis_radius_m: f64,
    /// Height of one station \[m].
    pub bin_height_m: f64,
    /// Stations closer than this to the bottom or the top enter no fit \[m]: near the contact
    /// the front is still forming, near the top it meets the free surface.
    pub fit_margin_m: f64,
    /// The arrival criterion, as a fraction of the impact velocity (see [`FrontTracker`]): 10⁻³,
    /// the first motion. Larger thresholds cross a front whose amplitude still grows with the
    /// contact force, and on the lattice stand-in 1 % straddles two fronts (docs/decisions.md,
    /// "Calibration").
    pub threshold_fraction_of_impact_velocity: f64,
    /// Further criteria whose fits are reported beside it, to show how the speed depends on the
    /// criterion.
    pub sensitivity_threshold_fractions: Vec<f64>,
    /// The contact is over once no plate force acted for this long \[s].
    pub release_time_s: f64,
    /// Longest run \[s].
    pub max_time_s: f64,
}

impl Default for ImpactOptions {
    fn default() -> Self {
        Self {
            impact_velocity_m_per_s: 145.0,
            axis_radius_m: 1.0e-3,
            bin_height_m: 1.0e-3,
            fit_margin_m: 2.0e-3,
            threshold_fraction_of_impact_velocity: 0.001,
            sensitivity_threshold_fractions: vec![0.003, 0.01, 0.03, 0.1],
            release_time_s: 5e-6,
            max_time_s: 150e-6,
        }
    }
}

impl ImpactOptions {
    pub fn validate(&self) -> Result<(), super::CalibrateError> {
        for (field, v) in [
            ("--impact-velocity-m-per-s (impact.impact_velocity_m_per_s)", self.impact_velocity_m_per_s),
            ("impact.axis_radius_m", self.axis_radius_m),
            ("impact.bin_height_m", self.bin_height_m),
            ("impact.release_time_s", self.release_time_s),
            ("impact.max_time_s", self.max_time_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(super::CalibrateError::invalid(field, v, "a finite number > 0"));
            }
        }
        if !(self.fit_margin_m.is_finite() && self.fit_margin_m >= 0.0) {
            return Err(super::CalibrateError::invalid(
                "impact.fit_margin_m",
                self.fit_margin_m,
                "a finite number ≥ 0",
            ));
        }
        let named = std::iter::once((
            "--wave-threshold-fraction (impact.threshold_fraction_of_impact_velocity)",
            self.threshold_fraction_of_impact_velocity,
        ))
        .chain(self.sensitivity_threshold_fractions.iter().map(|&f| ("impact.sensitivity_threshold_fractions", f)));
        for (field, f) in named {
            if !(f > 0.0 && f < 1.0) {
                return Err(super::CalibrateError::invalid(field, f, "a number in (0, 1)"));
            }
        }
        Ok(())
    }
}

/// What one impact run gave.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ImpactMeasurement {
    /// `None` if the sample never touched the plate.
    pub contact: Option<ContactMeasurement>,
    /// `None` if fewer than three stations in the fit range saw the front.
    pub wave: Option<WaveMeasurement>,
    /// The same fit under each of `sensitivity_threshold_fractions` (those that could be fitted).
    pub wave_sensitivity: Vec<WaveMeasurement>,
    /// Height of the sample, lowest to highest sphere surface \[m].
    pub sample_height_m: f64,
    pub steps: u64,
    pub simulated_time_s: f64,
    pub wall_time_s: f64,
}

/// Runs a built impact scene (sample moving down onto a static plate) until every station saw the
/// front and, if `until_contact_ends`, the contact is over; or until `max_time_s`.
pub fn run(
    built: crate::scene::BuiltScene,
    o: &ImpactOptions,
    until_contact_ends: bool,
    bar: &indicatif::ProgressBar,
) -> Result<ImpactMeasurement, super::CalibrateError> {
    o.validate()?;
    let wall = std::time::Instant::now();
    let mut sim = Simulation::new(built.physics, built.particles, built.beams, built.loads);
    let sample_height_m = sample_height(&sim.particles);
    let stations = axis_stations(&sim, o.axis_radius_m, o.bin_height_m);
    let v = o.impact_velocity_m_per_s;
    let mut fronts: Vec<FrontTracker> = std::iter::once(o.threshold_fraction_of_impact_velocity)
        .chain(o.sensitivity_threshold_fractions.iter().copied())
        .map(|f| FrontTracker::new(&sim, stations.clone(), f * v))
        .collect();
    let mut contact = ContactTracker::default();
    let dt = sim.physics.time_step_s;
    let max_steps = (o.max_time_s / dt).ceil() as u64;
    bar.set_length(max_steps);
    while sim.step < max_steps {
        sim.step().map_err(super::CalibrateError::NonFinite)?;
        for f in &mut fronts {
            f.observe(&sim);
        }
        contact.observe(&sim);
        if sim.step.is_multiple_of(200) {
            bar.set_position(sim.step);
            bar.set_message(format!("impact: t = {:.2} µs, plate force {:.3e} N", sim.time_s * 1e6, sim.plate.force_n));
        }
        let contact_done = !until_contact_ends || contact.ended(sim.time_s, o.release_time_s);
        if contact_done && fronts.iter().all(FrontTracker::all_arrived) {
            break;
        }
    }
    let fit_heights_m = [o.fit_margin_m, sample_height_m - o.fit_margin_m];
    Ok(ImpactMeasurement {
        contact: contact.result(&sim),
        wave: fronts[0].result(fit_heights_m),
        wave_sensitivity: fronts[1..].iter().filter_map(|f| f.result(fit_heights_m)).collect(),
        sample_height_m,
        steps: sim.step,
        simulated_time_s: sim.time_s,
        wall_time_s: wall.elapsed().as_secs_f64(),
    })
}
