//! `sonofrag calibrate --fit FIT`: the inverse calibration. The parameters that the papers leave
//! open are fitted, within declared bounds, to the bar's macroscopic targets, as [C08] did ("chosen
//! to attain the desired macroscopic Young's modulus, Poisson's ratio, as well as the tensile and
//! compressive strength"); the wave-speed and contact-time checks then run on the result.
//!
//! * **Cost.** Each bar run ([`super::tension`]) gives E, ν, the failure strain and the strength;
//!   each declared target k gives the residual r_k = (measured − target)/tolerance, so a residual
//!   of 1 is the edge of its band, and the fit minimises Σ r_k².
//! * **Optimiser.** Levenberg–Marquardt over the free parameters scaled to [0, 1] by their bounds,
//!   with a forward-difference Jacobian (one bar run per free parameter, step 0.05 of the range,
//!   taken inward at an upper bound). A step that does not lower the cost raises the damping and
//!   is retried. Steps are clipped to the bounds. It stops when every |r_k| ≤ `converged_residual`,
//!   when a step moves no parameter by more than 10⁻³ of its range, or at `max_bar_runs`. The bar
//!   runs are deterministic (a scene and a seed fix the thresholds), so the cost is a function and
//!   finite differences are meaningful; its jumps (single beams breaking earlier or later) are
//!   why the step is not smaller. A general-purpose optimiser crate was not used: the cost is a
//!   few expensive runs, and LM on scaled residuals is what such a least-squares calibration needs
//!   (the analysis fits use the same method, `analysis::lm`).
//! * **Output.** The fitted `[material]`, `[failure]` and `[contact]` sections as a TOML file with its
//!   provenance in comments (`material_out`), and a JSON report: every target and the value
//!   reached, every parameter with its sensitivities ∂(measured)/∂(parameter) at the end, the
//!   history of every bar run, and the wave and contact checks of the fitted material.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{
    CalibrateError, CalibrateOptions, CalibrationReport, POISSON_RATIO, STRENGTH_PA, Target, TensionMeasurement,
    YOUNGS_MODULUS_PA,
};
use crate::scene::Scene;

/// The fit file (`calibrate --fit FIT`); paths are relative to its folder.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// The scene whose material, failure, contact and integrator settings start the fit (the
    /// paper's defaults when absent). Only its free parameters change.
    #[serde(default)]
    pub scene: Option<PathBuf>,
    /// The bar specimen of the tension test (16×8×8 mm in [C08]).
    pub bar: PathBuf,
    /// The ball specimen of the wave-speed and contact-time checks of the result (skipped when
    /// absent).
    #[serde(default)]
    pub ball: Option<PathBuf>,
    /// Where the fitted `[material]`, `[failure]` and `[contact]` sections are written.
    pub material_out: PathBuf,
    /// Where the checks of the fitted material are also written, as `sonofrag calibrate --out`
    /// writes them (optional).
    #[serde(default)]
    pub calibration_out: Option<PathBuf>,
    /// Most bar runs the fit may make.
    #[serde(default = "default_max_bar_runs")]
    pub max_bar_runs: usize,
    /// The fit stops once every |residual| (measured − target)/tolerance is at most this.
    #[serde(default = "default_converged_residual")]
    pub converged_residual: f64,
    /// The free parameters.
    pub free: Vec<FreeParameter>,
    /// The targets; the defaults are [C08]'s E and ν and its tensile strength.
    #[serde(default)]
    pub targets: FitTargets,
}

fn default_max_bar_runs() -> usize {
    30
}

fn default_converged_residual() -> f64 {
    0.2
}

/// One free parameter: a scene key of [`PARAMETERS`], its bounds, and where it starts (the
/// base scene's value when absent).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FreeParameter {
    pub parameter: String,
    pub min: f64,
    pub max: f64,
    #[serde(default)]
    pub start: Option<f64>,
}

/// The quantities a fit can aim at, each with its tolerance band; an absent one is not fitted.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FitTargets {
    #[serde(default)]
    pub youngs_modulus_pa: Option<Target>,
    #[serde(default)]
    pub poisson_ratio: Option<Target>,
    #[serde(default)]
    pub strength_pa: Option<Target>,
    #[serde(default)]
    pub failure_strain: Option<Target>,
}

