//! Learner hyper-parameters, named as in Mnih et al. (2016) and the paper.

use serde::{Deserialize, Serialize};

/// How actor-learners share parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// Synchronous: one learner steps a batch of environments and updates once per unroll.
    A2c,
    /// Asynchronous: `workers` actor-learner threads update shared parameters and RMSProp
    /// statistics, each with its own environments.
    A3c,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    pub algorithm: Algorithm,
    /// Environments stepped together (A2C), or per worker (A3C).
    pub num_envs: usize,
    /// A3C actor-learner threads.
    pub workers: usize,
    /// Unroll length: n-step returns over at most `t_max` steps.
    pub t_max: usize,
    /// Discount.
    pub gamma: f32,
    /// Entropy regularisation weight.
    pub beta: f32,
    pub value_loss_coef: f32,
    pub learning_rate: f64,
    /// RMSProp smoothing constant; no momentum, as in A3C.
    pub rmsprop_alpha: f32,
    pub rmsprop_epsilon: f32,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// LSTM hidden size; 0 = feed-forward.
    pub memory: usize,
    pub network: NetworkConfig,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::A2c,
            num_envs: 16,
            workers: 2,
            // t_max 5 (as the A3C paper's Atari runs) and beta 0.001: the lone-learner study
            // (sweeps/lone_learner_study.yaml, reports/README.md). With t_max 20 and beta 0.01
            // a goal-blind LA-LSTM stayed at a uniform policy for about 400k steps of level 0
            // (local view); with these it leaves it after about 140k and ends near the blind tour.
            t_max: 5,
            gamma: 0.99,
            beta: 0.001,
            value_loss_coef: 0.5,
            learning_rate: 7e-4,
            rmsprop_alpha: 0.99,
            rmsprop_epsilon: 1e-5,
            max_grad_norm: 0.5,
            memory: 0,
            network: NetworkConfig::default(),
        }
    }
}

/// Layer sizes, the same for every observation variant so curves compare.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Output channels of the first conv (3x3, stride 1, padding 1).
    pub conv1_channels: usize,
    /// Output channels of the second conv (3x3, padding 1).
    pub conv2_channels: usize,
    /// Stride of the second conv (2 halves the spatial size before the fully connected layer).
    pub conv2_stride: usize,
    /// Width of the fully connected layer.
    pub hidden: usize,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            conv1_channels: 16,
            conv2_channels: 32,
            conv2_stride: 1,
            hidden: 256,
        }
    }
}
