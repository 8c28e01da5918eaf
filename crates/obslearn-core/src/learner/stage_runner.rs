//! One curriculum stage run whole: train (where the stage learns) with evaluations on a
//! schedule, offer a resume point after each of them, evaluate once more at the end, and hand
//! back the stage's rows. `obslearn train` and a sweep's jobs both run their stages here; what
//! is written where (tables, checkpoints, folders) is the caller's, told through a
//! `StageWatcher`.

use std::collections::VecDeque;

use anyhow::{Result, anyhow};
use burn::prelude::Device;

use super::agent::Agent;
use super::backend;
use super::config::Algorithm;
use super::evaluate::{Behaviour, Evaluation, evaluate};
use super::model::ActorCritic;
use super::resume::StageResume;
use super::rollout::Episode;
use super::stage::{Progress, SaveResume, StageSpec};
use super::trainer::train_stage;
use crate::world::Rng;

/// One stage of a job as the runner needs it.
pub struct StagePlan {
    /// The stage's place in its curriculum: the rows' `stage` and the evaluations' seeds.
    pub index: usize,
    pub spec: StageSpec,
    /// False: an evaluation-only stage (the learner as it came from the stage before).
    pub learn: bool,
    /// How many of the last episodes the watcher's `RecentEpisodes` holds.
    pub recent_episodes: usize,
    pub evaluation: EvaluationPlan,
}

/// When and how a stage evaluates the policy: fresh episodes, no learning, with the teacher
/// shown and, for variants that show it, once more with it hidden.
pub struct EvaluationPlan {
    /// Steps between evaluations during the stage; 0: only the one at its end.
    pub every: u64,
    /// Episodes of each evaluation; 0: none, not even at the end.
    pub episodes: usize,
    /// The job's seed; each evaluation's episodes derive theirs from it.
    pub seed: u64,
}

/// Where a stage starts: at its beginning, or at a resume point.
pub struct StageStart {
    pub resume: Option<StageResume>,
    /// The stage step of the next evaluation due.
    pub next_evaluation: u64,
    /// The job-wide number of the stage's first episode (episodes are numbered over a job).
    pub first_episode: u64,
}

impl StageStart {
    pub fn beginning(plan: &StagePlan, first_episode: u64) -> Self {
        Self {
            resume: None,
            next_evaluation: plan.evaluation.every,
            first_episode,
        }
    }
}

/// One finished training episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeRow {
    pub stage: u32,
    pub level: String,
    pub global_step: u64,
    /// Steps into this stage when the episode ended.
    pub stage_step: u64,
    pub episode: u64,
    pub steps_to_goal: u32,
    pub success: bool,
    pub teacher_masked: bool,
}

/// One evaluation: `episodes` fresh episodes under the current policy.
#[derive(Clone, Debug, PartialEq)]
pub struct EvaluationRow {
    pub stage: u32,
    pub level: String,
    pub global_step: u64,
    /// Whether the teacher's plane was shown (false: masked for every episode).
    pub teacher_shown: bool,
    pub episodes: u32,
    pub mean_steps: f64,
    pub success_rate: f64,
    pub behaviour: Behaviour,
}

/// What a stage produced in this run (a resumed stage's earlier rows are the caller's).
#[derive(Default)]
pub struct StageRows {
    pub episodes: Vec<EpisodeRow>,
    pub evaluations: Vec<EvaluationRow>,
}

/// A stage stopped part-way, at an update boundary.
pub struct ResumePoint<'a> {
    pub stage: usize,
    pub stage_step: u64,
    pub next_evaluation: u64,
    /// Writes the learner and actor state into a folder (`resume::save`).
    pub save: &'a SaveResume<'a>,
    pub rows: &'a StageRows,
}

/// How a stage run ended.
pub enum StageEnd {
    Finished(StageRows),
    /// `StageWatcher::stop_requested` said so; `saved` is whether a resume point was written.
    Stopped {
        stage_step: u64,
        saved: Result<()>,
    },
}

/// What the caller of `run_stage` hears and decides. Every method has a do-nothing default.
pub trait StageWatcher {
    /// After every update, with the stage's last `StagePlan::recent_episodes` training episodes.
    fn update(&mut self, _progress: &Progress, _recent: &RecentEpisodes) {}
    /// After each evaluation.
    fn evaluated(&mut self, _row: &EvaluationRow) {}
    /// Writes a resume point. Offered after each evaluation during the stage, and on a stop,
    /// where the loop can resume part-way (A2C).
    fn save_resume_point(&mut self, _point: &ResumePoint) -> Result<()> {
        Ok(())
    }
    /// Checked after every update: true stops the stage there (a signal), with a resume point.
    fn stop_requested(&mut self) -> bool {
        false
    }
    /// A note for the person running this (e.g. a resume point that could not be written).
    fn say(&mut self, _note: String) {}
}

