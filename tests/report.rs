//! Every figure drawn from small sweeps shaped like the paper's: files, sizes, tables.

use std::path::Path;

mod common;
use common::{obslearn, scratch};

fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", path.display());
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

fn check_svg(path: &Path, width: u32) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.contains("<svg") && text.trim_end().ends_with("</svg>"),
        "{} is an SVG",
        path.display()
    );
    assert!(
        text.contains(&format!("width=\"{width}\"")),
        "{}: width {width}",
        path.display()
    );
}

/// Rows of the CSV beside a figure, without the header.
fn table(dir: &Path, figure: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join(format!("figure-{figure}.csv"))).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

fn draw(figure: &str, sweep: &str, runs: &Path, out: &Path) {
    let run = obslearn(&[
        "sweep",
        sweep,
        "--jobs",
        "2",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    report(figure, sweep, ["--runs-dir", runs.to_str().unwrap()], out);
}

/// Draws `figure` from `sweep`'s results in `source` (`--runs-dir R` or `--results-dir S`).
fn report(figure: &str, sweep: &str, source: [&str; 2], out: &Path) {
    let mut args = vec!["report", "--figure", figure, "--sweep", sweep, "--output-dir"];
    args.push(out.to_str().unwrap());
    args.extend(source);
    let report = obslearn(&args);
    assert!(
        report.status.success(),
        "figure {figure}: {}",
        String::from_utf8_lossy(&report.stderr)
    );
}

/// Every file under `dir` with its bytes and modification time.
fn files_under(
    dir: &Path,
) -> std::collections::BTreeMap<std::path::PathBuf, (Vec<u8>, std::time::SystemTime)> {
    let mut files = std::collections::BTreeMap::new();
    let mut folders = vec![dir.to_owned()];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                folders.push(path);
            } else {
                let modified = std::fs::metadata(&path).unwrap().modified().unwrap();
                files.insert(path.clone(), (std::fs::read(&path).unwrap(), modified));
            }
        }
    }
    files
}

/// `obslearn verify` over the fixture sweeps' results in `runs`.
fn verify_fixtures(runs: &Path) -> std::process::Output {
    obslearn(&[
        "verify",
        "--sweeps-dir",
        "tests/fixtures",
        "--runs-dir",
        runs.to_str().unwrap(),
    ])
}

