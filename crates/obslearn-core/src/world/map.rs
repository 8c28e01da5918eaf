//! Levels drawn as text maps (`levels/*.txt`), one character a cell:
//!
//! | char | cell |
//! |---|---|
//! | `#` | wall |
//! | `.` | floor |
//! | `+` | door: floor, drawn as a door; it separates rooms |
//! | `s` | a learner spawn cell (the learner starts on a uniform one) |
//! | `g` | a goal site (the goal is a uniform site other than the learner's cell) |
//! | `S` | a spawn cell that is also a goal site |
//! | `t` | a teacher start cell (without any, the teacher starts on the spawn cells) |
//! | `T` | a teacher start cell that is also a goal site |
//!
//! A map is checked once, when it is read: rectangular, known characters, a spawn cell, two
//! goal sites, every floor cell reachable from the spawn cells, at most `MAX_SIDE` a side.
//! Checked maps are registered for the life of the process, so that a `Level` stays a small
//! `Copy` value whichever kind it is.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// A cell's four neighbours, as row and column offsets.
const NEIGHBOURS: [(isize, isize); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// The longest side of a map, in cells.
pub const MAX_SIDE: usize = 128;
/// The most goal sites a map may have.
pub const MAX_GOAL_SITES: usize = 256;
/// A map's episode step limit when it names none (as levels 0-3).
pub const DEFAULT_STEP_LIMIT: u32 = 100;
/// The characters of a map, for messages.
pub const ALPHABET: &str = "# wall, . floor, + door, s spawn, g goal site, S spawn and goal site, t teacher start, T teacher start and goal site";

/// A checked map: what an experiment names and the cells it draws.
#[derive(Clone, Debug, PartialEq)]
pub struct MapLevel {
    /// As tables, figures and messages name the level (a file's stem unless given).
    pub name: String,
    /// The map as text, one line a row, each ending in `\n` (trailing spaces and blank lines
    /// removed): what the level's config, and so its job id, holds.
    pub text: String,
    pub step_limit: u32,
    pub cells: MapCells,
}

/// A map's cells, indexed `row * width + col`, each list in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct MapCells {
    pub height: usize,
    pub width: usize,
    pub wall: Vec<bool>,
    pub spawn: Vec<usize>,
    pub goal_sites: Vec<usize>,
    pub teacher: Vec<usize>,
    pub doors: Vec<usize>,
}

/// What is wrong with a map, and where (1-based; 0 where the fault is not one cell's).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MapError {
    pub line: usize,
    pub column: usize,
    pub why: String,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.column) {
            (0, _) => f.write_str(&self.why),
            (line, 0) => write!(f, "line {line}: {}", self.why),
            (line, column) => write!(f, "line {line}, column {column}: {}", self.why),
        }
    }
}

fn fault(line: usize, column: usize, why: impl Into<String>) -> MapError {
    MapError {
        line,
        column,
        why: why.into(),
    }
}

/// `text` with its line endings, trailing spaces and blank lines at either end removed, each
/// line ending in `\n`: the one form a map is stored in, however it was written.
pub fn normalise(text: &str) -> String {
    let lines: Vec<&str> = text.lines().map(str::trim_end).collect();
    let first = lines.iter().position(|l| !l.is_empty()).unwrap_or(lines.len());
    let last = lines.iter().rposition(|l| !l.is_empty()).map_or(first, |i| i + 1);
    lines[first..last].iter().map(|l| format!("{l}\n")).collect()
}

