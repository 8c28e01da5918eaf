//! The element-wise part of one LSTM step, forward and backward, as two loops over f32 rows.
//! Written as burn operations it is a dozen small tensors a step, each allocated and each a
//! node of the autodiff graph; that bookkeeping, not the arithmetic, cost most of the LSTM's
//! time (`obslearn bench train`, LSTM-32 against feed-forward).
//!
//! Every value is rounded as burn computes it on flex (burn-flex 0.22.1's sigmoid formula, std's
//! `f32::exp` and `f32::tanh` as flex calls them, burn-autodiff's backward of each operation in
//! its order of operations), so the fused cell gives the same outputs and parameter gradients,
//! bit for bit, as `LstmCell`'s burn operations (`model.rs` tests), and training results do not
//! move (`NUMERICS_VERSION`). Only the gradient of the cell state itself may differ in the sign
//! of a zero (burn adds a zero where this adds none, or the other way round), which changes no
//! later value.

use super::numerics::Numerics;

/// Gates `[batch, 4 * memory]` in the order input, forget, cell, output (`Tensor::chunk`'s).
const GATES: usize = 4;
/// Kept per cell for the backward: the four activated gates and the tanh of the new cell.
const KEPT: usize = 5;

/// flex's sigmoid, with its two branches (burn-flex `ops/activation.rs`), its `exp` that of
/// `numerics`.
fn sigmoid(numerics: Numerics, x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + numerics.exp(-x))
    } else {
        let e = numerics.exp(x);
        e / (1.0 + e)
    }
}

/// burn-autodiff's sigmoid backward on flex: `grad * s * (1 - s)`, left to right.
fn sigmoid_backward(s: f32, grad: f32) -> f32 {
    grad * s * (1.0 - s)
}

/// burn-autodiff's tanh backward: `grad * (1 - t^2)`, with `t^2` a product.
fn tanh_backward(t: f32, grad: f32) -> f32 {
    grad * (1.0 - t * t)
}

/// One step: `gates` `[batch, 4m]` (input, forget, cell and output pre-activations) and the
/// previous `cell` `[batch, m]` -> `[2, batch, m]`: the new hidden state, then the new cell.
/// With `keep`, also the activations the backward needs, `[batch, m, 5]` (else empty).
pub fn forward(
    numerics: Numerics,
    gates: &[f32],
    cell: &[f32],
    memory: usize,
    keep: bool,
) -> (Vec<f32>, Vec<f32>) {
    let batch = cell.len() / memory;
    assert_eq!(gates.len(), GATES * cell.len(), "gates [{batch}, 4 x {memory}]");
    let mut out = vec![0.0; 2 * cell.len()];
    let (hidden_out, cell_out) = out.split_at_mut(cell.len());
    let mut kept = Vec::with_capacity(if keep { KEPT * cell.len() } else { 0 });
    for (row, gates) in gates.chunks_exact(GATES * memory).enumerate() {
        for j in 0..memory {
            let at = row * memory + j;
            let input = sigmoid(numerics, gates[j]);
            let forget = sigmoid(numerics, gates[memory + j]);
            let candidate = numerics.tanh(gates[2 * memory + j]);
            let output = sigmoid(numerics, gates[3 * memory + j]);
            let new_cell = forget * cell[at] + input * candidate;
            let squashed = numerics.tanh(new_cell);
            hidden_out[at] = output * squashed;
            cell_out[at] = new_cell;
            if keep {
                kept.extend_from_slice(&[input, forget, candidate, output, squashed]);
            }
        }
    }
    (out, kept)
}

/// The gradients of `gates` `[batch, 4m]` and of the previous `cell` `[batch, m]` from the
/// gradient of the step's output `[2, batch, m]` (hidden, then cell), given the forward's
/// `kept` activations and its previous `cell`.
pub fn backward(kept: &[f32], cell: &[f32], grad: &[f32], memory: usize) -> (Vec<f32>, Vec<f32>) {
    assert_eq!(kept.len(), KEPT * cell.len(), "the kept activations of this step");
    assert_eq!(grad.len(), 2 * cell.len(), "a gradient of [2, batch, {memory}]");
    let (grad_hidden, grad_cell) = grad.split_at(cell.len());
    let mut grad_gates = vec![0.0; GATES * cell.len()];
    let mut grad_previous = vec![0.0; cell.len()];
    let rows = grad_gates
        .chunks_exact_mut(GATES * memory)
        .zip(kept.chunks_exact(KEPT * memory))
        .enumerate();
    for (row, (gates, kept)) in rows {
        for (j, kept) in kept.chunks_exact(KEPT).enumerate() {
            let [input, forget, candidate, output, squashed] = kept.try_into().expect("five values");
            let at = row * memory + j;
            // hidden = output * tanh(cell)
            let grad_output = sigmoid_backward(output, grad_hidden[at] * squashed);
            // The cell's gradient: through the hidden state, plus what the next step passed back.
            let grad_new_cell = tanh_backward(squashed, grad_hidden[at] * output) + grad_cell[at];
            // cell = forget * previous + input * candidate
            let grad_input = sigmoid_backward(input, grad_new_cell * candidate);
            let grad_forget = sigmoid_backward(forget, grad_new_cell * cell[at]);
            let grad_candidate = tanh_backward(candidate, grad_new_cell * input);
            // `+ 0.0`: burn adds the four gates' gradients, each zero-padded to all columns
            // (`chunk`'s backward), which turns a -0 into +0; so does this.
            gates[j] = grad_input + 0.0;
            gates[memory + j] = grad_forget + 0.0;
            gates[2 * memory + j] = grad_candidate + 0.0;
            gates[3 * memory + j] = grad_output + 0.0;
            grad_previous[at] = grad_new_cell * forget;
        }
    }
    (grad_gates, grad_previous)
}
