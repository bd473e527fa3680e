//! The `sonofrag` command: a thin layer over the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "sonofrag",
    version,
    about = "Bonded-particle DEM of brittle sphere impact on static and vibrating targets"
)]
struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one impact scene and write summary.json, energies.csv and final_particles.csv.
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
    },
    /// Check a scene and print every problem, without running it.
    Check { scene: PathBuf },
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
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: --threads {n}: {e}");
            return ExitCode::FAILURE;
        }
    }
    match cli.command {
        Command::Impact { scene, out, quiet } => {
            let scene = match sonofrag::scene::Scene::load(&scene) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let options = sonofrag::run::RunOptions { out_dir: Some(out.clone()), progress: !quiet };
            match sonofrag::run::run(&scene, &options) {
                Ok(s) => {
                    println!(
                        "{}: {} particles, {} beams, {} steps ({:.2} µs simulated) in {:.1} s; {} beams broke; \
                         peak plate force {:.3e} N; energy balance error {:.2e}",
                        s.scene,
                        s.particles,
                        s.beams,
                        s.steps,
                        s.simulated_time_s * 1e6,
                        s.wall_time_s,
                        s.broken_beams,
                        s.plate.peak_force_n,
                        s.energy_balance_relative_error
                    );
                    println!("outputs in {}: summary.json, energies.csv, final_particles.csv", out.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Check { scene } => {
            match sonofrag::scene::Scene::load(&scene).and_then(|s| sonofrag::scene::build(&s).map(|b| (s, b))) {
                Ok((_, built)) => {
                    println!(
                        "{}: ok ({} particles, {} beams, critical time step {:.3e} s)",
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
            match calibrate(&options) {
                Ok(report) => {
                    print!("{}", report.table());
                    if let Some(out) = out {
                        println!("report in {}", out.display());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
