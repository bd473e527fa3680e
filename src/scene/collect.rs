//! Reading a scene's TOML with every unknown key and type error reported in one pass.
//!
//! serde stops at the first error. The text is parsed once into a `toml::de::DeTable`, which keeps
//! the byte span of every key and value, and the typed parse is retried on a copy of it: each
//! error's span is mapped back to the key path it points at (`output.final_stat`,
//! `particles.sphere[1].radius_m`, `output.recorders[1]`), that key is removed from the copy, and
//! the parse runs again, at most [`MAX_PROBLEMS`] times. When every error was an unknown key, the
//! rest of the scene parses and its range problems are reported too (`validate`).

use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;
use toml::de::{DeArray, DeTable, DeValue, Deserializer};

use super::validate::{SceneError, SceneErrors, nearest_known_key, validate};
use super::{Scene, SceneSource};

/// Most key and type problems listed for one scene; beyond it one entry says that more follow.
pub const MAX_PROBLEMS: usize = 100;

/// One step of a key path: a key of a table, or an index into an array.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Seg {
    Key(String),
    Index(usize),
}

/// `a.b[2].c`; a key that is not bare (letters, digits, `_`, `-`) is quoted as TOML writes it.
fn path_string(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                if !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
                    s.push_str(k);
                } else {
                    s.push_str(&format!("{k:?}"));
                }
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// The 1-based line and column (in characters) of byte `pos` of `text`.
fn line_column(text: &str, pos: usize) -> (usize, usize) {
    let mut pos = pos.min(text.len());
    while !text.is_char_boundary(pos) {
        pos -= 1;
    }
    let before = &text[..pos];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The value as written, on one line and at most 60 characters; a table or an array of tables,
/// which spans many lines, by its kind.
fn value_text(text: &str, v: &Spanned<DeValue<'_>>) -> String {
    let raw = text.get(v.span()).unwrap_or("").trim();
    match v.get_ref() {
        DeValue::Table(_) if !raw.starts_with('{') => return "(a table)".into(),
        DeValue::Array(a)
            if raw.starts_with("[[") && !a.is_empty() && a.iter().all(|x| matches!(x.get_ref(), DeValue::Table(_))) =>
        {
            return "(an array of tables)".into();
        }
        _ => {}
    }
    let flat = raw.split_whitespace().collect::<Vec<_>>().join(" ");
    if flat.chars().count() > 60 { format!("{}…", flat.chars().take(59).collect::<String>()) } else { flat }
}

/// The deepest key or value of `table` whose span `matches`, with its path and value.
struct Finder<'a, 'i, F: Fn(Range<usize>) -> bool> {
    matches: F,
    best: Option<(Vec<Seg>, &'a Spanned<DeValue<'i>>)>,
}

impl<'a, 'i, F: Fn(Range<usize>) -> bool> Finder<'a, 'i, F> {
    fn consider(&mut self, path: &[Seg], v: &'a Spanned<DeValue<'i>>) {
        if self.best.as_ref().is_none_or(|(p, _)| path.len() > p.len()) {
            self.best = Some((path.to_vec(), v));
        }
    }

    fn table(&mut self, table: &'a DeTable<'i>, path: &mut Vec<Seg>) {
        for (k, v) in table.iter() {
            path.push(Seg::Key(k.get_ref().to_string()));
            if (self.matches)(k.span()) || (self.matches)(v.span()) {
                self.consider(path, v);
            }
            self.value(v, path);
            path.pop();
        }
    }

    fn value(&mut self, v: &'a Spanned<DeValue<'i>>, path: &mut Vec<Seg>) {
        match v.get_ref() {
            DeValue::Table(t) => self.table(t, path),
            DeValue::Array(a) => self.array(a, path),
            _ => {}
        }
    }

    fn array(&mut self, a: &'a DeArray<'i>, path: &mut Vec<Seg>) {
        for (i, e) in a.iter().enumerate() {
            path.push(Seg::Index(i));
            if (self.matches)(e.span()) {
                self.consider(path, e);
            }
            self.value(e, path);
            path.pop();
        }
    }
}

/// What an error's span points at: the deepest key or value with exactly that span, else the
/// deepest one containing it, else the document itself (empty path, no value).
fn resolve<'a, 'i>(root: &'a DeTable<'i>, span: &Range<usize>) -> (Vec<Seg>, Option<&'a Spanned<DeValue<'i>>>) {
    let mut exact = Finder { matches: |s: Range<usize>| s == *span, best: None };
    exact.table(root, &mut Vec::new());
    if let Some((p, v)) = exact.best {
        return (p, Some(v));
    }
    if !span.is_empty() {
        let mut within = Finder { matches: |s: Range<usize>| s.start <= span.start && span.end <= s.end, best: None };
        within.table(root, &mut Vec::new());
        if let Some((p, v)) = within.best {
            return (p, Some(v));
        }
    }
    (Vec::new(), None)
}

/// The name in `` `name` `` right after `prefix` at the start of `message`.
fn quoted_after<'m>(message: &'m str, prefix: &str) -> Option<&'m str> {
    message.strip_prefix(prefix)?.split_once('`').map(|(name, _)| name)
}