/// Runs `plan` on `agent` from `start`.
pub fn run_stage(
    agent: &mut Agent,
    plan: &StagePlan,
    start: StageStart,
    watcher: &mut dyn StageWatcher,
) -> Result<StageEnd> {
    let level = plan.spec.world.level.to_string();
    let mut rows = StageRows::default();
    let mut next_evaluation = start.next_evaluation;
    let mut next_episode = start.first_episode;
    let mut stopped = None;
    let device = agent.device.clone();
    // For the evaluations as well as the training, as `train_stage` does for A2C (A3C's own
    // threads need the cores).
    let _busy = (agent.config.algorithm == Algorithm::A2c)
        .then(backend::keep_workers_busy)
        .flatten();
    if plan.learn {
        let mut recent = RecentEpisodes::new(plan.recent_episodes);
        let stage_start = agent.global_step - start.resume.as_ref().map_or(0, |r| r.stage_step);
        train_stage(agent, &plan.spec, start.resume, &mut |p| {
            for e in p.episodes {
                recent.push(e);
                rows.episodes.push(EpisodeRow {
                    stage: plan.index as u32,
                    level: level.clone(),
                    global_step: e.global_step,
                    stage_step: e.global_step - stage_start,
                    episode: next_episode,
                    steps_to_goal: e.result.steps,
                    success: e.result.success,
                    teacher_masked: e.result.teacher_masked,
                });
                next_episode += 1;
            }
            let every = plan.evaluation.every;
            if every > 0 && p.stage_step >= next_evaluation && p.stage_step < plan.spec.steps {
                let due = next_evaluation / every;
                evaluate_into(plan, (p.model, &device), p.global_step, due, &mut rows, watcher);
                next_evaluation += every;
                if let Some(save) = p.save_resume {
                    let point = resume_point(plan, p.stage_step, next_evaluation, save, &rows);
                    if let Err(e) = watcher.save_resume_point(&point) {
                        watcher.say(format!(
                            "could not save a resume point (the stage goes on): {e:#}"
                        ));
                    }
                }
            }
            // After the evaluation due at this update, so that a resumed run evaluates where
            // an uninterrupted one does.
            if watcher.stop_requested() {
                let saved = match p.save_resume {
                    Some(save) => watcher.save_resume_point(&resume_point(
                        plan,
                        p.stage_step,
                        next_evaluation,
                        save,
                        &rows,
                    )),
                    None => Err(anyhow!("this learner resumes from finished stages only")),
                };
                stopped = Some((p.stage_step, saved));
                return false;
            }
            watcher.update(p, &recent);
            true
        })?;
    }
    if let Some((stage_step, saved)) = stopped {
        return Ok(StageEnd::Stopped { stage_step, saved });
    }
    evaluate_into(
        plan,
        (&agent.model, &device),
        agent.global_step,
        FINAL_EVALUATION,
        &mut rows,
        watcher,
    );
    Ok(StageEnd::Finished(rows))
}

/// The evaluation index of a stage's last evaluation, beyond any during the stage.
const FINAL_EVALUATION: u64 = u64::MAX >> 32;

fn resume_point<'a>(
    plan: &StagePlan,
    stage_step: u64,
    next_evaluation: u64,
    save: &'a SaveResume<'a>,
    rows: &'a StageRows,
) -> ResumePoint<'a> {
    ResumePoint {
        stage: plan.index,
        stage_step,
        next_evaluation,
        save,
        rows,
    }
}

/// Evaluation `index` of the stage, teacher shown (and hidden, where the variant shows it).
fn evaluate_into(
    plan: &StagePlan,
    (model, device): (&ActorCritic, &Device),
    global_step: u64,
    index: u64,
    rows: &mut StageRows,
    watcher: &mut dyn StageWatcher,
) {
    if plan.evaluation.episodes == 0 {
        return;
    }
    let acting = burn::module::Module::valid(model);
    let world = &plan.spec.world;
    let hidden_too = world.channels.shows_teacher();
    for teacher_shown in [true, false].into_iter().take(1 + usize::from(hidden_too)) {
        let seed = Rng::derive(plan.evaluation.seed, "eval", (plan.index as u64) << 32 | index).next_u64();
        let e: Evaluation = evaluate(
            &acting,
            device,
            world,
            plan.evaluation.episodes,
            !teacher_shown,
            seed,
        );
        let row = EvaluationRow {
            stage: plan.index as u32,
            level: world.level.to_string(),
            global_step,
            teacher_shown,
            episodes: e.episodes as u32,
            mean_steps: e.mean_steps,
            success_rate: e.success_rate,
            behaviour: e.behaviour,
        };
        watcher.evaluated(&row);
        rows.evaluations.push(row);
    }
}

/// Steps to goal and success of the last `capacity` episodes, for progress lines and tests.
pub struct RecentEpisodes {
    capacity: usize,
    steps: VecDeque<(u32, bool)>,
}

impl RecentEpisodes {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            steps: VecDeque::with_capacity(capacity),
        }
    }

    pub fn push(&mut self, episode: &Episode) {
        if self.steps.len() == self.capacity {
            self.steps.pop_front();
        }
        self.steps
            .push_back((episode.result.steps, episode.result.success));
    }

    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// 0 when there are none (an empty f64 sum is -0.0).
    pub fn mean_steps(&self) -> f64 {
        if self.steps.is_empty() {
            return 0.0;
        }
        self.steps.iter().map(|&(s, _)| f64::from(s)).sum::<f64>() / self.steps.len() as f64
    }

    pub fn success_rate(&self) -> f64 {
        self.steps.iter().filter(|&&(_, ok)| ok).count() as f64 / self.steps.len().max(1) as f64
    }
}