impl Default for FitTargets {
    /// [C08]: E = 7.4 ± 0.5 GPa, ν = 0.2 ± 0.05, tensile strength 110 MPa (± 30 MPa, this
    /// project's band, docs/decisions). The failure strain (≈ 0.019, read from a figure caption) is
    /// not a default target: a linear-brittle bar fails at σ/E, so with E and σ fixed it follows.
    fn default() -> Self {
        Self {
            youngs_modulus_pa: Some(YOUNGS_MODULUS_PA),
            poisson_ratio: Some(POISSON_RATIO),
            strength_pa: Some(STRENGTH_PA),
            failure_strain: None,
        }
    }
}

impl FitTargets {
    /// (name, target, the measured value's accessor), in report order.
    fn declared(&self) -> Vec<(&'static str, Target, fn(&TensionMeasurement) -> f64)> {
        let mut v: Vec<(&'static str, Target, fn(&TensionMeasurement) -> f64)> = Vec::new();
        if let Some(t) = self.youngs_modulus_pa {
            v.push(("youngs_modulus_pa", t, |m| m.youngs_modulus_pa));
        }
        if let Some(t) = self.poisson_ratio {
            v.push(("poisson_ratio", t, |m| m.poisson_ratio));
        }
        if let Some(t) = self.strength_pa {
            v.push(("strength_pa", t, |m| m.strength_pa));
        }
        if let Some(t) = self.failure_strain {
            v.push(("failure_strain", t, |m| m.failure_strain));
        }
        v
    }
}

/// The scene keys a fit may free: the beam and failure parameters that the papers leave open
/// (model.md §11), each a plain number of the scene.
pub const PARAMETERS: [&str; 9] = [
    "material.beam_youngs_modulus_pa",
    "material.beam_shear_modulus_pa",
    "material.beam_shear_flexibility",
    "material.beam_diameter_m",
    "material.particle_youngs_modulus_pa",
    "failure.strain_scale",
    "failure.bending_scale_rad",
    "failure.weibull_shape",
    "failure.compressive_threshold_ratio",
];

/// The scene's number behind a key of [`PARAMETERS`].
fn parameter_mut<'a>(scene: &'a mut Scene, key: &str) -> Option<&'a mut f64> {
    let m = &mut scene.material;
    let f = &mut scene.failure;
    Some(match key {
        "material.beam_youngs_modulus_pa" => &mut m.beam_youngs_modulus_pa,
        "material.beam_shear_modulus_pa" => &mut m.beam_shear_modulus_pa,
        "material.beam_shear_flexibility" => &mut m.beam_shear_flexibility,
        "material.beam_diameter_m" => &mut m.beam_diameter_m,
        "material.particle_youngs_modulus_pa" => &mut m.particle_youngs_modulus_pa,
        "failure.strain_scale" => &mut f.strain_scale,
        "failure.bending_scale_rad" => &mut f.bending_scale_rad,
        "failure.weibull_shape" => &mut f.weibull_shape,
        "failure.compressive_threshold_ratio" => f.compressive_threshold_ratio.get_or_insert(1.0),
        _ => return None,
    })
}

/// One bar run of the fit.
#[derive(Clone, Debug, Serialize)]
pub struct BarRun {
    /// The free parameters' values, in the order of `free`.
    pub parameters: Vec<f64>,
    /// The declared targets' measured values, in the order of `targets`.
    pub measured: Vec<f64>,
    /// Σ r_k².
    pub cost: f64,
    pub youngs_modulus_pa: f64,
    pub poisson_ratio: f64,
    pub failure_strain: f64,
    pub strength_pa: f64,
}

/// A target and the value the fit reached.
#[derive(Clone, Debug, Serialize)]
pub struct TargetResult {
    pub name: String,
    pub target: f64,
    pub tolerance: f64,
    pub reached: f64,
    /// (reached − target)/tolerance.
    pub residual: f64,
    pub pass: bool,
}

