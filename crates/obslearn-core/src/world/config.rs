//! What a world is made of, as the experiment files spell it.

use serde::{Deserialize, Serialize};

use super::layout::Level;
use super::planes::{GOAL, PLANE_TABLE, TEACHER};

/// Which observation planes the learner sees: L walls, A itself, T teacher, G goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Channels {
    LA,
    LAG,
    LAT,
    LAGT,
}

impl Channels {
    pub const ALL: [Channels; 4] = [Channels::LA, Channels::LAG, Channels::LAT, Channels::LAGT];

    /// The variant's name: the letters of the planes it shows (`planes::PLANE_TABLE`).
    pub fn name(self) -> &'static str {
        match self {
            Channels::LA => "LA",
            Channels::LAG => "LAG",
            Channels::LAT => "LAT",
            Channels::LAGT => "LAGT",
        }
    }

    /// Whether the variant shows plane `plane` (an index of `planes::PLANE_TABLE`).
    pub fn shows(self, plane: usize) -> bool {
        self.name().contains(PLANE_TABLE[plane].letter)
    }

    pub fn shows_goal(self) -> bool {
        self.shows(GOAL)
    }

    pub fn shows_teacher(self) -> bool {
        self.shows(TEACHER)
    }
}

impl std::fmt::Display for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Channels {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Channels::ALL
            .into_iter()
            .find(|c| c.to_string() == s)
            .ok_or_else(|| format!("unknown channels `{s}` (expected LA, LAG, LAT or LAGT)"))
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeacherStart {
    /// A uniform cell of the spawn room other than the goal.
    SpawnRoom,
    /// The learner's own cell.
    OnLearner,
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
}

fn default_teacher_goal() -> TeacherGoal {
    TeacherGoal::Same
}

fn default_teacher_start() -> TeacherStart {
    TeacherStart::SpawnRoom
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            noise: 0.0,
            goal: TeacherGoal::Same,
            start: TeacherStart::SpawnRoom,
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
