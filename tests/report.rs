//! `sonofrag report`: the figures and report.md of a real small static sweep and vibration sweep
//! (the reduced specimen, specimens/reduced-6mm, for 3 µs per run, as tests/sweep.rs), the note
//! in place of the figures whose data are missing, and the error of a folder that is not a sweep.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use arrow::array::{Array, Float64Array, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

mod cli;

const BASE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/reduced-145.toml");

/// Runs a sweep (3 µs per run, Parquet tables and analysis only) into `dir/out` and aggregates it.
fn sweep(dir: &Path, realizations: usize, set: &str, parameters: &str) -> PathBuf {
    let text = format!(
        "base_scene = {BASE:?}\nrealizations = {realizations}\nseed = 11\n\n[set]\nend.time_s = 3e-6\n\
         output.recorders = [\"parquet\", \"analysis\"]\noutput.final_state = false\n{set}\n\n{parameters}"
    );
    cli::run_sweep_text(dir, &text)
}

/// The two sweeps, run once for all tests of this file: static, 2 velocities × 2 realizations;
/// vibrating at 145 m/s, amplitudes 0 and 150 µm × periods 4 and 12 µs, 1 realization.
fn sweeps() -> &'static (PathBuf, PathBuf) {
    static SWEEPS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    SWEEPS.get_or_init(|| {
        let st = sweep(
            &cli::out_dir("report-static"),
            2,
            "",
            "[[parameter]]\nkey = \"particles.impact_velocity_m_per_s\"\nlabel = \"v\"\nvalues = [120.0, 250.0]\n",
        );
        let vib = sweep(
            &cli::out_dir("report-vibration"),
            1,
            "particles.impact_velocity_m_per_s = 145.0\ntarget.kind = \"vibrating\"",
            "[[parameter]]\nkey = \"target.amplitude_m\"\nlabel = \"a\"\nvalues = [0.0, 150e-6]\n\n\
             [[parameter]]\nkey = \"target.period_s\"\nlabel = \"T\"\nvalues = [4e-6, 12e-6]\n",
        );
        (st, vib)
    })
}

const FIGURES: [&str; 6] = ["fig4", "fig6a", "fig6b", "fig7", "fig8", "energy"];

/// (width, height) of a PNG, decoded to its last row (a truncated file fails).
fn png_size(path: &Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (info.width, info.height)
}

/// The width and height attributes of the root element, after checking that every element is
/// closed in order (a well-formedness check without an XML crate).
fn svg_size(text: &str) -> (u32, u32) {
    let mut stack: Vec<&str> = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find('<') {
        rest = &rest[i + 1..];
        let end = rest.find('>').expect("an unclosed tag");
        let tag = &rest[..end];
        rest = &rest[end + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop(), Some(name.trim()), "mismatched </{name}>");
        } else if !tag.ends_with('/') {
            stack.push(tag.split_whitespace().next().unwrap());
        }
    }
    assert!(stack.is_empty(), "unclosed elements {stack:?}");
    let attr = |name: &str| -> u32 {
        let head = &text[..text.find('>').unwrap()];
        let at = head.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        head[at..].split('"').next().unwrap().parse().unwrap()
    };
    assert!(text.starts_with("<svg"), "the root element is svg");
    (attr("width"), attr("height"))
}

fn column_f64(path: &Path, name: &str) -> Vec<f64> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let batch = b.build().unwrap().next().unwrap().unwrap();
    batch.column_by_name(name).unwrap().as_any().downcast_ref::<Float64Array>().unwrap().values().to_vec()
}

fn point_ids(path: &Path) -> Vec<String> {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let batch = b.build().unwrap().next().unwrap().unwrap();
    let c = batch.column_by_name("point_id").unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
    (0..c.len()).map(|i| c.value(i).to_string()).collect()
}

/// The cells of the report.md table row of `id`, by the header of its table.
fn table_cell(md: &str, id: &str, header: &str) -> String {
    let lines: Vec<&str> = md.lines().collect();
    let row = lines.iter().position(|l| l.starts_with(&format!("| {id} |"))).unwrap_or_else(|| panic!("no row {id}"));
    // The header is the first line above the row that is not a row of points or the rule.
    let head = (0..row).rev().find(|&k| lines[k].starts_with("| point |")).unwrap();
    let cells = |l: &str| l.split('|').map(|c| c.trim().to_string()).collect::<Vec<_>>();
    let col = cells(lines[head]).iter().position(|c| c == header).unwrap_or_else(|| panic!("no column {header}"));
    cells(lines[row])[col].clone()
}