impl MapLevel {
    /// Reads and checks a map. `text` is normalised first; messages give lines and columns of
    /// `text` as written.
    pub fn parse(name: &str, text: &str, step_limit: u32) -> Result<MapLevel, MapError> {
        check_name(name).map_err(|why| fault(0, 0, why))?;
        // Lines are counted in the text as written: blank lines above the map count too.
        let skipped = text.lines().take_while(|l| l.trim_end().is_empty()).count();
        let text = normalise(text);
        let rows: Vec<Vec<char>> = text.lines().map(|l| l.chars().collect()).collect();
        let height = rows.len();
        let width = rows.first().map_or(0, Vec::len);
        if height == 0 {
            return Err(fault(0, 0, "the map is empty"));
        }
        if let Some((r, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != width) {
            return Err(fault(
                skipped + r + 1,
                row.len().min(width) + 1,
                format!(
                    "{} cells, where line {} has {width}: a map is a rectangle",
                    row.len(),
                    skipped + 1
                ),
            ));
        }
        if height > MAX_SIDE || width > MAX_SIDE {
            return Err(fault(
                0,
                0,
                format!("{height}x{width} cells: a map is at most {MAX_SIDE}x{MAX_SIDE}"),
            ));
        }
        let mut cells = MapCells {
            height,
            width,
            wall: vec![false; height * width],
            spawn: Vec::new(),
            goal_sites: Vec::new(),
            teacher: Vec::new(),
            doors: Vec::new(),
        };
        for (r, row) in rows.iter().enumerate() {
            for (c, &ch) in row.iter().enumerate() {
                let i = r * width + c;
                let (spawn, site, teacher) = match ch {
                    '#' => {
                        cells.wall[i] = true;
                        continue;
                    }
                    '.' => (false, false, false),
                    '+' => {
                        cells.doors.push(i);
                        continue;
                    }
                    's' => (true, false, false),
                    'g' => (false, true, false),
                    'S' => (true, true, false),
                    't' => (false, false, true),
                    'T' => (false, true, true),
                    other => {
                        return Err(fault(
                            skipped + r + 1,
                            c + 1,
                            format!("unknown character {other:?} (a map uses {ALPHABET})"),
                        ));
                    }
                };
                let lists = [
                    (spawn, &mut cells.spawn),
                    (site, &mut cells.goal_sites),
                    (teacher, &mut cells.teacher),
                ];
                for (on, list) in lists {
                    if on {
                        list.push(i);
                    }
                }
            }
        }
        cells.check().map_err(|mut e| {
            if e.line > 0 {
                e.line += skipped;
            }
            e
        })?;
        Ok(MapLevel {
            name: name.to_owned(),
            text,
            step_limit,
            cells,
        })
    }
}

/// A map's name names a level in tables, figures, file names and `bench`'s `--shape`: letters,
/// digits, `_`, `-` and `.`, not first.
fn check_name(name: &str) -> Result<(), String> {
    let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    if name.is_empty() || name.starts_with('.') || !name.chars().all(allowed) {
        return Err(format!(
            "the map's name {name:?} cannot name a level (letters, digits, `_`, `-` and `.`, not first; `name:` gives another)"
        ));
    }
    Ok(())
}

/// The name of the map a reference (a map's name or file) names when it gives none: the file's
/// stem.
pub fn default_name(reference: &str) -> String {
    Path::new(reference)
        .file_stem()
        .map_or_else(|| reference.to_owned(), |s| s.to_string_lossy().into_owned())
}

impl MapCells {
    fn at(&self, cell: usize) -> (usize, usize) {
        (cell / self.width + 1, cell % self.width + 1)
    }

    /// What the characters alone cannot show is wrong.
    fn check(&self) -> Result<(), MapError> {
        if self.spawn.is_empty() {
            return Err(fault(
                0,
                0,
                "no spawn cell (`s` or `S`): the learner has nowhere to start",
            ));
        }
        if self.goal_sites.len() < 2 {
            return Err(fault(
                0,
                0,
                format!(
                    "{} goal site(s) (`g`, `S` or `T`): a map needs at least two, so that the goal is never the learner's own cell",
                    self.goal_sites.len()
                ),
            ));
        }
        if self.goal_sites.len() > MAX_GOAL_SITES {
            return Err(fault(
                0,
                0,
                format!(
                    "{} goal sites: a map has at most {MAX_GOAL_SITES}",
                    self.goal_sites.len()
                ),
            ));
        }
        if let [only] = self.teacher[..]
            && self.goal_sites.contains(&only)
        {
            let (line, column) = self.at(only);
            return Err(fault(
                line,
                column,
                "the one teacher start cell is a goal site, so the teacher has nowhere to start when it is the goal; add a `t` cell",
            ));
        }
        let reached = self.region(self.spawn[0], |c| !self.wall[c]);
        if let Some(cell) = (0..self.wall.len()).find(|&c| !self.wall[c] && !reached[c]) {
            let (line, column) = self.at(cell);
            return Err(fault(
                line,
                column,
                "this floor cell cannot be reached from the spawn cells (every floor cell must be, or the teacher could start where it never reaches the goal)",
            ));
        }
        Ok(())
    }

