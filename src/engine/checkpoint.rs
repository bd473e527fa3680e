//! Exact save and restore of a running engine (issue 8, item 3: checkpoints).
//!
//! [`write_state`] writes every part of a [`Simulation`] that evolves in time; [`read_state`]
//! puts it back into a simulation freshly made by `Simulation::new` from the same scene, after
//! which every later step gives the same bits as the uninterrupted run (docs/decisions.md,
//! "Engine checkpoints"). Static data (radii, masses, beams, physics, loads) is not saved: the
//! scene rebuilds it, and a fingerprint checks that it is the same.
//!
//! # Layout (format version 2)
//!
//! Little-endian throughout; `f64` as its IEEE bits (`to_bits`), so every value comes back
//! exactly, NaN payloads included. `n` is the particle count, `b` the beam count.
//!
//! | field | type |
//! |---|---|
//! | magic `b"sonofrag-engine\0"` | 16 bytes |
//! | format version (2) | u32 |
//! | particle count `n`, beam count `b` | u64, u64 |
//! | scheme (0 Gear-6, 1 velocity Verlet) | u8 |
//! | time step \[s] | f64 |
//! | fingerprint: FNV-1a 64 of the particles' radius, mass, inertia; of the beam ends; of the beam rest lengths and body axes (n, u); of the beam thresholds (ε_th, θ_th); of the constant loads and fixed particles; of the physics (its `Debug` text) | 6 × u64 |
//! | neighbour list present (0/1) | u8 |
//! | time \[s], step | f64, u64 |
//! | pos, vel, quat (i, j, k, w), angvel, rot (column-major), force, torque | (3 + 3 + 4 + 3 + 9 + 3 + 3)·n × f64 |
//! | integrator history: Gear-6 r2..r5 (x, y, z) then q1..q5 (i, j, k, w); Verlet a, α | 32·n or 6·n × f64 |
//! | beams: intact (0/1), private status (0 intact, 2 broken), failure time \[s] | b × u8, b × u8, b × f64 |
//! | plate record: force, touching, first contact (flag u8 + f64), last contact (flag u8 + f64), peak force, deepest overlap | f64, u64, u8, f64, u8, f64, f64, f64 |
//! | ledger: plate work, contact damping, plate damping, friction, background damping, external work, beam damping, each its 6 quadrature values; breakage | 42 × f64, f64 |
//! | powers of the last evaluation: plate, contact damping, plate damping, friction, background damping, external, beam damping | 7 × f64 |
//! | if the neighbour list is present: built (0/1), build count, reference positions (count 0 or n, then 3 × count f64), pairs (count, then count × (i, j) u32) | u8, u64, u64, f64…, u64, u32… |
//! | CRC-32 (IEEE, `crc32fast`) of every byte before it | u32 |
//!
//! The reader checks the header against the simulation before it reads any array, reads every
//! array with the simulation's own sizes (only the pair count comes from the file; it is bounded
//! by n(n−1)/2 and the pairs are stored as they arrive, so memory grows only with bytes actually
//! read), then checks the CRC and the consistency of what it read, and only then overwrites the
//! simulation: on any error the simulation is left as it was. It reads exactly the state and no
//! byte after it.

use std::fmt;
use std::io::{self, Read, Write};

use super::energy::{EnergyLedger, LEDGER_INTEGRALS, Powers, WorkIntegral};
use super::integrate::{Integrator, Scheme};
use super::math::{Mat3, Quat, Vec3};
use super::simulation::{BEAM_BROKEN, BEAM_OK, PlateRecord, Simulation};

/// The first 16 bytes of an engine state.
pub const MAGIC: [u8; 16] = *b"sonofrag-engine\0";
/// The layout version this program writes and reads.
pub const FORMAT_VERSION: u32 = 2;

/// Bytes buffered between the writer or reader and the stream.
const CHUNK: usize = 1 << 16;

/// Why an engine state cannot be read into a simulation; the message names what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CheckpointError(String);

