//! The specimen file: Arrow IPC (file format, with footer), one directory holding two files,
//! `particles.arrow` and `beams.arrow`, because an Arrow IPC file has a single schema and the two
//! tables have different columns. Both are readable by any Arrow reader (pyarrow, polars).
//!
//! Schema-level metadata, identical in both files (so a mismatched pair is detected):
//! `sonofrag.format_version`, `sonofrag.seed` (decimal u64), `sonofrag.build_params` (JSON),
//! `sonofrag.content_hash` (`fnv1a64:` + 16 hex digits over *both* tables, see [`content_hash`])
//! and `sonofrag.table` (`particles` or `beams`). Each field carries a `unit` metadata key.
//! Columns: particles (radius_m, x_m, y_m, z_m: f64); beams (i, j: u32; optional
//! strain_threshold: f64, bending_threshold_rad: f64). See `schemas/specimen.json`.
//!
//! The file format (not the stream format) is used on purpose: a truncated file has no footer
//! and fails to open, instead of yielding a silently shorter specimen. Buffers are ZSTD
//! compressed. Files are written under a temporary name and renamed, so a crash mid-write never
//! leaves a valid-looking partial file.

use super::{Specimen, SpecimenError};
use arrow::array::{Array, ArrayRef, Float64Array, UInt32Array};
use arrow::datatypes::{DataType, Field, Schema};
use arrow::ipc::CompressionType;
use arrow::ipc::reader::FileReader;
use arrow::ipc::writer::{FileWriter, IpcWriteOptions};
use arrow::record_batch::RecordBatch;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Version of the layout described in `schemas/specimen.json`.
pub const FORMAT_VERSION: u32 = 1;
pub const PARTICLES_FILE: &str = "particles.arrow";
pub const BEAMS_FILE: &str = "beams.arrow";

const KEY_VERSION: &str = "sonofrag.format_version";
const KEY_SEED: &str = "sonofrag.seed";
const KEY_PARAMS: &str = "sonofrag.build_params";
const KEY_HASH: &str = "sonofrag.content_hash";
const KEY_TABLE: &str = "sonofrag.table";

/// How a specimen was made: stored with it.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecimenMeta {
    /// The seed that, with `build_params`, reproduces the specimen.
    pub seed: u64,
    /// The build parameters as JSON (whatever the builder used; the reader does not interpret it).
    pub build_params: serde_json::Value,
}

/// What [`read_specimen`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecimenFile {
    pub specimen: Specimen,
    pub meta: SpecimenMeta,
    pub format_version: u32,
    /// The verified content hash.
    pub content_hash: u64,
}

/// FNV-1a 64 over the canonical little-endian bytes of the specimen: the tag
/// `sonofrag-specimen-v1`, then N_p (u64), radius_m, x_m, y_m, z_m (f64 each, column by
/// column), N_b (u64), i, j (u32 each), then per optional threshold column a flag byte (0/1)
/// followed by its f64 values. FNV-1a is not cryptographic: it guards against corruption and
/// identifies a specimen, it does not authenticate one ([`crate::hash`]).
pub fn content_hash(s: &Specimen) -> u64 {
    let mut h = crate::hash::Fnv1a64::new();
    h.bytes(b"sonofrag-specimen-v1");
    h.bytes(&(s.n_particles() as u64).to_le_bytes());
    for r in &s.radius_m {
        h.bytes(&r.to_le_bytes());
    }
    for a in 0..3 {
        for p in &s.pos_m {
            h.bytes(&p[a].to_le_bytes());
        }
    }
    h.bytes(&(s.n_beams() as u64).to_le_bytes());
    for e in 0..2 {
        for b in &s.beams {
            h.bytes(&b[e].to_le_bytes());
        }
    }
    for t in [&s.strain_threshold, &s.bending_threshold_rad] {
        match t {
            None => h.bytes(&[0]),
            Some(v) => {
                h.bytes(&[1]);
                for x in v {
                    h.bytes(&x.to_le_bytes());
                }
            }
        }
    }
    h.0
}

/// `fnv1a64:` and 16 lower-case hex digits: how a content hash is written in files and scenes.
pub fn hash_string(h: u64) -> String {
    format!("fnv1a64:{h:016x}")
}

/// The hash of a [`hash_string`] (hex digits of either case); `None` for anything else.
pub fn parse_hash(s: &str) -> Option<u64> {
    let hex = s.strip_prefix("fnv1a64:")?;
    if hex.len() != 16 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u64::from_str_radix(hex, 16).ok()
}