    /// The cells reachable from `start` by the four moves through cells for which `open`
    /// holds (the canvas's edge is a wall), as a mask.
    pub fn region(&self, start: usize, open: impl Fn(usize) -> bool) -> Vec<bool> {
        let mut seen = vec![false; self.wall.len()];
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(cell) = stack.pop() {
            let (r, c) = (cell / self.width, cell % self.width);
            for (dr, dc) in NEIGHBOURS {
                let (nr, nc) = (r as isize + dr, c as isize + dc);
                if nr < 0 || nc < 0 || nr as usize >= self.height || nc as usize >= self.width {
                    continue;
                }
                let next = nr as usize * self.width + nc as usize;
                if open(next) && !seen[next] {
                    seen[next] = true;
                    stack.push(next);
                }
            }
        }
        seen
    }
}

/// Every map read by this process; `Level` holds an index into it.
fn registry() -> &'static Mutex<Vec<&'static MapLevel>> {
    static MAPS: OnceLock<Mutex<Vec<&'static MapLevel>>> = OnceLock::new();
    MAPS.get_or_init(|| Mutex::new(Vec::new()))
}

/// The place of `map` in the registry, added if new. Two maps with different cells may not
/// share a name: tables and figures tell levels apart by it (the same cells with another step
/// limit may).
pub fn register(map: MapLevel) -> Result<usize, String> {
    let mut maps = registry().lock().expect("the map registry");
    if let Some(i) = maps.iter().position(|m| **m == map) {
        return Ok(i);
    }
    if maps.iter().any(|m| m.name == map.name && m.text != map.text) {
        return Err(format!(
            "two maps with different cells are named `{}` (a map file changed since a job was trained on it, or two files share a stem); give one another `name:`",
            map.name
        ));
    }
    maps.push(Box::leak(Box::new(map)));
    Ok(maps.len() - 1)
}

/// The map registered at `index`.
pub fn registered(index: usize) -> &'static MapLevel {
    registry().lock().expect("the map registry")[index]
}

/// The registered map named `name`, if any.
pub fn find(name: &str) -> Option<usize> {
    registry()
        .lock()
        .expect("the map registry")
        .iter()
        .position(|m| m.name == name)
}

thread_local! {
    static FOLDER: std::cell::RefCell<Option<PathBuf>> = const { std::cell::RefCell::new(None) };
}

/// `read()` with map references resolved from `folder` (the folder of the file being read)
/// before the working directory.
pub fn reading_from<T>(folder: &Path, read: impl FnOnce() -> T) -> T {
    /// Puts the folder back however `read` ends, a panic included.
    struct Restore(Option<PathBuf>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FOLDER.set(self.0.take());
        }
    }
    let _restore = Restore(FOLDER.replace(Some(folder.to_owned())));
    read()
}

/// The file a map reference names: `levels/NAME.txt` for a bare name, else the path itself;
/// looked for in the folder of the file being read, then the working directory, and in each
/// folder above them (so that `levels/` at a project's top is found from its `sweeps/`).
pub fn resolve(reference: &str) -> Result<PathBuf, String> {
    let bare = !reference.contains(['/', '\\']) && !reference.ends_with(".txt");
    let wanted: Vec<PathBuf> = if bare {
        vec![
            Path::new("levels").join(format!("{reference}.txt")),
            reference.into(),
        ]
    } else {
        vec![reference.into()]
    };
    if Path::new(reference).is_absolute() {
        return Path::new(reference)
            .is_file()
            .then(|| reference.into())
            .ok_or_else(|| format!("no map file {reference}"));
    }
    // Absolute, so that the folders above a relative one are searched too.
    let mut starts: Vec<PathBuf> = FOLDER
        .with_borrow(Clone::clone)
        .map(|folder| folder.canonicalize().unwrap_or(folder))
        .into_iter()
        .collect();
    starts.extend(std::env::current_dir().ok());
    for start in &starts {
        for folder in start.ancestors() {
            if let Some(found) = wanted.iter().map(|w| folder.join(w)).find(|p| p.is_file()) {
                return Ok(found);
            }
        }
    }
    let names: Vec<String> = wanted.iter().map(|w| w.display().to_string()).collect();
    let places: Vec<String> = starts.iter().map(|s| s.display().to_string()).collect();
    Err(format!(
        "no map {}: looked in {} and the folders above",
        names.join(" or "),
        places.join(" and ")
    ))
}

