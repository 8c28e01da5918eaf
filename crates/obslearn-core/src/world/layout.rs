//! Room layouts of the paper's levels: cells, walls, doors, goal sites and distance fields.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use super::map::{self, MapCells, MapLevel};

/// Free cells per room side; walls are one cell thick, so a room takes `ROOM + 1` cells.
pub const ROOM: usize = 5;
const PITCH: usize = ROOM + 1;

/// The four moves, in the order of the policy's outputs.
pub const ACTIONS: usize = 4;
const MOVES: [(isize, isize); ACTIONS] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
pub const ACTION_NAMES: [&str; ACTIONS] = ["up", "down", "left", "right"];

/// A level as data: its room grid and the rooms open in it. A new level is one entry of
/// `LEVELS` (and its line in the tests below); everything else derives from it.
struct LevelSpec {
    /// As the experiment files and the command line spell it.
    name: &'static str,
    /// Rooms per side of the grid the canvas is drawn on: (rows, columns).
    grid: (usize, usize),
    /// Open rooms as (row, column) of the room grid, (0, 0) (the spawn room) first; neighbours
    /// are joined by a door in the middle of their shared wall.
    rooms: &'static [(usize, usize)],
    /// Default episode step limit (DESIGN: 100 for levels 0-3, 300 for rooms9).
    step_limit: u32,
}

const LEVELS: [LevelSpec; 5] = [
    LevelSpec {
        name: "0",
        grid: (2, 2),
        rooms: &[(0, 0)],
        step_limit: 100,
    },
    LevelSpec {
        name: "1",
        grid: (2, 2),
        rooms: &[(0, 0), (0, 1)],
        step_limit: 100,
    },
    LevelSpec {
        name: "2",
        grid: (2, 2),
        rooms: &[(0, 0), (0, 1), (1, 0)],
        step_limit: 100,
    },
    LevelSpec {
        name: "3",
        grid: (2, 2),
        rooms: &[(0, 0), (0, 1), (1, 0), (1, 1)],
        step_limit: 100,
    },
    LevelSpec {
        name: "rooms9",
        grid: (3, 3),
        rooms: &[
            (0, 0),
            (0, 1),
            (0, 2),
            (1, 0),
            (1, 1),
            (1, 2),
            (2, 0),
            (2, 1),
            (2, 2),
        ],
        step_limit: 300,
    },
];

/// A level: one of `LEVELS`, by its place there, or a map read from text (`map.rs`), by its
/// place in the map registry after them. Small and `Copy` either way.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Level(u16);

/// What a level is drawn from.
enum Source {
    Builtin(&'static LevelSpec),
    Map(&'static MapLevel),
}

impl Level {
    pub const L0: Level = Level(0);
    pub const L1: Level = Level(1);
    pub const L2: Level = Level(2);
    pub const L3: Level = Level(3);
    pub const ROOMS9: Level = Level(4);
    /// The built-in levels.
    pub const ALL: [Level; LEVELS.len()] = {
        let mut all = [Level(0); LEVELS.len()];
        let mut i = 0;
        while i < all.len() {
            all[i] = Level(i as u16);
            i += 1;
        }
        all
    };

    fn source(self) -> Source {
        match LEVELS.get(usize::from(self.0)) {
            Some(spec) => Source::Builtin(spec),
            None => Source::Map(map::registered(usize::from(self.0) - LEVELS.len())),
        }
    }

    /// The built-in level named `name`.
    pub fn builtin(name: &str) -> Option<Level> {
        Level::ALL
            .into_iter()
            .find(|l| LEVELS[usize::from(l.0)].name == name)
    }

    /// The level of a checked map (the same level for the same map, however often read).
    pub fn from_map(map: MapLevel) -> Result<Level, String> {
        if Level::builtin(&map.name).is_some() {
            return Err(format!(
                "`{}` is a built-in level's name; give the map another (`name:`)",
                map.name
            ));
        }
        let index = map::register(map)? + LEVELS.len();
        // Past u16: a process that read some 65,000 different maps.
        u16::try_from(index)
            .map(Level)
            .map_err(|_| "too many maps in one run".to_owned())
    }

    /// The map the level is drawn from; `None` for a built-in level.
    pub fn map(self) -> Option<&'static MapLevel> {
        match self.source() {
            Source::Builtin(_) => None,
            Source::Map(map) => Some(map),
        }
    }

    /// Default episode step limit.
    pub fn default_step_limit(self) -> u32 {
        match self.source() {
            Source::Builtin(spec) => spec.step_limit,
            Source::Map(map) => map.step_limit,
        }
    }

    /// What a level may be, for messages.
    fn expected() -> String {
        let names: Vec<&str> = LEVELS.iter().map(|l| l.name).collect();
        format!(
            "{} or a map: `{{map: NAME}}` for levels/NAME.txt, `{{map: PATH}}`, or the map's text",
            names.join(", ")
        )
    }

    /// The level a map reference names (a map's name or file, `{map: ...}`'s value), read and
    /// checked; or the map itself, written over several lines.
    fn from_reference(map: &str, name: Option<&str>, step_limit: Option<u32>) -> Result<Level, String> {
        let map = if map.contains('\n') {
            MapLevel::parse(
                name.unwrap_or("map"),
                map,
                step_limit.unwrap_or(map::DEFAULT_STEP_LIMIT),
            )
            .map_err(|e| format!("the map `{}`: {e}", name.unwrap_or("map")))?
        } else {
            map::load(map, name, step_limit)?
        };
        Level::from_map(map)
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.source() {
            Source::Builtin(spec) => f.write_str(spec.name),
            Source::Map(map) => f.write_str(&map.name),
        }
    }
}

impl fmt::Debug for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Level({self})")
    }
}

