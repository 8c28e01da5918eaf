//! The world of the paper: a multi-room gridworld, a teacher that knows the goal, and the
//! learner's observation planes. Pure: no ML dependency.

pub mod batch;
pub mod config;
pub mod env;
pub mod layout;
pub mod map;
pub mod observation;
pub mod planes;
pub mod reference;
pub mod rng;

pub use batch::{BatchEnv, EpisodeResult};
pub use config::{Channels, TeacherAtGoal, TeacherConfig, TeacherGoal, TeacherStart, View, WorldConfig};
pub use layout::{ACTIONS, Layout, Level};
pub use rng::Rng;
