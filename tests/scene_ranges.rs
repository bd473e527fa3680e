//! The documented ranges of scene fields that once passed `check` and then panicked, hung or blew
//! up in the run: each is now a scene error naming the field, the value and the allowed range
//! (docs/decisions.md, "Decisions: reliability").

use sonofrag::scene::{Scene, SceneErrors, build, fmt_number, validate};

/// A 2 mm lattice ball on a static plate at Δt = 3 ns; `extra` adds keys and sections. Keys of
/// [particles] go in `particles`, since TOML sections cannot be reopened.
fn scene(particles: &str, extra: &str) -> String {
    format!(
        "[particles]\n{particles}\n[particles.lattice_ball]\ndiameter_m = 2e-3\n[integrator]\ntime_step_s = 3e-9\n{extra}"
    )
}

fn errors(text: &str) -> SceneErrors {
    validate(&Scene::from_toml(text, "r.toml").unwrap()).expect_err("the scene must be refused")
}

fn valid(text: &str) {
    let s = Scene::from_toml(text, "r.toml").unwrap();
    if let Err(e) = validate(&s) {
        panic!("{text}\nmust pass:\n{e}");
    }
}

/// The error of `field` has `value` and every part of `allowed`, and is the only one of its field.
fn assert_error(e: &SceneErrors, field: &str, value: &str, allowed: &[&str]) {
    let Some(err) = e.get(field) else { panic!("no error names {field}:\n{e}") };
    assert_eq!(err.value, value, "{e}");
    for part in allowed {
        assert!(err.allowed.contains(part), "{field}: {part:?} missing from {:?}", err.allowed);
    }
    assert_eq!(e.0.iter().filter(|x| x.field == field).count(), 1, "one error per field:\n{e}");
}

#[test]
fn analysis_windows_are_bounded_against_the_run() {
    // 1e-300 s windows over the default 400 µs: once a capacity overflow and a hang.
    for field in ["front_window_s", "damage_window_s"] {
        let e = errors(&scene("", &format!("[analysis]\n{field} = 1e-300\n")));
        assert_error(
            &e,
            &format!("analysis.{field}"),
            "1e-300",
            &["at least", "s for a run of 0.0004 s", "table rows"],
        );
        assert_eq!(e.0.len(), 1, "{e}");
    }
    // The bound follows the end: 1 ns front windows pass for a 300 ns run, not for 400 µs.
    valid(&scene("", "[end]\ntime_s = 3e-7\n[analysis]\nfront_window_s = 1e-9\n"));
    let e = errors(&scene("", "[analysis]\nfront_window_s = 1e-13\n"));
    assert_error(&e, "analysis.front_window_s", "1e-13", &["at least 4e-10 s"]);
}

#[test]
fn every_analysis_problem_is_reported() {
    let e = errors(&scene("", "[analysis]\nazimuth_bins = 0\npolar_bins = 0\nfront_window_s = -1\n"));
    assert_error(&e, "analysis.azimuth_bins", "0", &["1..=3600"]);
    assert_error(&e, "analysis.polar_bins", "0", &["1..=3600"]);
    assert_error(&e, "analysis.front_window_s", "-1", &["> 0"]);
    assert_eq!(e.0.len(), 3, "{e}");
}

#[test]
fn check_prints_every_analysis_problem_with_its_line() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("scene_ranges");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("analysis.toml");
    std::fs::write(&path, scene("", "[analysis]\nazimuth_bins = 0\npolar_bins = 0\nfront_window_s = -1\n")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sonofrag")).arg("check").arg(&path).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("3 problem(s)"), "{stderr}");
    for (line, field) in
        [(8, "analysis.azimuth_bins = 0"), (9, "analysis.polar_bins = 0"), (10, "analysis.front_window_s = -1")]
    {
        assert!(stderr.contains(&format!("{} line {line}: {field}", path.display())), "{field}:\n{stderr}");
    }
}

#[test]
fn a_vibrating_plate_is_resolved_and_bounded() {
    let vib =
        |a: &str, p: &str| scene("", &format!("[target]\nkind = \"vibrating\"\namplitude_m = {a}\nperiod_s = {p}\n"));
    // 20 steps of 3 ns at least.
    let e = errors(&vib("1e-5", "1e-300"));
    assert_error(&e, "target.period_s", "1e-300", &["at least 20 time steps", "≥ 6e-8 s", "resolved"]);
    assert_eq!(e.0.len(), 1, "{e}");
    valid(&vib("1e-5", "6e-8"));
    // The amplitude at most 1 cm.
    let e = errors(&vib("1e3", "12e-6"));
    assert_error(&e, "target.amplitude_m", "1000", &["at most 0.01 m", "10–200 µm"]);
    // The plate's peak speed 2πA/T at most 10⁴ m/s: 1 mm at 100 ns is 6.3·10⁴ m/s.
    let e = errors(&vib("1e-3", "1e-7"));
    assert_error(&e, "target.amplitude_m", "0.001", &["with target.period_s = 1e-7 s", "at most 10000 m/s"]);
    // The studied range passes: 200 µm at 1 µs (1.3 km/s).
    valid(&vib("200e-6", "1e-6"));
}

