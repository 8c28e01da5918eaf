//! The trunk (conv1, ReLU, conv2, ReLU, the fully connected layer before its activation)
//! computed from where each observation differs from a reference image, forward and backward.
//!
//! Why: in the global view three of the four planes are one-hot and the wall plane is the same
//! for every environment of a level, so an observation differs from the walls-only image in at
//! most three cells. A conv output can differ from the reference's only where its receptive
//! field covers such a cell (3x3 for conv1, 5x5 for conv2), and the fully connected layer is
//! linear in conv2's output. So the trunk of an observation is the reference's plus what the
//! few differing conv2 outputs add, and the backward splits the same way: the clean positions
//! share the reference's patches and masks, so their gradients are sums over the batch. The
//! arithmetic is exact; only the order of the additions differs from the dense product.
//! In the local view most of the window differs, and the dense path is faster (`pays`).
//!
//! Layouts: observations `[n, planes, h, w]` as the world writes them; conv weights are taps
//! `[9 * in, out]` as `Conv3x3` holds them; the fully connected weight is `[h' * w' * c2,
//! hidden]`, its rows ordered pixel-major, channel-minor (channels last), as `convolutions`
//! flattens.

use super::mat::Mat;
use super::numerics::Numerics;
use std::sync::Arc;

use super::host_kernels::{
    ImageLayout, PatchShape, add_product, add_stretch, affine, channels_last, column_sums, gather, product,
    push_stretch, scatter_add, window_stretches,
};

/// The sizes of a trunk and of its batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrunkShape {
    pub images: usize,
    pub image: [usize; 2],
    pub planes: usize,
    pub conv1: usize,
    pub conv2: usize,
    pub stride: usize,
    pub hidden: usize,
}

impl TrunkShape {
    fn cells(&self) -> usize {
        self.image[0] * self.image[1]
    }

    /// conv2's output `[height, width]`.
    fn out(&self) -> [usize; 2] {
        self.patches(2, 1).out()
    }

    fn positions(&self) -> usize {
        let [h, w] = self.out();
        h * w
    }

    /// The gather of conv1 (`images` of them) or conv2 from conv1's output.
    fn patches(&self, conv: usize, images: usize) -> PatchShape {
        let (channels, stride) = if conv == 1 {
            (self.planes, 1)
        } else {
            (self.conv1, self.stride)
        };
        PatchShape {
            images,
            image: self.image,
            channels,
            stride,
        }
    }
}

