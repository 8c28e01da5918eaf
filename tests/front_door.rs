//! What a new user meets first: the README's and docs' links and commands, and the defaults
//! of `report` and `verify` on a fresh clone (the shipped paper results, never overwritten
//! by another profile's figures).

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use obslearn::cli::Cli;

mod common;
use common::repo;

/// README.md, the docs and the results pages.
fn pages() -> Vec<PathBuf> {
    let mut pages = vec![repo().join("README.md")];
    for dir in ["docs", "reports", "reports/quick"] {
        let mut found: Vec<PathBuf> = std::fs::read_dir(repo().join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "md"))
            .collect();
        found.sort();
        pages.extend(found);
    }
    pages
}

/// The targets of a page's markdown links and images, `[text](target)`.
fn link_targets(text: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        if let Some(end) = rest.find(')') {
            targets.push(rest[..end].trim().to_owned());
        }
    }
    targets
}

/// GitHub's anchor of a heading: lower case, spaces to dashes, other punctuation dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(page: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(page).unwrap();
    let mut in_code = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.starts_with("```") {
            in_code = !in_code;
        } else if !in_code && line.starts_with('#') {
            out.push(anchor(line.trim_start_matches('#')));
        }
    }
    out
}

#[test]
fn every_link_of_the_readme_and_docs_resolves_inside_the_repository() {
    let root = repo().canonicalize().unwrap();
    let mut checked = 0;
    let mut broken = Vec::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap();
        for target in link_targets(&text) {
            if target.starts_with("http://")
                || target.starts_with("https://")
                || target.starts_with("mailto:")
            {
                continue;
            }
            checked += 1;
            let (path, fragment) = match target.split_once('#') {
                Some((path, fragment)) => (path, Some(fragment)),
                None => (target.as_str(), None),
            };
            let file = if path.is_empty() {
                page.clone()
            } else {
                page.parent().unwrap().join(path)
            };
            match file.canonicalize() {
                Ok(file) if file.starts_with(&root) => {
                    if let Some(fragment) = fragment
                        && file.extension().is_some_and(|e| e == "md")
                        && !anchors(&file).iter().any(|a| a == fragment)
                    {
                        broken.push(format!("{}: {target} (no such heading)", page.display()));
                    }
                }
                Ok(file) => broken.push(format!(
                    "{}: {target} (outside the repository: {})",
                    page.display(),
                    file.display()
                )),
                Err(_) => broken.push(format!("{}: {target} (not found)", page.display())),
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    assert!(
        checked > 20,
        "only {checked} links found: is the link scanner broken?"
    );
}

/// The command lines of a page's fenced code blocks that run obslearn (`obslearn ...` or
/// `cargo run --release -- ...`), as arguments after the program's name.
fn commands(text: &str) -> Vec<(String, Vec<String>)> {
    let mut in_code = false;
    let mut out = Vec::new();
    let mut pending = String::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
            continue;
        }
        if !in_code {
            continue;
        }
        let line = line.trim();
        if let Some(continued) = line.strip_suffix('\\') {
            pending.push_str(continued);
            pending.push(' ');
            continue;
        }
        let whole = std::mem::take(&mut pending) + line;
        // A shell comment ends the command; a pipe or `&&` starts another.
        let code = whole.split(" #").next().unwrap_or("");
        for part in code
            .split(" | ")
            .flat_map(|p| p.split("&&"))
            .flat_map(|p| p.split(';'))
        {
            let words = shlex::split(part.trim()).unwrap_or_default();
            let at = words
                .iter()
                .position(|w| w == "obslearn")
                .map(|i| i + 1)
                .or_else(|| {
                    words
                        .windows(3)
                        .position(|w| w == ["run", "--release", "--"])
                        .map(|i| i + 3)
                });
            if let Some(at) = at
                && words.first().is_some_and(|w| w == "obslearn" || w == "cargo")
            {
                out.push((part.trim().to_owned(), words[at..].to_vec()));
            }
        }
    }
    out
}

#[test]
fn every_command_of_the_readme_and_docs_parses() {
    let mut parsed = 0;
    let mut refused = Vec::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap();
        for (line, args) in commands(&text) {
            let argv = std::iter::once("obslearn".to_owned()).chain(args);
            match Cli::try_parse_from(argv) {
                Ok(_) => parsed += 1,
                Err(e)
                    if matches!(
                        e.kind(),
                        clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion
                    ) =>
                {
                    parsed += 1
                }
                Err(e) => refused.push(format!("{}: `{line}`: {}", page.display(), e.kind())),
            }
        }
    }
    assert!(
        refused.is_empty(),
        "commands that do not parse:\n{}",
        refused.join("\n")
    );
    assert!(
        parsed > 10,
        "only {parsed} commands found: is the scanner broken?"
    );
}

