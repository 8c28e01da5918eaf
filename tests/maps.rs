//! Levels drawn as text maps (`levels/*.txt`), as a user runs them: the commands that take a
//! level, an experiment and a sweep that name a map, and a bad map's message.

mod common;

use std::fs;

use common::{obslearn, paths_under, printed_results, scratch, stderr, stdout};

/// A short quick-look training run (tiny network) on `level`, its printed results less the
/// throughput, which is timing.
fn quick_look(level: &str) -> Vec<String> {
    let out = obslearn(&[
        "train",
        "--level",
        level,
        "--view",
        "local",
        "--channels",
        "LAT",
        "--steps",
        "3000",
        "--num-envs",
        "8",
        "--hidden",
        "16",
        "--threads",
        "1",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    printed_results(&out.stdout)
}

/// levels/level3.txt draws level 3; a learner trained on it learns exactly what one trained on
/// `level: 3` learns (the same episodes, so the same updates), only the level's name differs.
#[test]
fn a_map_drawing_level_3_trains_exactly_as_level_3() {
    let builtin = quick_look("3");
    let drawn = quick_look("level3");
    assert!(builtin.len() >= 2, "{builtin:?}");
    let renamed: Vec<String> = drawn.iter().map(|l| l.replace("level3", "3")).collect();
    assert_eq!(renamed, builtin);
}

#[test]
fn the_commands_that_take_a_level_take_a_map() {
    let map_text = fs::read_to_string(common::repo().join("levels/corridor.txt")).unwrap();
    let show = obslearn(&["world", "show", "--level", "corridor"]);
    assert!(show.status.success(), "{}", stderr(&show));
    let shown = stdout(&show);
    assert!(
        shown.starts_with("level corridor: 7x19 canvas, 8 goal sites, 1 doors, step limit 100"),
        "{shown}"
    );
    // What `world show` prints is the map itself, so a level can be saved as one.
    assert!(shown.contains(&map_text), "{shown}");
    let builtin = obslearn(&["world", "show", "--level", "3"]);
    let level3 = fs::read_to_string(common::repo().join("levels/level3.txt")).unwrap();
    assert!(stdout(&builtin).contains(&level3));

    let dir = scratch("map-render");
    let png = dir.join("corridor.png");
    let render = obslearn(&[
        "world",
        "render",
        "--level",
        "levels/corridor.txt",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(render.status.success(), "{}", stderr(&render));
    // A PNG's header holds its width and height (big-endian, bytes 16..24).
    let bytes = fs::read(&png).unwrap();
    let size = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert!(
        size(16) > 2 * size(20),
        "a 7x19 map is drawn wide: {}x{}",
        size(16),
        size(20)
    );

    let reference = obslearn(&["reference", "--level", "corridor", "--level", "1"]);
    let table = stdout(&reference);
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("{table}"))
            .split_whitespace()
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    // The corridor puts the far room seven cells further away: both references grow.
    let (corridor, level1) = (row("corridor"), row("1"));
    let number = |row: &[String], k: usize| row[k].parse::<f64>().unwrap();
    assert!(number(&corridor, 1) > number(&level1, 1) + 2.0, "{table}");
    assert!(number(&corridor, 2) > number(&level1, 2), "{table}");
}

/// A bad map in an experiment is refused with the experiment file's line and the map file's
/// line and column; nothing runs.
#[test]
fn a_bad_map_is_refused_naming_both_files() {
    let dir = scratch("bad-map");
    fs::create_dir_all(dir.join("levels")).unwrap();
    fs::write(dir.join("levels/bad.txt"), "#####\n#S.x#\n#g..#\n#####\n").unwrap();
    let experiment = dir.join("bad.yaml");
    let write = |level: &str| {
        fs::write(
            &experiment,
            format!("view: local\nchannels: LAT\ncurriculum:\n  - level: {level}\n    steps: 1000\n"),
        )
        .unwrap()
    };
    let refused = |expected: &[&str]| {
        let out = obslearn(&["train", experiment.to_str().unwrap(), "--print-config"]);
        assert!(!out.status.success());
        let message = stderr(&out);
        for part in expected {
            assert!(message.contains(part), "{part:?} not in: {message}");
        }
    };
    write("{ map: bad }");
    refused(&[
        "bad.yaml",
        "line 4",
        "levels/bad.txt: line 2, column 4: unknown character 'x'",
    ]);
    write("{ map: nowhere }");
    refused(&["bad.yaml", "no map levels/nowhere.txt or nowhere"]);
    write("{ map: bad, steps_limit: 5 }");
    refused(&["bad.yaml", "unknown field `steps_limit`"]);
    write("\"#####\\n#S..#\\n#####\\n\"");
    refused(&["bad.yaml", "1 goal site(s)"]);
}

/// A sweep's axis may set a map; the job's config holds the map's cells, so the job says what
/// it trained on whatever happens to the file later, and its id moves with the cells.
#[test]
fn a_sweep_over_a_map_names_it_and_its_config_holds_the_map() {
    let dry = obslearn(&["sweep", "sweeps/examples/corridor.yaml", "--dry-run"]);
    assert!(dry.status.success(), "{}", stderr(&dry));
    let listing = stdout(&dry);
    assert!(
        listing.contains("far_apart") && listing.contains("  corridor  "),
        "{listing}"
    );

    let dir = scratch("map-copy");
    fs::create_dir_all(dir.join("levels")).unwrap();
    let corridor = fs::read_to_string(common::repo().join("levels/corridor.txt")).unwrap();
    let experiment = dir.join("far.yaml");
    fs::write(
        &experiment,
        "view: local\nchannels: LAT\ncurriculum:\n  - { level: { map: corridor }, steps: 1000 }\n",
    )
    .unwrap();
    let config = |map: &str| {
        fs::write(dir.join("levels/corridor.txt"), map).unwrap();
        let out = obslearn(&["train", experiment.to_str().unwrap(), "--print-config"]);
        assert!(out.status.success(), "{}", stderr(&out));
        stdout(&out)
    };
    let first = config(&corridor);
    assert!(first.contains("#SsssS#######g...g#"), "{first}");
    // The map next to the experiment is read before the project's levels/.
    // One corridor cell fewer: column 9 of every row taken out.
    let shorter: String = corridor
        .lines()
        .map(|row| format!("{}{}\n", &row[..8], &row[9..]))
        .collect();
    let second = config(&shorter);
    assert!(second.contains("#SsssS######g...g#"), "{second}");
    let id = |printed: &str| printed.lines().next().unwrap().to_owned();
    assert_ne!(id(&first), id(&second), "the id moves with the cells");
}

/// The worked example's map sweep at a tiny budget: trained, its recordings written, and
/// plotted with the references of each panel's level.
#[test]
fn the_map_example_runs_and_is_plotted_with_each_levels_references() {
    let runs = scratch("map-example");
    let runs_dir = runs.join("runs");
    let runs_dir = runs_dir.to_str().unwrap();
    let sweep = "sweeps/examples/corridor.yaml";
    let trained = obslearn(&["sweep", sweep, "--profile", "tiny", "--runs-dir", runs_dir]);
    assert!(trained.status.success(), "{}", stderr(&trained));
    let recordings: Vec<_> = paths_under(&runs.join("runs"))
        .into_iter()
        .filter(|p| p.ends_with("stage-0/recording.rrd"))
        .collect();
    assert_eq!(recordings.len(), 4, "a recording per job's stage: {recordings:?}");

    let out_dir = runs.join("plots");
    let grouping = [
        "--by",
        "teacher",
        "--facet",
        "rooms",
        "--profile",
        "tiny",
        "--runs-dir",
        runs_dir,
    ];
    let output = ["--output-dir", out_dir.to_str().unwrap()];
    let plot = obslearn(&[&["plot", sweep][..], &grouping, &output].concat());
    assert!(plot.status.success(), "{}", stderr(&plot));
    let caption = stdout(&plot);
    assert!(caption.contains("corridor"), "{caption}");
    let csv = fs::read_to_string(out_dir.join("corridor-by-teacher-per-rooms.csv")).unwrap();
    assert!(
        csv.contains("rooms = far_apart") && csv.contains("anywhere"),
        "{csv}"
    );
    let table = obslearn(&[&["table", sweep][..], &grouping].concat());
    assert!(table.status.success(), "{}", stderr(&table));
    assert!(stdout(&table).contains("rooms = far_apart"), "{}", stdout(&table));
}
