//! Custom operations of burn's flex backend, each with a hand-written backward; the loops they
//! run are in `host_kernels`:
//!
//! - The neighbourhoods of a 3x3, padding-1 convolution ("im2col"), also gathered on the host.
//!   A convolution is then one matrix product of the patches with the taps (`Conv3x3`). flex's
//!   own `Conv2d` was the hot spot of training, and composing the gather from burn operations
//!   (pad, `select`) left `select`'s scalar scatter-add as a tenth of the update; these loops
//!   copy and add whole channel rows instead (`obslearn bench conv`).
//! - A linear layer that calls gemm into a fresh buffer: flex's own matmul zeroes each output
//!   and then copies it once more to realign it, which was a tenth of an update.
//! - A linear layer whose output is already known: the update's forward pass repeats what
//!   acting computed with the same weights, so it takes acting's output and only records the
//!   backward, the same as the layer above (`ActorCritic::features_known`).
//! - The element-wise part of an LSTM step (`lstm_cell.rs`): one operation and the two views
//!   of its output instead of thirteen operations.
//! - The sparse trunk (`sparse_trunk.rs`): conv1, conv2 and the fully connected layer from
//!   where observations differ from a reference image, with its own backward; for plain
//!   (acting) networks also with the reference's pass kept across calls (`TrunkCache`).
//!
//! gemm itself runs serially (its own threading made a two-thread job slower on the 2-core
//! machine); with a second thread, `host_kernels::gemm_raw` splits the large products by rows,
//! each row computed as one thread computes it.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, DispatchTensorKind, Flex, TensorMetadata, backend_extension};
use burn::nn::Linear;
use burn::prelude::*;
use std::borrow::Cow;
use std::sync::Arc;

use super::host_kernels::{ImageLayout, PatchShape, affine, column_sums, gather, product, scatter_add};
use super::lstm_cell;
use super::mat::Mat;
use super::numerics::Numerics;
use super::portable_loss::{self, Targets};
use super::sparse_trunk::{self, TrunkParams, TrunkPass, TrunkReference, TrunkShape};

/// The operations, on flex and on autodiff over flex.
#[backend_extension(Flex, Autodiff)]
pub trait FlexOps: burn::backend::Backend {
    /// `x`: channels-last images `[n, h, w, channels]` -> patches `[n * h' * w', 9 * channels]`.
    fn conv3x3_patches(x: FloatTensor<Self>, stride: usize) -> FloatTensor<Self>;

    /// `x [n, in] . weight [in, out] + bias [out]`, its products in `numerics`.
    fn linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        numerics: Numerics,
    ) -> FloatTensor<Self>;

    /// `output`, taken to be `linear(x, weight, bias)` (the caller computed it with these
    /// values): the forward costs nothing, the backward is the linear layer's.
    fn linear_known(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        output: FloatTensor<Self>,
        numerics: Numerics,
    ) -> FloatTensor<Self>;

    /// The trunk of `observations` `[n, planes, h, w]` before the fully connected layer's
    /// activation, from where they differ from a reference image (see `sparse_trunk`): conv1's
    /// taps and bias, conv2's (at `stride`), the fully connected layer's.
    #[allow(clippy::too_many_arguments)]
    fn sparse_trunk(
        observations: FloatTensor<Self>,
        conv1_weight: FloatTensor<Self>,
        conv1_bias: FloatTensor<Self>,
        conv2_weight: FloatTensor<Self>,
        conv2_bias: FloatTensor<Self>,
        fc_weight: FloatTensor<Self>,
        fc_bias: FloatTensor<Self>,
        stride: usize,
        numerics: Numerics,
    ) -> FloatTensor<Self>;

    /// One LSTM step's element-wise part (`lstm_cell::forward`): `gates [batch, 4 * memory]` (input,
    /// forget, cell and output pre-activations) and the previous `cell [batch, memory]` ->
    /// `[2, batch, memory]`, the new hidden state and then the new cell.
    fn lstm_cell(gates: FloatTensor<Self>, cell: FloatTensor<Self>, numerics: Numerics) -> FloatTensor<Self>;

    /// The portable numerics' actor-critic loss (`portable_loss::forward`): `logits [n, actions]`
    /// and `values [n]` against `targets` -> `[3]`, the policy, value and entropy terms.
    fn actor_critic_loss(
        logits: FloatTensor<Self>,
        values: FloatTensor<Self>,
        targets: Targets,
    ) -> FloatTensor<Self>;
}