#[test]
fn every_figure_is_drawn_with_its_table() {
    let root = scratch("report");
    let (runs, out) = (root.join("runs"), root.join("reports"));

    let missing = obslearn(&[
        "report",
        "--figure",
        "2",
        "--sweep",
        "tests/fixtures/global_view.yaml",
        "--runs-dir",
        runs.to_str().unwrap(),
    ]);
    assert!(!missing.status.success());
    assert!(
        String::from_utf8_lossy(&missing.stderr).contains("obslearn sweep tests/fixtures/global_view.yaml"),
        "says what to run"
    );

    let one = obslearn(&["report", "--figure", "1", "--output-dir", out.to_str().unwrap()]);
    assert!(one.status.success());
    // Five levels of 240x270, and the key under them; the PNG at twice the SVG's size.
    assert_eq!(png_size(&out.join("figure-1.png")), (2 * 1200, 2 * (270 + 36)));
    // The titles above the levels are text alone: rasterised with the bundled font, they
    // leave dark pixels (a missing font would leave the strip white).
    let png = resvg::tiny_skia::Pixmap::load_png(out.join("figure-1.png")).unwrap();
    let dark = png
        .pixels()
        .iter()
        .take(png.width() as usize * 2 * 30)
        .filter(|p| p.red() < 100 && p.green() < 100 && p.blue() < 100)
        .count();
    assert!(dark > 500, "{dark} dark pixels in the title strip");
    check_svg(&out.join("figure-1.svg"), 1200);
    assert_eq!(table(&out, "1").len(), 5, "five levels");

    draw("2", "tests/fixtures/global_view.yaml", &runs, &out);
    // Panels of 640x480, then the caption: two lines of 16 px plus 14.
    assert_eq!(png_size(&out.join("figure-2.png")), (2 * 1280, 2 * (480 + 46)));
    check_svg(&out.join("figure-2.svg"), 1280);
    let rows = table(&out, "2");
    assert_eq!(rows.len(), 8, "2 panels x 4 variants: {rows:?}");
    assert!(rows.iter().all(|r| r[2] == "2"), "two seeds per curve");
    assert!(
        rows.iter().any(|r| r[0] == "feed-forward" && r[1] == "LAT")
            && rows.iter().any(|r| r[0] == "LSTM-8" && r[1] == "LAGT")
    );

    draw("3", "tests/fixtures/curriculum.yaml", &runs, &out);
    let rows = table(&out, "3");
    assert_eq!(rows.len(), 8, "2 levels x (2 curriculum + 2 scratch): {rows:?}");
    assert!(rows.iter().any(|r| r[0] == "level 3" && r[1] == "LAT scratch"));
    assert!(rows.iter().any(|r| r[0] == "level 2" && r[1] == "LA curriculum"));

    draw("4", "tests/fixtures/local_view.yaml", &runs, &out);
    // Four levels as a 2x2 grid of 640x480 panels, then the caption.
    let (width, height) = png_size(&out.join("figure-4.png"));
    assert!(
        width == 2 * 2 * 640 && height > 2 * 2 * 480 && height < 2 * (2 * 480 + 100),
        "{width}x{height}"
    );
    assert_eq!(table(&out, "4").len(), 16, "4 levels x 4 variants");

    draw("behaviour", "tests/fixtures/local_view.yaml", &runs, &out);
    let rows = table(&out, "behaviour");
    // 2 panels x (LA, LAG shown; LAT, LAGT shown and masked), in the paper's order.
    assert_eq!(rows.len(), 12, "{rows:?}");
    assert_eq!(
        rows.iter().take(6).map(|r| r[1].as_str()).collect::<Vec<_>>(),
        [
            "LA shown",
            "LAG shown",
            "LAT shown",
            "LAT masked",
            "LAGT shown",
            "LAGT masked"
        ]
    );
    assert_eq!(png_size(&out.join("figure-behaviour.png")).0, 2 * 2 * 640);

    draw("transfer", "tests/fixtures/transfer_rooms9.yaml", &runs, &out);
    let rows = table(&out, "transfer");
    let success: Vec<_> = rows.iter().filter(|r| r[0] == "rooms9").collect();
    assert_eq!(success.len(), 4, "2 variants x teacher shown/hidden: {rows:?}");
    assert!(success.iter().all(|r| r[2] == "2"));
    assert_eq!(
        rows.iter().filter(|r| r[0] == "rooms9 behaviour").count(),
        8,
        "2 variants x shown/hidden x 2 behaviours: {rows:?}"
    );
    png_size(&out.join("figure-transfer.png"));

    draw("masking", "tests/fixtures/teacher_masking.yaml", &runs, &out);
    let rows = table(&out, "masking");
    let curves_of = |prefix: &str| -> Vec<String> {
        rows.iter()
            .filter(|r| r[0].starts_with(prefix))
            .map(|r| r[1].clone())
            .collect()
    };
    assert_eq!(
        curves_of("masking stage"),
        vec!["teacher masked", "teacher shown"]
    );
    assert_eq!(
        curves_of("before masking"),
        vec!["teacher masked", "teacher shown"]
    );

    draw("opposite", "tests/fixtures/opposite_teacher.yaml", &runs, &out);
    let rows = table(&out, "opposite");
    assert!(
        rows.iter().any(|r| r[1] == "LAT opposite teacher")
            && rows.iter().any(|r| r[1] == "LAT same teacher")
            && rows.iter().any(|r| r[1] == "LA (alone)"),
        "{rows:?}"
    );

    // Drawing and checking only read the runs folder (it may be another user's, or read-only):
    // every file there is as it was, to the byte and the modification time.
    let before = files_under(&runs);
    let again = root.join("again");
    for (figure, sweep) in [
        ("2", "global_view"),
        ("3", "curriculum"),
        ("4", "local_view"),
        ("behaviour", "local_view"),
        ("transfer", "transfer_rooms9"),
        ("masking", "teacher_masking"),
        ("opposite", "opposite_teacher"),
    ] {
        let sweep = format!("tests/fixtures/{sweep}.yaml");
        report(figure, &sweep, ["--runs-dir", runs.to_str().unwrap()], &again);
    }
    let _ = verify_fixtures(&runs);
    assert!(
        files_under(&runs) == before,
        "report or verify wrote into the runs folder"
    );

    // Published into a results folder, the runs draw the same figures and pass the same checks
    // with no runs folder (what a fresh clone does with the shipped results).
    let results = root.join("results");
    let shipped_out = root.join("from-shipped");
    for (figure, sweep) in [
        ("2", "tests/fixtures/global_view.yaml"),
        ("4", "tests/fixtures/local_view.yaml"),
        ("masking", "tests/fixtures/teacher_masking.yaml"),
    ] {
        let publish = obslearn(&[
            "collect",
            sweep,
            "--runs-dir",
            runs.to_str().unwrap(),
            "--publish",
            "--results-dir",
            results.to_str().unwrap(),
        ]);
        assert!(
            publish.status.success(),
            "{}",
            String::from_utf8_lossy(&publish.stderr)
        );
        report(
            figure,
            sweep,
            ["--results-dir", results.to_str().unwrap()],
            &shipped_out,
        );
        assert_eq!(
            table(&shipped_out, figure),
            table(&out, figure),
            "figure {figure}"
        );
    }
    // Your runs against the published ones: the same runs, so every curve of the figures of
    // the three published sweeps (local_view's two) is compared and none differs.
    let compare_with = |seeds: &[&str]| {
        let mut args = vec![
            "compare",
            "--runs-dir",
            runs.to_str().unwrap(),
            "--results-dir",
            results.to_str().unwrap(),
            "--sweeps-dir",
            "tests/fixtures",
        ];
        args.extend(seeds);
        obslearn(&args)
    };
    let compare = compare_with(&[]);
    let text = String::from_utf8_lossy(&compare.stdout);
    assert!(compare.status.success(), "{text}");
    let compared: usize = ["2", "4", "masking", "behaviour"]
        .iter()
        .map(|f| table(&out, f).len())
        .sum();
    assert!(
        text.contains(&format!(
            "{compared} curves compared: {compared} identical, 0 within seed noise, 0 differ, 0 cannot be judged"
        )),
        "{compared} curves: {text}"
    );
    // A piece of one seed against the shipped runs of that seed: like with like, every curve
    // on one seed a side, and none differs (against all seeds the spread would not match).
    let piece = compare_with(&["--seeds", "2"]);
    let piece_text = String::from_utf8_lossy(&piece.stdout);
    assert!(piece.status.success(), "{piece_text}");
    let two_seeds = text.lines().filter(|l| l.contains("(n=2)")).count();
    assert!(two_seeds > 0 && !piece_text.contains("(n=2)"), "{piece_text}");
    assert!(
        piece_text.contains(" 0 differ") && piece_text.contains("0 cannot be judged"),
        "{piece_text}"
    );
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("default/global_view.manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["jobs"], 16);
    assert_eq!(manifest["jobs_done"], 16);
    assert!(manifest["wall_seconds"].as_u64().is_some(), "{manifest}");
    assert_eq!(
        manifest["numerics_version"][0],
        obslearn::learner::NUMERICS_VERSION
    );

    // The findings as checks over the same small runs: every claim is there with the numbers
    // of the figures' tables, and the exit status follows the outcomes.
    let verify = verify_fixtures(&runs);
    let text = String::from_utf8_lossy(&verify.stdout);
    let lines: Vec<&str> = text.lines().collect();
    let claims = lines
        .iter()
        .filter(|l| l.starts_with("PASS") || l.starts_with("FAIL"));
    // 2 panels x 3 (fig. 2), 2 levels x (1 + 3) + 1 (fig. 3), 2 + 3 levels x 2 + 2 levels x 1
    // (fig. 4), 2 x 2 (rooms9), 2 (masking), 1 (opposite).
    assert_eq!(claims.count(), 6 + 9 + 10 + 4 + 2 + 1, "{text}");
    assert!(!text.contains("NOT RUN"), "{text}");
    let lat = table(&out, "2")
        .into_iter()
        .find(|r| r[0] == "feed-forward" && r[1] == "LAT")
        .unwrap();
    let lat_mean: f64 = lat[3].parse().unwrap();
    let claim = lines
        .iter()
        .position(|l| l.contains("global view level 1, feed-forward: with the teacher (LAT)"))
        .expect("the feed-forward goal-hidden claim");
    let shown: f64 = lines[claim + 1]
        .trim()
        .strip_prefix("LAT ")
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (shown - lat_mean).abs() < 0.006,
        "{shown} against the table's {lat_mean}"
    );
    assert_eq!(verify.status.success(), !text.contains("FAIL"), "{text}");

    // A sweep with a job not done is not judged on the seeds that are there.
    let masking = runs.join("teacher_masking");
    let job = std::fs::read_dir(&masking)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("DONE").exists())
        .expect("a finished masking job");
    std::fs::remove_file(job.join("DONE")).unwrap();
    let verify = verify_fixtures(&runs);
    let text = String::from_utf8_lossy(&verify.stdout);
    assert!(!verify.status.success());
    assert!(
        text.contains("NOT RUN  the findings of tests/fixtures/teacher_masking.yaml")
            && text.contains("jobs are not done"),
        "{text}"
    );
    assert!(!text.contains("after the masking curriculum"), "{text}");
    let _ = std::fs::remove_dir_all(root);
}
