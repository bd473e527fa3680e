//! Hostile files (issue 8 item 5): the readers of scenes, specimens (Arrow IPC) and MCAP
//! recordings never panic on truncated, corrupted or adversarial bytes, and a truncated
//! recording gives back what can be read plus an error.
//!
//! The fuzzer is a deterministic mutation fuzzer over the committed seed corpus in
//! `tests/corpus/` (bit flips, byte overwrites with boundary values, truncations, insertions,
//! deletions, duplications and splices between seeds), seeded so that every failure is
//! reproducible: it prints the reader, the iteration and the seed, and writes the input to
//! `target/<profile>/…/hostile/`. Each reader call runs under `catch_unwind`; a panic fails the
//! test. `cargo test` runs a short version (`SHORT` inputs per reader); the long one is
//!
//! ```text
//! SONOFRAG_FUZZ_ITERATIONS=100000 cargo test --profile quick --test hostile_files -- --nocapture
//! ```
//!
//! (`SONOFRAG_FUZZ_SEED=n` changes the stream). The corpus is rewritten by
//! `cargo test --profile quick --test hostile_files -- --ignored write_seed_corpus`.

mod cli;

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Inputs per reader in a plain `cargo test`.
const SHORT: u64 = 1500;

fn corpus_dir(kind: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("corpus").join(kind)
}

/// The seed files of one reader, sorted by name.
fn seeds(kind: &str) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> =
        std::fs::read_dir(corpus_dir(kind)).unwrap().flatten().map(|e| e.path()).filter(|p| p.is_file()).collect();
    paths.sort();
    let out: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!out.is_empty(), "no seeds in {}", corpus_dir(kind).display());
    out
}

fn iterations() -> u64 {
    std::env::var("SONOFRAG_FUZZ_ITERATIONS").ok().and_then(|s| s.parse().ok()).unwrap_or(SHORT)
}

fn fuzz_seed() -> u64 {
    std::env::var("SONOFRAG_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(8)
}

/// Bytes that break parsers: zero, one, sign bits, all ones, and the ASCII of TOML and numbers.
const INTERESTING: [u8; 16] =
    [0, 1, 0x7f, 0x80, 0xff, 0xfe, b'"', b'[', b']', b'=', b'\n', b'.', b'-', b'e', b'9', b'#'];

/// One mutation of `input` (a few stacked edits), with `others` for splices.
fn mutate(rng: &mut ChaCha8Rng, input: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    let mut b = input.to_vec();
    let edits = 1 + rng.random_range(0..4);
    for _ in 0..edits {
        let len = b.len();
        match rng.random_range(0..9) {
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                b[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = rng.random_range(0..len);
                b[i] = INTERESTING[rng.random_range(0..INTERESTING.len())];
            }
            2 if len > 0 => {
                let i = rng.random_range(0..len);
                b[i] = rng.random();
            }
            3 => b.truncate(rng.random_range(0..=len)),
            4 if len > 0 => {
                // A length-like field: 8 bytes of a boundary value at a random place.
                let i = rng.random_range(0..len);
                let v: u64 = [0, 1, u32::MAX as u64, u64::MAX, 1 << 40, rng.random()][rng.random_range(0..6)];
                for (k, byte) in v.to_le_bytes().iter().enumerate() {
                    if let Some(x) = b.get_mut(i + k) {
                        *x = *byte;
                    }
                }
            }
            5 => {
                let i = rng.random_range(0..=len);
                let n = rng.random_range(1..16);
                let ins: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                b.splice(i..i, ins);
            }
            6 if len > 0 => {
                let i = rng.random_range(0..len);
                let j = (i + rng.random_range(1..64)).min(len);
                b.drain(i..j);
            }
            7 if len > 0 => {
                let i = rng.random_range(0..len);
                let j = (i + rng.random_range(1..256)).min(len);
                let copy = b[i..j].to_vec();
                let at = rng.random_range(0..=b.len());
                b.splice(at..at, copy);
            }
            8 => {
                let o = &others[rng.random_range(0..others.len())];
                if !o.is_empty() {
                    let cut = rng.random_range(0..=len);
                    let from = rng.random_range(0..o.len());
                    b.truncate(cut);
                    b.extend_from_slice(&o[from..]);
                }
            }
            _ => {}
        }
    }
    b
}

/// Runs `reader` on `n` mutated inputs (and first on every seed unchanged); panics with the
/// reproduction details on the first panic. Returns (inputs, how many were errors).
fn fuzz(name: &str, corpus: &[Vec<u8>], n: u64, mut reader: impl FnMut(&[u8]) -> bool) -> (u64, u64) {
    // The default hook would print a backtrace for every caught panic; the report below suffices.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = ChaCha8Rng::seed_from_u64(fuzz_seed() ^ name.len() as u64 ^ (name.as_bytes()[0] as u64) << 32);
    let t0 = Instant::now();
    let mut errors = 0;
    let mut panic_at = None;
    for k in 0..corpus.len() as u64 + n {
        let input = match corpus.get(k as usize) {
            Some(seed) => seed.clone(),
            None => {
                let pick = rng.random_range(0..corpus.len());
                mutate(&mut rng, &corpus[pick], corpus)
            }
        };
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| reader(&input))) {
            Ok(ok) => errors += (!ok) as u64,
            Err(p) => {
                let msg =
                    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
                panic_at = Some((k, input, msg.unwrap_or_default()));
                break;
            }
        }
    }
    std::panic::set_hook(hook);
    if let Some((k, input, msg)) = panic_at {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hostile");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{name}-{k}.bin"));
        std::fs::write(&path, &input).unwrap();
        panic!(
            "{name}: the reader panicked on input {k} (SONOFRAG_FUZZ_SEED={}), saved to {}: {msg}",
            fuzz_seed(),
            path.display()
        );
    }
    let total = corpus.len() as u64 + n;
    eprintln!(
        "{name}: {total} inputs ({} seeds), {errors} errors, no panic, {:.1} s",
        corpus.len(),
        t0.elapsed().as_secs_f64()
    );
    (total, errors)
}