impl CheckpointError {
    fn new(msg: impl Into<String>) -> Self {
        Self(format!("engine state: {}", msg.into()))
    }

    /// The message, as `Display` shows it.
    pub fn message(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CheckpointError {}

/// [`crate::hash::Fnv1a64`] over the engine's values, little-endian.
struct Fnv(crate::hash::Fnv1a64);

impl Fnv {
    fn new() -> Self {
        Fnv(crate::hash::Fnv1a64::new())
    }
    fn bytes(&mut self, b: &[u8]) {
        self.0.bytes(b);
    }
    fn u64(&mut self, x: u64) {
        self.bytes(&x.to_le_bytes());
    }
    fn f64(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    fn vec3(&mut self, v: &Vec3) {
        for &x in v.iter() {
            self.f64(x);
        }
    }
}

/// The fingerprint groups, in file order, with the words an error uses for each.
const FINGERPRINT_NAMES: [&str; 6] = [
    "the particles' radii, masses or inertia",
    "the beam ends",
    "the beam rest lengths or body axes",
    "the beam thresholds",
    "the constant loads or fixed particles",
    "the physics (time step, integrator, plate, contact law, beam section or damping)",
];

/// Hashes of the static data of `sim` that a state belongs to.
fn fingerprint(sim: &Simulation) -> [u64; 6] {
    let p = &sim.particles;
    let b = &sim.beams;
    let mut h = [(); 6].map(|_| Fnv::new());
    h[0].u64(p.len() as u64);
    for i in 0..p.len() {
        h[0].f64(p.radius[i]);
        h[0].f64(p.mass[i]);
        h[0].f64(p.inertia[i]);
    }
    h[1].u64(b.len() as u64);
    for e in &b.ends {
        h[1].u64(e[0] as u64);
        h[1].u64(e[1] as u64);
    }
    h[2].u64(b.len() as u64);
    for k in 0..b.len() {
        h[2].f64(b.rest_length[k]);
        for v in b.axis_body[k].iter().chain(&b.ref_body[k]) {
            h[2].vec3(v);
        }
    }
    h[3].u64(b.len() as u64);
    for k in 0..b.len() {
        h[3].f64(b.strain_threshold[k]);
        h[3].f64(b.bending_threshold[k]);
    }
    h[4].u64(sim.loads.external.len() as u64);
    for (i, f, t) in &sim.loads.external {
        h[4].u64(*i as u64);
        h[4].vec3(f);
        h[4].vec3(t);
    }
    h[4].u64(sim.loads.fixed.len() as u64);
    for &i in &sim.loads.fixed {
        h[4].u64(i as u64);
    }
    // Debug of f64 is the shortest text that reads back to the same bits, so the text of the
    // physics changes exactly when some parameter does.
    h[5].bytes(format!("{:?}", sim.physics).as_bytes());
    h.map(|x| x.0.0)
}

fn scheme_code(s: Scheme) -> u8 {
    match s {
        Scheme::Gear6 => 0,
        Scheme::Verlet => 1,
    }
}

fn scheme_name(code: u8) -> String {
    match code {
        0 => "Gear-6".into(),
        1 => "velocity Verlet".into(),
        c => format!("unknown scheme {c}"),
    }
}

/// A buffered writer that keeps the CRC of everything it wrote.
struct Out<'a, W: Write> {
    w: &'a mut W,
    buf: Vec<u8>,
    crc: crc32fast::Hasher,
}

impl<W: Write> Out<'_, W> {
    fn bytes(&mut self, b: &[u8]) -> io::Result<()> {
        self.buf.extend_from_slice(b);
        if self.buf.len() >= CHUNK { self.flush() } else { Ok(()) }
    }
    fn flush(&mut self) -> io::Result<()> {
        self.crc.update(&self.buf);
        self.w.write_all(&self.buf)?;
        self.buf.clear();
        Ok(())
    }
    fn u8(&mut self, x: u8) -> io::Result<()> {
        self.bytes(&[x])
    }
    fn u32(&mut self, x: u32) -> io::Result<()> {
        self.bytes(&x.to_le_bytes())
    }
    fn u64(&mut self, x: u64) -> io::Result<()> {
        self.bytes(&x.to_le_bytes())
    }
    fn f64(&mut self, x: f64) -> io::Result<()> {
        self.u64(x.to_bits())
    }
    fn f64s<'b>(&mut self, xs: impl IntoIterator<Item = &'b f64>) -> io::Result<()> {
        for &x in xs {
            self.f64(x)?;
        }
        Ok(())
    }
    fn vec3s(&mut self, v: &[Vec3]) -> io::Result<()> {
        self.f64s(v.iter().flat_map(|x| x.iter()))
    }
    fn quats(&mut self, q: &[Quat]) -> io::Result<()> {
        self.f64s(q.iter().flat_map(|x| x.coords.iter()))
    }
    fn option(&mut self, x: Option<f64>) -> io::Result<()> {
        self.u8(x.is_some() as u8)?;
        self.f64(x.unwrap_or(0.0))
    }
    fn finish(mut self) -> io::Result<()> {
        self.flush()?;
        let crc = self.crc.finalize();
        self.w.write_all(&crc.to_le_bytes())?;
        self.w.flush()
    }
}

