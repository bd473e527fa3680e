//! Validation before any step runs (issue 8 item 1): each kind of bad input gives an error that
//! names the field, the value, the allowed range and the file and line; a scene with several
//! problems reports all of them; `sonofrag check` prints them all and exits non-zero.

mod cli;

use std::path::{Path, PathBuf};

use sonofrag::scene::{Scene, SceneErrors, build};
use sonofrag::specimen::Specimen;
use sonofrag::specimen::file::{SpecimenMeta, write_specimen};

/// Two spheres 1 mm apart (radius 0.25 mm: a 0.5 mm gap), bonded; lines are counted in tests.
const TWO: &str = "\
name = \"two\"
[[particles.sphere]]
radius_m = 0.25e-3
position_m = [0.0, 0.0, 1e-3]
[[particles.sphere]]
radius_m = 0.25e-3
position_m = [0.0, 0.0, 2e-3]
[[beams.beam]]
i = 0
j = 1
";

/// The errors of a scene given as text (origin `bad.toml`); panics if it is accepted.
fn errors(text: &str) -> SceneErrors {
    match Scene::from_toml(text, "bad.toml").and_then(|s| build(&s).map(|_| ())) {
        Ok(()) => panic!("the scene was accepted:\n{text}"),
        Err(e) => e,
    }
}

/// The 1-based line of the first line of `text` that starts with `prefix` (after spaces).
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.trim_start().starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix}")) + 1
}

/// Asserts that `e` names `field` at `bad.toml line N` and that its message holds every `part`.
fn assert_names(e: &SceneErrors, field: &str, line: usize, parts: &[&str]) {
    let err = e.get(field).unwrap_or_else(|| panic!("no error names {field}:\n{e}"));
    let text = err.to_string();
    assert_eq!(err.location.as_deref().map(|l| l.starts_with(&format!("bad.toml line {line}"))), Some(true), "{text}");
    for p in parts {
        assert!(text.contains(p), "{p:?} missing from: {text}");
    }
}

/// `TWO` with `line` appended under `[section]`.
fn with(section: &str, line: &str) -> String {
    format!("{TWO}[{section}]\n{line}\n")
}

#[test]
fn a_negative_radius_names_its_sphere_and_line() {
    let text = TWO.replacen("radius_m = 0.25e-3", "radius_m = -0.25e-3", 1);
    assert_names(&errors(&text), "particles.sphere[0].radius_m", 3, &["-0.00025", "> 0"]);
    let text = TWO.replacen(
        "radius_m = 0.25e-3\nposition_m = [0.0, 0.0, 2e-3]",
        "radius_m = 0.0\nposition_m = [0.0, 0.0, 2e-3]",
        1,
    );
    assert_names(&errors(&text), "particles.sphere[1].radius_m", 6, &["= 0:", "> 0"]);
}

#[test]
fn a_non_positive_density_and_modulus_are_refused() {
    let text = with("material", "particle_density_kg_per_m3 = -3000.0\nparticle_youngs_modulus_pa = 0.0");
    let e = errors(&text);
    assert_names(&e, "material.particle_density_kg_per_m3", line_of(&text, "particle_density"), &["-3000", "> 0"]);
    assert_names(&e, "material.particle_youngs_modulus_pa", line_of(&text, "particle_youngs"), &["= 0:", "> 0"]);
}

#[test]
fn a_poisson_ratio_of_a_half_or_more_is_refused() {
    let text = with("material", "particle_poisson_ratio = 0.5");
    assert_names(
        &errors(&text),
        "material.particle_poisson_ratio",
        line_of(&text, "particle_poisson"),
        &["0.5", "(−1, 0.5)"],
    );
}

#[test]
fn a_negative_shear_flexibility_or_one_beside_the_printed_prefactor_is_refused() {
    let text = with("material", "beam_shear_flexibility = -0.5");
    assert_names(
        &errors(&text),
        "material.beam_shear_flexibility",
        line_of(&text, "beam_shear_flex"),
        &["-0.5", "≥ 0"],
    );
    // Φ scales the energy-consistent prefactor 6; beside the printed 3 it would mean neither reading.
    let text = with("material", "beam_shear_flexibility = 1.0\nbeam_shear_prefactor = 3.0");
    assert_names(
        &errors(&text),
        "material.beam_shear_flexibility",
        line_of(&text, "beam_shear_flex"),
        &["= 1:", "beam_shear_prefactor is not 6"],
    );
    build(&Scene::from_toml(&with("material", "beam_shear_flexibility = 2.05"), "ok.toml").unwrap()).unwrap();
}

