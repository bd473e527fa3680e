//! The analysis stages end to end: a small breaking lattice ball run live through the
//! `Publisher` with the standard analysis stages and an MCAP recorder, then the recording
//! replayed through fresh stages: every analysis table must be byte-identical. Plus physical
//! sanity on the same specimen (more fragments at 200 m/s than at 100 m/s; fragment masses
//! sum to the specimen mass), the multi-run F(m) accumulation, option errors, and the schema
//! file against the code.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use sonofrag::analysis::fragments::{NO_PARENT, fragment_stats};
use sonofrag::analysis::stages::damage::pool_damage_maps;
use sonofrag::analysis::stages::fragments::{table_metadata, write_fragment_table};
use sonofrag::analysis::stages::mass::{
    RunFragments, accumulate_fragment_masses, accumulate_fragment_tables, read_fragment_table,
};
use sonofrag::analysis::tables::{self, TABLES};
use sonofrag::analysis::{AnalysisOptions, standard};
use sonofrag::bus::message::PROGRAM_VERSION;
use sonofrag::bus::{Message, Publisher, RunStart, SimulationTap, Stage};
use sonofrag::record::mcap::{McapOptions, McapRecorder};
use sonofrag::record::replay;

use arrow::array::{Array, Float64Array, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// A 3 mm lattice ball (spacing 0.5 mm) launched at the plate; `v` in m/s. 3 µs covers the
/// first half of the contact (contact time ≈ 31 µs × 3/16 ≈ 6 µs by the D-scaling of model.md §9),
/// which is when the bulk of the beams break.
fn scene(v: f64) -> String {
    common::lattice_ball_scene("analysis-small-ball", 11, 3e-3, v, "")
}

const STEPS: u64 = 1000;

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("analysis_stages").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the scene at `v` for [`STEPS`] steps through a publisher with `stages`; returns the
/// number of broken beams and the particle masses.
fn run(v: f64, stages: Vec<Box<dyn Stage>>) -> (u64, Vec<f64>) {
    let tap = SimulationTap { frame_interval_steps: 100, energy_interval_steps: 10, target_interval_steps: 10 };
    let (sim, broken, report) = common::drive(&scene(v), stages, tap, STEPS);
    assert!(report.is_ok(), "{:?}", report.faults());
    (broken, sim.particles.mass.clone())
}

fn parquet_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".parquet"))
        .collect();
    v.sort();
    v
}

fn f64_column(path: &Path, name: &str) -> Vec<f64> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let mut out = Vec::new();
    for batch in b.build().unwrap() {
        let batch = batch.unwrap();
        let c = batch.column_by_name(name).unwrap().as_any().downcast_ref::<Float64Array>().unwrap().clone();
        out.extend(c.values().iter().copied());
    }
    out
}

fn str_column(path: &Path, name: &str) -> Vec<String> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let mut out = Vec::new();
    for batch in b.build().unwrap() {
        let batch = batch.unwrap();
        let c = batch.column_by_name(name).unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
        out.extend((0..c.len()).map(|i| c.value(i).to_string()));
    }
    out
}