fn field(name: &str, ty: DataType, unit: &str) -> Field {
    Field::new(name, ty, false).with_metadata(HashMap::from([("unit".to_string(), unit.to_string())]))
}

fn schema_metadata(meta: &SpecimenMeta, hash: u64, table: &str) -> HashMap<String, String> {
    HashMap::from([
        (KEY_VERSION.to_string(), FORMAT_VERSION.to_string()),
        (KEY_SEED.to_string(), meta.seed.to_string()),
        (KEY_PARAMS.to_string(), meta.build_params.to_string()),
        (KEY_HASH.to_string(), hash_string(hash)),
        (KEY_TABLE.to_string(), table.to_string()),
    ])
}

fn io_err(path: &Path, source: std::io::Error) -> SpecimenError {
    SpecimenError::Io { path: path.display().to_string(), source }
}

fn format_err(path: &Path, reason: impl Into<String>) -> SpecimenError {
    SpecimenError::Format { path: path.display().to_string(), reason: reason.into() }
}

fn write_batch(path: &Path, batch: &RecordBatch) -> Result<(), SpecimenError> {
    let tmp = path.with_extension("arrow.tmp");
    let file = std::fs::File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
    let opts = IpcWriteOptions::default()
        .try_with_compression(Some(CompressionType::ZSTD))
        .map_err(|e| format_err(path, e.to_string()))?;
    let mut w = FileWriter::try_new_with_options(std::io::BufWriter::new(file), batch.schema_ref(), opts)
        .map_err(|e| format_err(path, e.to_string()))?;
    w.write(batch).map_err(|e| format_err(path, e.to_string()))?;
    w.finish().map_err(|e| format_err(path, e.to_string()))?;
    let inner = w.into_inner().map_err(|e| format_err(path, e.to_string()))?;
    let file = inner.into_inner().map_err(|e| io_err(&tmp, e.into_error()))?;
    file.sync_all().map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

/// Writes `dir/particles.arrow` and `dir/beams.arrow` (creating `dir`). Returns the content hash.
pub fn write_specimen(dir: &Path, s: &Specimen, meta: &SpecimenMeta) -> Result<u64, SpecimenError> {
    s.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let hash = content_hash(s);

    let pschema = Arc::new(Schema::new_with_metadata(
        vec![
            field("radius_m", DataType::Float64, "m"),
            field("x_m", DataType::Float64, "m"),
            field("y_m", DataType::Float64, "m"),
            field("z_m", DataType::Float64, "m"),
        ],
        schema_metadata(meta, hash, "particles"),
    ));
    let col = |a: usize| Arc::new(Float64Array::from_iter_values(s.pos_m.iter().map(|p| p[a]))) as ArrayRef;
    let radius = Arc::new(Float64Array::from(s.radius_m.clone())) as ArrayRef;
    let pbatch = RecordBatch::try_new(pschema, vec![radius, col(0), col(1), col(2)])
        .map_err(|e| format_err(dir, e.to_string()))?;

    let mut fields = vec![field("i", DataType::UInt32, "index"), field("j", DataType::UInt32, "index")];
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(s.beams.iter().map(|b| b[0]))),
        Arc::new(UInt32Array::from_iter_values(s.beams.iter().map(|b| b[1]))),
    ];
    if let Some(t) = &s.strain_threshold {
        fields.push(field("strain_threshold", DataType::Float64, "1"));
        cols.push(Arc::new(Float64Array::from(t.clone())));
    }
    if let Some(t) = &s.bending_threshold_rad {
        fields.push(field("bending_threshold_rad", DataType::Float64, "rad"));
        cols.push(Arc::new(Float64Array::from(t.clone())));
    }
    let bschema = Arc::new(Schema::new_with_metadata(fields, schema_metadata(meta, hash, "beams")));
    let bbatch = RecordBatch::try_new(bschema, cols).map_err(|e| format_err(dir, e.to_string()))?;

    write_batch(&dir.join(PARTICLES_FILE), &pbatch)?;
    write_batch(&dir.join(BEAMS_FILE), &bbatch)?;
    Ok(hash)
}

/// One table read back: schema metadata and the columns by name.
struct Table {
    metadata: HashMap<String, String>,
    f64_cols: HashMap<String, Vec<f64>>,
    u32_cols: HashMap<String, Vec<u32>>,
    rows: usize,
}