#[test]
fn the_scene_reader_never_panics() {
    let corpus = seeds("scene");
    let (total, errors) = fuzz("scene", &corpus, iterations(), |bytes| {
        // A scene is text: invalid UTF-8 is the reader's first error.
        let Ok(text) = std::str::from_utf8(bytes) else { return false };
        let _ = sonofrag::scene::locate(text, "particles.sphere[1].radius_m");
        match sonofrag::scene::Scene::from_toml(text, "fuzz.toml") {
            Err(e) => {
                assert!(!e.is_empty());
                false
            }
            Ok(scene) => {
                // Build only what stays small (the fuzzer can ask for a lattice of 10⁷ sites,
                // which validation allows, or a specimen path): validation covers the rest.
                let small = scene.particles.specimen.is_none()
                    && scene.particles.sphere.len() <= 64
                    && scene.particles.lattice_ball.as_ref().is_none_or(|l| l.diameter_m / l.spacing_m <= 12.0);
                if small { sonofrag::scene::build(&scene).is_ok() } else { sonofrag::scene::validate(&scene).is_ok() }
            }
        }
    });
    assert!(errors > 0 && errors < total, "{errors} errors of {total}: the mutations must reach both paths");
}

#[test]
fn the_specimen_reader_never_panics() {
    // The corpus holds pairs: `<name>.particles.arrow` and `<name>.beams.arrow`, sorted together.
    let files = seeds("specimen");
    assert!(files.len().is_multiple_of(2));
    // Mutate one file of a pair at a time: the input is (which, bytes), framed as one byte + data.
    let corpus: Vec<Vec<u8>> = (0..files.len()).map(|k| [&[k as u8][..], &files[k]].concat()).collect();
    let dir = Path::new("fuzz-specimen");
    let (total, errors) = fuzz("specimen", &corpus, iterations(), |input| {
        let Some((&k, bytes)) = input.split_first() else { return false };
        let k = (k as usize) % files.len();
        // Sorted names: beams.arrow before particles.arrow within a pair.
        let pair = k / 2;
        let (beams, particles) =
            if k.is_multiple_of(2) { (bytes, &files[2 * pair + 1][..]) } else { (&files[2 * pair][..], bytes) };
        sonofrag::specimen::file::read_specimen_bytes(dir, particles, beams).is_ok()
    });
    assert!(errors > 0 && errors < total, "{errors} errors of {total}");
}

#[test]
fn the_mcap_reader_never_panics() {
    let corpus = seeds("mcap");
    let (total, errors) = fuzz("mcap", &corpus, iterations(), |bytes| {
        let whole = sonofrag::record::replay::read_messages_from(bytes);
        let (some, error) = sonofrag::record::replay::read_available(bytes);
        // A whole readable file is also readable as a prefix, with the same messages.
        if let Ok(all) = &whole {
            assert_eq!(all.len(), some.len());
        }
        assert!(
            whole.is_ok() || error.is_some() || !bytes.ends_with(b"\x89MCAP0\r\n"),
            "an error for the whole file, none for its prefix"
        );
        whole.is_ok()
    });
    assert!(errors > 0 && errors < total, "{errors} errors of {total}");
}

