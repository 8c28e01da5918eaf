//! The actor-critic network: two small convs, one fully connected layer, an optional LSTM,
//! then a softmax policy head and a value head on the shared trunk.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softmax, tanh};
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;

use super::config::{FastPath, LearnerConfig, NetworkConfig};
use super::flex_ops::{
    TrunkCache, flex_patches, linear, linear_known, lstm_cell, runs_flex_ops, sparse_trunk,
    sparse_trunk_cached,
};
use super::host_kernels::{ImageLayout, PatchShape, gather};
use super::numerics::Numerics;
use super::portable_loss;
use super::sparse_trunk::{self, TrunkShape};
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

    fn forward(&self, x: Tensor<2>, state: LstmState, numerics: Numerics) -> LstmState {
        let gates = match numerics {
            Numerics::Native => self.input.forward(x) + self.recurrent.forward(state.hidden),
            Numerics::Portable => {
                linear(&self.input, x, numerics) + linear(&self.recurrent, state.hidden, numerics)
            }
        };
        if runs_flex_ops(&gates.device()) {
            let (hidden, cell) = lstm_cell(gates, state.cell, numerics);
            LstmState { hidden, cell }
        } else {
            gated_step(gates, state.cell)
        }
    }
}

/// The element-wise part of an LSTM step in burn operations: gates `[batch, 4 * memory]`
/// (input, forget, cell, output) and the previous cell -> the next state. Flex runs the same
/// arithmetic as one operation (`lstm_cell`).
fn gated_step(gates: Tensor<2>, cell: Tensor<2>) -> LstmState {
    let [i, f, g, o]: [Tensor<2>; 4] = gates.chunk(4, 1).try_into().expect("four gates");
    let cell = sigmoid(f) * cell + sigmoid(i) * tanh(g);
    LstmState {
        hidden: sigmoid(o) * tanh(cell.clone()),
        cell,
    }
}

/// A 3x3 convolution with padding 1, written as one matrix product: the nine neighbours of
/// each output pixel (all channels) are gathered into one row (`patches`), and `taps` maps the
/// row to the output channels. It computes what burn's `Conv2d` computes and is initialised
/// alike (fan-in 9 x channels), but on these small images flex runs the gather and a matmul
/// faster than its own convolution, forward and backward (`obslearn bench conv`). Other
/// backends run burn's `conv2d` on the same weights.
#[derive(Module, Debug)]
pub struct Conv3x3 {
    taps: Linear,
    /// The input's `[height, width]`.
    #[module(skip)]
    image: [usize; 2],
    #[module(skip)]
    stride: usize,
}

impl Conv3x3 {
    fn new(inputs: usize, outputs: usize, stride: usize, image: [usize; 2], device: &Device) -> Self {
        Self {
            taps: LinearConfig::new(9 * inputs, outputs).init(device),
            image,
            stride,
        }
    }

    fn inputs(&self) -> usize {
        self.taps.weight.dims()[0] / 9
    }

    fn patch_shape(&self, images: usize) -> PatchShape {
        PatchShape {
            images,
            image: self.image,
            channels: self.inputs(),
            stride: self.stride,
        }
    }

    /// `x` is `[n, h, w, channels]`, channels last; so is the result.
    pub fn forward(&self, x: Tensor<4>, numerics: Numerics) -> Tensor<4> {
        let [n, h, w, _] = x.dims();
        assert_eq!([h, w], self.image, "Conv3x3 built for another image size");
        if runs_flex_ops(&x.device()) {
            self.multiply(flex_patches(x, self.stride), n, numerics)
        } else {
            self.burn_conv2d(x)
        }
    }

    /// `forward` for an input that needs no gradient (observations), with the gather done on
    /// the host: `x` is `[n, channels, h, w]`, channels first as the world writes them.
    pub fn forward_constant(&self, x: &[f32], n: usize, device: &Device, numerics: Numerics) -> Tensor<4> {
        let shape = self.patch_shape(n);
        let patches = gather(x, ImageLayout::ChannelsFirst, &shape);
        let patches = TensorData::new(patches, [shape.rows(), shape.row_len()]);
        self.multiply(Tensor::from_data(patches, device), n, numerics)
    }