#[test]
fn the_analysis_recorder_needs_frames_and_energies() {
    for (key, why) in [("frame_interval_steps", "frames"), ("energy_interval_steps", "energy samples")] {
        let e = errors(&scene("", &format!("[output]\n{key} = 0\n")));
        assert_error(&e, &format!("output.{key}"), "0", &["at least 1", "\"analysis\"", why, "remove \"analysis\""]);
        valid(&scene("", &format!("[output]\n{key} = 0\nrecorders = [\"mcap\", \"parquet\"]\n")));
    }
    // Without plate samples the damage stage takes the lowest particle: no conflict.
    valid(&scene("", "[output]\ntarget_interval_steps = 0\n"));
}

#[test]
fn speeds_drag_and_gap_have_bounds() {
    let e = errors(&scene("impact_velocity_m_per_s = 1e300", ""));
    assert_error(&e, "particles.impact_velocity_m_per_s", "1e300", &["at most 10000 m/s"]);
    valid(&scene("impact_velocity_m_per_s = 1e4", ""));
    // c·Δt at most 1: 3.3·10⁸ /s at 3 ns.
    let e = errors(&scene("", "[interactions]\nbackground_damping_per_s = 1e300\n"));
    assert_error(&e, "interactions.background_damping_per_s", "1e300", &["at most 333333333.3", "c·Δt", "3e-9 s"]);
    valid(&scene("", "[interactions]\nbackground_damping_per_s = 3e8\n"));
    // A gap of 10³⁰⁰ m put every sphere at one height, reported as an overlap the user never set.
    let s = Scene::from_toml(&scene("gap_m = 1e300", ""), "r.toml").unwrap();
    let e = build(&s).err().expect("refused");
    assert_error(&e, "particles.gap_m", "1e300", &["at most 1 m"]);
    assert!(!e.names("particles.max_initial_overlap_fraction"), "{e}");
    let e = errors(&scene("", "[target]\nheight_m = -1e10\n"));
    assert_error(&e, "target.height_m", "-10000000000", &["in [−1, 1] m"]);
}

#[test]
fn the_end_is_checked_alike_whichever_end_applies() {
    // max_time_s below one step, like time_s.
    let e = errors(&scene("", "[end]\nmax_time_s = 1e-12\nquiet_time_s = 1e-12\n"));
    assert_error(&e, "end.max_time_s", "1e-12", &["at least one time step", "3e-9 s"]);
    let e = errors(&scene("", "[end]\ntime_s = 1e-12\n"));
    assert_error(&e, "end.time_s", "1e-12", &["at least one time step"]);
    // The quiet end's values are checked even when end.time_s applies.
    let e = errors(&scene("", "[end]\ntime_s = 3e-7\nmax_time_s = -1.0\nquiet_time_s = nan\n"));
    assert_error(&e, "end.max_time_s", "-1", &["> 0"]);
    assert_error(&e, "end.quiet_time_s", "NaN", &["> 0"]);
    assert_eq!(e.0.len(), 2, "{e}");
    // One error for one bad field.
    let e = errors(&scene("", "[end]\ntime_s = -1\n"));
    assert_error(&e, "end.time_s", "-1", &["> 0"]);
    assert_eq!(e.0.len(), 1, "{e}");
    // With end.time_s the quiet time may exceed max_time_s: neither is used.
    valid(&scene("", "[end]\ntime_s = 3e-7\nquiet_time_s = 1e-3\nmax_time_s = 1e-4\n"));
}

#[test]
fn numbers_in_messages_are_short() {
    let e = errors(&scene("", "").replace("time_step_s = 3e-9", "time_step_s = 1e-300"));
    // 400 µs in steps of 1e-300 s: once two 300-digit decimals.
    assert_error(&e, "end.max_time_s", "0.0004", &["integrator.time_step_s = 1e-300 s", "≤ 9.007199254740992e-285 s"]);
    let text = e.to_string();
    assert!(!text.contains("0000000000"), "a long decimal in:\n{text}");
    let e = errors(&scene("", "").replace("time_step_s = 3e-9", "time_step_s = -3e-9"));
    assert_error(&e, "integrator.time_step_s", "-3e-9", &["> 0"]);
    // Decimal where it reads well, scientific beyond, and every form reads back exactly.
    for (v, s) in
        [(0.25, "0.25"), (145.0, "145"), (1e-6, "0.000001"), (1e9, "1000000000"), (1e16, "1e16"), (2.5e-7, "2.5e-7")]
    {
        assert_eq!(fmt_number(v), s);
    }
    for v in [1e-300, -3e-9, 0.1 + 0.2, 6.02214076e23, f64::MIN_POSITIVE, f64::MAX] {
        assert_eq!(fmt_number(v).parse::<f64>().unwrap(), v);
    }
}

