//! The actor-critic network: two small convs, one fully connected layer, an optional LSTM,
//! then a softmax policy head and a value head on the shared trunk.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, tanh};
use burn::tensor::ops::PadMode;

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

/// A 3x3 convolution with padding 1, written as one matrix product: the nine neighbours of
/// each output pixel (all channels) are gathered into one row, and `taps` maps the row to the
/// output channels. It computes what burn's `Conv2d` computes and is initialised alike (fan-in
/// 9 x channels), but on these small images flex runs a gather and a matmul faster than its own
/// convolution, forward and backward (`obslearn bench conv`).
#[derive(Module, Debug)]
pub struct Conv3x3 {
    taps: Linear,
    /// Which rows of the padded input each output pixel gathers, for up to `CONV_CHUNK` images.
    #[module(skip)]
    patches: PatchRows,
}

impl Conv3x3 {
    /// `image`: the input's `[height, width]`.
    fn new(inputs: usize, outputs: usize, stride: usize, image: [usize; 2], device: &Device) -> Self {
        Self {
            taps: LinearConfig::new(9 * inputs, outputs).init(device),
            patches: PatchRows::new(image, stride),
        }
    }

    /// `x` is `[n, h, w, channels]`, channels last, `n` at most `CONV_CHUNK`; so is the result.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [n, h, w, channels] = x.dims();
        assert_eq!([h, w], self.patches.image, "Conv3x3 built for another image size");
        let padded = x
            .pad([(1, 1), (1, 1), (0, 0)], PadMode::Constant(0.0))
            .reshape([n * (h + 2) * (w + 2), channels]);
        let rows = self.patches.first_images(n);
        let len = rows.len();
        let rows = Tensor::<1, Int>::from_data(TensorData::new(rows.to_vec(), [len]), &padded.device());
        self.multiply(padded.select(0, rows), n)
    }

    /// `forward` for an input that needs no gradient (observations), with the gather done on
    /// the host: `x` is `[n, channels, h, w]`, channels first as the world writes them, `n` at
    /// most `CONV_CHUNK`.
    pub fn forward_constant(&self, x: &[f32], n: usize, device: &Device) -> Tensor<4> {
        let [h, w] = self.patches.image;
        let (padded_h, padded_w) = (h + 2, w + 2);
        let channels = x.len() / (n * h * w);
        assert_eq!(x.len(), n * channels * h * w, "input of {n} images of {h}x{w}");
        let mut padded = vec![0.0; n * padded_h * padded_w * channels];
        for (image, planes) in x.chunks_exact(channels * h * w).enumerate() {
            for (channel, plane) in planes.chunks_exact(h * w).enumerate() {
                for (y, line) in plane.chunks_exact(w).enumerate() {
                    let start = (image * padded_h + y + 1) * padded_w + 1;
                    for (x, &value) in line.iter().enumerate() {
                        padded[(start + x) * channels + channel] = value;
                    }
                }
            }
        }
        let rows = self.patches.first_images(n);
        let mut patches = Vec::with_capacity(rows.len() * channels);
        for &row in rows {
            let row = row as usize * channels;
            patches.extend_from_slice(&padded[row..row + channels]);
        }
        self.multiply(
            Tensor::from_data(TensorData::new(patches, [rows.len(), channels]), device),
            n,
        )
    }

    /// The output of `n` images from their gathered neighbours, `[n * out_h * out_w * 9, channels]`.
    fn multiply(&self, neighbours: Tensor<2>, n: usize) -> Tensor<4> {
        let [out_h, out_w] = self.patches.out;
        let [_, channels] = neighbours.dims();
        let patches = neighbours.reshape([n * out_h * out_w, 9 * channels]);
        let outputs = self.taps.weight.dims()[1];
        self.taps.forward(patches).reshape([n, out_h, out_w, outputs])
    }
}

/// For every output pixel of `CONV_CHUNK` padded `[h + 2, w + 2]` images (row-major, one after
/// the other), the rows of its nine neighbours, in the order of the rows of `Conv3x3::taps`.
/// Built once: the first `n` images' rows are a prefix.
#[derive(Clone)]
struct PatchRows {
    image: [usize; 2],
    /// The output's `[height, width]` (the stride is in which pixels have rows).
    out: [usize; 2],
    rows: Vec<i32>,
}

