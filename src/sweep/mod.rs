//! Sweeps and jobs: YAML experiments expand into jobs with stable ids; jobs run locally (a
//! pool of child processes) or under any scheduler through `obslearn run-job`.

pub mod collect;
pub mod experiment;
pub mod folder;
pub mod job;
pub mod launcher;
pub mod reuse;
pub mod slurm;
pub mod spec;

pub use experiment::Experiment;
pub use spec::{Job, Sweep, load_experiment, load_experiment_job, load_sweep, load_sweep_with};
