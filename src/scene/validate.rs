//! Range checks of a scene, before anything runs. Every problem is reported, not just the first.

use super::{Recorder, Scene, TargetKind};
use crate::engine::beam::CompressionRule;

/// One problem of a scene: the field, the value found and what is allowed.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneError {
    pub field: String,
    pub value: String,
    pub allowed: String,
    /// The file and line, e.g. `scenes/a.toml line 12` (see [`SceneErrors::locate`]).
    pub location: Option<String>,
}

impl SceneError {
    pub fn new(field: impl Into<String>, value: impl Into<String>, allowed: impl Into<String>) -> Self {
        Self { field: field.into(), value: value.into(), allowed: allowed.into(), location: None }
    }

    /// A TOML syntax or type error, with the line and column of `text` it points at; an unknown
    /// key also gets the nearest known key as a suggestion.
    pub fn parse(origin: &str, text: &str, e: &toml::de::Error) -> Self {
        let mut message = e.message().to_string();
        if let Some(hint) = nearest_known_key(&message) {
            message.push_str(&format!("; did you mean `{hint}`?"));
        }
        let location = e
            .span()
            .map(|s| {
                let before = &text[..s.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                format!(" line {line}, column {column}")
            })
            .unwrap_or_default();
        // toml's Display carries a caret excerpt.
        Self {
            location: Some(format!("{origin}{location}")),
            ..Self::new("(scene TOML)", message, format!("valid scene TOML:\n{e}"))
        }
    }
}

/// For serde's "unknown field `x`, expected one of `a`, `b`, …" (or "expected `a`", "expected
/// `a` or `b`"): the known key closest to `x` by edit distance, when it is close enough to be a
/// likely typo (at most half of `x`'s length).
pub(super) fn nearest_known_key(message: &str) -> Option<String> {
    let rest = message.strip_prefix("unknown field `")?;
    let (unknown, rest) = rest.split_once('`')?;
    let known = rest.split_once("expected ")?.1;
    let known = known.strip_prefix("one of ").unwrap_or(known);
    known
        .split(", ")
        .flat_map(|k| k.split(" or "))
        .map(|k| k.trim_matches('`'))
        .filter(|k| !k.is_empty())
        .map(|k| (edit_distance(unknown, k), k))
        .min()
        .filter(|(d, _)| *d <= unknown.chars().count().div_ceil(2))
        .map(|(_, k)| k.to_string())
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diagonal + (ca != cb) as usize).min(row[j] + 1).min(row[j + 1] + 1);
            diagonal = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

impl std::fmt::Display for SceneError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(at) = &self.location {
            write!(f, "{at}: ")?;
        }
        write!(f, "{} = {}: expected {}", self.field, self.value, self.allowed)
    }
}

/// All problems found in a scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneErrors(pub Vec<SceneError>);

