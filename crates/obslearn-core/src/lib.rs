//! The core of obslearn: `world` (the paper's gridworld, pure: no ML dependency) -> `learner`
//! (A2C/A3C on burn), and `atomic` (files written whole or not at all, for checkpoints and
//! results). The harness (sweeps, results, reports, recordings: the `obslearn` crate)
//! re-exports all three, so `obslearn::world` and `obslearn::learner` are these.

pub mod atomic;
pub mod keys;
pub mod learner;
pub mod world;
