//! Custom operations of burn's flex backend, each with a hand-written backward:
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
//! - The sparse trunk (`sparse_trunk.rs`): conv1, conv2 and the fully connected layer from
//!   where observations differ from a reference image, with its own backward; for plain
//!   (acting) networks also with the reference's pass kept across calls (`TrunkCache`).
//!
//! gemm always runs serially: its own threading, and splitting products over threads, made a
//! two-thread job slower on the 2-core machine (`obslearn bench train --threads 2`).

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

use super::sparse_trunk::{self, TrunkParams, TrunkPass, TrunkReference, TrunkShape};

/// How a batch of images lies in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageLayout {
    /// `[n, channels, h, w]`, as the world writes observations.
    ChannelsFirst,
    /// `[n, h, w, channels]`, as the convolutions pass activations on.
    ChannelsLast,
}

/// The geometry of one gather: `images` of `[height, width]` with `channels`, output pixels
/// every `stride`-th row and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PatchShape {
    pub images: usize,
    pub image: [usize; 2],
    pub channels: usize,
    pub stride: usize,
}

impl PatchShape {
    /// The output's `[height, width]`.
    pub fn out(&self) -> [usize; 2] {
        self.image.map(|n| n.div_ceil(self.stride))
    }

    /// One row per output pixel.
    pub fn rows(&self) -> usize {
        let [h, w] = self.out();
        self.images * h * w
    }

    /// Nine neighbours of all channels per row: tap `dy * 3 + dx`, then channel.
    pub fn row_len(&self) -> usize {
        9 * self.channels
    }

    /// Walks the patch rows in order and calls `visit` for each stretch of them: the padding
    /// (`Padding(taps)`, that many neighbours outside the image) or `Pixels(pixel, taps)`, input
    /// pixels `pixel..pixel + taps` (`pixel = image * h * w + y * w + x`). The stretches of one
    /// row add up to its nine neighbours; a stretch of pixels is one row of the 3x3 window, so
    /// with channels last it is contiguous in both the patches and the input.
    fn for_each_stretch(&self, mut visit: impl FnMut(Stretch)) {
        let [h, w] = self.image;
        for image in 0..self.images {
            for y in (0..h).step_by(self.stride) {
                for x in (0..w).step_by(self.stride) {
                    window_stretches(image, self.image, [y, x], &mut visit);
                }
            }
        }
    }
}

/// The stretches of one patch row: the 3x3 window of `image` centred on `[y, x]`.
pub(super) fn window_stretches(
    image: usize,
    [h, w]: [usize; 2],
    [y, x]: [usize; 2],
    visit: &mut impl FnMut(Stretch),
) {
    // The window's columns x - 1..=x + 1, clipped to the image.
    let left = x.saturating_sub(1);
    let taps = (x + 2).min(w) - left;
    for dy in 0..3 {
        let Some(yy) = (y + dy).checked_sub(1).filter(|&yy| yy < h) else {
            visit(Stretch::Padding(3));
            continue;
        };
        if x == 0 {
            visit(Stretch::Padding(1));
        }
        visit(Stretch::Pixels((image * h + yy) * w + left, taps));
        if x + 1 == w {
            visit(Stretch::Padding(1));
        }
    }
}

/// A stretch of neighbours in a patch row (see `PatchShape::for_each_stretch`).
#[derive(Clone, Copy)]
pub(super) enum Stretch {
    Padding(usize),
    Pixels(usize, usize),
}

/// The 3x3 neighbourhood of every output pixel of `input`, one row each (`[rows, 9 *
/// channels]`); neighbours outside the image (the padding) read as zero. Channels-first input
/// is transposed first.
pub fn gather(input: &[f32], layout: ImageLayout, shape: &PatchShape) -> Vec<f32> {
    let [h, w] = shape.image;
    let c = shape.channels;
    assert_eq!(input.len(), shape.images * c * h * w, "input of {shape:?}");
    let transposed;
    let input = match layout {
        ImageLayout::ChannelsLast => input,
        ImageLayout::ChannelsFirst => {
            transposed = channels_last(input, c, h * w);
            &transposed
        }
    };
    // Written front to back, so nothing is zeroed twice.
    let mut patches = Vec::with_capacity(shape.rows() * shape.row_len());
    shape.for_each_stretch(|stretch| push_stretch(&mut patches, input, c, stretch));
    patches
}

