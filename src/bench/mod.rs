//! `sonofrag bench`: reproducible performance cases (issue 7), each printing a table and writing a
//! CSV file into an output folder.
//!
//! * `speed-error` ([`speed_error`]): one scene run with each integrator at several time steps, from
//!   `dt_min` up to the scene's critical time step (engine::guards), for a fixed simulated time;
//!   wall time, and errors against the run at the smallest time step; the Pareto frontier (wall
//!   time against the largest error) and the cheapest run within a tolerance.
//! * `size` ([`size`]): cost per step of lattice balls from about 2 000 to 200 000 particles.
//! * `threads` ([`threads`]): cost per step of one scene on rayon pools of 1 and 2 threads.
//! * `split` ([`split`]): the phases of the step (engine::simulation::PhaseTimes).
//!
//! Every case runs the bare engine ([`Simulation`]) without the bus: the recorders' cost is
//! measured by benches/pipeline.rs. Timings are wall-clock and depend on the machine's load; the
//! error columns do not (a scene and seed fix a run whatever the thread count).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::analysis::fragments::label_components;
use crate::analysis::moments::mass_moments;
use crate::engine::integrate::Scheme;
use crate::engine::simulation::{PhaseTimes, Simulation};
use crate::run::balance_error;
use crate::scene::{BuiltScene, Scene, build};

/// A bench that could not run: a bad option, a scene that does not build, a diverged run, or a
/// file that could not be written.
#[derive(Debug)]
pub struct BenchError(pub String);

impl std::fmt::Display for BenchError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BenchError {}

type Result<T> = std::result::Result<T, BenchError>;

fn scene_error(e: impl std::fmt::Display) -> BenchError {
    BenchError(format!("scene: {e}"))
}

/// What one fixed-length run of a scene gave.
#[derive(Clone, Debug)]
pub struct Measured {
    pub particles: usize,
    pub beams: usize,
    pub steps: u64,
    /// Wall time of the step loop \[s].
    pub wall_s: f64,
    /// CPU time of the whole process (all threads) during the step loop \[s]; see [`process_cpu_s`].
    pub cpu_s: f64,
    pub critical_time_step_s: f64,
    /// (balance_end − balance_start) / scale, as in summary.json.
    pub energy_balance_error: f64,
    /// Last minus first time of plate contact \[s]; 0 without contact.
    pub contact_time_s: f64,
    pub peak_plate_force_n: f64,
    pub broken_beams: usize,
    /// Number of fragments N_f (connected components of the intact-beam graph, singles included).
    pub n_fragments: usize,
    /// Largest fragment mass / specimen mass.
    pub m_max: f64,
    pub phases: PhaseTimes,
}

/// Builds a scene, with a clear error naming the scene when it does not.
pub fn built(scene: &Scene) -> Result<BuiltScene> {
    build(scene).map_err(scene_error)
}

/// Runs a built scene for `steps` steps, timing the loop, and measures the end state.
pub fn run_steps(b: BuiltScene, steps: u64, warm_up: u64) -> Result<Measured> {
    let critical = b.critical_time_step_s;
    let (n, nb) = (b.particles.len(), b.beams.len());
    let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    let start = sim.energies();
    for _ in 0..warm_up {
        sim.step().map_err(|e| BenchError(e.to_string()))?;
    }
    sim.times = PhaseTimes::default();
    let (t0, cpu0) = (Instant::now(), process_cpu_s());
    for _ in 0..steps {
        sim.step().map_err(|e| BenchError(e.to_string()))?;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = process_cpu_s() - cpu0;
    let end = sim.energies();
    let (labels, n_fragments) =
        label_components(n, &sim.beams.ends, &sim.beams.intact).map_err(|e| BenchError(e.to_string()))?;
    let mut masses = vec![0.0; n_fragments];
    for (p, &f) in labels.iter().enumerate() {
        masses[f as usize] += sim.particles.mass[p];
    }
    let m_max = if n_fragments > 0 { mass_moments(&masses).map_err(|e| BenchError(e.to_string()))?.m_max } else { 0.0 };
    let plate = sim.plate;
    Ok(Measured {
        particles: n,
        beams: nb,
        steps,
        wall_s,
        cpu_s,
        critical_time_step_s: critical,
        energy_balance_error: balance_error(&start, &end),
        contact_time_s: match (plate.first_contact_s, plate.last_contact_s) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        },
        peak_plate_force_n: plate.peak_force_n,
        broken_beams: nb - sim.beams.intact_count(),
        n_fragments,
        m_max,
        phases: sim.times,
    })
}

/// Writes `text` to `dir/name`, creating `dir`.
fn write_file(dir: &Path, name: &str, text: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| BenchError(format!("--out {}: {e}", dir.display())))?;
    let path = dir.join(name);
    std::fs::write(&path, text).map_err(|e| BenchError(format!("{}: {e}", path.display())))?;
    Ok(path)
}

fn scheme_name(s: Scheme) -> &'static str {
    match s {
        Scheme::Gear6 => "gear6",
        Scheme::Verlet => "verlet",
    }
}