/// Reads every batch of one IPC file. Arrow's reader validates the flatbuffers and returns
/// errors; the `catch_unwind` is a second line of defence so that a decoder bug on hostile bytes
/// still becomes an `Err`, never a panic of the caller.
/// Largest decompressed size one IPC buffer may claim (1 GiB: a column of 1.3·10⁸ f64 values,
/// far beyond any specimen).
const MAX_BUFFER_BYTES: i64 = 1 << 30;

/// Checks what Arrow's reader trusts blindly before it allocates: each compressed buffer of a
/// record batch starts with its decompressed length (an i64), and arrow-ipc 58 allocates that
/// many bytes before decompressing, so a hostile length aborts the process (allocation failure
/// is not a panic; `catch_unwind` cannot stop it). Walks footer → blocks → record-batch messages
/// and refuses a buffer whose claimed length exceeds 8 bytes per row (our widest column) or
/// [`MAX_BUFFER_BYTES`]. Anything that does not parse is refused too.
fn check_ipc_buffer_lengths(bytes: &[u8]) -> Result<(), String> {
    let bad = |what: &str| Err(format!("not an Arrow IPC file this reader accepts: {what}"));
    let n = bytes.len();
    if n < 18 || &bytes[..6] != b"ARROW1" || &bytes[n - 6..] != b"ARROW1" {
        return bad("no ARROW1 magic at both ends");
    }
    let footer_len = i32::from_le_bytes(bytes[n - 10..n - 6].try_into().expect("4 bytes"));
    let Some(start) = usize::try_from(footer_len).ok().and_then(|l| (n - 10).checked_sub(l)) else {
        return bad("footer length");
    };
    let footer = arrow::ipc::root_as_footer(&bytes[start..n - 10]).map_err(|e| format!("footer: {e}"))?;
    let blocks = footer.recordBatches().into_iter().flatten().chain(footer.dictionaries().into_iter().flatten());
    for block in blocks {
        let (Ok(offset), Ok(meta_len)) = (usize::try_from(block.offset()), usize::try_from(block.metaDataLength()))
        else {
            return bad("block offset");
        };
        // arrow-ipc allocates the whole block (metadata + body) before reading it.
        let Some(meta) = offset.checked_add(meta_len).and_then(|end| bytes.get(offset..end)) else {
            return bad("block past the end");
        };
        let body_end =
            usize::try_from(block.bodyLength()).ok().and_then(|b| offset.checked_add(meta_len)?.checked_add(b));
        if body_end.is_none_or(|e| e > n) {
            return bad("block body past the end");
        }
        // The encapsulated message: 0xFFFFFFFF, an i32 length, the flatbuffer.
        let Some(flat) = meta.get(8..) else { return bad("message prefix") };
        let message = arrow::ipc::root_as_message(flat).map_err(|e| format!("message: {e}"))?;
        let Some(batch) = message.header_as_record_batch() else { continue };
        if batch.compression().is_none() {
            continue;
        }
        let limit = batch.length().max(0).saturating_mul(8).saturating_add(64).min(MAX_BUFFER_BYTES);
        let body = offset + meta_len;
        for buffer in batch.buffers().into_iter().flatten() {
            if buffer.length() < 8 {
                continue;
            }
            let at = usize::try_from(buffer.offset()).ok().and_then(|o| body.checked_add(o));
            let Some(prefix) = at.and_then(|a| bytes.get(a..a.checked_add(8)?)) else {
                return bad("buffer past the end");
            };
            let claimed = i64::from_le_bytes(prefix.try_into().expect("8 bytes"));
            if claimed != -1 && !(0..=limit).contains(&claimed) {
                return Err(format!(
                    "a buffer claims {claimed} bytes decompressed for {} rows (at most {limit})",
                    batch.length()
                ));
            }
        }
    }
    Ok(())
}

