//! An experiment: one fully described training run (`experiments/*.yaml`).

use obslearn_core::invalid;
use obslearn_core::keys::InvalidKey;
use serde::{Deserialize, Serialize};

use crate::learner::{Backend, LearnerConfig};
use crate::world::{Channels, Level, TeacherConfig, View, WorldConfig};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    #[serde(default = "default_view")]
    pub view: View,
    /// Half-width of the local window.
    #[serde(default = "default_radius")]
    pub local_radius: usize,
    /// Observation variant: LA, LAG, LAT or LAGT.
    pub channels: Channels,
    #[serde(default)]
    pub teacher: TeacherConfig,
    /// Stages run in order; weights carry over unless a stage says `carry: false`.
    pub curriculum: Vec<Stage>,
    #[serde(default)]
    pub learner: LearnerConfig,
    #[serde(default)]
    pub evaluation: EvaluationConfig,
    /// Recorded evaluation episodes at the end of every stage (rerun `.rrd` in the job folder).
    #[serde(default = "default_recorded")]
    pub recorded_episodes: usize,
    /// CPU threads of this job's backend.
    #[serde(default = "default_threads")]
    pub threads: usize,
    #[serde(default = "default_backend")]
    pub backend: Backend,
    /// Set per job by the sweep.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    pub level: Level,
    /// Environment steps of training (ignored by an evaluation-only stage).
    #[serde(default)]
    pub steps: u64,
    /// Teacher-masking probabilities, each held for an equal share of the stage.
    #[serde(default)]
    pub masking: Vec<f64>,
    /// Continue from the previous stage's weights (false: start from a fresh network).
    #[serde(default = "yes")]
    pub carry: bool,
    /// false: no learning, only evaluation (zero-shot transfer).
    #[serde(default = "yes")]
    pub learn: bool,
    /// Episode step limit; the level's default when absent.
    #[serde(default)]
    pub step_limit: Option<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Evaluate every this many environment steps of a stage (and at its end).
    pub every: u64,
    /// Episodes per evaluation, with the teacher shown and again with it masked.
    pub episodes: usize,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            every: 100_000,
            episodes: 100,
        }
    }
}

fn default_view() -> View {
    View::Global
}
fn default_radius() -> usize {
    3
}
fn default_recorded() -> usize {
    2
}
fn default_threads() -> usize {
    1
}
fn default_backend() -> Backend {
    Backend::Flex
}
fn default_seed() -> u64 {
    1
}
fn yes() -> bool {
    true
}

/// A stage's steps at most: ten thousand times the paper's million, and a sum over any
/// curriculum that cannot overflow.
pub const MAX_STAGE_STEPS: u64 = 10_000_000_000;
const MAX_STEP_LIMIT: u32 = 1_000_000;

impl Experiment {
    pub fn world(&self, stage: &Stage) -> WorldConfig {
        let mut world = WorldConfig::new(stage.level, self.view, self.channels);
        world.local_radius = self.local_radius;
        world.teacher = self.teacher.clone();
        world.step_limit = stage.step_limit.unwrap_or(stage.level.default_step_limit());
        world
    }

    /// Training steps over all stages.
    pub fn total_steps(&self) -> u64 {
        self.steps_before(self.curriculum.len())
    }

    /// Training steps of the first `stages` stages.
    pub fn steps_before(&self, stages: usize) -> u64 {
        self.curriculum[..stages]
            .iter()
            .filter(|s| s.learn)
            .map(|s| s.steps)
            .sum()
    }