#[test]
fn a_truncated_recording_gives_back_what_it_can_and_an_error() {
    let seed = seeds("mcap").into_iter().max_by_key(Vec::len).unwrap();
    let all = sonofrag::record::replay::read_messages_from(&seed).unwrap();
    assert!(all.len() > 3, "the seed recording is too small: {} messages", all.len());
    let mut longest = 0;
    for cut in [seed.len() - 1, seed.len() - 40, seed.len() * 3 / 4, seed.len() / 2, 20, 8, 0] {
        let (some, error) = sonofrag::record::replay::read_available(&seed[..cut]);
        let whole = sonofrag::record::replay::read_messages_from(&seed[..cut]);
        assert!(whole.is_err(), "a file cut at {cut} of {} read as whole", seed.len());
        // What comes back is a prefix of the recording, message for message.
        assert!(some.len() <= all.len());
        for (a, b) in some.iter().zip(&all) {
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "cut at {cut}");
        }
        longest = longest.max(some.len());
        if some.len() < all.len() {
            let e =
                error.unwrap_or_else(|| panic!("cut at {cut}: {} of {} messages and no error", some.len(), all.len()));
            eprintln!("cut at {cut} of {}: {} of {} messages, then: {e}", seed.len(), some.len(), all.len());
        }
    }
    // The summary and footer follow the last chunk: cutting them off loses no message.
    assert_eq!(longest, all.len());
}

/// Rewrites tests/corpus/: a few small scenes, a small specimen pair, and the recording of a
/// short run (two spheres, several frames and beam breaks). Run by hand (see the module docs).
#[test]
#[ignore = "regenerates the committed corpus"]
fn write_seed_corpus() {
    let scene_dir = corpus_dir("scene");
    std::fs::create_dir_all(&scene_dir).unwrap();
    let scenes = [
        (
            "spheres.toml",
            "name = \"two\"\nseed = 3\n[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, 1e-3]\nvelocity_m_per_s = [0.0, 0.0, -10.0]\n[[particles.sphere]]\nradius_m = 0.25e-3\nposition_m = [0.0, 0.0, 1.5e-3]\nforce_n = [0.0, 0.0, -1.0]\n[[beams.beam]]\ni = 0\nj = 1\nstrain_threshold = 0.01\n[target]\nkind = \"static\"\n[end]\ntime_s = 1e-6\n",
        ),
        (
            "lattice.toml",
            "name = \"lattice\"\n[particles]\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n[particles.lattice_ball]\ndiameter_m = 3e-3\nspacing_m = 0.5e-3\n[material]\nparticle_density_kg_per_m3 = 3000.0\nbeam_youngs_modulus_pa = 6e9\n[failure]\nweibull_shape = 3.0\n[contact]\ndamping = { model = \"ratio\", ratio = 0.1 }\n[integrator]\nscheme = \"verlet\"\ntime_step_s = 3e-9\n[output]\nframe_interval_s = 1e-6\nrecorders = [\"mcap\", \"parquet\"]\n",
        ),
        (
            "vibrating.toml",
            "[particles]\n[particles.lattice_ball]\ndiameter_m = 2e-3\n[target]\nkind = \"vibrating\"\namplitude_m = 200e-6\nperiod_s = 1e-6\nphase_rad = 0.5\n[interactions]\nfriction = false\nbackground_damping_per_s = 10.0\n[end]\nquiet_time_s = 5e-6\nmax_time_s = 20e-6\n[analysis]\nmass_bins_per_decade = 5\n",
        ),
        (
            "specimen.toml",
            "[particles]\nspecimen = \"../specimens/reduced-6mm\"\nspecimen_hash = \"fnv1a64:a8572e52e9fbecdd\"\nrandom_rotation = true\nmax_initial_overlap_fraction = 0.05\n",
        ),
    ];
    for (name, text) in scenes {
        std::fs::write(scene_dir.join(name), text).unwrap();
    }

    let spec_dir = corpus_dir("specimen");
    std::fs::create_dir_all(&spec_dir).unwrap();
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hostile-corpus");
    for (name, n, thresholds) in [("line", 12usize, true), ("cube", 8, false)] {
        let pos: Vec<[f64; 3]> = if name == "line" {
            (0..n).map(|k| [k as f64 * 0.5e-3, 0.0, 0.0]).collect()
        } else {
            (0..n)
                .map(|k| [(k & 1) as f64 * 0.5e-3, ((k >> 1) & 1) as f64 * 0.5e-3, ((k >> 2) & 1) as f64 * 0.5e-3])
                .collect()
        };
        let beams: Vec<[u32; 2]> = (0..n as u32 - 1).map(|k| [k, k + 1]).collect();
        let nb = beams.len();
        let s = sonofrag::specimen::Specimen {
            radius_m: vec![0.25e-3; n],
            pos_m: pos,
            beams,
            strain_threshold: thresholds.then(|| vec![0.02; nb]),
            bending_threshold_rad: thresholds.then(|| vec![0.05; nb]),
        };
        let d = tmp.join(name);
        let meta =
            sonofrag::specimen::file::SpecimenMeta { seed: 5, build_params: serde_json::json!({"corpus": name}) };
        sonofrag::specimen::file::write_specimen(&d, &s, &meta).unwrap();
        for f in ["beams.arrow", "particles.arrow"] {
            std::fs::copy(d.join(f), spec_dir.join(format!("{name}.{f}"))).unwrap();
        }
    }

    // A short run of a small breaking ball: RunStart, Topology, frames, breaks, energies, RunEnd.
    let mcap_dir = corpus_dir("mcap");
    std::fs::create_dir_all(&mcap_dir).unwrap();
    let dir = cli::out_dir("hostile-corpus-run");
    let text = "name = \"corpus\"\n[particles]\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n[particles.lattice_ball]\n\
                diameter_m = 2e-3\nspacing_m = 0.5e-3\n[target]\nkind = \"static\"\n[end]\ntime_s = 1.5e-6\n[output]\n\
                frame_interval_s = 0.25e-6\nenergy_interval_steps = 50\ntarget_interval_steps = 50\nrecorders = [\"mcap\"]\n\
                final_state = false\n";
    let scene = cli::write_scene(&dir, text);
    cli::impact(&scene, &dir.join("out"), &[]);
    // Rewritten with 2 kB chunks, so that a cut file still holds whole chunks before the cut.
    use sonofrag::bus::Stage;
    let messages = sonofrag::record::replay::read_messages(&dir.join("out").join("run.mcap")).unwrap();
    let options = sonofrag::record::mcap::McapOptions { chunk_size: 2048, ..Default::default() };
    let mut rec = Box::new(sonofrag::record::mcap::McapRecorder::create(mcap_dir.join("small.mcap"), options).unwrap());
    for m in &messages {
        rec.on_message(m).unwrap();
    }
    rec.finish().unwrap();
}