#[test]
fn a_weibull_shape_of_zero_is_refused() {
    let text = with("failure", "weibull_shape = 0.0");
    assert_names(&errors(&text), "failure.weibull_shape", line_of(&text, "weibull_shape"), &["= 0:", "> 0"]);
}

#[test]
fn a_vibrating_plate_needs_a_positive_period_and_a_non_negative_amplitude() {
    let text = with("target", "kind = \"vibrating\"\nperiod_s = 0.0\namplitude_m = -1e-6");
    let e = errors(&text);
    assert_names(&e, "target.period_s", line_of(&text, "period_s"), &["= 0:", "> 0"]);
    assert_names(&e, "target.amplitude_m", line_of(&text, "amplitude_m"), &["-0.000001", "≥ 0"]);
    // A static plate ignores them.
    let ok = with("target", "kind = \"static\"\nperiod_s = 0.0");
    build(&Scene::from_toml(&ok, "ok.toml").unwrap()).unwrap();
}

#[test]
fn a_non_positive_time_step_is_refused() {
    let text = with("integrator", "time_step_s = -1e-9");
    assert_names(&errors(&text), "integrator.time_step_s", line_of(&text, "time_step_s"), &["-1e-9", "> 0"]);
}

#[test]
fn a_time_step_above_the_critical_one_names_both() {
    let text = with("integrator", "time_step_s = 1e-6");
    let e = errors(&text);
    assert_names(&e, "integrator.time_step_s", line_of(&text, "time_step_s"), &["1e-6", "critical time step"]);
    // Left at its default (3 ns) on a stiff scene: located at the table with a note, not at a
    // line that does not set it.
    let stiff = format!("{TWO}[material]\nbeam_youngs_modulus_pa = 6e14\n");
    let e = errors(&stiff);
    let err = e.get("integrator.time_step_s").unwrap();
    assert_eq!(err.location.as_deref(), Some("bad.toml (not set: the default applies)"), "{e}");
}

#[test]
fn an_end_that_cannot_be_reached_is_refused() {
    let text = with("end", "quiet_time_s = 1e-3\nmax_time_s = 1e-4");
    assert_names(
        &errors(&text),
        "end.quiet_time_s",
        line_of(&text, "quiet_time_s"),
        &["0.001", "at most end.max_time_s"],
    );
    // 10⁹ s at 3 ns is 3·10¹⁷ steps, beyond the 2⁵³ the f64 clock resolves.
    let text = with("end", "time_s = 1e9");
    assert_names(&errors(&text), "end.time_s", line_of(&text, "time_s"), &["1000000000", "steps"]);
}

#[test]
fn overlapping_spheres_are_reported_with_their_indices() {
    // Centres 0.4 mm apart at radius 0.25 mm: an overlap of 0.1 mm = 0.4 R.
    let text = TWO.replace("[0.0, 0.0, 2e-3]", "[0.0, 0.0, 1.4e-3]");
    let e = errors(&text);
    // Not set in the text: located at the [particles] table that holds the spheres.
    let err = e.get("particles.max_initial_overlap_fraction").unwrap_or_else(|| panic!("{e}"));
    let s = err.to_string();
    assert!(s.contains("(0, 1) by 0.4000 R_min") && s.contains("1 pair(s)") && s.contains("0.05"), "{s}");
    // A stated larger fraction accepts it, and names the line when it is the one exceeded.
    let stated =
        |t: &str, f: &str| t.replacen("\n", &format!("\n[particles]\nmax_initial_overlap_fraction = {f}\n"), 1);
    build(&Scene::from_toml(&stated(&text, "0.5"), "ok.toml").unwrap()).unwrap();
    assert_names(
        &errors(&stated(&text, "0.3")),
        "particles.max_initial_overlap_fraction",
        3,
        &["(0, 1) by 0.4000 R_min"],
    );
    assert_names(&errors(&stated(TWO, "1.5")), "particles.max_initial_overlap_fraction", 3, &["1.5", "[0, 1)"]);
}