    /// Checks what the types cannot; each message names the offending key.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        if self.curriculum.is_empty() {
            return Err(invalid!("curriculum", "needs at least one stage"));
        }
        // (key, value, lowest, highest): far beyond any sensible run, so that a typo is refused
        // with its key instead of aborting or never ending every job.
        let sizes = [
            ("threads", self.threads as u64, 1, 1024),
            ("local_radius", self.local_radius as u64, 1, 50),
            ("recorded_episodes", self.recorded_episodes as u64, 0, 10_000),
            (
                "evaluation.episodes",
                self.evaluation.episodes as u64,
                1,
                1_000_000,
            ),
            ("evaluation.every", self.evaluation.every, 1, MAX_STAGE_STEPS),
        ];
        if let Some((key, value, low, high)) = sizes.iter().find(|s| !(s.2..=s.3).contains(&s.1)) {
            return Err(invalid!("{key}", "{value} is outside {low}..={high}"));
        }
        if self.learner.numerics == crate::learner::Numerics::Portable
            && self.backend != crate::learner::Backend::Flex
        {
            return Err(invalid!(
                "learner.numerics",
                "portable runs on the flex backend only (backend is {:?})",
                self.backend
            ));
        }
        if !(1..=1000).contains(&self.teacher.every) {
            return Err(invalid!(
                "teacher.every",
                "{} is outside 1..=1000",
                self.teacher.every
            ));
        }
        if self.teacher.start == crate::world::TeacherStart::OutOfView
            && let Some(stage) = self
                .curriculum
                .iter()
                .find(|s| !out_of_view_room(s.level, self.local_radius))
        {
            return Err(invalid!(
                "teacher.start",
                "out_of_view: on level {}, a learner's {}x{} window can cover all but one floor cell, leaving the teacher nowhere to start",
                stage.level,
                2 * self.local_radius + 1,
                2 * self.local_radius + 1
            ));
        }
        if self.teacher.goal == crate::world::TeacherGoal::Opposite
            && let Some((stage, (row, col))) = self.curriculum.iter().find_map(|s| {
                let layout = crate::world::Layout::new(s.level);
                let lone = (0..layout.goal_sites.len()).find(|&site| layout.opposite_site[site] == site)?;
                Some((s.level, layout.row_col(layout.goal_sites[lone])))
            })
        {
            return Err(invalid!(
                "teacher.goal",
                "opposite: on level {stage}, the goal site at line {}, column {} of the map has no other site in its room (doors bound rooms), so the teacher would walk to the goal itself",
                row + 1,
                col + 1
            ));
        }
        if !(0.0..=1.0).contains(&self.teacher.noise) {
            return Err(invalid!(
                "teacher.noise",
                "{} is not a probability",
                self.teacher.noise
            ));
        }
        self.learner.validate()?;
        let mut shape = None;
        for (i, stage) in self.curriculum.iter().enumerate() {
            if stage.learn && stage.steps == 0 {
                return Err(invalid!(
                    "curriculum[{i}].steps",
                    "a learning stage needs a positive number of steps"
                ));
            }
            if let Some(p) = stage.masking.iter().find(|p| !(0.0..=1.0).contains(*p)) {
                return Err(invalid!("curriculum[{i}].masking", "{p} is not a probability"));
            }
            if i == 0 && !stage.learn {
                return Err(invalid!(
                    "curriculum[0].learn",
                    "the first stage must learn (there is nothing to evaluate yet)"
                ));
            }
            if stage.steps > MAX_STAGE_STEPS {
                return Err(invalid!(
                    "curriculum[{i}].steps",
                    "{} is more than {MAX_STAGE_STEPS}",
                    stage.steps
                ));
            }
            if let Some(limit) = stage.step_limit.filter(|l| !(1..=MAX_STEP_LIMIT).contains(l)) {
                return Err(invalid!(
                    "curriculum[{i}].step_limit",
                    "{limit} is outside 1..={MAX_STEP_LIMIT}"
                ));
            }
            let world = self.world(stage);
            let this = crate::world::observation::shape(&world, &crate::world::Layout::new(stage.level));
            if (stage.carry || !stage.learn) && shape.is_some_and(|s| s != this) {
                return Err(invalid!(
                    "curriculum[{i}]",
                    "level {} gives observations of shape {this:?}, which a network built for {:?} cannot take; use the local view or `carry: false`",
                    stage.level,
                    shape.unwrap()
                ));
            }
            shape = Some(this);
        }
        self.check_memory()
    }

    /// The experiment as JSON with every key present, also those its serialisation (and so its
    /// job id) leaves out at their defaults: what the axes and `--set` may set.
    pub fn settable_json(&self) -> serde_json::Value {
        crate::learner::config::with_every_key(|| serde_json::to_value(self))
            .expect("a serialisable experiment")
    }

    /// Refuses a run whose memory, estimated from its sizes, exceeds `MAX_JOB_BYTES`: keys each
    /// within bounds can still multiply past any machine (a wide network on many environments),
    /// which would abort every job on its first allocation. The message leads with the key of
    /// the largest part, so that its line is found.
    fn check_memory(&self) -> Result<(), InvalidKey> {
        let l = &self.learner;
        let n = &l.network;
        let mut largest = [0u64; 3];
        for stage in &self.curriculum {
            let [planes, h, w] =
                crate::world::observation::shape(&self.world(stage), &crate::world::Layout::new(stage.level))
                    .map(|d| d as u64);
            let stride = n.conv2_stride as u64;
            let out = ((h - 1) / stride + 1) * ((w - 1) / stride + 1);
            let (c1, c2, hidden, memory) = (
                n.conv1_channels as u64,
                n.conv2_channels as u64,
                n.hidden as u64,
                l.memory as u64,
            );
            let parameters = 9 * planes * c1
                + 9 * c1 * c2
                + c2 * out * hidden
                + 4 * memory * (hidden + memory)
                + 5 * hidden.max(memory);
            // Per image: the observation, both convolutions' outputs and the gathered patches
            // of the second, the fc and LSTM activations.
            let per_image = planes * h * w + c1 * h * w + 9 * c1 * h * w + c2 * out + hidden + 6 * memory;
            let floats = [
                // weights, gradients, RMSProp's average, the acting copy, each A3C worker's copy
                (4 + l.workers as u64) * parameters,
                // one update's unroll, forward and backward
                2 * (l.num_envs * l.t_max) as u64 * per_image,
                // an evaluation runs all its episodes at once, forward only
                self.evaluation.episodes as u64 * per_image,
            ];
            for (most, part) in largest.iter_mut().zip(floats) {
                *most = (*most).max(part.saturating_mul(4));
            }
        }
        let total: u64 = largest.iter().fold(0u64, |a, b| a.saturating_add(*b));
        if total <= MAX_JOB_BYTES {
            return Ok(());
        }
        let gib = |bytes: u64| bytes as f64 / (1u64 << 30) as f64;
        let keys = [
            "learner.network.hidden (the network's parameters)",
            "learner.num_envs (times t_max: one update's unroll)",
            "evaluation.episodes (run at once)",
        ];
        let (part, key) = largest
            .iter()
            .zip(keys)
            .max_by_key(|(bytes, _)| **bytes)
            .expect("three parts");
        Err(invalid!(
            "{key}",
            "the run would need about {:.0} GiB, {:.0} of them here, over the bound of {:.0} GiB per job",
            gib(total),
            gib(*part),
            gib(MAX_JOB_BYTES)
        ))
    }
}

/// The most memory a job may need (estimated by `Experiment::check_memory`): far beyond any
/// run of the paper's (tens of MB), within a large machine's.
const MAX_JOB_BYTES: u64 = 64 << 30;

/// Whether on `level`, from every spawn cell, at least two floor cells lie outside the window
/// of `radius` (so a teacher starting out of view has a cell other than the goal).
fn out_of_view_room(level: crate::world::Level, radius: usize) -> bool {
    let layout = crate::world::Layout::new(level);
    layout.spawn_cells.iter().all(|&spawn| {
        let (sr, sc) = layout.row_col(spawn);
        (0..layout.cells())
            .filter(|&c| {
                let (r, col) = layout.row_col(c);
                !layout.wall[c] && (r.abs_diff(sr) > radius || col.abs_diff(sc) > radius)
            })
            .count()
            >= 2
    })
}
