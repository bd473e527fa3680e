//! Sweeps larger than one machine: a Slurm job array with one task per point.
//!
//! `sonofrag sweep FILE --out OUT --slurm` writes, and runs nothing:
//!
//! ```text
//! OUT/plan.json             the resolved points and seeds (as a local sweep writes it)
//! OUT/slurm/manifest.json   the sweep file, the binary, and per task its point and run folders
//! OUT/slurm/array.sh        the array job: task i runs `sonofrag sweep FILE --out OUT --point i`
//! OUT/slurm/aggregate.sh    the merge: `sonofrag aggregate OUT`
//! OUT/slurm/submit.sh       submits both, the merge with --dependency=afterok on the array
//! OUT/slurm/logs/           one log per task (%A_%a.out)
//! ```
//!
//! A task is an ordinary sweep restricted to one point, so it writes the same run folders, with
//! the same seeds, rename-on-complete temporaries and resume rules, as a local sweep; a resubmitted
//! array skips the finished runs. The runs are deterministic whatever the thread count, hence the
//! local and the Slurm paths give byte-identical tables (tests/sweep.rs and tools/slurm/check.sh).

use std::path::{Path, PathBuf};

use super::{Plan, Result, SweepError, run_dir};

/// Options of the array job.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// `--partition`; None: the cluster's default partition.
    pub partition: Option<String>,
    /// `--time` per task, as Slurm reads it (e.g. `02:00:00`).
    pub time_limit: String,
    /// `--cpus-per-task`; the task's realizations share them (RAYON_NUM_THREADS).
    pub cpus_per_task: usize,
    /// Realizations of a point run at once inside one task (`sonofrag sweep --jobs`).
    pub jobs_per_task: usize,
    /// The `%N` limit on tasks running at once; None: no limit.
    pub max_parallel: Option<usize>,
    /// The sonofrag binary the tasks run (default: this executable).
    pub binary: PathBuf,
}

impl SlurmOptions {
    /// Checks the options; the error names the option, its value and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let bad = |opt: &str, v: &dyn std::fmt::Display, allowed: &str| {
            Err(SweepError(format!("--{opt} = {v}: allowed {allowed}")))
        };
        if self.cpus_per_task == 0 {
            return bad("slurm-cpus-per-task", &self.cpus_per_task, "an integer ≥ 1");
        }
        // A task's realizations share its cores (RAYON_NUM_THREADS), threads/jobs each.
        if !(1..=self.cpus_per_task).contains(&self.jobs_per_task) {
            return bad("jobs", &self.jobs_per_task, &format!("1 to {} (--slurm-cpus-per-task)", self.cpus_per_task));
        }
        if self.max_parallel == Some(0) {
            return bad("slurm-max-parallel", &0, "an integer ≥ 1");
        }
        let time_ok = !self.time_limit.is_empty()
            && self.time_limit.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-')
            && self.time_limit.chars().next().is_some_and(|c| c.is_ascii_digit());
        if !time_ok {
            return bad("slurm-time", &self.time_limit, "a Slurm time such as 30, 02:00:00 or 1-00:00:00");
        }
        if let Some(p) = &self.partition
            && (p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c)))
        {
            return bad("slurm-partition", p, "a partition name of letters, digits, '_', '-' or '.'");
        }
        Ok(())
    }
}

/// What [`write_job`] wrote.
#[derive(Clone, Debug)]
pub struct SlurmJob {
    pub manifest: PathBuf,
    pub array_script: PathBuf,
    pub aggregate_script: PathBuf,
    pub submit_script: PathBuf,
    /// Array tasks (= points).
    pub tasks: usize,
}