#[test]
fn live_and_replayed_analysis_tables_are_byte_identical() {
    let dir = out_dir("live");
    let mcap = dir.join("run.mcap");
    let options = AnalysisOptions { group_touching_fragments: true, damage_window_s: 1e-6, ..Default::default() };
    let mut stages: Vec<Box<dyn Stage>> = vec![Box::new(McapRecorder::create(&mcap, McapOptions::default()).unwrap())];
    stages.extend(standard(&dir.join("live"), &options).unwrap());
    let (broken, masses) = run(145.0, stages);
    assert!(broken > 0, "the scene must break beams for the test to mean anything");

    let rdir = dir.join("replayed");
    let report = replay::replay(&mcap, standard(&rdir, &options).unwrap(), 4).map_err(|(e, _)| e).unwrap();
    assert!(report.is_ok(), "{:?}", report.faults());

    let live = parquet_files(&dir.join("live"));
    let expected: Vec<String> = {
        let mut v: Vec<String> = TABLES.iter().map(|t| format!("{}.parquet", t.name)).collect();
        v.sort();
        v
    };
    assert_eq!(live, expected, "every analysis table is written");
    assert_eq!(parquet_files(&rdir), live);
    for f in &live {
        let a = std::fs::read(dir.join("live").join(f)).unwrap();
        let b = std::fs::read(rdir.join(f)).unwrap();
        assert!(a == b, "{f} differs between live and replay");
    }

    // Mass conservation: the fragments partition the specimen. Σ of ~100 positive terms of equal
    // magnitude in a different order than the total: relative round-off ≤ 100 ε ≈ 2e-14.
    let frag = dir.join("live").join("fragments.parquet");
    let fm = f64_column(&frag, "mass_kg");
    let total: f64 = masses.iter().sum();
    let sum: f64 = fm.iter().sum();
    assert!((sum - total).abs() <= 1e-13 * total, "Σ fragment masses {sum} vs specimen {total}");
    // Touching groups merge fragments, never split them.
    let touching = f64_column(&dir.join("live").join("fragments_touching.parquet"), "mass_kg");
    assert!(touching.len() <= fm.len() && !touching.is_empty());
    // The per-frame history ends at the final partition.
    let hist = dir.join("live").join("fragment_history.parquet");
    let mmax = f64_column(&hist, "m_max");
    let largest = fm.iter().copied().fold(0.0, f64::max);
    assert_eq!(mmax.len(), 11, "frames at steps 0, 100, …, 1000");
    assert!((mmax[mmax.len() - 1] - largest / total).abs() < 1e-12);
    assert_eq!(mmax[0], 1.0, "one intact ball at the first frame");
    // Summary: the last beam broke before the end, and the fits are recorded with a status.
    let s = dir.join("live").join("analysis_summary.parquet");
    let last = f64_column(&s, "last_break_time_s")[0];
    assert!(last > 0.0 && last <= STEPS as f64 * 3e-9 * (1.0 + 1e-12), "last break at {last}");
    assert_eq!(f64_column(&s, "fragments")[0], fm.len() as f64);
    let status = str_column(&dir.join("live").join("astrom_fit.parquet"), "status");
    assert_eq!(status.len(), 2);
    for c in tables::ANALYSIS_SUMMARY.columns.iter().filter(|c| c.1 == sonofrag::record::parquet::ColType::F64) {
        eprintln!("summary {} = {:?}", c.0, f64_column(&s, c.0)[0]);
    }
    eprintln!(
        "astrom fits: {status:?}; weibull: {:?}",
        str_column(&dir.join("live").join("q3_weibull_fit.parquet"), "status")
    );
    // Energy books close: sources = sinks by construction of the balance_drift row.
    let p = dir.join("live").join("energy_partition.parquet");
    let (e, side) = (f64_column(&p, "energy_j"), str_column(&p, "side"));
    let src: f64 = e.iter().zip(&side).filter(|(_, s)| *s == "source").map(|(e, _)| e).sum();
    let snk: f64 = e.iter().zip(&side).filter(|(_, s)| *s == "sink").map(|(e, _)| e).sum();
    assert!((src - snk).abs() < 1e-12 * src, "sources {src} sinks {snk}");

    // Accumulating the two identical runs doubles every count of the single-run distribution.
    let (h, all) =
        accumulate_fragment_tables(&[frag.clone(), rdir.join("fragments.parquet")], options.mass_bins_per_decade)
            .unwrap();
    let single = f64_column(&dir.join("live").join("mass_distribution.parquet"), "count");
    assert_eq!(h.n_realizations, 2);
    assert_eq!(h.counts.iter().map(|&c| c as f64 / 2.0).collect::<Vec<_>>(), single);
    assert_eq!(all.len(), 2 * fm.len());
}