/// `[batch, memory]` of an LSTM cell state.
fn lstm_dims(cell: &FlexTensor) -> [usize; 2] {
    let dims = cell.shape();
    let [batch, memory] = dims[..] else {
        panic!("lstm_cell takes a cell state [batch, memory], not {dims:?}");
    };
    [batch, memory]
}

/// The shape of a gather from `[n, h, w, channels]`.
fn channels_last_shape(x: &FlexTensor, stride: usize) -> PatchShape {
    let dims = x.shape();
    let [images, h, w, channels] = dims[..] else {
        panic!("conv3x3_patches takes [n, h, w, channels], not {dims:?}");
    };
    PatchShape {
        images,
        image: [h, w],
        channels,
        stride,
    }
}

/// The f32 values of `x`, in order (copied only if `x` is a strided view).
fn values(x: &FlexTensor) -> Cow<'_, [f32]> {
    match x.as_slice::<f32>() {
        Some(values) => Cow::Borrowed(values),
        None => Cow::Owned(
            x.to_contiguous()
                .as_slice::<f32>()
                .expect("an f32 tensor")
                .to_vec(),
        ),
    }
}

fn flex_tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// `lhs [m, k] . rhs [k, n]` (either given transposed, as a view) plus `bias [n]` on every
/// row, if given, by gemm into a fresh buffer. flex's own matmul zeroes its output and then
/// copies it once more to realign it (`FlexTensor::empty`), a tenth of an update's time here.
fn matmul(
    numerics: Numerics,
    lhs: &FlexTensor,
    transpose_lhs: bool,
    rhs: &FlexTensor,
    transpose_rhs: bool,
    bias: Option<&FlexTensor>,
) -> FlexTensor {
    let (lhs, rhs) = (operand(lhs, transpose_lhs), operand(rhs, transpose_rhs));
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    let out = match bias {
        None => product(numerics, lhs, rhs),
        Some(bias) => affine(numerics, lhs, rhs, &values(bias)),
    };
    flex_tensor(out, [m, n])
}

/// A 2-d operand, transposed if asked.
fn operand(x: &FlexTensor, transpose: bool) -> Mat<'_> {
    let layout = x.layout();
    let (&[rows, columns], &[row_stride, column_stride]) = (&layout.shape()[..], layout.strides()) else {
        panic!("matmul of a {:?} tensor", layout.shape());
    };
    // gemm walks the operand from its first element; a flipped view would step before it.
    assert!(row_stride >= 0 && column_stride >= 0, "matmul of a flipped view");
    let mat = Mat {
        values: &x.storage::<f32>()[layout.start_offset()..],
        shape: [rows, columns],
        strides: [row_stride, column_stride],
    };
    if transpose { mat.t() } else { mat }
}

impl FlexOps for Flex {
    fn conv3x3_patches(x: FlexTensor, stride: usize) -> FlexTensor {
        let shape = channels_last_shape(&x, stride);
        let patches = gather(&values(&x), ImageLayout::ChannelsLast, &shape);
        flex_tensor(patches, [shape.rows(), shape.row_len()])
    }

