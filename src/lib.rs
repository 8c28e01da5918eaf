//! obslearn: reproduces "Observational Learning by Reinforcement Learning" (Borsa, Piot, Munos,
//! Pietquin, 2017). The flow: `world` (the gridworld, pure) -> `learner` (A2C/A3C on burn).

pub mod atomic;
pub mod bench;
pub mod commands;
pub mod learner;
pub mod provenance;
pub mod recording;
pub mod report;
pub mod results;
pub mod shipped;
pub mod sweep;
pub mod world;
