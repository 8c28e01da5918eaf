//! The Slurm launcher: one array task per job not yet done, each running `obslearn run-job`.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use super::job::{JobState, job_dir, job_state};
use super::launcher::{JobArg, run_job_command};
use super::spec::Sweep;

#[derive(Clone, Debug, Default, clap::Args)]
pub struct SlurmOptions {
    /// Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm wall-time limit per task, e.g. 04:00:00.
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs per Slurm task (match the experiment's `threads`).
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// At most this many array tasks at once (Slurm's %N).
    #[arg(long)]
    pub max_parallel: Option<usize>,
}

/// `0,2,5-7`: the indices as Slurm's array syntax.
fn array_spec(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        while i + 1 < indices.len() && indices[i + 1] == indices[i] + 1 {
            i += 1;
        }
        parts.push(if indices[i] == start {
            start.to_string()
        } else {
            format!("{start}-{}", indices[i])
        });
        i += 1;
    }
    parts.join(",")
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::path::absolute(path).with_context(|| format!("resolving {}", path.display()))
}

/// `value`, refused with `key` if it holds a control character: in an `#SBATCH` line a
/// newline would end the directive block and start a shell command.
fn plain<'a>(key: &str, value: &'a str) -> Result<&'a str> {
    match value.chars().find(|c| c.is_control()) {
        Some(c) => {
            bail!("{key}: {value:?} holds a control character ({c:?}), which cannot go into a Slurm script")
        }
        None => Ok(value),
    }
}

/// The sbatch script for the jobs of `sweep` not done, or None when all are done. Every value
/// that goes into a directive or names a file is refused if it holds a control character; the
/// command is built from typed arguments, each shell-quoted, the array task's index the only
/// expansion.
pub fn sbatch_script(sweep: &Sweep, runs_dir: &Path, options: &SlurmOptions) -> Result<Option<String>> {
    let todo: Vec<usize> = sweep
        .jobs
        .iter()
        .filter(|j| job_state(&job_dir(runs_dir, sweep, j), j) != JobState::Done)
        .map(|j| j.index)
        .collect();
    if todo.is_empty() {
        return Ok(None);
    }
    let runs = absolute(runs_dir)?;
    let logs = runs.join(&sweep.name).join("slurm");
    let exe = std::env::current_exe().context("finding the obslearn executable")?;
    let mut sweep_abs = sweep.clone();
    sweep_abs.path = absolute(&sweep.path)?;
    plain("the sweep file", &sweep_abs.path.to_string_lossy())?;
    plain("the sweep's name", &sweep.name)?;
    plain("--runs-dir", &logs.to_string_lossy())?;
    plain("the obslearn executable", &exe.to_string_lossy())?;
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!(
        "#SBATCH --job-name={}\n",
        sbatch_quote(&format!("obslearn-{}", sweep.name))
    ));
    let cap = options.max_parallel.map(|n| format!("%{n}")).unwrap_or_default();
    s.push_str(&format!("#SBATCH --array={}{cap}\n", array_spec(&todo)));
    s.push_str(&format!(
        "#SBATCH --cpus-per-task={}\n",
        options.cpus_per_task.max(1)
    ));
    if let Some(p) = &options.partition {
        s.push_str(&format!(
            "#SBATCH --partition={}\n",
            sbatch_quote(plain("--partition", p)?)
        ));
    }
    if let Some(t) = &options.time {
        s.push_str(&format!("#SBATCH --time={}\n", sbatch_quote(plain("--time", t)?)));
    }
    // `%` starts one of sbatch's file-name patterns; `%%` is a plain one.
    let logs = logs.to_string_lossy().replace('%', "%%");
    s.push_str(&format!(
        "#SBATCH --output={}\n#SBATCH --error={}\n",
        sbatch_quote(&format!("{logs}/%A_%a.out")),
        sbatch_quote(&format!("{logs}/%A_%a.err")),
    ));
    for (i, line) in sweep.sbatch.iter().enumerate() {
        let line = plain(&format!("sbatch[{i}] of {}", sweep.path.display()), line)?;
        s.push_str(&format!(
            "#SBATCH {}\n",
            line.trim_start_matches("#SBATCH").trim()
        ));
    }
    // USR1 two minutes before the time limit (or at a preemption) makes the job write its
    // resume point and stop; resubmitted or requeued, the task resumes from it.
    s.push_str("#SBATCH --signal=B:USR1@120\n");
    s.push_str("# A preempted or timed-out task, resubmitted, resumes from its job's last resume point.\n");
    let words = std::iter::once(shell_quote(&exe.to_string_lossy()))
        .chain(run_job_command(&sweep_abs, &runs).iter().map(|arg| match arg {
            JobArg::Literal(word) => shell_quote(word),
            JobArg::Index => Ok("\"$SLURM_ARRAY_TASK_ID\"".to_owned()),
        }))
        .collect::<Result<Vec<_>>>()?;
    s.push_str(&format!("exec {}\n", words.join(" ")));
    Ok(Some(s))
}

/// `word` as one word of a POSIX shell command line.
fn shell_quote(word: &str) -> Result<String> {
    Ok(shlex::try_quote(word)
        .with_context(|| format!("{word:?} cannot be written in a shell script (it holds a NUL)"))?
        .into_owned())
}

/// An `#SBATCH` option's value: sbatch splits those lines at blanks and takes double quotes.
fn sbatch_quote(value: &str) -> String {
    if value.contains([' ', '\t', '"', '\'']) {
        format!("\"{}\"", value.replace('"', "\\\""))
    } else {
        value.to_owned()
    }
}

/// What `submit` did.
pub enum Submission {
    /// Every job is done.
    NothingToSubmit,
    /// `dry_run`: the script that would be submitted.
    Script(String),
    /// Submitted as Slurm array job `id`, from the script at `script`.
    Submitted { id: String, script: std::path::PathBuf },
}

/// Writes the script under `runs/<sweep>/slurm/`, submits it with sbatch, records the job id.
pub fn submit(sweep: &Sweep, runs_dir: &Path, options: &SlurmOptions, dry_run: bool) -> Result<Submission> {
    let Some(script) = sbatch_script(sweep, runs_dir, options)? else {
        return Ok(Submission::NothingToSubmit);
    };
    if dry_run {
        return Ok(Submission::Script(script));
    }
    let dir = runs_dir.join(&sweep.name).join("slurm");
    crate::files::create_dir_all(&dir)?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_secs();
    let path = dir.join(format!("submit-{stamp}.sbatch"));
    crate::files::write(&path, &script)?;
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .context("running sbatch (is Slurm installed and SLURM_CONF set?)")?;
    if !out.status.success() {
        bail!(
            "sbatch refused {}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .to_owned();
    let record = dir.join("jobs.txt");
    let mut previous = fs::read_to_string(&record).unwrap_or_default();
    previous.push_str(&format!("{id} {}\n", path.display()));
    crate::files::write(&record, previous)?;
    Ok(Submission::Submitted { id, script: path })
}

/// Slurm job ids submitted for this sweep, oldest first.
pub fn submitted(sweep: &Sweep, runs_dir: &Path) -> Vec<String> {
    fs::read_to_string(runs_dir.join(&sweep.name).join("slurm/jobs.txt"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn array_spec_compresses_runs() {
        assert_eq!(super::array_spec(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(super::array_spec(&[3]), "3");
    }
}
