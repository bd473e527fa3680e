//! The scene text of a small lattice-ball impact, shared by the integration tests that run one.

/// A lattice ball of `diameter_m` (sphere spacing 0.5 mm) launched at `velocity_m_per_s` on a
/// static plate 1 µm below it, Gear-6 at Δt = 3 ns; `tail` adds further sections (`[end]`,
/// `[output]`).
pub fn lattice_ball_scene(name: &str, seed: u64, diameter_m: f64, velocity_m_per_s: f64, tail: &str) -> String {
    format!(
        r#"
name = "{name}"
seed = {seed}

[particles]
impact_velocity_m_per_s = {velocity_m_per_s:?}
gap_m = 1e-6

[particles.lattice_ball]
diameter_m = {diameter_m:?}
spacing_m = 0.5e-3

[target]
kind = "static"

[integrator]
scheme = "gear6"
time_step_s = 3e-9
{tail}"#
    )
}