fn read_table(path: &Path, bytes: &[u8], expect: &[(&str, DataType, &str, bool)]) -> Result<Table, SpecimenError> {
    let result = std::panic::catch_unwind(|| -> Result<Table, String> {
        check_ipc_buffer_lengths(bytes)?;
        let reader = FileReader::try_new(std::io::Cursor::new(bytes), None).map_err(|e| e.to_string())?;
        let schema = reader.schema();
        let mut t =
            Table { metadata: schema.metadata().clone(), f64_cols: HashMap::new(), u32_cols: HashMap::new(), rows: 0 };
        for &(name, ref ty, unit, required) in expect {
            match schema.field_with_name(name) {
                Ok(f) => {
                    if f.data_type() != ty {
                        return Err(format!("column {name} has type {}, expected {ty}", f.data_type()));
                    }
                    if f.metadata().get("unit").map(String::as_str) != Some(unit) {
                        return Err(format!(
                            "column {name} has unit {:?}, expected {unit:?}",
                            f.metadata().get("unit")
                        ));
                    }
                }
                Err(_) if !required => {}
                Err(_) => return Err(format!("missing column {name}")),
            }
        }
        if let Some(f) = schema.fields().iter().find(|f| !expect.iter().any(|e| e.0 == f.name())) {
            return Err(format!("unexpected column {}", f.name()));
        }
        for batch in reader {
            let batch = batch.map_err(|e| e.to_string())?;
            t.rows += batch.num_rows();
            for (k, f) in batch.schema().fields().iter().enumerate() {
                let c = batch.column(k);
                if c.null_count() > 0 {
                    return Err(format!("column {} has nulls", f.name()));
                }
                if let Some(a) = c.as_any().downcast_ref::<Float64Array>() {
                    t.f64_cols.entry(f.name().clone()).or_default().extend_from_slice(a.values());
                } else if let Some(a) = c.as_any().downcast_ref::<UInt32Array>() {
                    t.u32_cols.entry(f.name().clone()).or_default().extend_from_slice(a.values());
                } else {
                    return Err(format!("column {} has an unsupported array type", f.name()));
                }
            }
        }
        Ok(t)
    });
    match result {
        Ok(Ok(t)) => Ok(t),
        Ok(Err(reason)) => Err(format_err(path, reason)),
        Err(_) => Err(format_err(path, "the Arrow decoder panicked on these bytes")),
    }
}

/// Reads a specimen directory written by [`write_specimen`], checks schemas, units, metadata
/// agreement between the two files and the content hash.
pub fn read_specimen(dir: &Path) -> Result<SpecimenFile, SpecimenError> {
    let ppath: PathBuf = dir.join(PARTICLES_FILE);
    let bpath: PathBuf = dir.join(BEAMS_FILE);
    let particles = std::fs::read(&ppath).map_err(|e| io_err(&ppath, e))?;
    let beams = std::fs::read(&bpath).map_err(|e| io_err(&bpath, e))?;
    read_specimen_bytes(dir, &particles, &beams)
}