impl FromStr for Level {
    type Err = String;
    /// A built-in level's name, a map read before by its name, or a map file (`corridor` for
    /// levels/corridor.txt, or a path).
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(level) = Level::builtin(s) {
            return Ok(level);
        }
        if let Some(index) = map::find(s) {
            return Ok(Level(
                u16::try_from(index + LEVELS.len()).expect("registered as a u16"),
            ));
        }
        if s.contains('\n') {
            return Level::from_reference(s, None, None);
        }
        // A map file that exists speaks for itself; only a name that names nothing is unknown.
        let path = map::resolve(s)
            .map_err(|e| format!("unknown level `{s}` (expected {}): {e}", Level::expected()))?;
        Level::from_map(map::read(&path, None, None)?)
    }
}

/// A map level as a config holds it: the map's text itself, so that a job's config (and id)
/// says what it was trained on whatever happens to the file.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct MapKey {
    /// A map's name or file, or its text.
    map: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    step_limit: Option<u32>,
}

impl serde::Serialize for Level {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.source() {
            // Numbered levels as numbers (`level: 1` in a YAML file), named ones as their names.
            Source::Builtin(spec) => match spec.name.parse::<u64>() {
                Ok(number) => s.serialize_u64(number),
                Err(_) => s.serialize_str(spec.name),
            },
            Source::Map(map) => MapKey {
                map: map.text.clone(),
                name: Some(map.name.clone()),
                step_limit: Some(map.step_limit),
            }
            .serialize(s),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Level {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Level;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a level: {}", Level::expected())
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Level, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Level, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Level, E> {
                v.parse().map_err(E::custom)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, access: A) -> Result<Level, A::Error> {
                use serde::de::Error;
                let key: MapKey =
                    serde::Deserialize::deserialize(serde::de::value::MapAccessDeserializer::new(access))?;
                Level::from_reference(&key.map, key.name.as_deref(), key.step_limit).map_err(A::Error::custom)
            }
        }
        d.deserialize_any(V)
    }
}

/// A level laid out on its canvas. Cells are indexed `row * width + col`.
#[derive(Clone, Debug)]
pub struct Layout {
    pub level: Level,
    pub height: usize,
    pub width: usize,
    pub wall: Vec<bool>,
    /// Cells the learner spawns on: room (0,0)'s on a built-in level.
    pub spawn_cells: Vec<usize>,
    /// Cells a teacher starting in the spawn room starts on: the spawn cells, unless a map
    /// marks its own (`t`).
    pub teacher_cells: Vec<usize>,
    /// Goal sites, room by room (rooms in the order of their first cell, row by row), each
    /// room's row by row: on a built-in level its four corners, top-left, top-right,
    /// bottom-left, bottom-right.
    pub goal_sites: Vec<usize>,
    pub doors: Vec<usize>,
    /// `opposite_site[site]`: the site the negatively correlated teacher walks to, the one
    /// diagonally across the room (on a map: the farthest site of the same room; the site
    /// itself where its room has no other).
    pub opposite_site: Vec<usize>,
    /// `next[cell * ACTIONS + action]`: the cell an agent ends on (walls leave it in place).
    pub next: Vec<usize>,
    /// `distance_to_site[site][cell]`: BFS steps from `cell` to goal site `site`.
    pub distance_to_site: Vec<Vec<u16>>,
}