// ------------------------------------------------------------------------------------------------
// speed against error

/// Options of the speed-against-error case.
#[derive(Clone, Debug)]
pub struct SpeedErrorOptions {
    /// Simulated time of every run \[s].
    pub duration_s: f64,
    /// Smallest time step, that of the reference run \[s].
    pub dt_min_s: f64,
    /// Ratio between successive time steps (> 1).
    pub dt_factor: f64,
    /// The error under which a run counts as accurate for the recommendation (0.01 = 1 %).
    pub tolerance: f64,
    pub schemes: Vec<Scheme>,
}

impl Default for SpeedErrorOptions {
    fn default() -> Self {
        Self {
            duration_s: 40e-6,
            dt_min_s: 1e-9,
            dt_factor: 1.5,
            tolerance: 0.01,
            schemes: vec![Scheme::Gear6, Scheme::Verlet],
        }
    }
}

/// One row of the speed-against-error table.
#[derive(Clone, Debug)]
pub struct SpeedErrorRow {
    pub scheme: Scheme,
    pub time_step_s: f64,
    pub m: Measured,
    /// |balance error − the reference's| (absolute, the balance error is already relative).
    pub err_energy: f64,
    /// Relative errors against the reference run (|x − x_ref| / |x_ref|; absolute when x_ref = 0).
    pub err_contact_time: f64,
    pub err_peak_force: f64,
    pub err_broken: f64,
    pub err_n_fragments: f64,
    pub err_m_max: f64,
    /// The largest of the six errors.
    pub err_max: f64,
    /// The largest of the errors of the smooth measures: energy balance, contact time, peak force.
    /// Fracture is chaotic (a round-off change flips marginal beams), so the counts and fragment
    /// masses differ by a few per cent between runs whatever the time step; these three do not.
    pub err_smooth: f64,
    /// On the Pareto frontier of (wall time, err_max): no other run is both faster and more accurate.
    pub pareto: bool,
}

fn rel(x: f64, reference: f64) -> f64 {
    if reference == 0.0 { x.abs() } else { ((x - reference) / reference).abs() }
}

/// The time steps of one scheme: dt_min·factor^k below the critical time step, then the critical
/// time step itself (the guard's bound, which the true limit never undercuts: engine::guards).
pub fn time_steps(dt_min_s: f64, factor: f64, critical_s: f64) -> Vec<f64> {
    let mut v = Vec::new();
    let mut dt = dt_min_s;
    while dt < critical_s * (1.0 - 1e-9) {
        v.push(dt);
        dt *= factor;
    }
    v.push(critical_s);
    v
}

fn check_speed_error(o: &SpeedErrorOptions) -> Result<()> {
    let bad = |field: &str, value: f64, allowed: &str| BenchError(format!("{field} = {value:e}: allowed {allowed}"));
    if !(o.duration_s > 0.0 && o.duration_s.is_finite()) {
        return Err(bad("--duration-s", o.duration_s, "a positive number of seconds"));
    }
    if !(o.dt_min_s > 0.0 && o.dt_min_s.is_finite()) {
        return Err(bad("--dt-min-s", o.dt_min_s, "a positive number of seconds"));
    }
    if !(o.dt_factor > 1.0 && o.dt_factor.is_finite()) {
        return Err(bad("--dt-factor", o.dt_factor, "> 1"));
    }
    if !(o.tolerance > 0.0 && o.tolerance.is_finite()) {
        return Err(bad("--tolerance", o.tolerance, "> 0"));
    }
    if o.schemes.is_empty() {
        return Err(BenchError("--schemes: empty; allowed gear6, verlet".into()));
    }
    if let Some((k, &s)) = o.schemes.iter().enumerate().find(|(k, s)| o.schemes[..*k].contains(s)) {
        return Err(BenchError(format!(
            "--schemes: {} given twice (entry {}); allowed each of gear6, verlet once",
            scheme_name(s),
            k + 1
        )));
    }
    Ok(())
}

/// Most steps of one bench run: 10⁷, about 8 hours of the default scene at 3 ms per step, so
/// that no option turns a bench into an endless, silent run.
pub const MAX_STEPS: u64 = 10_000_000;

/// Most time steps per integrator in one speed-against-error sweep (each is one run).
pub const MAX_TIME_STEPS_PER_SCHEME: usize = 50;

/// Fewest steps of a run at the largest time step: a shorter --duration-s than two critical time
/// steps measures no dynamics (one step would be rounded up from any duration).
pub const MIN_STEPS_PER_RUN: u64 = 2;

