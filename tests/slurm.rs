//! The smoke sweep as a Slurm job array, against a real Slurm (`.ci/slurm-test.sh` sets one up).
//! Ignored by a plain `cargo test`: it needs the daemons.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use obslearn::sweep::collect::collect;
use obslearn::sweep::load_sweep;
use polars::prelude::*;

mod common;
use common::{obslearn, repo, scratch};

#[test]
#[ignore = "needs a running Slurm; run through .ci/slurm-test.sh"]
fn slurm_array_matches_a_local_run() {
    assert!(
        std::env::var("OBSLEARN_SLURM").is_ok(),
        "run through .ci/slurm-test.sh"
    );
    let root = scratch("slurm");
    let (local, cluster): (PathBuf, PathBuf) = (root.join("local"), root.join("cluster"));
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
    let stdout = String::from_utf8_lossy(&out.stdout);
    let id = stdout
        .split("array job ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect("a job id")
        .to_owned();
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let q = Command::new("squeue").args(["-h", "-j", &id]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(Instant::now() < deadline, "the array did not finish in time");
        std::thread::sleep(Duration::from_secs(1));
    }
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