/// Weights and bias of each layer, in the layouts above.
#[derive(Clone, Copy)]
pub struct TrunkParams<'a> {
    /// The arithmetic of the products.
    pub numerics: Numerics,
    pub conv1: [&'a [f32]; 2],
    pub conv2: [&'a [f32]; 2],
    pub fc: [&'a [f32]; 2],
}

/// Gradients of the parameters, in `TrunkParams` order.
pub struct TrunkGrads {
    pub conv1: [Vec<f32>; 2],
    pub conv2: [Vec<f32>; 2],
    pub fc: [Vec<f32>; 2],
}

/// Where a batch differs from its reference: per image, the conv1 and conv2 outputs that do.
struct Dirty {
    /// `[n * cells]`: conv1 outputs whose 3x3 window covers a differing cell.
    conv1: Vec<bool>,
    /// `[n * positions]`: conv2 outputs whose window covers a differing conv1 output.
    conv2: Vec<bool>,
}

/// The reference image, in the images' layout: each value is 1 where most images have 1
/// there, else 0. For one-hot planes and the walls of one level this is the walls-only
/// image, so the images differ from it only in their agents' and goal's cells. Any batch gives
/// exact results; one that differs in many cells is only slower.
fn reference(images: &[f32], shape: &TrunkShape) -> Vec<f32> {
    let len = shape.cells() * shape.planes;
    let mut ones = vec![0usize; len];
    for image in images.chunks_exact(len) {
        for (count, &value) in ones.iter_mut().zip(image) {
            *count += usize::from(value == 1.0);
        }
    }
    ones.iter()
        .map(|&count| if 2 * count > shape.images { 1.0 } else { 0.0 })
        .collect()
}

/// Which conv outputs of each channels-last image differ from the reference's: the conv1
/// outputs within one cell of a differing cell, and the conv2 outputs whose window covers one
/// of those.
fn dirty(images: &[f32], reference: &[f32], shape: &TrunkShape) -> Dirty {
    let [h, w] = shape.image;
    let [out_h, out_w] = shape.out();
    let (cells, positions, s) = (shape.cells(), shape.positions(), shape.stride);
    let mut conv1 = vec![false; shape.images * cells];
    let mut conv2 = vec![false; shape.images * positions];
    for (b, image) in images.chunks_exact(cells * shape.planes).enumerate() {
        let conv1 = &mut conv1[b * cells..][..cells];
        for (cell, (pixel, reference)) in image
            .chunks_exact(shape.planes)
            .zip(reference.chunks_exact(shape.planes))
            .enumerate()
        {
            if pixel != reference {
                let [y, x] = [cell / w, cell % w];
                for yy in y.saturating_sub(1)..(y + 2).min(h) {
                    conv1[yy * w + x.saturating_sub(1)..yy * w + (x + 2).min(w)].fill(true);
                }
            }
        }
        let conv2 = &mut conv2[b * positions..][..positions];
        for cell in (0..cells).filter(|&cell| conv1[cell]) {
            // conv2 outputs whose window (centred on stride * p) covers this cell.
            let near = |c: usize, out: usize| c.saturating_sub(1).div_ceil(s)..((c + 1) / s + 1).min(out);
            for py in near(cell / w, out_h) {
                conv2[py * out_w..][near(cell % w, out_w)].fill(true);
            }
        }
    }
    Dirty { conv1, conv2 }
}

/// Whether the sparse trunk is likely faster than the dense one for these observations: at most
/// half of conv2's outputs differ from the reference's, by a bound from the cells that differ
/// (each reaches at most `(4 / stride + 1)^2` of them), which costs one pass over the values. It
/// holds in the global view, where at most three cells differ (the agents and the goal), and
/// not in the local view.
pub fn pays(observations: &[f32], shape: &TrunkShape) -> bool {
    let cells = shape.cells();
    let reference = reference(observations, shape);
    let reach = (4 / shape.stride + 1).pow(2);
    let mut differs = vec![false; cells];
    let mut bound = 0;
    for image in observations.chunks_exact(cells * shape.planes) {
        differs.fill(false);
        for (plane, reference) in image.chunks_exact(cells).zip(reference.chunks_exact(cells)) {
            for ((differs, value), reference) in differs.iter_mut().zip(plane).zip(reference) {
                *differs |= value != reference;
            }
        }
        bound += (differs.iter().filter(|&&d| d).count() * reach).min(shape.positions());
    }
    2 * bound <= shape.images * shape.positions()
}

/// `x . weight + bias` for rows `x [m, in]`, then ReLU as flex computes it: zero where the
/// value is at most zero, else the value, so a NaN (a diverged weight) stays NaN as it does on
/// the dense path instead of `f32::max` turning it into 0.
fn linear_relu(numerics: Numerics, x: &[f32], [weight, bias]: [&[f32]; 2]) -> Vec<f32> {
    let out = bias.len();
    let inputs = weight.len() / out;
    let rows = x.len() / inputs;
    let mut y = affine(
        numerics,
        Mat::new(x, rows, inputs),
        Mat::new(weight, inputs, out),
        bias,
    );
    y.iter_mut().for_each(|v| {
        if *v <= 0.0 {
            *v = 0.0;
        }
    });
    y
}

#[cfg(test)]
#[test]
fn the_sparse_relu_keeps_nan_as_the_dense_one_does() {
    let y = linear_relu(Numerics::Native, &[1.0, 1.0, -2.0], [&[f32::NAN], &[0.0]]);
    assert!(y.iter().all(|v| v.is_nan()), "{y:?}");
    let y = linear_relu(Numerics::Native, &[1.0, -2.0, 0.0], [&[1.0], &[0.0]]);
    assert_eq!(y, vec![1.0, 0.0, 0.0]);
}

/// Appends the patch row of `image`'s window centred on `[y, x]`.
fn push_window(patches: &mut Vec<f32>, images: &[f32], shape: &PatchShape, image: usize, centre: [usize; 2]) {
    let c = shape.channels;
    window_stretches(image, shape.image, centre, &mut |stretch| {
        push_stretch(patches, images, c, stretch)
    });
}

/// The reference image's pass through the trunk, densely; it depends only on the image and the
/// weights, so acting keeps it across an unroll's steps (`TrunkCache`).
#[derive(Debug)]
pub struct TrunkReference {
    /// `[cells, planes]`, channels last.
    image: Vec<f32>,
    /// conv1's patches `[cells, 9 * planes]` and output `[cells, conv1]`.
    patches1: Vec<f32>,
    conv1: Vec<f32>,
    /// conv2's patches `[positions, 9 * conv1]` and output `[positions, conv2]`.
    patches2: Vec<f32>,
    conv2: Vec<f32>,
    /// The trunk's output `[hidden]`.
    output: Vec<f32>,
}

impl TrunkReference {
    fn new(image: Vec<f32>, shape: &TrunkShape, params: &TrunkParams) -> Self {
        let features = shape.positions() * shape.conv2;
        let patches1 = gather(&image, ImageLayout::ChannelsLast, &shape.patches(1, 1));
        let conv1 = linear_relu(params.numerics, &patches1, params.conv1);
        let patches2 = gather(&conv1, ImageLayout::ChannelsLast, &shape.patches(2, 1));
        let conv2 = linear_relu(params.numerics, &patches2, params.conv2);
        let mut output = params.fc[1].to_vec();
        add_product(
            params.numerics,
            &mut output,
            Mat::new(&conv2, 1, features),
            Mat::new(params.fc[0], features, shape.hidden),
        );
        Self {
            image,
            patches1,
            conv1,
            patches2,
            conv2,
            output,
        }
    }
}

/// What the forward pass computed, kept for the backward.
#[derive(Clone, Debug)]
pub struct TrunkPass {
    pub shape: TrunkShape,
    reference: Arc<TrunkReference>,
    /// The differing conv1 outputs, image-major: `(image, cell)` each, their patches and outputs.
    conv1_at: Vec<(usize, usize)>,
    conv1_patches: Vec<f32>,
    conv1: Vec<f32>,
    /// The differing conv2 outputs, position-major: rows `blocks[p]..blocks[p + 1]` are at
    /// position `p`, and `conv2_image[row]` says whose. Their patches and outputs.
    blocks: Vec<usize>,
    conv2_image: Vec<usize>,
    conv2_patches: Vec<f32>,
    conv2: Vec<f32>,
    /// The trunk's output `[n, hidden]`.
    pub output: Vec<f32>,
}

/// The trunk of `observations` (`[n, planes, h, w]`). `cache` holds the last reference pass,
/// reused if its image is this batch's reference; the caller must not reuse it across weights.
pub fn forward(
    observations: &[f32],
    shape: &TrunkShape,
    params: &TrunkParams,
    cache: &mut Option<Arc<TrunkReference>>,
) -> TrunkPass {
    let (cells, positions) = (shape.cells(), shape.positions());
    let [_, out_w] = shape.out();
    let [c1, c2, hidden] = [shape.conv1, shape.conv2, shape.hidden];
    assert_eq!(
        observations.len(),
        shape.images * shape.planes * cells,
        "observations of {shape:?}"
    );
    assert_eq!(
        params.fc[0].len(),
        positions * c2 * hidden,
        "a fully connected layer for {shape:?}"
    );
    let images = channels_last(observations, shape.planes, cells);
    let reference_image = reference(&images, shape);
    let dirty = dirty(&images, &reference_image, shape);

    let reference = match cache.take() {
        Some(kept) if kept.image == reference_image => kept,
        _ => Arc::new(TrunkReference::new(reference_image, shape, params)),
    };
    *cache = Some(reference.clone());

    // conv1 where it differs, written over the reference's output.
    let conv1_at: Vec<(usize, usize)> = (0..shape.images * cells)
        .filter(|&i| dirty.conv1[i])
        .map(|i| (i / cells, i % cells))
        .collect();
    let conv1_shape = shape.patches(1, shape.images);
    let mut conv1_patches = Vec::with_capacity(conv1_at.len() * conv1_shape.row_len());
    for &(b, cell) in &conv1_at {
        let [y, x] = [cell / shape.image[1], cell % shape.image[1]];
        push_window(&mut conv1_patches, &images, &conv1_shape, b, [y, x]);
    }
    let conv1 = linear_relu(params.numerics, &conv1_patches, params.conv1);
    let mut conv1_images: Vec<f32> = reference.conv1.repeat(shape.images);
    for (&(b, cell), row) in conv1_at.iter().zip(conv1.chunks_exact(c1)) {
        conv1_images[(b * cells + cell) * c1..][..c1].copy_from_slice(row);
    }

    // conv2 where it differs, grouped by position.
    let conv2_shape = shape.patches(2, shape.images);
    let mut blocks = Vec::with_capacity(positions + 1);
    let rows = dirty.conv2.iter().filter(|&&d| d).count();
    let mut conv2_image = Vec::with_capacity(rows);
    let mut conv2_patches = Vec::with_capacity(rows * conv2_shape.row_len());
    for p in 0..positions {
        blocks.push(conv2_image.len());
        let centre = [p / out_w * shape.stride, p % out_w * shape.stride];
        for b in (0..shape.images).filter(|&b| dirty.conv2[b * positions + p]) {
            conv2_image.push(b);
            push_window(&mut conv2_patches, &conv1_images, &conv2_shape, b, centre);
        }
    }
    blocks.push(conv2_image.len());
    let conv2 = linear_relu(params.numerics, &conv2_patches, params.conv2);

    // The output: the reference's, plus each differing conv2 output's change through its rows of
    // the fully connected weight.
    let mut output = reference.output.repeat(shape.images);
    let mut change = Vec::new();
    for p in 0..positions {
        let rows = blocks[p]..blocks[p + 1];
        if rows.is_empty() {
            continue;
        }
        changes(
            &mut change,
            &conv2[rows.start * c2..rows.end * c2],
            &reference.conv2[p * c2..][..c2],
        );
        let weight = Mat::new(&params.fc[0][p * c2 * hidden..], c2, hidden);
        let added = product(params.numerics, Mat::new(&change, rows.len(), c2), weight);
        for (&b, added) in conv2_image[rows].iter().zip(added.chunks_exact(hidden)) {
            let out = &mut output[b * hidden..][..hidden];
            out.iter_mut().zip(added).for_each(|(o, a)| *o += a);
        }
    }

    TrunkPass {
        shape: *shape,
        reference,
        conv1_at,
        conv1_patches,
        conv1,
        blocks,
        conv2_image,
        conv2_patches,
        conv2,
        output,
    }
}

/// The parameters' gradients, given the gradient of the trunk's output `[n, hidden]`.
pub fn backward(pass: &TrunkPass, params: &TrunkParams, grad: &[f32]) -> TrunkGrads {
    let shape = &pass.shape;
    let (cells, positions) = (shape.cells(), shape.positions());
    let [c1, c2, hidden] = [shape.conv1, shape.conv2, shape.hidden];
    let TrunkReference {
        patches1: reference_patches1,
        conv1: reference_conv1,
        patches2: reference_patches2,
        conv2: reference_conv2,
        ..
    } = &*pass.reference;
    let fc_weight = params.fc[0];
    let rows2 = pass.conv2_image.len();

    // The fully connected layer. Its weight gradient is the reference's output times the summed
    // gradient, plus each differing output's change times its image's gradient.
    let total = column_sums(grad, hidden);
    let mut fc_grad = Vec::with_capacity(positions * c2 * hidden);
    for &r in reference_conv2.iter() {
        fc_grad.extend(total.iter().map(|g| r * g));
    }
    let mut grad_rows = Vec::with_capacity(rows2 * hidden);
    for &b in &pass.conv2_image {
        grad_rows.extend_from_slice(&grad[b * hidden..][..hidden]);
    }
    // The gradient at the differing conv2 outputs, then through their ReLU.
    let mut conv2_grad = vec![0.0; rows2 * c2];
    let mut change = Vec::new();
    for p in 0..positions {
        let rows = pass.blocks[p]..pass.blocks[p + 1];
        if rows.is_empty() {
            continue;
        }
        let n_p = rows.len();
        let grads = Mat::new(&grad_rows[rows.start * hidden..rows.end * hidden], n_p, hidden);
        changes(
            &mut change,
            &pass.conv2[rows.start * c2..rows.end * c2],
            &reference_conv2[p * c2..][..c2],
        );
        let block = p * c2 * hidden..(p + 1) * c2 * hidden;
        add_product(
            params.numerics,
            &mut fc_grad[block.clone()],
            Mat::new(&change, n_p, c2).t(),
            grads,
        );
        let weight = Mat::new(&fc_weight[block], c2, hidden);
        add_product(
            params.numerics,
            &mut conv2_grad[rows.start * c2..rows.end * c2],
            grads,
            weight.t(),
        );
    }
    // The clean conv2 outputs at p: the summed gradient of the images clean there, which is all
    // images' sum minus the differing ones', through the reference's ReLU.
    let mut clean2 = product(
        params.numerics,
        Mat::new(&total, 1, hidden),
        Mat::new(fc_weight, positions * c2, hidden).t(),
    );
    add_by_position(&mut clean2, -1.0, &conv2_grad, &pass.blocks);
    relu_backward(&mut clean2, reference_conv2);
    relu_backward(&mut conv2_grad, &pass.conv2);

    // conv2's weights: the reference's patches with the clean gradients, plus the differing.
    let conv2_weight_grad = conv_weight_grad(
        params.numerics,
        reference_patches2,
        &clean2,
        &pass.conv2_patches,
        &conv2_grad,
        c2,
    );
    let conv2_bias_grad = add(column_sums(&clean2, c2), &column_sums(&conv2_grad, c2));

    // conv1's output gradient: summed over the batch (from the summed conv2 gradient; a single
    // image) and per image at the differing conv1 outputs, whose conv2 neighbours all differ.
    let conv2_weight = Mat::new(params.conv2[0], 9 * c1, c2);
    let mut summed2 = clean2;
    add_by_position(&mut summed2, 1.0, &conv2_grad, &pass.blocks);
    let summed_patches = product(
        params.numerics,
        Mat::new(&summed2, positions, c2),
        conv2_weight.t(),
    );
    let mut clean1 = scatter_add(&summed_patches, &shape.patches(2, 1));
    let row_patches = product(
        params.numerics,
        Mat::new(&conv2_grad, rows2, c2),
        conv2_weight.t(),
    );
    let mut conv1_images = vec![0.0; shape.images * cells * c1];
    let [_, out_w] = shape.out();
    for p in 0..positions {
        let centre = [p / out_w * shape.stride, p % out_w * shape.stride];
        for row in pass.blocks[p]..pass.blocks[p + 1] {
            let mut at = row * 9 * c1;
            let b = pass.conv2_image[row];
            window_stretches(b, shape.image, centre, &mut |stretch| {
                add_stretch(&mut conv1_images, &row_patches, &mut at, c1, stretch);
            });
        }
    }
    let mut conv1_grad = Vec::with_capacity(pass.conv1_at.len() * c1);
    for &(b, cell) in &pass.conv1_at {
        let row = &conv1_images[(b * cells + cell) * c1..][..c1];
        conv1_grad.extend_from_slice(row);
        clean1[cell * c1..][..c1]
            .iter_mut()
            .zip(row)
            .for_each(|(c, g)| *c -= g);
    }
    relu_backward(&mut conv1_grad, &pass.conv1);
    relu_backward(&mut clean1, reference_conv1);
    let conv1_weight_grad = conv_weight_grad(
        params.numerics,
        reference_patches1,
        &clean1,
        &pass.conv1_patches,
        &conv1_grad,
        c1,
    );
    let conv1_bias_grad = add(column_sums(&clean1, c1), &column_sums(&conv1_grad, c1));

    TrunkGrads {
        conv1: [conv1_weight_grad, conv1_bias_grad],
        conv2: [conv2_weight_grad, conv2_bias_grad],
        fc: [fc_grad, total],
    }
}

/// Adds `sign` times each of `rows` onto its position's row of `sums` (`[positions, columns]`;
/// `blocks` as in `TrunkPass`), one row after another.
fn add_by_position(sums: &mut [f32], sign: f32, rows: &[f32], blocks: &[usize]) {
    let columns = sums.len() / (blocks.len() - 1);
    for (sum, block) in sums.chunks_exact_mut(columns).zip(blocks.windows(2)) {
        for row in rows[block[0] * columns..block[1] * columns].chunks_exact(columns) {
            sum.iter_mut().zip(row).for_each(|(s, r)| *s += sign * r);
        }
    }
}

/// `change` = each of the `rows` (conv2 outputs at one position) minus `reference` there.
fn changes(change: &mut Vec<f32>, rows: &[f32], reference: &[f32]) {
    change.clear();
    for row in rows.chunks_exact(reference.len()) {
        change.extend(row.iter().zip(reference).map(|(y, r)| y - r));
    }
}

/// Zeroes the gradient where the ReLU's output was 0.
fn relu_backward(grad: &mut [f32], output: &[f32]) {
    grad.iter_mut()
        .zip(output)
        .for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 });
}

fn add(mut a: Vec<f32>, b: &[f32]) -> Vec<f32> {
    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
    a
}

/// `reference_patches^T . clean + patches^T . grad`: a conv's taps gradient `[9 * in, out]`.
fn conv_weight_grad(
    numerics: Numerics,
    reference_patches: &[f32],
    clean: &[f32],
    patches: &[f32],
    grad: &[f32],
    out: usize,
) -> Vec<f32> {
    let rows = clean.len() / out;
    let row_len = reference_patches.len() / rows;
    let mut weight_grad = product(
        numerics,
        Mat::new(reference_patches, rows, row_len).t(),
        Mat::new(clean, rows, out),
    );
    let rows = grad.len() / out;
    add_product(
        numerics,
        &mut weight_grad,
        Mat::new(patches, rows, row_len).t(),
        Mat::new(grad, rows, out),
    );
    weight_grad
}