/// The runs of the speed-against-error case, (integrator, time step, steps), with every bound
/// checked before any of them starts.
pub fn speed_error_plan(scene: &Scene, o: &SpeedErrorOptions) -> Result<Vec<(Scheme, f64, u64)>> {
    check_speed_error(o)?;
    let mut plan = Vec::new();
    for &scheme in &o.schemes {
        let mut s = scene.clone();
        s.integrator.scheme = scheme;
        let critical = built(&s)?.critical_time_step_s;
        if o.dt_min_s > critical {
            return Err(BenchError(format!(
                "--dt-min-s = {:e}: allowed at most the critical time step of {} on this scene, {critical:e} s",
                o.dt_min_s,
                scheme_name(scheme)
            )));
        }
        // dt_min·factor^k < critical for k < K, plus the critical step itself.
        let count = ((critical / o.dt_min_s).ln() / o.dt_factor.ln()).ceil().max(0.0) + 1.0;
        if count > MAX_TIME_STEPS_PER_SCHEME as f64 {
            let least = (critical / o.dt_min_s).powf(1.0 / (MAX_TIME_STEPS_PER_SCHEME - 1) as f64);
            return Err(BenchError(format!(
                "--dt-factor = {}: gives {count:.0} time steps from --dt-min-s = {:e} to the critical {critical:.3e} s of {}; \
                 allowed at most {MAX_TIME_STEPS_PER_SCHEME} per integrator (each is a run): --dt-factor ≥ {least:.4}",
                o.dt_factor,
                o.dt_min_s,
                scheme_name(scheme)
            )));
        }
        if o.duration_s < MIN_STEPS_PER_RUN as f64 * critical {
            return Err(BenchError(format!(
                "--duration-s = {:e}: allowed at least {MIN_STEPS_PER_RUN} steps of the largest time step, the critical \
                 {critical:.3e} s of {}: ≥ {:.3e} s",
                o.duration_s,
                scheme_name(scheme),
                MIN_STEPS_PER_RUN as f64 * critical
            )));
        }
        for dt in time_steps(o.dt_min_s, o.dt_factor, critical) {
            let steps = (o.duration_s / dt).round().max(1.0);
            if steps > MAX_STEPS as f64 {
                return Err(BenchError(format!(
                    "--duration-s / --dt-min-s = {:e} / {:e} = {steps:.3e} steps: allowed at most {MAX_STEPS} steps per run",
                    o.duration_s, o.dt_min_s
                )));
            }
            plan.push((scheme, dt, steps as u64));
        }
    }
    Ok(plan)
}

/// Runs the speed-against-error case; the reference is the run at the smallest time step (Gear-6
/// first on a tie), and every row's errors are taken against it.
pub fn speed_error(scene: &Scene, o: &SpeedErrorOptions) -> Result<Vec<SpeedErrorRow>> {
    let plan = speed_error_plan(scene, o)?;
    run_speed_error(scene, &plan)
}

fn run_speed_error(scene: &Scene, plan: &[(Scheme, f64, u64)]) -> Result<Vec<SpeedErrorRow>> {
    let mut runs = Vec::new();
    for (k, &(scheme, dt, steps)) in plan.iter().enumerate() {
        let mut s = scene.clone();
        s.integrator.scheme = scheme;
        s.integrator.time_step_s = dt;
        let m = run_steps(built(&s)?, steps, 0)?;
        eprintln!(
            "  [{}/{}] {:<6} dt = {:6.3} ns: {steps} steps in {:.1} s, {} beams broken",
            k + 1,
            plan.len(),
            scheme_name(scheme),
            dt * 1e9,
            m.wall_s,
            m.broken_beams
        );
        runs.push((scheme, dt, m));
    }
    let reference = runs
        .iter()
        .min_by(|a, b| a.1.total_cmp(&b.1).then((a.0 != Scheme::Gear6).cmp(&(b.0 != Scheme::Gear6))))
        .map(|r| r.2.clone())
        .expect("at least one run");
    let mut rows: Vec<SpeedErrorRow> = runs
        .into_iter()
        .map(|(scheme, dt, m)| {
            let r = &reference;
            let errs = [
                (m.energy_balance_error - r.energy_balance_error).abs(),
                rel(m.contact_time_s, r.contact_time_s),
                rel(m.peak_plate_force_n, r.peak_plate_force_n),
                rel(m.broken_beams as f64, r.broken_beams as f64),
                rel(m.n_fragments as f64, r.n_fragments as f64),
                rel(m.m_max, r.m_max),
            ];
            SpeedErrorRow {
                scheme,
                time_step_s: dt,
                err_energy: errs[0],
                err_contact_time: errs[1],
                err_peak_force: errs[2],
                err_broken: errs[3],
                err_n_fragments: errs[4],
                err_m_max: errs[5],
                err_max: errs.iter().copied().fold(0.0, f64::max),
                err_smooth: errs[..3].iter().copied().fold(0.0, f64::max),
                pareto: false,
                m,
            }
        })
        .collect();
    let flags: Vec<bool> =
        rows.iter().map(|a| !rows.iter().any(|b| b.m.wall_s < a.m.wall_s && b.err_max <= a.err_max)).collect();
    for (row, p) in rows.iter_mut().zip(flags) {
        row.pareto = p;
    }
    Ok(rows)
}

/// The cheapest run whose error (`err` of a row) is within `tolerance`.
pub fn recommendation(
    rows: &[SpeedErrorRow],
    tolerance: f64,
    err: impl Fn(&SpeedErrorRow) -> f64,
) -> Option<&SpeedErrorRow> {
    rows.iter().filter(|r| err(r) <= tolerance).min_by(|a, b| a.m.wall_s.total_cmp(&b.m.wall_s))
}