/// Writes every part of `sim` that evolves in time to `w` (the layout is in the module's doc).
pub fn write_state(sim: &Simulation, w: &mut impl Write) -> io::Result<()> {
    let (integrator, beam_status, powers, neighbors) = sim.checkpoint_parts();
    let p = &sim.particles;
    let mut o = Out { w, buf: Vec::with_capacity(CHUNK + 64), crc: crc32fast::Hasher::new() };
    o.bytes(&MAGIC)?;
    o.u32(FORMAT_VERSION)?;
    o.u64(p.len() as u64)?;
    o.u64(sim.beams.len() as u64)?;
    o.u8(scheme_code(sim.physics.scheme))?;
    o.f64(sim.physics.time_step_s)?;
    for h in fingerprint(sim) {
        o.u64(h)?;
    }
    o.u8(neighbors.is_some() as u8)?;

    o.f64(sim.time_s)?;
    o.u64(sim.step)?;
    o.vec3s(&p.pos)?;
    o.vec3s(&p.vel)?;
    o.quats(&p.quat)?;
    o.vec3s(&p.angvel)?;
    o.f64s(p.rot.iter().flat_map(|m| m.as_slice()))?;
    o.vec3s(&p.force)?;
    o.vec3s(&p.torque)?;

    match integrator {
        Integrator::Gear6(g) => {
            let (translation, rotation) = g.history();
            o.vec3s(translation.as_flattened())?;
            o.quats(rotation.as_flattened())?;
        }
        Integrator::Verlet(v) => o.vec3s(v.acc().as_flattened())?,
    }

    for &ok in &sim.beams.intact {
        o.u8(ok as u8)?;
    }
    o.bytes(beam_status)?;
    o.f64s(&sim.beams.failure_time)?;

    let r = &sim.plate;
    o.f64(r.force_n)?;
    o.u64(r.touching_particles)?;
    o.option(r.first_contact_s)?;
    o.option(r.last_contact_s)?;
    o.f64(r.peak_force_n)?;
    o.f64(r.max_overlap_m)?;

    for w in ledger_integrals(&sim.ledger) {
        o.f64s(&w.raw())?;
    }
    o.f64(sim.ledger.breakage_j)?;
    o.f64s(&powers_values(powers))?;

    if let Some(nl) = neighbors {
        let (built, ref_pos) = nl.build_state();
        o.u8(built as u8)?;
        o.u64(nl.builds)?;
        o.u64(ref_pos.len() as u64)?;
        o.vec3s(ref_pos)?;
        o.u64(nl.pairs.len() as u64)?;
        for &[i, j] in &nl.pairs {
            o.u32(i)?;
            o.u32(j)?;
        }
    }
    o.finish()
}