#[test]
fn more_fragments_at_200_than_at_100_and_145_m_per_s() {
    // Same specimen and seed, same simulated time: from 100 to 200 m/s the impact energy
    // quadruples (1.9× from 145), so more beams break and the ball comes apart into more pieces
    // (C08 §9: M_max falls and N_f rises above threshold). Strict inequalities on N_f are the
    // physical claim; the counts are printed (measured: 11, 13, 26 fragments).
    let mut n = Vec::new();
    let mut maps = Vec::new();
    for v in [100.0, 145.0, 200.0] {
        let dir = out_dir(&format!("v{v}"));
        maps.push(dir.join("damage_map.parquet"));
        let (broken, masses) = run(v, standard(&dir, &AnalysisOptions::default()).unwrap());
        let run = read_fragment_table(&dir.join("fragments.parquet")).unwrap();
        let total: f64 = masses.iter().sum();
        assert!((run.total_mass_kg - total).abs() <= 1e-15 * total);
        eprintln!("v = {v} m/s: {broken} broken beams, {} fragments", run.masses_kg.len());
        n.push(run.masses_kg.len());
    }
    assert!(n[2] > n[0], "N_f(200 m/s) = {} must exceed N_f(100 m/s) = {}", n[2], n[0]);
    assert!(n[2] > n[1], "N_f(200 m/s) = {} must exceed N_f(145 m/s) = {}", n[2], n[1]);

    // The three runs share the specimen, so their damage maps share the bins and pool by
    // summing counts (model.md §8: averaged over realizations). Every initially intact beam lies
    // in some bin (the bins span the bounding sphere), and the pooled counts are the exact sums.
    let beams = sonofrag::scene::build(&sonofrag::scene::Scene::from_toml(&scene(145.0), "beams").unwrap())
        .unwrap()
        .beams
        .len() as u64;
    let pooled = pool_damage_maps(&maps).unwrap();
    let mut initial_sum = 0;
    let mut broken_sum = 0;
    for m in &maps {
        let one = pool_damage_maps(std::slice::from_ref(m)).unwrap();
        let initial: u64 = one.iter().map(|b| b.initial_beams).sum();
        assert_eq!(initial, beams, "{}: every beam binned", m.display());
        initial_sum += initial;
        broken_sum += one.iter().map(|b| b.broken_beams).sum::<u64>();
    }
    assert_eq!(pooled.iter().map(|b| b.initial_beams).sum::<u64>(), initial_sum);
    assert_eq!(pooled.iter().map(|b| b.broken_beams).sum::<u64>(), broken_sum);
    assert!(pooled.iter().all(|b| b.initial_beams == 0 || (0.0..=1.0).contains(&b.damage())));
    // A map with another bin layout is refused, with both files named.
    let other = out_dir("v145-coarse");
    let coarse = AnalysisOptions { damage_map_r_bins: 3, ..AnalysisOptions::default() };
    run(145.0, standard(&other, &coarse).unwrap());
    let e = pool_damage_maps(&[maps[0].clone(), other.join("damage_map.parquet")]).unwrap_err().to_string();
    assert!(e.contains("another layout"), "{e}");
}

