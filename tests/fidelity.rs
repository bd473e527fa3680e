//! The fidelity numbers of a run (analysis_summary's broken_beam_fraction,
//! single_particle_mass_fraction, band_height_m, broken_beam_fraction_band{k},
//! break_share_band{k}) and the `sonofrag fidelity` command that prints them.
//!
//! A hand-made run drives the standard analysis stages with constructed messages, so that which
//! beams break, the fragments and the band of every beam are known:
//!
//! Nine particles of radius 0.1 m, particle p of mass p + 1 kg (45 kg in all). Particles 0–6
//! stand in a column on the z axis at z = 0.1 + 0.5 p (0.1 … 3.1 m); particles 7 and 8 stand
//! beside the column's foot at x = 0.5 m, z = 0.1 and 0.6 m. The initial height runs from the
//! lowest bottom, 0 m, to the highest top, 3.2 m: four bands of h = 0.8 m. Beams (initial
//! midpoint z → band):
//!
//! | beam | ends | z_mid | band |
//! |---|---|---|---|
//! | 0 | 0–1 | 0.35 | 1 |
//! | 1 | 1–2 | 0.85 | 2 |
//! | 2 | 2–3 | 1.35 | 2 |
//! | 3 | 3–4 | 1.85 | 3 |
//! | 4 | 4–5 | 2.35 | 3 |
//! | 5 | 5–6 | 2.85 | 4 |
//! | 6 | 0–7 | 0.10 | 1 |
//! | 7 | 1–8 | 0.60 | 1 |
//! | 8 | 7–8 | 0.35 | 1 |
//! | 9 | 2–8 | 0.85 | broken before t = 0 (`intact = false`): not a beam of the specimen |
//!
//! So 9 beams at t = 0, [4, 2, 2, 1] per band. The plate is 0.05 m below the lowest bottom: the
//! bands are measured from the specimen, not from the plate.

mod cli;
mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use arrow::array::{Array, Float64Array, UInt32Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use sonofrag::analysis::{AnalysisOptions, standard};
use sonofrag::bus::message::PROGRAM_VERSION;
use sonofrag::bus::{EnergySample, Frame, Message, Publisher, RunEnd, RunStart, TargetState, Topology};
use sonofrag::engine::energy::Energies;
use sonofrag::engine::simulation::BeamFailure;
use sonofrag::engine::state::FailureMode;

const ENDS: [[u32; 2]; 10] = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [0, 7], [1, 8], [7, 8], [2, 8]];

fn positions() -> Vec<[f64; 3]> {
    let mut p: Vec<[f64; 3]> = (0..7).map(|i| [0.0, 0.0, 0.1 + 0.5 * i as f64]).collect();
    p.extend([[0.5, 0.0, 0.1], [0.5, 0.0, 0.6]]);
    p
}

