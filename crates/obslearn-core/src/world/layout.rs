//! Room layouts of the paper's levels: cells, walls, doors, goal sites and distance fields.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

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

/// One of `LEVELS`, by its place there.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Level(u8);

impl Level {
    pub const L0: Level = Level(0);
    pub const L1: Level = Level(1);
    pub const L2: Level = Level(2);
    pub const L3: Level = Level(3);
    pub const ROOMS9: Level = Level(4);
    pub const ALL: [Level; LEVELS.len()] = {
        let mut all = [Level(0); LEVELS.len()];
        let mut i = 0;
        while i < all.len() {
            all[i] = Level(i as u8);
            i += 1;
        }
        all
    };

    fn spec(self) -> &'static LevelSpec {
        &LEVELS[usize::from(self.0)]
    }

    /// Default episode step limit.
    pub fn default_step_limit(self) -> u32 {
        self.spec().step_limit
    }

    /// The levels' names, for messages: "0, 1, 2, 3 or rooms9".
    fn names() -> String {
        let names: Vec<&str> = LEVELS.iter().map(|l| l.name).collect();
        let (last, rest) = names.split_last().expect("levels");
        format!("{} or {last}", rest.join(", "))
    }
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.spec().name)
    }
}

impl fmt::Debug for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Level({})", self.spec().name)
    }
}

impl FromStr for Level {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Level::ALL
            .into_iter()
            .find(|l| l.spec().name == s)
            .ok_or_else(|| format!("unknown level `{s}` (expected {})", Level::names()))
    }
}

impl serde::Serialize for Level {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        // Numbered levels as numbers (`level: 1` in a YAML file), named ones as their names.
        let name = self.to_string();
        match name.parse::<u64>() {
            Ok(number) => s.serialize_u64(number),
            Err(_) => s.serialize_str(&name),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Level {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Level;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a level: {}", Level::names())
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
    /// Free cells of room (0,0), where learner and teacher spawn.
    pub spawn_cells: Vec<usize>,
    /// Goal sites, four per open room in the order top-left, top-right, bottom-left, bottom-right.
    pub goal_sites: Vec<usize>,
    pub doors: Vec<usize>,
    /// `next[cell * ACTIONS + action]`: the cell an agent ends on (walls leave it in place).
    pub next: Vec<usize>,
    /// `distance_to_site[site][cell]`: BFS steps from `cell` to goal site `site`.
    pub distance_to_site: Vec<Vec<u16>>,
}

pub const UNREACHABLE: u16 = u16::MAX;

impl Layout {
    pub fn new(level: Level) -> Self {
        let LevelSpec {
            grid: (grid_rows, grid_cols),
            rooms,
            ..
        } = level.spec();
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
        let spawn_cells = (1..=ROOM)
            .flat_map(|r| (1..=ROOM).map(move |c| cell(r, c)))
            .collect();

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
        let mut layout = Layout {
            level,
            height,
            width,
            wall,
            spawn_cells,
            goal_sites,
            doors,
            next,
            distance_to_site: Vec::new(),
        };
        layout.distance_to_site = layout
            .goal_sites
            .iter()
            .map(|&s| layout.distances_from(s))
            .collect();
        layout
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

    /// The goal site diagonally across the same room (the paper's negatively correlated teacher).
    pub fn opposite_site(site_index: usize) -> usize {
        site_index - site_index % 4 + (3 - site_index % 4)
    }

    pub fn row_col(&self, cell: usize) -> (usize, usize) {
        (cell / self.width, cell % self.width)
    }

    /// The layout as text: `#` wall, `.` free, `o` goal site, `s` spawn room, `+` door.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        for r in 0..self.height {
            for c in 0..self.width {
                let i = r * self.width + c;
                out.push(if self.wall[i] {
                    '#'
                } else if self.goal_sites.contains(&i) {
                    'o'
                } else if self.doors.contains(&i) {
                    '+'
                } else if self.spawn_cells.contains(&i) {
                    's'
                } else {
                    '.'
                });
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
            let spec = level.spec();
            assert_eq!(level.to_string().parse::<Level>(), Ok(level));
            assert_eq!(spec.rooms[0], (0, 0), "{level}: the spawn room comes first");
            assert!(
                spec.rooms
                    .iter()
                    .all(|&(r, c)| r < spec.grid.0 && c < spec.grid.1),
                "{level}: a room outside its grid"
            );
        }
        assert_eq!(
            "4".parse::<Level>(),
            Err("unknown level `4` (expected 0, 1, 2, 3 or rooms9)".to_owned())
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
        assert_eq!(rows[1], "#ossso#o...o#");
        assert_eq!(rows[3], "#sssss+.....#");
        assert_eq!(rows[7], "#############");
    }

    #[test]
    fn opposite_sites() {
        assert_eq!(Layout::opposite_site(0), 3);
        assert_eq!(Layout::opposite_site(5), 6);
        assert_eq!(Layout::opposite_site(11), 8);
    }
}