/// A fitted parameter and how the targets respond to it at the end.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterResult {
    pub parameter: String,
    pub min: f64,
    pub max: f64,
    pub start: f64,
    pub value: f64,
    /// ∂(measured target k)/∂(parameter), in the targets' units per the parameter's unit, from
    /// the last Jacobian (target names as in `targets`).
    pub sensitivity: Vec<(String, f64)>,
    /// Whether the fit ended on a bound (the target may need a wider range or another parameter).
    pub at_bound: bool,
}

/// The report of `calibrate --fit`.
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub program: String,
    pub program_version: String,
    pub command_line: Vec<String>,
    pub fit_file: String,
    pub spec: FitSpec,
    pub bar_runs: usize,
    /// Why the fit stopped: "converged", "step_below_tolerance", "max_bar_runs", "no_descent".
    pub stop_reason: String,
    pub targets: Vec<TargetResult>,
    pub parameters: Vec<ParameterResult>,
    pub history: Vec<BarRun>,
    /// The calibration checks of the fitted material (tension on the bar; wave and contact on the
    /// ball when given).
    pub checks: Option<CalibrationReport>,
    pub material_out: String,
    pub wall_time_s: f64,
}

impl FitReport {
    /// The targets and parameters as a table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "fit: {} bar runs, stopped: {}\n{:<20} {:>14} {:>24} {:>9}  pass\n",
            self.bar_runs, self.stop_reason, "target", "reached", "target ± tolerance", "residual"
        );
        for t in &self.targets {
            s += &format!(
                "{:<20} {:>14.5e} {:>24} {:>9.3}  {}\n",
                t.name,
                t.reached,
                format!("{:.4e} ± {:.2e}", t.target, t.tolerance),
                t.residual,
                if t.pass { "yes" } else { "NO" }
            );
        }
        s += &format!("{:<38} {:>12} {:>12} {:>12}\n", "parameter", "start", "fitted", "bounds");
        for p in &self.parameters {
            s += &format!(
                "{:<38} {:>12.5e} {:>12.5e} {:>12}{}\n",
                p.parameter,
                p.start,
                p.value,
                format!("[{:.3e}, {:.3e}]", p.min, p.max),
                if p.at_bound { "  (at a bound)" } else { "" }
            );
        }
        s
    }
}

/// Reads and checks a fit file: every field named, with its value and the allowed range.
pub fn read_spec(path: &Path) -> Result<FitSpec, CalibrateError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CalibrateError::Io { path: path.display().to_string(), source: e })?;
    let mut spec: FitSpec = toml::from_str(&text).map_err(|e| {
        CalibrateError::invalid(format!("--fit {}", path.display()), "(the file)", format!("a fit file: {e}"))
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let rebase = |p: &Path| if p.is_absolute() { p.to_path_buf() } else { dir.join(p) };
    spec.scene = spec.scene.as_deref().map(rebase);
    spec.ball = spec.ball.as_deref().map(rebase);
    spec.bar = rebase(&spec.bar);
    spec.material_out = rebase(&spec.material_out);
    spec.calibration_out = spec.calibration_out.as_deref().map(rebase);
    if spec.free.is_empty() {
        return Err(CalibrateError::invalid("free", "[]", "at least one [[free]] parameter"));
    }
    for (k, p) in spec.free.iter().enumerate() {
        let field = |f: &str| format!("free[{k}].{f}");
        if !PARAMETERS.contains(&p.parameter.as_str()) {
            return Err(CalibrateError::invalid(
                field("parameter"),
                &p.parameter,
                format!("one of {}", PARAMETERS.join(", ")),
            ));
        }
        if spec.free[..k].iter().any(|q| q.parameter == p.parameter) {
            return Err(CalibrateError::invalid(field("parameter"), &p.parameter, "a parameter not freed before"));
        }
        if !(p.min.is_finite() && p.max.is_finite() && p.min < p.max) {
            return Err(CalibrateError::invalid(field("max"), p.max, format!("a finite number > min = {}", p.min)));
        }
        if let Some(s) = p.start
            && !(s >= p.min && s <= p.max)
        {
            return Err(CalibrateError::invalid(field("start"), s, format!("in [{}, {}]", p.min, p.max)));
        }
    }
    let targets = spec.targets.declared();
    if targets.is_empty() {
        return Err(CalibrateError::invalid("targets", "(none)", "at least one target"));
    }
    for (name, t, _) in &targets {
        if !(t.value.is_finite() && t.tolerance.is_finite() && t.tolerance > 0.0) {
            return Err(CalibrateError::invalid(
                format!("targets.{name}.tolerance"),
                t.tolerance,
                "a finite number > 0 (the residual is (measured − target)/tolerance)",
            ));
        }
    }
    if !(1..=10_000).contains(&spec.max_bar_runs) || spec.max_bar_runs <= spec.free.len() {
        return Err(CalibrateError::invalid(
            "max_bar_runs",
            spec.max_bar_runs,
            format!("an integer in ({}, 10000]: one Jacobian needs {} runs", spec.free.len(), spec.free.len() + 1),
        ));
    }
    if !(spec.converged_residual.is_finite() && spec.converged_residual > 0.0) {
        return Err(CalibrateError::invalid("converged_residual", spec.converged_residual, "a finite number > 0"));
    }
    Ok(spec)
}

/// The fit's state over the scaled parameters u ∈ [0, 1]ⁿ.
struct Problem<'a> {
    spec: &'a FitSpec,
    base: Scene,
    options: &'a CalibrateOptions,
    history: Vec<BarRun>,
}