pub const SPEED_ERROR_COLUMNS: &str = "scheme,time_step_s,steps,wall_s,ms_per_step,critical_time_step_s,\
energy_balance_error,contact_time_s,peak_plate_force_n,broken_beams,n_fragments,m_max,err_energy,\
err_contact_time,err_peak_force,err_broken,err_n_fragments,err_m_max,err_max,err_smooth,pareto";

/// The table as CSV, columns [`SPEED_ERROR_COLUMNS`].
pub fn speed_error_csv(rows: &[SpeedErrorRow]) -> String {
    let mut s = String::from(SPEED_ERROR_COLUMNS);
    s.push('\n');
    for r in rows {
        let m = &r.m;
        let _ = writeln!(
            s,
            "{},{:e},{},{:.4},{:.4},{:e},{:e},{:e},{:e},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{}",
            scheme_name(r.scheme),
            r.time_step_s,
            m.steps,
            m.wall_s,
            m.wall_s * 1e3 / m.steps as f64,
            m.critical_time_step_s,
            m.energy_balance_error,
            m.contact_time_s,
            m.peak_plate_force_n,
            m.broken_beams,
            m.n_fragments,
            m.m_max,
            r.err_energy,
            r.err_contact_time,
            r.err_peak_force,
            r.err_broken,
            r.err_n_fragments,
            r.err_m_max,
            r.err_max,
            r.err_smooth,
            r.pareto
        );
    }
    s
}

/// Which error of a row a recommendation is made on.
type ErrorOf = fn(&SpeedErrorRow) -> f64;

/// The printed table, the frontier and the recommendation.
pub fn speed_error_table(rows: &[SpeedErrorRow], tolerance: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<7} {:>7} {:>7} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  pareto",
        "scheme",
        "dt[ns]",
        "steps",
        "wall[s]",
        "E-bal",
        "e_E",
        "e_tc",
        "e_F",
        "e_broken",
        "e_Nf",
        "e_Mmax",
        "e_max",
        "e_smooth"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<7} {:>7.3} {:>7} {:>8.2} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e}  {}",
            scheme_name(r.scheme),
            r.time_step_s * 1e9,
            r.m.steps,
            r.m.wall_s,
            r.m.energy_balance_error,
            r.err_energy,
            r.err_contact_time,
            r.err_peak_force,
            r.err_broken,
            r.err_n_fragments,
            r.err_m_max,
            r.err_max,
            r.err_smooth,
            if r.pareto { "*" } else { "" }
        );
    }
    let _ = writeln!(s, "errors against the run at the smallest time step; * = on the Pareto frontier (wall, e_max)");
    let views: [(&str, ErrorOf); 2] =
        [("all six errors", |r| r.err_max), ("energy balance, contact time and peak force", |r| r.err_smooth)];
    for (what, err) in views {
        match recommendation(rows, tolerance, err) {
            Some(r) if err(r) > 0.0 || rows.len() == 1 => {
                let _ = writeln!(
                    s,
                    "recommendation on {what}: {} at dt = {:.3} ns, error {:.2} % (≤ {:.1} %) in {:.2} s",
                    scheme_name(r.scheme),
                    r.time_step_s * 1e9,
                    err(r) * 100.0,
                    tolerance * 100.0,
                    r.m.wall_s
                );
            }
            _ => {
                let _ = writeln!(
                    s,
                    "recommendation on {what}: no run but the reference is within {:.1} % (fracture counts vary by a \
                     few per cent with any change of round-off)",
                    tolerance * 100.0
                );
            }
        }
    }
    s
}

