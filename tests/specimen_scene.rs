//! A scene can take its particles and beams from a specimen file.

mod common;

use sonofrag::specimen::Specimen;
use sonofrag::specimen::delaunay::delaunay;
use sonofrag::specimen::file::{SpecimenMeta, write_specimen};

#[test]
fn a_scene_runs_a_specimen_file_with_its_beams() {
    // A small Delaunay-bonded cube of 5³ particles at spacing 0.5 mm, radius 0.25 mm.
    let mut pos = Vec::new();
    for a in 0..5 {
        for b in 0..5 {
            for c in 0..5 {
                pos.push([a as f64 * 0.5e-3, b as f64 * 0.5e-3, c as f64 * 0.5e-3]);
            }
        }
    }
    let edges = delaunay(&pos, 1).unwrap().edges;
    let specimen = Specimen {
        radius_m: vec![0.25e-3; pos.len()],
        pos_m: pos,
        beams: edges.clone(),
        strain_threshold: None,
        bending_threshold_rad: None,
    };
    let dir = std::env::temp_dir().join(format!("sonofrag-specimen-scene-{}", std::process::id()));
    write_specimen(&dir.join("cube"), &specimen, &SpecimenMeta { seed: 1, build_params: serde_json::json!({}) })
        .unwrap();
    let scene_path = dir.join("scene.toml");
    std::fs::write(
        &scene_path,
        "[particles]\nspecimen = \"cube\"\nimpact_velocity_m_per_s = 20.0\ngap_m = 1e-6\n[target]\nkind = \"static\"\n",
    )
    .unwrap();
    let scene = sonofrag::scene::Scene::load(&scene_path).unwrap();
    let b = sonofrag::scene::build(&scene).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(b.particles.len(), 125);
    assert_eq!(b.beams.len(), edges.len());
    // Placed with the lowest sphere surface gap_m above the plate, moving down at 20 m/s.
    let lowest = (0..125).map(|i| b.particles.pos[i].z - b.particles.radius[i]).fold(f64::INFINITY, f64::min);
    assert!((lowest - 1e-6).abs() < 1e-15, "lowest surface at {lowest:e} m");
    assert!(b.particles.vel.iter().all(|v| v.z == -20.0));
    // A random rotation (model.md §7 step 9) is rigid: every beam keeps its rest length to
    // round-off (1e-12 relative, a few ulps of the rotated coordinates), and two seeds give two
    // different impact points, i.e. different centre offsets of the lowest particle.
    let lowest_particle = |b: &sonofrag::scene::BuiltScene| {
        (0..b.particles.len()).min_by(|&i, &j| b.particles.pos[i].z.total_cmp(&b.particles.pos[j].z)).unwrap()
    };
    let mut rotated = Vec::new();
    for seed in [2, 3] {
        std::fs::write(
            &scene_path,
            format!(
                "seed = {seed}\n[particles]\nspecimen = \"cube\"\nrandom_rotation = true\nimpact_velocity_m_per_s = 20.0\n\
                 [target]\nkind = \"static\"\n"
            ),
        )
        .unwrap();
        let r = sonofrag::scene::build(&sonofrag::scene::Scene::load(&scene_path).unwrap()).unwrap();
        for k in 0..r.beams.len() {
            assert!((r.beams.rest_length[k] - b.beams.rest_length[k]).abs() <= 1e-12 * b.beams.rest_length[k]);
        }
        let lowest = (0..125).map(|i| r.particles.pos[i].z - r.particles.radius[i]).fold(f64::INFINITY, f64::min);
        assert!((lowest - 1e-6).abs() < 1e-15, "rotated: lowest surface at {lowest:e} m");
        rotated.push(lowest_particle(&r));
    }
    assert!(rotated[0] != rotated[1] || rotated[0] != lowest_particle(&b), "rotations left the impact point alone");
    // Rotation is only for a specimen source.
    std::fs::write(&scene_path, "[particles]\nrandom_rotation = true\n[particles.lattice_ball]\n").unwrap();
    let e = sonofrag::scene::build(&sonofrag::scene::Scene::load(&scene_path).unwrap()).err().unwrap();
    assert!(e.names("particles.random_rotation"), "{e}");
    // A missing specimen folder is an error naming the field.
    std::fs::write(&scene_path, "[particles]\nspecimen = \"missing\"\n").unwrap();
    let e = sonofrag::scene::build(&sonofrag::scene::Scene::load(&scene_path).unwrap()).err().unwrap();
    assert!(e.names("particles.specimen"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scene_analysis_options_are_checked_with_the_field() {
    // The scene's [analysis] section reaches the analysis stages; a bad value is a scene error
    // naming the field and the allowed range, and an unknown key is a parse error.
    let bad = "[particles.lattice_ball]\n[analysis]\nmass_bins_per_decade = 0\n";
    let scene = sonofrag::scene::Scene::from_toml(bad, "t").unwrap();
    let e = sonofrag::scene::build(&scene).err().unwrap();
    assert!(e.names("analysis.mass_bins_per_decade"), "{e}");
    assert!(e.to_string().contains("1..=1000"), "{e}");
    assert!(sonofrag::scene::Scene::from_toml("[particles.lattice_ball]\n[analysis]\nbins = 3\n", "t").is_err());
    let good = "[particles.lattice_ball]\n[analysis]\nmass_bins_per_decade = 7\n";
    assert_eq!(sonofrag::scene::Scene::from_toml(good, "t").unwrap().analysis.mass_bins_per_decade, 7);
}