#[test]
fn accumulation_bins_runs_alike_and_reads_tables_back() {
    // Run A: 10 kg of 1 kg particles, fragments 5, 2, 2, 1 kg → m = 0.5, 0.2, 0.2, 0.1.
    // Run B: 4 kg of 1 kg particles, fragments 2, 1, 1 kg → m = 0.5, 0.25, 0.25.
    // m_min = min(1/10, 1/4) = 0.1; 10 bins per decade: edges 0.1·10^(k/10). 0.1 → bin 0,
    // 0.2 and 0.25 → bin 3 ([0.1995, 0.2512)), 0.5 → bin 6 ([0.3981, 0.5012)).
    let a = RunFragments { masses_kg: vec![5.0, 2.0, 2.0, 1.0], particle_mass_min_kg: 1.0, total_mass_kg: 10.0 };
    let b = RunFragments { masses_kg: vec![2.0, 1.0, 1.0], particle_mass_min_kg: 1.0, total_mass_kg: 4.0 };
    let (h, all) = accumulate_fragment_masses(&[a.clone(), b.clone()], 10).unwrap();
    assert_eq!(h.n_realizations, 2);
    assert_eq!(h.bins.n_bins(), 10);
    let mut want = vec![0u64; 10];
    want[0] = 1;
    want[3] = 4;
    want[6] = 2;
    assert_eq!(h.counts, want);
    assert_eq!(all, vec![0.5, 0.2, 0.2, 0.1, 0.5, 0.25, 0.25]);
    assert!(accumulate_fragment_masses(&[], 10).is_err());
    let bad = RunFragments { total_mass_kg: 0.5, ..a.clone() };
    assert!(accumulate_fragment_masses(&[bad], 10).is_err());

    // Through the table writer and reader: run A as a fragment table of four one-particle
    // fragments with masses 5, 2, 2, 1 kg.
    let dir = out_dir("accumulate");
    let pos = vec![nalgebra::Vector3::zeros(); 4];
    let stats = fragment_stats(&[0, 1, 2, 3], &a.masses_kg, &pos, &pos, &[1e-3; 4], &[]).unwrap();
    let extra = table_metadata(&[1.0; 10], "beams", &AnalysisOptions::default());
    let path = write_fragment_table(&dir, &tables::FRAGMENTS, &stats, &[NO_PARENT; 4], &extra).unwrap();
    assert_eq!(read_fragment_table(&path).unwrap(), a);
    let (h2, _) = accumulate_fragment_tables(&[path.clone(), path], 10).unwrap();
    assert_eq!(h2.counts[0], 2);
    assert_eq!(h2.counts[3], 4);
    assert_eq!(h2.counts[6], 2);
}

#[test]
fn bad_options_name_the_field() {
    let dir = out_dir("bad_options");
    for (o, field) in [
        (AnalysisOptions { damage_window_s: 0.0, ..Default::default() }, "damage_window_s"),
        (AnalysisOptions { mass_bins_per_decade: 0, ..Default::default() }, "mass_bins_per_decade"),
        (AnalysisOptions { astrom_fit_m_max: -1.0, ..Default::default() }, "astrom_fit_m_max"),
        (
            AnalysisOptions { contact_zone_height_fraction: f64::NAN, ..Default::default() },
            "contact_zone_height_fraction",
        ),
    ] {
        let e = standard(&dir, &o).err().expect("must be rejected").to_string();
        assert!(e.contains(field), "{e}");
    }
    // Unknown keys are errors, and the defaults round-trip through TOML.
    assert!(toml::from_str::<AnalysisOptions>("damage_window = 1.0").is_err());
    let o: AnalysisOptions = toml::from_str("damage_window_s = 5e-7").unwrap();
    assert_eq!(o.damage_window_s, 5e-7);
    assert_eq!(o.mass_bins_per_decade, AnalysisOptions::default().mass_bins_per_decade);
}

#[test]
fn analysis_table_schemas_match_the_schema_file() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/schemas/analysis_tables.json");
    let want = tables::schema_document();
    if std::env::var_os("SONOFRAG_BLESS").is_some() {
        std::fs::write(path, serde_json::to_string_pretty(&want).unwrap() + "\n").unwrap();
    }
    let text = std::fs::read_to_string(path).unwrap();
    let got: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(got, want, "schemas/analysis_tables.json is stale: rerun with SONOFRAG_BLESS=1 and review the diff");
    // The writer's Arrow schema carries the same units.
    for spec in TABLES {
        let schema = sonofrag::record::parquet::arrow_schema(spec);
        for c in spec.columns {
            let f = schema.field_with_name(c.0).unwrap();
            assert_eq!(f.metadata().get("unit").map(String::as_str), Some(c.2), "{}.{}", spec.name, c.0);
        }
    }
}

