//! Sweeps: expansion, bad input, resume after a kill, the collected table.

use std::fs;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use obslearn::results::read_parquet;
use obslearn::sweep::collect::collect;
use obslearn::sweep::job::{JobState, job_dir, job_state};
use obslearn::sweep::load_sweep;
use polars::prelude::*;

mod common;
use common::{obslearn, repo, scratch};

#[test]
fn expansion_counts_and_stable_ids() {
    let path = repo().join("sweeps/global_view.yaml");
    let a = load_sweep(&path, Some("quick")).unwrap();
    assert_eq!(a.jobs.len(), 4 * 2 * 3);
    let b = load_sweep(&path, Some("quick")).unwrap();
    let ids: Vec<_> = a.jobs.iter().map(|j| j.id.clone()).collect();
    assert_eq!(ids, b.jobs.iter().map(|j| j.id.clone()).collect::<Vec<_>>());
    let unique: std::collections::HashSet<_> = ids.iter().collect();
    assert_eq!(unique.len(), ids.len());
    // Axis order: channels slowest, then memory, seeds innermost.
    assert_eq!(
        a.jobs[0].labels,
        vec![
            ("channels".into(), "LA".into()),
            ("memory".into(), "0".into()),
            ("seed".into(), "1".into())
        ]
    );
    assert_eq!(a.jobs[4].config.learner.memory, 32);
    assert_eq!(
        a.jobs[0].config.curriculum[0].steps, 250_000,
        "quick profile scales the steps"
    );
    // `network.fast_path: auto` is every config's default and stays out of its id; `off`
    // changes the numbers (float rounding), so it is another job.
    let with_path = |value: &str| {
        obslearn::sweep::load_sweep_with(
            &path,
            Some("quick"),
            &[format!("learner.network.fast_path={value}")],
        )
        .unwrap()
        .jobs[0]
            .id
            .clone()
    };
    assert_eq!(with_path("auto"), a.jobs[0].id);
    assert_ne!(with_path("off"), a.jobs[0].id);
    let paper = load_sweep(&path, Some("paper")).unwrap();
    assert_eq!(paper.jobs[0].config.curriculum[0].steps, 1_000_000);
    assert_ne!(
        paper.jobs[0].id, a.jobs[0].id,
        "a resolved value changed, so the id changes"
    );

    let dir = scratch("ids");
    let exp = fs::read_to_string(repo().join("experiments/global_view.yaml")).unwrap();
    fs::write(
        dir.join("base.yaml"),
        exp.replace("learning_rate: 0.0007", "learning_rate: 0.0008"),
    )
    .unwrap();
    let sweep = fs::read_to_string(&path)
        .unwrap()
        .replace("../experiments/global_view.yaml", "base.yaml");
    fs::write(dir.join("changed.yaml"), &sweep).unwrap();
    let changed = load_sweep(&dir.join("changed.yaml"), Some("quick")).unwrap();
    assert_eq!(changed.jobs.len(), 24);
    assert!(changed.jobs.iter().zip(&a.jobs).all(|(x, y)| x.id != y.id));
}

#[test]
fn every_shipped_sweep_expands() {
    // (sweep, jobs in its default profile, jobs in the paper profile: 5 seeds instead of 3)
    for (name, quick, paper) in [
        ("global_view", 24, 40),
        ("curriculum", 36, 60),
        ("local_view", 12, 20),
        ("transfer_rooms9", 6, 10),
        ("teacher_masking", 3, 5),
        ("opposite_teacher", 12, 20),
        ("smoke", 4, 0),
        ("lone_learner_study", 32, 0),
        ("global_lone_learner_study", 16, 0),
        ("global_stride_study", 40, 0),
        ("global_view_stride1", 40, 0),
    ] {
        for (profile, jobs) in [(None, quick), (Some("paper"), paper)] {
            if jobs == 0 {
                continue;
            }
            let sweep = load_sweep(&repo().join(format!("sweeps/{name}.yaml")), profile)
                .unwrap_or_else(|e| panic!("{name}: {e:#}"));
            assert_eq!(sweep.jobs.len(), jobs, "{name} {profile:?}");
        }
    }
}

/// Writes an experiment and a sweep into `dir` and returns the error of loading the sweep.
fn load_error(dir: &Path, experiment: &str, sweep: &str) -> String {
    fs::write(dir.join("exp.yaml"), experiment).unwrap();
    fs::write(dir.join("sweep.yaml"), sweep).unwrap();
    let err = load_sweep(&dir.join("sweep.yaml"), None).expect_err("should fail");
    format!("{err:#}")
}

const GOOD_EXPERIMENT: &str = "view: global\nchannels: LAT\ncurriculum:\n  - { level: 1, steps: 1000 }\n";

