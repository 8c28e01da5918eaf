//! What a hostile or careless user can no longer do: names that would write outside their
//! folders, sweeps that would fail only after training, two sweep files sharing a runs folder,
//! output errors that panic, a Ctrl-C that loses the jobs' work, a recording written over a
//! job's own files. Each test fails on a build without the check it names.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::repo;

fn obslearn_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// A sweep file `name` in `dir` on the smoke experiment, with `extra` YAML appended.
fn sweep_file(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let experiment = repo().join("experiments/smoke.yaml");
    std::fs::write(
        &path,
        format!("experiment: {}\nseeds: [1]\n{extra}", experiment.display()),
    )
    .unwrap();
    path
}

/// `sweep --dry-run` of `file`: refused (non-zero, nothing trained) with `expect` in its error.
fn refused_at_load(dir: &Path, file: &Path, extra_args: &[&str], expect: &str) {
    let mut args = vec!["sweep", file.to_str().unwrap(), "--dry-run", "--runs-dir", "runs"];
    args.extend(extra_args);
    let out = obslearn_in(dir, &args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "{file:?} {extra_args:?} loaded: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        stderr.contains(expect),
        "{file:?}: wanted `{expect}` in: {stderr}"
    );
}

#[test]
fn names_that_become_paths_cannot_leave_their_folders() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A sweep file whose stem is `..` would put its job folders in the runs folder's parent.
    refused_at_load(
        d,
        &sweep_file(d, "sweeps/...yaml", ""),
        &[],
        "cannot name a folder",
    );
    // A profile named `../../../x` would publish outside results/.
    let escaping = sweep_file(
        d,
        "sweeps/escape.yaml",
        "profiles:\n  \"../../../x\": { steps_scale: 1 }\n",
    );
    refused_at_load(d, &escaping, &["--profile", "../../../x"], "holds '/'");
    // A label holding a path separator or a newline.
    let label = sweep_file(
        d,
        "sweeps/label.yaml",
        "axes:\n  teacher:\n    - { label: \"a/b\", set: { teacher: { noise: 0.1 } } }\n",
    );
    refused_at_load(d, &label, &[], "the label of axis `teacher`");
    let newline = sweep_file(
        d,
        "sweeps/newline.yaml",
        "axes:\n  teacher:\n    - { label: \"a\\nb\", set: { teacher: { noise: 0.1 } } }\n",
    );
    refused_at_load(d, &newline, &[], "the label of axis `teacher`");
    assert!(!d.join("runs").exists() || std::fs::read_dir(d.join("runs")).unwrap().next().is_none());
}

#[test]
fn an_axis_that_would_break_the_tables_is_refused_before_any_training() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for column in ["seed", "job_id", "stage"] {
        let file = sweep_file(
            d,
            &format!("sweeps/{column}.yaml"),
            &format!("axes:\n  {column}:\n    - {{ label: a, set: {{ learner.beta: 0.01 }} }}\n"),
        );
        refused_at_load(
            d,
            &file,
            &[],
            &format!("shadow the tables' own `{column}` column"),
        );
    }
    // Two values with one label would be pooled into one curve by every figure.
    let twins = sweep_file(
        d,
        "sweeps/twins.yaml",
        "axes:\n  setting:\n    - { label: same, set: { learner.beta: 0.01 } }\n    - { label: same, set: { learner.beta: 0.02 } }\n",
    );
    refused_at_load(d, &twins, &[], "have the label `same`");
}