#[test]
fn the_scanners_see_links_and_commands() {
    let text = "see [a](docs/a.md#b) and ![c](c.png)\n```sh\nobslearn verify --profile paper  # x\ncargo run --release -- report --figure 3 | head\nls\n```\nobslearn not-in-code\n";
    assert_eq!(link_targets(text), ["docs/a.md#b", "c.png"]);
    let found: Vec<Vec<String>> = commands(text).into_iter().map(|c| c.1).collect();
    assert_eq!(
        found,
        [
            vec!["verify", "--profile", "paper"],
            vec!["report", "--figure", "3"]
        ]
    );
    assert_eq!(anchor("What the numbers mean"), "what-the-numbers-mean");
    // A command the CLI refuses is refused, so the test above can fail.
    assert!(Cli::try_parse_from(["obslearn", "report", "--figure", "3", "--no-such-flag"]).is_err());
}

/// A copy of what `report` and `verify` read on a fresh clone (the shipped results, the sweep
/// and experiment files, the committed figures), to run them in without touching the
/// repository.
fn fresh_clone(name: &str) -> tempfile::TempDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("obslearn-{name}-"))
        .tempdir()
        .unwrap();
    for sub in ["results", "sweeps", "experiments", "reports"] {
        let status = Command::new("cp")
            .arg("-r")
            .arg(repo().join(sub))
            .arg(dir.path())
            .status()
            .unwrap();
        assert!(status.success(), "copying {sub}");
    }
    dir
}

fn obslearn_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn report_without_flags_draws_the_paper_figure_and_the_quick_one_goes_to_its_own_folder() {
    let clone = fresh_clone("defaults");
    let dir = clone.path();
    let committed = |f: &str| bytes(&repo().join("reports").join(f));
    let report = obslearn_in(dir, &["report", "--figure", "3"]);
    let stdout = String::from_utf8_lossy(&report.stdout);
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );
    assert!(
        stdout.lines().next().unwrap().contains("the paper profile"),
        "{stdout}"
    );
    // The paper's figure, redrawn from the shipped paper results: the committed files again.
    for file in ["figure-3.csv", "figure-3.svg"] {
        assert!(
            bytes(&dir.join("reports").join(file)) == committed(file),
            "{file} changed"
        );
    }
    // The quick profile draws into reports/quick/, leaving the paper's figure as it was.
    let quick = obslearn_in(dir, &["report", "--figure", "3", "--profile", "quick"]);
    assert!(
        quick.status.success(),
        "{}",
        String::from_utf8_lossy(&quick.stderr)
    );
    assert!(String::from_utf8_lossy(&quick.stdout).contains("reports/quick/figure-3.png"));
    assert!(bytes(&dir.join("reports/figure-3.csv")) == committed("figure-3.csv"));
    assert!(bytes(&dir.join("reports/quick/figure-3.csv")) != committed("figure-3.csv"));
}

#[test]
fn verify_without_flags_judges_the_paper_results_and_its_exit_status_says_how() {
    let clone = fresh_clone("verify");
    let dir = clone.path();
    let verify = obslearn_in(dir, &["verify"]);
    let stdout = String::from_utf8_lossy(&verify.stdout);
    assert!(
        stdout.lines().next().unwrap().contains("the paper profile"),
        "{stdout}"
    );
    // Every paper sweep is shipped whole, so everything is checked: 0 or 1, by the FAIL lines.
    let fails = stdout.lines().any(|l| l.starts_with("FAIL"));
    assert!(!stdout.lines().any(|l| l.starts_with("NOT RUN")), "{stdout}");
    assert_eq!(verify.status.code(), Some(if fails { 1 } else { 0 }), "{stdout}");
    // A sweep whose results are gone cannot be checked: 2.
    std::fs::remove_file(dir.join("results/paper/teacher_masking.evaluations.parquet")).unwrap();
    let missing = obslearn_in(dir, &["verify"]);
    let stdout = String::from_utf8_lossy(&missing.stdout);
    assert!(stdout.contains("NOT RUN"), "{stdout}");
    assert_eq!(missing.status.code(), Some(2), "{stdout}");
    // So can nothing from an empty runs folder.
    let empty = tempfile::tempdir().unwrap();
    let runs = obslearn_in(dir, &["verify", "--runs-dir", empty.path().to_str().unwrap()]);
    assert_eq!(
        runs.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&runs.stdout)
    );
}