/// A run folder `name` whose `tables/` the standard analysis stages wrote from the constructed
/// messages, with `broken` beams failing one after the other.
fn constructed_run(name: &str, broken: &[u32]) -> PathBuf {
    let run = cli::out_dir(&format!("fidelity-{name}"));
    let pos = positions();
    let n = pos.len();
    let frame = |step: u64, time_s: f64| {
        Message::Frame(Arc::new(Frame {
            step,
            time_s,
            position_m: pos.clone(),
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; n],
            velocity_m_per_s: vec![[0.0; 3]; n],
            angular_velocity_rad_per_s: vec![[0.0; 3]; n],
        }))
    };
    let energy = |step: u64| {
        Message::EnergySample(EnergySample {
            step,
            energies: Energies { time_s: step as f64 * 1e-6, kinetic_translational_j: 1.0, ..Default::default() },
        })
    };
    let mut msgs = vec![
        Message::RunStart(Arc::new(RunStart {
            scene_name: name.into(),
            scene_toml: format!("name = \"{name}\"\n"),
            seeds: BTreeMap::new(),
            specimen_hash: None,
            program_version: PROGRAM_VERSION.into(),
            time_step_s: 1e-6,
        })),
        Message::Topology(Arc::new(Topology {
            radius_m: vec![0.1; n],
            mass_kg: (0..n).map(|p| p as f64 + 1.0).collect(),
            beam_ends: ENDS.to_vec(),
            rest_length_m: vec![0.5; ENDS.len()],
            strain_threshold: vec![0.01; ENDS.len()],
            bending_threshold_rad: vec![0.1; ENDS.len()],
            intact: (0..ENDS.len()).map(|b| b != 9).collect(),
        })),
        frame(0, 0.0),
        energy(0),
        Message::TargetState(TargetState {
            step: 0,
            time_s: 0.0,
            plate_height_m: -0.05,
            plate_velocity_m_per_s: 0.0,
            plate_force_n: 0.0,
            touching_particles: 0,
        }),
    ];
    for (k, &b) in broken.iter().enumerate() {
        let [i, j] = ENDS[b as usize];
        let mid: [f64; 3] = std::array::from_fn(|c| 0.5 * (pos[i as usize][c] + pos[j as usize][c]));
        msgs.push(Message::BeamFailed(BeamFailure {
            step: k as u64 + 1,
            time_s: (k as f64 + 1.0) * 1e-6,
            beam: b,
            ends: [i, j],
            midpoint_m: mid,
            strain: 0.02,
            theta_i_rad: 0.0,
            theta_j_rad: 0.0,
            strain_term: 1.0,
            bending_term: 0.0,
            mode: FailureMode::Strain,
            energy_j: 0.0,
        }));
    }
    let last = broken.len() as u64 + 1;
    msgs.push(energy(last));
    msgs.push(frame(last, last as f64 * 1e-6));
    msgs.push(Message::RunEnd(Arc::new(RunEnd {
        reason: "time_reached".into(),
        step: last,
        final_time_s: last as f64 * 1e-6,
        broken_beams: broken.len() as u64,
        messages: BTreeMap::new(),
        backpressure_wait_s: 0.0,
    })));
    let stages = standard(&sonofrag::run::tables_dir(&run), &AnalysisOptions::default()).unwrap();
    let mut publisher = Publisher::new(stages, 4).unwrap();
    for m in msgs {
        publisher.publish(m);
    }
    let report = publisher.finish();
    assert!(report.is_ok(), "{:?}", report.faults());
    run
}

/// One float column's values.
fn f64_column(path: &Path, name: &str) -> Vec<f64> {
    let mut out = Vec::new();
    for batch in ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap().build().unwrap()
    {
        let batch = batch.unwrap();
        let c = batch.column_by_name(name).unwrap_or_else(|| panic!("{}: no {name}", path.display()));
        out.extend(c.as_any().downcast_ref::<Float64Array>().unwrap().values().iter().copied());
    }
    out
}

/// The one value of a column of a run's analysis_summary.
fn summary(run: &Path, name: &str) -> f64 {
    let v = f64_column(&sonofrag::run::tables_dir(run).join("analysis_summary.parquet"), name);
    assert_eq!(v.len(), 1, "{name}");
    v[0]
}

/// Equal up to a few roundings of numbers of order 1.
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

fn assert_summary(run: &Path, want: &[(&str, f64)]) {
    for &(name, w) in want {
        let got = summary(run, name);
        assert!(if w.is_nan() { got.is_nan() } else { close(got, w) }, "{name} = {got}, want {w}");
    }
}

/// Run A: beams 0, 7, 8 (band 1), 3 (band 3) and 5 (band 4) break. Intact beams left: 1, 2, 4,
/// 6, so the fragments are {0, 7} (1 + 8 kg), {1, 2, 3} (2 + 3 + 4), {4, 5} (5 + 6), {6} (7) and
/// {8} (9): N_f = 5, M_max = 11/45, single-particle mass (7 + 9)/45 = 16/45; 5 of 9 beams broken;
/// per band 3/4, 0/2, 1/2, 1/1 broken, shares 3/5, 0, 1/5, 1/5.
const RUN_A: [u32; 5] = [0, 7, 8, 3, 5];