/// Six 1 kg particles (radius 0.1 m) on a ring of radius 1 m about the z axis at azimuths
/// k·60°, joined in a cycle by beams k = (k, k+1 mod 6). Particles 0 and 1 sit at z = 0.2 m, the
/// others at z = 1 m; the plate is at z = 0.
fn ring_positions() -> Vec<[f64; 3]> {
    (0..6)
        .map(|k| {
            let phi = (k as f64 * 60.0).to_radians();
            [phi.cos(), phi.sin(), if k < 2 { 0.2 } else { 1.0 }]
        })
        .collect()
}

#[test]
fn constructed_run_gives_the_hand_computed_tables() {
    use sonofrag::bus::{EnergySample, Frame, TargetState, Topology};
    use sonofrag::engine::energy::Energies;
    use sonofrag::engine::simulation::BeamFailure;
    use sonofrag::engine::state::FailureMode;

    let dir = out_dir("constructed");
    let options = AnalysisOptions {
        azimuth_bins: 35, // π/35: the 60° separations fall inside bin 11, not on an edge
        damage_window_s: 2e-6,
        front_window_s: 1e-6,
        ..Default::default()
    };
    let pos = ring_positions();
    let ends: Vec<[u32; 2]> = (0..6).map(|k| [k, (k + 1) % 6]).collect();
    let frame = |step: u64, t: f64| {
        Message::Frame(Arc::new(Frame {
            step,
            time_s: t,
            position_m: pos.clone(),
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; 6],
            velocity_m_per_s: vec![[0.0; 3]; 6],
            angular_velocity_rad_per_s: vec![[0.0; 3]; 6],
        }))
    };
    let energy = |step: u64, plate: f64, breakage: f64| {
        Message::EnergySample(EnergySample {
            step,
            energies: Energies {
                time_s: step as f64 * 1e-6,
                kinetic_translational_j: 10.0 - breakage,
                plate_work_j: plate,
                contact_damping_dissipated_j: if step > 0 { 0.5 } else { 0.0 },
                breakage_dissipated_j: breakage,
                ..Default::default()
            },
        })
    };
    let mut msgs = vec![
        Message::RunStart(Arc::new(RunStart {
            scene_name: "constructed".into(),
            scene_toml: "name = \"constructed\"\n[material]\nbeam_diameter_m = 0.02\n".into(),
            seeds: BTreeMap::new(),
            specimen_hash: None,
            program_version: PROGRAM_VERSION.into(),
            time_step_s: 1e-6,
        })),
        Message::Topology(Arc::new(Topology {
            radius_m: vec![0.1; 6],
            mass_kg: vec![1.0; 6],
            beam_ends: ends.clone(),
            rest_length_m: vec![1.0; 6],
            strain_threshold: vec![0.01; 6],
            bending_threshold_rad: vec![0.1; 6],
            intact: vec![true; 6],
        })),
        frame(0, 0.0),
        energy(0, 0.0, 0.0),
        Message::TargetState(TargetState {
            step: 0,
            time_s: 0.0,
            plate_height_m: 0.0,
            plate_velocity_m_per_s: 0.0,
            plate_force_n: 0.0,
            touching_particles: 0,
        }),
    ];
    // Beam k breaks at (k + 1.5) µs: modes tension, tension, compression, bending ×3.
    let modes = [(FailureMode::Strain, 0.02), (FailureMode::Strain, 0.02), (FailureMode::Strain, -0.02)];
    // Plate work 0, 1, 3, 2, 4 J at 0..4 µs, then constant: 5 J pumped in, 1 J taken out.
    let plate = [0.0, 1.0, 3.0, 2.0, 4.0, 4.0, 4.0, 4.0];
    for step in 1..=7u64 {
        if step >= 2 {
            let k = step as usize - 2;
            let [i, j] = ends[k];
            let mid: Vec<f64> = (0..3).map(|c| 0.5 * (pos[i as usize][c] + pos[j as usize][c])).collect();
            let (mode, strain) = modes.get(k).copied().unwrap_or((FailureMode::Bending, 0.001));
            msgs.push(Message::BeamFailed(BeamFailure {
                step,
                time_s: (k as f64 + 1.5) * 1e-6,
                beam: k as u32,
                ends: [i, j],
                midpoint_m: [mid[0], mid[1], mid[2]],
                strain,
                theta_i_rad: 0.0,
                theta_j_rad: 0.0,
                strain_term: 1.0,
                bending_term: 0.5,
                mode,
                energy_j: 1.0,
            }));
        }
        msgs.push(energy(step, plate[step as usize], (step as f64 - 1.0).max(0.0)));
        if step == 4 {
            msgs.push(frame(4, 4e-6)); // after the breaks at 1.5, 2.5, 3.5 µs
        }
    }
    msgs.push(frame(7, 7e-6));
    let mut publisher = Publisher::new(standard(&dir, &options).unwrap(), 4).unwrap();
    for m in msgs {
        publisher.publish(m);
    }
    let report = publisher.finish();
    assert!(report.is_ok(), "{:?}", report.faults());
    let t = |name: &str| dir.join(format!("{name}.parquet"));
    // Tolerance for the hand-computed values: a few roundings of numbers of order 1.
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12 * b.abs().max(1.0);

    // Fragments. At 4 µs beams 0–2 are broken: {1}, {2}, {3, 4, 5, 0} → m = 1/6, 1/6, 2/3;
    // M_1 = 1/3, M_2 = 1/18, M_2/M_1 = 1/6. At 7 µs all six beams are broken: six singletons.
    let nf = f64_column(&t("fragment_history"), "m_max");
    assert_eq!(nf.len(), 3);
    assert_eq!(nf[0], 1.0);
    assert!(close(nf[1], 2.0 / 3.0));
    let m2 = f64_column(&t("fragment_history"), "m2");
    let mean = f64_column(&t("fragment_history"), "mean_mass");
    assert!(close(m2[1], 1.0 / 18.0) && close(mean[1], 1.0 / 6.0), "{m2:?} {mean:?}");
    assert!(mean[0].is_nan(), "M_2/M_1 is undefined for one fragment");
    assert_eq!(f64_column(&t("fragments"), "mass_kg"), vec![1.0; 6]);
    let sep = f64_column(&t("fragments"), "separation_time_s");
    assert!(sep[0].is_nan(), "fragment 0 existed from the start");
    assert_eq!(sep.iter().filter(|s| !s.is_nan()).count(), 5);

    // Damage: breaks at azimuths 30° + k·60°: g(θ) has 6 of its 15 pairs at 60°, the first peak
    // beyond 20° is the centre of bin 11 of 35.
    let s = t("analysis_summary");
    let peak = f64_column(&s, "azimuthal_peak_rad")[0];
    assert!(close(peak, 11.5 * std::f64::consts::PI / 35.0), "peak {peak}");
    let scope = str_column(&t("azimuthal_correlation"), "scope");
    assert_eq!(scope.len(), 4 * 2 * 35, "4 windows of 2 µs up to 7 µs, two scopes");
    let g = f64_column(&t("azimuthal_correlation"), "g");
    assert!(close(g[g.len() - 35 + 11], 6.0 * 35.0 / 15.0), "cumulative g at 60°");
    // Polar angles (initial axes): beams 1 and 5 climb 0.8 m over 1 m, |cos θ| = 0.8/√1.64 =
    // 0.625 (bin 6 of 10); the other four are horizontal (bin 0).
    let beams = sonofrag_u64(&t("polar_orientation"), "beams");
    let last: Vec<u64> = beams[beams.len() - 10..].to_vec();
    assert_eq!(last, vec![4, 0, 0, 0, 0, 0, 2, 0, 0, 0]);
    let map_broken: u64 = sonofrag_u64(&t("damage_map"), "broken_beams").iter().sum();
    let map_initial: u64 = sonofrag_u64(&t("damage_map"), "initial_beams").iter().sum();
    assert_eq!((map_broken, map_initial), (6, 6));
    // Front: at t = 2 µs the window (1, 2] µs holds the break of beam 0, midpoint height 0.2 m.
    let front_t = f64_column(&t("damage_front"), "time_s");
    let front_h = f64_column(&t("damage_front"), "max_height_m");
    assert_eq!(front_t.len(), 7);
    assert!(close(front_t[1], 2e-6) && close(front_h[1], 0.2), "{front_t:?} {front_h:?}");
    assert!(front_h[0].is_nan(), "no break in (0, 1] µs");
    for (col, want) in
        [("tension_failures", 2), ("compression_failures", 1), ("bending_failures", 3), ("contact_zone_failures", 1)]
    {
        assert_eq!(sonofrag_u64(&s, col), vec![want], "{col}");
    }

    // Energy: 5 J pumped in, 1 J out; breakage 6 J over 6 beams; all six broken beams separate
    // final fragments, so A_new = 2 · 6 · π (0.02 m)²/4.
    let bal = t("energy_balance");
    assert_eq!(*f64_column(&bal, "plate_work_in_j").last().unwrap(), 5.0);
    assert_eq!(*f64_column(&bal, "plate_work_out_j").last().unwrap(), 1.0);
    assert_eq!(f64_column(&s, "plate_work_in_j"), vec![5.0]);
    assert!(close(f64_column(&s, "breakage_per_broken_beam_j")[0], 1.0));
    assert!(close(f64_column(&s, "dissipated_per_broken_beam_j")[0], 6.5 / 6.0));
    assert_eq!(sonofrag_u64(&s, "surface_beams"), vec![6]);
    let area = 2.0 * 6.0 * std::f64::consts::PI * 0.02f64.powi(2) / 4.0;
    assert!(close(f64_column(&s, "new_surface_m2")[0], area));
    assert!(close(f64_column(&s, "last_break_time_s")[0], 6.5e-6));
}