impl SceneErrors {
    pub fn single(e: SceneError) -> Self {
        Self(vec![e])
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// True if some error names this field (exactly).
    pub fn names(&self, field: &str) -> bool {
        self.0.iter().any(|e| e.field == field)
    }

    /// The error naming `field`, if any.
    pub fn get(&self, field: &str) -> Option<&SceneError> {
        self.0.iter().find(|e| e.field == field)
    }

    /// Gives every error without a location the file and line of its field in `source`: the
    /// line that sets it, or, for a key left at its default, the line of its enclosing table.
    pub fn locate(mut self, source: Option<&super::SceneSource>) -> Self {
        let Some(src) = source else { return self };
        for e in self.0.iter_mut().filter(|e| e.location.is_none()) {
            e.location = Some(match super::locate(&src.text, &e.field) {
                Some(super::Location { line, exact: true }) => format!("{} line {line}", src.origin),
                Some(super::Location { line, exact: false }) => {
                    format!("{} line {line} (its table; the key is not set, so its default applies)", src.origin)
                }
                None if e.field.starts_with('(') => src.origin.clone(),
                None => format!("{} (not set: the default applies)", src.origin),
            });
        }
        self
    }
}

impl std::fmt::Display for SceneErrors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{} problem(s) in the scene:", self.0.len())?;
        for e in &self.0 {
            writeln!(f, "  - {e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for SceneErrors {}

/// Most steps a run may ask for (2^53: beyond it the f64 time no longer advances by one step).
pub const MAX_STEPS: u64 = 1 << 53;

/// Most sites of a lattice ball (10⁷: ~440 times the paper's specimen, a few GB of state).
pub const MAX_LATTICE_SITES: f64 = 1e7;

/// Fastest impact (and plate) speed \[m/s]: 30 times the fastest impacts studied (≤ 300 m/s,
/// model.md), far into hypervelocity, where a brittle-solid DEM of elastic beams and Hertz
/// contacts no longer applies.
pub const MAX_SPEED_M_PER_S: f64 = 1e4;

/// Largest gap between a bulk sample and the plate, and largest |plate height| \[m]. There is no
/// gravity, so the gap is free flight: 1 m at 145 m/s is already 2.3·10⁶ steps of 3 ns before the
/// contact, and far beyond it the positions lose the digits that resolve an overlap (at 10³⁰⁰ m
/// every sphere of a specimen has the same height).
pub const MAX_PLACEMENT_M: f64 = 1.0;

/// Largest plate amplitude \[m]: 50 times the largest studied (10–200 µm, model.md §4.3), and
/// below the size of the specimens (6–16 mm).
pub const MAX_AMPLITUDE_M: f64 = 1e-2;

/// Fewest time steps per plate period: the engine samples the sine once per step, and below ~20
/// samples a period the plate jumps a large part of its amplitude per step, so neither its motion
/// nor the plate work's quadrature is resolved (a period of 10⁻³⁰⁰ s made forces of 10²⁸⁸ N).
pub const MIN_STEPS_PER_PERIOD: f64 = 20.0;

/// Largest background drag per step, c·Δt: the drag −c·m·v applied explicitly takes the fraction
/// c·Δt of the velocity in one step; beyond 1 it reverses the velocity (no longer a drag) and
/// beyond 2 it grows without bound.
pub const MAX_DRAG_PER_STEP: f64 = 1.0;

/// Largest beam damping ratio ζ: ten times critical. Beyond critical a mode no longer
/// oscillates, and the time-step guard shrinks the step in proportion to ζ (engine::guards).
pub const MAX_BEAM_DAMPING_RATIO: f64 = 10.0;

/// A number for a message: Rust's shortest round-trip decimal from 10⁻⁶ to 10¹⁶, the shortest
/// round-trip scientific form (`1e-300`, `-3e-9`) outside, where the decimal would spell out
/// more zeros than anyone can count (a 300-digit `0.000…1` for 1e-300).
pub fn fmt_number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-6..1e16).contains(&v.abs()) { v.to_string() } else { format!("{v:e}") }
}

/// Collects range violations.
struct Checker(Vec<SceneError>);

impl Checker {
    fn push(&mut self, field: &str, v: f64, allowed: impl Into<String>) {
        self.0.push(SceneError::new(field, fmt_number(v), allowed));
    }
    fn positive(&mut self, field: &str, v: f64) -> bool {
        let ok = v.is_finite() && v > 0.0;
        if !ok {
            self.push(field, v, "a finite number > 0");
        }
        ok
    }
    fn non_negative(&mut self, field: &str, v: f64) -> bool {
        let ok = v.is_finite() && v >= 0.0;
        if !ok {
            self.push(field, v, "a finite number ≥ 0");
        }
        ok
    }
    /// In [0, max], one error either way; `unit_and_why` follows the bound in the message.
    fn non_negative_up_to(&mut self, field: &str, v: f64, max: f64, unit_and_why: &str) {
        if self.non_negative(field, v) && v > max {
            self.push(field, v, format!("at most {}{unit_and_why}", fmt_number(max)));
        }
    }
    /// A duration of at least one time step `dt` (when `dt` itself is valid), one error either way.
    fn duration(&mut self, field: &str, v: f64, dt: f64) {
        if self.positive(field, v) && dt.is_finite() && dt > 0.0 && v < dt {
            self.push(field, v, format!("at least one time step (integrator.time_step_s = {} s)", fmt_number(dt)));
        }
    }
    fn finite(&mut self, field: &str, v: &[f64]) {
        if !v.iter().all(|x| x.is_finite()) {
            let list: Vec<String> = v.iter().map(|&x| fmt_number(x)).collect();
            self.0.push(SceneError::new(field, format!("[{}]", list.join(", ")), "finite numbers"));
        }
    }
    fn finite_one(&mut self, field: &str, v: f64) -> bool {
        self.finite(field, &[v]);
        v.is_finite()
    }
    fn poisson(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v > -1.0 && v < 0.5) {
            self.push(field, v, "a Poisson ratio in (−1, 0.5)");
        }
    }
}