fn ledger_integrals(l: &EnergyLedger) -> [WorkIntegral; LEDGER_INTEGRALS] {
    let mut l = *l;
    l.integrals().map(|w| *w)
}

fn powers_values(p: &Powers) -> [f64; LEDGER_INTEGRALS] {
    EnergyLedger::values(p)
}

/// A reader of exact byte counts that keeps the CRC of everything it read and the name of the
/// part it is in, for the error of a truncated file.
struct In<'a, R: Read> {
    r: &'a mut R,
    buf: Vec<u8>,
    crc: crc32fast::Hasher,
    part: &'static str,
}

impl<R: Read> In<'_, R> {
    /// Reads exactly `n ≤ CHUNK` bytes into the buffer.
    fn fill(&mut self, n: usize) -> Result<&[u8], CheckpointError> {
        debug_assert!(n <= CHUNK);
        self.buf.resize(n, 0);
        if let Err(e) = self.r.read_exact(&mut self.buf) {
            return Err(if e.kind() == io::ErrorKind::UnexpectedEof {
                CheckpointError::new(format!("truncated: the data ends in {}", self.part))
            } else {
                CheckpointError::new(format!("read error in {}: {e}", self.part))
            });
        }
        self.crc.update(&self.buf);
        Ok(&self.buf)
    }
    fn array<const K: usize>(&mut self) -> Result<[u8; K], CheckpointError> {
        Ok(self.fill(K)?.try_into().expect("K bytes"))
    }
    fn u8(&mut self) -> Result<u8, CheckpointError> {
        Ok(self.array::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, CheckpointError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, CheckpointError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, CheckpointError> {
        Ok(f64::from_bits(self.u64()?))
    }
    /// `count` values of `size` bytes each, decoded by `each`, in blocks of at most CHUNK bytes.
    fn items(&mut self, count: usize, size: usize, mut each: impl FnMut(&[u8])) -> Result<(), CheckpointError> {
        let per_block = CHUNK / size;
        let mut left = count;
        while left > 0 {
            let k = left.min(per_block);
            for item in self.fill(k * size)?.chunks_exact(size) {
                each(item);
            }
            left -= k;
        }
        Ok(())
    }
    /// `count` f64 values (count from the simulation's sizes, never from the file).
    fn f64s(&mut self, count: usize) -> Result<Vec<f64>, CheckpointError> {
        let mut v = Vec::with_capacity(count);
        self.items(count, 8, |b| v.push(f64::from_bits(u64::from_le_bytes(b.try_into().expect("8 bytes")))))?;
        Ok(v)
    }
    fn vec3s(&mut self, count: usize) -> Result<Vec<Vec3>, CheckpointError> {
        Ok(self.f64s(3 * count)?.chunks_exact(3).map(Vec3::from_column_slice).collect())
    }
    fn quats(&mut self, count: usize) -> Result<Vec<Quat>, CheckpointError> {
        Ok(self.f64s(4 * count)?.chunks_exact(4).map(|c| Quat::new(c[3], c[0], c[1], c[2])).collect())
    }
    fn bytes(&mut self, count: usize) -> Result<Vec<u8>, CheckpointError> {
        let mut v = Vec::with_capacity(count);
        self.items(count, 1, |b| v.push(b[0]))?;
        Ok(v)
    }
    fn flag(&mut self, what: &str) -> Result<bool, CheckpointError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            x => Err(CheckpointError::new(format!("{what} is {x}, not 0 or 1"))),
        }
    }
    fn option(&mut self, what: &str) -> Result<Option<f64>, CheckpointError> {
        let some = self.flag(what)?;
        let x = self.f64()?;
        Ok(some.then_some(x))
    }
}

