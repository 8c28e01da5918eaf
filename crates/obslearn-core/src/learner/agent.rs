//! The learner's state: network, optimiser, devices and counters.

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::prelude::*;

use super::config::LearnerConfig;
use super::model::ActorCritic;
use super::optimize::rmsprop;

pub struct Agent {
    pub config: LearnerConfig,
    pub obs_shape: [usize; 3],
    /// On the autodiff device.
    pub model: ActorCritic,
    pub optimizer: ModuleOptimizer,
    /// Plain device, for acting.
    pub device: Device,
    /// Autodiff device, for the update.
    pub train_device: Device,
    pub global_step: u64,
    pub updates: u64,
}

impl Agent {
    /// A freshly initialised learner; `seed` fixes the initial weights.
    pub fn new(config: LearnerConfig, obs_shape: [usize; 3], device: Device, seed: u64) -> Self {
        // burn's seed is process-wide: seeding and initialising must not interleave with another
        // thread doing the same, or the weights depend on the race.
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        device.seed(seed);
        let train_device = device.clone().autodiff();
        let model = ActorCritic::new(&config, obs_shape, &train_device);
        drop(guard);
        let optimizer = rmsprop(&config);
        Self {
            config,
            obs_shape,
            model,
            optimizer,
            device,
            train_device,
            global_step: 0,
            updates: 0,
        }
    }

    /// A copy of the network for acting, without autodiff.
    pub fn acting_model(&self) -> ActorCritic {
        self.model.valid()
    }

    pub fn num_params(&self) -> usize {
        self.model.num_params()
    }
}