#[test]
fn two_sweep_files_of_one_name_do_not_share_a_runs_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let first = sweep_file(d, "a/twin.yaml", "");
    let second = sweep_file(d, "b/twin.yaml", "axes: { channels: [LAT] }\n");
    let ran = obslearn_in(d, &["sweep", first.to_str().unwrap(), "--runs-dir", "runs"]);
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let other = obslearn_in(d, &["sweep", second.to_str().unwrap(), "--runs-dir", "runs"]);
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success());
    assert!(stderr.contains("another sweep file named twin"), "{stderr}");
    let collect = obslearn_in(d, &["collect", second.to_str().unwrap(), "--runs-dir", "runs"]);
    assert!(
        !collect.status.success(),
        "{}",
        String::from_utf8_lossy(&collect.stdout)
    );
    // The first file's own runs go on as before.
    let again = obslearn_in(d, &["collect", first.to_str().unwrap(), "--runs-dir", "runs"]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    let out = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(["status", "sweeps/smoke.yaml", "--runs-dir"])
        .arg(tempfile::tempdir().unwrap().path())
        .current_dir(repo())
        .stdout(std::fs::File::create("/dev/full").unwrap())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("cannot write to stdout") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

#[test]
fn ctrl_c_stops_a_sweep_with_its_jobs_resumable() {
    let runs = tempfile::tempdir().unwrap();
    let long = ["--set", "curriculum.0.steps=2e6"];
    let mut command = Command::new(env!("CARGO_BIN_EXE_obslearn"));
    command
        .args(["sweep", "sweeps/smoke.yaml", "--runs-dir"])
        .arg(runs.path())
        .args(long)
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // A sweep keeps a signal it was started ignoring ignored (nohup), and a shell without job
    // control starts its background commands with SIGINT ignored: start this one as a
    // terminal would, with SIGINT at its default, whoever started the tests.
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut command, || {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let sweep = command.spawn().unwrap();
    // Until both running jobs have saved a resume point (an evaluation, every 6,400 steps).
    let deadline = Instant::now() + Duration::from_secs(120);
    let resumable = || {
        std::fs::read_dir(runs.path().join("smoke"))
            .map(|d| {
                d.filter_map(Result::ok)
                    .filter(|e| e.path().join("resume").is_dir())
                    .count()
            })
            .unwrap_or(0)
    };
    while resumable() < 2 {
        assert!(Instant::now() < deadline, "no resume points");
        std::thread::sleep(Duration::from_millis(200));
    }
    // SAFETY: a signal to the child this test started.
    unsafe { libc::kill(sweep.id() as i32, libc::SIGINT) };
    let out = sweep.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stdout}{stderr}");
    assert!(
        stdout.contains("stopped by SIGINT: 2 job(s) stopped with a resume point saved"),
        "{stdout}"
    );
    assert!(stdout.contains("resumes the sweep"), "{stdout}");
    // The jobs are stopped, not failed, and the next run goes on from their resume points.
    let status = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(["status", "sweeps/smoke.yaml", "--runs-dir"])
        .arg(runs.path())
        .args(long)
        .current_dir(repo())
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&status.stdout);
    assert_eq!(
        table.matches("stopped: stopped by signal 15").count(),
        2,
        "{table}"
    );
    assert!(!table.contains("failed:"), "{table}");
}

#[test]
fn record_does_not_write_over_a_jobs_own_files() {
    let runs = tempfile::tempdir().unwrap();
    let ran = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(["sweep", "sweeps/smoke.yaml", "--seeds", "1", "--runs-dir"])
        .arg(runs.path())
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let job = std::fs::read_dir(runs.path().join("smoke"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("DONE").is_file())
        .unwrap();
    let own = job.join("stage-1/recording.rrd");
    let before = std::fs::read(&own).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .arg("record")
        .arg(&job)
        .arg("-o")
        .arg(&own)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("inside the job folder"),
        "{stderr}"
    );
    assert!(
        std::fs::read(&own).unwrap() == before,
        "the job's recording changed"
    );
}

#[test]
fn a_redone_stage_says_why_where_the_user_looks() {
    let runs = tempfile::tempdir().unwrap();
    let sweep = |runs: &Path| {
        Command::new(env!("CARGO_BIN_EXE_obslearn"))
            .args(["sweep", "sweeps/smoke.yaml", "--seeds", "1", "--runs-dir"])
            .arg(runs)
            .current_dir(repo())
            .output()
            .unwrap()
    };
    assert!(sweep(runs.path()).status.success());
    let job = std::fs::read_dir(runs.path().join("smoke"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("DONE").is_file())
        .unwrap();
    // A finished stage's table damaged: the job is redone from there.
    std::fs::write(job.join("stage-1/episodes.parquet"), b"damaged").unwrap();
    let again = sweep(runs.path());
    let output =
        String::from_utf8_lossy(&again.stderr).into_owned() + &String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{output}");
    assert!(
        output.contains("stage 1: episodes.parquet is missing or corrupted"),
        "the reason is not on the terminal: {output}"
    );
}

#[test]
fn a_job_whose_log_cannot_be_written_still_runs_and_reports() {
    let runs = tempfile::tempdir().unwrap();
    let sweep = obslearn::sweep::load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let job = &sweep.jobs[0];
    let dir = obslearn::sweep::job::job_dir(runs.path(), &sweep, job);
    std::fs::create_dir_all(&dir).unwrap();
    // Every write to the job's log fails as on a full disk.
    std::os::unix::fs::symlink("/dev/full", dir.join("stderr.log")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(["sweep", "sweeps/smoke.yaml", "--seeds", "1", "--runs-dir"])
        .arg(runs.path())
        .current_dir(repo())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(dir.join("DONE").is_file(), "{text}");
}
