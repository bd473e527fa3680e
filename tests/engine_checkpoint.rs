//! Engine checkpoints (issue 8 item 3): a run continued from `write_state` / `read_state` is
//! bit-identical to the uninterrupted run; a state refuses a simulation it does not belong to;
//! hostile bytes give an error, never a panic or a large allocation.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sonofrag::engine::simulation::{BeamFailure, Simulation};
use sonofrag::engine::{read_state, write_state};

/// Records the largest single allocation made on a thread while it is watched, so that the
/// hostile-bytes test can bound what a read asks for (other tests' threads are not watched).
struct Watching;

thread_local! {
    static WATCHED: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = WATCHED.try_with(|w| {
        if w.get() {
            let _ = LARGEST.try_with(|m| m.set(m.get().max(size)));
        }
    });
}

unsafe impl GlobalAlloc for Watching {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Watching = Watching;

/// `f`'s result and the largest single allocation it made on this thread \[bytes].
fn watched<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|m| m.set(0));
    WATCHED.with(|w| w.set(true));
    let out = f();
    WATCHED.with(|w| w.set(false));
    (out, LARGEST.with(|m| m.get()))
}

/// The reduced 6 mm specimen (1 217 particles, 6 831 beams) meeting a plate that vibrates at
/// 1 µs and 200 µm (peak speed 1 257 m/s, against the ball's 145 m/s): contact from the third
/// step, beams break from the first tens of steps on and the fast lowest particles force
/// neighbour-list rebuilds every few steps; friction and sphere–sphere contacts are on (the
/// defaults).
fn specimen_scene(scheme: &str) -> String {
    format!(
        "[particles]\nspecimen = \"{}/specimens/reduced-6mm\"\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n\
         [target]\nkind = \"vibrating\"\nperiod_s = 1e-6\namplitude_m = 200e-6\n\
         [integrator]\nscheme = \"{scheme}\"\ntime_step_s = 3e-9\n",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// A lattice ball of 2 mm (a few tens of particles) on the same kind of plate, for the tests that
/// read many states.
fn small_scene(extra: &str) -> String {
    format!(
        "[particles]\nimpact_velocity_m_per_s = 145.0\ngap_m = 1e-6\n[particles.lattice_ball]\n\
         diameter_m = 2e-3\nspacing_m = 0.5e-3\n[target]\nkind = \"vibrating\"\nperiod_s = 1e-6\n\
         amplitude_m = 200e-6\n{extra}\n"
    )
}

fn state(sim: &Simulation) -> Vec<u8> {
    let mut bytes = Vec::new();
    write_state(sim, &mut bytes).unwrap();
    bytes
}

fn run(sim: &mut Simulation, steps: u64) -> Vec<Vec<BeamFailure>> {
    (0..steps)
        .map(|_| {
            sim.step().unwrap();
            sim.failures.clone()
        })
        .collect()
}

/// Every value a run exposes, as bits (and failures as their exact `Debug` text, which writes
/// each f64 as the shortest text that reads back to its bits).
fn observables(sim: &mut Simulation) -> Vec<(String, Vec<u64>)> {
    let mut out = Vec::new();
    let p = &sim.particles;
    let v3 = |v: &[sonofrag::engine::math::Vec3]| v.iter().flat_map(|x| x.iter().map(|c| c.to_bits())).collect();
    out.push(("pos".to_string(), v3(&p.pos)));
    out.push(("vel".to_string(), v3(&p.vel)));
    out.push(("quat".to_string(), p.quat.iter().flat_map(|q| q.coords.iter().map(|c| c.to_bits())).collect()));
    out.push(("angvel".to_string(), v3(&p.angvel)));
    out.push(("rot".to_string(), p.rot.iter().flat_map(|m| m.iter().map(|c| c.to_bits())).collect()));
    out.push(("force".to_string(), v3(&p.force)));
    out.push(("torque".to_string(), v3(&p.torque)));
    out.push(("intact".to_string(), sim.beams.intact.iter().map(|&b| b as u64).collect()));
    out.push(("failure_time".to_string(), sim.beams.failure_time.iter().map(|t| t.to_bits()).collect()));
    let r = sim.plate;
    let opt = |x: Option<f64>| x.map_or(u64::MAX, f64::to_bits);
    out.push((
        "plate".to_string(),
        vec![
            r.force_n.to_bits(),
            r.touching_particles,
            opt(r.first_contact_s),
            opt(r.last_contact_s),
            r.peak_force_n.to_bits(),
            r.max_overlap_m.to_bits(),
        ],
    ));
    let l = &sim.ledger;
    out.push((
        "ledger".to_string(),
        [
            l.plate_work.value_j(),
            l.contact_damping.value_j(),
            l.plate_damping.value_j(),
            l.friction.value_j(),
            l.background_damping.value_j(),
            l.external_work.value_j(),
            l.breakage_j,
        ]
        .map(f64::to_bits)
        .to_vec(),
    ));
    let e = sim.energies();
    out.push((
        "energies".to_string(),
        [
            e.time_s,
            e.kinetic_translational_j,
            e.kinetic_rotational_j,
            e.beam_elastic_j,
            e.contact_elastic_j,
            e.plate_contact_elastic_j,
            e.plate_work_j,
            e.external_work_j,
            e.contact_damping_dissipated_j,
            e.plate_damping_dissipated_j,
            e.friction_dissipated_j,
            e.background_damping_dissipated_j,
            e.breakage_dissipated_j,
        ]
        .map(f64::to_bits)
        .to_vec(),
    ));
    out.push((
        "counters".to_string(),
        vec![sim.step, sim.time_s.to_bits(), sim.neighbor_builds(), sim.candidate_pairs() as u64],
    ));
    out.push(("touching_pairs".to_string(), vec![sim.touching_pairs() as u64]));
    out
}

/// Run A goes 2N steps straight. The checkpointed run goes N steps, writes its state, and a fresh
/// simulation of the same scene reads it and goes N more; it is itself resumed from an earlier
/// checkpoint at `first` < N, taken while the ball is on the plate, so the chain
/// 0 → first → N → 2N is written and read twice. Every exposed value is compared by its bits at
/// both checkpoints and at the end, the failures of every step, and the whole state as written.
fn continuation_is_bit_identical(scheme: &str, first: u64, n: u64) {
    let scene = specimen_scene(scheme);
    let stops = [first, n, 2 * n];
    let mut a = common::simulation(&scene);
    assert_eq!(a.particles.len(), 1217);
    let start_pairs = a.candidate_pairs();
    let (mut failures_a, mut at_a, mut done) = (Vec::new(), Vec::new(), 0);
    let mut builds = Vec::new();
    for &stop in &stops {
        failures_a.extend(run(&mut a, stop - done));
        done = stop;
        builds.push(a.neighbor_builds());
        at_a.push((observables(&mut a), state(&a), a.plate.touching_particles, a.candidate_pairs()));
    }

    let mut c = common::simulation(&scene);
    let (mut failures_c, mut done) = (Vec::new(), 0);
    for (k, &stop) in stops.iter().enumerate() {
        failures_c.extend(run(&mut c, stop - done));
        done = stop;
        let (obs, bytes, ..) = &at_a[k];
        for ((name, xa), (_, xc)) in obs.iter().zip(observables(&mut c)) {
            let diff = xa.iter().zip(&xc).position(|(x, y)| x != y);
            assert!(
                xa.len() == xc.len() && diff.is_none(),
                "{scheme}, step {stop}: {name} differs (first at {diff:?})"
            );
        }
        // Everything the state holds, the private parts included (integrator history, powers,
        // neighbour list, beam status), is the same too.
        let saved = state(&c);
        assert!(&saved == bytes, "{scheme}, step {stop}: the states differ");
        if stop == 2 * n {
            break;
        }
        eprintln!(
            "{scheme}: checkpoint at step {stop} of {} particles, {} beams, {} candidate pairs: {} bytes",
            c.particles.len(),
            c.beams.len(),
            c.candidate_pairs(),
            saved.len()
        );
        // A fresh simulation of the same scene continues from the state.
        c = common::simulation(&scene);
        read_state(&mut c, &mut &saved[..]).unwrap();
        assert_eq!(state(&c), saved, "the state read back does not write the same bytes");
    }
    for (k, (fa, fc)) in failures_a.iter().zip(&failures_c).enumerate() {
        assert_eq!(format!("{fa:?}"), format!("{fc:?}"), "{scheme}: failures differ at step {}", k + 1);
    }
    assert_eq!(failures_a.len(), failures_c.len());

    // The windows must hold what the test is about.
    let broken = |from: u64, to: u64| failures_a[from as usize..to as usize].iter().map(Vec::len).sum::<usize>();
    assert!(at_a[0].2 > 0, "the first checkpoint is not mid-contact with the plate");
    assert!(broken(first, n) > 0 && broken(n, 2 * n) > 0, "no beam broke after a checkpoint");
    assert!(builds[1] > builds[0] && builds[2] > builds[1], "no neighbour rebuild after a checkpoint");
    assert_ne!(at_a[1].3, start_pairs, "the candidate pairs at the second checkpoint are those of the start");
    eprintln!(
        "{scheme}: {} particles on the plate at step {first}, {} at step {n}, {} at step {}; beams broken \
         {} / {} / {} in the three windows; neighbour builds {builds:?}; candidate pairs {start_pairs} at the \
         start, {} at step {n}",
        at_a[0].2,
        at_a[1].2,
        at_a[2].2,
        2 * n,
        broken(0, first),
        broken(first, n),
        broken(n, 2 * n),
        at_a[1].3
    );
}

#[test]
fn gear6_continues_bit_identically_from_a_checkpoint() {
    // Step 80: on the plate; step 180: the list was rebuilt with new pairs; up to 360 the plate
    // comes back and hits the ball again.
    continuation_is_bit_identical("gear6", 80, 180);
}

#[test]
fn verlet_continues_bit_identically_from_a_checkpoint() {
    continuation_is_bit_identical("verlet", 80, 180);
}

#[test]
fn a_state_refuses_another_scene() {
    let mut sim = common::simulation(&small_scene(""));
    run(&mut sim, 10);
    let saved = state(&sim);
    let err = |scene: &str| {
        let mut other = common::simulation(scene);
        let before = state(&other);
        let e = read_state(&mut other, &mut &saved[..]).unwrap_err().to_string();
        assert_eq!(state(&other), before, "a refused state changed the simulation");
        e
    };
    // Another particle count.
    let bigger = small_scene("").replace("diameter_m = 2e-3", "diameter_m = 2.5e-3");
    let n_small = sim.particles.len();
    let n_big = common::simulation(&bigger).particles.len();
    assert_ne!(n_small, n_big);
    let e = err(&bigger);
    assert!(e.contains(&format!("{n_small} particles, this scene has {n_big}")), "{e}");
    // The same counts, other thresholds.
    let e = err(&small_scene("[failure]\nstrain_scale = 0.03"));
    assert!(e.contains("beam thresholds differ"), "{e}");
    // Another integrator, another time step, another plate.
    let e = err(&small_scene("[integrator]\nscheme = \"verlet\""));
    assert!(e.contains("integrator Gear-6, this scene runs velocity Verlet"), "{e}");
    let e = err(&small_scene("[integrator]\ntime_step_s = 2e-9"));
    assert!(e.contains("time step 3e-9 s, this scene has 2e-9 s"), "{e}");
    let e = err(&small_scene("").replace("amplitude_m = 200e-6", "amplitude_m = 100e-6"));
    assert!(e.contains("the physics"), "{e}");
    // The right scene takes it.
    let mut same = common::simulation(&small_scene(""));
    read_state(&mut same, &mut &saved[..]).unwrap();
}

/// Fixes the CRC of a state whose body was edited, so that the checks behind it are reached.
fn with_crc(mut bytes: Vec<u8>) -> Vec<u8> {
    if bytes.len() >= 4 {
        let body = bytes.len() - 4;
        let crc = crc32fast::hash(&bytes[..body]);
        bytes[body..].copy_from_slice(&crc.to_le_bytes());
    }
    bytes
}

#[test]
fn hostile_states_give_errors_without_panic_or_large_allocation() {
    let scene = small_scene("");
    let mut source = common::simulation(&scene);
    run(&mut source, 30);
    let saved = state(&source);
    let pairs = source.candidate_pairs();
    assert!(pairs > 0, "no candidate pairs in the small state");
    let mut sim = common::simulation(&scene);
    let untouched = state(&sim);
    // What an honest read asks for at most, with room for the reader's 64 KiB block.
    let bound = saved.len() + (1 << 16) + 4096;
    let largest = Cell::new(0);
    let read = |sim: &mut Simulation, bytes: &[u8]| {
        let (r, big) = watched(|| read_state(sim, &mut &bytes[..]));
        largest.set(largest.get().max(big));
        assert!(big <= bound, "a read of {} bytes allocated {big} bytes at once", bytes.len());
        r
    };

    // Every truncation.
    for len in 0..saved.len() {
        let e = read(&mut sim, &saved[..len]).expect_err("a truncated state was accepted");
        assert!(e.to_string().starts_with("engine state: "), "{e}");
    }
    assert_eq!(state(&sim), untouched, "a refused state changed the simulation");

    // Seeded flips and overwrites: without the CRC fixed every change is an error; with it the
    // reader must still never panic (a changed float is a valid state).
    let mut rng = ChaCha8Rng::seed_from_u64(20261214);
    let (mut refused, mut taken) = (0, 0);
    for k in 0..6000 {
        let mut b = saved.clone();
        for _ in 0..1 + rng.random_range(0..4) {
            let at = rng.random_range(0..b.len());
            match rng.random_range(0..3) {
                0 => b[at] ^= 1 << rng.random_range(0..8),
                1 => b[at] = [0, 1, 2, 0x7f, 0x80, 0xff][rng.random_range(0..6)],
                _ => b[at] = rng.random(),
            }
        }
        if b == saved {
            continue;
        }
        if k % 2 == 0 {
            read(&mut sim, &b).expect_err("a corrupted state was accepted");
            refused += 1;
        } else {
            match read(&mut sim, &with_crc(b)) {
                Ok(()) => taken += 1,
                Err(_) => refused += 1,
            }
        }
    }
    eprintln!("hostile: {} truncations, {refused} mutations refused, {taken} taken (CRC fixed)", saved.len());

    // A claimed pair count far beyond the data (and beyond n(n−1)/2), with a valid CRC.
    let count_at = saved.len() - 4 - 8 * pairs - 8;
    assert_eq!(u64::from_le_bytes(saved[count_at..count_at + 8].try_into().unwrap()), pairs as u64);
    for claim in [u64::MAX, (sim.particles.len() * (sim.particles.len() - 1) / 2) as u64, pairs as u64 + 1] {
        let mut b = saved[..count_at].to_vec();
        b.extend_from_slice(&claim.to_le_bytes());
        b.extend_from_slice(&saved[count_at + 8..]);
        let e = read(&mut sim, &with_crc(b)).unwrap_err();
        eprintln!("pair count {claim}: {e}");
    }
    // Pairs out of order or out of range, with a valid CRC.
    let first_pair = count_at + 8;
    let mut b = saved.clone();
    b[first_pair..first_pair + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = read(&mut sim, &with_crc(b)).unwrap_err().to_string();
    assert!(e.contains("neighbour pair 0"), "{e}");
    eprintln!("largest allocation of any read: {} bytes (state {} bytes)", largest.get(), saved.len());

    // After all that, the honest state still reads, and gives the source's state.
    read(&mut sim, &saved).unwrap();
    assert_eq!(state(&sim), saved);
}