/// Removes the key at `path` (which ends with a key) from `table`; false if it is not there.
fn remove(table: &mut DeTable<'_>, path: &[Seg]) -> bool {
    match path {
        [Seg::Key(k)] => table.remove(k.as_str()).is_some(),
        [Seg::Key(k), rest @ ..] => match table.get_mut(k.as_str()).map(Spanned::get_mut) {
            Some(DeValue::Table(t)) => remove(t, rest),
            Some(DeValue::Array(a)) => remove_in_array(a, rest),
            _ => false,
        },
        _ => false,
    }
}

fn remove_in_array(a: &mut DeArray<'_>, path: &[Seg]) -> bool {
    match path {
        [Seg::Index(i), rest @ ..] if !rest.is_empty() => match a.get_mut(*i).map(Spanned::get_mut) {
            Some(DeValue::Table(t)) => remove(t, rest),
            Some(DeValue::Array(inner)) => remove_in_array(inner, rest),
            _ => false,
        },
        _ => false,
    }
}

/// `path` up to and with its last key: what to remove for an error at `path` (array elements
/// are never removed, so that the indices of the paths stay those of the text).
fn removable(path: &[Seg]) -> Option<&[Seg]> {
    let end = path.iter().rposition(|s| matches!(s, Seg::Key(_)))?;
    Some(&path[..=end])
}

/// "unknown field `x`, expected one of `a`, `b`" → `expected`, `unknown field `x``: what is
/// allowed first, then what was found.
fn split_message(message: &str) -> (Option<&str>, &str) {
    match message.split_once(", expected ") {
        Some((found, expected)) => (Some(expected), found),
        None => (None, message),
    }
}

/// A key or type problem found by serde at `span`.
fn problem(origin: &str, text: &str, pos: usize, field: String, value: String, allowed: String) -> SceneError {
    let (line, column) = line_column(text, pos);
    SceneError {
        location: Some(format!("{origin} line {line}, column {column}")),
        ..SceneError::new(field, value, allowed)
    }
}

