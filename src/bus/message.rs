//! The messages of a run: one type each, serde, SI units in every field name.
//!
//! Every floating-point value is the engine's own `f64`, unrounded, so that a replay reproduces the
//! live analysis bit for bit.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::engine::energy::Energies;
use crate::engine::layout::{beams_in_file_order, particles_in_file_order};
use crate::engine::simulation::{BeamFailure, Simulation};

/// The program version recorded in [`RunStart`].
pub const PROGRAM_VERSION: &str = env!("CARGO_PKG_VERSION");

/// What the run is: sent once, first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunStart {
    pub scene_name: String,
    /// The scene file as given (TOML text).
    pub scene_toml: String,
    /// Every seed of the run by purpose, e.g. `{"scene": 1}`.
    pub seeds: BTreeMap<String, u64>,
    /// Content hash of the specimen (`fnv1a64:…`, schemas/specimen.json), when the particles come
    /// from a specimen file.
    pub specimen_hash: Option<String>,
    pub program_version: String,
    pub time_step_s: f64,
}

/// The initial particles and beams: sent once, after [`RunStart`]. Particle and beam order is the
/// specimen file's (the engine may hold another, `engine::layout`) and is the index space of
/// every later message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    pub radius_m: Vec<f64>,
    pub mass_kg: Vec<f64>,
    /// Particle indices (i, j) of each beam.
    pub beam_ends: Vec<[u32; 2]>,
    pub rest_length_m: Vec<f64>,
    pub strain_threshold: Vec<f64>,
    pub bending_threshold_rad: Vec<f64>,
    /// Whether each beam is intact at the start.
    pub intact: Vec<bool>,
}

impl Topology {
    pub fn from_simulation(sim: &Simulation) -> Self {
        let (p, b) = (&sim.particles, &sim.beams);
        let o = sim.file_order.as_deref();
        let mut beam_ends = beams_in_file_order(&b.ends, o);
        if let Some(o) = o {
            for e in &mut beam_ends {
                *e = e.map(|k| o.particle_file[k as usize]);
            }
        }
        Self {
            radius_m: particles_in_file_order(&p.radius, o),
            mass_kg: particles_in_file_order(&p.mass, o),
            beam_ends,
            rest_length_m: beams_in_file_order(&b.rest_length, o),
            strain_threshold: beams_in_file_order(&b.strain_threshold, o),
            bending_threshold_rad: beams_in_file_order(&b.bending_threshold, o),
            intact: beams_in_file_order(&b.intact, o),
        }
    }

    pub fn particle_count(&self) -> usize {
        self.radius_m.len()
    }

    pub fn beam_count(&self) -> usize {
        self.beam_ends.len()
    }
}

/// The state of every particle at the end of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub step: u64,
    pub time_s: f64,
    pub position_m: Vec<[f64; 3]>,
    /// Body → lab quaternion (w, x, y, z), as the engine holds it (not renormalised).
    pub orientation: Vec<[f64; 4]>,
    pub velocity_m_per_s: Vec<[f64; 3]>,
    pub angular_velocity_rad_per_s: Vec<[f64; 3]>,
}

impl Frame {
    pub fn from_simulation(sim: &Simulation) -> Self {
        let p = &sim.particles;
        let o = sim.file_order.as_deref();
        let xyz =
            |v: &[crate::engine::math::Vec3]| particles_in_file_order(v, o).iter().map(|v| [v.x, v.y, v.z]).collect();
        Self {
            step: sim.step,
            time_s: sim.time_s,
            position_m: xyz(&p.pos),
            orientation: particles_in_file_order(&p.quat, o).iter().map(|q| [q.w, q.i, q.j, q.k]).collect(),
            velocity_m_per_s: xyz(&p.vel),
            angular_velocity_rad_per_s: xyz(&p.angvel),
        }
    }

    pub fn particle_count(&self) -> usize {
        self.position_m.len()
    }
}

