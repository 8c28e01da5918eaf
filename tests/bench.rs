//! `obslearn bench train --side-by-side`: the handshake that starts obslearn's and the
//! baseline's timed parts together, the table it prints, and a baseline that fails. The
//! baseline is a shell script speaking the baseline's protocol (the tests never need torch).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{obslearn, scratch};

/// An executable script in `dir` that stands in for `python -c SCRIPT ARGS...`.
fn fake_python(dir: &Path, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("python");
    std::fs::write(&path, format!("#!/bin/sh\n{body}")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

/// The baseline's side of a round: reads its row from `--shape=NAME:...` and `--memory=M`,
/// says it is ready, waits for the go line, then reports 1,000 steps/s in its odd-numbered
/// runs and 2,000 in its even ones (a count kept beside the script), so that the median of
/// the rounds' ratios and the ratio of the median rates differ.
const ALTERNATING_BASELINE: &str = r#"for a in "$@"; do
  case "$a" in
    --shape=*) s=${a#--shape=}; world=${s%%:*} ;;
    --memory=*) memory=${a#--memory=} ;;
  esac
done
count="$(dirname "$0")/count"
n=$(( $(cat "$count" 2>/dev/null || echo 0) + 1 ))
echo $n > "$count"
echo ready
read go
echo "{\"world\": \"$world\", \"memory\": $memory, \"steps_per_second\": $(( 1000 * (2 - n % 2) ))}"
"#;

/// `obslearn bench train --vs-pytorch --side-by-side` with `python` as the baseline's Python,
/// 2 rounds of 0.3 s per row and `extra` flags, failing the test instead of hanging if it has
/// not finished in two minutes.
fn side_by_side_with(python: &str, extra: &[&str]) -> Output {
    let args = [
        &[
            "bench",
            "train",
            "--vs-pytorch",
            "--side-by-side",
            "--python",
            python,
            "--runs",
            "2",
            "--seconds",
            "0.3",
        ],
        extra,
    ]
    .concat();
    let mut child = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(120) {
            child.kill().unwrap();
            panic!("`obslearn {}` hung", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn side_by_side_times_both_sides_and_prints_their_ratio() {
    let dir = scratch("side-by-side");
    let python = fake_python(&dir, ALTERNATING_BASELINE);
    let python = python.to_str().unwrap();
    let out = side_by_side_with(python, &[]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<Vec<&str>> = stdout
        .lines()
        .map(|line| line.split_whitespace().collect::<Vec<_>>())
        .filter(|fields| fields.len() == 6 && fields[1].parse::<usize>().is_ok())
        .collect();
    let named: Vec<(&str, &str)> = rows.iter().map(|r| (r[0], r[1])).collect();
    assert_eq!(
        named,
        [
            ("global-l1", "0"),
            ("global-l1", "32"),
            ("local", "0"),
            ("local", "32")
        ],
        "{stdout}"
    );
    for row in &rows {
        let ours: f64 = row[2].parse().unwrap();
        let ratio: f64 = row[4].trim_end_matches('x').parse().unwrap();
        let (low, high) = row[5].trim_end_matches('x').split_once('-').unwrap();
        let (low, high): (f64, f64) = (low.parse().unwrap(), high.parse().unwrap());
        // Each row's two rounds met the baseline at 1,000 and at 2,000 steps/s: its median
        // rate is 1,500, and the ratio is the median (with two, the mean) of the two rounds'
        // ratios, which the range shows, not obslearn's median rate over 1,500.
        assert!(ours > 100.0 && row[3] == "1500", "{stdout}");
        assert!((ratio - (low + high) / 2.0).abs() <= 0.011, "{stdout}");
        assert!((ratio - ours / 1500.0).abs() > 0.02, "{stdout}");
    }
}

#[test]
fn side_by_side_stops_when_the_baseline_cannot_start() {
    let dir = scratch("side-by-side-fails");
    let python = fake_python(&dir, "echo \"No module named 'torch'\" >&2\nexit 3\n");
    let python = python.to_str().unwrap();
    let out = side_by_side_with(python, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() == Some(1)
            && stderr.contains("No module named 'torch'")
            && stderr.contains("stopped before it was ready")
            && stderr.contains(python),
        "{stderr}"
    );
    // The flags it needs and those it replaces are named.
    for (args, named) in [
        (
            &["bench", "train", "--side-by-side"][..],
            "required arguments were not provided",
        ),
        (&["bench", "train", "--seconds", "2"], "--side-by-side"),
        (&["bench", "train", "--side-timeout", "2"], "--side-by-side"),
        (
            &["bench", "train", "--vs-pytorch", "--side-by-side", "--json"],
            "--json",
        ),
        (
            &["bench", "train", "--vs-pytorch", "--side-by-side", "--jobs", "2"],
            "--jobs",
        ),
        (
            &[
                "bench",
                "train",
                "--vs-pytorch",
                "--side-by-side",
                "--seconds",
                "0",
            ],
            "--seconds",
        ),
    ] {
        let out = obslearn(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(named),
            "{args:?}: {stderr}"
        );
    }
}

/// A side that hangs is stopped after `--side-timeout`, and the benchmark fails naming it:
/// one that never says it is ready (it waits for its input, which comes only after `ready`),
/// and one that never reports once the round has begun.
#[test]
fn side_by_side_stops_a_side_that_hangs() {
    let dir = scratch("side-by-side-hangs");
    for (body, waited_for) in [
        ("exec cat\n", "did not say it was ready within --side-timeout 3s"),
        (
            "echo ready\nread go\nexec cat\n",
            "did not finish (print its row and exit) within --seconds 0.3 + --side-timeout 3s",
        ),
    ] {
        let python = fake_python(&dir, body);
        let python = python.to_str().unwrap();
        let start = Instant::now();
        let out = side_by_side_with(python, &["--side-timeout", "3"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.code() == Some(1) && stderr.contains(&format!("`{python}` {waited_for}")),
            "{stderr}"
        );
        // It waited the time allowed, and not much longer (obslearn's side is ready in well
        // under a second).
        let waited = start.elapsed();
        assert!(
            (Duration::from_secs(3)..Duration::from_secs(30)).contains(&waited),
            "{waited:?}"
        );
    }
}