/// [`read_specimen`] of the bytes of the two files (`dir` names them in errors): the entry point
/// that tests/hostile_files.rs fuzzes.
pub fn read_specimen_bytes(dir: &Path, particles: &[u8], beams: &[u8]) -> Result<SpecimenFile, SpecimenError> {
    let ppath: PathBuf = dir.join(PARTICLES_FILE);
    let bpath: PathBuf = dir.join(BEAMS_FILE);
    let mut p = read_table(
        &ppath,
        particles,
        &[
            ("radius_m", DataType::Float64, "m", true),
            ("x_m", DataType::Float64, "m", true),
            ("y_m", DataType::Float64, "m", true),
            ("z_m", DataType::Float64, "m", true),
        ],
    )?;
    let mut b = read_table(
        &bpath,
        beams,
        &[
            ("i", DataType::UInt32, "index", true),
            ("j", DataType::UInt32, "index", true),
            ("strain_threshold", DataType::Float64, "1", false),
            ("bending_threshold_rad", DataType::Float64, "rad", false),
        ],
    )?;
    for (t, path, name) in [(&p, &ppath, "particles"), (&b, &bpath, "beams")] {
        if t.metadata.get(KEY_TABLE).map(String::as_str) != Some(name) {
            return Err(format_err(path, format!("{KEY_TABLE} is {:?}, expected {name:?}", t.metadata.get(KEY_TABLE))));
        }
    }
    for key in [KEY_VERSION, KEY_SEED, KEY_PARAMS, KEY_HASH] {
        let (a, c) = (p.metadata.get(key), b.metadata.get(key));
        if a.is_none() {
            return Err(format_err(&ppath, format!("missing metadata {key}")));
        }
        if a != c {
            return Err(format_err(
                &bpath,
                format!("metadata {key} differs from {}: the two files are not a pair", ppath.display()),
            ));
        }
    }
    let md = &p.metadata;
    let format_version: u32 =
        md[KEY_VERSION].parse().map_err(|_| format_err(&ppath, format!("bad {KEY_VERSION} {:?}", md[KEY_VERSION])))?;
    if format_version != FORMAT_VERSION {
        return Err(format_err(&ppath, format!("format version {format_version}, this build reads {FORMAT_VERSION}")));
    }
    let seed: u64 =
        md[KEY_SEED].parse().map_err(|_| format_err(&ppath, format!("bad {KEY_SEED} {:?}", md[KEY_SEED])))?;
    let build_params: serde_json::Value =
        serde_json::from_str(&md[KEY_PARAMS]).map_err(|e| format_err(&ppath, format!("bad {KEY_PARAMS}: {e}")))?;
    let stored = md[KEY_HASH].clone();

    let take = |t: &mut Table, k: &str| t.f64_cols.remove(k).unwrap_or_default();
    let (r, x, y, z) = (take(&mut p, "radius_m"), take(&mut p, "x_m"), take(&mut p, "y_m"), take(&mut p, "z_m"));
    let i = b.u32_cols.remove("i").unwrap_or_default();
    let j = b.u32_cols.remove("j").unwrap_or_default();
    let has = |t: &Table, k: &str| t.f64_cols.contains_key(k);
    let strain_threshold = has(&b, "strain_threshold").then(|| take(&mut b, "strain_threshold"));
    let bending_threshold_rad = has(&b, "bending_threshold_rad").then(|| take(&mut b, "bending_threshold_rad"));
    let specimen = Specimen {
        radius_m: r,
        pos_m: x.iter().zip(&y).zip(&z).map(|((a, b), c)| [*a, *b, *c]).collect(),
        beams: i.iter().zip(&j).map(|(a, b)| [*a, *b]).collect(),
        strain_threshold,
        bending_threshold_rad,
    };
    if specimen.n_particles() != p.rows || specimen.n_beams() != b.rows {
        return Err(format_err(dir, "row counts do not match the columns"));
    }
    let computed = content_hash(&specimen);
    if hash_string(computed) != stored {
        return Err(SpecimenError::HashMismatch {
            path: dir.display().to_string(),
            stored,
            computed: hash_string(computed),
        });
    }
    // The hash matched, so these data are what was written; validate anyway, since a file made
    // by another tool with a correct hash could still hold out-of-range, self-joining or repeated
    // beams. Every beam problem is listed (up to `check::LISTED`, then counted).
    let problems = super::check::beam_problems(specimen.n_particles(), &specimen.beams);
    if !problems.is_empty() {
        return Err(format_err(
            &bpath,
            format!("{} bad beam(s): {}", problems.len(), super::check::summarize(&problems)),
        ));
    }
    specimen.validate().map_err(|e| format_err(dir, e.to_string()))?;
    Ok(SpecimenFile { specimen, meta: SpecimenMeta { seed, build_params }, format_version, content_hash: computed })
}

#[cfg(test)]
mod tests {
    use super::super::thresholds::draw_thresholds;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sonofrag-specimen-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn sample(with_thresholds: bool) -> Specimen {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let n = 500;
        let radius_m = (0..n).map(|_| if rng.random_bool(0.5) { 0.25e-3 } else { 0.2375e-3 }).collect();
        // Random bit patterns in the mantissa: a round trip must preserve every bit.
        let pos_m = (0..n).map(|_| [0; 3].map(|_: i32| (rng.random::<f64>() - 0.5) * 1.6e-2)).collect();
        // Distinct pairs only: the reader refuses a repeated beam.
        let mut seen = std::collections::HashSet::new();
        let beams: Vec<[u32; 2]> = (0..2000)
            .map(|k| [k % n as u32, (k * 7 + 1) % n as u32])
            .filter(|&[a, b]| a != b && seen.insert((a.min(b), a.max(b))))
            .collect();
        let mut s = Specimen { radius_m, pos_m, beams, strain_threshold: None, bending_threshold_rad: None };
        if with_thresholds {
            let t = draw_thresholds(s.n_beams(), 4, 0.02, 0.0524, 3.0).unwrap();
            s.strain_threshold = Some(t.strain);
            s.bending_threshold_rad = Some(t.bending_rad);
        }
        s
    }

    fn meta() -> SpecimenMeta {
        SpecimenMeta {
            seed: 0xDEAD_BEEF_1234_5678,
            build_params: serde_json::json!({"n_per_side": 30, "d1_m": 0.5e-3}),
        }
    }