/// The shipped scenes and the defaults pass the new bounds (the sweep files are another format).
#[test]
fn shipped_scenes_still_pass() {
    valid(&scene("", ""));
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let mut checked = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|x| x == "toml")
            && let Ok(s) = Scene::load(&path)
        {
            validate(&s).unwrap_or_else(|e| panic!("{}:\n{e}", path.display()));
            checked += 1;
        }
    }
    assert!(checked >= 5, "{checked} scenes");
}

/// The errors of a scene that does not even parse.
fn parse_errors(text: &str) -> SceneErrors {
    Scene::from_toml(text, "r.toml").expect_err("the scene must not parse")
}

/// The 1-based line of the first line of `text` that starts with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix}")) + 1
}

#[test]
fn every_unknown_key_is_reported_with_the_range_problems_of_the_rest() {
    // Two misspelt keys, the first in the file in [particles], the second in [output] (which
    // serde meets first: it visits the tables in key order), and one value out of range.
    let text =
        scene("impact_velocity_m_s = 3", "[material]\nparticle_poisson_ratio = 0.7\n[output]\nfinal_stat = true\n");
    let e = parse_errors(&text);
    // Each unknown key: its value as written, its line (column 1) and the nearest known key.
    for (field, value, line_prefix, known) in [
        ("particles.impact_velocity_m_s", "3", "impact_", "impact_velocity_m_per_s"),
        ("output.final_stat", "true", "final_", "final_state"),
    ] {
        let unknown = e.get(field).unwrap_or_else(|| panic!("{field}: {e}"));
        assert_eq!(unknown.value, value);
        let at = format!("r.toml line {}, column 1", line_of(&text, line_prefix));
        assert_eq!(unknown.location.as_deref(), Some(at.as_str()));
        assert!(unknown.allowed.contains(&format!("did you mean `{known}`?")), "{e}");
    }
    assert_error(&e, "material.particle_poisson_ratio", "0.7", &["(−1, 0.5)"]);
    let range = e.get("material.particle_poisson_ratio").unwrap();
    assert_eq!(range.location.as_deref(), Some(format!("r.toml line {}", line_of(&text, "particle_poisson")).as_str()));
    assert_eq!(e.0.len(), 3, "{e}");
    // In the order of the file, the keys first.
    assert_eq!(e.0[0].field, "particles.impact_velocity_m_s", "{e}");
    assert_eq!(e.0[1].field, "output.final_stat", "{e}");
    // The printed form names the field and the value, not "(scene TOML)".
    let printed = e.to_string();
    assert!(printed.contains("3 problem(s)"), "{printed}");
    assert!(printed.contains(": output.final_stat = true: expected a known key"), "{printed}");
    assert!(!printed.contains("(scene TOML)"), "{printed}");
}

#[test]
fn an_unknown_enum_value_is_reported_beside_an_unknown_key() {
    let text =
        scene("", "[output]\nrecorders = [\"mcap\", \"hdf5\"]\nfinal_stat = true\n[target]\nkind = \"wobbly\"\n");
    let e = parse_errors(&text);
    let rec = e.get("output.recorders[1]").unwrap_or_else(|| panic!("{e}"));
    assert_eq!(rec.value, "\"hdf5\"");
    assert!(rec.allowed.contains("`mcap`") && rec.allowed.contains("`analysis`"), "{e}");
    let line = line_of(&text, "recorders");
    assert!(rec.location.as_deref().unwrap().starts_with(&format!("r.toml line {line}, column ")), "{e}");
    let kind = e.get("target.kind").unwrap_or_else(|| panic!("{e}"));
    assert_eq!(kind.value, "\"wobbly\"");
    assert!(kind.allowed.contains("`vibrating`"), "{e}");
    let key = e.get("output.final_stat").unwrap_or_else(|| panic!("{e}"));
    assert!(key.allowed.contains("did you mean `final_state`?"), "{e}");
    // With a type error the scene's values are not all known: no range checks, just these three.
    assert_eq!(e.0.len(), 3, "{e}");
}

#[test]
fn check_prints_every_unknown_key_and_range_problem() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("scene_ranges");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("unknown.toml");
    let text = scene("impact_velocity_m_s = 3", "[output]\nfinal_stat = true\ncheckpoint_interval_s = -1.0\n");
    std::fs::write(&path, &text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sonofrag")).arg("check").arg(&path).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("3 problem(s)"), "{stderr}");
    let at = |prefix: &str| format!("{} line {}", path.display(), line_of(&text, prefix));
    for (prefix, entry) in [
        ("impact_", ", column 1: particles.impact_velocity_m_s = 3"),
        ("final_", ", column 1: output.final_stat = true"),
        ("checkpoint_", ": output.checkpoint_interval_s = -1"),
    ] {
        assert!(stderr.contains(&format!("{}{entry}", at(prefix))), "{entry}:\n{stderr}");
    }
}
