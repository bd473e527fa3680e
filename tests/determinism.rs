//! A scene and a seed fix the run, whatever the thread count.

mod common;

/// A bonded lattice ball of about 2000 particles hitting the plate at 145 m/s with failure,
/// contacts, damping and friction on: every force path and the failure commit run.
const SCENE: &str = r#"
    seed = 3
    [particles]
    impact_velocity_m_per_s = 145.0
    [particles.lattice_ball]
    diameter_m = 8.5e-3
    spacing_m = 0.5e-3
    [contact.damping]
    model = "ratio"
    ratio = 0.05
    [target]
    kind = "vibrating"
    amplitude_m = 20e-6
    period_s = 5e-6
    [integrator]
    time_step_s = 3e-9
"#;

fn final_bits(threads: usize) -> (Vec<u64>, usize, u64) {
    common::in_pool(threads, || {
        let mut sim = common::simulation(SCENE);
        assert!(sim.particles.len() >= 2000, "{} particles", sim.particles.len());
        let mut broken = 0;
        for _ in 0..1000 {
            sim.step().unwrap();
            broken += sim.failures.len();
        }
        let balance = sim.energies().balance_j();
        let p = &sim.particles;
        let bits = (0..p.len())
            .flat_map(|i| p.pos[i].iter().chain(p.vel[i].iter()).chain(p.angvel[i].iter()).copied().collect::<Vec<_>>())
            .chain(std::iter::once(balance))
            .map(f64::to_bits)
            .collect();
        (bits, broken, sim.neighbor_builds())
    })
}

#[test]
fn one_and_two_threads_give_identical_bits() {
    let (a, broken, builds) = final_bits(1);
    let (b, broken_b, _) = final_bits(2);
    // The comparison must cover a run in which something happens.
    assert!(broken > 0, "no beam broke: the scene does not exercise the failure path");
    assert!(builds > 1, "the neighbour list was never rebuilt");
    assert_eq!(broken, broken_b);
    let first_difference = a.iter().zip(&b).position(|(x, y)| x != y);
    assert_eq!(first_difference, None, "states differ");
}