#[test]
fn the_overlap_check_lists_ten_pairs_and_counts_the_rest() {
    // 30 spheres on a line at 0.9 of contact distance: 29 overlapping neighbours at 0.2 R.
    let mut text = String::new();
    for k in 0..30 {
        text.push_str(&format!(
            "[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [{:e}, 0.0, 1e-3]\n",
            k as f64 * 0.4e-3
        ));
    }
    let s = errors(&text).get("particles.max_initial_overlap_fraction").unwrap().to_string();
    assert!(s.contains("29 pair(s)") && s.contains("(0, 1)") && s.contains("and 19 more"), "{s}");
    assert!(!s.contains("(10, 11)"), "{s}");
}

#[test]
fn a_beam_to_a_missing_particle_is_refused() {
    let text = TWO.replace("j = 1", "j = 7");
    assert_names(&errors(&text), "beams.beam[0].j", line_of(&text, "j = 7"), &["7", "0..2"]);
}

#[test]
fn a_beam_joining_a_particle_to_itself_is_refused() {
    let text = TWO.replace("j = 1", "j = 0");
    assert_names(
        &errors(&text),
        "beams.beam[0]",
        line_of(&text, "[[beams.beam]]"),
        &["(0, 0)", "two different particles"],
    );
}

#[test]
fn a_repeated_beam_either_way_round_is_refused() {
    let text = format!("{TWO}[[beams.beam]]\ni = 1\nj = 0\n");
    let line = text.lines().enumerate().filter(|(_, l)| l.starts_with("[[beams.beam]]")).nth(1).unwrap().0 + 1;
    assert_names(&errors(&text), "beams.beam[1]", line, &["(1, 0)", "a pair not listed before"]);
}

/// A specimen of `n` spheres on a line, touching, with `beams`; returns its folder.
fn line_specimen(name: &str, n: usize, beams: Vec<[u32; 2]>) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("validation").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let s = Specimen {
        radius_m: vec![0.25e-3; n],
        pos_m: (0..n).map(|k| [k as f64 * 0.5e-3, 0.0, 0.0]).collect(),
        beams,
        strain_threshold: None,
        bending_threshold_rad: None,
    };
    write_specimen(&dir, &s, &SpecimenMeta { seed: 1, build_params: serde_json::json!({}) }).unwrap();
    dir
}

#[test]
fn a_specimen_with_repeated_beams_is_refused_listing_them_all() {
    let dir = line_specimen("repeats", 4, vec![[0, 1], [1, 2], [1, 0], [2, 3], [3, 2], [2, 1]]);
    let e = sonofrag::specimen::file::read_specimen(&dir).unwrap_err().to_string();
    assert!(e.contains("3 bad beam(s)") && e.contains("beams[2] = [1, 0]") && e.contains("beams[5] = [2, 1]"), "{e}");
    let text = format!("[particles]\nspecimen = {:?}\n", dir.display().to_string());
    assert_names(&errors(&text), "particles.specimen", 2, &["beams[4] = [3, 2]", "beam 3 joins it already"]);
}

#[test]
fn an_explicit_beam_repeating_a_specimen_beam_is_refused() {
    let dir = line_specimen("explicit-repeat", 3, vec![[0, 1], [1, 2]]);
    let text = format!("[particles]\nspecimen = {:?}\n[[beams.beam]]\ni = 2\nj = 1\n", dir.display().to_string());
    assert_names(&errors(&text), "beams.beam[0]", 3, &["[2, 1]", "beam 1 joins it already"]);
}

#[test]
fn the_specimen_hash_is_checked_against_the_scene() {
    let dir = line_specimen("hash", 3, vec![[0, 1], [1, 2]]);
    let hash = sonofrag::specimen::file::read_specimen(&dir).unwrap().content_hash;
    let scene = |h: &str| format!("[particles]\nspecimen = {:?}\nspecimen_hash = \"{h}\"\n", dir.display().to_string());
    let right = sonofrag::specimen::file::hash_string(hash);
    build(&Scene::from_toml(&scene(&right), "ok.toml").unwrap()).unwrap();
    let wrong = sonofrag::specimen::file::hash_string(hash ^ 1);
    assert_names(&errors(&scene(&wrong)), "particles.specimen_hash", 3, &[&wrong, &right, "another specimen"]);
    assert_names(&errors(&scene("md5:1234")), "particles.specimen_hash", 3, &["md5:1234", "16 hex digits"]);
}