    fn linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, numerics: Numerics) -> FlexTensor {
        matmul(numerics, &x, false, &weight, false, Some(&bias))
    }

    fn linear_known(
        _: FlexTensor,
        _: FlexTensor,
        _: FlexTensor,
        output: FlexTensor,
        _: Numerics,
    ) -> FlexTensor {
        output
    }

    fn sparse_trunk(
        observations: FlexTensor,
        conv1_weight: FlexTensor,
        conv1_bias: FlexTensor,
        conv2_weight: FlexTensor,
        conv2_bias: FlexTensor,
        fc_weight: FlexTensor,
        fc_bias: FlexTensor,
        stride: usize,
        numerics: Numerics,
    ) -> FlexTensor {
        let params = [
            conv1_weight,
            conv1_bias,
            conv2_weight,
            conv2_bias,
            fc_weight,
            fc_bias,
        ];
        let shape = trunk_shape(&observations, &params, stride);
        let pass = trunk_pass(numerics, &values(&observations), &shape, &params, &mut None);
        let [n, hidden] = [shape.images, shape.hidden];
        flex_tensor(pass.output, [n, hidden])
    }

    fn lstm_cell(gates: FlexTensor, cell: FlexTensor, numerics: Numerics) -> FlexTensor {
        let [batch, memory] = lstm_dims(&cell);
        let (out, _) = lstm_cell::forward(numerics, &values(&gates), &values(&cell), memory, false);
        flex_tensor(out, [2, batch, memory])
    }

    fn actor_critic_loss(logits: FlexTensor, values: FlexTensor, targets: Targets) -> FlexTensor {
        let terms = portable_loss::forward(&self::values(&logits), &self::values(&values), &targets);
        flex_tensor(terms.to_vec(), [3])
    }
}

/// The trunk's shape from its observations `[n, planes, h, w]` and parameters.
fn trunk_shape(observations: &FlexTensor, params: &[FlexTensor; 6], stride: usize) -> TrunkShape {
    let dims = observations.shape();
    let [images, planes, h, w] = dims[..] else {
        panic!("sparse_trunk takes observations [n, planes, h, w], not {dims:?}");
    };
    let out = |i: usize| params[i].shape()[1];
    TrunkShape {
        images,
        image: [h, w],
        planes,
        conv1: out(0),
        conv2: out(2),
        stride,
        hidden: out(4),
    }
}

/// The sparse trunk's forward pass on flex tensors.
fn trunk_pass(
    numerics: Numerics,
    observations: &[f32],
    shape: &TrunkShape,
    params: &[FlexTensor; 6],
    cache: &mut Option<Arc<TrunkReference>>,
) -> TrunkPass {
    let values = params.each_ref().map(values);
    sparse_trunk::forward(observations, shape, &trunk_params(numerics, &values), cache)
}

fn trunk_params<'a>(numerics: Numerics, values: &'a [Cow<'a, [f32]>; 6]) -> TrunkParams<'a> {
    TrunkParams {
        numerics,
        conv1: [&values[0], &values[1]],
        conv2: [&values[2], &values[3]],
        fc: [&values[4], &values[5]],
    }
}

/// The backward of the patches: the scatter-add.
#[derive(Debug)]
struct ScatterBack;

impl Backward<Flex, 1> for ScatterBack {
    type State = PatchShape;

    fn backward(self, ops: Ops<PatchShape, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let shape = ops.state;
        unary::<Flex, _>(ops.parents, ops.node, grads, |grad| {
            let [h, w] = shape.image;
            let input = scatter_add(&values(&grad), &shape);
            flex_tensor(input, [shape.images, h, w, shape.channels])
        });
    }
}

/// The backward of a linear layer, from its input and weight.
#[derive(Debug)]
struct LinearBack(Numerics);

impl Backward<Flex, 3> for LinearBack {
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [x_node, weight_node, bias_node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x, weight) = ops.state;
        if let Some(node) = bias_node {
            let outputs = grad.shape()[1];
            let sums = column_sums(&values(&grad), outputs);
            grads.register::<Flex>(node.id, flex_tensor(sums, [outputs]));
        }
        if let Some(node) = weight_node {
            grads.register::<Flex>(node.id, matmul(self.0, &x, true, &grad, false, None));
        }
        if let Some(node) = x_node {
            grads.register::<Flex>(node.id, matmul(self.0, &grad, false, &weight, true, None));
        }
    }
}

/// The backward of the sparse trunk, from its forward pass and parameters.
#[derive(Debug)]
struct TrunkBack(Numerics);

impl Backward<Flex, 6> for TrunkBack {
    type State = (TrunkPass, [FlexTensor; 6]);

