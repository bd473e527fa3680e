//! The measurement methods of `sonofrag calibrate` (src/calibrate) against analytic values:
//! the modulus, Poisson ratio and failure of a simple cubic beam lattice in tension, the front
//! speed of a straight beam chain, and the Hertz contact time of one sphere on the plate.

use sonofrag::calibrate::{ImpactOptions, TensionOptions, impact, tension, tension_scene};
use sonofrag::engine::simulation::Simulation;
use sonofrag::scene::{Scene, build};
use sonofrag::specimen::Specimen;
use sonofrag::specimen::file::{SpecimenMeta, write_specimen};

const SPACING_M: f64 = 0.5e-3;
/// Table I beams (model.md §2.3): E_b = 6 GPa, d_b = 0.5 mm.
const BEAM_E_PA: f64 = 6e9;
const BEAM_D_M: f64 = 0.5e-3;
const DENSITY: f64 = 3000.0;

fn beam_area_m2() -> f64 {
    std::f64::consts::PI * BEAM_D_M * BEAM_D_M / 4.0
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("sonofrag-calibrate-{name}-{}", std::process::id()))
}

/// An n[0]×n[1]×n[2] simple cubic lattice of touching spheres (radius a/2) bonded to its 6
/// nearest neighbours, with every beam's thresholds fixed: strain `eps_th`, bending 1 rad (so
/// that only stretching can break a beam).
fn cubic_bar(n: [usize; 3], eps_th: f64) -> Specimen {
    let index = |a: usize, b: usize, c: usize| ((a * n[1]) + b) * n[2] + c;
    let mut s = Specimen::default();
    for a in 0..n[0] {
        for b in 0..n[1] {
            for c in 0..n[2] {
                s.pos_m.push([a, b, c].map(|k| k as f64 * SPACING_M));
                s.radius_m.push(0.5 * SPACING_M);
                for (da, db, dc) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                    let (a2, b2, c2) = (a + da, b + db, c + dc);
                    if a2 < n[0] && b2 < n[1] && c2 < n[2] {
                        s.beams.push([index(a, b, c) as u32, index(a2, b2, c2) as u32]);
                    }
                }
            }
        }
    }
    s.strain_threshold = Some(vec![eps_th; s.beams.len()]);
    s.bending_threshold_rad = Some(vec![1.0; s.beams.len()]);
    s
}