/// Channels-first images `[n, channels, cells]` as channels-last `[n, cells, channels]`.
pub(super) fn channels_last(input: &[f32], channels: usize, cells: usize) -> Vec<f32> {
    let mut transposed = vec![0.0; input.len()];
    for (planes, pixels) in input
        .chunks_exact(channels * cells)
        .zip(transposed.chunks_exact_mut(channels * cells))
    {
        for (channel, plane) in planes.chunks_exact(cells).enumerate() {
            for (pixel, &value) in plane.iter().enumerate() {
                pixels[pixel * channels + channel] = value;
            }
        }
    }
    transposed
}

/// Appends one stretch of a patch row read from channels-last `input`.
pub(super) fn push_stretch(patches: &mut Vec<f32>, input: &[f32], channels: usize, stretch: Stretch) {
    match stretch {
        Stretch::Padding(taps) => patches.extend(std::iter::repeat_n(0.0, taps * channels)),
        Stretch::Pixels(pixel, taps) => {
            patches.extend_from_slice(&input[pixel * channels..][..taps * channels])
        }
    }
}

/// Adds the stretch of patch values at `*at` back onto channels-last `input`; moves `at` on.
pub(super) fn add_stretch(
    input: &mut [f32],
    patches: &[f32],
    at: &mut usize,
    channels: usize,
    stretch: Stretch,
) {
    let taps = match stretch {
        Stretch::Padding(taps) => taps,
        Stretch::Pixels(pixel, taps) => {
            let from = &patches[*at..][..taps * channels];
            for (sum, value) in input[pixel * channels..][..taps * channels].iter_mut().zip(from) {
                *sum += value;
            }
            taps
        }
    };
    *at += taps * channels;
}

/// The adjoint of `gather` for channels-last images: adds every patch entry back onto the
/// input value it was read from.
pub(super) fn scatter_add(patches: &[f32], shape: &PatchShape) -> Vec<f32> {
    let [h, w] = shape.image;
    let c = shape.channels;
    let mut input = vec![0.0; shape.images * h * w * c];
    let mut at = 0;
    shape.for_each_stretch(|stretch| add_stretch(&mut input, patches, &mut at, c, stretch));
    input
}

/// The operations, on flex and on autodiff over flex.
#[backend_extension(Flex, Autodiff)]
pub trait FlexOps: burn::backend::Backend {
    /// `x`: channels-last images `[n, h, w, channels]` -> patches `[n * h' * w', 9 * channels]`.
    fn conv3x3_patches(x: FloatTensor<Self>, stride: usize) -> FloatTensor<Self>;

    /// `x [n, in] . weight [in, out] + bias [out]`.
    fn linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `output`, taken to be `linear(x, weight, bias)` (the caller computed it with these
    /// values): the forward costs nothing, the backward is the linear layer's.
    fn linear_known(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        output: FloatTensor<Self>,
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
    ) -> FloatTensor<Self>;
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
    lhs: &FlexTensor,
    transpose_lhs: bool,
    rhs: &FlexTensor,
    transpose_rhs: bool,
    bias: Option<&FlexTensor>,
) -> FlexTensor {
    let (lhs, rhs) = (operand(lhs, transpose_lhs), operand(rhs, transpose_rhs));
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    let out = match bias {
        None => product(lhs, rhs),
        Some(bias) => affine(lhs, rhs, &values(bias)),
    };
    flex_tensor(out, [m, n])
}

/// `lhs . rhs` plus `bias` on every row, into a fresh row-major buffer (the bias rows are gemm's
/// initial values, so nothing is zeroed first).
pub(super) fn affine(lhs: Mat, rhs: Mat, bias: &[f32]) -> Vec<f32> {
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    assert_eq!(bias.len(), n, "a bias of {n} values");
    let mut out = Vec::with_capacity(m * n);
    (0..m).for_each(|_| out.extend_from_slice(bias));
    add_product(&mut out, lhs, rhs);
    out
}

/// The sums of the columns of row-major `x` (`columns` wide).
pub(super) fn column_sums(x: &[f32], columns: usize) -> Vec<f32> {
    let mut sums = vec![0.0; columns];
    for row in x.chunks_exact(columns) {
        sums.iter_mut().zip(row).for_each(|(sum, value)| *sum += value);
    }
    sums
}

/// A matrix view of f32 values: its `[rows, columns]` and their strides, from `values[0]`.
#[derive(Clone, Copy)]
pub(super) struct Mat<'a> {
    values: &'a [f32],
    shape: [usize; 2],
    strides: [isize; 2],
}

