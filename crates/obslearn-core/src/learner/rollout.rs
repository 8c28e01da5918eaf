//! Acting: step a batch of environments for `t_max` steps with the current policy and keep
//! what the update needs. Buffers are reused across unrolls.

use burn::prelude::*;
use burn::tensor::activation::relu;

use super::flex_ops::TrunkCache;
use super::model::{ActorCritic, LstmState};
use crate::world::env::Env;
use crate::world::{ACTIONS, BatchEnv, EpisodeResult, Rng};

/// One unroll of `t_max` steps over `batch` environments, stored time-major.
#[derive(Default)]
pub struct Rollout {
    pub batch: usize,
    pub steps: usize,
    pub observations: Vec<f32>,
    pub actions: Vec<i64>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    /// LSTM state before the first step (already reset where an episode had just ended).
    pub initial_state: Option<LstmState>,
    /// Value of the state after the last step, for bootstrapping.
    pub bootstrap: Vec<f32>,
    /// Acting's forward pass of each step, for the update to reuse; incomplete when acting ran
    /// without the training network or the sparse trunk ran (see `Actor::policy`).
    pub kept: Vec<KeptStep>,
}

/// One acting step's forward pass up to the features, computed with the training weights.
pub struct KeptStep {
    /// The convolutions' output `[batch, flat]`, tracked on the autodiff device.
    pub convolutions: Tensor<2>,
    /// The fully connected layer's output before its activation, `[batch, hidden]`, plain.
    pub fully_connected: Tensor<2>,
}

/// A finished episode with the training step it ended on.
#[derive(Clone, Copy, Debug)]
pub struct Episode {
    pub global_step: u64,
    pub result: EpisodeResult,
}

/// Environments, the recurrent state carried across unrolls, and the action-sampling stream.
pub struct Actor {
    pub env: BatchEnv,
    pub state: Option<LstmState>,
    rng: Rng,
    actions: Vec<usize>,
    device: Device,
    /// The sparse trunk's reference pass, for the steps of one unroll (same weights).
    trunk_cache: TrunkCache,
}

/// What an actor carries from one unroll to the next, for resuming a stage part-way.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct ActorState {
    envs: Vec<Env>,
    rng: Rng,
    /// LSTM hidden and cell state, row-major `[batch, memory]`.
    lstm: Option<(Vec<f32>, Vec<f32>)>,
}

/// Sets rows of the LSTM state to zero where `dones` is true (a new episode starts there).
pub fn reset_finished(state: Option<LstmState>, dones: &[bool], device: &Device) -> Option<LstmState> {
    let state = state?;
    if !dones.iter().any(|&d| d) {
        return Some(state);
    }
    let keep: Vec<f32> = dones.iter().map(|&d| if d { 0.0 } else { 1.0 }).collect();
    let keep = Tensor::<1>::from_floats(keep.as_slice(), device).unsqueeze_dim::<2>(1);
    Some(LstmState {
        hidden: state.hidden * keep.clone(),
        cell: state.cell * keep,
    })
}

impl Actor {
    /// `model` gives the initial LSTM state; `device` is the plain (non-autodiff) device.
    pub fn new(env: BatchEnv, model: &ActorCritic, rng: Rng, device: &Device) -> Self {
        let n = env.len();
        Self {
            state: model.zero_state(n, device),
            env,
            rng,
            actions: vec![0; n],
            device: device.clone(),
            trunk_cache: TrunkCache::default(),
        }
    }

    /// Policy and value of the current observations; advances the LSTM state. With `keep`,
    /// where the dense trunk runs, the convolutions run on the training network (the same
    /// weights as `model`, tracked) and the forward pass is pushed for the update.
    fn policy(&mut self, model: &ActorCritic, keep: Option<Keep>) -> (Vec<f32>, Vec<f32>) {
        let observations = self.env.observations();
        let sparse = model.runs_sparse_trunk(observations);
        let features = match keep {
            // The update recomputes the sparse trunk on the whole unroll, which costs less than
            // keeping per-step graphs.
            Some((training, kept)) if !sparse => {
                let convolutions = training.convolutions(observations);
                let fully_connected = model.fully_connected(convolutions.clone().inner());
                kept.push(KeptStep {
                    convolutions,
                    fully_connected: fully_connected.clone(),
                });
                relu(fully_connected)
            }
            _ => model.features_cached(observations, sparse, &mut self.trunk_cache),
        };
        let (x, state) = model.recur(features, self.state.take());
        self.state = state;
        let (logits, value) = model.heads(x);
        let probs = model.probabilities(logits);
        (probs, value.into_data().try_to_vec::<f32>().expect("f32 values"))
    }