impl Problem<'_> {
    fn value(&self, i: usize, u: f64) -> f64 {
        let p = &self.spec.free[i];
        p.min + u * (p.max - p.min)
    }

    fn scene_at(&self, u: &[f64]) -> Scene {
        let mut s = self.base.clone();
        for (i, p) in self.spec.free.iter().enumerate() {
            if let Some(x) = parameter_mut(&mut s, &p.parameter) {
                *x = self.value(i, u[i]);
            }
        }
        s
    }

    /// One bar run at `u`: the residuals of the declared targets.
    fn residuals(&mut self, u: &[f64]) -> Result<Vec<f64>, CalibrateError> {
        let scene = self.scene_at(u);
        let built =
            crate::scene::build(&super::tension_scene(&scene, &self.spec.bar)?).map_err(CalibrateError::Scene)?;
        let bar = crate::progress::step_bar(false, 1, "");
        let m = super::tension::run(built, &self.options.tension, &bar)?;
        let targets = self.spec.targets.declared();
        let measured: Vec<f64> = targets.iter().map(|(_, _, get)| get(&m)).collect();
        let r: Vec<f64> = targets.iter().zip(&measured).map(|((_, t, _), v)| (v - t.value) / t.tolerance).collect();
        let cost = r.iter().map(|x| x * x).sum::<f64>();
        let parameters: Vec<f64> = (0..u.len()).map(|i| self.value(i, u[i])).collect();
        if self.options.progress {
            let values: Vec<String> = self
                .spec
                .free
                .iter()
                .zip(&parameters)
                .map(|(p, v)| format!("{} = {}", p.parameter, crate::scene::fmt_number(*v)))
                .collect();
            eprintln!(
                "bar run {}/{}: {} → E = {:.3} GPa, ν = {:.3}, ε_f = {:.4}, σ = {:.1} MPa; cost {:.3}",
                self.history.len() + 1,
                self.spec.max_bar_runs,
                values.join(", "),
                m.youngs_modulus_pa * 1e-9,
                m.poisson_ratio,
                m.failure_strain,
                m.strength_pa * 1e-6,
                cost
            );
        }
        self.history.push(BarRun {
            parameters,
            measured,
            cost,
            youngs_modulus_pa: m.youngs_modulus_pa,
            poisson_ratio: m.poisson_ratio,
            failure_strain: m.failure_strain,
            strength_pa: m.strength_pa,
        });
        if r.iter().all(|x| x.is_finite()) {
            Ok(r)
        } else {
            Err(CalibrateError::Measurement(format!(
                "a bar run gave non-finite measurements {:?}",
                self.history.last()
            )))
        }
    }
}

/// Forward-difference step in scaled units.
const JACOBIAN_STEP: f64 = 0.05;

