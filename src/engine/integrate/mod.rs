//! Time integrators over the particle state (model.md §6): the Gear 6-value predictor–corrector
//! of [C08] with quaternions, and velocity Verlet as the cheap alternative.

mod gear;
mod verlet;

pub use gear::{Gear6, GearC0, ProbedLoads};
pub use verlet::Verlet;

use super::state::Particles;

/// Particles per parallel task of the integrators' passes. Each task is one plain loop over its
/// particles, so the per-particle body is compiled into that loop. A parallel iterator over single
/// particles called the body once per particle, out of line: the Gear corrector took 0.62 ms a
/// step instead of 0.40–0.46 (docs/performance.md). Any size of a few hundred or more
/// does; 512 and 2048 measured the same.
const CHUNK: usize = 512;

/// Which integrator a scene runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    Gear6,
    Verlet,
}

impl Scheme {
    /// Largest stable ω·Δt of the scheme on an undamped oscillator. Verlet: 2. Gear 6-value with
    /// c0 = 3/16: 0.31, the largest h with spectral radius ≤ 1 of its amplification matrix on
    /// ẍ = −x (computed in `docs/decisions.md`, "Critical time step").
    pub fn stability_limit(&self) -> f64 {
        match self {
            Scheme::Gear6 => 0.31,
            Scheme::Verlet => 2.0,
        }
    }
}

/// An integrator with its per-particle history.
#[derive(Clone, Debug)]
pub enum Integrator {
    Gear6(Gear6),
    Verlet(Verlet),
}

impl Integrator {
    /// Sets up the history from the initial state and the forces evaluated on it.
    pub fn new(scheme: Scheme, c0: GearC0, p: &Particles, dt: f64) -> Self {
        match scheme {
            Scheme::Gear6 => Integrator::Gear6(Gear6::new(p, dt, c0)),
            Scheme::Verlet => Integrator::Verlet(Verlet::new(p)),
        }
    }

    /// Moves the state to the point where the next forces are evaluated.
    pub fn predict(&mut self, p: &mut Particles, dt: f64) {
        match self {
            Integrator::Gear6(g) => g.predict(p, dt),
            Integrator::Verlet(v) => v.drift(p, dt),
        }
    }

    /// Completes the step with the forces and torques in `p`.
    pub fn correct(&mut self, p: &mut Particles, dt: f64) {
        match self {
            Integrator::Gear6(g) => g.correct(p, dt),
            Integrator::Verlet(v) => v.kick(p, dt),
        }
    }

    pub fn quadrature(&self) -> super::energy::Quadrature {
        match self {
            Integrator::Gear6(_) => super::energy::Quadrature::Gear6,
            Integrator::Verlet(_) => super::energy::Quadrature::Trapezoid,
        }
    }
}
