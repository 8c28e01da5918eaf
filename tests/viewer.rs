//! Recordings as a person sees them: `obslearn view --web` serves a job's recording in rerun's
//! web viewer, a real browser (Debian's Chromium, headless, driven by playwright) opens it, and
//! the screenshot is read: the world view drawn in the recording's own colours, and the
//! recording's views named on screen (read back with tesseract's OCR).
//!
//! Needs python3 with `rerun-sdk==0.36.3` and `playwright`, `/usr/bin/chromium` and
//! `tesseract` (`.ci/run` installs them). Where one is missing the tests say so and pass,
//! unless `OBSLEARN_REQUIRE_BROWSER=1` (set by `.ci/run`), where that is a failure.
//! Screenshots are kept in `target/viewer-screenshots/` for a person to look at.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Instant;

mod common;
use common::repo;

/// What is missing for the browser tests, if anything.
fn missing_tools() -> Option<String> {
    let runs = |program: &str, args: &[&str]| {
        Command::new(program)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    let checks = [
        (
            runs("rerun", &["--version"]),
            "the `rerun` viewer (pip install rerun-sdk==0.36.3)",
        ),
        (
            runs("python3", &["-c", "import playwright"]),
            "python3's playwright (pip install playwright)",
        ),
        (
            Path::new(&chromium()).is_file(),
            "Chromium (apt install chromium)",
        ),
        (
            runs("tesseract", &["--version"]),
            "tesseract (apt install tesseract-ocr)",
        ),
    ];
    let missing: Vec<&str> = checks
        .iter()
        .filter(|(ok, _)| !ok)
        .map(|(_, what)| *what)
        .collect();
    (!missing.is_empty()).then(|| missing.join(", "))
}

fn chromium() -> String {
    std::env::var("OBSLEARN_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into())
}

/// Whether the tests can run here; panics where they must and cannot.
fn browser_ready() -> bool {
    match missing_tools() {
        None => true,
        Some(missing) if std::env::var("OBSLEARN_REQUIRE_BROWSER").is_ok_and(|v| v == "1") => {
            panic!("OBSLEARN_REQUIRE_BROWSER=1 but missing: {missing}")
        }
        Some(missing) => {
            eprintln!("SKIPPED: the browser tests need {missing}");
            false
        }
    }
}

/// A finished job of the smoke sweep (trained once for both tests).
fn smoke_job() -> &'static Path {
    static JOB: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &JOB.get_or_init(|| {
        let runs = tempfile::tempdir().unwrap();
        let sweep = Command::new(env!("CARGO_BIN_EXE_obslearn"))
            .args(["sweep", "sweeps/smoke.yaml", "--runs-dir"])
            .arg(runs.path())
            .current_dir(repo())
            .output()
            .unwrap();
        assert!(
            sweep.status.success(),
            "{}",
            String::from_utf8_lossy(&sweep.stderr)
        );
        let mut jobs: Vec<PathBuf> = std::fs::read_dir(runs.path().join("smoke"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("DONE").is_file())
            .collect();
        jobs.sort();
        let job = jobs.first().expect("a finished smoke job").clone();
        (runs, job)
    })
    .1
}

/// One browser at a time: two software-rendered viewers on a 2-core machine starve each other.
static ONE_BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `obslearn view PATH --web --port 0` running, and the address it printed.
struct Served {
    child: Child,
    url: String,
}

impl Drop for Served {
    fn drop(&mut self) {
        // `obslearn view` runs in a process group of its own, with rerun's Python wrapper and
        // the viewer under it: end the whole group, so that no server outlives the test.
        // SAFETY: signals to the group of a child this test started.
        unsafe {
            libc::kill(-(self.child.id() as i32), libc::SIGTERM);
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
        unsafe {
            libc::kill(-(self.child.id() as i32), libc::SIGKILL);
        }
        let _ = self.child.wait();
    }
}

fn serve(path: &Path) -> Served {
    let mut command = Command::new(env!("CARGO_BIN_EXE_obslearn"));
    command
        .args(["view", "--web", "--port", "0"])
        .arg(path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let mut child = command.spawn().unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let url = stdout
        .lines()
        .map_while(Result::ok)
        .find_map(|line| {
            line.split_whitespace()
                .find(|w| w.starts_with("http://127.0.0.1:"))
                .map(str::to_owned)
        })
        .expect("`obslearn view --web` prints the viewer's address");
    Served { child, url }
}

/// The screenshot of `url` in headless Chromium once `words` are read on it (or after three
/// minutes), kept under target/viewer-screenshots/NAME.png.
fn screenshot(url: &str, name: &str, words: &[&str]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("../viewer-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join(format!("{name}.png"));
    let started = Instant::now();
    let shot = Command::new("python3")
        .arg(repo().join("tests/viewer/screenshot.py"))
        .args([url, out.to_str().unwrap(), "180"])
        .args(words)
        .env("OBSLEARN_CHROMIUM", chromium())
        .output()
        .unwrap();
    assert!(
        shot.status.success(),
        "screenshot of {url} after {:?}: {}",
        started.elapsed(),
        String::from_utf8_lossy(&shot.stderr)
    );
    eprintln!(
        "screenshot: {} ({})",
        out.display(),
        String::from_utf8_lossy(&shot.stderr).trim()
    );
    out
}

/// Width, height and RGB pixels of a PNG.
fn pixels(png_file: &Path) -> (usize, usize, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(BufReader::new(std::fs::File::open(png_file).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.line_size / info.width as usize;
    let rgb = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width as usize, info.height as usize, rgb)
}

/// How many pixels are within a few levels of `colour`.
fn count_near(pixels: &[[u8; 3]], colour: [u8; 3]) -> usize {
    pixels
        .iter()
        .filter(|p| p.iter().zip(colour).all(|(a, b)| a.abs_diff(b) <= 12))
        .count()
}

/// The words tesseract reads on the screenshot, lower case.
fn words_on(png_file: &Path) -> String {
    let ocr = Command::new("tesseract").arg(png_file).arg("-").output().unwrap();
    assert!(ocr.status.success(), "{}", String::from_utf8_lossy(&ocr.stderr));
    String::from_utf8_lossy(&ocr.stdout).to_lowercase()
}

/// The screenshot is not blank: more than the viewer's chrome drawn.
fn assert_not_blank(rgb: &[[u8; 3]], shot: &Path) {
    let distinct: std::collections::HashSet<[u8; 3]> = rgb.iter().copied().collect();
    assert!(
        distinct.len() > 50,
        "{} colours: a blank page? {}",
        distinct.len(),
        shot.display()
    );
}

/// Each of `names` is read on the screenshot.
fn assert_on_screen(shot: &Path, names: &[&str]) {
    let words = words_on(shot);
    for name in names {
        assert!(
            words.contains(name),
            "`{name}` not on screen ({}); read: {words}",
            shot.display()
        );
    }
}

#[test]
fn an_episode_recording_shows_its_world_and_views_in_the_web_viewer() {
    if !browser_ready() {
        return;
    }
    let job = smoke_job();
    let stage = job.join("stage-0/recording.rrd");
    assert!(stage.is_file(), "{} has no episode recording", job.display());
    let views = ["world", "episodes", "policy", "value"];
    let _one_browser = ONE_BROWSER.lock().unwrap_or_else(|e| e.into_inner());
    let served = serve(&stage);
    let shot = screenshot(&served.url, "episode-recording", &views);
    let (width, height, rgb) = pixels(&shot);
    assert_eq!((width, height), (1600, 1000));
    assert_not_blank(&rgb, &shot);
    // The world view is drawn: the layout's walls and the learner in the recording's colours
    // (recording::grid_image), over a few hundred pixels each (a 13x13 grid scaled up).
    let walls = count_near(&rgb, [60, 60, 70]);
    let learner = count_near(&rgb, [220, 40, 40]);
    assert!(
        walls > 2000,
        "{walls} wall pixels: the world is not drawn ({})",
        shot.display()
    );
    assert!(
        learner > 50,
        "{learner} learner pixels: the learner is not drawn ({})",
        shot.display()
    );
    // The recording's views, named on screen.
    assert_on_screen(&shot, &views);
}

#[test]
fn a_jobs_training_curves_show_in_the_web_viewer() {
    if !browser_ready() {
        return;
    }
    let job = smoke_job();
    // The recordings `obslearn view JOB_DIR` opens: the stages', then the training curves.
    let training: Vec<PathBuf> = obslearn::viewer::recordings_in(job)
        .unwrap()
        .into_iter()
        .filter(|p| p.parent().is_some_and(|d| d.ends_with("training")))
        .collect();
    assert_eq!(training.len(), 1, "{training:?}");
    let metrics = ["entropy", "success", "loss", "norm"];
    let _one_browser = ONE_BROWSER.lock().unwrap_or_else(|e| e.into_inner());
    let served = serve(&training[0]);
    let shot = screenshot(&served.url, "training-curves", &metrics);
    let (_, _, rgb) = pixels(&shot);
    assert_not_blank(&rgb, &shot);
    // A plot per metric (recording::training_blueprint), named on screen.
    assert_on_screen(&shot, &metrics);
}

#[test]
fn view_refuses_what_is_not_a_recording() {
    let empty = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_obslearn"))
        .args(["view", "--web"])
        .arg(empty.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("no recordings"), "{stderr}");
}