pub const UNREACHABLE: u16 = u16::MAX;

/// The cells of a built-in level, drawn from its room grid.
fn builtin_cells(spec: &LevelSpec) -> MapCells {
    let LevelSpec {
        grid: (grid_rows, grid_cols),
        rooms,
        ..
    } = spec;
    let (height, width) = (PITCH * grid_rows + 1, PITCH * grid_cols + 1);
    let mut wall = vec![true; height * width];
    let cell = |r: usize, c: usize| r * width + c;
    let mut goal_sites = Vec::new();
    for &(rr, rc) in rooms.iter() {
        let (top, left) = (PITCH * rr + 1, PITCH * rc + 1);
        for r in top..top + ROOM {
            for c in left..left + ROOM {
                wall[cell(r, c)] = false;
            }
        }
        let (bottom, right) = (top + ROOM - 1, left + ROOM - 1);
        goal_sites.extend([
            cell(top, left),
            cell(top, right),
            cell(bottom, left),
            cell(bottom, right),
        ]);
    }
    let mut doors = Vec::new();
    for &(rr, rc) in rooms.iter() {
        if rooms.contains(&(rr, rc + 1)) {
            doors.push(cell(PITCH * rr + 1 + ROOM / 2, PITCH * (rc + 1)));
        }
        if rooms.contains(&(rr + 1, rc)) {
            doors.push(cell(PITCH * (rr + 1), PITCH * rc + 1 + ROOM / 2));
        }
    }
    for &d in &doors {
        wall[d] = false;
    }
    let spawn = (1..=ROOM)
        .flat_map(|r| (1..=ROOM).map(move |c| cell(r, c)))
        .collect();
    MapCells {
        height,
        width,
        wall,
        spawn,
        goal_sites,
        teacher: Vec::new(),
        doors,
    }
}

/// Each cell's room: a region of floor that walls and doors bound, numbered in the order of
/// its first cell (`usize::MAX` for a wall or a door).
fn rooms(cells: &MapCells) -> Vec<usize> {
    let mut door = vec![false; cells.wall.len()];
    cells.doors.iter().for_each(|&d| door[d] = true);
    let open = |c: usize| !cells.wall[c] && !door[c];
    let mut room = vec![usize::MAX; cells.wall.len()];
    let mut rooms = 0;
    for start in 0..cells.wall.len() {
        if open(start) && room[start] == usize::MAX {
            let region = cells.region(start, open);
            for (r, _) in room.iter_mut().zip(region).filter(|(_, inside)| *inside) {
                *r = rooms;
            }
            rooms += 1;
        }
    }
    room
}

impl Layout {
    pub fn new(level: Level) -> Self {
        match level.source() {
            // The site diagonally across the same room: the four corners come in the order
            // top-left, top-right, bottom-left, bottom-right.
            Source::Builtin(spec) => Layout::from_cells(level, builtin_cells(spec), |layout| {
                (0..layout.goal_sites.len())
                    .map(|s| s - s % 4 + (3 - s % 4))
                    .collect()
            }),
            // Sites room by room, as on a built-in level.
            Source::Map(map) => {
                let mut cells = map.cells.clone();
                let room = rooms(&cells);
                cells.goal_sites.sort_by_key(|&s| (room[s], s));
                Layout::from_cells(level, cells, |layout| layout.farthest_in_room(&room))
            }
        }
    }