/// A beam failure, exactly as the engine reports it (time, beam, ends, midpoint, strain, angles,
/// the two terms of the criterion, the failing mode and the released energy).
pub type BeamFailed = BeamFailure;

/// Every component of the energy balance at one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnergySample {
    pub step: u64,
    pub energies: Energies,
}

impl EnergySample {
    pub fn from_simulation(sim: &mut Simulation) -> Self {
        Self { step: sim.step, energies: sim.energies() }
    }
}

/// The target plate at one step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetState {
    pub step: u64,
    pub time_s: f64,
    pub plate_height_m: f64,
    pub plate_velocity_m_per_s: f64,
    /// Total force of the plate on the sample at the last evaluation \[N].
    pub plate_force_n: f64,
    pub touching_particles: u64,
}

impl TargetState {
    /// `None` when the scene has no plate.
    pub fn from_simulation(sim: &Simulation) -> Option<Self> {
        let plate = sim.physics.plate?;
        let t = sim.time_s;
        Some(Self {
            step: sim.step,
            time_s: t,
            plate_height_m: plate.motion.height(t),
            plate_velocity_m_per_s: plate.motion.velocity(t),
            plate_force_n: sim.plate.force_n,
            touching_particles: sim.plate.touching_particles,
        })
    }
}

/// How the run ended: sent once, last.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunEnd {
    /// Why the run stopped (`time_reached`, `quiet`, `max_time_reached`, `interrupted`,
    /// `non_finite`, …).
    pub reason: String,
    pub step: u64,
    pub final_time_s: f64,
    pub broken_beams: u64,
    /// Messages published before this one, by kind (the [`MessageKind::name`]s).
    pub messages: BTreeMap<String, u64>,
    /// Wall time the simulation spent blocked on full stage channels (backpressure) \[s].
    pub backpressure_wait_s: f64,
}

/// One message on the bus. Cloning is cheap: large payloads are shared.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    RunStart(Arc<RunStart>),
    Topology(Arc<Topology>),
    Frame(Arc<Frame>),
    BeamFailed(BeamFailed),
    EnergySample(EnergySample),
    TargetState(TargetState),
    RunEnd(Arc<RunEnd>),
}

/// The kind of a [`Message`], for counting and routing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MessageKind {
    RunStart,
    Topology,
    Frame,
    BeamFailed,
    EnergySample,
    TargetState,
    RunEnd,
}

impl MessageKind {
    pub const ALL: [MessageKind; 7] = [
        MessageKind::RunStart,
        MessageKind::Topology,
        MessageKind::Frame,
        MessageKind::BeamFailed,
        MessageKind::EnergySample,
        MessageKind::TargetState,
        MessageKind::RunEnd,
    ];

    /// snake_case name, used in counters and file names.
    pub fn name(self) -> &'static str {
        match self {
            MessageKind::RunStart => "run_start",
            MessageKind::Topology => "topology",
            MessageKind::Frame => "frame",
            MessageKind::BeamFailed => "beam_failed",
            MessageKind::EnergySample => "energy_sample",
            MessageKind::TargetState => "target_state",
            MessageKind::RunEnd => "run_end",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

impl Message {
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::RunStart(_) => MessageKind::RunStart,
            Message::Topology(_) => MessageKind::Topology,
            Message::Frame(_) => MessageKind::Frame,
            Message::BeamFailed(_) => MessageKind::BeamFailed,
            Message::EnergySample(_) => MessageKind::EnergySample,
            Message::TargetState(_) => MessageKind::TargetState,
            Message::RunEnd(_) => MessageKind::RunEnd,
        }
    }

    /// Simulated time of the message \[s]; 0 for the start-of-run messages.
    pub fn time_s(&self) -> f64 {
        match self {
            Message::RunStart(_) | Message::Topology(_) => 0.0,
            Message::Frame(f) => f.time_s,
            Message::BeamFailed(b) => b.time_s,
            Message::EnergySample(e) => e.energies.time_s,
            Message::TargetState(t) => t.time_s,
            Message::RunEnd(e) => e.final_time_s,
        }
    }
}