    fn backward(self, ops: Ops<Self::State, 6>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let (pass, params) = ops.state;
        let values = params.each_ref().map(values);
        let trunk_grads = sparse_trunk::backward(&pass, &trunk_params(self.0, &values), &self::values(&grad));
        let [conv1, conv2, fc] = [trunk_grads.conv1, trunk_grads.conv2, trunk_grads.fc];
        let [w1, b1] = conv1;
        let [w2, b2] = conv2;
        let [wf, bf] = fc;
        for ((node, grad), param) in ops.parents.into_iter().zip([w1, b1, w2, b2, wf, bf]).zip(&params) {
            if let Some(node) = node {
                grads.register::<Flex>(node.id, flex_tensor(grad, param.shape()));
            }
        }
    }
}

/// The backward of an LSTM step's element-wise part, from its kept activations and the
/// previous cell.
#[derive(Debug)]
struct LstmBack;

impl Backward<Flex, 2> for LstmBack {
    type State = (Vec<f32>, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [gates_node, cell_node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (kept, cell) = ops.state;
        let [batch, memory] = lstm_dims(&cell);
        let (gates, previous) = lstm_cell::backward(&kept, &values(&cell), &values(&grad), memory);
        if let Some(node) = gates_node {
            grads.register::<Flex>(node.id, flex_tensor(gates, [batch, 4 * memory]));
        }
        if let Some(node) = cell_node {
            grads.register::<Flex>(node.id, flex_tensor(previous, [batch, memory]));
        }
    }
}

impl<C: CheckpointStrategy> FlexOps for Autodiff<Flex, C> {
    fn conv3x3_patches(x: FloatTensor<Self>, stride: usize) -> FloatTensor<Self> {
        let shape = channels_last_shape(x.primitive(), stride);
        match ScatterBack.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(shape, Flex::conv3x3_patches(x.into_primitive(), stride)),
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv3x3_patches(x.into_primitive(), stride)),
        }
    }

    fn linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        numerics: Numerics,
    ) -> FloatTensor<Self> {
        let output = Flex::linear(
            x.primitive().clone(),
            weight.primitive().clone(),
            bias.primitive().clone(),
            numerics,
        );
        record_linear::<C>(x, weight, bias, output, numerics)
    }

    fn linear_known(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        output: FloatTensor<Self>,
        numerics: Numerics,
    ) -> FloatTensor<Self> {
        record_linear::<C>(x, weight, bias, output.into_primitive(), numerics)
    }

    fn sparse_trunk(
        observations: FloatTensor<Self>,
        conv1_weight: FloatTensor<Self>,
        conv1_bias: FloatTensor<Self>,
        conv2_weight: FloatTensor<Self>,
        conv2_bias: FloatTensor<Self>,
        fc_weight: FloatTensor<Self>,
        fc_bias: FloatTensor<Self>,
        stride: usize,
        numerics: Numerics,
    ) -> FloatTensor<Self> {
        let tracked = [
            conv1_weight,
            conv1_bias,
            conv2_weight,
            conv2_bias,
            fc_weight,
            fc_bias,
        ];
        let nodes = tracked.each_ref().map(|p| p.node());
        let params = tracked.map(|p| p.into_primitive());
        let observations = observations.into_primitive();
        let shape = trunk_shape(&observations, &params, stride);
        let mut pass = trunk_pass(numerics, &values(&observations), &shape, &params, &mut None);
        let [n, hidden] = [pass.shape.images, pass.shape.hidden];
        let output = flex_tensor(std::mem::take(&mut pass.output), [n, hidden]);
        match TrunkBack(numerics).prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((pass, params), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }

    fn lstm_cell(gates: FloatTensor<Self>, cell: FloatTensor<Self>, numerics: Numerics) -> FloatTensor<Self> {
        let nodes = [gates.node(), cell.node()];
        let (gates, cell) = (gates.into_primitive(), cell.into_primitive());
        match LstmBack.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let [batch, memory] = lstm_dims(&cell);
                let (out, kept) = lstm_cell::forward(numerics, &values(&gates), &values(&cell), memory, true);
                prep.finish((kept, cell), flex_tensor(out, [2, batch, memory]))
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::lstm_cell(gates, cell, numerics)),
        }
    }

    fn actor_critic_loss(
        logits: FloatTensor<Self>,
        values: FloatTensor<Self>,
        targets: Targets,
    ) -> FloatTensor<Self> {
        let nodes = [logits.node(), values.node()];
        let (logits, values) = (logits.into_primitive(), values.into_primitive());
        let terms = Flex::actor_critic_loss(logits.clone(), values.clone(), targets.clone());
        match LossBack.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((logits, values, targets), terms),
            OpsKind::UnTracked(prep) => prep.finish(terms),
        }
    }
}