/// Writes the job files of a sweep into `OUT/slurm/` (and claims `OUT` with `plan.json`).
pub fn write_job(plan: &Plan, sweep_path: &Path, out: &Path, options: &SlurmOptions) -> Result<SlurmJob> {
    options.validate()?;
    if plan.points.is_empty() {
        return Err(SweepError("the sweep has no point: nothing to submit".into()));
    }
    let io = |p: &Path, e: std::io::Error| SweepError(format!("{}: {e}", p.display()));
    // Every point's scene builds, or the tasks of the bad points would fail after the others ran.
    plan.check_builds(&plan.points)?;
    super::claim_out(plan, out)?;
    let abs = |p: &Path| std::path::absolute(p).map_err(|e| io(p, e));
    let out_abs = abs(out)?;
    let sweep_abs = abs(sweep_path)?;
    let binary = abs(&options.binary)?;
    let dir = out.join("slurm");
    std::fs::create_dir_all(dir.join("logs")).map_err(|e| io(&dir, e))?;

    let tasks: Vec<serde_json::Value> = plan
        .points
        .iter()
        .map(|p| {
            let runs: Vec<String> = (0..plan.file.realizations)
                .map(|k| run_dir(Path::new(""), p, k).to_string_lossy().into_owned())
                .collect();
            serde_json::json!({"task": p.index, "point": p.id, "runs": runs})
        })
        .collect();
    let manifest = serde_json::json!({
        "sweep_file": sweep_abs,
        "out": out_abs,
        "binary": binary,
        "tasks": tasks,
        "realizations_per_task": plan.file.realizations,
        "cpus_per_task": options.cpus_per_task,
        "jobs_per_task": options.jobs_per_task,
        "time_limit": options.time_limit,
        "partition": options.partition,
        "aggregate": "sonofrag aggregate OUT (aggregate.sh), after every task succeeded",
    });
    let manifest_path = dir.join("manifest.json");
    write_atomic(&manifest_path, &serde_json::to_string_pretty(&manifest).expect("manifest JSON"))?;

    let q = |p: &Path| shell_quote(&p.to_string_lossy());
    let name = format!("sonofrag-{}", super::sanitize(&plan.points[0].scene.name));
    let last = plan.points.len() - 1;
    let limit = options.max_parallel.map_or(String::new(), |n| format!("%{n}"));
    let partition = options.partition.as_ref().map_or(String::new(), |p| format!("#SBATCH --partition={p}\n"));
    let logs = out_abs.join("slurm").join("logs");
    let array = format!(
        "#!/bin/bash\n\
         # One task per sweep point; task i runs every realization of point i (see manifest.json).\n\
         # Resubmitting skips finished runs. Written by `sonofrag sweep --slurm`.\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{last}{limit}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --time={time}\n\
         {partition}\
         #SBATCH --output={log}\n\
         set -euo pipefail\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"\n\
         exec {bin} sweep {sweep} --out {out} --point \"$SLURM_ARRAY_TASK_ID\" --jobs {jobs} --no-aggregate --quiet\n",
        cpus = options.cpus_per_task,
        time = options.time_limit,
        log = q(&logs.join("%A_%a.out")),
        bin = q(&binary),
        sweep = q(&sweep_abs),
        out = q(&out_abs),
        jobs = options.jobs_per_task,
    );
    let aggregate = format!(
        "#!/bin/bash\n\
         # Merges the finished runs of every point into OUT/aggregate/. Written by `sonofrag sweep --slurm`.\n\
         #SBATCH --job-name={name}-aggregate\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --time={time}\n\
         {partition}\
         #SBATCH --output={log}\n\
         set -euo pipefail\n\
         exec {bin} aggregate {out}\n",
        time = options.time_limit,
        log = q(&logs.join("aggregate_%j.out")),
        bin = q(&binary),
        out = q(&out_abs),
    );
    let here = out_abs.join("slurm");
    let submit = format!(
        "#!/bin/bash\n\
         # Submits the array and, once every task has succeeded, the merge.\n\
         set -euo pipefail\n\
         array=$(sbatch --parsable {a})\n\
         merge=$(sbatch --parsable --dependency=afterok:\"${{array%%;*}}\" {g})\n\
         echo \"submitted array job $array ({n} tasks) and aggregate job $merge\"\n",
        a = q(&here.join("array.sh")),
        g = q(&here.join("aggregate.sh")),
        n = plan.points.len(),
    );
    let job = SlurmJob {
        manifest: manifest_path,
        array_script: dir.join("array.sh"),
        aggregate_script: dir.join("aggregate.sh"),
        submit_script: dir.join("submit.sh"),
        tasks: plan.points.len(),
    };
    for (path, text) in [(&job.array_script, array), (&job.aggregate_script, aggregate), (&job.submit_script, submit)] {
        write_atomic(path, &text)?;
        set_executable(path)?;
    }
    Ok(job)
}

/// The sweep file recorded in `OUT/slurm/manifest.json`, for `sonofrag aggregate OUT`.
pub fn manifest_sweep_file(out: &Path) -> Result<PathBuf> {
    let path = out.join("slurm").join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        SweepError(format!(
            "{}: {e}; `sonofrag aggregate OUT` needs the manifest that `sonofrag sweep --slurm` writes \
             (or pass --sweep FILE)",
            path.display()
        ))
    })?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| SweepError(format!("{}: not valid JSON: {e}", path.display())))?;
    json.get("sweep_file")
        .and_then(|v| v.as_str())
        .map(PathBuf::from)
        .ok_or_else(|| SweepError(format!("{}: field sweep_file missing or not a string", path.display())))
}

/// Single-quotes a string for bash.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Writes `text` to `path` through a temporary name and a rename, so no reader sees half a file.
pub(super) fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, text).map_err(|e| SweepError(format!("{}: {e}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(|e| SweepError(format!("{}: {e}", path.display())))
}

#[cfg(unix)]
fn set_executable(path: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| SweepError(format!("{}: {e}", path.display())))
}

#[cfg(not(unix))]
fn set_executable(_path: &Path) -> Result<()> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_survives_quotes_and_spaces() {
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }

    #[test]
    fn bad_options_name_the_option() {
        let ok = SlurmOptions {
            partition: None,
            time_limit: "01:00:00".into(),
            cpus_per_task: 2,
            jobs_per_task: 1,
            max_parallel: None,
            binary: "sonofrag".into(),
        };
        assert!(ok.validate().is_ok());
        let e = SlurmOptions { cpus_per_task: 0, ..ok.clone() }.validate().unwrap_err().0;
        assert!(e.contains("--slurm-cpus-per-task = 0"), "{e}");
        // More realizations at once than the task has cores, or none.
        let e = SlurmOptions { jobs_per_task: 3, ..ok.clone() }.validate().unwrap_err().0;
        assert!(e.contains("--jobs = 3: allowed 1 to 2"), "{e}");
        let e = SlurmOptions { jobs_per_task: 0, ..ok.clone() }.validate().unwrap_err().0;
        assert!(e.contains("--jobs = 0"), "{e}");
        let e = SlurmOptions { time_limit: "soon".into(), ..ok.clone() }.validate().unwrap_err().0;
        assert!(e.contains("--slurm-time = soon"), "{e}");
        let e = SlurmOptions { partition: Some("a;rm".into()), ..ok }.validate().unwrap_err().0;
        assert!(e.contains("--slurm-partition"), "{e}");
    }
}
