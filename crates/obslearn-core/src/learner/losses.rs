//! The pieces of the advantage actor-critic loss.

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

use super::flex_ops::actor_critic_loss;
use super::portable_loss::Targets;

/// n-step returns over an unroll stored time-major (`index = t * batch + env`): each return
/// bootstraps from the value of the state after the unroll, and restarts at episode ends.
pub fn n_step_returns(rewards: &[f32], dones: &[bool], bootstrap: &[f32], gamma: f32, out: &mut Vec<f32>) {
    let batch = bootstrap.len();
    out.clear();
    out.resize(rewards.len(), 0.0);
    let mut running = bootstrap.to_vec();
    for t in (0..rewards.len() / batch).rev() {
        for (b, ret) in running.iter_mut().enumerate() {
            let i = t * batch + b;
            let continues = if dones[i] { 0.0 } else { 1.0 };
            *ret = rewards[i] + gamma * continues * *ret;
            out[i] = *ret;
        }
    }
}

/// The loss terms, each already averaged over the samples.
pub struct LossTerms {
    pub policy: Tensor<1>,
    pub value: Tensor<1>,
    pub entropy: Tensor<1>,
}

/// `logits [n, actions]`, `values [n]`, `actions [n]`, `returns [n]`. The advantage
/// `returns - values` is treated as a constant in the policy term.
pub fn actor_critic_terms(
    logits: Tensor<2>,
    values: Tensor<1>,
    actions: Tensor<1, Int>,
    returns: Tensor<1>,
) -> LossTerms {
    let n = actions.dims()[0];
    let log_probs = log_softmax(logits, 1);
    let entropy = -(log_probs.clone().exp() * log_probs.clone()).sum_dim(1).mean();
    let chosen = log_probs.gather(1, actions.reshape([n, 1])).flatten(0, 1);
    let advantage = returns.clone() - values.clone().detach();
    let policy = -(chosen * advantage).mean();
    let value = (returns - values).square().mean();
    LossTerms {
        policy,
        value,
        entropy,
    }
}

/// `actor_critic_terms` in the portable numerics: one operation with its gradient written out
/// (`portable_loss`), on flex.
pub fn portable_terms(logits: Tensor<2>, values: Tensor<1>, targets: Targets) -> LossTerms {
    let terms = actor_critic_loss(logits, values, targets);
    let [policy, value, entropy] = [0, 1, 2].map(|i| terms.clone().narrow(0, i, 1));
    LossTerms {
        policy,
        value,
        entropy,
    }
}