/// A log–log SVG of wall time against the largest error, one colour per scheme, frontier joined.
pub fn speed_error_svg(rows: &[SpeedErrorRow]) -> String {
    let (w, h, pad) = (640.0, 420.0, 60.0);
    let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.m.wall_s.max(1e-6), r.err_max.max(1e-6))).collect();
    let lx = |v: f64| v.log10();
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(lx(p.0)), a.1.max(lx(p.0))));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(lx(p.1)), a.1.max(lx(p.1))));
    let (x0, x1) = (x0 - 0.1, x1 + 0.1);
    let (y0, y1) = (y0 - 0.2, y1 + 0.2);
    let sx = |v: f64| pad + (lx(v) - x0) / (x1 - x0) * (w - 2.0 * pad);
    let sy = |v: f64| h - pad - (lx(v) - y0) / (y1 - y0) * (h - 2.0 * pad);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" \
         font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">wall time [s] (log)</text>\n\
         <text x=\"15\" y=\"{}\" transform=\"rotate(-90 15 {})\" text-anchor=\"middle\">largest error vs reference \
         (log; reference at 1e-6)</text>\n",
        w / 2.0,
        h - 15.0,
        h / 2.0,
        h / 2.0
    );
    let _ = writeln!(
        s,
        "<rect x=\"{pad}\" y=\"{pad}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>",
        w - 2.0 * pad,
        h - 2.0 * pad
    );
    for e in (y0.ceil() as i32)..=(y1.floor() as i32) {
        let y = sy(10f64.powi(e));
        let _ = writeln!(s, "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{e}</text>", pad - 4.0, y + 4.0);
    }
    for e in (x0.ceil() as i32)..=(x1.floor() as i32) {
        let x = sx(10f64.powi(e));
        let _ = writeln!(s, "<text x=\"{x}\" y=\"{}\" text-anchor=\"middle\">1e{e}</text>", h - pad + 16.0);
    }
    let mut frontier: Vec<(f64, f64)> = rows.iter().zip(&pts).filter(|(r, _)| r.pareto).map(|(_, &p)| p).collect();
    frontier.sort_by(|a, b| a.0.total_cmp(&b.0));
    let line: Vec<String> = frontier.iter().map(|&(x, y)| format!("{:.1},{:.1}", sx(x), sy(y))).collect();
    let _ =
        writeln!(s, "<polyline points=\"{}\" fill=\"none\" stroke=\"gray\" stroke-dasharray=\"4\"/>", line.join(" "));
    for (r, &(x, y)) in rows.iter().zip(&pts) {
        let colour = if r.scheme == Scheme::Gear6 { "#c0392b" } else { "#2471a3" };
        let _ = writeln!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"{colour}\"/><text x=\"{:.1}\" y=\"{:.1}\">{:.2} ns</text>",
            sx(x),
            sy(y),
            sx(x) + 6.0,
            sy(y) - 4.0,
            r.time_step_s * 1e9
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" fill=\"#c0392b\">gear6</text><text x=\"{}\" y=\"{}\" fill=\"#2471a3\">verlet</text>",
        w - pad - 90.0,
        pad + 16.0,
        w - pad - 40.0,
        pad + 16.0
    );
    s.push_str("</svg>\n");
    s
}

/// Runs the case and writes speed_error.csv and speed_error.svg into `out`; returns the table.
pub fn speed_error_case(scene: &Scene, o: &SpeedErrorOptions, out: &Path) -> Result<String> {
    let plan = speed_error_plan(scene, o)?;
    prepare_out(out)?;
    let rows = run_speed_error(scene, &plan)?;
    write_file(out, "speed_error.csv", &speed_error_csv(&rows))?;
    write_file(out, "speed_error.svg", &speed_error_svg(&rows))?;
    Ok(speed_error_table(&rows, o.tolerance))
}

// ------------------------------------------------------------------------------------------------
// size, threads, split

/// A lattice-ball scene of the bench (model.md §7's material defaults, 145 m/s, static plate).
pub fn lattice_scene(diameter_m: f64, spacing_m: f64, scheme: Scheme) -> Result<Scene> {
    let text = format!(
        "name = \"bench-lattice-ball\"\n[particles]\nimpact_velocity_m_per_s = 145.0\n\
         [particles.lattice_ball]\ndiameter_m = {diameter_m:e}\nspacing_m = {spacing_m:e}\n\
         [target]\nkind = \"static\"\n[integrator]\nscheme = \"{}\"\ntime_step_s = 3e-9\n",
        scheme_name(scheme)
    );
    Scene::from_toml(&text, "bench lattice ball").map_err(scene_error)
}

/// Cost per step against size: lattice balls (spacing 0.5 mm) of about `targets` particles each.
pub fn size_case(targets: &[usize], steps: u64, out: &Path) -> Result<String> {
    let spacing = 0.5e-3;
    let mut csv = String::from("particles,beams,steps,ms_per_step,ns_per_particle_step,ns_per_beam_step\n");
    let mut table = format!(
        "{:>9} {:>9} {:>7} {:>10} {:>14} {:>12}\n",
        "particles", "beams", "steps", "ms/step", "ns/particle-step", "ns/beam-step"
    );
    for &n in targets {
        // A ball of N lattice sites of spacing s has diameter ≈ s·(6N/π)^{1/3} + s.
        let d = spacing * ((6.0 * n as f64 / std::f64::consts::PI).cbrt() + 1.0);
        let m = run_steps(built(&lattice_scene(d, spacing, Scheme::Gear6)?)?, steps, 20)?;
        let ms = m.wall_s * 1e3 / steps as f64;
        let (pn, bn) = (ms * 1e6 / m.particles as f64, ms * 1e6 / m.beams as f64);
        let _ = writeln!(csv, "{},{},{steps},{ms:.4},{pn:.2},{bn:.2}", m.particles, m.beams);
        let _ =
            writeln!(table, "{:>9} {:>9} {:>7} {:>10.3} {:>14.1} {:>12.1}", m.particles, m.beams, steps, ms, pn, bn);
    }
    write_file(out, "size.csv", &csv)?;
    Ok(table)
}

