//! The actor-critic loss and the acting policy's softmax of the portable numerics, as plain
//! loops: each sum runs in index order, `exp` and `ln` are `libm`'s, so the values do not
//! depend on the SIMD width flex's reductions would pick. The loss's gradient is written out
//! (the backward `flex_ops` records); a test checks both against burn's operations.

use super::numerics::Numerics;

const PORTABLE: Numerics = Numerics::Portable;

/// What the loss is measured against: per sample, the action taken and its n-step return.
#[derive(Clone, Debug)]
pub struct Targets {
    pub actions: Vec<usize>,
    pub returns: Vec<f32>,
}

/// Row `logits` -> log-probabilities, with the largest logit taken out before `exp`.
fn log_softmax(logits: &[f32], out: &mut [f32]) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for &z in logits {
        sum += PORTABLE.exp(z - max);
    }
    let log_sum = max + PORTABLE.ln(sum);
    out.iter_mut().zip(logits).for_each(|(o, &z)| *o = z - log_sum);
}

/// The policy's probabilities, `[n, actions]` row by row.
pub fn softmax(logits: &[f32], actions: usize) -> Vec<f32> {
    let mut probs = vec![0.0; logits.len()];
    for (row, out) in logits.chunks_exact(actions).zip(probs.chunks_exact_mut(actions)) {
        log_softmax(row, out);
        out.iter_mut().for_each(|p| *p = PORTABLE.exp(*p));
    }
    probs
}

/// Per sample: the log-probabilities and the entropy of its policy.
struct Policies {
    log_probs: Vec<f32>,
    entropies: Vec<f32>,
}

fn policies(logits: &[f32], actions: usize) -> Policies {
    let mut log_probs = vec![0.0; logits.len()];
    let mut entropies = Vec::with_capacity(logits.len() / actions);
    for (row, out) in logits
        .chunks_exact(actions)
        .zip(log_probs.chunks_exact_mut(actions))
    {
        log_softmax(row, out);
        let mut plogp = 0.0f32;
        for &lp in out.iter() {
            plogp += PORTABLE.exp(lp) * lp;
        }
        entropies.push(-plogp);
    }
    Policies { log_probs, entropies }
}

/// `[policy, value, entropy]`, each averaged over the samples: `-mean(log pi(a) * advantage)`
/// with the advantage `return - value` held constant, `mean((return - value)^2)`, and the
/// policies' mean entropy. `logits [n, actions]`, `values [n]`.
pub fn forward(logits: &[f32], values: &[f32], targets: &Targets) -> [f32; 3] {
    let n = values.len();
    let actions = logits.len() / n;
    let policies = policies(logits, actions);
    let [mut policy, mut value, mut entropy] = [0.0f32; 3];
    for (i, (&value_i, &action)) in values.iter().zip(&targets.actions).enumerate() {
        let advantage = targets.returns[i] - value_i;
        policy += policies.log_probs[i * actions + action] * advantage;
        value += advantage * advantage;
        entropy += policies.entropies[i];
    }
    let n = n as f32;
    [-policy / n, value / n, entropy / n]
}

/// The gradients of `forward`'s three terms, weighted by `grad` (one weight per term), with
/// respect to the logits and the values.
pub fn backward(logits: &[f32], values: &[f32], targets: &Targets, grad: [f32; 3]) -> (Vec<f32>, Vec<f32>) {
    let n = values.len();
    let actions = logits.len() / n;
    let policies = policies(logits, actions);
    let [policy_weight, value_weight, entropy_weight] = grad.map(|g| g / n as f32);
    let mut logit_grads = vec![0.0; logits.len()];
    let mut value_grads = vec![0.0; n];
    for i in 0..n {
        let advantage = targets.returns[i] - values[i];
        value_grads[i] = -2.0 * value_weight * advantage;
        let row = i * actions..(i + 1) * actions;
        for (j, (g, &lp)) in logit_grads[row.clone()]
            .iter_mut()
            .zip(&policies.log_probs[row])
            .enumerate()
        {
            let p = PORTABLE.exp(lp);
            let chosen = if j == targets.actions[i] { 1.0 } else { 0.0 };
            // d(-log pi(a) * A)/dz_j = -A (1[j = a] - p_j); dH/dz_j = -p_j (log p_j + H).
            *g =
                -policy_weight * advantage * (chosen - p) - entropy_weight * p * (lp + policies.entropies[i]);
        }
    }
    (logit_grads, value_grads)
}