/// The backward of the portable loss, from its logits, values and targets.
#[derive(Debug)]
struct LossBack;

impl Backward<Flex, 2> for LossBack {
    type State = (FlexTensor, FlexTensor, Targets);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [logits_node, values_node] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (logits, values, targets) = ops.state;
        let weights: [f32; 3] = self::values(&grad)[..].try_into().expect("three loss terms");
        let (logit_grads, value_grads) =
            portable_loss::backward(&self::values(&logits), &self::values(&values), &targets, weights);
        if let Some(node) = logits_node {
            grads.register::<Flex>(node.id, flex_tensor(logit_grads, logits.shape()));
        }
        if let Some(node) = values_node {
            grads.register::<Flex>(node.id, flex_tensor(value_grads, values.shape()));
        }
    }
}

/// `output` (of a linear layer on `x`, `weight`, `bias`) with the layer's backward recorded.
fn record_linear<C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<Flex, C>>,
    weight: FloatTensor<Autodiff<Flex, C>>,
    bias: FloatTensor<Autodiff<Flex, C>>,
    output: FlexTensor,
    numerics: Numerics,
) -> FloatTensor<Autodiff<Flex, C>> {
    let nodes = [x.node(), weight.node(), bias.node()];
    match LinearBack(numerics)
        .prepare::<C>(nodes)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish((x.into_primitive(), weight.into_primitive()), output),
        OpsKind::UnTracked(prep) => prep.finish(output),
    }
}

/// Whether `device` (plain or autodiff) runs these operations.
pub fn runs_flex_ops(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// `x`'s patches by the flex operation (see `FlexOps`); `x` must be on flex.
pub fn flex_patches(x: Tensor<4>, stride: usize) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as FlexOps>::conv3x3_patches(x.into_dispatch(), stride))
}

/// `layer.forward(x)`, by `FlexOps::linear` on flex, its products in `numerics`.
pub fn linear(layer: &Linear, x: Tensor<2>, numerics: Numerics) -> Tensor<2> {
    if !runs_flex_ops(&x.device()) {
        return layer.forward(x);
    }
    let bias = match &layer.bias {
        Some(bias) => bias.val(),
        // The LSTM's recurrent product (portable numerics only): a zero start adds nothing.
        None => Tensor::zeros([layer.weight.dims()[1]], &x.device()),
    };
    Tensor::from_dispatch(<Dispatch as FlexOps>::linear(
        x.into_dispatch(),
        layer.weight.val().into_dispatch(),
        bias.into_dispatch(),
        numerics,
    ))
}

/// The portable numerics' loss terms `[3]` (policy, value, entropy) of `logits [n, actions]`
/// and `values [n]` against `targets`; on flex only.
pub fn actor_critic_loss(logits: Tensor<2>, values: Tensor<1>, targets: Targets) -> Tensor<1> {
    Tensor::from_dispatch(<Dispatch as FlexOps>::actor_critic_loss(
        logits.into_dispatch(),
        values.into_dispatch(),
        targets,
    ))
}