/// Cost per step of `scene` on pools of each thread count; the serial fraction from 1 and 2
/// threads (Amdahl: T(p) = T1·(f + (1 − f)/p)) and what it predicts for more cores.
pub fn threads_case(scene: &Scene, thread_counts: &[usize], steps: u64, out: &Path) -> Result<String> {
    let mut csv = String::from("threads,particles,beams,steps,ms_per_step,cpu_ms_per_step,speedup\n");
    let mut table = format!("{:>7} {:>10} {:>10} {:>8}\n", "threads", "ms/step", "CPU ms", "speedup");
    let mut t1 = None;
    let mut results = Vec::new();
    for &p in thread_counts {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(p)
            .build()
            .map_err(|e| BenchError(format!("--counts {p}: {e}")))?;
        let m = pool.install(|| run_steps(built(scene)?, steps, 20))?;
        let ms = m.wall_s * 1e3 / steps as f64;
        let cpu = cpu_ms_per_step(&m);
        let base = *t1.get_or_insert(ms);
        let _ = writeln!(csv, "{p},{},{},{steps},{ms:.4},{cpu:.4},{:.3}", m.particles, m.beams, base / ms);
        let cpu_text = if cpu.is_nan() { "< 10 ms".to_string() } else { format!("{cpu:.3}") };
        let _ =
            writeln!(table, "{p:>7} {ms:>10.3} {cpu_text:>10} {:>8.2}   (load average {})", base / ms, load_average());
        results.push((p, ms));
    }
    if let (Some(&(1, a)), Some(&(2, b))) = (results.first(), results.get(1)) {
        // T2/T1 = f + (1 − f)/2 → f = 2·T2/T1 − 1.
        let f = (2.0 * b / a - 1.0).clamp(0.0, 1.0);
        let _ = writeln!(
            table,
            "serial fraction from 1 → 2 threads (Amdahl): f = {f:.3}; predicted speed-up on 8 cores {:.1}×, on 16 {:.1}× \
             (an upper bound: Amdahl ignores the memory bandwidth, which more cores share)",
            1.0 / (f + (1.0 - f) / 8.0),
            1.0 / (f + (1.0 - f) / 16.0),
        );
    }
    write_file(out, "threads.csv", &csv)?;
    Ok(table)
}

/// The phases of the step, as ms per step and shares of the loop.
pub fn split_rows(m: &Measured) -> Vec<(&'static str, f64, f64)> {
    let total = m.wall_s;
    let mut rows: Vec<_> = m
        .phases
        .named()
        .iter()
        .map(|&(k, d)| (k, d.as_secs_f64() * 1e3 / m.steps as f64, d.as_secs_f64() / total))
        .collect();
    let known: f64 = rows.iter().map(|r| r.2).sum();
    rows.push(("other (checks, ledger)", (1.0 - known) * total * 1e3 / m.steps as f64, 1.0 - known));
    rows
}

/// The cost split of `scene` after `warm_up` steps.
pub fn split_case(scene: &Scene, steps: u64, warm_up: u64, out: &Path) -> Result<String> {
    let m = run_steps(built(scene)?, steps, warm_up)?;
    let mut csv = String::from("phase,ms_per_step,share\n");
    let mut table = format!(
        "{} particles, {} beams, {} threads, {steps} steps after {warm_up}: {:.3} ms per step\n\
         CPU time of all threads per step: {} (load average {})\n",
        m.particles,
        m.beams,
        rayon::current_num_threads(),
        m.wall_s * 1e3 / steps as f64,
        match cpu_ms_per_step(&m) {
            c if c.is_nan() => "below the 10 ms clock resolution over the whole loop (run more steps)".to_string(),
            c => format!("{c:.3} ms"),
        },
        load_average()
    );
    for (k, ms, share) in split_rows(&m) {
        let _ = writeln!(csv, "{k},{ms:.4},{share:.4}");
        let _ = writeln!(table, "  {k:<26} {ms:8.3} ms  ({:4.1} %)", share * 100.0);
    }
    write_file(out, "split.csv", &csv)?;
    Ok(table)
}

// ------------------------------------------------------------------------------------------------
// memory bandwidth and the bytes a step moves

/// STREAM's triad a = b + s·c over `n` f64 per array on the current rayon pool, best of `repeats`
/// \[GB/s, counting 3 × 8 bytes per element as STREAM does (no write-allocate traffic)].
pub fn triad_gb_per_s(n: usize, repeats: usize) -> f64 {
    use rayon::prelude::*;
    let b = vec![1.0f64; n];
    let c = vec![2.0f64; n];
    let mut a = vec![0.0f64; n];
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16)).zip(c.par_chunks(1 << 16)).for_each(|((a, b), c)| {
            for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                *a = b + 3.0 * c;
            }
        });
        best = best.min(t0.elapsed().as_secs_f64());
    }
    std::hint::black_box(&a);
    (3 * 8 * n) as f64 / best / 1e9
}

