//! An experiment: one fully described training run (`experiments/*.yaml`).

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
        self.curriculum.iter().filter(|s| s.learn).map(|s| s.steps).sum()
    }

    /// Checks what the types cannot; each message names the offending key.
    pub fn validate(&self) -> Result<(), String> {
        if self.curriculum.is_empty() {
            return Err("curriculum: needs at least one stage".into());
        }
        if self.threads == 0 {
            return Err("threads: must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.teacher.noise) {
            return Err(format!(
                "teacher.noise: {} is not a probability",
                self.teacher.noise
            ));
        }
        let l = &self.learner;
        if l.num_envs == 0 || l.t_max == 0 || l.workers == 0 {
            return Err("learner: num_envs, t_max and workers must be at least 1".into());
        }
        if l.learning_rate.is_nan() || l.learning_rate <= 0.0 {
            return Err(format!(
                "learner.learning_rate: {} must be positive",
                l.learning_rate
            ));
        }
        // Each bound keeps the update what it claims to be: a negative clip turns descent into
        // ascent, gamma above 1 grows returns without bound, a negative beta rewards certainty.
        let bounds: [(&str, f32, bool, &str); 6] = [
            (
                "max_grad_norm",
                l.max_grad_norm,
                l.max_grad_norm > 0.0,
                "must be positive",
            ),
            (
                "gamma",
                l.gamma,
                l.gamma > 0.0 && l.gamma <= 1.0,
                "must be in (0, 1]",
            ),
            ("beta", l.beta, l.beta >= 0.0, "must be at least 0"),
            (
                "value_loss_coef",
                l.value_loss_coef,
                l.value_loss_coef > 0.0,
                "must be positive",
            ),
            (
                "rmsprop_alpha",
                l.rmsprop_alpha,
                l.rmsprop_alpha > 0.0 && l.rmsprop_alpha < 1.0,
                "must be in (0, 1)",
            ),
            (
                "rmsprop_epsilon",
                l.rmsprop_epsilon,
                l.rmsprop_epsilon > 0.0,
                "must be positive",
            ),
        ];
        // A NaN fails every comparison, so it fails its bound too.
        if let Some((key, value, _, why)) = bounds.iter().find(|b| !b.2) {
            return Err(format!("learner.{key}: {value} {why}"));
        }
        if self.evaluation.episodes == 0 || self.evaluation.every == 0 {
            return Err("evaluation: every and episodes must be at least 1".into());
        }
        let mut shape = None;
        for (i, stage) in self.curriculum.iter().enumerate() {
            if stage.learn && stage.steps == 0 {
                return Err(format!(
                    "curriculum[{i}].steps: a learning stage needs a positive number of steps"
                ));
            }
            if let Some(p) = stage.masking.iter().find(|p| !(0.0..=1.0).contains(*p)) {
                return Err(format!("curriculum[{i}].masking: {p} is not a probability"));
            }
            if i == 0 && !stage.learn {
                return Err(
                    "curriculum[0].learn: the first stage must learn (there is nothing to evaluate yet)"
                        .into(),
                );
            }
            if stage.step_limit == Some(0) {
                return Err(format!("curriculum[{i}].step_limit: must be at least 1"));
            }
            let world = self.world(stage);
            let this = crate::world::observation::shape(&world, &crate::world::Layout::new(stage.level));
            if (stage.carry || !stage.learn) && shape.is_some_and(|s| s != this) {
                return Err(format!(
                    "curriculum[{i}]: level {} gives observations of shape {this:?}, which a network built for {:?} cannot take; use the local view or `carry: false`",
                    stage.level,
                    shape.unwrap()
                ));
            }
            shape = Some(this);
        }
        Ok(())
    }
}
