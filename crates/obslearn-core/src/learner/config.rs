//! Learner hyper-parameters, named as in Mnih et al. (2016) and the paper.

use serde::{Deserialize, Serialize};

use super::numerics::Numerics;
use crate::invalid;
use crate::keys::InvalidKey;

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
    /// The training arithmetic (`numerics.rs`): `native` (the machine's own kernels) or
    /// `portable` (the same results on every x86-64 machine). Left out of a config (and so of
    /// its job id) when `native`.
    #[serde(skip_serializing_if = "left_out_at_default")]
    pub numerics: Numerics,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::A2c,
            num_envs: 16,
            workers: 2,
            // t_max 5 (as the A3C paper's Atari runs) and beta 0.001: the lone-learner study
            // (sweeps/lone_learner_study.yaml, docs/studies.md). With t_max 20 and beta 0.01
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
            numerics: Numerics::Native,
        }
    }
}

/// Largest sizes accepted: far beyond any sensible run, small enough that a typo (`1e11`) is
/// refused with its key instead of aborting every job on an allocation.
const MAX_ENVS: usize = 4096;
const MAX_WORKERS: usize = 256;
const MAX_T_MAX: usize = 10_000;
const MAX_WIDTH: usize = 65_536;
const MAX_CHANNELS: usize = 1024;
const MAX_STRIDE: usize = 4;

impl LearnerConfig {
    /// Checks every key against its bounds; the message names the key (`learner.` prefixed).
    pub fn validate(&self) -> Result<(), InvalidKey> {
        let n = &self.network;
        // (key, value, lowest, highest)
        let sizes = [
            ("num_envs", self.num_envs, 1, MAX_ENVS),
            ("workers", self.workers, 1, MAX_WORKERS),
            ("t_max", self.t_max, 1, MAX_T_MAX),
            ("memory", self.memory, 0, MAX_WIDTH),
            ("network.conv1_channels", n.conv1_channels, 1, MAX_CHANNELS),
            ("network.conv2_channels", n.conv2_channels, 1, MAX_CHANNELS),
            ("network.conv2_stride", n.conv2_stride, 1, MAX_STRIDE),
            ("network.hidden", n.hidden, 1, MAX_WIDTH),
        ];
        if let Some((key, value, low, high)) = sizes.iter().find(|s| !(s.2..=s.3).contains(&s.1)) {
            return Err(invalid!("learner.{key}", "{value} is outside {low}..={high}"));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(invalid!(
                "learner.learning_rate",
                "{} must be positive and finite",
                self.learning_rate
            ));
        }
        // Each bound keeps the update what it claims to be: a negative clip turns descent into
        // ascent, gamma above 1 grows returns without bound, a negative beta rewards certainty.
        let finite = |x: f32| x.is_finite();
        let bounds: [(&str, f32, bool, &str); 6] = [
            (
                "max_grad_norm",
                self.max_grad_norm,
                self.max_grad_norm > 0.0 && finite(self.max_grad_norm),
                "must be positive and finite",
            ),
            (
                "gamma",
                self.gamma,
                self.gamma > 0.0 && self.gamma <= 1.0,
                "must be in (0, 1]",
            ),
            (
                "beta",
                self.beta,
                self.beta >= 0.0 && finite(self.beta),
                "must be at least 0 and finite",
            ),
            (
                "value_loss_coef",
                self.value_loss_coef,
                self.value_loss_coef > 0.0 && finite(self.value_loss_coef),
                "must be positive and finite",
            ),
            (
                "rmsprop_alpha",
                self.rmsprop_alpha,
                self.rmsprop_alpha > 0.0 && self.rmsprop_alpha < 1.0,
                "must be in (0, 1)",
            ),
            (
                "rmsprop_epsilon",
                self.rmsprop_epsilon,
                self.rmsprop_epsilon > 0.0 && finite(self.rmsprop_epsilon),
                "must be positive and finite",
            ),
        ];
        // A NaN fails every comparison, so it fails its bound too.
        match bounds.iter().find(|b| !b.2) {
            Some((key, value, _, why)) => Err(invalid!("learner.{key}", "{value} {why}")),
            None => Ok(()),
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
    /// `auto` lets the trunk take its fast path where it pays (the sparse trunk, on flex, for
    /// the global view); `off` always runs the dense reference trunk: to measure the framework
    /// alone, or to rule the fast path out. They agree within float rounding, not bit for bit.
    /// Left out of a config (and so of its job id) when `auto`.
    #[serde(skip_serializing_if = "left_out_at_default")]
    pub fast_path: FastPath,
}

/// Whether the network may take its fast paths (`NetworkConfig::fast_path`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FastPath {
    #[default]
    Auto,
    Off,
}

pub use crate::keys::{left_out_at_default, with_every_key};

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            conv1_channels: 16,
            conv2_channels: 32,
            conv2_stride: 1,
            hidden: 256,
            fast_path: FastPath::Auto,
        }
    }
}
