//! The `sonofrag` command: a thin layer over the library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "sonofrag",
    version,
    about = "Bonded-particle DEM of brittle sphere impact on static and vibrating targets"
)]
struct Cli {
    /// Worker threads, 1 … max(4 × cores, 64) (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

/// Which recorders to leave out, and where to stream the Rerun view.
#[derive(clap::Args, Clone, Debug)]
struct RecorderFlags {
    /// Do not write run.mcap (impact only: replay never rewrites its input).
    #[arg(long)]
    no_mcap: bool,
    /// Do not write the recorder's tables (tables/frames, breaks, energies, target and
    /// summary.parquet); the analysis tables beside them are --no-analysis.
    #[arg(long)]
    no_parquet: bool,
    /// Do not write run.rrd (contradicts --spawn and --connect, which stream the same view).
    #[arg(long, conflicts_with_all = ["spawn", "connect"])]
    no_rerun: bool,
    /// Do not run the analysis stages (fragments, mass distribution, damage, energy, summary).
    #[arg(long)]
    no_analysis: bool,
    /// Also stream the Rerun view to a viewer started now (`rerun` on PATH).
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Also stream the Rerun view to a running viewer (default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    connect: Option<String>,
}

impl RecorderFlags {
    fn apply(&self, mut s: sonofrag::run::OutputSelection) -> sonofrag::run::OutputSelection {
        s.mcap &= !self.no_mcap;
        s.parquet &= !self.no_parquet;
        s.rerun &= !self.no_rerun;
        if self.no_analysis {
            s.analysis = None;
        }
        s.viewer = match (&self.connect, self.spawn) {
            (Some(url), _) => sonofrag::record::Viewer::Connect(url.clone()),
            (None, true) => sonofrag::record::Viewer::Spawn,
            (None, false) => sonofrag::record::Viewer::None,
        };
        if s.viewer != sonofrag::record::Viewer::None {
            s.rerun = true;
        }
        s
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run one impact scene: run.mcap, tables/*.parquet, run.rrd (as `[output]` and the flags
    /// choose), summary.json and final_particles.csv in the output folder.
    Impact {
        /// The scene file (TOML).
        #[arg(long)]
        scene: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Replace the outputs of an earlier run in OUT (without it such a folder is refused).
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        recorders: RecorderFlags,
    },
    /// Continue a killed or interrupted impact run in DIR from its last checkpoint
    /// (checkpoint.bin): the results equal those of a run never stopped, bit for bit (all but
    /// summary.parquet's wall-clock backpressure_wait_s).
    Resume {
        /// The run's output folder (the --out of `sonofrag impact`).
        dir: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Feed a recording (run.mcap) through the same stages as the live run: writes the Parquet
    /// tables and run.rrd afresh in the output folder.
    Replay {
        /// The recording: a run.mcap, or with --partial the run.mcap.tmp of a killed run.
        recording: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// The recording is unfinished (a killed run's .tmp): rewrite its readable prefix into
        /// OUT/run.mcap first, then replay that.
        #[arg(long)]
        partial: bool,
        /// Replace the outputs of an earlier replay or run in OUT (without it such a folder is
        /// refused; the recording's own folder is always refused).
        #[arg(long)]
        force: bool,
        /// Run every stage (tables, run.rrd, analysis), not only those the recorded scene's
        /// output.recorders chose; the --no-* flags still leave one out.
        #[arg(long)]
        all_stages: bool,
        #[command(flatten)]
        recorders: RecorderFlags,
    },
    /// Run a parameter sweep (a sweep file: base scene, parameters, realizations) into OUT/runs/,
    /// skipping finished runs, then aggregate over the realizations into OUT/aggregate/.
    Sweep {
        /// The sweep file (TOML).
        file: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Realizations run at once, 1 … --threads; each gets threads/jobs worker threads.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Only aggregate the finished runs (no run is started).
        #[arg(long)]
        aggregate_only: bool,
        /// Do not aggregate after running (an array task; `sonofrag aggregate OUT` merges later).
        #[arg(long)]
        no_aggregate: bool,
        /// Run only the realizations of this point (0-based; one Slurm array task).
        #[arg(long)]
        point: Option<usize>,
        /// Write a Slurm job array (one task per point) into OUT/slurm/ instead of running.
        #[arg(long)]
        slurm: bool,
        /// With --slurm: the partition (default: the cluster's default).
        #[arg(long)]
        slurm_partition: Option<String>,
        /// With --slurm: the time limit of each task, as Slurm reads it.
        #[arg(long, default_value = "04:00:00")]
        slurm_time: String,
        /// With --slurm: cores per task, shared by the point's realizations.
        #[arg(long, default_value_t = 2)]
        slurm_cpus_per_task: usize,
        /// With --slurm: at most this many tasks at once (the array's %N).
        #[arg(long)]
        slurm_max_parallel: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Merge the finished runs of a sweep into OUT/aggregate/ (after a Slurm array; the sweep file
    /// is read from OUT/slurm/manifest.json unless --sweep names it).
    Aggregate {
        /// The sweep's output folder.
        out: PathBuf,
        /// The sweep file (default: the one in OUT/slurm/manifest.json).
        #[arg(long)]
        sweep: Option<PathBuf>,
    },
    /// The seed paper's figures (PNG and SVG) and report.md from one or more sweep output folders
    /// (e.g. the static velocity sweep and the vibration sweep); missing data are noted, not fatal.
    Report {
        /// Sweep output folders (`sonofrag sweep FILE --out DIR`).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder (default: the first DIR's report/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// A modes table (`sonofrag modes … --out MODES_DIR`: the folder or its modes.parquet) for
        /// Fig. 2b and the eigenperiods marked on Fig. 2a.
        #[arg(long)]
        modes: Option<PathBuf>,
    },
    /// The fidelity numbers of runs (tables/analysis_summary.parquet): broken-beam fraction,
    /// single-particle mass fraction, M_max, N_f and the damage by height band, per run and as
    /// mean ± standard deviation over several.
    Fidelity {
        /// Run folders (`sonofrag impact --out RUN`).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Also write the numbers (fractions, as in analysis_summary) to this JSON file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Check a scene and print every problem, without running it.
    Check { scene: PathBuf },
    /// Build a specimen by the paper's recipe (model.md §7) and write it with its quality report.
    Specimen {
        /// Output folder (particles.arrow, beams.arrow, quality.json).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// sphere (default) or bar.
        #[arg(long, value_parser = ["sphere", "bar"])]
        shape: Option<String>,
        /// A TOML recipe with any of the build options (src/specimen/recipe.rs).
        #[arg(long)]
        recipe: Option<PathBuf>,
        /// Ball diameter [m].
        #[arg(long)]
        diameter_m: Option<f64>,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
    /// Performance cases (docs/performance.md): speed-error, size, threads, split, stream,
    /// lammps-export.
    Bench {
        #[command(subcommand)]
        case: sonofrag::bench::BenchCommand,
    },
    /// Eigenmodes of a specimen at rest: the lowest elastic modes of the linearised beam network
    /// (frequency, period, generalized mass, coupling to the bottom cap) against Lamb's sphere;
    /// modes.parquet, lamb.parquet, modes.csv and modes.md in --out.
    Modes {
        /// Specimen folder (particles.arrow, beams.arrow).
        specimen: PathBuf,
        /// Scene whose material is used (beam moduli, diameter, shear prefactor, particle density).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Elastic modes to compute (rigid-body modes excluded).
        #[arg(long, default_value_t = 20)]
        count: usize,
        /// Output folder.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Height of the bottom cap (contact zone) above the lowest point [m].
        #[arg(long, default_value_t = sonofrag::modes::DEFAULT_CAP_HEIGHT_M, allow_negative_numbers = true)]
        cap_height_m: f64,
        /// Overrides the scene's material.beam_shear_prefactor: 6 only (with any other prefactor the
        /// linearised beam law is not symmetric and has no real eigenmodes; docs/decisions.md).
        #[arg(long)]
        shear_prefactor: Option<f64>,
        /// Relative tolerance of the eigensolver.
        #[arg(long, default_value_t = 1e-10)]
        tolerance: f64,
        /// E of the packed specimen [Pa] for a second continuum comparison (with --measured-poisson-ratio).
        #[arg(long, requires = "measured_poisson_ratio")]
        measured_youngs_modulus_pa: Option<f64>,
        /// ν of the packed specimen.
        #[arg(long, requires = "measured_youngs_modulus_pa")]
        measured_poisson_ratio: Option<f64>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the paper's calibration checks (tension, wave speed, contact time) on specimens.
    Calibrate {
        /// Specimen folder of the 16 mm ball (wave speed, contact time).
        #[arg(long)]
        ball: Option<PathBuf>,
        /// Specimen folder of the 16×8×8 mm bar (tension).
        #[arg(long)]
        bar: Option<PathBuf>,
        /// Scene whose material, beam, contact, failure and integrator settings are used.
        #[arg(long)]
        scene: Option<PathBuf>,
        /// JSON report.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, value_enum)]
        only: Option<sonofrag::calibrate::Check>,
        /// Strain rate of the tension test [1/s].
        #[arg(long, default_value_t = sonofrag::calibrate::TensionOptions::default().strain_rate_per_s)]
        strain_rate_per_s: f64,
        /// Impact speed of the ball [m/s].
        #[arg(long, default_value_t = sonofrag::calibrate::ImpactOptions::default().impact_velocity_m_per_s)]
        impact_velocity_m_per_s: f64,
        /// Wave-front arrival: |Δv_z| of a station ≥ this fraction of the impact speed.
        #[arg(long, default_value_t = sonofrag::calibrate::ImpactOptions::default().threshold_fraction_of_impact_velocity)]
        wave_threshold_fraction: f64,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Fit the free parameters of this fit file (TOML: scene, bar, ball, material_out,
        /// [[free]] parameter/min/max, [targets]) to the bar's targets, then check the result
        /// (src/calibrate/inverse.rs). --bar, --ball, --scene and --only come from the file.
        #[arg(long, conflicts_with_all = ["ball", "bar", "scene", "only"])]
        fit: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if let Err(e) = check_threads(n) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: --threads {n}: {e}");
            return ExitCode::FAILURE;
        }
    }
    // Every command that steps a simulation does so on an engine-pool worker (engine::pool).
    sonofrag::engine::pool::on_worker(|| run_command(cli.command))
}

fn run_command(command: Command) -> ExitCode {
    match command {
        Command::Specimen { out, seed, shape, recipe, diameter_m, quiet } => {
            use sonofrag::specimen::recipe::{RecipeShape, command};
            let shape = shape.map(|s| if s == "bar" { RecipeShape::Bar } else { RecipeShape::Sphere });
            match command(&out, seed, shape, recipe.as_deref(), diameter_m, !quiet) {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Impact { scene: scene_path, out, quiet, force, recorders } => {
            let mut scene = match sonofrag::scene::Scene::load(&scene_path) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            // --no-analysis takes the stages out of the scene itself, so that validation does not
            // ask for the frames and energy samples only they need (output.*_interval_steps = 0).
            if recorders.no_analysis {
                scene.output.recorders.retain(|r| *r != sonofrag::scene::Recorder::Analysis);
            }
            let interrupt = Arc::new(AtomicBool::new(false));
            install_interrupt_handler(interrupt.clone());
            let options = sonofrag::run::RunOptions {
                out_dir: Some(out.clone()),
                progress: !quiet,
                outputs: Some(recorders.apply(sonofrag::run::OutputSelection::from_scene(&scene))),
                scene_toml: std::fs::read_to_string(&scene_path).ok(),
                interrupt: Some(interrupt),
                force,
            };
            finish_run(&out, sonofrag::run::run(&scene, &options))
        }
        Command::Resume { dir, quiet } => {
            let interrupt = Arc::new(AtomicBool::new(false));
            install_interrupt_handler(interrupt.clone());
            let options =
                sonofrag::run::RunOptions { progress: !quiet, interrupt: Some(interrupt), ..Default::default() };
            finish_run(&dir, sonofrag::run::resume(&dir, &options))
        }
        Command::Replay { recording, out, partial, force, all_stages, recorders } => {
            if recorders.no_mcap {
                eprintln!(
                    "error: --no-mcap: a replay never writes run.mcap (it reads one; --partial writes the recovered \
                     file, which is its input); leave the flag out"
                );
                return ExitCode::FAILURE;
            }
            let selection = recorders.apply(sonofrag::run::OutputSelection::default());
            match sonofrag::run::replay(&recording, &out, &selection, all_stages, partial, force) {
                Ok(r) => {
                    for n in &r.notes {
                        eprintln!("note: {n}");
                    }
                    sonofrag::outln!(
                        "{}: {} messages replayed (run end: {})",
                        recording.display(),
                        r.messages,
                        r.end_reason.as_deref().unwrap_or("none recorded: the run was killed")
                    );
                    sonofrag::out!("outputs:\n{}", sonofrag::run::open_hints(&r.files));
                    for f in &r.stage_faults {
                        eprintln!("error: stage {f}");
                    }
                    if r.stage_faults.iter().any(|f| f.starts_with("analysis-")) {
                        eprintln!(
                            "hint: the recording lacks what the analysis needs; --no-analysis replays without it"
                        );
                    }
                    if r.stage_faults.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE }
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Sweep {
            file,
            out,
            jobs,
            aggregate_only,
            no_aggregate,
            point,
            slurm,
            slurm_partition,
            slurm_time,
            slurm_cpus_per_task,
            slurm_max_parallel,
            quiet,
        } => {
            let plan = match sonofrag::sweep::Plan::load(&file) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: {}: {e}", file.display());
                    return ExitCode::FAILURE;
                }
            };
            if slurm {
                let options = sonofrag::sweep::slurm::SlurmOptions {
                    partition: slurm_partition,
                    time_limit: slurm_time,
                    cpus_per_task: slurm_cpus_per_task,
                    jobs_per_task: jobs,
                    max_parallel: slurm_max_parallel,
                    binary: std::env::current_exe().unwrap_or_else(|_| "sonofrag".into()),
                };
                return match sonofrag::sweep::slurm::write_job(&plan, &file, &out, &options) {
                    Ok(job) => {
                        sonofrag::outln!(
                            "{}: {} array tasks ({} runs) written to {}\n  submit: bash {}\n  \
                             (or: sbatch {}, then sonofrag aggregate {})",
                            file.display(),
                            job.tasks,
                            plan.total_runs(),
                            job.manifest.parent().unwrap_or(&out).display(),
                            job.submit_script.display(),
                            job.array_script.display(),
                            out.display()
                        );
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        ExitCode::FAILURE
                    }
                };
            }
            let mut code = ExitCode::SUCCESS;
            if !aggregate_only {
                let interrupt = Arc::new(AtomicBool::new(false));
                install_interrupt_handler(interrupt.clone());
                let options = sonofrag::sweep::SweepOptions {
                    jobs,
                    threads: 0,
                    progress: !quiet,
                    interrupt: Some(interrupt),
                    only_point: point,
                };
                match sonofrag::sweep::run_sweep(&plan, &out, &options) {
                    Ok(r) => {
                        sonofrag::outln!(
                            "{}: {} points, {} runs: {} done now ({} continued from a checkpoint), {} already finished, {} failed, {} unfinished removed; {:.1} s",
                            file.display(),
                            plan.points.len(),
                            r.total,
                            r.ran,
                            r.resumed,
                            r.skipped,
                            r.failed.len(),
                            r.removed_temporaries,
                            r.wall_time_s
                        );
                        for (dir, e) in &r.failed {
                            eprintln!("error: {}: {e}", dir.display());
                        }
                        if r.interrupted {
                            eprintln!("interrupted: run the same command again to finish the sweep");
                            return ExitCode::from(130);
                        }
                        if !r.failed.is_empty() {
                            code = ExitCode::FAILURE;
                        }
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            if no_aggregate || point.is_some() {
                return code;
            }
            if !print_aggregate(&plan, &out) {
                code = ExitCode::FAILURE;
            }
            code
        }
        Command::Aggregate { out, sweep } => {
            let file = match sweep.map_or_else(|| sonofrag::sweep::slurm::manifest_sweep_file(&out), Ok) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let plan = match sonofrag::sweep::Plan::load(&file) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: {}: {e}", file.display());
                    return ExitCode::FAILURE;
                }
            };
            // The folder must hold this sweep's runs (its plan.json), not another's.
            if let Err(e) = sonofrag::sweep::claim_out(&plan, &out) {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            if print_aggregate(&plan, &out) { ExitCode::SUCCESS } else { ExitCode::FAILURE }
        }
        Command::Report { dirs, out, modes } => {
            let out = out.unwrap_or_else(|| dirs[0].join("report"));
            match sonofrag::report::report_with(&dirs, &out, &sonofrag::report::ReportOptions { modes }) {
                Ok(r) => {
                    sonofrag::outln!("report: {} ({} figure files)", r.markdown.display(), r.figures.len());
                    for s in &r.skipped {
                        sonofrag::outln!("skipped: {s}");
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Fidelity { runs, json } => match sonofrag::analysis::fidelity::command(&runs, json.as_deref()) {
            Ok(table) => {
                sonofrag::out!("{table}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Bench { case } => match sonofrag::bench::command(&case) {
            Ok(table) => {
                sonofrag::out!("{table}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Check { scene } => {
            match sonofrag::scene::Scene::load(&scene).and_then(|s| sonofrag::scene::build(&s).map(|b| (s, b))) {
                Ok((_, built)) => {
                    let hash = built
                        .specimen_hash
                        .map(|h| format!(", specimen_hash = \"{}\"", sonofrag::specimen::file::hash_string(h)))
                        .unwrap_or_default();
                    sonofrag::outln!(
                        "{}: ok ({} particles, {} beams, critical time step {:.3e} s{hash})",
                        scene.display(),
                        built.particles.len(),
                        built.beams.len(),
                        built.critical_time_step_s
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("{}: {e}", scene.display());
                    ExitCode::FAILURE
                }
            }
        }
        Command::Modes {
            specimen,
            scene,
            count,
            out,
            cap_height_m,
            shear_prefactor,
            tolerance,
            measured_youngs_modulus_pa,
            measured_poisson_ratio,
            quiet,
        } => {
            let options = sonofrag::modes::ModesOptions {
                scene,
                count,
                out_dir: out,
                cap_height_m,
                shear_prefactor,
                tolerance,
                measured_elastic: measured_youngs_modulus_pa.zip(measured_poisson_ratio),
                command_line: std::env::args().collect(),
                progress: !quiet,
                ..sonofrag::modes::ModesOptions::new(specimen)
            };
            match sonofrag::modes::run(&options) {
                Ok(r) => {
                    sonofrag::out!("{}\n{}{}", r.report.header(), r.report.mode_table(), r.report.comparison_table());
                    for f in &r.files {
                        sonofrag::outln!("wrote {}", f.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Calibrate {
            ball,
            bar,
            scene,
            out,
            only,
            strain_rate_per_s,
            impact_velocity_m_per_s,
            wave_threshold_fraction,
            quiet,
            fit,
        } => {
            use sonofrag::calibrate::{CalibrateOptions, ImpactOptions, TensionOptions, calibrate};
            let options = CalibrateOptions {
                ball_dir: ball,
                bar_dir: bar,
                scene,
                out: out.clone(),
                only,
                tension: TensionOptions { strain_rate_per_s, ..Default::default() },
                impact: ImpactOptions {
                    impact_velocity_m_per_s,
                    threshold_fraction_of_impact_velocity: wave_threshold_fraction,
                    ..Default::default()
                },
                progress: !quiet,
                command_line: std::env::args().collect(),
            };
            if let Some(fit_file) = fit {
                use sonofrag::calibrate::inverse;
                let result = inverse::read_spec(&fit_file).and_then(|spec| inverse::fit(spec, &fit_file, &options));
                return calibrate_outcome(
                    result.map(|report| {
                        let mut text = report.table();
                        if let Some(checks) = &report.checks {
                            text += &format!("checks of the fitted material:\n{}", checks.table());
                        }
                        text + &format!("material in {}\n", report.material_out)
                    }),
                    out.as_deref(),
                );
            }
            calibrate_outcome(calibrate(&options).map(|report| report.table()), out.as_deref())
        }
    }
}

/// Prints a calibration's table and where its report went, or its error.
fn calibrate_outcome(
    result: Result<String, sonofrag::calibrate::CalibrateError>,
    out: Option<&std::path::Path>,
) -> ExitCode {
    match result {
        Ok(table) => {
            sonofrag::out!("{table}");
            if let Some(out) = out {
                sonofrag::outln!("report in {}", out.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Aggregates a sweep's finished runs and prints one line per point; false on error.
fn print_aggregate(plan: &sonofrag::sweep::Plan, out: &std::path::Path) -> bool {
    match sonofrag::sweep::aggregate::aggregate(plan, out) {
        Ok(a) => {
            sonofrag::outln!("aggregate: {} files, {}", a.files.len(), a.files[0].display());
            for l in &a.lines {
                sonofrag::outln!("  {l}");
            }
            true
        }
        Err(e) => {
            eprintln!("error: {e}");
            false
        }
    }
}

/// Prints what a run (`impact`, `resume`) did and where its outputs are; its exit code.
fn finish_run(dir: &std::path::Path, result: Result<sonofrag::run::RunSummary, sonofrag::run::RunError>) -> ExitCode {
    match result {
        Ok(s) => {
            sonofrag::outln!(
                "{}: {} particles, {} beams, {} steps ({:.2} µs simulated) in {:.1} s; {} beams broke; \
                 peak plate force {:.3e} N; energy balance error {:.2e}; waited {:.2} s on stages; {}",
                s.scene,
                s.particles,
                s.beams,
                s.steps,
                s.simulated_time_s * 1e6,
                s.wall_time_s,
                s.broken_beams,
                s.plate.peak_force_n,
                s.energy_balance_relative_error,
                s.backpressure_wait_s,
                s.end_reason.name()
            );
            sonofrag::out!("outputs:\n{}", sonofrag::run::open_hints(&s.files));
            for f in &s.stage_faults {
                eprintln!("error: stage {f}");
            }
            if !s.stage_faults.is_empty() {
                ExitCode::FAILURE
            } else if s.end_reason == sonofrag::run::EndReason::Interrupted {
                // Only a run with checkpoints (output.checkpoint_interval_s > 0) left one to resume.
                let next = if sonofrag::run::checkpoint::path(dir).is_file() {
                    format!("`sonofrag resume {}` continues it", dir.display())
                } else {
                    "checkpoints were off (output.checkpoint_interval_s = 0), so it cannot be resumed".to_string()
                };
                eprintln!("interrupted: the recordings hold the run up to step {}; {next}", s.steps);
                ExitCode::from(130)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `--threads N`: 1 … max(4 × cores, 64). More threads than that only slow a run down (thread
/// start-up and the per-thread buffers grow with N; 1 024 threads took 29 s for `check` on 2 cores).
fn check_threads(n: usize) -> Result<(), String> {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let max = (4 * cores).max(64);
    if (1..=max).contains(&n) {
        Ok(())
    } else {
        Err(format!(
            "--threads {n}: must be 1 … {max} (at most 4 per core, or 64, whichever is more; this machine has \
             {cores} cores)"
        ))
    }
}

/// SIGINT/SIGTERM: the first one asks the run to stop after the current step (recorders close
/// their files, `RunEnd` says `interrupted`); a second one exits at once (the MCAP `.tmp` then
/// holds the run up to its last complete chunk; see README "Interrupting a run"), its status
/// `failed` with the files as they are.
fn install_interrupt_handler(flag: Arc<AtomicBool>) {
    let result = ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            // Exit now, but leave every run folder's status saying which files are complete.
            sonofrag::run::abandon_running("stopped at once by a second interrupt (Ctrl-C/SIGTERM)");
            eprintln!("\ninterrupt: stopped at once; run.status.json lists the files that were not closed");
            std::process::exit(130);
        }
        eprintln!("\ninterrupt: stopping after this step and closing the recordings (again to quit at once)");
    });
    if let Err(e) = result {
        eprintln!("warning: no Ctrl-C handler ({e}); an interrupt kills the run");
    }
}