/// The evolving state as read, before it replaces the simulation's.
struct State {
    time_s: f64,
    step: u64,
    pos: Vec<Vec3>,
    vel: Vec<Vec3>,
    quat: Vec<Quat>,
    angvel: Vec<Vec3>,
    rot: Vec<Mat3>,
    force: Vec<Vec3>,
    torque: Vec<Vec3>,
    /// Gear-6: r2..r5 and q1..q5, flattened; Verlet: a, α flattened (and no quaternions).
    history_vec3: Vec<Vec3>,
    history_quat: Vec<Quat>,
    intact: Vec<u8>,
    beam_status: Vec<u8>,
    failure_time: Vec<f64>,
    plate: PlateRecord,
    ledger: [[f64; 6]; LEDGER_INTEGRALS],
    breakage_j: f64,
    powers: [f64; LEDGER_INTEGRALS],
    neighbors: Option<SavedList>,
}

/// The neighbour list's part of a state.
struct SavedList {
    built: bool,
    builds: u64,
    ref_pos: Vec<Vec3>,
    pairs: Vec<[u32; 2]>,
}

/// Overwrites the evolving state of `sim` — a simulation freshly made by `Simulation::new` from
/// the same scene — with the state read from `r`. Checks first that the bytes are an engine
/// state of this format version that belongs to this simulation (particle and beam counts,
/// scheme, time step, fingerprint of the static data), then the CRC and the consistency of the
/// state; returns an error naming what is wrong, and then leaves `sim` unchanged. Never panics,
/// and allocates no more than the simulation's own sizes justify, whatever the bytes.
pub fn read_state(sim: &mut Simulation, r: &mut impl Read) -> Result<(), CheckpointError> {
    let mut i = In { r, buf: Vec::new(), crc: crc32fast::Hasher::new(), part: "the header" };
    let n = sim.particles.len();
    let nb = sim.beams.len();
    let scheme = sim.physics.scheme;
    let dt = sim.physics.time_step_s;

    if i.array::<16>()? != MAGIC {
        return Err(CheckpointError::new("not an engine state (the file does not start with \"sonofrag-engine\")"));
    }
    let version = i.u32()?;
    if version != FORMAT_VERSION {
        return Err(CheckpointError::new(format!(
            "format version {version}, this program reads version {FORMAT_VERSION}"
        )));
    }
    let (file_n, file_nb) = (i.u64()?, i.u64()?);
    if file_n != n as u64 {
        return Err(CheckpointError::new(format!("{file_n} particles, this scene has {n}")));
    }
    if file_nb != nb as u64 {
        return Err(CheckpointError::new(format!("{file_nb} beams, this scene has {nb}")));
    }
    let file_scheme = i.u8()?;
    if file_scheme != scheme_code(scheme) {
        return Err(CheckpointError::new(format!(
            "integrator {}, this scene runs {}",
            scheme_name(file_scheme),
            scheme_name(scheme_code(scheme))
        )));
    }
    let file_dt = i.f64()?;
    if file_dt.to_bits() != dt.to_bits() {
        return Err(CheckpointError::new(format!("time step {file_dt:e} s, this scene has {dt:e} s")));
    }
    for (k, ours) in fingerprint(sim).into_iter().enumerate() {
        let theirs = i.u64()?;
        if theirs != ours {
            return Err(CheckpointError::new(format!(
                "belongs to another scene: {} differ (fingerprint {theirs:016x}, this scene's {ours:016x})",
                FINGERPRINT_NAMES[k]
            )));
        }
    }
    let (_, _, _, neighbors) = sim.checkpoint_parts();
    let has_neighbors = neighbors.is_some();
    if i.flag("the neighbour-list flag")? != has_neighbors {
        return Err(CheckpointError::new(format!(
            "{} a neighbour list, this scene {} sphere–sphere contacts",
            if has_neighbors { "has no" } else { "has" },
            if has_neighbors { "has" } else { "has no" }
        )));
    }

    i.part = "the time and step";
    let time_s = i.f64()?;
    let step = i.u64()?;
    i.part = "the particle arrays";
    let pos = i.vec3s(n)?;
    let vel = i.vec3s(n)?;
    let quat = i.quats(n)?;
    let angvel = i.vec3s(n)?;
    let rot = i.f64s(9 * n)?.chunks_exact(9).map(Mat3::from_column_slice).collect();
    let force = i.vec3s(n)?;
    let torque = i.vec3s(n)?;
    i.part = "the integrator history";
    let (history_vec3, history_quat) = match scheme {
        Scheme::Gear6 => (i.vec3s(4 * n)?, i.quats(5 * n)?),
        Scheme::Verlet => (i.vec3s(2 * n)?, Vec::new()),
    };
    i.part = "the beam arrays";
    let intact = i.bytes(nb)?;
    let beam_status = i.bytes(nb)?;
    let failure_time = i.f64s(nb)?;
    i.part = "the plate record";
    let plate = PlateRecord {
        force_n: i.f64()?,
        touching_particles: i.u64()?,
        first_contact_s: i.option("the first-contact flag")?,
        last_contact_s: i.option("the last-contact flag")?,
        peak_force_n: i.f64()?,
        max_overlap_m: i.f64()?,
    };
    i.part = "the energy ledger";
    let mut ledger = [[0.0; 6]; LEDGER_INTEGRALS];
    for w in &mut ledger {
        w.copy_from_slice(&i.f64s(6)?);
    }
    let breakage_j = i.f64()?;
    let mut powers = [0.0; LEDGER_INTEGRALS];
    powers.copy_from_slice(&i.f64s(LEDGER_INTEGRALS)?);
    let neighbors = if has_neighbors {
        i.part = "the neighbour list";
        let built = i.flag("the neighbour list's built flag")?;
        let builds = i.u64()?;
        let ref_count = i.u64()?;
        let expected = if built { n as u64 } else { 0 };
        if ref_count != expected {
            return Err(CheckpointError::new(format!(
                "the neighbour list holds {ref_count} reference positions, expected {expected}"
            )));
        }
        let ref_pos = i.vec3s(ref_count as usize)?;
        let pair_count = i.u64()?;
        // Pairs i < j < n, distinct.
        let max_pairs = (n as u64).saturating_mul((n as u64).saturating_sub(1)) / 2;
        if pair_count > max_pairs {
            return Err(CheckpointError::new(format!(
                "the neighbour list claims {pair_count} pairs, more than the {max_pairs} of {n} particles"
            )));
        }
        // Stored as they arrive: a truncated file with a large claimed count allocates only
        // for what it holds.
        let mut pairs = Vec::new();
        i.items(pair_count as usize, 8, |b| {
            let w = |k: usize| u32::from_le_bytes(b[k..k + 4].try_into().expect("4 bytes"));
            pairs.push([w(0), w(4)]);
        })?;
        Some(SavedList { built, builds, ref_pos, pairs })
    } else {
        None
    };
    i.part = "the checksum";
    let computed = i.crc.clone().finalize();
    let mut stored = [0u8; 4];
    if let Err(e) = i.r.read_exact(&mut stored) {
        return Err(if e.kind() == io::ErrorKind::UnexpectedEof {
            CheckpointError::new("truncated: the data ends in the checksum")
        } else {
            CheckpointError::new(format!("read error in the checksum: {e}"))
        });
    }
    let stored = u32::from_le_bytes(stored);
    if stored != computed {
        return Err(CheckpointError::new(format!(
            "checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is corrupted"
        )));
    }

    let state = State {
        time_s,
        step,
        pos,
        vel,
        quat,
        angvel,
        rot,
        force,
        torque,
        history_vec3,
        history_quat,
        intact,
        beam_status,
        failure_time,
        plate,
        ledger,
        breakage_j,
        powers,
        neighbors,
    };
    check_consistency(&state, n, dt)?;
    apply(sim, state);
    Ok(())
}

