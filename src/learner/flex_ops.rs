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

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::Linear;
use burn::prelude::*;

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
            }
        }
    }
}

/// A stretch of neighbours in a patch row (see `PatchShape::for_each_stretch`).
#[derive(Clone, Copy)]
enum Stretch {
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
    let mut transposed = Vec::new();
    let input = match layout {
        ImageLayout::ChannelsLast => input,
        ImageLayout::ChannelsFirst => {
            transposed.resize(input.len(), 0.0);
            for (planes, pixels) in input
                .chunks_exact(c * h * w)
                .zip(transposed.chunks_exact_mut(c * h * w))
            {
                for (channel, plane) in planes.chunks_exact(h * w).enumerate() {
                    for (pixel, &value) in plane.iter().enumerate() {
                        pixels[pixel * c + channel] = value;
                    }
                }
            }
            &transposed
        }
    };
    // Written front to back, so nothing is zeroed twice.
    let mut patches = Vec::with_capacity(shape.rows() * shape.row_len());
    shape.for_each_stretch(|stretch| match stretch {
        Stretch::Padding(taps) => patches.extend(std::iter::repeat_n(0.0, taps * c)),
        Stretch::Pixels(pixel, taps) => patches.extend_from_slice(&input[pixel * c..][..taps * c]),
    });
    patches
}

/// The adjoint of `gather` for channels-last images: adds every patch entry back onto the
/// input value it was read from.
fn scatter_add(patches: &[f32], shape: &PatchShape) -> Vec<f32> {
    let [h, w] = shape.image;
    let c = shape.channels;
    let mut input = vec![0.0; shape.images * h * w * c];
    let mut at = 0;
    shape.for_each_stretch(|stretch| match stretch {
        Stretch::Padding(taps) => at += taps * c,
        Stretch::Pixels(pixel, taps) => {
            let from = &patches[at..][..taps * c];
            for (sum, value) in input[pixel * c..][..taps * c].iter_mut().zip(from) {
                *sum += value;
            }
            at += taps * c;
        }
    });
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

/// `f` on the contiguous f32 values of `x`.
fn with_values<R>(x: &FlexTensor, f: impl FnOnce(&[f32]) -> R) -> R {
    match x.as_slice::<f32>() {
        Some(values) => f(values),
        None => f(x.to_contiguous().as_slice::<f32>().expect("an f32 tensor")),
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
    let (lhs, lhs_strides, [m, k]) = operand(lhs, transpose_lhs);
    let (rhs, rhs_strides, [rhs_k, n]) = operand(rhs, transpose_rhs);
    assert_eq!(k, rhs_k, "matmul of [{m}, {k}] and [{rhs_k}, {n}]");
    assert!(k > 0 && m * n > 0, "matmul of an empty matrix");
    let mut out: Vec<f32> = Vec::with_capacity(m * n);
    if let Some(bias) = bias {
        with_values(bias, |bias| (0..m).for_each(|_| out.extend_from_slice(bias)));
        assert_eq!(out.len(), m * n, "a bias of {n} values");
    }
    let parallelism = if m * n * k >= PARALLEL_GEMM && rayon::current_num_threads() > 1 {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    let read_dst = bias.is_some();
    // SAFETY: the operands' pointers and strides come from their layouts (in bounds for
    // [m, k] and [k, n]), `out` has room for m * n values, and gemm writes all of them; it reads
    // them only with `read_dst`, when the bias rows have been written.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            read_dst,
            lhs.as_ptr(),
            lhs_strides[1],
            lhs_strides[0],
            rhs.as_ptr(),
            rhs_strides[1],
            rhs_strides[0],
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
        out.set_len(m * n);
    }
    flex_tensor(out, [m, n])
}

/// Products at least this large (m * n * k) use all of rayon's threads, as flex's own matmul.
const PARALLEL_GEMM: usize = 192 * 192 * 192;

/// A 2-d operand: its values from its first element, its `[row, column]` strides and its shape,
/// transposed if asked.
fn operand(x: &FlexTensor, transpose: bool) -> (&[f32], [isize; 2], [usize; 2]) {
    let layout = x.layout();
    let (&[rows, columns], &[row_stride, column_stride]) = (&layout.shape()[..], layout.strides()) else {
        panic!("matmul of a {:?} tensor", layout.shape());
    };
    // gemm walks the operand from its first element; a flipped view would step before it.
    assert!(row_stride >= 0 && column_stride >= 0, "matmul of a flipped view");
    let values = &x.storage::<f32>()[layout.start_offset()..];
    if transpose {
        (values, [column_stride, row_stride], [columns, rows])
    } else {
        (values, [row_stride, column_stride], [rows, columns])
    }
}

impl FlexOps for Flex {
    fn conv3x3_patches(x: FlexTensor, stride: usize) -> FlexTensor {
        let shape = channels_last_shape(&x, stride);
        let patches = with_values(&x, |input| gather(input, ImageLayout::ChannelsLast, &shape));
        flex_tensor(patches, [shape.rows(), shape.row_len()])
    }

    fn linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        matmul(&x, false, &weight, false, Some(&bias))
    }

    fn linear_known(_: FlexTensor, _: FlexTensor, _: FlexTensor, output: FlexTensor) -> FlexTensor {
        output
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
            let input = with_values(&grad, |patches| scatter_add(patches, &shape));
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
            let sums = with_values(&grad, |grad| {
                let mut sums = vec![0.0; outputs];
                for row in grad.chunks_exact(outputs) {
                    sums.iter_mut().zip(row).for_each(|(sum, value)| *sum += value);
                }
                sums
            });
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
