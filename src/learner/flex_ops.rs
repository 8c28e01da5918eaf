//! Custom operations of burn's flex backend, each with a hand-written backward:
//!
//! - The neighbourhoods of a 3x3, padding-1 convolution ("im2col"), also gathered on the host.
//!   A convolution is then one matrix product of the patches with the taps (`Conv3x3`). flex's
//!   own `Conv2d` was the hot spot of training, and composing the gather from burn operations
//!   (pad, `select`) left `select`'s scalar scatter-add as a tenth of the update; these loops
//!   copy and add whole channel rows instead (`obslearn bench conv`).
//! - A linear layer whose output is already known: the update's forward pass repeats what
//!   acting computed with the same weights, so it takes acting's output and only records the
//!   backward (`ActorCritic::features_known`).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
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

/// Writes the 3x3 neighbourhood of every output pixel of `input` as one row of `patches`
/// (`[rows, 9 * channels]`); neighbours outside the image (the padding) read as zero.
/// Channels-first input is first transposed into `scratch`.
pub fn gather(
    input: &[f32],
    layout: ImageLayout,
    shape: &PatchShape,
    scratch: &mut Vec<f32>,
    patches: &mut Vec<f32>,
) {
    let [h, w] = shape.image;
    let c = shape.channels;
    assert_eq!(input.len(), shape.images * c * h * w, "input of {shape:?}");
    let input = match layout {
        ImageLayout::ChannelsLast => input,
        ImageLayout::ChannelsFirst => {
            scratch.clear();
            scratch.resize(input.len(), 0.0);
            for (planes, pixels) in input
                .chunks_exact(c * h * w)
                .zip(scratch.chunks_exact_mut(c * h * w))
            {
                for (channel, plane) in planes.chunks_exact(h * w).enumerate() {
                    for (pixel, &value) in plane.iter().enumerate() {
                        pixels[pixel * c + channel] = value;
                    }
                }
            }
            scratch
        }
    };
    // Written front to back, so nothing is zeroed twice.
    patches.clear();
    patches.reserve(shape.rows() * shape.row_len());
    shape.for_each_stretch(|stretch| match stretch {
        Stretch::Padding(taps) => patches.extend(std::iter::repeat_n(0.0, taps * c)),
        Stretch::Pixels(pixel, taps) => patches.extend_from_slice(&input[pixel * c..][..taps * c]),
    });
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

    /// `output`, taken to be `x [n, in] . weight [in, out] + bias [out]` (the caller computed
    /// it with these values): the forward costs nothing, the backward is the linear layer's.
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

impl FlexOps for Flex {
    fn conv3x3_patches(x: FlexTensor, stride: usize) -> FlexTensor {
        let shape = channels_last_shape(&x, stride);
        let mut patches = Vec::new();
        with_values(&x, |input| {
            gather(
                input,
                ImageLayout::ChannelsLast,
                &shape,
                &mut Vec::new(),
                &mut patches,
            )
        });
        flex_tensor(patches, [shape.rows(), shape.row_len()])
    }

    fn linear_known(_: FlexTensor, _: FlexTensor, _: FlexTensor, output: FlexTensor) -> FlexTensor {
        output
    }
}

impl<C: CheckpointStrategy> FlexOps for Autodiff<Flex, C> {
    fn conv3x3_patches(x: FloatTensor<Self>, stride: usize) -> FloatTensor<Self> {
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

        let shape = channels_last_shape(x.primitive(), stride);
        match ScatterBack.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(shape, Flex::conv3x3_patches(x.into_primitive(), stride)),
            OpsKind::UnTracked(prep) => prep.finish(Flex::conv3x3_patches(x.into_primitive(), stride)),
        }
    }

    fn linear_known(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        output: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct LinearBack;

        impl Backward<Flex, 3> for LinearBack {
            /// The input and the weight.
            type State = (FlexTensor, FlexTensor);

            fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [x_node, weight_node, bias_node] = ops.parents;
                let grad = grads.consume::<Flex>(&ops.node);
                let (x, weight) = ops.state;
                if let Some(node) = bias_node {
                    let outputs = grad.shape()[1];
                    let sum = Flex::float_sum_dim(grad.clone(), 0);
                    grads.register::<Flex>(node.id, Flex::float_reshape(sum, [outputs].into()));
                }
                if let Some(node) = weight_node {
                    let x_t = Flex::float_transpose(x);
                    grads.register::<Flex>(node.id, Flex::float_matmul(x_t, grad.clone()));
                }
                if let Some(node) = x_node {
                    let weight_t = Flex::float_transpose(weight);
                    grads.register::<Flex>(node.id, Flex::float_matmul(grad, weight_t));
                }
            }
        }

        let nodes = [x.node(), weight.node(), bias.node()];
        match LinearBack.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let state = (x.into_primitive(), weight.into_primitive());
                prep.finish(state, output.into_primitive())
            }
            OpsKind::UnTracked(prep) => prep.finish(output.into_primitive()),
        }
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

/// `FlexOps::linear_known` on the tensors of a layer; all on one flex device.
pub fn flex_linear_known(x: Tensor<2>, weight: Tensor<2>, bias: Tensor<1>, output: Tensor<2>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as FlexOps>::linear_known(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
        output.into_dispatch(),
    ))
}