fn base(toml_text: &str) -> Scene {
    Scene::from_toml(toml_text, "test scene").unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn tension_of_a_cubic_lattice_gives_the_analytic_modulus_poisson_ratio_and_failure() {
    // Along the bar axis each cell of area a² carries one beam of stiffness k = E_b·A_b/l0 with
    // l0 = a, so σ = k·ε·a/a² and E_eff = E_b·A_b/a² = 6 GPa·π/4 = 4.712 GPa. The lateral beams
    // neither stretch nor turn under axial strain (the chords stay put), so ν = 0 exactly; and
    // every axial beam has the same strain, so all break together at ε = ε_th = 0.01, at the peak
    // stress E_eff·ε_th.
    let eps_th = 0.01;
    let dir = temp_dir("bar");
    write_specimen(
        &dir,
        &cubic_bar([12, 6, 6], eps_th),
        &SpecimenMeta { seed: 0, build_params: serde_json::json!({}) },
    )
    .unwrap();
    let scene = tension_scene(&base("[particles]\n[integrator]\ntime_step_s = 1e-8\n"), &dir).unwrap();
    let built = build(&scene).unwrap_or_else(|e| panic!("{e}"));
    // 200 s⁻¹ loads to ε_th in 50 µs, 16 axial transits of the 5.5 mm bar at c = a√(k/m) = 1732 m/s.
    let o = TensionOptions { strain_rate_per_s: 200.0, clamp_thickness_m: 0.6e-3, ..Default::default() };
    let m = tension::run(built, &o, &indicatif::ProgressBar::hidden()).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let e_eff = BEAM_E_PA * beam_area_m2() / (SPACING_M * SPACING_M);
    println!(
        "E = {:.6e} Pa (analytic {e_eff:.6e}), ν = {:.3e}, ε_f = {:.5}, σ_f = {:.4e} Pa, {} steps",
        m.youngs_modulus_pa, m.poisson_ratio, m.failure_strain, m.strength_pa, m.steps
    );
    assert_eq!((m.axis_index, m.clamped_particles, m.mid_plane_beams), (0, 4 * 36, 36));
    // Starting from the uniform-strain velocity field, the lattice strains uniformly with no
    // inertial stress; what remains is Gear's start-up and the geometric non-linearity of the
    // beam law (the stress uses the reference area, the strain the reference length), both far
    // below 0.1 %.
    assert!((m.youngs_modulus_pa / e_eff - 1.0).abs() < 1e-3, "E = {:e}", m.youngs_modulus_pa);
    assert!(m.poisson_ratio.abs() < 1e-3, "ν = {}", m.poisson_ratio);
    // The mass-equivalent cross-section: on this lattice the sphere volume over (π/6·n·a) is
    // exactly the n_y·n_z·a² of the surface box, so the only error is the probe's solid fraction
    // (a sphere of radius 0.8·3a = 2.4a over the lattice, spheres it cuts counted exactly), which
    // scatters by a few per cent about π/6 with the probe's position on the lattice; 5 % is that.
    println!(
        "solid fraction {:.4} (lattice π/6 = {:.4}); mass-equivalent area {:.4e} m², box {:.4e} m²",
        m.bulk_solid_fraction,
        std::f64::consts::PI / 6.0,
        m.mass_equivalent_area_m2,
        m.area_m2
    );
    assert!((m.bulk_solid_fraction / (std::f64::consts::PI / 6.0) - 1.0).abs() < 0.05);
    assert!((m.mass_equivalent_area_m2 / m.area_m2 - 1.0).abs() < 0.05);
    assert!(
        (m.youngs_modulus_mass_equivalent_pa * m.mass_equivalent_area_m2 / (m.youngs_modulus_pa * m.area_m2) - 1.0)
            .abs()
            < 1e-12
    );
    // The peak is the last sample before the break: at most one sample interval early,
    // ε̇·20·Δt = 4e-5, i.e. 0.4 % of ε_th; 1 % leaves room for the Gear predicted state at
    // which the criterion is checked.
    assert!(m.failed);
    assert!(m.broken_beams > 0 && m.broken_by_strain == m.broken_beams, "only stretching can break these beams");
    assert!((m.failure_strain / eps_th - 1.0).abs() < 0.01, "ε_f = {}", m.failure_strain);
    assert!((m.strength_pa / (e_eff * eps_th) - 1.0).abs() < 0.01, "σ_f = {:e}", m.strength_pa);
}

#[test]
fn the_front_in_a_beam_chain_travels_at_the_long_wave_speed() {
    // A chain of N spheres at spacing l0 along z, bonded by Table I beams; its first sphere is
    // clamped and moves up at 1 m/s. Long waves travel at c = l0·√(k/m), k = E_b·A_b/l0:
    // 1732 m/s (model.md §10.4).
    let n = 160;
    let mut toml_text = String::from(
        "[interactions]\nbeam_failure = false\nplate_contact = false\n[target]\nkind = \"none\"\n\
         [integrator]\ntime_step_s = 1e-8\n",
    );
    for k in 0..n {
        toml_text +=
            &format!("[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, {:e}]\n", k as f64 * SPACING_M);
    }
    for k in 0..n - 1 {
        toml_text += &format!("[[beams.beam]]\ni = {k}\nj = {}\n", k + 1);
    }
    let mut b = build(&base(&toml_text)).unwrap_or_else(|e| panic!("{e}"));
    let v0 = 1.0;
    b.particles.vel[0].z = v0;
    b.loads.fixed.push(0);
    let mut sim = Simulation::new(b.physics, b.particles, b.beams, b.loads);
    let stations = (1..n).map(|k| (k as f64 * SPACING_M, vec![k as u32])).collect();
    // The default criterion of the ball measurement: |Δv| ≥ 10⁻³ of the reference speed.
    let fraction = ImpactOptions::default().threshold_fraction_of_impact_velocity;
    let mut front = impact::FrontTracker::new(&sim, stations, fraction * v0);
    while !front.all_arrived() && sim.step < 20_000 {
        sim.step().unwrap();
        front.observe(&sim);
    }
    let m = front.result([20.0 * SPACING_M, 140.0 * SPACING_M]).unwrap();
    let mass = DENSITY * 4.0 / 3.0 * std::f64::consts::PI * (0.5 * SPACING_M).powi(3);
    let c = SPACING_M * (BEAM_E_PA * beam_area_m2() / SPACING_M / mass).sqrt();
    println!("front speed {:.2} m/s, long-wave c = {c:.2} m/s, r² = {:.6}", m.speed_m_per_s, m.fit.r_squared);
    // The front of a discrete chain is an Airy-shaped head that widens as n^{1/3}; a fixed
    // threshold crosses it ahead of the long-wave arrival n·l0/c by a lead that grows with n, so
    // the fitted speed is biased upwards, the more the lower the threshold. An independent
    // integration of the same chain (numpy, unit masses and springs, velocity Verlet at
    // Δt = 0.01/ω0, the same criterion and stations 20–140) gives 1.0373·c at 10⁻³ (1.0244·c at
    // 10⁻²): that bias belongs to the method, and the engine must reproduce it. 1.02–1.055 c
    // brackets it with about 1.5 % either side.
    assert_eq!(fraction, 1e-3, "the bias quoted above is for the 10⁻³ criterion");
    assert!(m.speed_m_per_s >= c * 1.02 && m.speed_m_per_s <= c * 1.055, "speed {} m/s", m.speed_m_per_s);
}

#[test]
fn the_contact_time_of_one_sphere_on_the_plate_is_the_hertz_time() {
    // One sphere, radius 0.25 mm, onto the static plate at 1 m/s, no damping: the Hertz contact
    // time t_c = 2.943·δ_max/v with the plate's E* (model.md §10.3), 1/E* = (1−ν_p²)/E_p +
    // (1−ν_w²)/E_w.
    let (r, v): (f64, f64) = (0.25e-3, 1.0);
    let toml_text = format!(
        "[interactions]\ndamping = false\n[integrator]\ntime_step_s = 2e-9\n\
         [[particles.sphere]]\nradius_m = {r:e}\nposition_m = [0.0, 0.0, {:e}]\nvelocity_m_per_s = [0.0, 0.0, {:e}]\n",
        r + 1e-7,
        -v
    );
    let scene = base(&toml_text);
    let (m_p, t) = (&scene.material, &scene.target);
    let e_star = 1.0
        / ((1.0 - m_p.particle_poisson_ratio.powi(2)) / m_p.particle_youngs_modulus_pa
            + (1.0 - t.poisson_ratio.powi(2)) / t.youngs_modulus_pa);
    let mass = m_p.particle_density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let t_c = impact::hertz_contact_time_s(mass, r, e_star, v);
    let built = build(&scene).unwrap_or_else(|e| panic!("{e}"));
    let o = ImpactOptions { impact_velocity_m_per_s: v, max_time_s: 3.0 * t_c, ..Default::default() };
    let m = impact::run(built, &o, true, &indicatif::ProgressBar::hidden()).unwrap();
    let c = m.contact.unwrap();
    println!("contact time {:.6e} s, Hertz {t_c:.6e} s", c.contact_time_s);
    assert!(m.wave.is_none(), "one sphere gives no front fit");
    // Δt ≈ t_c/1700: the first and last evaluations with force bracket the contact to within
    // 2Δt = 0.12 %; the engine itself matches Hertz to far better (tests/hertz.rs). 0.5 %.
    assert!((c.contact_time_s / t_c - 1.0).abs() < 5e-3, "t_c = {:e} s against {t_c:e} s", c.contact_time_s);
    assert!((c.touching_time_s - c.contact_time_s).abs() <= 2e-9 * 1.01, "no chatter in a single contact");
}

#[test]
fn bad_options_name_the_field_value_and_range() {
    let o = TensionOptions { strain_rate_per_s: -1.0, ..Default::default() };
    let e = o.validate().unwrap_err().to_string();
    assert!(e.contains("tension.strain_rate_per_s") && e.contains("-1") && e.contains("> 0"), "{e}");
    let o = TensionOptions { window_fraction_of_failure_strain: [0.6, 0.2], ..Default::default() };
    assert!(o.validate().unwrap_err().to_string().contains("window_fraction_of_failure_strain"));
    let o = ImpactOptions { threshold_fraction_of_impact_velocity: 1.5, ..Default::default() };
    let e = o.validate().unwrap_err().to_string();
    assert!(e.contains("threshold_fraction_of_impact_velocity") && e.contains("1.5"), "{e}");
    // A check without its specimen is an error naming the flag.
    let e = sonofrag::calibrate::calibrate(&sonofrag::calibrate::CalibrateOptions {
        only: Some(sonofrag::calibrate::Check::Tension),
        ..Default::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("--bar"), "{e}");
}

/// Writes the lattice–Delaunay stand-in specimens (a 16 mm ball and a 16×8×8 mm bar cut from a
/// simple cubic lattice of bi-disperse spheres at spacing D1 = 0.5 mm, bonded on the Delaunay
/// edges of the cut, centres jittered by 10⁻³ spacing) into `$SONOFRAG_STANDIN_DIR/{ball,bar}`. Not a check: run by hand with
/// `SONOFRAG_STANDIN_DIR=DIR cargo test --profile quick -j 1 --test calibrate -- --ignored write_lattice_stand_in`.
#[test]
#[ignore]
fn write_lattice_stand_in_specimens() {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use sonofrag::specimen::delaunay::delaunay;
    use sonofrag::specimen::lattice::{Containment, LatticeParams, TrimRegion, cubic_lattice, trim};
    let Ok(out) = std::env::var("SONOFRAG_STANDIN_DIR") else {
        panic!("set SONOFRAG_STANDIN_DIR");
    };
    let out = std::path::PathBuf::from(out);
    let seed = 1;
    let params = LatticeParams { n_per_side: 34, d1_m: 0.5e-3, d2_over_d1: 0.95, spacing_m: 0.5e-3, seed };
    let lattice = cubic_lattice(&params).unwrap();
    // The lattice has an even number of sites per side, centred on the origin: shift by half a
    // spacing so that a site sits at the centre and the cut is symmetric.
    let c = [0.5 * params.spacing_m; 3];
    for (name, region) in [
        ("ball", TrimRegion::Sphere { centre_m: c, diameter_m: 16e-3 }),
        ("bar", TrimRegion::Box { centre_m: c, size_m: [16e-3, 8e-3, 8e-3] }),
    ] {
        let (mut s, _) = trim(&lattice, &region, Containment::Centre).unwrap();
        // Qhull finds numerically flat tetrahedra on the exact lattice cut (the flat faces of the
        // bar, cospherical cells): move every centre by up to 10⁻³ spacing, seeded, before the
        // triangulation. The beams are made unstressed at these positions anyway.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for p in &mut s.pos_m {
            for x in p.iter_mut() {
                *x += 1e-3 * params.spacing_m * (2.0 * rng.random::<f64>() - 1.0);
            }
        }
        s.beams = delaunay(&s.pos_m, seed).unwrap().edges;
        let meta = SpecimenMeta {
            seed,
            build_params: serde_json::json!({
                "stand_in": "simple cubic lattice + trim + Delaunay edges (not the paper's packing)",
                "lattice": params, "region": region, "containment": "centre"
            }),
        };
        write_specimen(&out.join(name), &s, &meta).unwrap();
        println!("{name}: {} particles, {} beams", s.n_particles(), s.n_beams());
    }
}

/// `calibrate --fit` recovers the beam modulus and the strain scale that made the targets. On the
/// 12×6×6 cubic lattice above with drawn thresholds (Weibull k = 50, so nearly equal), the bar's
/// E is E_b·A_b/a² and its strength ≈ E·ε_f with ε_f ∝ ε0, so (E, σ) determine (E_b, ε0). The
/// targets are the measurements of a run at E_b = 6 GPa, ε0 = 0.02, each with a 1 % band; the
/// fit starts at (3 GPa, 0.01).
#[test]
fn calibrate_fit_recovers_the_parameters_a_bar_was_measured_with() {
    use sonofrag::calibrate::CalibrateOptions;
    use sonofrag::calibrate::inverse::{FitSpec, fit, read_spec};
    let dir = temp_dir("fit");
    let mut bar = cubic_bar([12, 6, 6], 0.0);
    (bar.strain_threshold, bar.bending_threshold_rad) = (None, None);
    let bar_dir = dir.join("bar");
    write_specimen(&bar_dir, &bar, &SpecimenMeta { seed: 0, build_params: serde_json::json!({}) }).unwrap();
    let scene_path = dir.join("scene.toml");
    std::fs::write(&scene_path, "[particles]\n[integrator]\ntime_step_s = 1e-8\n[failure]\nweibull_shape = 50.0\n")
        .unwrap();
    let tension = TensionOptions { strain_rate_per_s: 200.0, clamp_thickness_m: 0.6e-3, ..Default::default() };
    // The truth.
    let truth =
        base("[particles]\n[integrator]\ntime_step_s = 1e-8\n[failure]\nweibull_shape = 50.0\nstrain_scale = 0.02\n");
    let built = build(&tension_scene(&truth, &bar_dir).unwrap()).unwrap_or_else(|e| panic!("{e}"));
    let m = tension::run(built, &tension, &indicatif::ProgressBar::hidden()).unwrap();
    println!("truth: E = {:.6e} Pa, σ = {:.6e} Pa, ε_f = {:.5}", m.youngs_modulus_pa, m.strength_pa, m.failure_strain);
    let fit_path = dir.join("fit.toml");
    std::fs::write(
        &fit_path,
        format!(
            "scene = \"scene.toml\"\nbar = \"bar\"\nmaterial_out = \"fitted.toml\"\nmax_bar_runs = 25\n\
             converged_residual = 0.1\n\
             [[free]]\nparameter = \"material.beam_youngs_modulus_pa\"\nmin = 2e9\nmax = 12e9\nstart = 3e9\n\
             [[free]]\nparameter = \"failure.strain_scale\"\nmin = 0.005\nmax = 0.03\nstart = 0.01\n\
             [targets]\nyoungs_modulus_pa = {{ value = {e:e}, tolerance = {de:e} }}\n\
             strength_pa = {{ value = {s:e}, tolerance = {ds:e} }}\n",
            e = m.youngs_modulus_pa,
            de = 0.01 * m.youngs_modulus_pa,
            s = m.strength_pa,
            ds = 0.01 * m.strength_pa
        ),
    )
    .unwrap();
    let spec: FitSpec = read_spec(&fit_path).unwrap();
    let options = CalibrateOptions { tension, command_line: vec!["test".into()], ..Default::default() };
    let report = fit(spec, &fit_path, &options).unwrap_or_else(|e| panic!("{e}"));
    println!("{}", report.table());
    let value = |k: usize| report.parameters[k].value;
    // Converged to 0.1 of a 1 % band: 0.1 % in E and σ, hence 0.1 % in E_b and ~0.2 % in ε0;
    // 1 % leaves room for the weak non-linearity of σ(ε0) (the order of the breaks).
    assert_eq!(report.stop_reason, "converged", "{}", report.table());
    assert!((value(0) / 6e9 - 1.0).abs() < 0.01, "E_b = {:e}", value(0));
    assert!((value(1) / 0.02 - 1.0).abs() < 0.01, "ε0 = {}", value(1));
    assert!(report.bar_runs <= 25 && report.bar_runs == report.history.len());
    // The material file holds the fitted values and its provenance.
    let text = std::fs::read_to_string(dir.join("fitted.toml")).unwrap();
    let back: Scene = Scene::from_toml(&format!("[particles]\n{text}"), "fitted").unwrap();
    assert_eq!(back.material.beam_youngs_modulus_pa, value(0));
    assert_eq!(back.failure.strain_scale, value(1));
    assert!(text.contains("# target youngs_modulus_pa") && text.contains("calibrate --fit"), "{text}");
    // The sensitivities have the sign of the physics: E rises with E_b.
    assert!(report.parameters[0].sensitivity[0].1 > 0.0);

    // A fit file naming a parameter the fit cannot free is refused, naming it.
    std::fs::write(
        &fit_path,
        "bar = \"bar\"\nmaterial_out = \"x.toml\"\n[[free]]\nparameter = \"material.colour\"\nmin = 0\nmax = 1\n",
    )
    .unwrap();
    let e = read_spec(&fit_path).err().unwrap().to_string();
    assert!(
        e.contains("free[0].parameter") && e.contains("material.colour") && e.contains("failure.strain_scale"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The same material everywhere: the default scene and every impact scene built on the packed
/// specimens carry the `[material]`, `[failure]` and `[contact]` that `calibrate --fit` wrote to
/// materials/c08-lean-concrete.toml (the sweeps take theirs from default.toml).
#[test]
fn every_impact_scene_uses_the_fitted_material() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("materials/c08-lean-concrete.toml")).unwrap();
    let fitted = Scene::from_toml(&format!("[particles]\n{text}"), "fitted").unwrap();
    let sections = |s: &Scene| {
        (
            toml::to_string(&s.material).unwrap(),
            toml::to_string(&s.failure).unwrap(),
            toml::to_string(&s.contact).unwrap(),
        )
    };
    for name in ["default.toml", "default-verlet.toml", "example.toml", "reduced-145.toml", "reduced-200.toml"] {
        let scene = Scene::load(&root.join("scenes").join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(sections(&scene), sections(&fitted), "scenes/{name} departs from the fitted material");
    }
}
