//! What the simulation loop calls: publishes the start-of-run messages, then after every step the
//! step's beam failures and, at the scene's cadence, frames, energies and target state.

use std::sync::Arc;

use super::message::{EnergySample, Frame, Message, RunStart, TargetState, Topology};
use super::runner::Publisher;
use crate::engine::energy::Energies;
use crate::engine::simulation::Simulation;

/// Publishing cadence, in steps. An interval of 0 turns that message off.
#[derive(Clone, Copy, Debug)]
pub struct SimulationTap {
    pub frame_interval_steps: u64,
    pub energy_interval_steps: u64,
    pub target_interval_steps: u64,
}

impl SimulationTap {
    /// Publishes `RunStart`, `Topology`, and the step-0 frame, energies and target state.
    pub fn start(&self, publisher: &mut Publisher, run_start: RunStart, sim: &mut Simulation) {
        publisher.publish(Message::RunStart(Arc::new(run_start)));
        publisher.publish(Message::Topology(Arc::new(Topology::from_simulation(sim))));
        let _ = self.sample(publisher, sim, true);
    }

    /// Call after every successful `sim.step()`. Returns the number of beams that failed this step.
    pub fn after_step(&self, publisher: &mut Publisher, sim: &mut Simulation) -> usize {
        self.after_step_sampled(publisher, sim).0
    }

    /// [`SimulationTap::after_step`], also returning the energies when they were sampled at this
    /// step (for the run's balance guard).
    pub fn after_step_sampled(&self, publisher: &mut Publisher, sim: &mut Simulation) -> (usize, Option<Energies>) {
        for f in &sim.failures {
            let f = sim.file_order.as_ref().map_or(*f, |o| o.failure_in_file_order(f));
            publisher.publish(Message::BeamFailed(f));
        }
        let energies = self.sample(publisher, sim, false);
        (sim.failures.len(), energies)
    }

    /// Publishes the final frame, energies and target state if the cadence did not just do so.
    pub fn last(&self, publisher: &mut Publisher, sim: &mut Simulation) {
        let s = sim.step;
        let due = |n: u64| n > 0 && s.is_multiple_of(n);
        if self.frame_interval_steps > 0 && !due(self.frame_interval_steps) {
            publisher.publish(Message::Frame(Arc::new(Frame::from_simulation(sim))));
        }
        if self.energy_interval_steps > 0 && !due(self.energy_interval_steps) {
            publisher.publish(Message::EnergySample(EnergySample::from_simulation(sim)));
        }
        if self.target_interval_steps > 0
            && !due(self.target_interval_steps)
            && let Some(t) = TargetState::from_simulation(sim)
        {
            publisher.publish(Message::TargetState(t));
        }
    }

    fn sample(&self, publisher: &mut Publisher, sim: &mut Simulation, all: bool) -> Option<Energies> {
        let step = sim.step;
        let due = |n: u64| n > 0 && (all || step.is_multiple_of(n));
        if due(self.frame_interval_steps) {
            publisher.publish(Message::Frame(Arc::new(Frame::from_simulation(sim))));
        }
        let mut energies = None;
        if due(self.energy_interval_steps) {
            let sample = EnergySample::from_simulation(sim);
            energies = Some(sample.energies);
            publisher.publish(Message::EnergySample(sample));
        }
        if due(self.target_interval_steps)
            && let Some(t) = TargetState::from_simulation(sim)
        {
            publisher.publish(Message::TargetState(t));
        }
        energies
    }
}