/// Run B: only beam 1 (band 2) breaks: fragments {0, 1, 7, 8} (20 kg) and {2, …, 6} (25 kg):
/// N_f = 2, M_max = 25/45, no single particle; 1/9 broken, per band 0, 1/2, 0, 0, shares 0, 1, 0, 0.
const RUN_B: [u32; 1] = [1];

#[test]
fn summary_columns_are_the_hand_computed_fractions() {
    let a = constructed_run("a", &RUN_A);
    assert_summary(
        &a,
        &[
            ("broken_beam_fraction", 5.0 / 9.0),
            ("single_particle_mass_fraction", 16.0 / 45.0),
            ("fragments", 5.0),
            ("m_max", 11.0 / 45.0),
            ("band_height_m", 0.8),
            ("broken_beam_fraction_band1", 0.75),
            ("broken_beam_fraction_band2", 0.0),
            ("broken_beam_fraction_band3", 0.5),
            ("broken_beam_fraction_band4", 1.0),
            ("break_share_band1", 0.6),
            ("break_share_band2", 0.0),
            ("break_share_band3", 0.2),
            ("break_share_band4", 0.2),
        ],
    );
    // The single-particle fragments in the fragment table: particles 6 and 8.
    let tables = sonofrag::run::tables_dir(&a).join("fragments.parquet");
    let mut singles = Vec::new();
    for batch in
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&tables).unwrap()).unwrap().build().unwrap()
    {
        let batch = batch.unwrap();
        let count = batch.column_by_name("particles").unwrap().as_any().downcast_ref::<UInt32Array>().unwrap().clone();
        let mass = batch.column_by_name("mass_kg").unwrap().as_any().downcast_ref::<Float64Array>().unwrap().clone();
        singles.extend((0..count.len()).filter(|&k| count.value(k) == 1).map(|k| mass.value(k)));
    }
    singles.sort_by(f64::total_cmp);
    assert_eq!(singles, [7.0, 9.0]);

    let b = constructed_run("b", &RUN_B);
    assert_summary(
        &b,
        &[
            ("broken_beam_fraction", 1.0 / 9.0),
            ("single_particle_mass_fraction", 0.0),
            ("fragments", 2.0),
            ("m_max", 25.0 / 45.0),
            ("broken_beam_fraction_band1", 0.0),
            ("broken_beam_fraction_band2", 0.5),
            ("broken_beam_fraction_band3", 0.0),
            ("broken_beam_fraction_band4", 0.0),
            ("break_share_band1", 0.0),
            ("break_share_band2", 1.0),
            ("break_share_band3", 0.0),
            ("break_share_band4", 0.0),
        ],
    );

    // No break: nothing is broken in any band, and the shares of no breaks are undefined (NaN,
    // as the table's other undefined values).
    let c = constructed_run("c", &[]);
    let nan = f64::NAN;
    assert_summary(
        &c,
        &[
            ("broken_beam_fraction", 0.0),
            ("single_particle_mass_fraction", 0.0),
            ("fragments", 1.0),
            ("m_max", 1.0),
            ("band_height_m", 0.8),
            ("broken_beam_fraction_band1", 0.0),
            ("broken_beam_fraction_band4", 0.0),
            ("break_share_band1", nan),
            ("break_share_band2", nan),
            ("break_share_band3", nan),
            ("break_share_band4", nan),
        ],
    );
}

/// The numbers after a row's label, split at white space.
fn row<'a>(table: &'a str, label: &str) -> Vec<&'a str> {
    let line = table.lines().find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("no row {label}:\n{table}"));
    line[label.len()..].split_whitespace().collect()
}

