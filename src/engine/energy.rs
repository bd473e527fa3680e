//! The energy balance (model.md §8 "Energetics"): what is stored, what the plate puts in, and what
//! each mechanism takes out. Every non-conservative power is integrated every step with a
//! quadrature of the integrator's own order, so the balance closes to the integrator's error.

/// How dissipated powers are integrated over time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quadrature {
    /// The Gear 6-value corrector for a first-order ODE Ḋ = P (model.md §6.1, [PANG]), which uses
    /// the power at the predicted state exactly as the particle corrector uses the force.
    Gear6,
    /// Trapezoid rule between consecutive force evaluations: second order, like Verlet.
    Trapezoid,
}

const GEAR6_FIRST_ORDER: [f64; 6] = [95.0 / 288.0, 1.0, 25.0 / 24.0, 35.0 / 72.0, 5.0 / 48.0, 1.0 / 120.0];

/// The running time integral of one power \[J].
#[derive(Clone, Copy, Debug, Default)]
pub struct WorkIntegral {
    /// Gear: scaled derivatives d_k = Δt^k/k!·D^(k); Trapezoid: d\[0] is D and d\[1] the last power.
    d: [f64; 6],
}

impl WorkIntegral {
    pub fn value_j(&self) -> f64 {
        self.d[0]
    }

    /// The whole quadrature state (value and history), for checkpoints.
    pub(crate) fn raw(&self) -> [f64; 6] {
        self.d
    }

    /// Puts back a state saved by [`WorkIntegral::raw`].
    pub(crate) fn from_raw(d: [f64; 6]) -> Self {
        Self { d }
    }

    /// Sets the power at the start of the run.
    pub fn start(&mut self, quadrature: Quadrature, power_w: f64, dt: f64) {
        self.d = [0.0; 6];
        self.d[1] = match quadrature {
            Quadrature::Gear6 => dt * power_w,
            Quadrature::Trapezoid => power_w,
        };
    }

    /// Gear predictor (Pascal triangle); a no-op for the trapezoid rule.
    pub fn predict(&mut self, quadrature: Quadrature) {
        if quadrature == Quadrature::Gear6 {
            let d = &mut self.d;
            for k in 0..5 {
                for j in (k..5).rev() {
                    d[j] += d[j + 1];
                }
            }
        }
    }

    /// Takes in the power evaluated at this step's (predicted) state.
    pub fn correct(&mut self, quadrature: Quadrature, power_w: f64, dt: f64) {
        match quadrature {
            Quadrature::Gear6 => {
                let delta = dt * power_w - self.d[1];
                for (k, c) in GEAR6_FIRST_ORDER.iter().enumerate() {
                    self.d[k] += c * delta;
                }
            }
            Quadrature::Trapezoid => {
                self.d[0] += 0.5 * dt * (self.d[1] + power_w);
                self.d[1] = power_w;
            }
        }
    }

    /// Adds a lump of energy released at one instant (a breaking beam).
    pub fn add_lump(&mut self, energy_j: f64) {
        self.d[0] += energy_j;
    }
}

/// Powers of one force evaluation \[W].
#[derive(Clone, Copy, Debug, Default)]
pub struct Powers {
    pub plate_w: f64,
    pub contact_damping_w: f64,
    pub plate_damping_w: f64,
    pub friction_w: f64,
    pub background_damping_w: f64,
    /// Power dissipated by the beams' damping (≥ 0).
    pub beam_damping_w: f64,
    /// Power of the scene's constant external loads, Σ F·v + T·ω.
    pub external_w: f64,
}

/// How many work integrals the ledger holds.
pub const LEDGER_INTEGRALS: usize = 7;

/// Accumulated work of every non-conservative mechanism.
#[derive(Clone, Copy, Debug, Default)]
pub struct EnergyLedger {
    pub plate_work: WorkIntegral,
    pub contact_damping: WorkIntegral,
    pub plate_damping: WorkIntegral,
    pub friction: WorkIntegral,
    pub background_damping: WorkIntegral,
    pub external_work: WorkIntegral,
    pub beam_damping: WorkIntegral,
    /// Strain energy of beams at the instant they broke \[J].
    pub breakage_j: f64,
}

impl EnergyLedger {
    /// Every integral, in the order of [`EnergyLedger::values`] and of the checkpoint layout.
    pub(crate) fn integrals(&mut self) -> [&mut WorkIntegral; LEDGER_INTEGRALS] {
        [
            &mut self.plate_work,
            &mut self.contact_damping,
            &mut self.plate_damping,
            &mut self.friction,
            &mut self.background_damping,
            &mut self.external_work,
            &mut self.beam_damping,
        ]
    }

