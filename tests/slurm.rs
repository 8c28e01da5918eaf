//! The smoke sweep as a Slurm job array, against a real Slurm (`.ci/slurm-test.sh` sets one up).
//! Ignored by a plain `cargo test`: it needs the daemons.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use obslearn::sweep::collect::collect;
use obslearn::sweep::load_sweep;
use polars::prelude::*;

mod common;
use common::{obslearn, paths_under, repo, scratch};

/// The test's folder, and in it the local and the cluster runs folders of a Slurm test, which
/// runs only under `.ci/slurm-test.sh`.
fn slurm_dirs(name: &str) -> (common::Scratch, PathBuf, PathBuf) {
    assert!(
        std::env::var("OBSLEARN_SLURM").is_ok(),
        "run through .ci/slurm-test.sh"
    );
    let root = scratch(name);
    let (local, cluster) = (root.join("local"), root.join("cluster"));
    (root, local, cluster)
}

/// The array job id that `obslearn sweep --launcher slurm` printed.
fn array_job_id(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout)
        .split("array job ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect("a job id")
        .to_owned()
}

/// Waits until Slurm's queue no longer holds array job `id`.
fn wait_for_array(id: &str, deadline: Instant) {
    loop {
        let q = Command::new("squeue").args(["-h", "-j", id]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            return;
        }
        assert!(Instant::now() < deadline, "the array did not finish in time");
        std::thread::sleep(Duration::from_secs(1));
    }
}