#[test]
fn fidelity_command_prints_each_run_and_mean_and_std() {
    let a = constructed_run("cmd-a", &RUN_A);
    let b = constructed_run("cmd-b", &RUN_B);
    let json = a.parent().unwrap().join("fidelity-cmd.json");
    let out =
        cli::sonofrag_ok(&["fidelity".as_ref(), a.as_os_str(), b.as_os_str(), "--json".as_ref(), json.as_os_str()]);
    let t = String::from_utf8(out.stdout).unwrap();
    eprintln!("{t}");
    assert!(t.contains(&format!("run 1: {}", a.display())) && t.contains(&format!("run 2: {}", b.display())), "{t}");
    // Per run in percent, then mean ± sample standard deviation of the two: for values x, y the
    // mean is (x + y)/2 and the standard deviation |x − y|/√2.
    for (label, want) in [
        ("broken beams [%]", ["55.56", "11.11", "33.33", "±", "31.43"]), // 5/9, 1/9; (4/9)/√2
        ("single-particle mass [%]", ["35.56", "0.00", "17.78", "±", "25.14"]), // 16/45, 0
        ("M_max", ["0.2444", "0.5556", "0.4000", "±", "0.2200"]),        // 11/45, 25/45; (14/45)/√2
        ("N_f", ["5", "2", "3.50", "±", "2.12"]),
        ("band 1 (plate) broken [%]", ["75.00", "0.00", "37.50", "±", "53.03"]),
        ("band 2 broken [%]", ["0.00", "50.00", "25.00", "±", "35.36"]),
        ("band 3 broken [%]", ["50.00", "0.00", "25.00", "±", "35.36"]),
        ("band 4 (top) broken [%]", ["100.00", "0.00", "50.00", "±", "70.71"]),
        ("band 1 (plate) share of breaks [%]", ["60.00", "0.00", "30.00", "±", "42.43"]),
        ("band 2 share of breaks [%]", ["0.00", "100.00", "50.00", "±", "70.71"]),
        ("band 3 share of breaks [%]", ["20.00", "0.00", "10.00", "±", "14.14"]),
        ("band 4 (top) share of breaks [%]", ["20.00", "0.00", "10.00", "±", "14.14"]),
        ("band height [mm]", ["800.000", "800.000", "800.000", "±", "0.000"]),
    ] {
        assert_eq!(row(&t, label), want, "{label}:\n{t}");
    }
    // The JSON holds the same numbers as fractions, keyed by the column names.
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or_else(|| panic!("{v}"));
    assert_eq!(j["runs"].as_array().unwrap().len(), 2);
    assert_eq!(j["runs"][0]["run"], a.display().to_string());
    assert!(close(num(&j["runs"][0]["broken_beam_fraction"]), 5.0 / 9.0));
    assert!(close(num(&j["runs"][1]["single_particle_mass_fraction"]), 0.0));
    assert!(close(num(&j["runs"][0]["break_share_band1"]), 0.6));
    assert!(close(num(&j["mean"]["broken_beam_fraction"]), 1.0 / 3.0));
    assert!(close(num(&j["std"]["m_max"]), 14.0 / 45.0 / 2f64.sqrt()));
    assert!(close(num(&j["mean"]["fragments"]), 3.5));

    // One run: no statistics column; undefined shares (no break) print as n/a, null in JSON.
    let c = constructed_run("cmd-c", &[]);
    let out = cli::sonofrag_ok(&["fidelity".as_ref(), c.as_os_str(), "--json".as_ref(), json.as_os_str()]);
    let t = String::from_utf8(out.stdout).unwrap();
    assert!(!t.contains("mean ± std"), "{t}");
    assert_eq!(row(&t, "broken beams [%]"), ["0.00"]);
    assert_eq!(row(&t, "band 2 share of breaks [%]"), ["n/a"]);
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(j["runs"][0]["break_share_band2"].is_null() && j.get("mean").is_none(), "{j}");
}

#[test]
fn fidelity_refuses_a_missing_run_naming_it() {
    let dir = cli::out_dir("fidelity-missing");
    let missing = dir.join("no-such-run");
    let out = Command::new(cli::bin()).arg("fidelity").arg(&missing).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains(&missing.display().to_string()) && err.contains("no such folder"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // A folder without the table: the error names the file it looked for.
    let empty = dir.join("empty-run");
    std::fs::create_dir_all(&empty).unwrap();
    let out = Command::new(cli::bin()).arg("fidelity").arg(&empty).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    let file = empty.join("tables").join("analysis_summary.parquet");
    assert!(err.contains(&file.display().to_string()), "{err}");
    // An unreadable table (not Parquet): named too.
    std::fs::create_dir_all(file.parent().unwrap()).unwrap();
    std::fs::write(&file, "not parquet").unwrap();
    let out = Command::new(cli::bin()).arg("fidelity").arg(&empty).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains(&file.display().to_string()) && !err.contains("panicked"), "{err}");
}