#[test]
fn bad_input_names_file_line_and_key() {
    let dir = scratch("bad");
    let two_channels = "experiment: exp.yaml\naxes:\n  channels: [LA, LAT]\n";
    // (experiment, sweep, what the error must name)
    let cases: [(&str, &str, &[&str]); 7] = [
        (
            "view: global\nchannels: LAT\nlerning_rate: 3\ncurriculum:\n  - { level: 1, steps: 1000 }\n",
            two_channels,
            &["exp.yaml", "lerning_rate", "line 3"],
        ),
        (
            GOOD_EXPERIMENT,
            "experiment: exp.yaml\naxes:\n  channels: [LA, LAX]\n",
            &["sweep.yaml", "line 3", "channels", "LAX"],
        ),
        (
            "view: global\nchannels: LAT\ncurriculum:\n  - { level: 1, steps: -5 }\n",
            two_channels,
            &["exp.yaml", "steps", "line 4"],
        ),
        (
            GOOD_EXPERIMENT,
            "experiment: exp.yaml\naxes:\n  channels: []\n",
            &["line 3", "channels", "nothing"],
        ),
        (
            GOOD_EXPERIMENT,
            "experiment: missing.yaml\naxes:\n  channels: [LA]\n",
            &["missing.yaml", "line 1"],
        ),
        (
            GOOD_EXPERIMENT,
            "experiment: exp.yaml\naxes:\n  learner.lr: [0.1]\n",
            &["line 3", "lr"],
        ),
        (
            GOOD_EXPERIMENT,
            "experiment: exp.yaml\naxis:\n  channels: [LA]\n",
            &["sweep.yaml", "axis"],
        ),
    ];
    for (experiment, sweep, names) in cases {
        let e = load_error(&dir, experiment, sweep);
        assert!(names.iter().all(|n| e.contains(n)), "{e} should name {names:?}");
    }
    // The command line exits non-zero and writes nothing.
    let runs = dir.join("runs");
    let out = obslearn(&[
        "sweep",
        dir.join("sweep.yaml").to_str().unwrap(),
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("axis"));
    assert!(!runs.exists());
    // Values out of bounds are refused with their key, never trained on.
    for (key, value) in [
        ("max_grad_norm", "-1"),
        ("max_grad_norm", "0"),
        ("gamma", "2"),
        ("beta", "-5"),
        ("rmsprop_epsilon", "-1"),
        ("value_loss_coef", ".nan"),
        ("learning_rate", ".inf"),
        ("num_envs", "1000000000000"),
        ("memory", "100000000000"),
        ("t_max", "0"),
        ("network.hidden", "0"),
        ("network.conv1_channels", "0"),
        ("network.conv2_stride", "0"),
        ("network.hidden", "4000000000"),
    ] {
        let setting = match key.split_once('.') {
            Some((outer, inner)) => format!("{{ {outer}: {{ {inner}: {value} }} }}"),
            None => format!("{{ {key}: {value} }}"),
        };
        let experiment = format!("{GOOD_EXPERIMENT}learner: {setting}\n");
        let e = load_error(&dir, &experiment, two_channels);
        assert!(
            e.contains(&format!("learner.{key}")) && e.contains("exp.yaml"),
            "{key}: {e}"
        );
    }
    for (setting, key) in [
        ("local_radius: 100000000", "local_radius"),
        ("recorded_episodes: 1000000000000", "recorded_episodes"),
        ("threads: 0", "threads"),
        ("evaluation: { every: 100, episodes: 0 }", "evaluation.episodes"),
    ] {
        let e = load_error(&dir, &format!("{GOOD_EXPERIMENT}{setting}\n"), two_channels);
        assert!(e.contains(key) && e.contains("exp.yaml"), "{key}: {e}");
    }
    // Keys that serde reports without a place get their line: a repeated key, and keys the
    // sweep's own `set` gives in a flow mapping.
    for (experiment, sweep, names) in [
        (
            "view: global\nview: local\nchannels: LAT\ncurriculum:\n  - { level: 1, steps: 1000 }\n",
            two_channels.to_owned(),
            ["exp.yaml", "line 2", "view"],
        ),
        (
            GOOD_EXPERIMENT,
            format!("{two_channels}set: {{ learner.num_envs: lots }}\n"),
            ["sweep.yaml", "line 4", "learner.num_envs"],
        ),
        (
            GOOD_EXPERIMENT,
            format!("{two_channels}set: {{ learner.foo: 1 }}\n"),
            ["sweep.yaml", "line 4", "foo"],
        ),
    ] {
        let e = load_error(&dir, experiment, &sweep);
        assert!(names.iter().all(|n| e.contains(n)), "{e} should name {names:?}");
    }
    // Keys each within bounds that multiply past any machine are refused too, by the
    // estimated memory, naming the key of the largest part and its line.
    for (setting, key, line) in [
        (
            "learner: { network: { hidden: 65536, conv2_channels: 1024 } }",
            "learner.network.hidden",
            "line 5",
        ),
        (
            "learner: { num_envs: 4096, t_max: 10000 }",
            "learner.num_envs",
            "line 5",
        ),
        (
            "evaluation: { every: 100, episodes: 1000000 }",
            "evaluation.episodes",
            "line 5",
        ),
    ] {
        let e = load_error(&dir, &format!("{GOOD_EXPERIMENT}{setting}\n"), two_channels);
        assert!(
            e.contains(key) && e.contains("GiB") && e.contains("exp.yaml") && e.contains(line),
            "{key}: {e}"
        );
    }
    let huge = "view: global\nchannels: LAT\ncurriculum:\n  - { level: 1, steps: 18446744073709551615 }\n";
    let e = load_error(&dir, huge, two_channels);
    assert!(e.contains("curriculum[0].steps"), "{e}");
    // A runs folder that is a file is refused by every command on a sweep, naming it.
    let file = dir.join("not-a-folder");
    fs::write(&file, "").unwrap();
    for command in ["status", "sweep", "collect"] {
        let out = obslearn(&[command, "sweeps/smoke.yaml", "--runs-dir", file.to_str().unwrap()]);
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && e.contains("not a folder") && e.contains("not-a-folder"),
            "{command}: {e}"
        );
    }
    // One that cannot be written (here: inside a file) is refused before any job starts.
    let inside = file.join("runs");
    for args in [
        &["sweep", "sweeps/smoke.yaml"][..],
        &["run-job", "sweeps/smoke.yaml", "--index", "0"],
        &["train", "experiments/smoke.yaml"],
    ] {
        let out = obslearn(&[args, &["--runs-dir", inside.to_str().unwrap()]].concat());
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.code() == Some(1) && e.contains("cannot write there") && e.contains("not-a-folder"),
            "{args:?}: {e}"
        );
    }
    // `train` holds its flags to the same bounds, naming the flag, before anything runs.
    for (flag, value) in [
        ("--num-envs", "0"),
        ("--hidden", "0"),
        ("--conv2-stride", "0"),
        ("--learning-rate", "0"),
        ("--steps", "0"),
    ] {
        let out = obslearn(&["train", flag, value]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.code() == Some(1) && stderr.contains(flag),
            "{flag} {value}: {stderr}"
        );
    }
    for args in [
        ["bench", "world", "--batch", "0"],
        ["bench", "conv", "--runs", "0"],
    ] {
        let out = obslearn(&args);
        assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains(args[2]));
    }
    for scale in ["0", "-2"] {
        let sweep = format!("{two_channels}default_profile: p\nprofiles:\n  p: {{ steps_scale: {scale} }}\n");
        let e = load_error(&dir, GOOD_EXPERIMENT, &sweep);
        assert!(e.contains("steps_scale") && e.contains("line"), "{scale}: {e}");
    }
}

fn sorted_episodes(frame: DataFrame) -> DataFrame {
    frame
        .sort(["job_id", "episode"], SortMultipleOptions::default())
        .unwrap()
}

fn sorted_evaluations(frame: DataFrame) -> DataFrame {
    frame
        .sort(
            ["job_id", "global_step", "teacher_shown"],
            SortMultipleOptions::default(),
        )
        .unwrap()
}

/// The smoke sweep into `runs`, two jobs at once.
fn smoke_args(runs: &Path) -> [&str; 6] {
    [
        "sweep",
        "sweeps/smoke.yaml",
        "--jobs",
        "2",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]
}