#[test]
#[ignore = "needs a running Slurm; run through .ci/slurm-test.sh"]
fn slurm_array_matches_a_local_run() {
    let (_root, local, cluster) = slurm_dirs("slurm");
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();

    let out = obslearn(&[
        "sweep",
        "sweeps/smoke.yaml",
        "--runs-dir",
        local.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let out = obslearn(&[
        "sweep",
        "sweeps/smoke.yaml",
        "--launcher",
        "slurm",
        "--max-parallel",
        "2",
        "--runs-dir",
        cluster.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let id = array_job_id(&out);
    wait_for_array(&id, Instant::now() + Duration::from_secs(600));
    let status = obslearn(&[
        "status",
        "sweeps/smoke.yaml",
        "--runs-dir",
        cluster.to_str().unwrap(),
    ]);
    let status = String::from_utf8_lossy(&status.stdout);
    assert!(status.contains("4 done") && status.contains(&id), "{status}");

    // Resubmitting submits nothing: every job is done.
    let again = obslearn(&[
        "sweep",
        "sweeps/smoke.yaml",
        "--launcher",
        "slurm",
        "--runs-dir",
        cluster.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&again.stdout).contains("nothing to submit"));

    let sort = |f: DataFrame| {
        f.sort(["job_id", "episode"], SortMultipleOptions::default())
            .unwrap()
    };
    let a = collect(&sweep, &local).unwrap();
    let b = collect(&sweep, &cluster).unwrap();
    assert_eq!(b.incomplete.len(), 0);
    assert!(
        sort(a.episodes).equals(&sort(b.episodes)),
        "the cluster's table equals the local one"
    );
}

/// A task requeued part-way through a stage (`scontrol requeue`, which signals it as a
/// preemption does) writes its resume point, stops, runs again and resumes there: the table
/// equals a local run's, and its manifest says where it resumed.
#[test]
#[ignore = "needs a running Slurm; run through .ci/slurm-test.sh"]
fn a_requeued_task_resumes_mid_stage() {
    let (_root, local, cluster) = slurm_dirs("slurm-requeue");
    // One job, long enough to be caught mid-stage, with a resume point every 6400 steps.
    let set = [
        "--set",
        "curriculum.0.steps=400000",
        "--set",
        "evaluation.every=6400",
    ];
    let selection = |runs: &PathBuf| -> Vec<String> {
        ["sweeps/smoke.yaml", "--runs-dir", runs.to_str().unwrap()]
            .into_iter()
            .chain(set)
            .map(str::to_owned)
            .collect()
    };
    let args = |command: &str, runs: &PathBuf, extra: &[&str]| -> Vec<String> {
        std::iter::once(command.to_owned())
            .chain(selection(runs))
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    };
    let run = |a: Vec<String>| obslearn(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let out = run(args("run-job", &local, &["--index", "0"]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let out = run(args(
        "sweep",
        &cluster,
        &["--launcher", "slurm", "--max-parallel", "1"],
    ));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let id = array_job_id(&out);
    let sweep = obslearn::sweep::load_sweep_with(
        &repo().join("sweeps/smoke.yaml"),
        None,
        &set.chunks(2).map(|kv| kv[1].to_owned()).collect::<Vec<_>>(),
    )
    .unwrap();
    let job = obslearn::sweep::job::job_dir(&cluster, &sweep, &sweep.jobs[0]);
    let deadline = Instant::now() + Duration::from_secs(600);
    while obslearn::sweep::job::resume_point(&job).is_none_or(|(stage, _)| stage != 0) {
        assert!(Instant::now() < deadline, "task 0 never reached a resume point");
        std::thread::sleep(Duration::from_millis(200));
    }
    let requeue = Command::new("scontrol")
        .args(["requeue", &format!("{id}_0")])
        .output()
        .unwrap();
    assert!(
        requeue.status.success(),
        "{}",
        String::from_utf8_lossy(&requeue.stderr)
    );
    wait_for_array(&id, deadline);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(job.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        manifest["resumed_at"]["stage"], 0,
        "resumed mid-stage: {manifest}"
    );
    assert!(
        manifest["resumed_at"]["stage_step"].as_u64().unwrap() > 0,
        "{manifest}"
    );
    let sort = |f: DataFrame| {
        f.sort(["job_id", "episode"], SortMultipleOptions::default())
            .unwrap()
    };
    let only_first = |f: DataFrame| {
        let first = sweep.jobs[0].id.clone();
        let mask = f.column("job_id").unwrap().str().unwrap().equal(first.as_str());
        f.filter(&mask).unwrap()
    };
    let a = only_first(collect(&sweep, &local).unwrap().episodes);
    let b = only_first(collect(&sweep, &cluster).unwrap().episodes);
    assert!(a.height() > 0);
    assert!(
        sort(a).equals(&sort(b)),
        "the requeued task's table equals an uninterrupted run's"
    );
}

/// A sweep file in `dir` named `file` whose one profile is named `profile`, on the smoke
/// experiment, with `sbatch` lines.
fn hostile_sweep(dir: &std::path::Path, file: &str, profile: &str, sbatch: &[&str]) -> PathBuf {
    let path = dir.join(file);
    let yaml = serde_json::json!({
        "experiment": repo().join("experiments/smoke.yaml"),
        "seeds": [1],
        "profiles": { profile: { "steps_scale": 1.0 } },
        "sbatch": sbatch,
    });
    std::fs::write(&path, serde_json::to_string(&yaml).unwrap()).unwrap();
    path
}

/// Values a hostile or careless user could put in every field that reaches the script.
const HOSTILE: &str =
    "$(touch PWNED) a b $HOME $(touch PWNED) `touch PWNED` 'single' \"double\" ; touch PWNED";

#[test]
fn the_slurm_script_passes_every_argument_literally_and_runs_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    // The sweep's folder, file and profile, and the runs folder, all hostile.
    let sweeps = dir.path().join(format!("sweeps {HOSTILE}"));
    std::fs::create_dir_all(&sweeps).unwrap();
    let file = hostile_sweep(&sweeps, "smoke $(touch PWNED).yaml", HOSTILE, &[]);
    let runs = dir.path().join(format!("runs {HOSTILE}"));
    // A `--set` value holding every quote, a space and a newline: YAML reads it as 0.001 (the
    // rest is a comment), so it loads, and it must reach the job as typed.
    let set = format!("learner.beta=0.001 # {HOSTILE}\n# `touch PWNED`");
    let sweep = obslearn::sweep::load_sweep_with(&file, Some(HOSTILE), std::slice::from_ref(&set)).unwrap();
    let options = obslearn::sweep::slurm::SlurmOptions {
        partition: Some("debug".into()),
        ..Default::default()
    };
    let script = obslearn::sweep::slurm::sbatch_script(&sweep, &runs, &options)
        .unwrap()
        .expect("a job to submit");
    // The binary replaced by a stub that writes its arguments, one per NUL.
    let stub = dir.path().join("stub");
    let received = dir.path().join("received");
    std::fs::write(&stub, "#!/bin/bash\nprintf '%s\\0' \"$@\" > \"$RECEIVED\"\n").unwrap();
    Command::new("chmod").arg("755").arg(&stub).status().unwrap();
    let exe = std::env::current_exe().unwrap();
    let quoted_exe = shlex::try_quote(exe.to_str().unwrap()).unwrap().into_owned();
    assert!(script.contains(&format!("exec {quoted_exe} ")), "{script}");
    let script = script.replace(
        &format!("exec {quoted_exe} "),
        &format!("exec {} ", stub.display()),
    );
    let script_file = dir.path().join("task.sbatch");
    std::fs::write(&script_file, &script).unwrap();
    let ran = Command::new("bash")
        .arg(&script_file)
        .current_dir(dir.path())
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("RECEIVED", &received)
        .output()
        .unwrap();
    assert!(
        ran.status.success(),
        "{}\n{script}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let args: Vec<String> = std::fs::read_to_string(&received)
        .unwrap()
        .split_terminator('\0')
        .map(str::to_owned)
        .collect();
    let absolute = |p: &std::path::Path| std::path::absolute(p).unwrap().display().to_string();
    let expected: Vec<String> = [
        "run-job",
        &absolute(&file),
        "--index",
        "0",
        "--runs-dir",
        &absolute(&runs),
        "--profile",
        HOSTILE,
        "--set",
        &set,
    ]
    .map(str::to_owned)
    .to_vec();
    assert_eq!(args, expected, "{script}");
    // Nothing in any value ran: no file was touched, here or in the folders named.
    let touched: Vec<_> = paths_under(dir.path())
        .into_iter()
        .filter(|p| p.ends_with("PWNED"))
        .collect();
    assert!(touched.is_empty(), "{touched:?}\n{script}");
    // sbatch's directive block is whole: every #SBATCH line comes before the first command.
    let first_command = script.lines().position(|l| l.starts_with("exec")).unwrap();
    assert!(
        script
            .lines()
            .skip(first_command)
            .all(|l| !l.starts_with("#SBATCH"))
    );
    assert!(script.contains("#SBATCH --signal=B:USR1@120"));
}

#[test]
fn a_control_character_in_a_slurm_directive_or_file_name_is_refused_with_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let sweep_of = |file: &str, sbatch: &[&str]| {
        let file = dir.path().join(file);
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        let file = hostile_sweep(
            file.parent().unwrap(),
            file.file_name().unwrap().to_str().unwrap(),
            "paper",
            sbatch,
        );
        obslearn::sweep::load_sweep_with(&file, Some("paper"), &[]).unwrap()
    };
    let script =
        |sweep: &obslearn::sweep::Sweep, runs: &str, options: obslearn::sweep::slurm::SlurmOptions| {
            obslearn::sweep::slurm::sbatch_script(sweep, &dir.path().join(runs), &options)
                .err()
                .map(|e| format!("{e:#}"))
                .unwrap_or_default()
        };
    let plain = sweep_of("plain.yaml", &[]);
    let cases = [
        (
            script(
                &plain,
                "runs",
                obslearn::sweep::slurm::SlurmOptions {
                    partition: Some("debug\nrm -rf ~".into()),
                    ..Default::default()
                },
            ),
            "--partition",
        ),
        (
            script(
                &plain,
                "runs",
                obslearn::sweep::slurm::SlurmOptions {
                    time: Some("1:00:00\r".into()),
                    ..Default::default()
                },
            ),
            "--time",
        ),
        (script(&plain, "runs\nx", Default::default()), "--runs-dir"),
        (
            script(&sweep_of("new\nline/plain.yaml", &[]), "runs", Default::default()),
            "the sweep file",
        ),
        (
            script(
                &sweep_of("sbatch.yaml", &["--mem=1G\ntouch x"]),
                "runs",
                Default::default(),
            ),
            "sbatch[0]",
        ),
    ];
    for (error, key) in cases {
        assert!(
            error.contains(key) && error.contains("control character"),
            "{key}: {error:?}"
        );
    }
}
