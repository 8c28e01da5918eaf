//! RMSProp as in A3C (smoothing `alpha`, no momentum, not centred), fused into one pass per
//! parameter tensor on flex.
//!
//! Why: burn's `RmsProp` composes the step from nine element-wise operations, each a pass over
//! the tensor and most a fresh buffer. With t_max 5 the global view's update runs every 80
//! steps over the fully connected layer's 1.4M weights, and those passes were about a third of
//! training (`perf`, global level 1). One loop computes the same operations in the same order,
//! each rounded to f32 as flex rounds it, so the weights are bit-identical to burn's
//! (`tests/learner.rs` pins them). Off flex (wgpu) burn's own step runs. The state is burn's
//! `RmsPropState`, so optimiser records load either way.

use burn::backend::DispatchTensorKind;
use burn::backend::flex::FlexTensor;
use burn::optim::{
    CenteredState, LearningRate, Optimizer, RmsProp, RmsPropConfig, RmsPropState, SquareAvgState,
};
use burn::prelude::*;

#[derive(Clone)]
pub struct FusedRmsProp {
    alpha: f32,
    epsilon: f32,
    /// The same step, by burn, for tensors that are not on flex.
    burn: RmsProp,
}

impl FusedRmsProp {
    pub fn new(alpha: f32, epsilon: f32) -> Self {
        let burn = RmsPropConfig::new()
            .with_alpha(alpha)
            .with_epsilon(epsilon)
            .with_momentum(0.0)
            .build();
        Self { alpha, epsilon, burn }
    }
}

/// `tensor`'s flex primitive, if it is on flex.
pub(super) fn flex_tensor<const D: usize>(tensor: &Tensor<D>) -> Option<FlexTensor> {
    match tensor.clone().into_dispatch().kind {
        DispatchTensorKind::Flex(tensor) => Some(tensor.float()),
        _ => None,
    }
}

/// The tensor's f32 values, made contiguous if it was a view.
pub(super) fn contiguous(tensor: FlexTensor) -> FlexTensor {
    if tensor.as_slice::<f32>().is_some() {
        tensor
    } else {
        tensor.to_contiguous()
    }
}

impl Optimizer for FusedRmsProp {
    type State<const D: usize> = RmsPropState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let square_avg = state.as_ref().map(|state| state.square_avg.square_avg.clone());
        let (Some(param), Some(gradient)) = (flex_tensor(&tensor), flex_tensor(&grad)) else {
            return self.burn.step(lr, tensor, grad, state);
        };
        let held = match &square_avg {
            Some(square_avg) => match flex_tensor(square_avg) {
                Some(held) => Some(contiguous(held)),
                None => return self.burn.step(lr, tensor, grad, state),
            },
            None => None,
        };
        let (param, gradient) = (contiguous(param), contiguous(gradient));
        let p = param.as_slice::<f32>().expect("f32 parameters");
        let g = gradient.as_slice::<f32>().expect("f32 gradients");
        let held = held
            .as_ref()
            .map(|held| held.as_slice::<f32>().expect("f32 state"));
        // flex passes scalars as f64 and rounds them to f32. burn's first step has no `held`
        // term.
        let (alpha, rest, epsilon, lr) = (self.alpha, 1.0 - self.alpha, self.epsilon, lr as f32);
        let new_square_avg: Vec<f32> = match held {
            Some(held) => held
                .iter()
                .zip(g)
                .map(|(&s, &g)| s * alpha + (g * g) * rest)
                .collect(),
            None => g.iter().map(|&g| (g * g) * rest).collect(),
        };
        let new_param: Vec<f32> = p
            .iter()
            .zip(g)
            .zip(&new_square_avg)
            .map(|((&p, &g), &s)| p - (g / (s.sqrt() + epsilon)) * lr)
            .collect();
        let device = tensor.device();
        let shape = tensor.shape();
        let square_avg = Tensor::from_data(TensorData::new(new_square_avg, shape.clone()), &device);
        let state = RmsPropState::new(
            SquareAvgState::new(square_avg.clone()),
            CenteredState::new(None, square_avg),
            None,
        );
        let param = Tensor::from_data(TensorData::new(new_param, shape), &device);
        (param, Some(state))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        RmsProp::to_device(state, device)
    }
}
