//! N environments stepped together, with automatic reset, writing one contiguous observation
//! buffer `[N, 4, H, W]` that becomes the learner's input tensor.

use super::config::WorldConfig;
use super::env::Env;
use super::layout::Layout;
use super::observation::{ObservationWriter, Shown, shape};
use super::rng::Rng;

/// One finished episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeResult {
    pub env: usize,
    /// Steps to goal; the step limit for a cut episode.
    pub steps: u32,
    pub success: bool,
    pub teacher_masked: bool,
    /// Where learner and teacher ended (the observations already show the next episode).
    pub final_learner: usize,
    pub final_teacher: usize,
}

pub struct BatchEnv {
    pub layout: Layout,
    pub config: WorldConfig,
    writer: ObservationWriter,
    envs: Vec<Env>,
    shown: Vec<Shown>,
    obs: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    finished: Vec<EpisodeResult>,
    mask_probability: f64,
}

impl BatchEnv {
    /// `n` environments whose random streams all derive from `seed`.
    pub fn new(config: WorldConfig, n: usize, seed: u64) -> Self {
        let layout = Layout::new(config.level);
        let writer = ObservationWriter::new(&config, &layout);
        let envs = (0..n)
            .map(|i| Env::new(Rng::derive(seed, "env", i as u64)))
            .collect();
        let mut batch = Self {
            obs: vec![0.0; n * writer.len()],
            writer,
            layout,
            config,
            envs,
            shown: vec![Shown::default(); n],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            finished: Vec::with_capacity(n),
            mask_probability: 0.0,
        };
        batch.reset_all();
        batch
    }

    /// Starts a fresh episode in every environment.
    pub fn reset_all(&mut self) {
        for env in &mut self.envs {
            env.reset(&self.layout, &self.config, self.mask_probability);
        }
        self.redraw();
    }

    /// Writes every observation from scratch.
    fn redraw(&mut self) {
        let len = self.writer.len();
        for ((env, shown), obs) in self
            .envs
            .iter()
            .zip(&mut self.shown)
            .zip(self.obs.chunks_mut(len))
        {
            self.writer.write_full(&self.layout, env, obs, shown);
        }
    }

    /// Probability that the teacher's plane is hidden, drawn per episode from the next reset on.
    pub fn set_mask_probability(&mut self, p: f64) {
        self.mask_probability = p;
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// `[planes, height, width]` of one observation.
    pub fn obs_shape(&self) -> [usize; 3] {
        shape(&self.config, &self.layout)
    }

    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Whether each environment's episode ended on the last step (it has already been reset).
    pub fn dones(&self) -> &[bool] {
        &self.dones
    }

    /// Episodes that ended on the last step.
    pub fn finished(&self) -> &[EpisodeResult] {
        &self.finished
    }

    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Puts back environments saved with `envs()` (same count) mid-episode, and redraws their
    /// observations, so stepping continues exactly as it would have.
    pub fn restore(&mut self, envs: Vec<Env>) -> Result<(), String> {
        if envs.len() != self.envs.len() {
            return Err(format!(
                "{} saved environments for a batch of {}",
                envs.len(),
                self.envs.len()
            ));
        }
        self.envs = envs;
        self.redraw();
        Ok(())
    }

    pub fn writer(&self) -> &ObservationWriter {
        &self.writer
    }

    /// Steps every environment with its action; finished ones start a new episode at once, so
    /// the observations always show the state the next action is taken in. Allocation-free.
    pub fn step(&mut self, actions: &[usize]) {
        assert_eq!(actions.len(), self.envs.len(), "one action per environment");
        self.finished.clear();
        let len = self.writer.len();
        let items = self
            .envs
            .iter_mut()
            .zip(&mut self.shown)
            .zip(self.obs.chunks_mut(len));
        for (i, ((env, shown), obs)) in items.enumerate() {
            let result = env.step(&self.layout, &self.config, actions[i]);
            self.rewards[i] = result.reward;
            self.dones[i] = result.done;
            if result.done {
                self.finished.push(EpisodeResult {
                    env: i,
                    steps: env.steps,
                    success: result.reached_goal,
                    teacher_masked: env.teacher_masked,
                    final_learner: env.learner,
                    final_teacher: env.teacher,
                });
                env.reset(&self.layout, &self.config, self.mask_probability);
            }
            self.writer.update(&self.layout, env, obs, shown);
        }
    }
}