/// Bytes one Gear-6 step of the engine streams through memory at the least: each array read
/// (and written where the pass updates it) once per pass that uses it, per particle, per beam and
/// per candidate pair; reuse of particle data by the beams' random access is not counted (it is
/// cache-resident for these sizes). A floor, for the gap to the bandwidth limit.
pub fn bytes_per_step(particles: usize, beams: usize, pairs: usize) -> f64 {
    use crate::engine::beam::BeamLoad;
    let v = 24.0; // Vec3
    let q = 32.0; // Quat
    let m = 72.0; // Mat3
    // Predictor: reads and writes x, v, r2..r5, q, q1..q5, ω; writes R.
    let predictor = 2.0 * (v + v + 4.0 * v + q + 5.0 * q + v) + m;
    // Corrector: the same histories read and written, plus F, T, m, I read.
    let corrector = 2.0 * (v + v + 4.0 * v + q + 5.0 * q + v) + v + v + 16.0;
    // Gather + plate: F and T written; x, v, ω, m, I, R read; CSR starts read.
    let gather = 2.0 * v + 3.0 * v + 16.0 + 8.0 + 8.0;
    // Beams: ends, l0, n_i n_j, u_i u_j, two thresholds, status read; load written, then read
    // twice by the gather (once per end) with its CSR entry.
    let load = std::mem::size_of::<BeamLoad>() as f64;
    let beam = 8.0 + 8.0 + 2.0 * v + 2.0 * v + 16.0 + 1.0 + load + 2.0 * (load + 4.0);
    // Pairs: indices, beam, active flag; CSR entries of both ends.
    let pair = 8.0 + 4.0 + 1.0 + 2.0 * (4.0 + 1.0);
    particles as f64 * (predictor + corrector + gather) + beams as f64 * beam + pairs as f64 * pair
}

/// The triad at a cache-resident size (24 MB, as notes/toolchain.md) and at one well beyond the
/// caches, and the default specimen's bytes per step against them.
pub fn stream_case(scene: &Scene, out: &Path) -> Result<String> {
    let small = triad_gb_per_s(1_000_000, 20);
    let large = triad_gb_per_s(40_000_000, 3);
    let b = built(scene)?;
    let (n, nb) = (b.particles.len(), b.beams.len());
    let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    sim.step().map_err(|e| BenchError(e.to_string()))?;
    let pairs = sim.candidate_pairs();
    let bytes = bytes_per_step(n, nb, pairs);
    let mut csv =
        String::from("threads,triad_24mb_gb_per_s,triad_960mb_gb_per_s,particles,beams,pairs,bytes_per_step\n");
    let threads = rayon::current_num_threads();
    let _ = writeln!(csv, "{threads},{small:.2},{large:.2},{n},{nb},{pairs},{bytes:.0}");
    write_file(out, "stream.csv", &csv)?;
    Ok(format!(
        "triad on {threads} threads: {small:.1} GB/s cache-resident (24 MB), {large:.1} GB/s from memory (960 MB)\n\
         {n} particles, {nb} beams, {pairs} candidate pairs: ≥ {:.1} MB streamed per step, i.e. ≥ {:.3} ms per step \
         at the cache-resident rate, ≥ {:.3} ms at the memory rate\n",
        bytes / 1e6,
        bytes / (small * 1e9) * 1e3,
        bytes / (large * 1e9) * 1e3
    ))
}

// ------------------------------------------------------------------------------------------------
// the command

pub mod peer;