fn sonofrag_u64(path: &Path, name: &str) -> Vec<u64> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let mut out = Vec::new();
    for batch in b.build().unwrap() {
        let batch = batch.unwrap();
        let c = batch.column_by_name(name).unwrap();
        let c = c.as_any().downcast_ref::<arrow::array::UInt64Array>().unwrap();
        out.extend(c.values().iter().copied());
    }
    out
}

#[test]
fn mass_tables_fit_a_sampled_astrom_distribution_from_the_default_start() {
    // 40 realizations × 4000 fragments from seed Eq. 1 with τ = 5/3, β = 0.99, m̄0 = 0.02,
    // m̄1 = 0.08 (the seed's 145 m/s regime) on [1/22013, 1], as a mixture: the power-law part by
    // inverse CDF of m^−τ thinned by exp(−m/m̄0), the exponential part by inverse CDF of the
    // truncated exponential, each picked with its exact weight. `write_mass_tables` fits from the
    // default start (β = 0.5, m̄0 = 0.02, m̄1 = 0.08, amplitude from the counts), so this checks
    // the stage's wiring of the fit. Criterion: both fits "ok", the free τ and the fixed β within
    // 4σ of the truth (4σ: the seed is fixed, and a wrong normaliser or start scaling would miss
    // by many σ); Q3's Weibull fit "ok".
    use rand::{Rng, SeedableRng};
    let (tau, beta, m0, m1): (f64, f64, f64, f64) = (5.0 / 3.0, 0.99, 0.02, 0.08);
    let a: f64 = 1.0 / 22013.0;
    // ∫_a^1 m^−τ e^{−m/m̄0} dm by Simpson in ln m (2000 panels, relative error ≪ 1e-6).
    let n = 2000;
    let (u0, h) = (a.ln(), -a.ln() / n as f64);
    let f = |u: f64| (u * (1.0 - tau)).exp() * (-u.exp() / m0).exp();
    let simpson: f64 = (0..=n)
        .map(|i| f(u0 + i as f64 * h) * [1.0, 4.0, 2.0][if i == 0 || i == n { 0 } else { 1 + (i % 2 == 0) as usize }])
        .sum::<f64>()
        * h
        / 3.0;
    let w_pow = (1.0 - beta) * simpson;
    let w_exp = beta * m1 * ((-a / m1).exp() - (-1.0 / m1).exp());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let mut hist = sonofrag::analysis::mass_distribution::MassHistogram::new(
        sonofrag::analysis::mass_distribution::LogBins::new(a, 1.0, 10).unwrap(),
    );
    let mut all = Vec::new();
    let (ea, e1) = (a.powf(1.0 - tau), 1.0f64);
    let (x0, x1) = ((-a / m1).exp(), (-1.0 / m1).exp());
    for _ in 0..40 {
        let mut sample = Vec::with_capacity(4000);
        while sample.len() < 4000 {
            if rng.random::<f64>() * (w_pow + w_exp) < w_pow {
                let m = (ea + rng.random::<f64>() * (e1 - ea)).powf(1.0 / (1.0 - tau));
                if rng.random::<f64>() < (-m / m0).exp() {
                    sample.push(m);
                }
            } else {
                sample.push(-m1 * (x0 - rng.random::<f64>() * (x0 - x1)).ln());
            }
        }
        hist.add_realization(&sample).unwrap();
        all.extend(sample);
    }
    let dir = out_dir("mass_fit");
    let (files, end) =
        sonofrag::analysis::stages::mass::write_mass_tables(&dir, &hist, &all, &AnalysisOptions::default()).unwrap();
    assert_eq!(files.len(), 4);
    assert_eq!(str_column(&dir.join("astrom_fit.parquet"), "status"), vec!["ok", "ok"]);
    assert_eq!(str_column(&dir.join("q3_weibull_fit.parquet"), "status"), vec!["ok"]);
    assert!((end.free.tau - tau).abs() < 4.0 * end.free_sigma.tau, "τ = {} ± {}", end.free.tau, end.free_sigma.tau);
    assert!(
        (end.fixed.beta - beta).abs() < 4.0 * end.fixed_sigma.beta,
        "β = {} ± {}",
        end.fixed.beta,
        end.fixed_sigma.beta
    );
    assert!(end.free_sigma.tau > 0.0 && end.fixed_sigma.beta > 0.0);
    // The table metadata carries the edges and the normalisation.
    let b =
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(dir.join("mass_distribution.parquet")).unwrap())
            .unwrap();
    let md = b.schema().metadata();
    let edges: Vec<f64> = serde_json::from_str(&md[tables::meta::BIN_EDGES]).unwrap();
    assert_eq!(edges, hist.bins.edges);
    assert_eq!(md[tables::meta::NORMALISATION], "per_realization");
    assert_eq!(md[tables::meta::NORMALISER], "40.0");
    // And as the file's own key–value pairs, for readers that do not decode the Arrow schema.
    let pairs = b.metadata().file_metadata().key_value_metadata().cloned().unwrap_or_default();
    let kv = |key: &str| pairs.iter().find(|p| p.key == key).and_then(|p| p.value.clone());
    assert_eq!(kv(tables::meta::BIN_EDGES), Some(md[tables::meta::BIN_EDGES].clone()));
    assert_eq!(kv("sonofrag.column.m_lo.unit"), Some("1".into()));
}

#[test]
fn analysis_tables_do_not_depend_on_the_thread_count() {
    // The same scene in a 1-thread and a 2-thread rayon pool (the engine's parallel loops use
    // deterministic reductions): every analysis table byte-identical.
    let options = AnalysisOptions { group_touching_fragments: true, ..Default::default() };
    let dirs: Vec<PathBuf> = [1, 2]
        .iter()
        .map(|&threads| {
            let dir = out_dir(&format!("threads{threads}"));
            let stages = standard(&dir, &options).unwrap();
            common::in_pool(threads, || run(145.0, stages));
            dir
        })
        .collect();
    let files = parquet_files(&dirs[0]);
    assert_eq!(files.len(), TABLES.len());
    assert_eq!(parquet_files(&dirs[1]), files);
    for f in &files {
        assert!(std::fs::read(dirs[0].join(f)).unwrap() == std::fs::read(dirs[1].join(f)).unwrap(), "{f} differs");
    }
}
