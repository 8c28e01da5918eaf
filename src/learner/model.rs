//! The actor-critic network: two small convs, one fully connected layer, an optional LSTM,
//! then a softmax policy head and a value head on the shared trunk.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};

use super::config::{LearnerConfig, NetworkConfig};
use crate::world::ACTIONS;

/// LSTM hidden and cell state, `[batch, memory]` each.
#[derive(Clone, Debug)]
pub struct LstmState {
    pub hidden: Tensor<2>,
    pub cell: Tensor<2>,
}

/// A single-step LSTM cell, so the state can be carried across unrolls and reset per episode.
#[derive(Module, Debug)]
pub struct LstmCell {
    input: Linear,
    recurrent: Linear,
}

impl LstmCell {
    fn new(inputs: usize, size: usize, device: &Device) -> Self {
        Self {
            input: LinearConfig::new(inputs, 4 * size).init(device),
            recurrent: LinearConfig::new(size, 4 * size).with_bias(false).init(device),
        }
    }

    fn forward(&self, x: Tensor<2>, state: LstmState) -> LstmState {
        let gates = self.input.forward(x) + self.recurrent.forward(state.hidden);
        let [i, f, g, o]: [Tensor<2>; 4] = gates.chunk(4, 1).try_into().expect("four gates");
        let cell = sigmoid(f) * state.cell + sigmoid(i) * tanh(g);
        LstmState {
            hidden: sigmoid(o) * tanh(cell.clone()),
            cell,
        }
    }
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    conv1: Conv2d,
    conv2: Conv2d,
    fc: Linear,
    lstm: Option<LstmCell>,
    policy: Linear,
    value: Linear,
}

/// Spatial size after a 3x3 conv with padding 1.
fn strided(n: usize, stride: usize) -> usize {
    n.div_ceil(stride)
}

impl ActorCritic {
    /// `obs_shape` is the world's `[planes, height, width]`.
    pub fn new(config: &LearnerConfig, obs_shape: [usize; 3], device: &Device) -> Self {
        let NetworkConfig {
            conv1_channels,
            conv2_channels,
            conv2_stride,
            hidden,
        } = config.network;
        let [planes, h, w] = obs_shape;
        let flat = conv2_channels * strided(h, conv2_stride) * strided(w, conv2_stride);
        let head_inputs = if config.memory > 0 { config.memory } else { hidden };
        Self {
            conv1: Conv2dConfig::new([planes, conv1_channels], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            conv2: Conv2dConfig::new([conv1_channels, conv2_channels], [3, 3])
                .with_stride([conv2_stride, conv2_stride])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            fc: LinearConfig::new(flat, hidden).init(device),
            lstm: (config.memory > 0).then(|| LstmCell::new(hidden, config.memory, device)),
            policy: LinearConfig::new(head_inputs, ACTIONS).init(device),
            value: LinearConfig::new(head_inputs, 1).init(device),
        }
    }

    pub fn memory(&self) -> usize {
        self.lstm.as_ref().map_or(0, |l| l.recurrent.weight.dims()[0])
    }

    /// Trunk up to the fully connected layer: `[n, planes, h, w]` -> `[n, hidden]`.
    pub fn features(&self, obs: Tensor<4>) -> Tensor<2> {
        let x = relu(self.conv1.forward(obs));
        let x = relu(self.conv2.forward(x));
        relu(self.fc.forward(x.flatten(1, 3)))
    }

    /// One LSTM step (identity for a feed-forward net).
    pub fn recur(&self, features: Tensor<2>, state: Option<LstmState>) -> (Tensor<2>, Option<LstmState>) {
        match (&self.lstm, state) {
            (Some(lstm), Some(state)) => {
                let next = lstm.forward(features, state);
                (next.hidden.clone(), Some(next))
            }
            (None, _) => (features, None),
            (Some(_), None) => panic!("an LSTM network needs a state"),
        }
    }

    /// Policy logits `[n, 4]` and value `[n]`.
    pub fn heads(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let value = self.value.forward(x.clone()).flatten(0, 1);
        (self.policy.forward(x), value)
    }

    pub fn zero_state(&self, batch: usize, device: &Device) -> Option<LstmState> {
        let m = self.memory();
        (m > 0).then(|| LstmState {
            hidden: Tensor::zeros([batch, m], device),
            cell: Tensor::zeros([batch, m], device),
        })
    }
}
