//! What a world is made of, as the experiment files spell it.

use serde::{Deserialize, Serialize};

use super::layout::Level;
use super::planes::{GOAL, LEARNER, PLANES, TEACHER, WALLS};

/// Which observation planes the learner sees: L walls, A itself, T teacher, G goal. The
/// paper's four variants (LA, LAG, LAT, LAGT) are named constants; any other set of planes is
/// written as its letters (`AG`) or as a list (`[A, G]`), always named in the order L, A, G, T,
/// so a set has one name, and the paper's variants keep theirs (and their job ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Channels(u8);

/// The letters in naming order, and the plane each stands for (`planes::PLANE_TABLE`).
const NAMING_ORDER: [(char, usize); PLANES] = [('L', WALLS), ('A', LEARNER), ('G', GOAL), ('T', TEACHER)];

/// Every set's name, by its bits (bit k: the k-th letter of `NAMING_ORDER`).
const NAMES: [&str; 1 << PLANES] = [
    "", "L", "A", "LA", "G", "LG", "AG", "LAG", "T", "LT", "AT", "LAT", "GT", "LGT", "AGT", "LAGT",
];

impl Channels {
    pub const LA: Channels = Channels(0b0011);
    pub const LAG: Channels = Channels(0b0111);
    pub const LAT: Channels = Channels(0b1011);
    pub const LAGT: Channels = Channels(0b1111);
    /// The paper's four variants, in its order.
    pub const ALL: [Channels; 4] = [Channels::LA, Channels::LAG, Channels::LAT, Channels::LAGT];

    /// The set's name: the letters of the planes it shows, in the order L, A, G, T.
    pub fn name(self) -> &'static str {
        NAMES[self.0 as usize]
    }

    /// Whether the set shows plane `plane` (an index of `planes::PLANE_TABLE`).
    pub fn shows(self, plane: usize) -> bool {
        NAMING_ORDER
            .iter()
            .position(|&(_, p)| p == plane)
            .is_some_and(|bit| self.0 & (1 << bit) != 0)
    }

    pub fn shows_goal(self) -> bool {
        self.shows(GOAL)
    }

    pub fn shows_teacher(self) -> bool {
        self.shows(TEACHER)
    }

    /// Its place among the paper's variants (figures draw them in that order), after them
    /// for any other set.
    pub fn paper_order(self) -> usize {
        Channels::ALL
            .iter()
            .position(|&c| c == self)
            .unwrap_or(Channels::ALL.len())
    }

    /// The set of the planes named by `letters`, each once, in any order.
    fn from_letters(letters: impl IntoIterator<Item = char>) -> Result<Self, String> {
        let mut bits = 0u8;
        for letter in letters {
            let bit = NAMING_ORDER
                .iter()
                .position(|&(l, _)| l == letter)
                .ok_or_else(|| {
                    format!("unknown plane `{letter}` (the planes are L walls, A learner, G goal, T teacher)")
                })?;
            if bits & (1 << bit) != 0 {
                return Err(format!("plane `{letter}` is named twice"));
            }
            bits |= 1 << bit;
        }
        if bits == 0 {
            return Err("channels: name at least one plane (L, A, G, T)".into());
        }
        Ok(Channels(bits))
    }
}

impl std::fmt::Display for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Channels {
    type Err = String;
    /// `LAT`, `TAL`, `[L, A, T]`, `L,A,T`: the same set.
    fn from_str(s: &str) -> Result<Self, String> {
        Channels::from_letters(s.chars().filter(|c| !matches!(c, '[' | ']' | ',' | ' ')))
            .map_err(|e| format!("channels `{s}`: {e}"))
    }
}