impl<'a> Mat<'a> {
    /// `values` as a row-major `[rows, columns]` matrix.
    pub fn new(values: &'a [f32], rows: usize, columns: usize) -> Self {
        assert!(
            values.len() >= rows * columns,
            "{} values for [{rows}, {columns}]",
            values.len()
        );
        Self {
            values,
            shape: [rows, columns],
            strides: [columns as isize, 1],
        }
    }

    pub fn t(self) -> Self {
        Self {
            values: self.values,
            shape: [self.shape[1], self.shape[0]],
            strides: [self.strides[1], self.strides[0]],
        }
    }
}

/// `lhs . rhs` into a fresh row-major buffer.
pub(super) fn product(lhs: Mat, rhs: Mat) -> Vec<f32> {
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    let mut out = Vec::with_capacity(m * n);
    // SAFETY: `out` has room for m * n values; gemm writes all of them and reads none.
    unsafe {
        gemm_raw(out.as_mut_ptr(), false, lhs, rhs);
        out.set_len(m * n);
    }
    out
}

/// `out += lhs . rhs`, `out` row-major.
pub(super) fn add_product(out: &mut [f32], lhs: Mat, rhs: Mat) {
    assert_eq!(out.len(), lhs.shape[0] * rhs.shape[1], "the product's size");
    // SAFETY: `out` holds exactly the m * n values gemm reads and writes.
    unsafe { gemm_raw(out.as_mut_ptr(), true, lhs, rhs) }
}

/// # Safety
/// `out` must have room for the row-major `[m, n]` product; with `read_dst` its values must be
/// initialised (they are added to).
unsafe fn gemm_raw(out: *mut f32, read_dst: bool, lhs: Mat, rhs: Mat) {
    let ([m, k], [rhs_k, n]) = (lhs.shape, rhs.shape);
    assert_eq!(k, rhs_k, "matmul of [{m}, {k}] and [{rhs_k}, {n}]");
    if m * n == 0 {
        return;
    }
    if k == 0 {
        if !read_dst {
            // SAFETY: the caller gives room for m * n values.
            unsafe { out.write_bytes(0, m * n) };
        }
        return;
    }
    let last = |mat: Mat| {
        (mat.shape[0] - 1) * mat.strides[0] as usize + (mat.shape[1] - 1) * mat.strides[1] as usize
    };
    assert!(
        last(lhs) < lhs.values.len() && last(rhs) < rhs.values.len(),
        "a view past its values"
    );
    // SAFETY: the operands' last elements are in bounds (checked above, strides not negative),
    // and the caller gives `out` room for m * n values, initialised if they are read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out,
            1,
            n as isize,
            read_dst,
            lhs.values.as_ptr(),
            lhs.strides[1],
            lhs.strides[0],
            rhs.values.as_ptr(),
            rhs.strides[1],
            rhs.strides[0],
            1.0,
            1.0,
            false,
            false,
            false,
            // Serial even with more threads: gemm's threading made one job slower here
            // (`obslearn bench train --threads 2`), and so did splitting products over threads.
            gemm::Parallelism::None,
        )
    }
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

    fn linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        matmul(&x, false, &weight, false, Some(&bias))
    }

    fn linear_known(_: FlexTensor, _: FlexTensor, _: FlexTensor, output: FlexTensor) -> FlexTensor {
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
        let pass = trunk_pass(&values(&observations), &shape, &params, &mut None);
        let [n, hidden] = [shape.images, shape.hidden];
        flex_tensor(pass.output, [n, hidden])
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
    observations: &[f32],
    shape: &TrunkShape,
    params: &[FlexTensor; 6],
    cache: &mut Option<Arc<TrunkReference>>,
) -> TrunkPass {
    let values = params.each_ref().map(values);
    sparse_trunk::forward(observations, shape, &trunk_params(&values), cache)
}