impl PatchRows {
    fn new(image: [usize; 2], stride: usize) -> Self {
        let [h, w] = image;
        let (padded_h, padded_w) = (h + 2, w + 2);
        let out = [strided(h, stride), strided(w, stride)];
        let mut rows = Vec::with_capacity(CONV_CHUNK * out[0] * out[1] * 9);
        for image in 0..CONV_CHUNK {
            for y in (0..h).step_by(stride) {
                for x in (0..w).step_by(stride) {
                    for dy in 0..3 {
                        let row = (image * padded_h + y + dy) * padded_w + x;
                        rows.extend((row..row + 3).map(|r| r as i32));
                    }
                }
            }
        }
        Self { image, out, rows }
    }

    fn first_images(&self, n: usize) -> &[i32] {
        assert!(
            n <= CONV_CHUNK,
            "Conv3x3 takes at most {CONV_CHUNK} images at once"
        );
        &self.rows[..self.rows.len() / CONV_CHUNK * n]
    }
}

impl std::fmt::Debug for PatchRows {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PatchRows({:?}, {} rows)", self.image, self.rows.len())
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
            conv1: Conv3x3::new(planes, conv1_channels, 1, [h, w], device),
            conv2: Conv3x3::new(conv1_channels, conv2_channels, conv2_stride, [h, w], device),
            fc: LinearConfig::new(flat, hidden).init(device),
            lstm: (config.memory > 0).then(|| LstmCell::new(hidden, config.memory, device)),
            policy: LinearConfig::new(head_inputs, ACTIONS).init(device),
            value: LinearConfig::new(head_inputs, 1).init(device),
        }
    }

    pub fn memory(&self) -> usize {
        self.lstm.as_ref().map_or(0, |l| l.recurrent.weight.dims()[0])
    }

    /// Trunk up to the fully connected layer: observations `[n, planes, h, w]` (row-major, as
    /// the world writes them) -> `[n, hidden]`.
    pub fn features(&self, observations: &[f32]) -> Tensor<2> {
        relu(self.fc.forward(self.convolutions(observations)))
    }

    /// Both convolutions, flattened: `[n, planes, h, w]` -> `[n, h' * w' * channels]`.
    pub fn convolutions(&self, observations: &[f32]) -> Tensor<2> {
        let device = self.fc.weight.device();
        let [h, w] = self.conv1.patches.image;
        let image_len = self.conv1.taps.weight.dims()[0] / 9 * h * w;
        let mut chunks: Vec<Tensor<2>> = observations
            .chunks(CONV_CHUNK * image_len)
            .map(|chunk| {
                let n = chunk.len() / image_len;
                let x = relu(self.conv1.forward_constant(chunk, n, &device));
                relu(self.conv2.forward(x)).flatten(1, 3)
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    /// `Conv3x3` against burn's own convolution with the same weights, NCHW.
    #[test]
    fn conv3x3_computes_a_padded_3x3_convolution() {
        let device = Device::flex();
        for stride in [1, 2] {
            let conv = Conv3x3::new(3, 5, stride, [7, 6], &device);
            let x = Tensor::<4>::random([2, 3, 7, 6], Distribution::Default, &device);
            let ours = conv
                .forward(x.clone().permute([0, 2, 3, 1]))
                .permute([0, 3, 1, 2]);
            // taps row (dy * 3 + dx) * channels + c holds the weight of input channel c at (dy, dx).
            let weight = conv.taps.weight.val().reshape([3, 3, 3, 5]).permute([3, 2, 0, 1]);
            let bias = conv.taps.bias.as_ref().map(|b| b.val());
            let options = ConvOptions::new([stride, stride], [1, 1], [1, 1], 1);
            let theirs = conv2d(x, weight, bias, options);
            assert_eq!(ours.dims(), theirs.dims());
            let diff = (ours - theirs).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "stride {stride}: largest difference {diff}");
        }
    }
}