    /// The output of `n` images from their patches `[n * out_h * out_w, 9 * channels]`.
    fn multiply(&self, patches: Tensor<2>, n: usize, numerics: Numerics) -> Tensor<4> {
        let [out_h, out_w] = self.patch_shape(n).out();
        let outputs = self.taps.weight.dims()[1];
        linear(&self.taps, patches, numerics).reshape([n, out_h, out_w, outputs])
    }

    /// The same convolution by burn's `conv2d` (channels first inside).
    fn burn_conv2d(&self, x: Tensor<4>) -> Tensor<4> {
        let [inputs, outputs] = self.taps.weight.dims();
        // taps row (dy * 3 + dx) * channels + c holds the weight of input channel c at (dy, dx).
        let weight = self
            .taps
            .weight
            .val()
            .reshape([3, 3, inputs / 9, outputs])
            .permute([3, 2, 0, 1]);
        let bias = self.taps.bias.as_ref().map(|b| b.val());
        let options = ConvOptions::new([self.stride; 2], [1, 1], [1, 1], 1);
        conv2d(x.permute([0, 3, 1, 2]), weight, bias, options).permute([0, 2, 3, 1])
    }
}

/// Images per pass through the convolutions: the gathered patches of this many stay in cache,
/// which is faster than one pass over a whole unroll.
const CONV_CHUNK: usize = 16;

#[derive(Module, Debug)]
pub struct ActorCritic {
    conv1: Conv3x3,
    conv2: Conv3x3,
    fc: Linear,
    lstm: Option<LstmCell>,
    policy: Linear,
    value: Linear,
    /// `network.fast_path` is `auto`.
    #[module(skip)]
    sparse_allowed: bool,
    #[module(skip)]
    numerics: Numerics,
}

impl ActorCritic {
    /// `obs_shape` is the world's `[planes, height, width]`.
    pub fn new(config: &LearnerConfig, obs_shape: [usize; 3], device: &Device) -> Self {
        let NetworkConfig {
            conv1_channels,
            conv2_channels,
            conv2_stride,
            hidden,
            fast_path,
        } = config.network;
        let [planes, h, w] = obs_shape;
        // Initialised in this order, which fixes the weights a seed gives.
        let conv1 = Conv3x3::new(planes, conv1_channels, 1, [h, w], device);
        let conv2 = Conv3x3::new(conv1_channels, conv2_channels, conv2_stride, [h, w], device);
        let [out_h, out_w] = conv2.patch_shape(1).out();
        let head_inputs = if config.memory > 0 { config.memory } else { hidden };
        Self {
            conv1,
            conv2,
            fc: LinearConfig::new(conv2_channels * out_h * out_w, hidden).init(device),
            lstm: (config.memory > 0).then(|| LstmCell::new(hidden, config.memory, device)),
            policy: LinearConfig::new(head_inputs, ACTIONS).init(device),
            value: LinearConfig::new(head_inputs, 1).init(device),
            sparse_allowed: fast_path == FastPath::Auto,
            numerics: config.numerics,
        }
    }

    pub fn memory(&self) -> usize {
        self.lstm.as_ref().map_or(0, |l| l.recurrent.weight.dims()[0])
    }

    /// Trunk up to the fully connected layer: observations `[n, planes, h, w]` (row-major, as
    /// the world writes them) -> `[n, hidden]`.
    pub fn features(&self, observations: &[f32]) -> Tensor<2> {
        let sparse = self.runs_sparse_trunk(observations);
        self.features_cached(observations, sparse, &mut TrunkCache::default())
    }