    /// The layout of `cells`, its goal sites in their final order; `opposite` gives each site's
    /// opposite once moves and distances are known.
    fn from_cells(level: Level, cells: MapCells, opposite: impl FnOnce(&Layout) -> Vec<usize>) -> Self {
        let MapCells {
            height,
            width,
            wall,
            spawn,
            goal_sites,
            teacher,
            doors,
        } = cells;
        let cell = |r: usize, c: usize| r * width + c;
        let mut next = vec![0; height * width * ACTIONS];
        for r in 0..height {
            for c in 0..width {
                for (a, (dr, dc)) in MOVES.iter().enumerate() {
                    let (nr, nc) = (r as isize + dr, c as isize + dc);
                    let inside = nr >= 0 && nc >= 0 && (nr as usize) < height && (nc as usize) < width;
                    let target = if inside {
                        cell(nr as usize, nc as usize)
                    } else {
                        cell(r, c)
                    };
                    next[cell(r, c) * ACTIONS + a] = if wall[target] { cell(r, c) } else { target };
                }
            }
        }
        let teacher_cells = if teacher.is_empty() {
            spawn.clone()
        } else {
            teacher
        };
        let mut layout = Layout {
            level,
            height,
            width,
            wall,
            spawn_cells: spawn,
            teacher_cells,
            goal_sites,
            doors,
            opposite_site: Vec::new(),
            next,
            distance_to_site: Vec::new(),
        };
        layout.distance_to_site = layout
            .goal_sites
            .iter()
            .map(|&s| layout.distances_from(s))
            .collect();
        layout.opposite_site = opposite(&layout);
        layout
    }

    /// On a map: each site's farthest site of the same room (`room`, by cell), the first of
    /// the farthest; the site itself where its room has no other.
    fn farthest_in_room(&self, room: &[usize]) -> Vec<usize> {
        let sites = &self.goal_sites;
        (0..sites.len())
            .map(|s| {
                (0..sites.len())
                    .filter(|&o| o != s && room[sites[o]] == room[sites[s]])
                    .max_by_key(|&o| (self.distance_to_site[s][sites[o]], std::cmp::Reverse(o)))
                    .unwrap_or(s)
            })
            .collect()
    }

    pub fn cells(&self) -> usize {
        self.height * self.width
    }

    /// BFS distances from `source` to every cell (moves are symmetric, so also *to* `source`).
    pub fn distances_from(&self, source: usize) -> Vec<u16> {
        let mut dist = vec![UNREACHABLE; self.cells()];
        let mut queue = VecDeque::from([source]);
        dist[source] = 0;
        while let Some(c) = queue.pop_front() {
            for a in 0..ACTIONS {
                let n = self.next[c * ACTIONS + a];
                if dist[n] == UNREACHABLE {
                    dist[n] = dist[c] + 1;
                    queue.push_back(n);
                }
            }
        }
        dist
    }

    pub fn row_col(&self, cell: usize) -> (usize, usize) {
        (cell / self.width, cell % self.width)
    }