impl LossTerms {
    /// `policy + value_coef * value - beta * entropy`.
    pub fn total(self, value_coef: f32, beta: f32) -> Tensor<1> {
        self.policy + self.value.mul_scalar(value_coef) - self.entropy.mul_scalar(beta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_bootstrap_and_restart_at_episode_ends() {
        // batch 2, T 3. env 0: done at t=1; env 1: never done.
        let rewards = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let dones = [false, false, true, false, false, false];
        let bootstrap = [10.0, 2.0];
        let mut out = Vec::new();
        n_step_returns(&rewards, &dones, &bootstrap, 0.5, &mut out);
        // env 0: t2 = 0 + .5*10 = 5; t1 = 1 (episode end); t0 = 0 + .5*1 = .5
        // env 1: t2 = 1 + .5*2 = 2; t1 = 0 + .5*2 = 1; t0 = .5
        let expected = [0.5, 0.5, 1.0, 1.0, 5.0, 2.0];
        for (a, b) in out.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{out:?}");
        }
    }

    #[test]
    fn loss_terms_match_hand_computation() {
        let device = Device::flex();
        // Uniform logits over 4 actions: entropy ln 4, log pi(a) = -ln 4.
        let logits = Tensor::<2>::zeros([2, 4], &device);
        let values = Tensor::<1>::from_floats([0.5, 1.0], &device);
        let actions = Tensor::<1, Int>::from_data(TensorData::from([0i64, 3]), &device);
        let returns = Tensor::<1>::from_floats([1.5, 0.0], &device);
        let terms = actor_critic_terms(logits, values, actions, returns);
        let ln4 = 4f32.ln();
        // advantages 1.0 and -1.0: policy = -mean(-ln4 * 1, -ln4 * -1) = 0
        assert!(terms.policy.into_scalar::<f32>().abs() < 1e-6);
        // value = mean(1^2, 1^2) = 1
        assert!((terms.value.into_scalar::<f32>() - 1.0).abs() < 1e-6);
        assert!((terms.entropy.into_scalar::<f32>() - ln4).abs() < 1e-5);

        let logits = Tensor::<2>::from_floats([[2.0, 0.0, 0.0, 0.0]], &device);
        let values = Tensor::<1>::from_floats([0.0], &device);
        let actions = Tensor::<1, Int>::from_data(TensorData::from([0i64]), &device);
        let returns = Tensor::<1>::from_floats([2.0], &device);
        let terms = actor_critic_terms(logits, values, actions, returns);
        let z = 2f32.exp() + 3.0;
        let p0 = 2f32.exp() / z;
        // policy = -log p0 * 2
        assert!((terms.policy.into_scalar::<f32>() - (-p0.ln() * 2.0)).abs() < 1e-5);
        let entropy = -(p0 * p0.ln() + 3.0 * (1.0 / z) * (1.0 / z).ln());
        assert!((terms.entropy.into_scalar::<f32>() - entropy).abs() < 1e-5);
    }

    /// The portable loss (`portable_loss`, gradient written out) against burn's operations on
    /// the autodiff device: the same terms and the same gradients of logits and values, within
    /// float rounding, for each term alone and for a weighted total.
    #[test]
    fn the_portable_terms_and_gradients_match_burns() {
        let device = Device::flex().autodiff();
        let n = 12;
        let logits: Vec<f32> = (0..n * 4).map(|i| ((i * 37 % 23) as f32 - 11.0) / 4.0).collect();
        let values: Vec<f32> = (0..n).map(|i| (i as f32 - 5.0) / 3.0).collect();
        let actions: Vec<i64> = (0..n).map(|i| (i * 7 % 4) as i64).collect();
        let returns: Vec<f32> = (0..n).map(|i| ((i * 5 % 9) as f32) / 2.0).collect();
        let inputs = || {
            let logits = Tensor::<2>::from_data(TensorData::new(logits.clone(), [n, 4]), &device);
            let values = Tensor::<1>::from_data(TensorData::new(values.clone(), [n]), &device);
            (logits.require_grad(), values.require_grad())
        };
        let flat = |data: TensorData| data.try_to_vec::<f32>().expect("f32 values");
        let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-5);
        for [wp, wv, we] in [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.5, -0.01],
        ] {
            let (ours_logits, ours_values) = inputs();
            let targets = Targets {
                actions: actions.iter().map(|&a| a as usize).collect(),
                returns: returns.clone(),
            };
            let ours = portable_terms(ours_logits.clone(), ours_values.clone(), targets);
            let (theirs_logits, theirs_values) = inputs();
            let theirs = actor_critic_terms(
                theirs_logits.clone(),
                theirs_values.clone(),
                Tensor::<1, Int>::from_data(TensorData::new(actions.clone(), [n]), &device),
                Tensor::<1>::from_data(TensorData::new(returns.clone(), [n]), &device),
            );
            let terms =
                |t: &LossTerms| [&t.policy, &t.value, &t.entropy].map(|x| x.clone().into_scalar::<f32>());
            assert!(
                close(&terms(&ours), &terms(&theirs)),
                "{:?} against {:?}",
                terms(&ours),
                terms(&theirs)
            );
            let total =
                |t: LossTerms| t.policy.mul_scalar(wp) + t.value.mul_scalar(wv) + t.entropy.mul_scalar(we);
            let (ours_grads, theirs_grads) = (total(ours).backward(), total(theirs).backward());
            let [ours, theirs] = [(&ours_logits, &ours_grads), (&theirs_logits, &theirs_grads)]
                .map(|(x, grads)| flat(x.grad(grads).expect("a logits gradient").into_data()));
            assert!(close(&ours, &theirs), "logits, weights {wp} {wv} {we}");
            let [ours, theirs] = [(&ours_values, &ours_grads), (&theirs_values, &theirs_grads)]
                .map(|(x, grads)| flat(x.grad(grads).expect("a values gradient").into_data()));
            assert!(close(&ours, &theirs), "values, weights {wp} {wv} {we}");
        }
    }
}