/// The map a reference names, read and checked; `name` defaults to the file's stem.
pub fn load(reference: &str, name: Option<&str>, step_limit: Option<u32>) -> Result<MapLevel, String> {
    read(&resolve(reference)?, name, step_limit)
}

/// The map in the file at `path`, read and checked; `name` defaults to the file's stem.
pub fn read(path: &Path, name: Option<&str>, step_limit: Option<u32>) -> Result<MapLevel, String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("cannot read map {}: {e}", path.display()))?;
    let stem = || default_name(&path.to_string_lossy());
    MapLevel::parse(
        &name.map_or_else(stem, str::to_owned),
        &text,
        step_limit.unwrap_or(DEFAULT_STEP_LIMIT),
    )
    .map_err(|e| format!("map {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<MapLevel, MapError> {
        MapLevel::parse("test", text, 100)
    }

    #[test]
    fn a_map_is_read_into_its_cells() {
        let map = parse("\n#######\n#S..g.#   \n#.+.t.#\n#######\n\n").unwrap();
        assert_eq!(map.text, "#######\n#S..g.#\n#.+.t.#\n#######\n");
        let c = &map.cells;
        assert_eq!((c.height, c.width), (4, 7));
        assert_eq!(c.spawn, vec![8]);
        assert_eq!(c.goal_sites, vec![8, 11]);
        assert_eq!(c.teacher, vec![18]);
        assert_eq!(c.doors, vec![16]);
        assert_eq!(c.wall.iter().filter(|w| **w).count(), 7 + 7 + 2 + 2);
    }

    #[test]
    fn a_bad_map_is_refused_with_its_line_and_column() {
        let cases = [
            (
                "#####\n#S.g\n#####\n",
                "line 2, column 5: 4 cells, where line 1 has 5",
            ),
            (
                "\n\n#####\n#S.x#\n#####\n",
                "line 4, column 4: unknown character 'x'",
            ),
            ("#####\n#S.x#\n#####\n", "line 2, column 4: unknown character 'x'"),
            ("#####\n#..g#\n#g..#\n#####\n", "no spawn cell"),
            ("#####\n#S..#\n#####\n", "1 goal site(s)"),
            (
                "#######\n#S.g#.#\n#####g#\n",
                "line 2, column 6: this floor cell cannot be reached",
            ),
            (
                "#####\n#SgT#\n#####\n",
                "line 2, column 4: the one teacher start cell is a goal site",
            ),
            ("", "the map is empty"),
        ];
        for (text, expected) in cases {
            let error = parse(text).unwrap_err().to_string();
            assert!(error.starts_with(expected), "{text:?}: {error}");
        }
        let wide = format!("S{}g\n", ".".repeat(MAX_SIDE));
        assert!(parse(&wide).unwrap_err().to_string().contains("at most 128x128"));
        for bad in ["a/b", "a:b", "..", ".hidden", ""] {
            assert!(MapLevel::parse(bad, "Sg\n", 100).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn two_maps_may_not_share_a_name() {
        let a = MapLevel::parse("shared-name", "Sg.\n", 100).unwrap();
        let b = MapLevel::parse("shared-name", "S.g\n", 100).unwrap();
        let longer = MapLevel::parse("shared-name", "Sg.\n", 300).unwrap();
        let first = register(a.clone()).unwrap();
        assert_eq!(register(a).unwrap(), first, "the same map is registered once");
        assert!(register(b).unwrap_err().contains("different cells"));
        assert_ne!(
            register(longer).unwrap(),
            first,
            "the same cells with another step limit"
        );
    }
}
