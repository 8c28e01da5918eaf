//! Host kernels of the network's hot path, plain loops and gemm over f32 slices: the 3x3
//! neighbourhoods of a convolution ("im2col") and their adjoint, layout changes, and matrix
//! products into fresh buffers. `flex_ops` wraps them as burn operations; `sparse_trunk`
//! builds the trunk from them.

use super::mat::Mat;
use super::numerics::Numerics;
use super::portable_gemm::{self, KernelPath};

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
    // Written front to back, so nothing is zeroed twice; by halves of the images on two threads.
    let len = shape.rows() * shape.row_len();
    let mut patches = Vec::with_capacity(len);
    let image_len = h * w * c;
    by_image_halves(
        &mut patches.spare_capacity_mut()[..len],
        shape,
        |patches, part, first| {
            let input = &input[first * image_len..][..part.images * image_len];
            let mut at = 0;
            part.for_each_stretch(|stretch| write_stretch(patches, &mut at, input, c, stretch));
            assert_eq!(at, patches.len(), "every patch value written");
        },
    );
    // SAFETY: every value was written (the assertion above, for each part).
    unsafe { patches.set_len(len) };
    patches
}

/// Patch values (gathered or scattered) at which `by_image_halves` splits: about 10 µs of copying.
const SPLIT_PATCH_VALUES: usize = 1 << 16;