/// The cases of `sonofrag bench`; each prints its table and writes its CSV into `--out`.
#[derive(clap::Subcommand, Clone, Debug)]
pub enum BenchCommand {
    /// Each integrator at several time steps up to the critical one: wall time and errors against
    /// the smallest time step; Pareto frontier and recommendation (speed_error.csv, .svg).
    SpeedError {
        /// The scene (default: scenes/default.toml).
        #[arg(long, default_value = "scenes/default.toml")]
        scene: PathBuf,
        /// Simulated time of every run [s].
        #[arg(long, default_value_t = SpeedErrorOptions::default().duration_s)]
        duration_s: f64,
        /// Smallest time step, that of the reference run [s].
        #[arg(long, default_value_t = SpeedErrorOptions::default().dt_min_s)]
        dt_min_s: f64,
        /// Ratio between successive time steps.
        #[arg(long, default_value_t = SpeedErrorOptions::default().dt_factor)]
        dt_factor: f64,
        /// Largest error of a recommended run (0.01 = 1 %).
        #[arg(long, default_value_t = SpeedErrorOptions::default().tolerance)]
        tolerance: f64,
        /// Integrators, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "gear6,verlet")]
        schemes: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Cost per step of lattice balls of about these many particles (size.csv).
    Size {
        #[arg(long, value_delimiter = ',', default_value = "2000,6000,20000,60000,200000")]
        sizes: Vec<usize>,
        #[arg(long, default_value_t = 50)]
        steps: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Cost per step on pools of each thread count (default 1 and 2), with Amdahl's
    /// extrapolation (threads.csv). The list is `--counts`, not `--threads`: the global
    /// `--threads` sizes the pool of every other command and would replace the list.
    Threads {
        #[arg(long, default_value = "scenes/default.toml")]
        scene: PathBuf,
        /// Thread counts to measure, comma-separated, each 1 … 1024.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        counts: Vec<usize>,
        #[arg(long, default_value_t = 200)]
        steps: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// The phases of the step (split.csv).
    Split {
        #[arg(long, default_value = "scenes/default.toml")]
        scene: PathBuf,
        #[arg(long, default_value_t = 500)]
        steps: u64,
        #[arg(long, default_value_t = 500)]
        warm_up: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Memory bandwidth (STREAM triad) and the bytes a step of the scene streams (stream.csv).
    Stream {
        #[arg(long, default_value = "scenes/default.toml")]
        scene: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// The scene as a LAMMPS BPM data file and input (specimen.data, in.sonofrag) for
    /// tools/peer/compare.sh.
    LammpsExport {
        #[arg(long, default_value = "scenes/default.toml")]
        scene: PathBuf,
        #[arg(long, default_value_t = 1000)]
        steps: u64,
        #[arg(long)]
        out: PathBuf,
    },
}

/// `--out`, checked (or created) before the work: [`crate::output::prepare_dir`].
fn prepare_out(out: &Path) -> Result<()> {
    crate::output::prepare_dir("--out", out).map_err(BenchError)
}

fn load(path: &Path) -> Result<Scene> {
    Scene::load(path).map_err(|e| BenchError(format!("--scene {}: {e}", path.display())))
}

/// Parses an integrator name of `--schemes`.
pub fn parse_scheme(name: &str) -> Result<Scheme> {
    match name.trim() {
        "gear6" => Ok(Scheme::Gear6),
        "verlet" => Ok(Scheme::Verlet),
        other => Err(BenchError(format!("--schemes: {other:?}; allowed gear6, verlet"))),
    }
}

/// Runs one case; returns its printed table.
pub fn command(case: &BenchCommand) -> Result<String> {
    let positive = |field: &str, v: u64| {
        if (1..=MAX_STEPS).contains(&v) {
            Ok(())
        } else {
            Err(BenchError(format!("{field} = {v}: allowed 1 to {MAX_STEPS} (10⁷ steps: hours of the default scene)")))
        }
    };
    match case {
        BenchCommand::SpeedError { scene, duration_s, dt_min_s, dt_factor, tolerance, schemes, out } => {
            let o = SpeedErrorOptions {
                duration_s: *duration_s,
                dt_min_s: *dt_min_s,
                dt_factor: *dt_factor,
                tolerance: *tolerance,
                schemes: schemes.iter().map(|s| parse_scheme(s)).collect::<Result<_>>()?,
            };
            speed_error_case(&load(scene)?, &o, out)
        }
        BenchCommand::Size { sizes, steps, out } => {
            positive("--steps", *steps)?;
            if let Some(&bad) = sizes.iter().find(|&&n| !(8..=2_000_000).contains(&n)) {
                return Err(BenchError(format!("--sizes: {bad}; allowed 8 to 2 000 000 particles")));
            }
            prepare_out(out)?;
            size_case(sizes, *steps, out)
        }
        BenchCommand::Threads { scene, counts, steps, out } => {
            positive("--steps", *steps)?;
            if let Some(&bad) = counts.iter().find(|&&n| n == 0 || n > 1024) {
                return Err(BenchError(format!("--counts: {bad}; allowed 1 to 1024 threads")));
            }
            let scene = load(scene)?;
            prepare_out(out)?;
            threads_case(&scene, counts, *steps, out)
        }
        BenchCommand::Split { scene, steps, warm_up, out } => {
            positive("--steps", *steps)?;
            if *warm_up > MAX_STEPS {
                return Err(BenchError(format!("--warm-up = {warm_up}: allowed 0 to {MAX_STEPS} steps")));
            }
            let scene = load(scene)?;
            prepare_out(out)?;
            split_case(&scene, *steps, *warm_up, out)
        }
        BenchCommand::Stream { scene, out } => {
            let scene = load(scene)?;
            prepare_out(out)?;
            stream_case(&scene, out)
        }
        BenchCommand::LammpsExport { scene, steps, out } => {
            positive("--steps", *steps)?;
            let scene = load(scene)?;
            prepare_out(out)?;
            peer::lammps_export(&scene, *steps, out)
        }
    }
}

/// CPU time of this process, all threads, from /proc/self/stat (Linux; clock ticks of 10 ms) \[s];
/// NaN where it cannot be read. On a machine shared with other work it is a steadier measure of
/// the cost than wall time, but it counts rayon's spinning workers too.
pub fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // After the ")" the state is field 0, so utime (field 14 of the whole line) is 11, stime 12.
    (ticks(11) + ticks(12)) / 100.0
}

/// CPU ms per step of a run; NaN when the loop took less than one 10 ms tick of
/// [`process_cpu_s`], which would otherwise read as a cost of 0.
pub fn cpu_ms_per_step(m: &Measured) -> f64 {
    if m.cpu_s.is_finite() && m.cpu_s >= CPU_CLOCK_TICK_S { m.cpu_s * 1e3 / m.steps as f64 } else { f64::NAN }
}

/// The resolution of [`process_cpu_s`] \[s].
pub const CPU_CLOCK_TICK_S: f64 = 0.01;

/// The 1-minute load average (Linux), stated with every timing; empty where unknown.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_default()
}