/// What a step always leaves true of its state; a state with a valid CRC that breaks it was made
/// by something other than `write_state`.
fn check_consistency(s: &State, n: usize, dt: f64) -> Result<(), CheckpointError> {
    if s.time_s.to_bits() != (s.step as f64 * dt).to_bits() {
        return Err(CheckpointError::new(format!(
            "time {:e} s is not step {} × the time step {dt:e} s",
            s.time_s, s.step
        )));
    }
    for (b, (&ok, &status)) in s.intact.iter().zip(&s.beam_status).enumerate() {
        let expected = match ok {
            1 => BEAM_OK,
            0 => BEAM_BROKEN,
            x => return Err(CheckpointError::new(format!("beam {b}: intact flag {x}, not 0 or 1"))),
        };
        if status != expected {
            return Err(CheckpointError::new(format!("beam {b}: status {status} does not match its intact flag {ok}")));
        }
    }
    if s.plate.touching_particles > n as u64 {
        return Err(CheckpointError::new(format!("{} particles touch the plate, of {n}", s.plate.touching_particles)));
    }
    if let Some(SavedList { built, builds, pairs, .. }) = &s.neighbors {
        if !*built && (*builds != 0 || !pairs.is_empty()) {
            return Err(CheckpointError::new("a neighbour list never built has builds or pairs"));
        }
        if *built && *builds == 0 {
            return Err(CheckpointError::new("a built neighbour list with a build count of 0"));
        }
        for (k, &[a, b]) in pairs.iter().enumerate() {
            if !(a < b && (b as usize) < n) {
                return Err(CheckpointError::new(format!("neighbour pair {k} is ({a}, {b}), not i < j < {n}")));
            }
            if k > 0 && pairs[k - 1] >= [a, b] {
                return Err(CheckpointError::new(format!("neighbour pairs are not sorted and distinct at pair {k}")));
            }
        }
    }
    Ok(())
}