/// The committed figures' tables and results pages are what `report --all` draws from the
/// shipped results now: a change to a figure, a check or the results that is not redrawn and
/// committed fails here.
#[test]
fn committed_figure_tables_and_results_pages_are_a_fresh_draw() {
    let clone = fresh_clone("fresh-draw");
    let dir = clone.path();
    for profile in ["paper", "quick"] {
        let drawn = obslearn_in(dir, &["report", "--all", "--profile", profile]);
        assert!(
            drawn.status.success(),
            "{profile}: {}",
            String::from_utf8_lossy(&drawn.stderr)
        );
        let folder = if profile == "paper" {
            "reports".to_owned()
        } else {
            format!("reports/{profile}")
        };
        let committed = repo().join(&folder);
        let mut compared = 0;
        for entry in std::fs::read_dir(dir.join(&folder)).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_str().unwrap().to_owned();
            if name.ends_with(".csv") || name == "README.md" {
                let fresh = std::fs::read_to_string(&path).unwrap();
                let shipped = std::fs::read_to_string(committed.join(&name))
                    .unwrap_or_else(|e| panic!("{folder}/{name} is drawn but not committed: {e}"));
                assert!(
                    fresh == shipped,
                    "{folder}/{name} differs from a fresh draw: run `obslearn report --all --profile {profile}` and commit"
                );
                compared += 1;
            }
        }
        assert!(compared >= 8, "{folder}: only {compared} files compared");
    }
}

/// The keys the typed configs know at one level, read from the error an unknown key gets
/// (serde lists every field, those left out of configs at their default too).
fn keys_known(error: &str) -> Vec<String> {
    let expected = error
        .rsplit_once("expected")
        .unwrap_or_else(|| panic!("no list of keys in: {error}"))
        .1;
    expected
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect()
}

/// docs/experiment-file.md has a row for every key of the experiment and sweep files, so the
/// page cannot fall behind the code: each level of the configs is probed with an unknown key.
#[test]
fn the_experiment_file_page_documents_every_key() {
    let page = std::fs::read_to_string(repo().join("docs/experiment-file.md")).unwrap();
    let documented =
        |key: &str| page.contains(&format!("| `{key}` |")) || page.contains(&format!("| `{key}."));
    let dir = tempfile::tempdir().unwrap();
    let base = "view: global\nchannels: LAT\n";
    // (where the probe goes, the prefix its level's keys are documented with)
    let experiment_levels = [
        (
            format!("{base}curriculum: [{{level: 0, steps: 100}}]\nzz_probe: 1\n"),
            "",
        ),
        (
            format!("{base}curriculum: [{{level: 0, steps: 100}}]\nteacher: {{zz_probe: 1}}\n"),
            "teacher.",
        ),
        (
            format!("{base}curriculum: [{{level: 0, steps: 100}}]\nevaluation: {{zz_probe: 1}}\n"),
            "evaluation.",
        ),
        (
            format!("{base}curriculum: [{{level: 0, steps: 100, zz_probe: 1}}]\n"),
            "",
        ),
        (
            format!("{base}curriculum: [{{level: 0, steps: 100}}]\nlearner: {{zz_probe: 1}}\n"),
            "",
        ),
        (
            format!("{base}curriculum: [{{level: 0, steps: 100}}]\nlearner: {{network: {{zz_probe: 1}}}}\n"),
            "network.",
        ),
    ];
    let (mut missing, mut probed) = (Vec::new(), 0);
    for (i, (text, prefix)) in experiment_levels.iter().enumerate() {
        let file = dir.path().join(format!("probe{i}.yaml"));
        std::fs::write(&file, text).unwrap();
        let error = format!("{:#}", obslearn::sweep::spec::load_experiment(&file).unwrap_err());
        for key in keys_known(&error) {
            probed += 1;
            if !documented(&format!("{prefix}{key}")) {
                missing.push(format!("{prefix}{key}"));
            }
        }
    }
    std::fs::write(
        dir.path().join("exp.yaml"),
        format!("{base}curriculum: [{{level: 0, steps: 100}}]\n"),
    )
    .unwrap();
    for sweep in [
        "experiment: exp.yaml\nseeds: [1]\nzz_probe: 1\n",
        "experiment: exp.yaml\nseeds: [1]\nprofiles: {p: {zz_probe: 1}}\n",
    ] {
        let file = dir.path().join("probe.yaml");
        std::fs::write(&file, sweep).unwrap();
        let error = format!("{:#}", obslearn::sweep::load_sweep(&file, None).unwrap_err());
        let keys = keys_known(&error);
        probed += keys.len();
        missing.extend(keys.into_iter().filter(|k| !documented(k)));
    }
    assert!(
        probed > 40,
        "{probed} keys probed: the errors no longer list them?"
    );
    assert!(
        missing.is_empty(),
        "docs/experiment-file.md has no row for: {missing:?}"
    );
}
