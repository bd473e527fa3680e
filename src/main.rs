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
    }
}