/// The trunk before the fully connected layer's activation, by `FlexOps::sparse_trunk`:
/// observations `[n, planes, h, w]`, conv1 and conv2 (their taps, conv2 at `stride`), fc.
pub fn sparse_trunk(
    observations: Tensor<4>,
    conv1: &Linear,
    conv2: &Linear,
    fc: &Linear,
    stride: usize,
    numerics: Numerics,
) -> Tensor<2> {
    let [[w1, b1], [w2, b2], [wf, bf]] = [conv1, conv2, fc].map(|layer| {
        let bias = layer.bias.as_ref().expect("a bias");
        [layer.weight.val().into_dispatch(), bias.val().into_dispatch()]
    });
    let observations = observations.into_dispatch();
    Tensor::from_dispatch(<Dispatch as FlexOps>::sparse_trunk(
        observations,
        w1,
        b1,
        w2,
        b2,
        wf,
        bf,
        stride,
        numerics,
    ))
}

/// The sparse trunk's reference pass, kept across calls with the same weights: acting's steps
/// of one unroll, which share the weights and (in the global view) the reference image.
#[derive(Default)]
pub struct TrunkCache {
    /// The weights the reference was computed with, held so their values cannot change: flex
    /// writes in place only into storage it alone holds.
    weights: Option<[FlexTensor; 6]>,
    reference: Option<Arc<TrunkReference>>,
}

/// `sparse_trunk` of a network on the plain flex device, reusing `cache`'s reference pass while
/// its weights are the same tensors; `None` for a network elsewhere (autodiff included).
pub fn sparse_trunk_cached(
    observations: &[f32],
    shape: &TrunkShape,
    [conv1, conv2, fc]: [&Linear; 3],
    cache: &mut TrunkCache,
    numerics: Numerics,
) -> Option<Tensor<2>> {
    fn plain_flex<const D: usize>(tensor: Tensor<D>) -> Option<FlexTensor> {
        match tensor.into_dispatch().kind {
            DispatchTensorKind::Flex(tensor) => Some(tensor.float()),
            _ => None,
        }
    }
    let [[w1, b1], [w2, b2], [wf, bf]] = [conv1, conv2, fc].map(|layer| {
        let bias = layer.bias.as_ref().expect("a bias");
        [plain_flex(layer.weight.val()), plain_flex(bias.val())]
    });
    let params = [w1?, b1?, w2?, b2?, wf?, bf?];
    let same = |held: &[FlexTensor; 6]| {
        held.iter().zip(&params).all(|(held, param)| {
            held.storage::<f32>().as_ptr() == param.storage::<f32>().as_ptr()
                && held.layout() == param.layout()
        })
    };
    if !cache.weights.as_ref().is_some_and(same) {
        cache.reference = None;
    }
    let pass = trunk_pass(numerics, observations, shape, &params, &mut cache.reference);
    cache.weights = Some(params);
    let output = TensorData::new(pass.output, [shape.images, shape.hidden]);
    Some(Tensor::from_data(output, &conv1.weight.device()))
}

/// One LSTM step's element-wise part by `FlexOps::lstm_cell` (on flex): `gates [batch, 4 *
/// memory]` and the previous `cell [batch, memory]` -> the new hidden state and cell.
pub fn lstm_cell(gates: Tensor<2>, cell: Tensor<2>, numerics: Numerics) -> (Tensor<2>, Tensor<2>) {
    let [batch, memory] = cell.dims();
    let both: Tensor<3> = Tensor::from_dispatch(<Dispatch as FlexOps>::lstm_cell(
        gates.into_dispatch(),
        cell.into_dispatch(),
        numerics,
    ));
    let [hidden, cell] = [0, 1].map(|i| both.clone().narrow(0, i, 1).reshape([batch, memory]));
    (hidden, cell)
}

/// `layer.forward(x)` when `output` already holds it (computed with the same weights, on the
/// plain device): on flex only the backward is recorded, elsewhere the layer runs again.
pub fn linear_known(layer: &Linear, x: Tensor<2>, output: Tensor<2>, numerics: Numerics) -> Tensor<2> {
    match &layer.bias {
        Some(bias) if runs_flex_ops(&x.device()) => {
            Tensor::from_dispatch(<Dispatch as FlexOps>::linear_known(
                x.into_dispatch(),
                layer.weight.val().into_dispatch(),
                bias.val().into_dispatch(),
                Tensor::from_inner(output).into_dispatch(),
                numerics,
            ))
        }
        _ => layer.forward(x),
    }
}