    /// Every power, in the order of [`EnergyLedger::integrals`] and of the checkpoint layout.
    pub(crate) fn values(p: &Powers) -> [f64; LEDGER_INTEGRALS] {
        [
            p.plate_w,
            p.contact_damping_w,
            p.plate_damping_w,
            p.friction_w,
            p.background_damping_w,
            p.external_w,
            p.beam_damping_w,
        ]
    }

    pub fn start(&mut self, q: Quadrature, p: &Powers, dt: f64) {
        for (w, v) in self.integrals().into_iter().zip(Self::values(p)) {
            w.start(q, v, dt);
        }
        self.breakage_j = 0.0;
    }

    /// Gear only: the second and third scaled derivatives of every work integral from the
    /// powers at ±s around the start, as for the particles.
    pub fn start_derivatives(&mut self, p0: &Powers, plus: &Powers, minus: &Powers, dt: f64, s: f64) {
        let (v0, vp, vm) = (Self::values(p0), Self::values(plus), Self::values(minus));
        for (k, w) in self.integrals().into_iter().enumerate() {
            w.d[2] = 0.5 * dt * dt * (vp[k] - vm[k]) / (2.0 * s);
            w.d[3] = dt.powi(3) / 6.0 * (vp[k] - 2.0 * v0[k] + vm[k]) / (s * s);
        }
    }

    pub fn predict(&mut self, q: Quadrature) {
        for w in self.integrals() {
            w.predict(q);
        }
    }

    pub fn correct(&mut self, q: Quadrature, p: &Powers, dt: f64) {
        for (w, v) in self.integrals().into_iter().zip(Self::values(p)) {
            w.correct(q, v, dt);
        }
    }
}

/// A snapshot of every energy component \[J].
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Energies {
    pub time_s: f64,
    pub kinetic_translational_j: f64,
    pub kinetic_rotational_j: f64,
    pub beam_elastic_j: f64,
    pub contact_elastic_j: f64,
    pub plate_contact_elastic_j: f64,
    pub plate_work_j: f64,
    /// Work of the scene's constant external loads \[J].
    pub external_work_j: f64,
    pub contact_damping_dissipated_j: f64,
    pub plate_damping_dissipated_j: f64,
    pub friction_dissipated_j: f64,
    pub background_damping_dissipated_j: f64,
    pub breakage_dissipated_j: f64,
    /// Dissipated by the beams' damping \[J]; absent (0) in recordings made before beams had it.
    #[serde(default)]
    pub beam_damping_dissipated_j: f64,
}

impl Energies {
    pub fn kinetic_j(&self) -> f64 {
        self.kinetic_translational_j + self.kinetic_rotational_j
    }

    /// Kinetic plus all stored elastic energy \[J].
    pub fn mechanical_j(&self) -> f64 {
        self.kinetic_j() + self.beam_elastic_j + self.contact_elastic_j + self.plate_contact_elastic_j
    }

    pub fn dissipated_j(&self) -> f64 {
        self.contact_damping_dissipated_j
            + self.plate_damping_dissipated_j
            + self.friction_dissipated_j
            + self.background_damping_dissipated_j
            + self.breakage_dissipated_j
            + self.beam_damping_dissipated_j
    }

    /// Mechanical + dissipated − work put in: constant in exact arithmetic (model.md §8).
    pub fn balance_j(&self) -> f64 {
        self.mechanical_j() + self.dissipated_j() - self.plate_work_j - self.external_work_j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫_0^T cos t dt = sin T; the Gear quadrature error falls at high order, the trapezoid at 2nd.
    #[test]
    fn quadratures_integrate_a_known_power() {
        let err = |q: Quadrature, dt: f64| {
            let mut w = WorkIntegral::default();
            w.start(q, 1.0, dt);
            let n = (2.0 / dt).round() as usize;
            for s in 1..=n {
                w.predict(q);
                w.correct(q, (s as f64 * dt).cos(), dt);
            }
            (w.value_j() - (n as f64 * dt).sin()).abs()
        };
        let trap = err(Quadrature::Trapezoid, 0.01) / err(Quadrature::Trapezoid, 0.005);
        // Second order: halving dt divides the error by 4 (within 5 % for this smooth integrand).
        assert!((trap - 4.0).abs() < 0.2, "trapezoid ratio {trap}");
        // The Gear start-up (derivatives 2..5 start at zero) limits the first steps; what matters
        // is that the error is far below the trapezoid's at the same dt.
        assert!(err(Quadrature::Gear6, 0.01) < 1e-3 * err(Quadrature::Trapezoid, 0.01));
    }
}