/// Checks every field's range; does not look at the physics of the assembled state (see `build`).
pub fn validate(scene: &Scene) -> Result<(), SceneErrors> {
    let mut c = Checker(Vec::new());
    let ps = &scene.particles;
    let sources =
        ps.lattice_ball.is_some() as usize + ps.specimen.is_some() as usize + (!ps.sphere.is_empty()) as usize;
    if sources != 1 {
        c.0.push(SceneError::new(
            "particles",
            format!("{sources} particle sources"),
            "exactly one of [particles.lattice_ball], particles.specimen or [[particles.sphere]]",
        ));
    }
    if ps.random_rotation && ps.specimen.is_none() {
        c.0.push(SceneError::new(
            "particles.random_rotation",
            "true",
            "false unless particles.specimen is set (only a specimen is rotated)",
        ));
    }
    if ps.lattice_ball.is_some() || ps.specimen.is_some() {
        c.non_negative_up_to(
            "particles.impact_velocity_m_per_s",
            ps.impact_velocity_m_per_s,
            MAX_SPEED_M_PER_S,
            " m/s (beyond it the brittle-solid model does not apply)",
        );
        c.non_negative_up_to(
            "particles.gap_m",
            ps.gap_m,
            MAX_PLACEMENT_M,
            " m (free flight before the contact; positions that far lose their precision)",
        );
    }
    if let Some(h) = &ps.specimen_hash {
        if ps.specimen.is_none() {
            c.0.push(SceneError::new("particles.specimen_hash", h, "no hash unless particles.specimen is set"));
        } else if crate::specimen::file::parse_hash(h).is_none() {
            c.0.push(SceneError::new(
                "particles.specimen_hash",
                format!("{h:?}"),
                "\"fnv1a64:\" followed by 16 hex digits (sonofrag.content_hash of the specimen's files)",
            ));
        }
    }
    let f = ps.max_initial_overlap_fraction;
    if !(f.is_finite() && (0.0..1.0).contains(&f)) {
        c.push("particles.max_initial_overlap_fraction", f, "a fraction of the smaller radius in [0, 1)");
    }
    if let Some(lb) = &ps.lattice_ball {
        c.positive("particles.lattice_ball.diameter_m", lb.diameter_m);
        c.positive("particles.lattice_ball.spacing_m", lb.spacing_m);
        // A hostile or mistyped ratio must not ask for more memory than any machine has: the
        // ball holds about π/6·(D/s)³ sites.
        let sites = std::f64::consts::PI / 6.0 * (lb.diameter_m / lb.spacing_m).powi(3);
        if sites.is_finite() && sites > MAX_LATTICE_SITES {
            c.push(
                "particles.lattice_ball.spacing_m",
                lb.spacing_m,
                format!(
                    "at least {:e} m for the diameter {} m (at most {MAX_LATTICE_SITES:e} lattice sites)",
                    lb.diameter_m * (std::f64::consts::PI / 6.0 / MAX_LATTICE_SITES).cbrt(),
                    fmt_number(lb.diameter_m)
                ),
            );
        }
        if lb.spacing_m.is_finite() && lb.diameter_m.is_finite() && lb.spacing_m >= lb.diameter_m {
            c.push(
                "particles.lattice_ball.spacing_m",
                lb.spacing_m,
                format!("less than the ball diameter {} m", fmt_number(lb.diameter_m)),
            );
        }
    }
    for (k, s) in ps.sphere.iter().enumerate() {
        c.positive(&format!("particles.sphere[{k}].radius_m"), s.radius_m);
        c.finite(&format!("particles.sphere[{k}].position_m"), &s.position_m);
        c.finite(&format!("particles.sphere[{k}].velocity_m_per_s"), &s.velocity_m_per_s);
        c.finite(&format!("particles.sphere[{k}].angular_velocity_rad_per_s"), &s.angular_velocity_rad_per_s);
        c.finite(&format!("particles.sphere[{k}].force_n"), &s.force_n);
        c.finite(&format!("particles.sphere[{k}].torque_n_m"), &s.torque_n_m);
        if s.fixed && (s.velocity_m_per_s != [0.0; 3] || s.angular_velocity_rad_per_s != [0.0; 3]) {
            c.0.push(SceneError::new(
                format!("particles.sphere[{k}].fixed"),
                "true with a non-zero velocity",
                "a fixed sphere at rest",
            ));
        }
    }
    let n_explicit = ps.sphere.len() as u32;
    let mut seen = std::collections::HashSet::new();
    for (k, b) in scene.beams.beam.iter().enumerate() {
        if ps.lattice_ball.is_none() && ps.specimen.is_none() {
            for (name, v) in [("i", b.i), ("j", b.j)] {
                if v >= n_explicit {
                    c.0.push(SceneError::new(
                        format!("beams.beam[{k}].{name}"),
                        v.to_string(),
                        format!("a particle index in 0..{n_explicit}"),
                    ));
                }
            }
        }
        if b.i == b.j {
            c.0.push(SceneError::new(
                format!("beams.beam[{k}]"),
                format!("({}, {})", b.i, b.j),
                "two different particles",
            ));
        }
        if !seen.insert((b.i.min(b.j), b.i.max(b.j))) {
            c.0.push(SceneError::new(
                format!("beams.beam[{k}]"),
                format!("({}, {})", b.i, b.j),
                "a pair not listed before",
            ));
        }
        if let Some(t) = b.strain_threshold {
            c.positive(&format!("beams.beam[{k}].strain_threshold"), t);
        }
        if let Some(t) = b.bending_threshold_rad {
            c.positive(&format!("beams.beam[{k}].bending_threshold_rad"), t);
        }
    }
    let m = &scene.material;
    c.positive("material.particle_density_kg_per_m3", m.particle_density_kg_per_m3);
    c.positive("material.particle_youngs_modulus_pa", m.particle_youngs_modulus_pa);
    c.poisson("material.particle_poisson_ratio", m.particle_poisson_ratio);
    c.positive("material.beam_youngs_modulus_pa", m.beam_youngs_modulus_pa);
    c.positive("material.beam_shear_modulus_pa", m.beam_shear_modulus_pa);
    c.positive("material.beam_diameter_m", m.beam_diameter_m);
    c.positive("material.beam_shear_prefactor", m.beam_shear_prefactor);
    // Any Φ ≥ 0 keeps the bending block positive definite: a = (4+Φ)/(1+Φ) > |b| = |2−Φ|/(1+Φ).
    if c.non_negative("material.beam_shear_flexibility", m.beam_shear_flexibility)
        && m.beam_shear_flexibility > 0.0
        && m.beam_shear_prefactor != 6.0
    {
        c.push(
            "material.beam_shear_flexibility",
            m.beam_shear_flexibility,
            "0 when material.beam_shear_prefactor is not 6: the flexibility already scales the \
             energy-consistent prefactor 6 to 6/(1+Φ)",
        );
    }
    let f = &scene.failure;
    c.positive("failure.strain_scale", f.strain_scale);
    c.positive("failure.bending_scale_rad", f.bending_scale_rad);
    c.positive("failure.weibull_shape", f.weibull_shape);
    match (f.compression, f.compressive_threshold_ratio) {
        (CompressionRule::Separate, Some(r)) => {
            c.positive("failure.compressive_threshold_ratio", r);
        }
        (CompressionRule::Separate, None) => c.0.push(SceneError::new(
            "failure.compressive_threshold_ratio",
            "absent",
            "a finite number > 0 when failure.compression = \"separate\" (a compressed beam breaks at ε = −r·ε_th)",
        )),
        (_, Some(r)) => c.push(
            "failure.compressive_threshold_ratio",
            r,
            "absent unless failure.compression = \"separate\" (\"symmetric\" is r = 1, \"tension_only\" r = ∞)",
        ),
        (_, None) => {}
    }
    for (field, ratio) in [
        ("material.beam_damping_ratio_axial", m.beam_damping_ratio_axial),
        ("material.beam_damping_ratio_bending", m.beam_damping_ratio_bending),
        ("material.beam_damping_ratio_torsion", m.beam_damping_ratio_torsion),
    ] {
        c.non_negative_up_to(field, ratio, MAX_BEAM_DAMPING_RATIO, " (a damping ratio; 1 is critical damping)");
    }
    let ct = &scene.contact;
    match ct.damping {
        super::DampingSpec::Rate { gamma_n_per_s } => c.non_negative("contact.damping.gamma_n_per_s", gamma_n_per_s),
        super::DampingSpec::Ratio { ratio } => c.non_negative("contact.damping.ratio", ratio),
    };
    c.non_negative("contact.friction_coefficient", ct.friction_coefficient);
    c.non_negative("contact.gamma_t_per_s", ct.gamma_t_per_s);
    c.positive("contact.skin_m", ct.skin_m);
    let dt = scene.integrator.time_step_s;
    let dt_ok = c.positive("integrator.time_step_s", dt);
    let t = &scene.target;
    if c.finite_one("target.height_m", t.height_m) && t.height_m.abs() > MAX_PLACEMENT_M {
        c.push(
            "target.height_m",
            t.height_m,
            format!("in [−{0}, {0}] m (positions that far lose their precision)", fmt_number(MAX_PLACEMENT_M)),
        );
    }
    if t.kind != TargetKind::None {
        c.positive("target.youngs_modulus_pa", t.youngs_modulus_pa);
        c.poisson("target.poisson_ratio", t.poisson_ratio);
    }
    if t.kind == TargetKind::Vibrating {
        c.non_negative_up_to(
            "target.amplitude_m",
            t.amplitude_m,
            MAX_AMPLITUDE_M,
            " m (studied amplitudes are 10–200 µm, model.md §4.3)",
        );
        let min_period = MIN_STEPS_PER_PERIOD * dt;
        let mut period_ok = c.positive("target.period_s", t.period_s);
        if period_ok && dt_ok && t.period_s < min_period {
            period_ok = false;
            c.push(
                "target.period_s",
                t.period_s,
                format!(
                    "at least {MIN_STEPS_PER_PERIOD} time steps of integrator.time_step_s = {} s, i.e. ≥ {} s \
                     (the plate's sine must be resolved)",
                    fmt_number(dt),
                    fmt_number(min_period)
                ),
            );
        }
        // The plate's peak speed 2πA/T is an impact speed too.
        let (a, p) = (t.amplitude_m, t.period_s);
        let peak = std::f64::consts::TAU * a / p;
        if (0.0..=MAX_AMPLITUDE_M).contains(&a) && period_ok && peak > MAX_SPEED_M_PER_S {
            c.push(
                "target.amplitude_m",
                a,
                format!(
                    "at most {} m with target.period_s = {} s: the plate's peak speed 2π·amplitude/period \
                     (now {} m/s) at most {} m/s",
                    fmt_number(MAX_SPEED_M_PER_S * p / std::f64::consts::TAU),
                    fmt_number(p),
                    fmt_number(peak),
                    fmt_number(MAX_SPEED_M_PER_S)
                ),
            );
        }
        c.finite("target.phase_rad", &[t.phase_rad]);
    }
    let drag = scene.interactions.background_damping_per_s;
    if c.non_negative("interactions.background_damping_per_s", drag) && dt_ok && drag * dt > MAX_DRAG_PER_STEP {
        c.push(
            "interactions.background_damping_per_s",
            drag,
            format!(
                "at most {} /s with integrator.time_step_s = {} s: the drag per step c·Δt at most \
                 {MAX_DRAG_PER_STEP} (an explicit drag beyond it reverses the velocity)",
                fmt_number(MAX_DRAG_PER_STEP / dt),
                fmt_number(dt)
            ),
        );
    }
    let e = &scene.end;
    // With end.time_s the quiet end is not used, but its values are still checked: a typo there
    // would surface only once end.time_s is removed.
    if let Some(time) = e.time_s {
        c.duration("end.time_s", time, dt);
        c.positive("end.max_time_s", e.max_time_s);
    } else {
        c.duration("end.max_time_s", e.max_time_s, dt);
    }
    c.positive("end.max_balance_relative_error", e.max_balance_relative_error);
    let quiet_ok = c.positive("end.quiet_time_s", e.quiet_time_s);
    if e.time_s.is_none() && quiet_ok && e.max_time_s.is_finite() && e.quiet_time_s > e.max_time_s {
        c.push(
            "end.quiet_time_s",
            e.quiet_time_s,
            format!(
                "at most end.max_time_s = {} s (a longer quiet time can never be reached)",
                fmt_number(e.max_time_s)
            ),
        );
    }
    // The end must be reachable in a countable number of steps: the step counter is a u64 and
    // simulated time accumulates in an f64, whose sum of 2^53 steps no longer resolves one step.
    let (end_field, end_time) = match e.time_s {
        Some(t) => ("end.time_s", t),
        None => ("end.max_time_s", e.max_time_s),
    };
    if dt_ok && end_time.is_finite() && end_time / dt > MAX_STEPS as f64 {
        c.push(
            end_field,
            end_time,
            format!(
                "at most {MAX_STEPS:e} steps of integrator.time_step_s = {} s, i.e. ≤ {} s",
                fmt_number(dt),
                fmt_number(MAX_STEPS as f64 * dt)
            ),
        );
    }
    let o = &scene.output;
    for (name, steps, secs) in [
        ("energy", o.energy_interval_steps, o.energy_interval_s),
        ("frame", o.frame_interval_steps, o.frame_interval_s),
        ("target", o.target_interval_steps, o.target_interval_s),
    ] {
        if let (Some(n), Some(s)) = (steps, secs) {
            c.0.push(SceneError::new(
                format!("output.{name}_interval_s"),
                format!("{} (with output.{name}_interval_steps = {n})", fmt_number(s)),
                format!("only one of output.{name}_interval_steps and output.{name}_interval_s"),
            ));
        }
        if let Some(s) = secs {
            c.positive(&format!("output.{name}_interval_s"), s);
        }
    }
    if !(o.checkpoint_interval_s.is_finite() && o.checkpoint_interval_s >= 0.0) {
        c.push("output.checkpoint_interval_s", o.checkpoint_interval_s, "finite and >= 0 s (0 turns checkpoints off)");
    }
    let mut seen = Vec::new();
    for r in &o.recorders {
        if seen.contains(r) {
            c.0.push(SceneError::new("output.recorders", format!("{:?}", o.recorders), "each recorder at most once"));
            break;
        }
        seen.push(*r);
    }
    // The analysis stages need frames (the fragment stage the final positions, the damage stage
    // the initial configuration) and energy samples (the energy stage); an interval of 0 steps
    // would let the run go to its end and fail there.
    if o.records(Recorder::Analysis) {
        for (name, steps, why) in [
            ("frame", o.frame_interval_steps, "its fragment and damage stages need the frames"),
            ("energy", o.energy_interval_steps, "its energy stage needs the energy samples"),
        ] {
            if steps == Some(0) {
                c.0.push(SceneError::new(
                    format!("output.{name}_interval_steps"),
                    "0",
                    format!(
                        "at least 1 while output.recorders lists \"analysis\" ({why}): set an interval, \
                         remove \"analysis\" from output.recorders, or run `impact --no-analysis`"
                    ),
                ));
            }
        }
    }
    c.0.extend(scene.analysis.problems());
    // The analysis windows against the longest the run may last.
    if end_time.is_finite() && end_time > 0.0 {
        c.0.extend(scene.analysis.window_problems(end_time));
    }
    if c.0.is_empty() { Ok(()) } else { Err(SceneErrors(c.0)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_of_known_pairs() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("gap_m", "gap_m"), 0);
    }

    #[test]
    fn unknown_key_suggests_the_nearest_and_names_the_line() {
        let text = "[particles]\nspecimen = \"x\"\nimpact_speed_m_per_s = 3.0\n";
        let e = crate::scene::Scene::from_toml(text, "s.toml").err().unwrap();
        let s = e.to_string();
        assert!(s.contains("did you mean `impact_velocity_m_per_s`?"), "{s}");
        assert!(s.contains("s.toml line 3, column 1"), "{s}");
        // Nothing close: no suggestion rather than a wild one.
        let e = crate::scene::Scene::from_toml("[particles]\nzzzzzzzzzzzz = 1\n", "s.toml").err().unwrap();
        assert!(!e.to_string().contains("did you mean"), "{e}");
    }
}
