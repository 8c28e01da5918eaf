//! Asynchronous advantage actor-critic (A3C, Mnih et al. 2016): `workers` actor-learner
//! threads, each with its own environments and a local copy of the network, compute gradients
//! on their own unrolls and apply them to the shared parameters with shared RMSProp statistics.
//!
//! Not bit-reproducible: the order in which workers' updates land depends on the scheduler.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, mpsc};
use std::time::Instant;

use anyhow::{Result, anyhow};
use burn::module::Module;

use super::agent::Agent;
use super::optimize::{UpdateStats, clipped_gradients, rmsprop, rollout_loss};
use super::rollout::{Episode, Rollout};
use super::stage::{Progress, StageSpec, stage_actor};

enum Report {
    Update(Vec<Episode>, UpdateStats),
    Failed(String),
}

pub fn train(
    agent: &mut Agent,
    stage: &StageSpec,
    on_update: &mut dyn FnMut(&Progress) -> bool,
) -> Result<()> {
    let start_step = agent.global_step;
    let steps_taken = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let actors = (0..agent.config.workers as u64)
        .map(|i| stage_actor(agent, stage, i))
        .collect::<Result<Vec<_>>>()?;
    let shared = Mutex::new((
        agent.model.clone(),
        std::mem::replace(&mut agent.optimizer, rmsprop(&agent.config)),
    ));
    let (config, train_device) = (agent.config.clone(), agent.train_device.clone());
    let (sender, receiver) = mpsc::channel();
    let started = Instant::now();
    let mut failure = None;

    std::thread::scope(|scope| {
        for mut actor in actors {
            let (shared, steps_taken, stop, sender, config) =
                (&shared, &steps_taken, &stop, sender.clone(), &config);
            let train_device = train_device.clone();
            scope.spawn(move || {
                let (mut rollout, mut returns, mut episodes) = (Rollout::default(), Vec::new(), Vec::new());
                while !stop.load(Ordering::Relaxed) && steps_taken.load(Ordering::Relaxed) < stage.steps {
                    let fraction = steps_taken.load(Ordering::Relaxed) as f64 / stage.steps as f64;
                    actor.env.set_mask_probability(stage.mask_probability(fraction));
                    let local = shared.lock().expect("shared parameters").0.clone();
                    let mut step = start_step + steps_taken.load(Ordering::Relaxed);
                    episodes.clear();
                    // Each worker recomputes the forward pass in its loss: keeping acting's would
                    // build autodiff graphs in several threads at once (see below).
                    actor.collect(
                        &local.valid(),
                        None,
                        config.t_max,
                        &mut rollout,
                        &mut episodes,
                        &mut step,
                    );
                    steps_taken.fetch_add((rollout.batch * rollout.steps) as u64, Ordering::Relaxed);
                    let stats = {
                        // Gradients are taken one worker at a time: concurrent backward passes in
                        // one process were seen to interfere inside burn's autodiff. Acting stays
                        // parallel, and each gradient still comes from the worker's own, possibly
                        // stale, copy of the parameters, as in A3C.
                        let mut guard = shared.lock().expect("shared parameters");
                        let (loss, mut stats) =
                            rollout_loss(&local, &mut rollout, config, &train_device, &mut returns);
                        if !stats.policy_loss.is_finite() || !stats.value_loss.is_finite() {
                            let _ = sender.send(Report::Failed(format!(
                                "the loss became non-finite at step {step}"
                            )));
                            break;
                        }
                        let (grads, norm) = clipped_gradients(loss, &local, config.max_grad_norm);
                        // A NaN norm would skip the clip and apply the step.
                        if !norm.is_finite() {
                            let _ = sender.send(Report::Failed(format!(
                                "the gradient norm became {norm} at step {step}"
                            )));
                            break;
                        }
                        stats.grad_norm = norm;
                        let (model, optimizer) = &mut *guard;
                        *model = optimizer.step(config.learning_rate, model.clone(), grads);
                        stats
                    };
                    if sender.send(Report::Update(episodes.clone(), stats)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(sender);
        for report in receiver {
            match report {
                Report::Update(episodes, stats) => {
                    agent.updates += 1;
                    let stage_step = steps_taken.load(Ordering::Relaxed);
                    let model = shared.lock().expect("shared parameters").0.clone();
                    let progress = Progress {
                        global_step: start_step + stage_step,
                        stage_step,
                        episodes: &episodes,
                        stats,
                        steps_per_second: stage_step as f64 / started.elapsed().as_secs_f64(),
                        model: &model,
                        save_resume: None,
                    };
                    if !on_update(&progress) {
                        stop.store(true, Ordering::Relaxed);
                    }
                }
                Report::Failed(why) => {
                    stop.store(true, Ordering::Relaxed);
                    failure = Some(why);
                }
            }
        }
    });
    let (model, optimizer) = shared.into_inner().expect("workers finished");
    agent.model = model;
    agent.optimizer = optimizer;
    agent.global_step = start_step + steps_taken.load(Ordering::Relaxed);
    failure.map_or(Ok(()), |why| Err(anyhow!(why)))
}