impl Serialize for Channels {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Channels {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Written {
            Name(String),
            Planes(Vec<String>),
        }
        let letters: String = match Written::deserialize(deserializer)? {
            Written::Name(name) => name,
            Written::Planes(planes) => planes.concat(),
        };
        letters.parse().map_err(serde::de::Error::custom)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum View {
    /// The whole canvas.
    Global,
    /// A (2r+1)x(2r+1) window centred on the learner; outside the canvas reads as wall.
    Local,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeacherGoal {
    /// The learner's goal.
    Same,
    /// The goal site diagonally across the same room (negatively correlated teacher).
    Opposite,
}

/// Where the teacher starts an episode; the paper says only that it shares the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeacherStart {
    /// A uniform cell of the spawn room other than the goal (on a map: of its teacher start
    /// cells `t`, or of its spawn cells where it marks none).
    SpawnRoom,
    /// The learner's own cell.
    OnLearner,
    /// A uniform floor cell of the level other than the goal.
    Anywhere,
    /// A uniform floor cell other than the goal outside the learner's local window (the
    /// (2r+1)x(2r+1) square of `local_radius` r around its cell), whichever view it has.
    OutOfView,
}

/// What the teacher does once it stands on the site it walks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeacherAtGoal {
    /// Stays there for the rest of the episode (a beacon on the goal).
    Stay,
    /// Leaves the board: the teacher plane shows nothing for the rest of the episode.
    Vanish,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeacherConfig {
    /// Probability of a uniformly random action instead of a shortest-path move.
    #[serde(default)]
    pub noise: f64,
    #[serde(default = "default_teacher_goal")]
    pub goal: TeacherGoal,
    #[serde(default = "default_teacher_start")]
    pub start: TeacherStart,
    /// Left out of configs (and so of job ids) at its default, `stay`.
    #[serde(default = "default_teacher_at_goal", skip_serializing_if = "stays_at_goal")]
    pub at_goal: TeacherAtGoal,
    /// The teacher moves on every `every`-th step of the episode (1: every step). Left out of
    /// configs at its default.
    #[serde(default = "one_step", skip_serializing_if = "every_step")]
    pub every: u32,
}

fn default_teacher_goal() -> TeacherGoal {
    TeacherGoal::Same
}

fn default_teacher_start() -> TeacherStart {
    TeacherStart::SpawnRoom
}

fn default_teacher_at_goal() -> TeacherAtGoal {
    TeacherAtGoal::Stay
}

fn stays_at_goal(at_goal: &TeacherAtGoal) -> bool {
    !crate::keys::writing_every_key() && *at_goal == TeacherAtGoal::Stay
}

fn one_step() -> u32 {
    1
}

fn every_step(every: &u32) -> bool {
    !crate::keys::writing_every_key() && *every == 1
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            noise: 0.0,
            goal: TeacherGoal::Same,
            start: TeacherStart::SpawnRoom,
            at_goal: TeacherAtGoal::Stay,
            every: 1,
        }
    }
}

/// Everything that fixes one environment's dynamics and observations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    pub level: Level,
    pub view: View,
    /// Half-width r of the local window (7x7 for r = 3).
    pub local_radius: usize,
    pub channels: Channels,
    pub teacher: TeacherConfig,
    pub step_limit: u32,
}

impl WorldConfig {
    pub fn new(level: Level, view: View, channels: Channels) -> Self {
        Self {
            level,
            view,
            local_radius: 3,
            channels,
            teacher: TeacherConfig::default(),
            step_limit: level.default_step_limit(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::BatchEnv;
    use crate::world::planes::PLANE_TABLE;

    #[test]
    fn a_set_of_planes_has_one_name_whatever_order_or_form_it_is_written_in() {
        for written in ["LAT", "TAL", "[L, A, T]", "L,A,T"] {
            assert_eq!(written.parse::<Channels>(), Ok(Channels::LAT), "{written}");
        }
        let ag: Channels = serde_json::from_str(r#"["A", "G"]"#).unwrap();
        assert_eq!(ag.name(), "AG");
        assert_eq!(serde_json::to_string(&ag).unwrap(), r#""AG""#);
        // The paper's variants serialise as before, so their job ids do not move.
        for (c, name) in Channels::ALL.iter().zip(["LA", "LAG", "LAT", "LAGT"]) {
            assert_eq!(serde_json::to_string(c).unwrap(), format!("\"{name}\""));
        }
        for bad in ["", "LAX", "LAA", "[]"] {
            assert!(bad.parse::<Channels>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn only_the_planes_a_set_names_are_drawn() {
        for view in [View::Global, View::Local] {
            for name in ["AG", "LT", "LAGT", "G"] {
                let channels: Channels = name.parse().unwrap();
                let batch = BatchEnv::new(WorldConfig::new(Level::L1, view, channels), 1, 3);
                let [planes, h, w] = batch.obs_shape();
                let obs = batch.observations();
                for plane in 0..planes {
                    let lit = obs[plane * h * w..(plane + 1) * h * w].iter().any(|&v| v > 0.0);
                    // The teacher may stand outside the local window, so only what is drawn is
                    // checked for it there.
                    let may_be_out_of_sight = view == View::Local && plane == TEACHER;
                    if !may_be_out_of_sight {
                        assert_eq!(
                            lit,
                            channels.shows(plane),
                            "{name} {view:?}: plane {}",
                            PLANE_TABLE[plane].letter
                        );
                    } else if lit {
                        assert!(channels.shows(plane));
                    }
                }
            }
        }
    }
}