#[test]
fn the_shipped_scenes_state_the_right_specimen_hash() {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    for name in ["default.toml", "default-shear3.toml", "reduced-145.toml", "reduced-200.toml"] {
        let scene = Scene::load(&scenes.join(name)).unwrap();
        assert!(scene.particles.specimen_hash.is_some(), "{name} states no specimen_hash");
        // build() refuses a mismatch, so a built scene has the hash it states.
        let b = build(&scene).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(b.specimen_hash.map(sonofrag::specimen::file::hash_string), scene.particles.specimen_hash);
    }
}

#[test]
fn an_unknown_key_gets_the_line_and_the_nearest_key() {
    let text = with("target", "amplitued_m = 1e-6");
    let s = errors(&text).to_string();
    assert!(s.contains(&format!("bad.toml line {}", line_of(&text, "amplitued_m"))), "{s}");
    assert!(s.contains("did you mean `amplitude_m`?"), "{s}");
}

/// Several problems in one scene are all reported, each with its own line.
const MANY: &str = "\
name = \"many\"
[[particles.sphere]]
radius_m = 0.25e-3
position_m = [0.0, 0.0, 1e-3]
[[particles.sphere]]
radius_m = 0.25e-3
position_m = [0.0, 0.0, 1.3e-3]
[[beams.beam]]
i = 0
j = 0
[material]
particle_density_kg_per_m3 = 0.0
beam_diameter_m = -1e-3
[failure]
weibull_shape = -3.0
[target]
kind = \"vibrating\"
period_s = -1e-6
[end]
quiet_time_s = 1e-3
max_time_s = 1e-4
";

#[test]
fn every_problem_of_a_scene_is_reported_at_once() {
    let e = errors(MANY);
    let expect = [
        ("beams.beam[0]", line_of(MANY, "[[beams.beam]]")),
        ("material.particle_density_kg_per_m3", line_of(MANY, "particle_density")),
        ("material.beam_diameter_m", line_of(MANY, "beam_diameter_m")),
        ("failure.weibull_shape", line_of(MANY, "weibull_shape")),
        ("target.period_s", line_of(MANY, "period_s")),
        ("end.quiet_time_s", line_of(MANY, "quiet_time_s")),
        // The overlap (0.2 mm of 0.25 mm) is found in the same pass, after the range checks.
        ("particles.max_initial_overlap_fraction", 2),
    ];
    for (field, line) in expect {
        assert_names(&e, field, line, &[]);
    }
    assert_eq!(e.0.len(), expect.len(), "{e}");
}

#[test]
fn check_prints_every_problem_and_fails() {
    let dir = cli::out_dir("validation-check");
    let path = cli::write_scene(&dir, MANY);
    let out = std::process::Command::new(cli::bin()).arg("check").arg(&path).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("7 problem(s)"), "{stderr}");
    for field in ["beams.beam[0]", "material.particle_density_kg_per_m3", "failure.weibull_shape", "end.quiet_time_s"] {
        assert!(stderr.contains(field), "{field} missing from:\n{stderr}");
    }
    assert!(
        stderr.contains(&format!("{} line 12: material.particle_density_kg_per_m3 = 0", path.display())),
        "{stderr}"
    );
    // A good scene passes and prints its counts.
    let good = cli::write_scene(&dir, TWO);
    let out = std::process::Command::new(cli::bin()).arg("check").arg(&good).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("ok (2 particles, 1 beams"));
}

/// Every impact scene shipped in `scenes/` loads and builds, its specimen hash included (the sweep
/// and study files there have their own format and tests, tests/sweep.rs).
#[test]
fn every_shipped_scene_builds() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            !name.starts_with("sweep-") && !name.starts_with("study-")
        })
        .collect();
    scenes.sort();
    assert!(scenes.len() >= 7, "{scenes:?}");
    for path in &scenes {
        let built = Scene::load(path).and_then(|s| build(&s)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!built.particles.is_empty(), "{}", path.display());
    }
}