    /// `features`, where a network on the plain flex device reuses the sparse trunk's reference
    /// pass in `cache` while its weights stay the same (acting's steps of an unroll); `sparse`
    /// is what `runs_sparse_trunk` says of these observations.
    pub fn features_cached(&self, observations: &[f32], sparse: bool, cache: &mut TrunkCache) -> Tensor<2> {
        relu(if !sparse {
            self.dense_trunk(observations)
        } else {
            let shape = self.trunk_shape(observations);
            let layers = [&self.conv1.taps, &self.conv2.taps, &self.fc];
            sparse_trunk_cached(observations, &shape, layers, cache, self.numerics)
                .unwrap_or_else(|| self.sparse_trunk(observations))
        })
    }

    /// Whether `features` runs the sparse trunk on these observations: on flex, where few
    /// conv outputs differ from the batch's reference image (the global view), unless
    /// `network.fast_path` is `off`.
    pub fn runs_sparse_trunk(&self, observations: &[f32]) -> bool {
        self.sparse_allowed
            && runs_flex_ops(&self.fc.weight.device())
            && sparse_trunk::pays(observations, &self.trunk_shape(observations))
    }

    /// The trunk before the fully connected layer's activation, layer by layer.
    pub fn dense_trunk(&self, observations: &[f32]) -> Tensor<2> {
        self.fully_connected(self.convolutions(observations))
    }

    /// `dense_trunk` computed from where the observations differ from a reference image
    /// (`sparse_trunk`); flex only.
    pub fn sparse_trunk(&self, observations: &[f32]) -> Tensor<2> {
        let shape = self.trunk_shape(observations);
        let dims = [shape.images, shape.planes, shape.image[0], shape.image[1]];
        let device = self.fc.weight.device();
        let observations = Tensor::from_data(TensorData::new(observations.to_vec(), dims), &device);
        sparse_trunk(
            observations,
            &self.conv1.taps,
            &self.conv2.taps,
            &self.fc,
            self.conv2.stride,
            self.numerics,
        )
    }

    fn trunk_shape(&self, observations: &[f32]) -> TrunkShape {
        let [h, w] = self.conv1.image;
        let planes = self.conv1.inputs();
        let [conv1, conv2, hidden] =
            [&self.conv1.taps, &self.conv2.taps, &self.fc].map(|l| l.weight.dims()[1]);
        TrunkShape {
            images: observations.len() / (planes * h * w),
            image: [h, w],
            planes,
            conv1,
            conv2,
            stride: self.conv2.stride,
            hidden,
        }
    }

    /// The fully connected layer before its activation: `[n, flat]` -> `[n, hidden]`.
    pub fn fully_connected(&self, convolutions: Tensor<2>) -> Tensor<2> {
        linear(&self.fc, convolutions, self.numerics)
    }

    /// `features`, from what acting already computed with these same weights: `convolutions`
    /// (tracked, on this model's device) and `fully_connected` of them (on the plain device).
    /// On flex the fully connected layer is then not run again, only its backward recorded.
    pub fn features_known(&self, convolutions: Tensor<2>, fully_connected: Tensor<2>) -> Tensor<2> {
        relu(linear_known(
            &self.fc,
            convolutions,
            fully_connected,
            self.numerics,
        ))
    }

    /// Both convolutions, flattened: `[n, planes, h, w]` -> `[n, h' * w' * channels]`.
    pub fn convolutions(&self, observations: &[f32]) -> Tensor<2> {
        let device = self.fc.weight.device();
        let [h, w] = self.conv1.image;
        let image_len = self.conv1.inputs() * h * w;
        let mut chunks: Vec<Tensor<2>> = observations
            .chunks(CONV_CHUNK * image_len)
            .map(|chunk| {
                let n = chunk.len() / image_len;
                let x = relu(self.conv1.forward_constant(chunk, n, &device, self.numerics));
                relu(self.conv2.forward(x, self.numerics)).flatten(1, 3)
            })
            .collect();
        if chunks.len() == 1 {
            chunks.pop().expect("one chunk")
        } else {
            Tensor::cat(chunks, 0)
        }
    }

    /// One LSTM step (identity for a feed-forward net).
    pub fn recur(&self, features: Tensor<2>, state: Option<LstmState>) -> (Tensor<2>, Option<LstmState>) {
        match (&self.lstm, state) {
            (Some(lstm), Some(state)) => {
                let next = lstm.forward(features, state, self.numerics);
                (next.hidden.clone(), Some(next))
            }
            (None, _) => (features, None),
            (Some(_), None) => panic!("an LSTM network needs a state"),
        }
    }