/// Runs `work(part, of_part, first_image)` on `data`, which holds `shape.images` equal parts,
/// one per image: whole, or as two halves of the images at once while the pool's other worker
/// is busy for this thread (`backend::keep_workers_busy`) and the patches are large. Images do
/// not share values, so the halves compute what the whole does.
fn by_image_halves<T: Send>(
    data: &mut [T],
    shape: &PatchShape,
    work: impl Fn(&mut [T], &PatchShape, usize) + Sync,
) {
    let half = shape.images / 2;
    if half == 0 || shape.rows() * shape.row_len() < SPLIT_PATCH_VALUES || !super::backend::workers_busy() {
        return work(data, shape, 0);
    }
    let (top, bottom) = data.split_at_mut(half * (data.len() / shape.images));
    let part = |images| PatchShape { images, ..*shape };
    rayon::join(
        || work(top, &part(half), 0),
        || work(bottom, &part(shape.images - half), half),
    );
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

/// Writes one stretch of a patch row read from channels-last `input` at `*at`; moves `at` on.
fn write_stretch(
    patches: &mut [std::mem::MaybeUninit<f32>],
    at: &mut usize,
    input: &[f32],
    channels: usize,
    stretch: Stretch,
) {
    match stretch {
        Stretch::Padding(taps) => {
            patches[*at..][..taps * channels].fill(std::mem::MaybeUninit::new(0.0));
            *at += taps * channels;
        }
        Stretch::Pixels(pixel, taps) => {
            let from = &input[pixel * channels..][..taps * channels];
            let to = &mut patches[*at..][..from.len()];
            // SAFETY: `to` and `from` are in-bounds slices of the same length in different
            // buffers; the copy is `extend_from_slice`'s memcpy (the one-thread path's speed).
            unsafe {
                std::ptr::copy_nonoverlapping(from.as_ptr(), to.as_mut_ptr().cast::<f32>(), from.len())
            };
            *at += from.len();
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
    let [out_h, out_w] = shape.out();
    let image_patches = out_h * out_w * shape.row_len();
    by_image_halves(&mut input, shape, |input, part, first| {
        let patches = &patches[first * image_patches..][..part.images * image_patches];
        let mut at = 0;
        part.for_each_stretch(|stretch| add_stretch(input, patches, &mut at, c, stretch));
    });
    input
}

/// `lhs . rhs` plus `bias` on every row, into a fresh row-major buffer (the bias rows are gemm's
/// initial values, so nothing is zeroed first).
pub(super) fn affine(numerics: Numerics, lhs: Mat, rhs: Mat, bias: &[f32]) -> Vec<f32> {
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    assert_eq!(bias.len(), n, "a bias of {n} values");
    let mut out = Vec::with_capacity(m * n);
    (0..m).for_each(|_| out.extend_from_slice(bias));
    add_product(numerics, &mut out, lhs, rhs);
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

/// `lhs . rhs` into a fresh row-major buffer.
pub(super) fn product(numerics: Numerics, lhs: Mat, rhs: Mat) -> Vec<f32> {
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    let mut out = Vec::with_capacity(m * n);
    // SAFETY: `out` has room for m * n values; gemm writes all of them and reads none.
    unsafe {
        gemm_raw(numerics, out.as_mut_ptr(), false, lhs, rhs);
        out.set_len(m * n);
    }
    out
}

/// `out += lhs . rhs`, `out` row-major.
pub(super) fn add_product(numerics: Numerics, out: &mut [f32], lhs: Mat, rhs: Mat) {
    assert_eq!(out.len(), lhs.shape[0] * rhs.shape[1], "the product's size");
    // SAFETY: `out` holds exactly the m * n values gemm reads and writes.
    unsafe { gemm_raw(numerics, out.as_mut_ptr(), true, lhs, rhs) }
}

/// Products of at least this many multiply-adds are split in two when a second thread is there
/// to take half: about 10 µs of work, against about a microsecond for the join.
const SPLIT_PRODUCT_WORK: usize = 1 << 18;

/// # Safety
/// `out` must have room for the row-major `[m, n]` product; with `read_dst` its values must be
/// initialised (they are added to).
pub(super) unsafe fn gemm_raw(numerics: Numerics, out: *mut f32, read_dst: bool, lhs: Mat, rhs: Mat) {
    let ([m, k], [rhs_k, n]) = (lhs.shape, rhs.shape);
    assert_eq!(k, rhs_k, "matmul of [{m}, {k}] and [{rhs_k}, {n}]");
    match split_rows(m, n, k) {
        // SAFETY: the halves' rows are disjoint parts of the caller's `out`.
        Some(top) => unsafe {
            let (top_lhs, bottom_lhs) = lhs.split_rows(top);
            let (top_out, bottom_out) = (SendPtr(out), SendPtr(out.add(top * n)));
            rayon::join(
                || serial_gemm(numerics, top_out.get(), read_dst, top_lhs, rhs),
                || serial_gemm(numerics, bottom_out.get(), read_dst, bottom_lhs, rhs),
            );
        },
        // SAFETY: as this function's.
        None => unsafe { serial_gemm(numerics, out, read_dst, lhs, rhs) },
    }
}

/// Where to split an `[m, k] . [k, n]` product by rows between this thread and the pool's
/// other worker, if at all: only while that worker is kept busy for this thread (a training
/// stage, see `backend::keep_workers_busy`), for large products, and only where gemm computes
/// each half's rows with the same arithmetic as the whole product's, so that a job's results
/// do not depend on its thread count. gemm takes other paths, which round otherwise, for a
/// single row or column (gemv) and for at most 256 outputs (its small-matrix kernel); and its
/// order of additions along `k`, fixed by its `k` block, depends on `k` alone except for
/// products of at most 64 x 64 (a block of 512). Both halves (the bottom one is the smaller)
/// stay clear of all three.
fn split_rows(m: usize, n: usize, k: usize) -> Option<usize> {
    let top = (m / 2).next_multiple_of(8);
    let bottom = m.saturating_sub(top);
    let same_paths = n > 1 && bottom >= 2 && bottom * n > 256 && (n > 64 || bottom > 64);
    (m * n * k >= SPLIT_PRODUCT_WORK && same_paths && super::backend::workers_busy()).then_some(top)
}

/// A pointer into a buffer whose disjoint parts two threads write.
struct SendPtr(*mut f32);

// SAFETY: each thread writes only its own rows through it (`gemm_raw`).
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer, by a method so that a closure captures the whole `SendPtr`.
    fn get(&self) -> *mut f32 {
        self.0
    }
}

/// # Safety
/// As `gemm_raw`'s.
unsafe fn serial_gemm(numerics: Numerics, out: *mut f32, read_dst: bool, lhs: Mat, rhs: Mat) {
    let ([m, k], [_, n]) = (lhs.shape, rhs.shape);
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
    if numerics == Numerics::Portable {
        // SAFETY: as below.
        return unsafe { portable_gemm::gemm(KernelPath::chosen(), out, read_dst, lhs, rhs) };
    }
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
            // Serial: gemm's own threading made a two-thread job slower here (`obslearn bench
            // train --threads 2`); `gemm_raw` splits large products itself.
            gemm::Parallelism::None,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::backend::keep_workers_busy;
    use super::*;

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits())
    }

    fn values(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 7919 + seed) % 2003) as f32 / 1001.0 - 1.0)
            .collect()
    }

    /// `[m, k] . [k, n]` plus a bias on every row, by gemm_raw as the caller's thread runs it;
    /// either operand given transposed, as the layers' backward passes take them.
    fn multiply(numerics: Numerics, m: usize, n: usize, k: usize, [lhs_t, rhs_t]: [bool; 2]) -> Vec<f32> {
        let (lhs, rhs, bias) = (values(m * k, 1), values(k * n, 2), values(n, 3));
        let lhs = if lhs_t {
            Mat::new(&lhs, k, m).t()
        } else {
            Mat::new(&lhs, m, k)
        };
        let rhs = if rhs_t {
            Mat::new(&rhs, n, k).t()
        } else {
            Mat::new(&rhs, k, n)
        };
        affine(numerics, lhs, rhs, &bias)
    }

    /// The products of both networks' training (full size, 64 environments) that two threads
    /// split, and some at the split's limits: split on a worker of a two-thread pool, each gives
    /// the serial product's values bit for bit, with either operand transposed.
    /// `thread_count_does_not_change_training` (tests/learner.rs) checks whole training runs.
    #[test]
    fn split_products_equal_serial_ones_bit_for_bit() {
        let shapes = [
            // the local view's fully connected layer: backward (weight, input), acting
            (1568, 256, 320),
            (320, 1568, 256),
            (64, 256, 1568),
            // its second convolution: forward, input patches, weight (halves of 72)
            (784, 32, 144),
            (784, 144, 32),
            (144, 32, 784),
            // the LSTM's recurrent product at 64 environments, just at the threshold
            (64, 128, 32),
            // small halves: 16 and 4 rows (4 x 100 outputs, above gemm's small-matrix kernel)
            (20, 100, 3000),
            // odd sizes
            (333, 65, 129),
            (97, 300, 1000),
        ];
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for ((m, n, k), numerics) in shapes
            .into_iter()
            .flat_map(|s| [(s, Numerics::Native), (s, Numerics::Portable)])
        {
            for transposed in [[false, false], [true, false], [false, true]] {
                let serial = multiply(numerics, m, n, k, transposed);
                let split = pool.install(|| {
                    assert!(split_rows(m, n, k).is_none(), "no split without busy workers");
                    let _busy = keep_workers_busy().expect("a worker of a two-thread pool");
                    assert!(split_rows(m, n, k).is_some(), "[{m}, {n}, {k}] is split");
                    multiply(numerics, m, n, k, transposed)
                });
                assert!(
                    same_bits(&serial, &split),
                    "[{m}, {n}, {k}], {numerics:?}, transposed {transposed:?}: the split product differs"
                );
            }
        }
    }

    /// Products whose halves gemm would take down another path stay whole: a last row alone
    /// (gemv), halves of at most 256 outputs (gemm's small-matrix kernel), a half of at most
    /// 64 x 64 (another `k` block), a single column, a single row.
    #[test]
    fn products_with_a_half_on_another_path_stay_whole() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for (m, n, k) in [
            (9, 256, 1568),
            (18, 100, 3000),
            (136, 32, 784),
            (4096, 1, 256),
            (1, 4096, 256),
        ] {
            let split = pool.install(|| keep_workers_busy().map(|_busy| split_rows(m, n, k)));
            assert_eq!(split, Some(None), "[{m}, {n}, {k}] stays whole");
        }
    }

    /// The gather and its scatter-add by halves of the images on two threads give what one
    /// thread gives, bit for bit: the local view's second convolution over a chunk of 16
    /// images, and an odd batch at stride 2.
    #[test]
    fn gather_and_scatter_by_halves_equal_serial_ones() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        for (images, image, channels, stride) in [(16, [7, 7], 16, 1), (33, [13, 11], 8, 2)] {
            let shape = PatchShape {
                images,
                image,
                channels,
                stride,
            };
            assert!(
                shape.rows() * shape.row_len() >= SPLIT_PATCH_VALUES,
                "{shape:?} is split"
            );
            let input = values(images * image[0] * image[1] * channels, 3);
            let patches = values(shape.rows() * shape.row_len(), 4);
            let serial = (
                gather(&input, ImageLayout::ChannelsLast, &shape),
                gather(&input, ImageLayout::ChannelsFirst, &shape),
                scatter_add(&patches, &shape),
            );
            let halves = pool.install(|| {
                let _busy = keep_workers_busy().expect("a worker of a two-thread pool");
                (
                    gather(&input, ImageLayout::ChannelsLast, &shape),
                    gather(&input, ImageLayout::ChannelsFirst, &shape),
                    scatter_add(&patches, &shape),
                )
            });
            assert!(same_bits(&serial.0, &halves.0), "{shape:?}: channels-last gather");
            assert!(
                same_bits(&serial.1, &halves.1),
                "{shape:?}: channels-first gather"
            );
            assert!(same_bits(&serial.2, &halves.2), "{shape:?}: scatter-add");
        }
    }

    /// Why `split_rows` keeps both halves in gemm's large-product path: a half of at most 64 x 64
    /// adds along `k` in other blocks, so its values differ in the last bits. (If gemm stops
    /// doing so, this fails, and the rule could go; the blocks also depend on the cache sizes
    /// gemm reads from the CPU.)
    #[test]
    fn a_small_half_would_add_in_other_blocks() {
        let (m, n, k, top) = (136, 32, 784, 72);
        let (lhs, rhs) = (values(m * k, 1), values(k * n, 2));
        let rhs = Mat::new(&rhs, k, n);
        let whole = product(Numerics::Native, Mat::new(&lhs, m, k), rhs);
        let (_, bottom) = Mat::new(&lhs, m, k).split_rows(top);
        let bottom = product(Numerics::Native, bottom, rhs);
        assert!(
            !same_bits(&whole[top * n..], &bottom),
            "the 64-row half added as the whole product does"
        );
    }
}