/// The engine-state reader (`engine::read_state`, checkpoints), on the state of a small ball
/// 30 steps into its impact on a vibrating plate. The seed is written here by `write_state`
/// rather than kept in `tests/corpus/`, so that it always has the current format.
#[test]
fn the_engine_state_reader_never_panics() {
    use sonofrag::engine::simulation::Simulation;
    let text = "[particles]\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n[particles.lattice_ball]\n\
                diameter_m = 2e-3\nspacing_m = 0.5e-3\n[target]\nkind = \"vibrating\"\nperiod_s = 1e-6\n\
                amplitude_m = 200e-6\n";
    let new_sim = || {
        let scene = sonofrag::scene::Scene::from_toml(text, "engine-state.toml").unwrap();
        let b = sonofrag::scene::build(&scene).unwrap();
        Simulation::new(b.physics, b.particles, b.beams, b.loads)
    };
    let mut sim = new_sim();
    for _ in 0..30 {
        sim.step().unwrap();
    }
    let mut state = Vec::new();
    sonofrag::engine::write_state(&sim, &mut state).unwrap();
    let mut target = new_sim();
    let (total, errors) = fuzz("engine-state", &[state], iterations(), |bytes| {
        sonofrag::engine::read_state(&mut target, &mut &bytes[..]).is_ok()
    });
    assert!(errors > 0 && errors < total, "{errors} errors of {total}");
}

/// The run-checkpoint container (`checkpoint.bin`: header JSON, engine state, CRC32), seeded with
/// a real one written by a run stopped at its first checkpoint.
#[test]
fn the_run_checkpoint_reader_never_panics() {
    let dir = std::env::temp_dir().join(format!("sonofrag-fuzz-run-checkpoint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let text = "[particles]\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n[particles.lattice_ball]\n\
                diameter_m = 2e-3\nspacing_m = 0.5e-3\n[end]\ntime_s = 0.2e-6\n\
                [output]\nrecorders = [\"mcap\"]\nfinal_state = false\ncheckpoint_interval_s = 0.1e-6\n";
    let scene = sonofrag::scene::Scene::from_toml(text, "run-checkpoint.toml").unwrap();
    // Interrupted before its first step: the checkpoint it leaves is kept (a finished run removes
    // its own).
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let options = sonofrag::run::RunOptions { out_dir: Some(dir.clone()), interrupt: Some(stop), ..Default::default() };
    sonofrag::run::run(&scene, &options).unwrap();
    let seed = std::fs::read(sonofrag::run::checkpoint::path(&dir)).unwrap();
    assert!(sonofrag::run::checkpoint::parse(&seed).is_ok());
    let (total, errors) =
        fuzz("run-checkpoint", &[seed], iterations(), |bytes| sonofrag::run::checkpoint::parse(bytes).is_ok());
    // Almost every mutation breaks the CRC; the few that keep it (none expected) parse.
    assert!(errors > 0 && errors <= total, "{errors} errors of {total}");
    let _ = std::fs::remove_dir_all(&dir);
}
