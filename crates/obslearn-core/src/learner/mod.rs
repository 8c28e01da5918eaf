//! The learner: an actor-critic network on burn, trained with A2C or A3C.
//!
//! Read top to bottom: `config` (hyper-parameters) -> `model` (network) -> `rollout` (acting)
//! -> `losses` and `optimize` (the update) -> `stage` (what a stage is, what a loop reports) ->
//! `a2c` / `a3c` (the loops) -> `trainer` (a stage with the configured loop), `resume` (a stage
//! resumed part-way) -> `stage_runner` (a curriculum stage whole: training, evaluations, resume
//! points and its rows, for `obslearn train` and a sweep's jobs alike). The fast paths under the network: `host_kernels` (loops and gemm on
//! slices) <- `sparse_trunk` (the trunk from where observations differ), and `lstm_cell` (an
//! LSTM step's element-wise loops) <- `flex_ops` (them as burn operations with their backward);
//! nothing imports in a circle.

pub mod a2c;
pub mod a3c;
pub mod agent;
pub mod backend;
pub mod checkpoint;
pub mod config;
pub mod evaluate;
pub mod flex_ops;
pub mod host_kernels;
pub mod losses;
pub mod lstm_cell;
pub mod mat;
pub mod model;
pub mod numerics;
pub mod optimize;
pub mod portable_gemm;
pub mod portable_loss;
pub mod resume;
pub mod rmsprop;
pub mod rollout;
pub mod sparse_trunk;
pub mod stage;
pub mod stage_runner;
pub mod trainer;

pub use agent::Agent;
pub use backend::Backend;
pub use config::{Algorithm, FastPath, LearnerConfig, NetworkConfig};
pub use numerics::Numerics;
pub use stage::{Progress, StageSpec};
pub use trainer::train_stage;

/// The version of the training arithmetic. A job's id hashes it with the resolved config, so a
/// change that moves any number a job writes (an operation's order of additions, a kernel, the
/// loss, the sampling) must bump it: otherwise a sweep counts runs of the old arithmetic as done.
/// `tests/learner.rs` pins a short run's result to this version to make forgetting it hard.
///
/// 1: everything up to and including the sparse trunk (session 7).
pub const NUMERICS_VERSION: u32 = 1;