/// A real run: a 3 mm lattice ball at 200 m/s through `sonofrag impact`, then `sonofrag
/// fidelity` on its folder. The fidelity numbers must agree with the run's other outputs: the
/// broken fraction with the recorder's summary (broken_beams / beams), the single-particle mass
/// with the fragment table, the break shares sum to 1, and the command prints the table's values.
#[test]
fn a_real_run_agrees_with_its_other_tables() {
    let dir = cli::out_dir("fidelity-impact");
    let scene = sonofrag_scene();
    let scene_path = cli::write_scene(&dir, &scene);
    let run = dir.join("run");
    cli::impact(&scene_path, &run, &["--no-mcap", "--no-rerun"]);
    let tables = sonofrag::run::tables_dir(&run);
    let recorder = tables.join("summary.parquet");
    let u64s = |name: &str| -> u64 {
        let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&recorder).unwrap()).unwrap();
        let batch = b.build().unwrap().next().unwrap().unwrap();
        batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::UInt64Array>().unwrap().value(0)
    };
    let (beams, broken) = (u64s("beams"), u64s("broken_beams"));
    assert!(broken > 0, "the scene must break beams");
    assert!(close(summary(&run, "broken_beam_fraction"), broken as f64 / beams as f64));
    let frag = tables.join("fragments.parquet");
    let fractions = f64_column(&frag, "mass_fraction");
    let mut counts = Vec::new();
    for batch in ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&frag).unwrap()).unwrap().build().unwrap()
    {
        let batch = batch.unwrap();
        let c = batch.column_by_name("particles").unwrap().as_any().downcast_ref::<UInt32Array>().unwrap().clone();
        counts.extend(c.values().iter().copied());
    }
    let single: f64 = fractions.iter().zip(&counts).filter(|(_, c)| **c == 1).map(|(f, _)| f).sum();
    assert!(close(summary(&run, "single_particle_mass_fraction"), single));
    let shares: f64 = (1..=4).map(|k| summary(&run, &format!("break_share_band{k}"))).sum();
    assert!(close(shares, 1.0), "shares sum to {shares}");
    for k in 1..=4 {
        let f = summary(&run, &format!("broken_beam_fraction_band{k}"));
        assert!((0.0..=1.0).contains(&f), "band {k}: {f}");
    }
    // The initial height of a ball of 3 mm (lattice inside it): at most 3 mm.
    let h = summary(&run, "band_height_m");
    assert!(h > 0.0 && 4.0 * h <= 3e-3 * (1.0 + 1e-9), "band height {h}");

    let out = cli::sonofrag_ok(&["fidelity".as_ref(), run.as_os_str()]);
    let t = String::from_utf8(out.stdout).unwrap();
    eprintln!("{t}");
    let pct = |name: &str| format!("{:.2}", 100.0 * summary(&run, name));
    assert_eq!(row(&t, "broken beams [%]"), [pct("broken_beam_fraction")]);
    assert_eq!(row(&t, "single-particle mass [%]"), [pct("single_particle_mass_fraction")]);
    assert_eq!(row(&t, "band 1 (plate) share of breaks [%]"), [pct("break_share_band1")]);
    assert_eq!(row(&t, "N_f"), [format!("{:.0}", summary(&run, "fragments"))]);
}

/// The small lattice ball of tests/analysis_stages.rs (3 mm, 200 m/s, 3 µs: the first half of
/// the contact, when most beams break).
fn sonofrag_scene() -> String {
    common::lattice_ball_scene(
        "fidelity-ball",
        11,
        3e-3,
        200.0,
        "\n[end]\ntime_s = 3e-6\n\n[output]\nframe_interval_s = 0.5e-6\nenergy_interval_steps = 20\ntarget_interval_steps = 10\n",
    )
}