/// Overwrites the evolving state of `sim` with a checked state of its sizes.
fn apply(sim: &mut Simulation, s: State) {
    sim.time_s = s.time_s;
    sim.step = s.step;
    let p = &mut sim.particles;
    p.pos = s.pos;
    p.vel = s.vel;
    p.quat = s.quat;
    p.angvel = s.angvel;
    p.rot = s.rot;
    p.force = s.force;
    p.torque = s.torque;
    sim.beams.intact = s.intact.iter().map(|&x| x == 1).collect();
    sim.beams.failure_time = s.failure_time;
    sim.plate = s.plate;
    let l = &mut sim.ledger;
    for (w, raw) in l.integrals().into_iter().zip(s.ledger) {
        *w = WorkIntegral::from_raw(raw);
    }
    l.breakage_j = s.breakage_j;
    let n = sim.particles.len();
    let (integrator, beam_status, powers, neighbors) = sim.checkpoint_parts_mut();
    match integrator {
        Integrator::Gear6(g) => {
            let (translation, rotation) = g.history_mut();
            translation.as_flattened_mut().copy_from_slice(&s.history_vec3);
            rotation.as_flattened_mut().copy_from_slice(&s.history_quat);
        }
        Integrator::Verlet(v) => v.acc_mut().as_flattened_mut().copy_from_slice(&s.history_vec3),
    }
    beam_status.copy_from_slice(&s.beam_status);
    let [plate_w, contact_damping_w, plate_damping_w, friction_w, background_damping_w, external_w, beam_damping_w] =
        s.powers;
    *powers = Powers {
        plate_w,
        contact_damping_w,
        plate_damping_w,
        friction_w,
        background_damping_w,
        external_w,
        beam_damping_w,
    };
    if let (Some(nl), Some(list)) = (neighbors, &s.neighbors) {
        nl.restore(n, &list.pairs, list.built, &list.ref_pos, list.builds);
    }
    sim.finish_restore();
}
