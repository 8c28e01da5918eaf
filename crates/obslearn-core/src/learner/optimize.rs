//! The update: loss over an unroll, global gradient-norm clipping, RMSProp step.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use super::config::LearnerConfig;
use super::losses::{actor_critic_terms, n_step_returns, portable_terms};
use super::model::{ActorCritic, LstmState};
use super::numerics::Numerics;
use super::portable_loss::Targets;
use super::rmsprop::{FusedRmsProp, contiguous, flex_tensor};
use super::rollout::{Rollout, reset_finished};

/// RMSProp as in A3C: smoothing `alpha`, no momentum (`rmsprop.rs`).
pub fn rmsprop(config: &LearnerConfig) -> ModuleOptimizer {
    ModuleOptimizer::from(FusedRmsProp::new(config.rmsprop_alpha, config.rmsprop_epsilon))
}

/// Scalars of one update, for logs.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpdateStats {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub grad_norm: f32,
}

/// The loss of `rollout` under `model` (on the autodiff device) and its scalars.
pub fn rollout_loss(
    model: &ActorCritic,
    rollout: &mut Rollout,
    config: &LearnerConfig,
    device: &Device,
    returns: &mut Vec<f32>,
) -> (Tensor<1>, UpdateStats) {
    let (t_max, batch) = (rollout.steps, rollout.batch);
    let n = t_max * batch;
    n_step_returns(
        &rollout.rewards,
        &rollout.dones,
        &rollout.bootstrap,
        config.gamma,
        returns,
    );
    let features = if rollout.kept.len() < t_max {
        rollout.kept.clear();
        model.features(&rollout.observations)
    } else {
        let (convolutions, fully_connected) = rollout
            .kept
            .drain(..)
            .map(|kept| (kept.convolutions, kept.fully_connected))
            .unzip();
        model.features_known(Tensor::cat(convolutions, 0), Tensor::cat(fully_connected, 0))
    };
    let x = match rollout.initial_state.clone() {
        None => features,
        Some(initial) => {
            // Replay the LSTM over the unroll, resetting where an episode ended one step before.
            let width = features.dims()[1];
            let features = features.reshape([t_max, batch, width]);
            // The acting copy kept the state on the plain device; the replay runs under autodiff.
            let mut state = Some(LstmState {
                hidden: initial.hidden.to_device(device).detach(),
                cell: initial.cell.to_device(device).detach(),
            });
            let mut hidden = Vec::with_capacity(t_max);
            for t in 0..t_max {
                if t > 0 {
                    state = reset_finished(state, &rollout.dones[(t - 1) * batch..t * batch], device);
                }
                let x_t = features
                    .clone()
                    .slice([t..t + 1, 0..batch, 0..width])
                    .reshape([batch, width]);
                let (h, next) = model.recur(x_t, state);
                hidden.push(h);
                state = next;
            }
            Tensor::cat(hidden, 0)
        }
    };
    let (logits, values) = model.heads(x);
    let terms = match model.numerics() {
        Numerics::Native => {
            let actions = Tensor::<1, Int>::from_data(TensorData::new(rollout.actions.clone(), [n]), device);
            let returns = Tensor::<1>::from_data(TensorData::new(returns.clone(), [n]), device);
            actor_critic_terms(logits, values, actions, returns)
        }
        Numerics::Portable => {
            let targets = Targets {
                actions: rollout.actions.iter().map(|&a| a as usize).collect(),
                returns: returns.clone(),
            };
            portable_terms(logits, values, targets)
        }
    };
    let stats = UpdateStats {
        policy_loss: terms.policy.clone().into_scalar::<f32>(),
        value_loss: terms.value.clone().into_scalar::<f32>(),
        entropy: terms.entropy.clone().into_scalar::<f32>(),
        grad_norm: 0.0,
    };
    (terms.total(config.value_loss_coef, config.beta), stats)
}

/// Gradients of `loss` with respect to `model`, clipped to a global L2 norm of `max_norm` (as
/// in A3C; burn's own clipping is per tensor). Returns the norm before clipping.
pub fn clipped_gradients(loss: Tensor<1>, model: &ActorCritic, max_norm: f32) -> (GradientsParams, f32) {
    let mut grads = GradientsParams::from_grads(loss.backward(), model);
    let mut squares = SumOfSquares {
        grads: &grads,
        numerics: model.numerics(),
        total: 0.0,
    };
    model.visit(&mut squares);
    let norm = squares.total.sqrt() as f32;
    if norm > max_norm {
        model.visit(&mut Scale {
            grads: &mut grads,
            factor: max_norm / (norm + 1e-6),
        });
    }
    (grads, norm)
}

struct SumOfSquares<'a> {
    grads: &'a GradientsParams,
    numerics: Numerics,
    total: f64,
}

impl ModuleVisitor for SumOfSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.total += match self.numerics {
                Numerics::Native => f64::from(g.square().sum().into_scalar::<f32>()),
                Numerics::Portable => sum_of_squares_in_order(&g),
            };
        }
    }
}

/// The sum of the squares of `g`'s values in a fixed order (the portable numerics): in f64,
/// value `i` into partial sum `i % 8`, then the eight partial sums in order. (One chain of adds
/// would wait on each add's latency; eight independent ones do not.)
fn sum_of_squares_in_order<const D: usize>(g: &Tensor<D>) -> f64 {
    let in_order = |values: &[f32]| {
        let mut partial = [0.0f64; 8];
        let chunks = values.chunks_exact(8);
        let rest = chunks.remainder();
        for chunk in chunks {
            partial
                .iter_mut()
                .zip(chunk)
                .for_each(|(sum, &v)| *sum += f64::from(v) * f64::from(v));
        }
        partial
            .iter_mut()
            .zip(rest)
            .for_each(|(sum, &v)| *sum += f64::from(v) * f64::from(v));
        partial.iter().sum::<f64>()
    };
    match flex_tensor(g) {
        Some(g) => in_order(contiguous(g).as_slice::<f32>().expect("f32 gradients")),
        None => in_order(&g.to_data().try_to_vec::<f32>().expect("f32 gradients")),
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}