    /// Policy logits `[n, 4]` and value `[n]`.
    pub fn heads(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        match self.numerics {
            Numerics::Native => {
                let value = self.value.forward(x.clone()).flatten(0, 1);
                (self.policy.forward(x), value)
            }
            Numerics::Portable => {
                let value = linear(&self.value, x.clone(), self.numerics).flatten(0, 1);
                (linear(&self.policy, x, self.numerics), value)
            }
        }
    }

    /// The policy's probabilities `[n * 4]` from its logits `[n, 4]`.
    pub fn probabilities(&self, logits: Tensor<2>) -> Vec<f32> {
        match self.numerics {
            Numerics::Native => softmax(logits, 1)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 probabilities"),
            Numerics::Portable => {
                let logits = logits.into_data().try_to_vec::<f32>().expect("f32 logits");
                portable_loss::softmax(&logits, ACTIONS)
            }
        }
    }

    pub fn numerics(&self) -> Numerics {
        self.numerics
    }

    pub fn zero_state(&self, batch: usize, device: &Device) -> Option<LstmState> {
        let m = self.memory();
        (m > 0).then(|| LstmState {
            hidden: Tensor::zeros([batch, m], device),
            cell: Tensor::zeros([batch, m], device),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn largest_difference<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        assert_eq!(a.dims(), b.dims());
        largest(a - b)
    }

    fn largest<const D: usize>(x: Tensor<D>) -> f32 {
        x.abs().max().into_scalar::<f32>()
    }

    /// The gather-and-matmul convolution against burn's `conv2d` with the same weights:
    /// outputs, and the gradients of the input and of the taps.
    #[test]
    fn conv3x3_computes_a_padded_3x3_convolution() {
        let device = Device::flex().autodiff();
        for stride in [1, 2] {
            let conv = Conv3x3::new(3, 5, stride, [7, 6], &device);
            let x = Tensor::<4>::random([2, 7, 6, 3], Distribution::Default, &device).require_grad();
            assert!(runs_flex_ops(&device), "flex runs its own gather");
            let ours = conv.forward(x.clone(), Numerics::Native);
            let theirs = conv.burn_conv2d(x.clone());
            let diff = largest_difference(ours.clone(), theirs.clone());
            assert!(diff < 1e-5, "stride {stride}: outputs differ by {diff}");

            // A loss that weighs every output differently, so that misplaced gradients show.
            let weights = Tensor::<4>::random(ours.dims(), Distribution::Default, &device);
            let ours = (ours * weights.clone()).sum().backward();
            let theirs = (theirs * weights).sum().backward();
            let grad = |grads| x.grad(grads).expect("input gradient");
            let diff = largest_difference(grad(&ours), grad(&theirs));
            assert!(diff < 1e-5, "stride {stride}: input gradients differ by {diff}");
            let taps = |grads| conv.taps.weight.grad(grads).expect("taps gradient");
            let diff = largest_difference(taps(&ours), taps(&theirs));
            assert!(diff < 1e-4, "stride {stride}: taps gradients differ by {diff}");
            let bias = |grads| {
                conv.taps
                    .bias
                    .as_ref()
                    .expect("a bias")
                    .grad(grads)
                    .expect("bias gradient")
            };
            let diff = largest_difference(bias(&ours), bias(&theirs));
            assert!(diff < 1e-4, "stride {stride}: bias gradients differ by {diff}");
        }
    }

    /// The fused LSTM step against the same step in burn operations, on flex: two chained
    /// steps' outputs and the gradients of both steps' gates equal to the bit, the first cell's
    /// gradient equal in value (see `lstm_cell`), with the last cell in the loss and, as in
    /// training's last step, not.
    #[test]
    fn fused_lstm_step_computes_what_burn_operations_compute() {
        let device = Device::flex().autodiff();
        let (batch, memory) = (5, 7);
        let random = |columns, bound: f64| {
            Tensor::<2>::random([batch, columns], Distribution::Uniform(-bound, bound), &device)
        };
        // The first step's pre-activations on both sides of 0 (sigmoid's two branches); the
        // second's often saturated (sigmoid 1.0 and tanh +-1 exactly, so zero gradients).
        let gates_1 = random(4 * memory, 6.0).require_grad();
        let gates_2 = random(4 * memory, 30.0).require_grad();
        let cell_0 = random(memory, 6.0).require_grad();
        let weights: [Tensor<2>; 3] = [0, 1, 2].map(|_| random(memory, 1.0));
        let run = |step: &dyn Fn(Tensor<2>, Tensor<2>) -> LstmState, last_cell: bool| {
            let first = step(gates_1.clone(), cell_0.clone());
            let second = step(gates_2.clone(), first.cell.clone());
            let [w1, w2, w3] = weights.clone();
            let mut loss = (first.hidden.clone() * w1).sum() + (second.hidden.clone() * w2).sum();
            if last_cell {
                loss = loss + (second.cell.clone() * w3).sum();
            }
            let grads = loss.backward();
            let values = |x: Tensor<2>| x.into_data().try_to_vec::<f32>().expect("f32 values");
            let grad = |x: &Tensor<2>| values(x.grad(&grads).expect("a gradient"));
            [
                values(first.hidden),
                values(second.hidden),
                values(second.cell),
                grad(&gates_1),
                grad(&gates_2),
                grad(&cell_0),
            ]
        };
        assert!(runs_flex_ops(&device));
        let fused = |gates, cell| {
            let (hidden, cell) = lstm_cell(gates, cell, Numerics::Native);
            LstmState { hidden, cell }
        };
        let names = [
            "hidden 1",
            "hidden 2",
            "cell 2",
            "gates 1 grad",
            "gates 2 grad",
            "cell 0 grad",
        ];
        let bits = |v: &Vec<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for last_cell in [true, false] {
            let [ours, theirs] = [run(&fused, last_cell), run(&gated_step, last_cell)];
            // The saturated step has gradients that are exactly zero, whose sign is compared too.
            let zeros = ours[4].iter().filter(|&&v| v == 0.0).count();
            assert!(zeros > 0, "no saturated gate in the second step");
            for ((name, ours), theirs) in names.iter().zip(&ours).zip(&theirs) {
                assert!(ours.iter().any(|&v| v != 0.0), "{name}: all zero");
                if *name == "cell 0 grad" {
                    assert_eq!(ours, theirs, "{name}, last cell in the loss: {last_cell}");
                } else {
                    assert_eq!(
                        bits(ours),
                        bits(theirs),
                        "{name}, last cell in the loss: {last_cell}"
                    );
                }
            }
        }
    }

    /// The host gather from channels-first observations computes the same convolution.
    #[test]
    fn conv3x3_on_observations_matches_the_tensor_path() {
        let device = Device::flex();
        let conv = Conv3x3::new(4, 8, 1, [5, 9], &device);
        let x = Tensor::<4>::random([3, 4, 5, 9], Distribution::Default, &device);
        let values = x.clone().into_data().try_to_vec::<f32>().expect("f32 values");
        let host = conv.forward_constant(&values, 3, &device, Numerics::Native);
        let tensor = conv.forward(x.permute([0, 2, 3, 1]), Numerics::Native);
        let diff = largest_difference(host, tensor);
        assert!(diff < 1e-5, "outputs differ by {diff}");
    }

    /// The sparse trunk against the dense one: outputs, and the gradients of every trunk
    /// parameter, on global-view observations (a few cells differ from the walls) and on
    /// random ones (nearly every cell differs), at both conv2 strides.
    #[test]
    fn sparse_trunk_matches_the_dense_trunk() {
        use crate::learner::config::LearnerConfig;
        use crate::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

        let device = Device::flex().autodiff();
        let mut env = BatchEnv::new(WorldConfig::new(Level::L2, View::Global, Channels::LAGT), 24, 5);
        let mut rng = Rng::new(9);
        for _ in 0..6 {
            let actions: Vec<usize> = (0..env.len()).map(|_| rng.below(ACTIONS)).collect();
            env.step(&actions);
        }
        let world = env.observations().to_vec();
        let random: Vec<f32> = (0..world.len())
            .map(|_| (rng.below(3) == 0) as u8 as f32)
            .collect();
        for stride in [1, 2] {
            let mut config = LearnerConfig::default();
            config.network.conv2_stride = stride;
            let model = ActorCritic::new(&config, env.obs_shape(), &device);
            // `network.fast_path: off` keeps the dense trunk where the sparse one would pay.
            config.network.fast_path = FastPath::Off;
            let dense_only = ActorCritic::new(&config, env.obs_shape(), &device);
            assert!(!dense_only.runs_sparse_trunk(&world));
            for (name, observations, sparse) in [("world", &world, true), ("random", &random, false)] {
                assert_eq!(model.runs_sparse_trunk(observations), sparse, "{name}: pays");
                let dense = model.dense_trunk(observations);
                let ours = model.sparse_trunk(observations);
                let scale = largest(dense.clone());
                let diff = largest_difference(ours.clone(), dense.clone());
                assert!(
                    diff < 1e-5 * scale,
                    "stride {stride}, {name}: outputs differ by {diff}"
                );

                let weights = Tensor::<2>::random(dense.dims(), Distribution::Default, &device);
                let theirs = (dense * weights.clone()).sum().backward();
                let ours = (ours * weights).sum().backward();
                let layers = [
                    ("conv1", &model.conv1.taps),
                    ("conv2", &model.conv2.taps),
                    ("fc", &model.fc),
                ];
                for (layer, linear) in layers {
                    let bias = linear.bias.as_ref().expect("a bias");
                    let pairs = [
                        (
                            linear.weight.grad(&ours).unwrap(),
                            linear.weight.grad(&theirs).unwrap(),
                        ),
                        (
                            bias.grad(&ours).unwrap().unsqueeze(),
                            bias.grad(&theirs).unwrap().unsqueeze(),
                        ),
                    ];
                    for (ours, theirs) in pairs {
                        let scale = largest(theirs.clone());
                        let diff = largest_difference(ours, theirs);
                        assert!(scale > 0.0, "stride {stride}, {name}: {layer} has no gradient");
                        assert!(
                            diff < 1e-4 * scale,
                            "stride {stride}, {name}: {layer} gradients differ by {diff} (largest {scale})"
                        );
                    }
                }
            }
        }
    }

    /// Acting's cached reference pass is reused across batches of one network and dropped for
    /// another network's weights: the cached features are the dense ones throughout.
    #[test]
    fn trunk_cache_follows_the_weights() {
        use crate::learner::config::LearnerConfig;
        use crate::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

        let device = Device::flex();
        let mut env = BatchEnv::new(WorldConfig::new(Level::L1, View::Global, Channels::LAGT), 16, 3);
        let mut rng = Rng::new(4);
        let mut batches = Vec::new();
        for _ in 0..2 {
            let actions: Vec<usize> = (0..env.len()).map(|_| rng.below(ACTIONS)).collect();
            env.step(&actions);
            batches.push(env.observations().to_vec());
        }
        let config = LearnerConfig::default();
        let [first, second] = [0, 1].map(|_| ActorCritic::new(&config, env.obs_shape(), &device));
        let mut cache = TrunkCache::default();
        for (model, observations) in [
            (&first, &batches[0]),
            (&first, &batches[1]),
            (&second, &batches[1]),
        ] {
            assert!(model.runs_sparse_trunk(observations));
            let cached = model.features_cached(observations, true, &mut cache);
            let dense = relu(model.dense_trunk(observations));
            let scale = largest(dense.clone());
            let diff = largest_difference(cached, dense);
            assert!(
                diff < 1e-5 * scale,
                "cached features differ by {diff} (largest {scale})"
            );
        }
    }
}