/// Runs the fit of `spec` (read from `fit_file`), writes the material file and, with `options.out`,
/// the JSON report.
pub fn fit(spec: FitSpec, fit_file: &Path, options: &CalibrateOptions) -> Result<FitReport, CalibrateError> {
    let wall = std::time::Instant::now();
    options.tension.validate()?;
    options.impact.validate()?;
    crate::output::check_file("material_out", &spec.material_out).map_err(CalibrateError::Output)?;
    if let Some(path) = &spec.calibration_out {
        crate::output::check_file("calibration_out", path).map_err(CalibrateError::Output)?;
    }
    if let Some(path) = &options.out {
        crate::output::check_file("--out", path).map_err(CalibrateError::Output)?;
    }
    let base = super::base_scene(spec.scene.as_deref())?;
    let n = spec.free.len();
    let mut problem = Problem { spec: &spec, base, options, history: Vec::new() };
    let mut u: Vec<f64> = spec
        .free
        .iter()
        .map(|p| {
            let mut probe = problem.base.clone();
            let start = p.start.unwrap_or_else(|| parameter_mut(&mut probe, &p.parameter).map_or(p.min, |x| *x));
            ((start - p.min) / (p.max - p.min)).clamp(0.0, 1.0)
        })
        .collect();
    let start_u = u.clone();
    let mut r = problem.residuals(&u)?;
    let m = r.len();
    let mut jacobian = nalgebra::DMatrix::<f64>::zeros(m, n);
    let mut lambda = 1e-2;
    let stop_reason = 'fit: loop {
        if r.iter().all(|x| x.abs() <= spec.converged_residual) {
            break "converged";
        }
        if problem.history.len() + n > spec.max_bar_runs {
            break "max_bar_runs";
        }
        for i in 0..n {
            let h = if u[i] + JACOBIAN_STEP <= 1.0 { JACOBIAN_STEP } else { -JACOBIAN_STEP };
            let mut probe = u.clone();
            probe[i] += h;
            let ri = problem.residuals(&probe)?;
            for k in 0..m {
                jacobian[(k, i)] = (ri[k] - r[k]) / h;
            }
        }
        let jt = jacobian.transpose();
        let a = &jt * &jacobian;
        let g = &jt * nalgebra::DVector::from_column_slice(&r);
        let cost = r.iter().map(|x| x * x).sum::<f64>();
        loop {
            if problem.history.len() >= spec.max_bar_runs {
                break 'fit "max_bar_runs";
            }
            let mut damped = a.clone();
            for c in 0..n {
                damped[(c, c)] += lambda * a[(c, c)].max(1e-9);
            }
            let Some(step) = damped.lu().solve(&(-&g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = (0..n).map(|i| (u[i] + step[i]).clamp(0.0, 1.0)).collect();
            let moved = (0..n).map(|i| (trial[i] - u[i]).abs()).fold(0.0, f64::max);
            if moved < 1e-3 {
                break 'fit "step_below_tolerance";
            }
            let rt = problem.residuals(&trial)?;
            if rt.iter().map(|x| x * x).sum::<f64>() < cost {
                (u, r) = (trial, rt);
                lambda = (lambda / 3.0).max(1e-6);
                break;
            }
            lambda *= 4.0;
            if lambda > 1e6 {
                break 'fit "no_descent";
            }
        }
    };
    // The best run is the current point (every accepted step lowered the cost).
    let fitted = problem.scene_at(&u);
    let declared = spec.targets.declared();
    let targets: Vec<TargetResult> = declared
        .iter()
        .zip(&r)
        .map(|((name, t, _), res)| TargetResult {
            name: name.to_string(),
            target: t.value,
            tolerance: t.tolerance,
            reached: t.value + res * t.tolerance,
            residual: *res,
            pass: res.abs() <= 1.0,
        })
        .collect();
    let parameters: Vec<ParameterResult> = spec
        .free
        .iter()
        .enumerate()
        .map(|(i, p)| ParameterResult {
            parameter: p.parameter.clone(),
            min: p.min,
            max: p.max,
            start: problem.value(i, start_u[i]),
            value: problem.value(i, u[i]),
            sensitivity: declared
                .iter()
                .enumerate()
                .map(|(k, (name, t, _))| (name.to_string(), jacobian[(k, i)] * t.tolerance / (p.max - p.min)))
                .collect(),
            at_bound: u[i] <= 0.0 || u[i] >= 1.0,
        })
        .collect();
    let bar_runs = problem.history.len();
    let history = std::mem::take(&mut problem.history);
    write_material(&spec.material_out, &fitted, fit_file, &targets, &parameters, bar_runs, options)?;
    // The fitted material through the ordinary checks: the tension report of the result, and the
    // wave and contact checks on the ball.
    let check_options = CalibrateOptions {
        ball_dir: spec.ball.clone(),
        bar_dir: Some(spec.bar.clone()),
        scene: None,
        out: None,
        only: if spec.ball.is_some() { None } else { Some(super::Check::Tension) },
        ..options.clone()
    };
    let mut checks = match super::calibrate_scene(fitted, &check_options) {
        Ok(report) => report,
        Err(CalibrateError::ChecksFailed { report, .. }) => *report,
        Err(e) => return Err(e),
    };
    checks.scene = format!("the fitted material ({})", spec.material_out.display());
    checks.command_line = options.command_line.clone();
    if let Some(path) = &spec.calibration_out {
        let text = serde_json::to_string_pretty(&checks).expect("serialisable report");
        std::fs::write(path, text + "\n")
            .map_err(|e| CalibrateError::Io { path: path.display().to_string(), source: e })?;
    }
    let checks = Some(checks);
    let report = FitReport {
        program: "sonofrag calibrate --fit".into(),
        program_version: env!("CARGO_PKG_VERSION").into(),
        command_line: options.command_line.clone(),
        fit_file: fit_file.display().to_string(),
        spec: spec.clone(),
        bar_runs,
        stop_reason: stop_reason.into(),
        targets,
        parameters,
        history,
        checks,
        material_out: spec.material_out.display().to_string(),
        wall_time_s: wall.elapsed().as_secs_f64(),
    };
    if let Some(path) = &options.out {
        let text = serde_json::to_string_pretty(&report).expect("serialisable report");
        std::fs::write(path, text + "\n")
            .map_err(|e| CalibrateError::Io { path: path.display().to_string(), source: e })?;
    }
    Ok(report)
}

/// The fitted scene's `[material]`, `[failure]` and `[contact]` as TOML (the material: beams,
/// thresholds, grain contacts), with the fit's provenance as comments.
fn write_material(
    path: &Path,
    scene: &Scene,
    fit_file: &Path,
    targets: &[TargetResult],
    parameters: &[ParameterResult],
    bar_runs: usize,
    options: &CalibrateOptions,
) -> Result<(), CalibrateError> {
    #[derive(Serialize)]
    struct Sections<'a> {
        material: &'a crate::scene::Material,
        failure: &'a crate::scene::Failure,
        contact: &'a crate::scene::Contact,
    }
    let body =
        toml::to_string(&Sections { material: &scene.material, failure: &scene.failure, contact: &scene.contact })
            .map_err(|e| CalibrateError::Measurement(format!("material → TOML: {e}")))?;
    let mut head = format!(
        "# A material fitted by `sonofrag calibrate --fit {}` (sonofrag {}), {} bar runs.\n\
         # Copy these sections into a scene (or compare them with its own); refit with the same command.\n\
         # Command: {}\n",
        fit_file.display(),
        env!("CARGO_PKG_VERSION"),
        bar_runs,
        options.command_line.join(" ")
    );
    for t in targets {
        head += &format!(
            "# target {}: {} ± {}, reached {} (residual {:.3}{})\n",
            t.name,
            crate::scene::fmt_number(t.target),
            crate::scene::fmt_number(t.tolerance),
            crate::scene::fmt_number(t.reached),
            t.residual,
            if t.pass { "" } else { ", outside its band" }
        );
    }
    for p in parameters {
        head += &format!(
            "# free {} in [{}, {}]: {} → {}\n",
            p.parameter,
            crate::scene::fmt_number(p.min),
            crate::scene::fmt_number(p.max),
            crate::scene::fmt_number(p.start),
            crate::scene::fmt_number(p.value)
        );
    }
    std::fs::write(path, format!("{head}\n{body}"))
        .map_err(|e| CalibrateError::Io { path: path.display().to_string(), source: e })
}