/// Parses `text` into a scene, or reports every unknown key and type error (each with its line,
/// dotted path, value and, for an unknown key, the nearest known key) and, when there were only
/// unknown keys, the range problems of the rest of the scene as well. A syntax error is reported
/// alone, as the TOML parser cannot go past it.
pub(super) fn parse(text: &str, origin: &str) -> Result<Scene, SceneErrors> {
    let original = DeTable::parse(text).map_err(|e| SceneErrors::single(SceneError::parse(origin, text, &e)))?;
    let source = SceneSource { origin: origin.to_string(), text: text.into() };
    let mut work = original.clone();
    // (byte offset, problem): sorted into the order of the file at the end.
    let mut problems: Vec<(usize, SceneError)> = Vec::new();
    let mut only_unknown_keys = true;
    // The keys taken out of `work`, so that a "missing field" they cause is not reported.
    let mut removed: Vec<Vec<Seg>> = Vec::new();
    let mut complete = None;
    // Each pass either removes a key from `work` or ends the loop; the bound is a second guard.
    for attempt in 0.. {
        let e = match Scene::deserialize(Deserializer::from(work.clone())) {
            Ok(scene) => {
                complete = Some(scene);
                break;
            }
            Err(e) => e,
        };
        if problems.len() >= MAX_PROBLEMS || attempt >= 4 * MAX_PROBLEMS {
            only_unknown_keys = false;
            problems.push((
                usize::MAX,
                SceneError {
                    location: Some(origin.to_string()),
                    ..SceneError::new(
                        "(scene TOML)",
                        format!("more than {} problems", problems.len()),
                        format!("at most {MAX_PROBLEMS} listed here: fix these and check again"),
                    )
                },
            ));
            break;
        }
        let Some(span) = e.span() else {
            // Nothing to point at: reported as before, and the collection ends.
            only_unknown_keys = false;
            problems.push((usize::MAX - 1, SceneError::parse(origin, text, &e)));
            break;
        };
        let (mut path, mut value) = resolve(original.get_ref(), &span);
        let message = e.message();

        if let Some(name) = quoted_after(message, "missing field `") {
            let mut full = path.clone();
            full.push(Seg::Key(name.to_string()));
            // A required key removed for an earlier error: not a problem of its own.
            let follow_on = removed.iter().any(|r| full.starts_with(r));
            if !follow_on {
                only_unknown_keys = false;
                let table = if path.is_empty() { "the top level".to_string() } else { path_string(&path) };
                let mut err = problem(
                    origin,
                    text,
                    span.start,
                    path_string(&full),
                    "(not set)".into(),
                    format!("a value: the key is required in {table} ({message})"),
                );
                if span.is_empty() && path.is_empty() {
                    err.location = Some(origin.to_string());
                }
                problems.push((span.start, err));
            }
            // Going on needs the table without the required key out of the way.
            match removable(&path) {
                Some(target) if remove(work.get_mut(), target) => {
                    removed.push(target.to_vec());
                    continue;
                }
                _ => break,
            }
        }

        let unknown = quoted_after(message, "unknown field `");
        // An error inside an internally tagged enum (contact.damping) points at its table: the
        // unknown key is one of that table's.
        let mut pos = span.start;
        if let (Some(name), Some(v)) = (unknown, value)
            && let DeValue::Table(t) = v.get_ref()
            && let Some((k, inner)) = t.get_key_value(name)
        {
            path.push(Seg::Key(name.to_string()));
            value = Some(inner);
            pos = k.span().start;
        }
        let shown = value.map_or_else(|| "(the scene)".to_string(), |v| value_text(text, v));
        let (expected, found) = split_message(message);
        let allowed = match unknown {
            Some(_) => {
                let hint = nearest_known_key(message).map(|k| format!("; did you mean `{k}`?")).unwrap_or_default();
                let keys = expected
                    .map(|k| format!("; known keys: {}", k.strip_prefix("one of ").unwrap_or(k)))
                    .unwrap_or_default();
                format!("a known key ({found}{keys}){hint}")
            }
            None => match expected {
                Some(expected) => format!("{expected} ({found})"),
                None => format!("a valid value ({message})"),
            },
        };
        if unknown.is_none() {
            only_unknown_keys = false;
        }
        let field = if path.is_empty() { "(scene TOML)".to_string() } else { path_string(&path) };
        problems.push((pos, problem(origin, text, pos, field, shown, allowed)));
        match removable(&path) {
            Some(target) if remove(work.get_mut(), target) => removed.push(target.to_vec()),
            _ => break,
        }
    }

    let Some(mut scene) = complete else {
        return Err(sorted(problems));
    };
    if problems.is_empty() {
        scene.source = Some(source);
        return Ok(scene);
    }
    let mut errors = sorted(problems);
    if only_unknown_keys {
        scene.source = Some(source.clone());
        if let Err(range) = validate(&scene) {
            errors.0.extend(range.locate(Some(&source)).0);
        }
    }
    Err(errors)
}