    /// The layout as a map (`map.rs`'s characters), which reads back as the same layout.
    pub fn to_text(&self) -> String {
        let own_teacher_cells = self.teacher_cells != self.spawn_cells;
        let mut out = String::new();
        for r in 0..self.height {
            for c in 0..self.width {
                let i = r * self.width + c;
                let site = self.goal_sites.contains(&i);
                let spawn = self.spawn_cells.contains(&i);
                let teacher = own_teacher_cells && self.teacher_cells.contains(&i);
                out.push(
                    match (self.wall[i], self.doors.contains(&i), spawn, teacher, site) {
                        (true, ..) => '#',
                        (_, true, ..) => '+',
                        (_, _, true, _, true) => 'S',
                        (_, _, true, _, false) => 's',
                        (_, _, _, true, true) => 'T',
                        (_, _, _, true, false) => 't',
                        (.., true) => 'g',
                        _ => '.',
                    },
                );
            }
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canvas_sizes_and_site_counts() {
        for (level, sites, doors, size) in [
            (Level::L0, 4, 0, 13),
            (Level::L1, 8, 1, 13),
            (Level::L2, 12, 2, 13),
            (Level::L3, 16, 4, 13),
            (Level::ROOMS9, 36, 12, 19),
        ] {
            let l = Layout::new(level);
            assert_eq!((l.height, l.width), (size, size), "{level}");
            assert_eq!(l.goal_sites.len(), sites, "{level}");
            assert_eq!(l.doors.len(), doors, "{level}");
            assert_eq!(l.spawn_cells.len(), 25);
            let free = l.wall.iter().filter(|w| !**w).count();
            assert_eq!(free, 25 * sites / 4 + doors, "{level}");
        }
    }

    #[test]
    fn every_level_of_the_table_is_well_formed() {
        for level in Level::ALL {
            let spec = &LEVELS[usize::from(level.0)];
            assert_eq!(level.to_string().parse::<Level>(), Ok(level));
            assert_eq!(spec.rooms[0], (0, 0), "{level}: the spawn room comes first");
            assert!(
                spec.rooms
                    .iter()
                    .all(|&(r, c)| r < spec.grid.0 && c < spec.grid.1),
                "{level}: a room outside its grid"
            );
        }
        let unknown = "4".parse::<Level>().unwrap_err();
        assert!(
            unknown.starts_with("unknown level `4` (expected 0, 1, 2, 3, rooms9 or a map"),
            "{unknown}"
        );
    }

    #[test]
    fn door_cells_are_mid_wall() {
        let l = Layout::new(Level::L3);
        let doors: Vec<_> = l.doors.iter().map(|&d| l.row_col(d)).collect();
        assert_eq!(doors, vec![(3, 6), (6, 3), (6, 9), (9, 6)]);
    }

    #[test]
    fn every_free_cell_is_reachable() {
        for level in Level::ALL {
            let l = Layout::new(level);
            let d = l.distances_from(l.spawn_cells[0]);
            for (c, &dist) in d.iter().enumerate() {
                assert_eq!(l.wall[c], dist == UNREACHABLE, "{level} cell {:?}", l.row_col(c));
            }
        }
    }

    #[test]
    fn level_1_layout_text() {
        let text = Layout::new(Level::L1).to_text();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows[0], "#############");
        assert_eq!(rows[1], "#SsssS#g...g#");
        assert_eq!(rows[3], "#sssss+.....#");
        assert_eq!(rows[7], "#############");
    }

    /// A map level's config holds its cells, so it reads back without its file, as the level
    /// it was, and a built-in level's config is as before.
    #[test]
    fn a_level_reads_back_from_its_config() {
        let map = MapLevel::parse("round-trip", "#####\n#S.g#\n#####\n", 40).unwrap();
        let level = Level::from_map(map).unwrap();
        let json = serde_json::to_value(level).unwrap();
        assert_eq!(json["map"], "#####\n#S.g#\n#####\n");
        assert_eq!(serde_json::from_value::<Level>(json).unwrap(), level);
        assert_eq!(level.default_step_limit(), 40);
        for (builtin, written) in [(Level::L3, "3"), (Level::ROOMS9, "\"rooms9\"")] {
            assert_eq!(serde_json::to_string(&builtin).unwrap(), written);
            assert_eq!(serde_json::from_str::<Level>(written).unwrap(), builtin);
        }
    }

    #[test]
    fn a_map_may_not_take_a_built_in_level_name() {
        let map = MapLevel::parse("3", "Sg\n", 100).unwrap();
        assert!(Level::from_map(map).unwrap_err().contains("built-in"));
    }

    #[test]
    fn opposite_sites() {
        let l = Layout::new(Level::L3);
        assert_eq!(
            [l.opposite_site[0], l.opposite_site[5], l.opposite_site[11]],
            [3, 6, 8]
        );
    }

    /// Each built-in level, written as a map and read back, is the same layout: the same
    /// cells, sites in the same order, the same opposite sites.
    #[test]
    fn a_built_in_level_written_as_a_map_reads_back_the_same() {
        for level in Level::ALL {
            let builtin = Layout::new(level);
            let map = MapLevel::parse(&format!("drawn-{level}"), &builtin.to_text(), 100).unwrap();
            let drawn = Layout::new(Level::from_map(map).unwrap());
            assert_eq!(drawn.wall, builtin.wall, "{level}");
            assert_eq!(drawn.spawn_cells, builtin.spawn_cells, "{level}");
            assert_eq!(drawn.teacher_cells, builtin.teacher_cells, "{level}");
            assert_eq!(drawn.goal_sites, builtin.goal_sites, "{level}");
            let sorted = |cells: &[usize]| {
                let mut cells = cells.to_vec();
                cells.sort();
                cells
            };
            assert_eq!(sorted(&drawn.doors), sorted(&builtin.doors), "{level}");
            assert_eq!(drawn.opposite_site, builtin.opposite_site, "{level}");
            assert_eq!(drawn.next, builtin.next, "{level}");
        }
    }
}