fn run_smoke(runs: &Path) {
    let out = obslearn(&smoke_args(runs));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Starts the smoke sweep with `exe` in the background, its output piped (it is a few lines).
fn start_smoke(exe: &Path, runs: &Path) -> std::process::Child {
    Command::new(exe)
        .args(smoke_args(runs))
        .current_dir(repo())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Starts the smoke sweep into `runs` and SIGKILLs it as soon as `now` holds.
fn kill_smoke_when(runs: &Path, now: impl Fn() -> bool) {
    let mut child = start_smoke(Path::new(env!("CARGO_BIN_EXE_obslearn")), runs);
    let deadline = Instant::now() + Duration::from_secs(300);
    while !now() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // Its jobs die with it (or, failing that, at their next progress line); wait until no job
    // process is left and no job folder is locked, so that what the caller checks next no
    // longer moves and the next launcher finds no job "running elsewhere".
    let busy = || {
        #[cfg(target_os = "linux")]
        if run_job_pid(runs).is_some() {
            return true;
        }
        held_job_locks(runs) > 0
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while busy() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!busy(), "a job outlived its killed launcher by a minute");
}

/// How many job folders under `runs` (`runs/<sweep>/<job id>/lock`) a process holds now.
fn held_job_locks(runs: &Path) -> usize {
    let folders = |dir: &Path| -> Vec<std::path::PathBuf> {
        fs::read_dir(dir)
            .map(|entries| entries.flatten().map(|e| e.path()).collect())
            .unwrap_or_default()
    };
    folders(runs)
        .iter()
        .flat_map(|sweep| folders(sweep))
        .filter(|job| obslearn::sweep::job::is_running(job))
        .count()
}

#[test]
fn killed_sweep_resumes_and_matches_an_uninterrupted_run() {
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let reference = scratch("uninterrupted");
    run_smoke(&reference);
    let expected = collect(&sweep, &reference).unwrap();
    assert_eq!(expected.incomplete.len(), 0);
    let total_episodes = expected.episodes.height();
    assert!(total_episodes > 100);
    for column in [
        "job_id",
        "channels",
        "seed",
        "stage",
        "level",
        "global_step",
        "episode",
        "steps_to_goal",
        "success",
        "return",
        "teacher_masked",
    ] {
        assert!(
            expected.episodes.column(column).is_ok(),
            "missing column {column}"
        );
    }
    let back = read_parquet(&expected.paths.episodes).unwrap();
    assert_eq!(back.height(), total_episodes);
    assert_eq!(back.column("job_id").unwrap().n_unique().unwrap(), 4);
    let evals = read_parquet(&expected.paths.evaluations).unwrap();
    assert!(
        evals.height() >= 4 * 2 * 2,
        "an evaluation per stage end at least"
    );
    // The behaviour columns, in range. On level 0 learner and teacher share the one 5x5 room,
    // so the teacher is outside the learner's 7x7 window only when they stand on opposite
    // edges: most of the time it is in.
    let values = |name: &str| -> Vec<f64> {
        let s = evals
            .column(name)
            .unwrap()
            .as_materialized_series()
            .cast(&DataType::Float64)
            .unwrap();
        let ca = s.f64().unwrap();
        (0..ca.len()).map(|i| ca.get(i).unwrap_or(f64::NAN)).collect()
    };
    let levels = evals.column("level").unwrap().str().unwrap();
    for (i, in_window) in values("teacher_in_window").into_iter().enumerate() {
        if levels.get(i) == Some("0") {
            assert!(
                in_window > 0.5,
                "level 0: the teacher is mostly in the window ({in_window})"
            );
        }
    }
    for fraction in ["teacher_in_window", "left_spawn_room"] {
        assert!(
            values(fraction).iter().all(|v| (0.0..=1.0).contains(v)),
            "{fraction}"
        );
    }
    assert!(
        values("teacher_distance")
            .iter()
            .all(|&d| (0.0..=24.0).contains(&d))
    );
    assert!(
        values("left_spawn_room").iter().any(|&v| v > 0.0),
        "level 1 episodes leave the spawn room"
    );
    let after = values("steps_after_teacher");
    assert!(after.iter().all(|v| v.is_nan() || *v >= 1.0), "{after:?}");

    // Kill the launcher once the first stage of some job is on disk.
    let runs = scratch("killed");
    kill_smoke_when(&runs, || {
        sweep
            .jobs
            .iter()
            .any(|j| job_dir(&runs, &sweep, j).join("progress.json").exists())
    });
    let states: Vec<JobState> = sweep
        .jobs
        .iter()
        .map(|j| job_state(&job_dir(&runs, &sweep, j), j))
        .collect();
    assert!(
        states.iter().any(|s| *s != JobState::Done),
        "killed before the end: {states:?}"
    );

    run_smoke(&runs);
    let resumed = collect(&sweep, &runs).unwrap();
    assert_eq!(resumed.incomplete.len(), 0);
    assert_eq!(
        resumed.episodes.height(),
        total_episodes,
        "every episode exactly once"
    );
    assert!(sorted_episodes(resumed.episodes.clone()).equals(&sorted_episodes(expected.episodes.clone())));
    assert!(
        sorted_evaluations(resumed.evaluations).equals(&sorted_evaluations(expected.evaluations.clone()))
    );

    // A second run skips everything.
    let out = obslearn(&["sweep", "sweeps/smoke.yaml", "--runs-dir", runs.to_str().unwrap()]);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("0 done, 4 skipped"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );

    // A corrupted stage file sends its job back to its last good stage.
    let job = &sweep.jobs[1];
    let dir = job_dir(&runs, &sweep, job);
    fs::write(dir.join("stage-1/episodes.parquet"), b"PAR1 truncated").unwrap();
    fs::remove_file(dir.join("DONE")).unwrap();
    // Only the stages whose files are intact count.
    assert_eq!(job_state(&dir, job), JobState::Partial { done: 1, stages: 2 });
    run_smoke(&runs);
    assert_eq!(job_state(&dir, job), JobState::Done);
    let repaired = collect(&sweep, &runs).unwrap();
    assert!(sorted_episodes(repaired.episodes).equals(&sorted_episodes(expected.episodes)));
}

#[test]
fn a_job_killed_mid_stage_resumes_from_its_last_evaluation() {
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let reference = scratch("uninterrupted-mid-stage");
    run_smoke(&reference);
    let expected = collect(&sweep, &reference).unwrap();

    // Kill while a job is past the mid-stage evaluation (step 6,400 of 12,800) of its first stage.
    let in_first_stage_with_resume_point = |runs: &Path| {
        sweep.jobs.iter().any(|j| {
            let dir = job_dir(runs, &sweep, j);
            dir.join("resume").exists() && !dir.join("progress.json").exists()
        })
    };
    // The window is about a second; a kill that lands just after it is tried again.
    let runs = (0..3)
        .map(|attempt| scratch(&format!("killed-mid-stage-{attempt}")))
        .find(|runs| {
            kill_smoke_when(runs, || in_first_stage_with_resume_point(runs));
            in_first_stage_with_resume_point(runs)
        })
        .expect("killed inside a first stage in one of three tries");
    let status = obslearn(&[
        "status",
        "sweeps/smoke.yaml",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&status.stdout).contains("resumes stage 0 at step 6400"),
        "{}",
        String::from_utf8_lossy(&status.stdout)
    );

    run_smoke(&runs);
    let resumed = collect(&sweep, &runs).unwrap();
    assert_eq!(resumed.incomplete.len(), 0);
    assert!(sorted_episodes(resumed.episodes).equals(&sorted_episodes(expected.episodes)));
    assert!(sorted_evaluations(resumed.evaluations).equals(&sorted_evaluations(expected.evaluations)));
    let mut resumed_mid_stage = 0;
    for job in &sweep.jobs {
        let dir = job_dir(&runs, &sweep, job);
        assert!(
            !dir.join("resume").exists(),
            "a finished job keeps no resume point"
        );
        let manifest: serde_json::Value =
            serde_json::from_slice(&fs::read(dir.join("manifest.json")).unwrap()).unwrap();
        if manifest["resumed_at"]["stage"] == 0 {
            assert_eq!(manifest["resumed_at"]["stage_step"], 6400, "{manifest}");
            resumed_mid_stage += 1;
        }
    }
    assert!(resumed_mid_stage >= 1, "some job resumed inside its first stage");
}

/// Sweep `name` in `dir`: the smoke experiment, `axes` as YAML lines, seed 2.
fn write_sweep(dir: &Path, name: &str, axes: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.yaml"));
    let experiment = repo().join("experiments/smoke.yaml");
    fs::write(
        &path,
        format!("experiment: {}\naxes:\n{axes}seeds: [2]\n", experiment.display()),
    )
    .unwrap();
    path
}

/// Runs the sweep file `path` into `runs`; its standard output.
fn sweep_into(runs: &Path, path: &Path) -> String {
    let out = obslearn(&[
        "sweep",
        path.to_str().unwrap(),
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_job_finished_in_another_sweep_is_copied_not_rerun() {
    let dir = scratch("twins");
    let runs = dir.join("runs");
    let first = write_sweep(&dir, "first", "  channels: [LAT]\n");
    // Same config (memory 0 is the default), other labels, one job more.
    let second = write_sweep(&dir, "second", "  memory: [0]\n  channels: [LA, LAT]\n");
    let sweep = |path: &Path| sweep_into(&runs, path);
    assert!(sweep(&first).contains("1 done"));
    let said = sweep(&second);
    assert!(said.contains("1 done") && said.contains("1 copied"), "{said}");

    let first = collect(&load_sweep(&first, None).unwrap(), &runs).unwrap();
    let second = collect(&load_sweep(&second, None).unwrap(), &runs).unwrap();
    let lat = second
        .episodes
        .column("channels")
        .unwrap()
        .str()
        .unwrap()
        .equal("LAT");
    let copied = second.episodes.filter(&lat).unwrap();
    assert_eq!(copied.column("memory").unwrap().str().unwrap().get(0), Some("0"));
    let data = [
        "global_step",
        "episode",
        "steps_to_goal",
        "success",
        "teacher_masked",
    ];
    assert!(
        copied
            .select(data)
            .unwrap()
            .equals(&first.episodes.select(data).unwrap())
    );
    // The copy is a finished job of its own: its files verify, so a rerun skips it.
    assert!(sweep(&dir.join("second.yaml")).contains("0 done, 2 skipped"));
}

/// A job whose first stages another job of the runs folder has finished (the same config up to
/// there) copies them and trains only the rest, and its tables are those of a job that trained
/// every stage itself.
#[test]
fn finished_first_stages_of_another_job_are_copied_and_the_rest_trained() {
    let dir = scratch("prefix");
    // The smoke experiment's two stages, and a sweep of its first stage alone.
    let whole = write_sweep(&dir, "whole", "  channels: [LAT]\n");
    let first = write_sweep(
        &dir,
        "first",
        "  schedule:\n    - label: level0\n      set: { curriculum: [{ level: 0, steps: 12800 }] }\n",
    );
    let alone = dir.join("alone");
    sweep_into(&alone, &whole);
    let shared = dir.join("shared");
    sweep_into(&shared, &first);
    sweep_into(&shared, &whole);

    let whole_sweep = load_sweep(&whole, None).unwrap();
    let job = &whole_sweep.jobs[0];
    let manifest: serde_json::Value =
        serde_json::from_slice(&fs::read(job_dir(&shared, &whole_sweep, job).join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["stages_copied"], 1, "{manifest}");
    assert_eq!(manifest["training_steps_copied"], 12800, "{manifest}");
    assert_eq!(manifest["resumed_after_stage"], 0, "{manifest}");
    let trained = collect(&whole_sweep, &alone).unwrap();
    let copied = collect(&whole_sweep, &shared).unwrap();
    assert!(sorted_episodes(copied.episodes).equals(&sorted_episodes(trained.episodes)));
    assert!(sorted_evaluations(copied.evaluations).equals(&sorted_evaluations(trained.evaluations)));
    // The job whose stages were copied is untouched, and a finished copy is not copied again.
    let first_sweep = load_sweep(&first, None).unwrap();
    assert_eq!(
        job_state(
            &job_dir(&shared, &first_sweep, &first_sweep.jobs[0]),
            &first_sweep.jobs[0]
        ),
        JobState::Done
    );
    assert_eq!(
        job_state(&job_dir(&shared, &whole_sweep, job), job),
        JobState::Done
    );

    // A folder whose name is not its config's id under this build's numerics version (here as
    // if written before a version bump) lends nothing: its stages may be another arithmetic's.
    let older = dir.join("older");
    let donor = job_dir(&shared, &first_sweep, &first_sweep.jobs[0]);
    let renamed = older.join("first").join("0123456789ab");
    fs::create_dir_all(renamed.parent().unwrap()).unwrap();
    assert!(
        Command::new("cp")
            .arg("-r")
            .arg(&donor)
            .arg(&renamed)
            .status()
            .unwrap()
            .success()
    );
    sweep_into(&older, &whole);
    let manifest: serde_json::Value =
        serde_json::from_slice(&fs::read(job_dir(&older, &whole_sweep, job).join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["stages_copied"], 0, "{manifest}");
}

#[test]
fn a_sweep_survives_its_binary_being_replaced() {
    let dir = scratch("rebuilt");
    let exe = dir.join("obslearn");
    fs::copy(env!("CARGO_BIN_EXE_obslearn"), &exe).unwrap();
    let runs = dir.join("runs");
    let child = start_smoke(&exe, &runs);
    // As `cargo build` does while a sweep runs: the file goes away once the first round of
    // jobs runs, before the second round starts.
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while held_job_locks(&runs) == 0 {
        assert!(std::time::Instant::now() < deadline, "no job started");
        std::thread::sleep(Duration::from_millis(10));
    }
    fs::remove_file(&exe).unwrap();
    let done_before = fs::read_dir(runs.join("smoke"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().join("DONE").is_file())
        .count();
    assert!(done_before < 4, "every job was done before the binary went away");
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("4 done"));
}

/// A finished job is used only as it was written: a stage file changed after the job was done
/// (here a flipped byte in a valid-looking episodes table) is found by its SHA-256, the job is
/// reported damaged, not done, and the next sweep redoes it from its last intact stage, giving
/// the table of a run never touched.
#[test]
fn a_damaged_finished_job_is_found_and_redone() {
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let runs = scratch("damaged");
    run_smoke(&runs);
    let expected = sorted_episodes(collect(&sweep, &runs).unwrap().episodes);
    let job = &sweep.jobs[1];
    let dir = job_dir(&runs, &sweep, job);
    let table = dir.join("stage-1/episodes.parquet");
    let mut bytes = fs::read(&table).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x55;
    fs::write(&table, bytes).unwrap();
    assert_eq!(job_state(&dir, job), JobState::Damaged { good: 1, stages: 2 });
    // A truncated config.json is damage too, not "another config under this id".
    let other = &sweep.jobs[2];
    let other_dir = job_dir(&runs, &sweep, other);
    let config = fs::read(other_dir.join("config.json")).unwrap();
    fs::write(other_dir.join("config.json"), &config[..config.len() / 2]).unwrap();
    assert_eq!(
        job_state(&other_dir, other),
        JobState::Damaged { good: 2, stages: 2 }
    );
    let status = obslearn(&[
        "status",
        "sweeps/smoke.yaml",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&status.stdout).contains("2 damaged"));
    run_smoke(&runs);
    assert_eq!(job_state(&dir, job), JobState::Done);
    assert_eq!(job_state(&other_dir, other), JobState::Done);
    assert_eq!(
        sorted_episodes(collect(&sweep, &runs).unwrap().episodes),
        expected
    );
    let _ = fs::remove_dir_all(runs);
}

/// The pid of a `run-job` process writing under `runs`, found in /proc.
fn run_job_pid(runs: &Path) -> Option<i32> {
    let runs = runs.to_str().unwrap();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|entry| {
        let pid: i32 = entry.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
        let words: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        let has = |w: &str| words.contains(&w.as_bytes());
        (has("run-job") && has(runs)).then_some(pid)
    })
}

/// A job killed by a signal is marked failed with the signal's name, and the sweep's hint
/// names the runs folder it was given.
#[test]
#[cfg(target_os = "linux")]
fn a_killed_job_is_named_by_its_signal() {
    let runs = scratch("signal");
    let launcher = start_smoke(Path::new(env!("CARGO_BIN_EXE_obslearn")), &runs);
    let deadline = Instant::now() + Duration::from_secs(120);
    let pid = loop {
        if let Some(pid) = run_job_pid(&runs) {
            break pid;
        }
        assert!(Instant::now() < deadline, "no job started");
        std::thread::sleep(Duration::from_millis(5));
    };
    // SAFETY: sends a signal to a process this test's launcher started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
    let out = launcher.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stdout.contains("killed by signal 9 (SIGKILL)"), "{stdout}");
    assert!(
        stderr.contains(&format!("--runs-dir {}", runs.display())),
        "{stderr}"
    );
    let failed: Vec<String> = std::fs::read_dir(runs.join("smoke"))
        .unwrap()
        .flatten()
        .filter_map(|job| std::fs::read_to_string(job.path().join("FAILED")).ok())
        .collect();
    assert!(failed.len() == 1 && failed[0].contains("SIGKILL"), "{failed:?}");
}

/// The Slurm script survives awkward paths: `bash -n` accepts it and the runs folder is one word.
#[test]
fn slurm_script_quotes_awkward_paths() {
    let dir = scratch("slurm runs");
    let runs = dir.join("it's here");
    let out = obslearn(&[
        "sweep",
        "sweeps/smoke.yaml",
        "--launcher",
        "slurm",
        "--dry-run",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let script = runs.parent().unwrap().join("script.sh");
    std::fs::write(&script, &out.stdout).unwrap();
    let check = Command::new("bash").arg("-n").arg(&script).output().unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("--output=\"{}/smoke/slurm/%A_%a.out\"", runs.display())),
        "{text}"
    );
    assert!(text.contains("#SBATCH --signal=B:USR1@120"), "{text}");
}

/// `--set` overrides every job after its profile and axes, changes the ids, reaches the jobs a
/// launcher starts, and is refused with the nearest key when the key is wrong.
#[test]
fn overrides_on_the_command_line() {
    let runs = scratch("overrides");
    let runs_dir = runs.to_str().unwrap();
    let set = ["--set", "curriculum.0.steps=1e3", "--set", "learner.beta=0.05"];
    let plain = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let sets = vec![
        "curriculum.0.steps=1e3".to_owned(),
        "learner.beta=0.05".to_owned(),
    ];
    let changed = obslearn::sweep::load_sweep_with(&repo().join("sweeps/smoke.yaml"), None, &sets).unwrap();
    for (a, b) in plain.jobs.iter().zip(&changed.jobs) {
        assert_ne!(a.id, b.id);
        assert_eq!(b.config.curriculum[0].steps, 1000);
        assert_eq!(b.config.learner.beta, 0.05);
    }
    let run = obslearn(&[&["sweep", "sweeps/smoke.yaml", "--runs-dir", runs_dir][..], &set].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // The jobs ran with the overrides: their own configs hold them, and only `status` with the
    // same `--set` finds them done.
    let with = obslearn(&[&["status", "sweeps/smoke.yaml", "--runs-dir", runs_dir][..], &set].concat());
    let without = obslearn(&["status", "sweeps/smoke.yaml", "--runs-dir", runs_dir]);
    assert!(String::from_utf8_lossy(&with.stdout).contains("4 done"));
    assert!(String::from_utf8_lossy(&without.stdout).contains("4 pending"));
    // ... and warns of their folders, which the sweep without them does not expand to.
    assert!(String::from_utf8_lossy(&without.stdout).contains("4 job folders"));
    // Each says what comes next, with the same selection.
    let next = String::from_utf8_lossy(&run.stdout);
    assert!(
        next.contains(&format!(
            "tables:  obslearn collect sweeps/smoke.yaml --set curriculum.0.steps=1e3 --set learner.beta=0.05 --runs-dir {runs_dir}"
        )),
        "{next}"
    );
    assert!(String::from_utf8_lossy(&with.stdout).contains("tables:  obslearn collect"));
    assert!(
        String::from_utf8_lossy(&without.stdout)
            .contains("4 of 4 jobs not done; `obslearn sweep sweeps/smoke.yaml"),
        "{}",
        String::from_utf8_lossy(&without.stdout)
    );
    assert!(!String::from_utf8_lossy(&with.stdout).contains("job folders"));
    let printed = obslearn(
        &[
            &["run-job", "sweeps/smoke.yaml", "--index", "0", "--print-config"][..],
            &set,
        ]
        .concat(),
    );
    let text = String::from_utf8_lossy(&printed.stdout);
    assert!(
        text.contains("steps: 1000") && text.contains("beta: 0.05"),
        "{text}"
    );
    // A typo names the nearest key, also among those left out of configs at their default.
    for (typo, meant) in [("learner.bta=1", "beta"), ("teacher.evry=2", "every")] {
        let out = obslearn(&["sweep", "sweeps/smoke.yaml", "--dry-run", "--set", typo]);
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && e.contains(&format!("did you mean `{meant}`")),
            "{e}"
        );
    }
    let infinite = obslearn(&[
        "sweep",
        "sweeps/smoke.yaml",
        "--dry-run",
        "--set",
        "curriculum.0.step_limit=.inf",
    ]);
    let e = String::from_utf8_lossy(&infinite.stderr);
    assert!(
        !infinite.status.success() && e.contains("not a finite number"),
        "{e}"
    );
    // Jobs run with overrides are not the sweep file's: they are not published as its results.
    let publish = obslearn(
        &[
            &[
                "collect",
                "sweeps/smoke.yaml",
                "--runs-dir",
                runs_dir,
                "--publish",
            ][..],
            &set,
        ]
        .concat(),
    );
    let e = String::from_utf8_lossy(&publish.stderr);
    assert!(!publish.status.success() && e.contains("not publishing"), "{e}");
}

/// `collect` on a sweep with jobs not done fails after writing the runs tables, and publishes
/// nothing, unless told `--allow-incomplete`.
#[test]
fn collect_refuses_an_incomplete_sweep() {
    let runs = scratch("incomplete");
    let (runs_dir, results) = (runs.to_str().unwrap(), runs.join("results"));
    let one = obslearn(&[
        "run-job",
        "sweeps/smoke.yaml",
        "--index",
        "0",
        "--runs-dir",
        runs_dir,
    ]);
    assert!(one.status.success(), "{}", String::from_utf8_lossy(&one.stderr));
    // What produced it: the build, the lock, the machine and the command line.
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let manifest: serde_json::Value = serde_json::from_slice(
        &fs::read(job_dir(&runs, &sweep, &sweep.jobs[0]).join("manifest.json")).unwrap(),
    )
    .unwrap();
    for key in [
        "commit",
        "dirty",
        "diff_hash",
        "cargo_lock",
        "numerics_version",
        "gemm_kernels",
        "cpu",
        "threads",
    ] {
        assert!(!manifest[key].is_null(), "{key}: {manifest}");
    }
    assert!(
        manifest["command_line"]
            .as_str()
            .unwrap()
            .contains("run-job sweeps/smoke.yaml --index 0")
    );
    let publish = ["--publish", "--results-dir", results.to_str().unwrap()];
    let refused = obslearn(
        &[
            &["collect", "sweeps/smoke.yaml", "--runs-dir", runs_dir][..],
            &publish,
        ]
        .concat(),
    );
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && e.contains("3 of 4 jobs") && e.contains("nothing was published"),
        "{e}"
    );
    assert!(runs.join("smoke/default.curves.parquet").exists() && !results.exists());
    let allowed = obslearn(
        &[
            &[
                "collect",
                "sweeps/smoke.yaml",
                "--runs-dir",
                runs_dir,
                "--allow-incomplete",
            ][..],
            &publish,
        ]
        .concat(),
    );
    assert!(
        allowed.status.success(),
        "{}",
        String::from_utf8_lossy(&allowed.stderr)
    );
    assert!(results.exists());
}

/// SIGTERM (or SIGUSR1, as Slurm sends before a time limit) stops a job at its next update with
/// a resume point there, between evaluations; run again, it finishes with the tables of a run
/// never stopped.
#[test]
#[cfg(unix)]
fn a_signalled_job_saves_where_it_is_and_resumes_there() {
    let set = [
        "--set",
        "curriculum.0.steps=60000",
        "--set",
        "evaluation.every=30000",
    ];
    let sweep = obslearn::sweep::load_sweep_with(
        &repo().join("sweeps/smoke.yaml"),
        None,
        &set.iter()
            .skip(1)
            .step_by(2)
            .map(|s| s.to_string())
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let job = |runs: &Path| {
        let mut args = vec!["run-job", "sweeps/smoke.yaml", "--index", "0", "--runs-dir"];
        args.push(runs.to_str().unwrap());
        args.extend(set);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let reference = scratch("signal-reference");
    assert!(
        obslearn(&job(&reference).iter().map(String::as_str).collect::<Vec<_>>())
            .status
            .success()
    );

    let tables = |runs: &Path| {
        let mut frames = Vec::new();
        for name in ["episodes", "evaluations"] {
            for stage in 0..2 {
                frames.push(
                    read_parquet(
                        &job_dir(runs, &sweep, &sweep.jobs[0]).join(format!("stage-{stage}/{name}.parquet")),
                    )
                    .unwrap(),
                );
            }
        }
        frames
    };
    for tamper in [false, true] {
        let runs = scratch(&format!("signalled-{tamper}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_obslearn"))
            .args(job(&runs))
            .arg("--progress-json")
            .current_dir(repo())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Signal once the job is well into its first stage, past its first evaluation.
        // The reader stays open until the job ends: a closed pipe would stop the job by itself.
        let mut progress = std::io::BufRead::lines(std::io::BufReader::new(child.stdout.take().unwrap()));
        for line in progress.by_ref().map_while(Result::ok) {
            let p: serde_json::Value = serde_json::from_str(&line).unwrap();
            if p["step"].as_u64().unwrap() > 40000 {
                break;
            }
        }
        // SAFETY: a signal to the child this test started.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains("saved a resume point at step"),
            "{stderr}"
        );
        let dir = job_dir(&runs, &sweep, &sweep.jobs[0]);
        let point: serde_json::Value =
            serde_json::from_slice(&fs::read(dir.join("resume/stage.json")).unwrap()).unwrap();
        let step = point["stage_step"].as_u64().unwrap();
        assert!(
            step > 40000 && !step.is_multiple_of(30000),
            "a resume point between evaluations: {point}"
        );

        if tamper {
            // One byte changed in the resume point's episodes: the point is refused, naming the
            // file, and the stage restarts (the same results, only later).
            let file = dir.join("resume/episodes.parquet");
            let mut bytes = fs::read(&file).unwrap();
            let middle = bytes.len() / 2;
            bytes[middle] ^= 1;
            fs::write(&file, bytes).unwrap();
        }
        let rerun = obslearn(&job(&runs).iter().map(String::as_str).collect::<Vec<_>>());
        assert!(rerun.status.success());
        let said = String::from_utf8_lossy(&rerun.stderr);
        assert_eq!(
            said.contains("episodes.parquet changed since it was written"),
            tamper,
            "{said}"
        );
        // Untouched, the point is used: the job resumes where it stopped, not from the start.
        assert_eq!(
            said.contains(&format!("resuming stage 0 at step {step}")),
            !tamper,
            "{said}"
        );
        assert!(
            tables(&runs)
                .iter()
                .zip(tables(&reference))
                .all(|(a, b)| a.equals(&b))
        );
    }
}

/// Two `collect` of one sweep at once both succeed: each writes through a temporary file of its
/// own, renamed over the table.
#[test]
fn two_collects_at_once_both_succeed() {
    let runs = scratch("two-collects");
    run_smoke(&runs);
    let exe = env!("CARGO_BIN_EXE_obslearn");
    for _ in 0..10 {
        let start = || {
            Command::new(exe)
                .args([
                    "collect",
                    "sweeps/smoke.yaml",
                    "--runs-dir",
                    runs.to_str().unwrap(),
                ])
                .current_dir(repo())
                .output()
        };
        let (a, b) = std::thread::scope(|s| {
            let a = s.spawn(start);
            let b = s.spawn(start);
            (a.join().unwrap().unwrap(), b.join().unwrap().unwrap())
        });
        for out in [a, b] {
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        }
    }
    let leftovers: Vec<_> = fs::read_dir(runs.join("smoke"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// A job that cannot start (here its folder is a file) fails alone, named with its path; the
/// launcher goes on with the others.
#[test]
fn one_job_that_cannot_start_does_not_stop_the_others() {
    let runs = scratch("cannot-start");
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let blocked = job_dir(&runs, &sweep, &sweep.jobs[1]);
    fs::create_dir_all(blocked.parent().unwrap()).unwrap();
    fs::write(&blocked, "not a folder").unwrap();
    let out = obslearn(&smoke_args(&runs));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(
        stdout.contains("3 done") && stdout.contains(&blocked.display().to_string()),
        "{stdout}"
    );
    for job in [0, 2, 3] {
        assert_eq!(
            job_state(&job_dir(&runs, &sweep, &sweep.jobs[job]), &sweep.jobs[job]),
            JobState::Done
        );
    }
}

/// Two launchers on one sweep share its jobs: each leaves to the other the jobs it finds being
/// run, nothing is marked failed, and both end well.
#[test]
fn two_launchers_on_one_sweep_share_the_jobs() {
    let runs = scratch("two-launchers");
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let exe = Path::new(env!("CARGO_BIN_EXE_obslearn"));
    let first = start_smoke(exe, &runs);
    let deadline = Instant::now() + Duration::from_secs(120);
    let running = |job: usize| obslearn::sweep::job::is_running(&job_dir(&runs, &sweep, &sweep.jobs[job]));
    while !(running(0) && running(1)) {
        assert!(
            Instant::now() < deadline,
            "the first launcher's jobs did not start"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let second = start_smoke(exe, &runs).wait_with_output().unwrap();
    let first = first.wait_with_output().unwrap();
    for out in [&first, &second] {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    assert!(String::from_utf8_lossy(&second.stderr).contains("being run by another process"));
    for job in &sweep.jobs {
        let dir = job_dir(&runs, &sweep, job);
        assert_eq!(job_state(&dir, job), JobState::Done);
        assert!(!dir.join("FAILED").exists());
    }
}

/// `obslearn train FILE` runs an experiment file as one job, the flags and `--set` overriding
/// its keys; run again, it is done; the quick look's flags refuse what needs a file; `diff`
/// names what differs between two such jobs.
#[test]
fn train_runs_an_experiment_file_as_one_job() {
    let runs = scratch("train-file");
    let runs_dir = runs.to_str().unwrap();
    let args = [
        "train",
        "experiments/global_view.yaml",
        "--channels",
        "LAT",
        "--steps",
        "2e3",
        "--set",
        "evaluation.every=1e3",
        "--set",
        "evaluation.episodes=5",
        "--set",
        "recorded_episodes=0",
        "--set",
        "seed=3",
        "--runs-dir",
        runs_dir,
    ];
    let printed = obslearn(&[&args[..], &["--print-config"]].concat());
    let text = String::from_utf8_lossy(&printed.stdout);
    assert!(
        printed.status.success()
            && text.contains("channels: LAT")
            && text.contains("steps: 2000")
            && text.contains("seed: 3"),
        "{text}{}",
        String::from_utf8_lossy(&printed.stderr)
    );
    assert!(
        !runs.join("train-global_view").exists(),
        "--print-config trains nothing"
    );
    let run = obslearn(&args);
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        out.contains("teacher shown") && out.contains("teacher hidden"),
        "{out}"
    );
    let sweep = obslearn::sweep::load_experiment_job(
        &repo().join("experiments/global_view.yaml"),
        &[
            "channels=LAT".to_owned(),
            "steps=2000".to_owned(),
            "evaluation.every=1000".to_owned(),
            "evaluation.episodes=5".to_owned(),
            "recorded_episodes=0".to_owned(),
        ],
        Some(3),
    )
    .unwrap();
    let job = &sweep.jobs[0];
    let dir = job_dir(&runs, &sweep, job);
    assert_eq!(job_state(&dir, job), JobState::Done, "{}", dir.display());
    let evaluations = read_parquet(&dir.join("stage-0/evaluations.parquet")).unwrap();
    assert_eq!(
        evaluations.height(),
        2 * 2,
        "at 1000 steps and at the end, shown and hidden"
    );
    let again = obslearn(&args);
    assert!(String::from_utf8_lossy(&again.stdout).contains("already done"));

    // The training curves, as rerun reads them: a point every 1/500 of the steps (4 here), and
    // the two evaluations, teacher shown and hidden.
    let curves: Vec<_> = fs::read_dir(dir.join("training"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(curves.len(), 1, "one run, one file: {curves:?}");
    let rows = obslearn::recording::read_recording(&curves[0]).unwrap();
    let count = |entity: &str| {
        rows.iter()
            .filter(|(name, _)| name.starts_with(entity))
            .map(|(_, n)| *n)
            .sum::<usize>()
    };
    let points = count("/training/steps_to_goal/");
    assert!(
        (2000 / 80 - 1..=2000 / 4).contains(&points),
        "{points} points: {rows:?}"
    );
    assert_eq!(count("/training/entropy/"), points, "{rows:?}");
    assert_eq!(count("/evaluation/steps_to_goal_teacher_hidden/"), 2, "{rows:?}");
    // ... and the layout they open on: a plot per metric (7 of training, 4 of evaluations).
    let views = rows
        .keys()
        .filter(|k| k.starts_with("/view/") && k.matches('/').count() == 2)
        .count();
    assert_eq!(views, 11, "{rows:?}");
    // A viewer that is not there does not stop a job.
    let connected = obslearn(
        &[
            &args[..args.len() - 2],
            &[
                "--runs-dir",
                runs_dir,
                "--set",
                "seed=4",
                "--connect",
                "rerun+http://127.0.0.1:9/proxy",
            ],
        ]
        .concat(),
    );
    let e = String::from_utf8_lossy(&connected.stderr);
    assert!(
        connected.status.success() && e.contains("no viewer listens at"),
        "{e}"
    );

    // `diff` of this job and one with another channel set names that key alone.
    let other = [&args[..2], &["--channels", "LA"], &args[4..]].concat();
    assert!(obslearn(&other).status.success());
    assert_eq!(
        fs::read_dir(runs.join("train-global_view"))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().is_dir())
            .count(),
        3,
        "seeds 3 and 4 of LAT, seed 3 of LA"
    );
    let la = fs::read_dir(runs.join("train-global_view"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .find(|p| {
            fs::read_to_string(p.join("config.json"))
                .unwrap()
                .contains("\"channels\": \"LA\"")
        })
        .unwrap();
    let folders = [
        dir.to_string_lossy().into_owned(),
        la.to_string_lossy().into_owned(),
    ];
    let diff = obslearn(&["diff", &folders[0], &folders[1]]);
    let text = String::from_utf8_lossy(&diff.stdout);
    let keys: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("config keys that differ"))
        .skip(2)
        .take_while(|l| !l.is_empty())
        .collect();
    assert!(
        diff.status.success() && keys.len() == 1 && keys[0].trim_start().starts_with("channels"),
        "{text}"
    );
    assert!(
        text.contains("teacher shown") && text.contains("steps,"),
        "{text}"
    );
    let same = obslearn(&["diff", &folders[0], &folders[0]]);
    assert!(String::from_utf8_lossy(&same.stdout).contains("the configs are the same"));
    let missing = obslearn(&["diff", &folders[0], "no/such/folder"]);
    assert!(!missing.status.success());

    let no_file = obslearn(&["train", "--set", "learner.beta=0.1"]);
    let e = String::from_utf8_lossy(&no_file.stderr);
    assert!(
        !no_file.status.success() && e.contains("--set works on an experiment file"),
        "{e}"
    );
    let save = obslearn(&["train", "experiments/global_view.yaml", "--save", runs_dir]);
    let e = String::from_utf8_lossy(&save.stderr);
    assert!(!save.status.success() && e.contains("--save"), "{e}");
    let typo = obslearn(&["train", "experiments/global_view.yaml", "--set", "learner.bta=1"]);
    let e = String::from_utf8_lossy(&typo.stderr);
    assert!(!typo.status.success() && e.contains("did you mean `beta`"), "{e}");
}

/// A sweep run in pieces on two machines (`--seeds`), each piece published into the same
/// shipped results: the rows add up to the whole sweep's, the manifest lists both pieces, and
/// publishing a piece again replaces it instead of counting it twice.
#[test]
fn pieces_of_a_sweep_published_from_two_machines_add_up() {
    let root = scratch("pieces");
    let results = root.join("results");
    let results = results.to_str().unwrap();
    let stranger = obslearn(&["sweep", "sweeps/smoke.yaml", "--seeds", "1,9", "--dry-run"]);
    let e = String::from_utf8_lossy(&stranger.stderr);
    assert!(
        !stranger.status.success() && e.contains("9 is not a seed") && e.contains("1, 2"),
        "{e}"
    );
    let mut evaluation_rows = 0;
    for (machine, seed) in [("a", "1"), ("b", "2")] {
        let runs = root.join(machine);
        let runs = runs.to_str().unwrap();
        let piece = ["sweeps/smoke.yaml", "--seeds", seed, "--runs-dir", runs];
        let run = obslearn(&[&["sweep"][..], &piece].concat());
        let out = String::from_utf8_lossy(&run.stdout);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        assert!(out.contains("2 done"), "{out}");
        let publish =
            obslearn(&[&["collect"][..], &piece, &["--publish", "--results-dir", results]].concat());
        assert!(
            publish.status.success(),
            "{}",
            String::from_utf8_lossy(&publish.stderr)
        );
        let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
        let mut piece_sweep = sweep.clone();
        piece_sweep.retain_seeds(&[seed.parse().unwrap()]).unwrap();
        evaluation_rows += collect(&piece_sweep, Path::new(runs))
            .unwrap()
            .evaluations
            .height();
    }
    let manifest = |root: &Path| -> serde_json::Value {
        serde_json::from_slice(&fs::read(root.join("results/default/smoke.manifest.json")).unwrap()).unwrap()
    };
    let joined = manifest(&root);
    assert_eq!(
        (joined["jobs"].as_u64(), joined["jobs_done"].as_u64()),
        (Some(4), Some(4)),
        "{joined}"
    );
    let pieces = joined["pieces"].as_array().expect("two pieces");
    assert_eq!(pieces.len(), 2);
    let walls: Vec<u64> = pieces
        .iter()
        .map(|p| p["wall_seconds"].as_u64().unwrap())
        .collect();
    assert_eq!(joined["wall_seconds"].as_u64(), Some(walls.iter().sum()));
    let shipped = read_parquet(&root.join("results/default/smoke.evaluations.parquet")).unwrap();
    assert_eq!(shipped.height(), evaluation_rows);
    // The shipped tables are in the sweep's job order, whichever piece came first.
    let sweep = load_sweep(&repo().join("sweeps/smoke.yaml"), None).unwrap();
    let column = shipped.column("job_id").unwrap().str().unwrap().clone();
    let ids: Vec<String> = (0..column.len())
        .filter_map(|i| column.get(i))
        .fold(Vec::new(), |mut v, id| {
            if v.last().is_none_or(|last: &String| last != id) {
                v.push(id.to_owned());
            }
            v
        });
    assert_eq!(ids, sweep.jobs.iter().map(|j| j.id.clone()).collect::<Vec<_>>());
    // `collect --publish` of `runs` (with `extra` flags) into the shared results, which succeeds.
    let publish = |runs: &Path, extra: &[&str]| {
        let runs = runs.to_str().unwrap();
        let base = [
            "collect",
            "sweeps/smoke.yaml",
            "--runs-dir",
            runs,
            "--publish",
            "--results-dir",
            results,
        ];
        let out = obslearn(&[&base[..], extra].concat());
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    };
    // Piece b published again: still two pieces, the same rows.
    let b = root.join("b");
    publish(&b, &["--seeds", "2"]);
    assert_eq!(manifest(&root)["pieces"].as_array().map(Vec::len), Some(2));
    let reread = read_parquet(&root.join("results/default/smoke.evaluations.parquet")).unwrap();
    assert!(reread.equals(&shipped));
    // A piece with nothing done yet (another machine's, just started) changes nothing.
    publish(&root.join("c"), &["--seeds", "1", "--allow-incomplete"]);
    assert_eq!(manifest(&root)["pieces"].as_array().map(Vec::len), Some(2));
    assert_eq!(manifest(&root)["jobs_done"].as_u64(), Some(4));
    // Machine a runs seed 2 too and publishes every job: one piece, afresh. Then b's seed 2
    // again: a's piece keeps its seed-1 jobs, its time now unknown (it was measured over all
    // four), so the joined wall time is unknown too, and nothing counts twice.
    let a = root.join("a");
    assert!(
        obslearn(&["sweep", "sweeps/smoke.yaml", "--runs-dir", a.to_str().unwrap()])
            .status
            .success()
    );
    publish(&a, &[]);
    assert!(manifest(&root)["pieces"].is_null(), "{}", manifest(&root));
    publish(&b, &["--seeds", "2"]);
    let joined = manifest(&root);
    let pieces = joined["pieces"].as_array().expect("two pieces");
    assert_eq!(pieces.len(), 2);
    assert_eq!(pieces[0]["job_ids"].as_array().map(Vec::len), Some(2));
    assert!(
        pieces[0]["wall_seconds"].is_null() && joined["wall_seconds"].is_null(),
        "{joined}"
    );
    assert_eq!(joined["jobs_done"].as_u64(), Some(4));
    let rows = read_parquet(&root.join("results/default/smoke.evaluations.parquet")).unwrap();
    assert_eq!(rows.height(), evaluation_rows);
}

/// A sweep file that gains an axis after its jobs ran (a study growing a new dimension) keeps
/// those jobs: the same configs have the same ids, and `collect` labels their tables as the
/// file now does.
#[test]
fn an_axis_added_after_the_jobs_ran_relabels_them() {
    let dir = scratch("axis-added");
    let runs = dir.join("runs");
    let file = dir.join("growing.yaml");
    let experiment = repo().join("experiments/smoke.yaml");
    let experiment = experiment.to_str().unwrap();
    fs::write(
        &file,
        format!("experiment: {experiment}\naxes:\n  channels: [LA]\nseeds: [1]\n"),
    )
    .unwrap();
    let before = load_sweep(&file, None).unwrap();
    let file_arg = file.to_str().unwrap();
    let runs_arg = runs.to_str().unwrap();
    let out = obslearn(&["sweep", file_arg, "--runs-dir", runs_arg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The new axis's one value sets t_max to what the experiment has: the config is unchanged.
    fs::write(
        &file,
        format!(
            "experiment: {experiment}\naxes:\n  setting:\n    - label: smoke_t_max\n      set: {{ learner.t_max: 10 }}\n  channels: [LA]\nseeds: [1]\n"
        ),
    )
    .unwrap();
    let after = load_sweep(&file, None).unwrap();
    assert_eq!(after.jobs[0].id, before.jobs[0].id);
    let out = obslearn(&["collect", file_arg, "--runs-dir", runs_arg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let collected = collect(&after, &runs).unwrap();
    for table in [&collected.episodes, &collected.evaluations] {
        let setting = table.column("setting").unwrap().str().unwrap();
        assert!(table.height() > 0 && (0..setting.len()).all(|i| setting.get(i) == Some("smoke_t_max")));
    }
}

/// `teacher.every` and `teacher.at_goal` are left out of configs at their defaults (so no
/// paper job id moved), yet `--set` and an axis's `set` reach them, and they change the ids
/// (their typos: `overrides_on_the_command_line`).
#[test]
fn keys_left_out_at_their_default_can_be_set() {
    let ids = |set: &[&str]| {
        let out = obslearn(&[&["sweep", "sweeps/smoke.yaml", "--dry-run"], set].concat());
        assert!(
            out.status.success(),
            "{set:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let plain = ids(&[]);
    for set in ["teacher.every=2", "teacher.at_goal=vanish"] {
        assert_ne!(ids(&["--set", set]), plain, "{set} changed no job id");
    }
}
