//! The output locations of the commands (`impact`, `replay`, `specimen`, `modes`, `calibrate`,
//! `bench`), checked or created before any work, so that a run that took minutes never fails at
//! the end on a path it could not write. Each error names the option as the user wrote it, the path and what is wrong.

use std::path::Path;

/// `path` is a folder that can be written: it exists as one, or is created now.
pub fn prepare_dir(option: &str, path: &Path) -> Result<(), String> {
    ensure_folder(option, path, path)?;
    // A probe file: a read-only folder fails here, not after the run.
    let probe = path.join(format!(".sonofrag-write-test-{}", std::process::id()));
    std::fs::File::create(&probe)
        .map_err(|e| format!("{option} {}: the folder cannot be written: {e}", path.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `path` names a file that can be written (replaced if it exists): not a folder, and in a folder
/// that exists or is created now.
pub fn check_file(option: &str, path: &Path) -> Result<(), String> {
    if path.is_dir() {
        return Err(format!(
            "{option} {}: is a folder; expected the name of a file (e.g. {})",
            path.display(),
            path.join("calibration.json").display()
        ));
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        ensure_folder(option, path, parent)?;
    }
    let writable = if path.exists() {
        std::fs::OpenOptions::new().append(true).open(path).map(drop)
    } else {
        std::fs::File::create_new(path).map(drop).and_then(|()| std::fs::remove_file(path))
    };
    writable.map_err(|e| format!("{option} {}: the file cannot be written: {e}", path.display()))
}

/// Creates `dir` (the folder of the user's `shown` path) unless it exists as a folder; when a file
/// stands in its way, says which one.
fn ensure_folder(option: &str, shown: &Path, dir: &Path) -> Result<(), String> {
    if dir.is_dir() {
        return Ok(());
    }
    if let Some(file) = dir.ancestors().find(|a| !a.as_os_str().is_empty() && a.exists() && !a.is_dir()) {
        let what = if file == shown {
            "is a file: it exists and is not a folder".to_string()
        } else {
            format!("{} is a file, not a folder", file.display())
        };
        return Err(format!("{option} {}: {what}", shown.display()));
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("{option} {}: the folder {} cannot be created: {e}", shown.display(), dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_in_the_way_are_named() {
        let root = std::env::temp_dir().join(format!("sonofrag-output-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let file = root.join("afile");
        std::fs::write(&file, "x").unwrap();
        let e = prepare_dir("--out", &file).unwrap_err();
        assert!(e.starts_with("--out ") && e.contains("exists and is not a folder"), "{e}");
        let e = prepare_dir("--out", &file.join("x")).unwrap_err();
        assert!(e.contains("afile is a file, not a folder"), "{e}");
        let e = check_file("--out", &file.join("x.json")).unwrap_err();
        assert!(e.contains("afile is a file, not a folder"), "{e}");
        let e = check_file("--out", &root).unwrap_err();
        assert!(e.contains("is a folder"), "{e}");
        prepare_dir("--out", &root.join("new/deeper")).unwrap();
        assert!(root.join("new/deeper").is_dir());
        check_file("--out", &root.join("other/r.json")).unwrap();
        assert!(!root.join("other/r.json").exists(), "the probe leaves no file");
        check_file("--out", &file).unwrap();
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "x", "an existing file is not touched");
        let _ = std::fs::remove_dir_all(&root);
    }
}

/// Writes a command's report to stdout, where `println!` would panic on a closed or full stdout
/// (`sonofrag check s.toml | head -1`, `> /dev/full`) after the work was done and its files
/// closed. A closed pipe means nobody reads on: the rest is dropped silently, as a Unix filter
/// would (the default SIGPIPE death is no option: the Rerun client's sockets rely on SIGPIPE
/// being ignored). Any other write error is said once on stderr.
pub fn write_stdout(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    use std::sync::atomic::{AtomicBool, Ordering};
    static WARNED: AtomicBool = AtomicBool::new(false);
    if let Err(e) = std::io::stdout().lock().write_fmt(args) {
        if e.kind() != std::io::ErrorKind::BrokenPipe && !WARNED.swap(true, Ordering::Relaxed) {
            eprintln!("warning: the report could not be written to stdout: {e}");
        }
    }
}

/// `println!` through [`write_stdout`].
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => { $crate::output::write_stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

/// `print!` through [`write_stdout`].
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => { $crate::output::write_stdout(format_args!($($arg)*)) };
}