    /// Samples one action per environment from `model`'s policy and steps the environments;
    /// returns the action probabilities `[n * 4]` and values `[n]` the actions were drawn from.
    pub fn act(&mut self, model: &ActorCritic) -> (Vec<f32>, Vec<f32>) {
        self.act_keeping(model, None)
    }

    fn act_keeping(&mut self, model: &ActorCritic, keep: Option<Keep>) -> (Vec<f32>, Vec<f32>) {
        let (probs, values) = self.policy(model, keep);
        for (b, action) in self.actions.iter_mut().enumerate() {
            *action = sample(&probs[b * ACTIONS..(b + 1) * ACTIONS], self.rng.unit() as f32);
        }
        self.env.step(&self.actions);
        self.state = reset_finished(self.state.take(), self.env.dones(), &self.device);
        (probs, values)
    }

    pub fn save_state(&self) -> ActorState {
        let rows = |t: &Tensor<2>| t.clone().into_data().try_to_vec::<f32>().expect("f32 state");
        ActorState {
            envs: self.env.envs().to_vec(),
            rng: self.rng.clone(),
            lstm: self.state.as_ref().map(|s| (rows(&s.hidden), rows(&s.cell))),
        }
    }

    /// Continues from `saved`, an actor of the same batch size and network.
    pub fn restore_state(&mut self, saved: ActorState) -> Result<(), String> {
        self.env.restore(saved.envs)?;
        self.rng = saved.rng;
        self.state = match (self.state.take(), saved.lstm) {
            (None, None) => None,
            (Some(current), Some((hidden, cell))) => {
                let dims = current.hidden.dims();
                if hidden.len() != dims[0] * dims[1] || cell.len() != hidden.len() {
                    return Err(format!(
                        "a saved LSTM state of {} values for {dims:?}",
                        hidden.len()
                    ));
                }
                let tensor = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, dims), &self.device);
                Some(LstmState {
                    hidden: tensor(hidden),
                    cell: tensor(cell),
                })
            }
            _ => return Err("the saved actor and this network disagree on having an LSTM".into()),
        };
        Ok(())
    }

    /// The actions of the last `act`.
    pub fn actions(&self) -> &[usize] {
        &self.actions
    }

    /// Steps the environments `t_max` times with `model` (a validation copy) into `rollout`,
    /// pushing finished episodes to `episodes`; `global_step` counts environment steps. With
    /// `training`, the autodiff network `model` was copied from, acting's forward passes are
    /// kept in `rollout.kept` for the update.
    pub fn collect(
        &mut self,
        model: &ActorCritic,
        training: Option<&ActorCritic>,
        t_max: usize,
        rollout: &mut Rollout,
        episodes: &mut Vec<Episode>,
        global_step: &mut u64,
    ) {
        let n = self.env.len();
        rollout.batch = n;
        rollout.steps = t_max;
        rollout.observations.clear();
        rollout.actions.clear();
        rollout.rewards.clear();
        rollout.dones.clear();
        rollout.kept.clear();
        // A new acting copy of the network: the last unroll's reference pass is stale.
        self.trunk_cache = TrunkCache::default();
        rollout.initial_state = self.state.clone();
        for _ in 0..t_max {
            rollout.observations.extend_from_slice(self.env.observations());
            self.act_keeping(model, training.map(|training| (training, &mut rollout.kept)));
            *global_step += n as u64;
            rollout.actions.extend(self.actions.iter().map(|&a| a as i64));
            rollout.rewards.extend_from_slice(self.env.rewards());
            rollout.dones.extend_from_slice(self.env.dones());
            episodes.extend(self.env.finished().iter().map(|&result| Episode {
                global_step: *global_step,
                result,
            }));
        }
        // The bootstrap forward must not advance the carried state.
        let saved = self.state.clone();
        rollout.bootstrap = self.policy(model, None).1;
        self.state = saved;
    }
}

/// The training network and where to keep acting's forward passes.
type Keep<'a> = (&'a ActorCritic, &'a mut Vec<KeptStep>);

/// Inverse-CDF sampling from `probs` with a uniform `u`.
pub fn sample(probs: &[f32], u: f32) -> usize {
    let mut acc = 0.0;
    for (a, &p) in probs.iter().enumerate() {
        acc += p;
        if u < acc {
            return a;
        }
    }
    probs.len() - 1
}