fn sorted(mut problems: Vec<(usize, SceneError)>) -> SceneErrors {
    problems.sort_by_key(|(pos, _)| *pos);
    SceneErrors(problems.into_iter().map(|(_, e)| e).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(text: &str) -> SceneErrors {
        parse(text, "c.toml").expect_err("refused")
    }

    #[test]
    fn paths_are_written_as_toml_keys() {
        let p = [Seg::Key("particles".into()), Seg::Key("sphere".into()), Seg::Index(2), Seg::Key("radius_m".into())];
        assert_eq!(path_string(&p), "particles.sphere[2].radius_m");
        assert_eq!(path_string(&[Seg::Key("a b".into())]), "\"a b\"");
        assert_eq!(line_column("ab\ncé\nx", 7), (3, 1));
        assert_eq!(line_column("ab\ncé", 5), (2, 2));
    }

    #[test]
    fn every_unknown_key_and_type_error_is_listed_in_file_order() {
        let text = "nam = 1\n[particles]\nlattice_ball = { diameter_m = 2e-3, spacng_m = 1e-4 }\n\
                    gap_m = \"far\"\n[output]\nrecorders = [\"mcap\", \"hdf5\"]\n[outputs]\nx = 1\n";
        let e = errors(text);
        let fields: Vec<&str> = e.0.iter().map(|x| x.field.as_str()).collect();
        assert_eq!(
            fields,
            ["nam", "particles.lattice_ball.spacng_m", "particles.gap_m", "output.recorders[1]", "outputs"],
            "{e}"
        );
        assert_eq!(e.0[0].value, "1");
        assert!(e.0[0].allowed.contains("did you mean `name`?"), "{e}");
        assert_eq!(e.0[1].location.as_deref(), Some("c.toml line 3, column 37"), "{e}");
        assert!(e.0[2].allowed.starts_with("f64"), "{e}");
        assert_eq!(e.0[3].value, "\"hdf5\"");
        assert_eq!(e.0[4].value, "(a table)");
        assert!(e.0[4].allowed.contains("did you mean `output`?"), "{e}");
    }

    #[test]
    fn keys_inside_a_tagged_enum_and_required_keys_are_named() {
        let e = errors(
            "[particles]\nlattice_ball = {}\n[contact.damping]\nmodel = \"rate\"\ngamma_n_per_s = 1\n\
             gamma_n_per_ss = 1\n[material]\nparticle_poisson_ratio = 0.9\n",
        );
        assert_eq!(e.0[0].field, "contact.damping.gamma_n_per_ss", "{e}");
        assert_eq!(e.0[0].location.as_deref(), Some("c.toml line 6, column 1"), "{e}");
        assert!(e.0[0].allowed.contains("did you mean `gamma_n_per_s`?"), "{e}");
        // Only unknown keys: the range problems of the rest follow (the damping's default).
        assert!(e.names("material.particle_poisson_ratio"), "{e}");
        assert_eq!(e.0.len(), 2, "{e}");
        // A misspelt required key of the enum: the unknown key, and the key then missing.
        let e = errors("[particles]\nlattice_ball = {}\n[contact.damping]\nmodel = \"rate\"\ngama_n_per_s = 1\n");
        assert!(e.names("contact.damping.gama_n_per_s") && e.names("contact.damping.gamma_n_per_s"), "{e}");
        assert_eq!(e.0.len(), 2, "{e}");
        // A required key missing, and a required key removed for its type error: one problem each.
        let e = errors(
            "[[particles.sphere]]\nradius_m = 1e-3\nposition_m = [0, 0, 0]\n[[particles.sphere]]\nposition_m = [0, 0, 1]\n",
        );
        assert_eq!(e.0.len(), 1, "{e}");
        assert_eq!(e.0[0].field, "particles.sphere[1].radius_m");
        assert_eq!(e.0[0].location.as_deref(), Some("c.toml line 4, column 1"));
        let e = errors("[[particles.sphere]]\nradius_m = \"big\"\nposition_m = [0, 0, 1]\n");
        assert_eq!(e.0.len(), 1, "{e}");
        assert_eq!(e.0[0].field, "particles.sphere[0].radius_m");
        let e = errors("particles = 3\n");
        assert_eq!(e.0.len(), 1, "{e}");
        let e = errors("name = \"x\"\n");
        assert_eq!(e.0[0].field, "particles", "{e}");
        assert_eq!(e.0[0].location.as_deref(), Some("c.toml"), "{e}");
    }

    /// Every key of every shipped scene misspelt at once: each is reported, with its line, its
    /// dotted path and the key it was; every value made a string: no panic, and only paths of
    /// keys the text has.
    #[test]
    fn every_key_of_the_shipped_scenes_misspelt_is_reported() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
        let mut checked = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let Ok(text) = std::fs::read_to_string(&path) else { continue };
            if parse(&text, "s.toml").is_err() {
                continue; // a sweep file
            }
            let mut misspelt = String::new();
            let mut expected = Vec::new();
            let mut table = String::new();
            for (k, line) in text.lines().enumerate() {
                if let Some(header) = line.strip_prefix('[') {
                    table = header.trim_matches(|c| c == '[' || c == ']').to_string();
                    misspelt.push_str(line);
                } else if let Some((key, value)) = line.split_once(" = ").filter(|_| !line.starts_with('#')) {
                    let field = if table.is_empty() { format!("{key}q") } else { format!("{table}.{key}q") };
                    expected.push((field, k + 1, key.to_string()));
                    misspelt.push_str(&format!("{key}q = {value}"));
                } else {
                    misspelt.push_str(line);
                }
                misspelt.push('\n');
            }
            let e = errors(&misspelt);
            for (field, line, key) in &expected {
                let err = e.get(field).unwrap_or_else(|| panic!("{}: {field} not reported:\n{e}", path.display()));
                assert_eq!(err.location.as_deref(), Some(format!("c.toml line {line}, column 1").as_str()), "{e}");
                assert!(err.allowed.contains(&format!("did you mean `{key}`?")), "{e}");
            }
            let strings: String = text
                .lines()
                .map(|l| match l.split_once(" = ") {
                    Some((key, _)) if !l.starts_with('#') => format!("{key} = \"?\"\n"),
                    _ => format!("{l}\n"),
                })
                .collect();
            if let Err(e) = parse(&strings, "s.toml") {
                for err in &e.0 {
                    assert!(crate::scene::locate(&strings, &err.field).is_some(), "{}: {err}", path.display());
                }
            }
            checked += 1;
        }
        assert!(checked >= 5, "{checked} scenes");
    }

    #[test]
    fn the_list_is_bounded() {
        let mut text = String::from("[particles]\nlattice_ball = {}\n");
        for k in 0..150 {
            text.push_str(&format!("unknown_{k} = {k}\n"));
        }
        let e = errors(&text);
        assert_eq!(e.0.len(), MAX_PROBLEMS + 1, "{e}");
        assert_eq!(e.0[MAX_PROBLEMS].value, "more than 100 problems");
        // A syntax error stays alone, in the parser's words.
        let e = errors("[particles\nx = 1\nzz = 2\n");
        assert_eq!(e.0.len(), 1);
        assert_eq!(e.0[0].field, "(scene TOML)");
    }
}