fn trunk_params<'a>(values: &'a [Cow<'a, [f32]>; 6]) -> TrunkParams<'a> {
    TrunkParams {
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
struct LinearBack;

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
            grads.register::<Flex>(node.id, matmul(&x, true, &grad, false, None));
        }
        if let Some(node) = x_node {
            grads.register::<Flex>(node.id, matmul(&grad, false, &weight, true, None));
        }
    }
}

/// The backward of the sparse trunk, from its forward pass and parameters.
#[derive(Debug)]
struct TrunkBack;

impl Backward<Flex, 6> for TrunkBack {
    type State = (TrunkPass, [FlexTensor; 6]);

    fn backward(self, ops: Ops<Self::State, 6>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let (pass, params) = ops.state;
        let values = params.each_ref().map(values);
        let trunk_grads = sparse_trunk::backward(&pass, &trunk_params(&values), &self::values(&grad));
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

impl<C: CheckpointStrategy> FlexOps for Autodiff<Flex, C> {
    fn conv3x3_patches(x: FloatTensor<Self>, stride: usize) -> FloatTensor<Self> {
        let shape = channels_last_shape(x.primitive(), stride);
        match ScatterBack.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(shape, Flex::conv3x3_patches(x.into_primitive(), stride)),
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv3x3_patches(x.into_primitive(), stride)),
        }
    }

    fn linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>) -> FloatTensor<Self> {
        let output = Flex::linear(
            x.primitive().clone(),
            weight.primitive().clone(),
            bias.primitive().clone(),
        );
        record_linear::<C>(x, weight, bias, output)
    }

    fn linear_known(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        output: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        record_linear::<C>(x, weight, bias, output.into_primitive())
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
        let mut pass = trunk_pass(&values(&observations), &shape, &params, &mut None);
        let [n, hidden] = [pass.shape.images, pass.shape.hidden];
        let output = flex_tensor(std::mem::take(&mut pass.output), [n, hidden]);
        match TrunkBack.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish((pass, params), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

/// `output` (of a linear layer on `x`, `weight`, `bias`) with the layer's backward recorded.
fn record_linear<C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<Flex, C>>,
    weight: FloatTensor<Autodiff<Flex, C>>,
    bias: FloatTensor<Autodiff<Flex, C>>,
    output: FlexTensor,
) -> FloatTensor<Autodiff<Flex, C>> {
    let nodes = [x.node(), weight.node(), bias.node()];
    match LinearBack.prepare::<C>(nodes).compute_bound().stateful() {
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

/// `layer.forward(x)`, by `FlexOps::linear` on flex.
pub fn linear(layer: &Linear, x: Tensor<2>) -> Tensor<2> {
    match &layer.bias {
        Some(bias) if runs_flex_ops(&x.device()) => Tensor::from_dispatch(<Dispatch as FlexOps>::linear(
            x.into_dispatch(),
            layer.weight.val().into_dispatch(),
            bias.val().into_dispatch(),
        )),
        _ => layer.forward(x),
    }
}

/// The trunk before the fully connected layer's activation, by `FlexOps::sparse_trunk`:
/// observations `[n, planes, h, w]`, conv1 and conv2 (their taps, conv2 at `stride`), fc.
pub fn sparse_trunk(
    observations: Tensor<4>,
    conv1: &Linear,
    conv2: &Linear,
    fc: &Linear,
    stride: usize,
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
    let pass = trunk_pass(observations, shape, &params, &mut cache.reference);
    cache.weights = Some(params);
    let output = TensorData::new(pass.output, [shape.images, shape.hidden]);
    Some(Tensor::from_data(output, &conv1.weight.device()))
}

/// `layer.forward(x)` when `output` already holds it (computed with the same weights, on the
/// plain device): on flex only the backward is recorded, elsewhere the layer runs again.
pub fn linear_known(layer: &Linear, x: Tensor<2>, output: Tensor<2>) -> Tensor<2> {
    match &layer.bias {
        Some(bias) if runs_flex_ops(&x.device()) => {
            Tensor::from_dispatch(<Dispatch as FlexOps>::linear_known(
                x.into_dispatch(),
                layer.weight.val().into_dispatch(),
                bias.val().into_dispatch(),
                Tensor::from_inner(output).into_dispatch(),
            ))
        }
        _ => layer.forward(x),
    }
}
