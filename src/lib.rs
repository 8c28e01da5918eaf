//! obslearn: reproduces "Observational Learning by Reinforcement Learning" (Borsa, Piot, Munos,
//! Pietquin, 2017). The flow: `world` (the gridworld, pure) -> `learner` (A2C/A3C on burn), both
//! in the `obslearn-core` crate (crates/obslearn-core) and re-exported here -> `sweep` (jobs,
//! folders, launchers) -> `results` (the tables) -> `report` (figures, checks) and `recording`.

pub use obslearn_core::{atomic, learner, world};

pub mod bench;
pub mod cli;
pub mod commands;
pub mod files;
pub mod provenance;
pub mod recording;
pub mod report;
pub mod results;
pub mod shipped;
pub mod sweep;
pub mod values;
pub mod viewer;