#[test]
fn report_of_static_and_vibration_sweeps() {
    let (st, vib) = sweeps();
    let out = cli::out_dir("report-both").join("report");
    let run = std::process::Command::new(cli::bin())
        .args(["report".as_ref(), st.as_os_str(), vib.as_os_str(), "--out".as_ref(), out.as_os_str()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("report.md"), "{stdout}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for stem in FIGURES {
        let (png, svg) = (out.join(format!("{stem}.png")), out.join(format!("{stem}.svg")));
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        // PNG and SVG come from the same drawing code at the same size.
        assert_eq!(png_size(&png), svg_size(&svg_text), "{stem}");
        assert!(md.contains(&format!("({stem}.png)")) && md.contains(&format!("({stem}.svg)")), "{stem} in report.md");
        assert!(!md.contains("Skipped"), "both sweeps given: nothing is skipped\n{md}");
    }
    // Fig. 4: 2 columns (static, vibration) × 4 rows of 470 × 330 px under a 30 px title.
    assert_eq!(png_size(&out.join("fig4.png")), (940, 1350));
    let fig4 = std::fs::read_to_string(out.join("fig4.svg")).unwrap();
    for label in ["v_i [m/s]", "w_t [µs]", "M_max/M_tot [1]", "N_f [1]", "a = 150 µm"] {
        assert!(fig4.contains(label), "fig4.svg has the label {label}");
    }
    let fig6b = std::fs::read_to_string(out.join("fig6b.svg")).unwrap();
    assert!(fig6b.contains("r, distance from the impact axis [mm]") && fig6b.contains("damage [1]"));
    assert!(std::fs::read_to_string(out.join("fig7.svg")).unwrap().contains("failure time [µs]"));
    // The numbers table shows the means and standard errors of points.parquet, to 3 digits.
    for (dir, metric, header) in [(st, "fragments", "N_f"), (st, "m_max", "M_max"), (vib, "fragments", "N_f")] {
        let points = dir.join("aggregate/points.parquet");
        let (means, sems) =
            (column_f64(&points, &format!("{metric}_mean")), column_f64(&points, &format!("{metric}_sem")));
        for (k, id) in point_ids(&points).iter().enumerate() {
            let cell = table_cell(&md, id, header);
            let mut parts = cell.split(" ± ").map(|x| x.parse::<f64>().unwrap());
            let mean = parts.next().unwrap();
            // Three significant digits: within half a unit of the third digit, 0.5 %.
            assert!((mean - means[k]).abs() <= 5e-3 * means[k].abs(), "{id} {metric}: {cell} vs {}", means[k]);
            match parts.next() {
                Some(sem) => assert!((sem - sems[k]).abs() <= 5e-3 * sems[k].abs(), "{id}: {cell} vs sem {}", sems[k]),
                // One realization (the vibration sweep): no standard error, none printed.
                None => assert!(sems[k].is_nan(), "{id}: {cell} lacks the standard error {}", sems[k]),
            }
        }
    }
    assert!(md.contains("## The seed's trends in these numbers"));
    assert!(md.contains("Static reference N_f"), "the vibration trend compares with the amplitude-0 points");
    // Every failed pooled fit (free τ, τ = 5/3) is listed with its status, and a τ panel without
    // a single point carries a note instead of empty axes.
    let lines = |head: &str| md.lines().filter(|l| l.starts_with(head)).collect::<Vec<_>>();
    let listings =
        [("tau_free", lines("The pooled free-τ fit failed")), ("tau_fixed", lines("The pooled τ = 5/3 fit failed"))];
    let fig8 = std::fs::read_to_string(out.join("fig8.svg")).unwrap();
    for (dir, name) in [(st, "report-static/out"), (vib, "report-vibration/out")] {
        let mut free_failed_everywhere = true;
        for id in point_ids(&dir.join("aggregate/points.parquet")) {
            for (fit, listing) in &listings {
                let status = fit_status(&dir.join("aggregate").join(&id).join("astrom_fit.parquet"), fit);
                free_failed_everywhere &= *fit != "tau_free" || status != "ok";
                let entry = format!("{id} ({})", status.trim_start_matches("analysis: fit: "));
                assert!(status == "ok" || listing.iter().any(|l| l.contains(&entry)), "{fit} {entry} not listed\n{md}");
            }
        }
        if free_failed_everywhere {
            assert!(fig8.contains(&format!("Fig. 8 τ (free fit) – {name}:")), "the empty τ panel of {name} has a note");
        }
    }
}

/// The status of the `fit` row of an astrom_fit table.
fn fit_status(path: &Path, fit: &str) -> String {
    let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let batch = b.build().unwrap().next().unwrap().unwrap();
    let text = |name: &str| batch.column_by_name(name).unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
    let (fits, status) = (text("fit"), text("status"));
    let k = (0..fits.len()).find(|&k| fits.value(k) == fit).unwrap_or_else(|| panic!("{}: no {fit}", path.display()));
    status.value(k).to_string()
}

#[test]
fn missing_vibration_sweep_is_noted_not_fatal() {
    let (st, _) = sweeps();
    let out = cli::out_dir("report-static-only");
    let r = sonofrag::report::report(std::slice::from_ref(st), &out).unwrap();
    let md = std::fs::read_to_string(&r.markdown).unwrap();
    // The panels against period, the vibrating F(m) and the per-run vibrating figures are notes.
    assert!(r.skipped.iter().any(|s| s.contains("Fig. 4 against period")), "{:?}", r.skipped);
    assert!(r.skipped.iter().any(|s| s.contains("Fig. 7, vibrating plate")), "{:?}", r.skipped);
    assert!(md.contains("> **Skipped:** Fig. 4 against period (vibrating plate): no sweep over target.period_s"));
    assert!(md.contains("- Vibrating plate: no vibration sweep among the inputs."));
    // What the data allow is still drawn: Fig. 4 with its note column, the maps per velocity.
    assert!(out.join("fig4.png").is_file() && out.join("fig6b.svg").is_file());
    let fig4 = std::fs::read_to_string(out.join("fig4.svg")).unwrap();
    assert!(fig4.contains("no sweep over"), "the figure carries the note");
    // One note box, in the first row; the rows under it stay blank (no empty boxes).
    assert_eq!(fig4.matches(r##"stroke="#FF0000""##).count(), 1, "note boxes in fig4.svg");
}

/// A note without text draws nothing; one with text draws its box.
#[test]
fn only_a_note_with_text_has_a_box() {
    use sonofrag::report::plot::{Figure, Panel};
    let panels = vec![Panel::Note(String::new()), Panel::Note("why".into()), Panel::Note(" ".into())];
    let svg = Figure { title: "notes".into(), columns: 3, panel_px: (200, 100), panels }.svg().unwrap();
    assert_eq!(svg.matches(r##"stroke="#FF0000""##).count(), 1, "{svg}");
}

/// The tick labels of an axis are all different (enough digits: 0.0015 between 0.001 and 0.002
/// is not written 0.002) and each reads back as a round value, for linear and log axes over
/// spans from a few per cent to ten decades at magnitudes from 10⁻⁸ to 10⁸.
#[test]
fn tick_labels_of_an_axis_are_distinct() {
    use sonofrag::report::plot::{Axis, axis_tick_labels};
    // Fig. 4's M_2/M_1 of the QA static sweep.
    assert_eq!(axis_tick_labels(&Axis::log(""), 0.00095, 0.0023), ["0.001", "0.0015", "0.002"]);
    let mut checked = 0;
    for e in -80..=80 {
        let lo = 10f64.powf(e as f64 / 10.0) * 1.037;
        for span in [1.02, 1.07, 1.2, 1.5, 2.0, 2.3, 3.1, 4.5, 7.0, 9.9, 12.0, 35.0, 140.0, 1e3, 3e4, 1e6, 1e10] {
            let hi = lo * span;
            for (axis, a, b) in [(Axis::log(""), lo, hi), (Axis::linear(""), lo, hi), (Axis::linear(""), -lo, hi)] {
                let labels = axis_tick_labels(&axis, a, b);
                assert!(!labels.is_empty(), "[{a}, {b}] log {}", axis.log);
                let mut unique = labels.clone();
                unique.sort();
                unique.dedup();
                assert_eq!(unique.len(), labels.len(), "[{a}, {b}] log {}: {labels:?}", axis.log);
                for l in &labels {
                    assert!(l.len() <= 8 && l.parse::<f64>().is_ok(), "[{a}, {b}] log {}: {l:?}", axis.log);
                }
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 161 * 17 * 3);
}

#[test]
fn bad_dir_is_a_clear_error() {
    let dir = cli::out_dir("report-bad");
    let missing = dir.join("nowhere");
    let e = sonofrag::report::report(std::slice::from_ref(&missing), &dir.join("r")).unwrap_err().to_string();
    assert!(e.contains("nowhere") && e.contains("no such folder") && e.contains("sweep output folder"), "{e}");
    // A folder that exists but holds no aggregate: names the missing file and the fix.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = sonofrag::report::report(std::slice::from_ref(&empty), &dir.join("r")).unwrap_err().to_string();
    assert!(e.contains("aggregate/points.parquet is missing") && e.contains("sonofrag sweep"), "{e}");
    // Through the binary: exit status 1 and the message, no panic.
    let run = std::process::Command::new(cli::bin()).args(["report".as_ref(), empty.as_os_str()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("points.parquet is missing") && !stderr.contains("panick"),
        "{stderr}"
    );
}

/// The static reference pools the amplitude-0 points: from each group's n, mean and std it must
/// give the mean, sample std and standard error of all the values together.
#[test]
fn pooled_statistics_equal_those_of_all_values() {
    use sonofrag::report::Stat;
    use sonofrag::report::figures::pool;
    use sonofrag::sweep::aggregate::stats;
    let groups: [&[f64]; 3] = [&[561.0, 533.0], &[575.0, 577.0, 590.0], &[566.0]];
    let stat = |v: &[f64]| {
        let (mean, std, sem) = stats(v);
        Stat { mean, std, sem, n: v.len() as f64 }
    };
    let pooled = pool(&groups.map(stat));
    let all: Vec<f64> = groups.concat();
    let (mean, std, sem) = stats(&all);
    // Sums of a few doubles of magnitude 600: 1e-12 relative.
    for (got, want) in [(pooled.mean, mean), (pooled.std, std), (pooled.sem, sem)] {
        assert!((got - want).abs() <= 1e-12 * want.abs(), "{got} vs {want}");
    }
    assert_eq!(pooled.n, 6.0);
}

/// The Fig. 8 inset reads the fit to each point's pooled F(m): `Sweep::stat` with a `pooled:`
/// metric must return exactly the value and 1σ of that point's aggregate astrom_fit row, and NaN
/// where the fit failed.
#[test]
fn the_fitted_exponents_come_from_the_pooled_fit() {
    use sonofrag::report::Sweep;
    let (st, _) = sweeps();
    let sweep = Sweep::open(st).unwrap();
    for p in &sweep.points {
        let fit = st.join("aggregate").join(&p.id).join("astrom_fit.parquet");
        let status = {
            let f = std::fs::File::open(&fit).unwrap();
            let b = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
            let batch = b.build().unwrap().next().unwrap().unwrap();
            let c = batch.column_by_name("status").unwrap();
            let c = c.as_any().downcast_ref::<arrow::array::StringArray>().unwrap();
            c.value(0).to_string()
        };
        let (beta, sigma) = (column_f64(&fit, "beta")[0], column_f64(&fit, "beta_sigma")[0]);
        let got = sweep.stat(p, "pooled:tau_fixed:beta");
        if status == "ok" && beta.is_finite() && sigma.is_finite() {
            assert_eq!((got.mean, got.sem), (beta, sigma), "{}", p.id);
        } else {
            assert!(got.mean.is_nan(), "{}: a failed fit must give no point", p.id);
        }
    }
    assert!(!sweep.points.is_empty());
}