    #[test]
    fn round_trip_is_bit_exact() {
        for with in [true, false] {
            let dir = tmpdir(&format!("rt{with}"));
            let s = sample(with);
            let h = write_specimen(&dir, &s, &meta()).unwrap();
            let back = read_specimen(&dir).unwrap();
            // PartialEq on f64 would accept −0 == +0; compare bit patterns.
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&back.specimen.radius_m), bits(&s.radius_m));
            for a in 0..3 {
                let c = |sp: &Specimen| sp.pos_m.iter().map(|p| p[a].to_bits()).collect::<Vec<_>>();
                assert_eq!(c(&back.specimen), c(&s));
            }
            assert_eq!(back.specimen, s);
            assert_eq!(back.meta, meta());
            assert_eq!(back.content_hash, h);
            assert_eq!(back.format_version, FORMAT_VERSION);
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn hash_is_fnv1a_and_sensitive() {
        // FNV-1a 64 of the empty specimen: recomputed by hand from the published offset basis
        // and prime over the tag and three zero words, as a regression anchor for the format.
        let empty = Specimen::default();
        let mut h: u64 = 0xcbf29ce484222325;
        let mut feed = |b: &[u8]| {
            for &x in b {
                h = (h ^ x as u64).wrapping_mul(0x100000001b3);
            }
        };
        feed(b"sonofrag-specimen-v1");
        feed(&0u64.to_le_bytes());
        feed(&0u64.to_le_bytes());
        feed(&[0, 0]);
        assert_eq!(content_hash(&empty), h);
        // FNV-1a test vector: "a" → af63dc4c8601ec8c (Fowler–Noll–Vo reference).
        let mut h2: u64 = 0xcbf29ce484222325;
        h2 = (h2 ^ b'a' as u64).wrapping_mul(0x100000001b3);
        assert_eq!(h2, 0xaf63dc4c8601ec8c);
        let s = sample(true);
        let mut t = s.clone();
        t.pos_m[17][1] = f64::from_bits(t.pos_m[17][1].to_bits() ^ 1);
        assert_ne!(content_hash(&s), content_hash(&t), "one ulp must change the hash");
    }

    #[test]
    fn truncated_files_are_errors() {
        let dir = tmpdir("trunc");
        let s = sample(true);
        write_specimen(&dir, &s, &meta()).unwrap();
        for name in [PARTICLES_FILE, BEAMS_FILE] {
            let path = dir.join(name);
            let full = std::fs::read(&path).unwrap();
            let n = full.len();
            for cut in [0, 1, 6, 8, 64, n / 4, n / 2, 3 * n / 4, n - 16, n - 6, n - 1] {
                std::fs::write(&path, &full[..cut]).unwrap();
                let r = read_specimen(&dir);
                assert!(r.is_err(), "{name} cut at {cut} of {n} was accepted");
            }
            std::fs::write(&path, &full).unwrap();
            read_specimen(&dir).unwrap();
        }
        std::fs::remove_file(dir.join(BEAMS_FILE)).unwrap();
        assert!(matches!(read_specimen(&dir), Err(SpecimenError::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Flipping any single byte must give an Err or the identical specimen (a flip in padding or
    /// in an unused flatbuffer byte changes nothing); never different data, never a panic.
    #[test]
    fn corrupted_bytes_never_yield_different_data() {
        let dir = tmpdir("corrupt");
        let s = sample(true);
        write_specimen(&dir, &s, &meta()).unwrap();
        let path = dir.join(PARTICLES_FILE);
        let full = std::fs::read(&path).unwrap();
        let mut errors = 0;
        let step = (full.len() / 97).max(1);
        for k in (0..full.len()).step_by(step) {
            let mut bad = full.clone();
            bad[k] ^= 0x5A;
            std::fs::write(&path, &bad).unwrap();
            match read_specimen(&dir) {
                Err(_) => errors += 1,
                Ok(f) => assert_eq!(f.specimen, s, "flip at byte {k} changed the data silently"),
            }
        }
        assert!(errors > 0);
        std::fs::write(&path, &full).unwrap();
        // Mismatched pair: beams file from another specimen.
        let other = tmpdir("corrupt-other");
        let mut s2 = s.clone();
        s2.beams.pop();
        s2.strain_threshold.as_mut().unwrap().pop();
        s2.bending_threshold_rad.as_mut().unwrap().pop();
        write_specimen(&other, &s2, &meta()).unwrap();
        std::fs::copy(other.join(BEAMS_FILE), dir.join(BEAMS_FILE)).unwrap();
        let e = read_specimen(&dir).unwrap_err().to_string();
        assert!(e.contains("not a pair"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::remove_dir_all(&other).unwrap();
    }
}
