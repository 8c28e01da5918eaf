//! The matrix product of the portable numerics (`Numerics::Portable`): every output is one
//! chain of fused multiply-adds along `k`, from its initial value (zero, or what `out` holds),
//! `acc = fma(lhs[i, p], rhs[p, j], acc)` for `p` in order. Vector width, register blocking and
//! the row split between threads only decide which outputs are computed together, never the
//! order within one, so the AVX-512, AVX2 and scalar paths give the same bits (a test), and so
//! does every machine. gemm's kernels instead split `k` into blocks whose size depends on the
//! SIMD width and the CPU's caches.
//!
//! The right operand is read in panels of 16 columns, in place where it is row-major, else
//! copied (with zero columns past its end, whose results are dropped); the left one in place,
//! one broadcast value per row and step.

use std::sync::OnceLock;

use super::mat::Mat;

/// Columns of a packed panel: one AVX-512 vector, two AVX2 ones.
const PANEL: usize = 16;

/// The instruction paths of the kernel, all computing the same chains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelPath {
    Avx512,
    Avx2,
    Scalar,
}

impl KernelPath {
    /// The paths this CPU runs, fastest first.
    pub fn available() -> Vec<KernelPath> {
        let mut paths = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                paths.push(KernelPath::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                paths.push(KernelPath::Avx2);
            }
        }
        paths.push(KernelPath::Scalar);
        paths
    }

    /// The path products take: the fastest available, unless `OBSLEARN_PORTABLE_KERNEL`
    /// (`avx512`, `avx2` or `scalar`) names another this CPU runs, which is how the tests
    /// compare the paths within whole jobs.
    pub fn chosen() -> KernelPath {
        static CHOSEN: OnceLock<KernelPath> = OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let available = KernelPath::available();
            let forced = std::env::var("OBSLEARN_PORTABLE_KERNEL").ok();
            let named = forced
                .as_deref()
                .and_then(|name| available.iter().copied().find(|path| path.name() == name));
            match (forced.as_deref(), named) {
                (Some(name), None) => panic!(
                    "OBSLEARN_PORTABLE_KERNEL={name}: this CPU runs {}",
                    available.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
                ),
                (_, Some(path)) => path,
                (None, None) => available[0],
            }
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            KernelPath::Avx512 => "avx512",
            KernelPath::Avx2 => "avx2",
            KernelPath::Scalar => "scalar",
        }
    }

    /// Rows computed together: as many accumulators as the registers hold.
    fn tile_rows(self) -> usize {
        match self {
            KernelPath::Avx512 => 12,
            KernelPath::Avx2 | KernelPath::Scalar => 6,
        }
    }
}

/// `out = (read_dst ? out : 0) + lhs . rhs`, `out` row-major `[m, n]`, on `path`.
///
/// # Safety
/// `out` must have room for `m * n` values, initialised if `read_dst`; the operands' views must
/// lie within their values (the caller checks).
pub(super) unsafe fn gemm(path: KernelPath, out: *mut f32, read_dst: bool, lhs: Mat, rhs: Mat) {
    let [m, n] = [lhs.shape[0], rhs.shape[1]];
    let out = Out {
        values: out,
        row_stride: n,
        column_stride: 1,
    };
    let rhs_transposed = rhs.strides[0] == 1 && rhs.strides[1] != 1;
    // SAFETY: as this function's; the transposed output covers the same values.
    unsafe {
        if rhs_transposed && lhs.strides[1] == 1 && n > m {
            // `lhs . w^T` (a layer's input gradient, a wide weight) as `(w . lhs^T)^T`: then the
            // weight is read as it lies, and only the smaller `lhs` is copied into panels. Each
            // output's chain is the same: a product's factors commute.
            gemm_into(path, out.t(), read_dst, rhs.t(), lhs.t())
        } else {
            gemm_into(path, out, read_dst, lhs, rhs)
        }
    }
}

/// Where the product goes: value `(i, j)` at `values + i * row_stride + j * column_stride`.
#[derive(Clone, Copy)]
struct Out {
    values: *mut f32,
    row_stride: usize,
    column_stride: usize,
}

impl Out {
    fn t(self) -> Self {
        Self {
            row_stride: self.column_stride,
            column_stride: self.row_stride,
            ..self
        }
    }

    /// # Safety
    /// `(i, j)` must be within the caller's output.
    unsafe fn at(self, i: usize, j: usize) -> *mut f32 {
        unsafe { self.values.add(i * self.row_stride + j * self.column_stride) }
    }
}

/// `gemm` into `out`.
///
/// # Safety
/// As `gemm`'s, for `out`'s `[m, n]` values.
unsafe fn gemm_into(path: KernelPath, out: Out, read_dst: bool, lhs: Mat, rhs: Mat) {
    let ([m, k], [_, n]) = (lhs.shape, rhs.shape);
    let rows_per_tile = path.tile_rows();
    let [rhs_row_stride, rhs_column_stride] = rhs.strides.map(|s| s as usize);
    let mut packed = Vec::new();
    let mut buffered = [0.0f32; 12 * PANEL];
    for first_column in (0..n).step_by(PANEL) {
        let columns = PANEL.min(n - first_column);
        let whole = columns == PANEL;
        // A whole panel of a row-major operand is read in place; others are copied first.
        let panel = if rhs_column_stride == 1 && whole {
            Panel {
                values: &rhs.values[first_column..],
                step: rhs_row_stride,
            }
        } else {
            pack(&mut packed, rhs, first_column, columns);
            Panel {
                values: &packed,
                step: PANEL,
            }
        };
        for first_row in (0..m).step_by(rows_per_tile) {
            let rows = rows_per_tile.min(m - first_row);
            let a = Rows {
                values: &lhs.values[first_row * lhs.strides[0] as usize..],
                row_stride: lhs.strides[0] as usize,
                step: lhs.strides[1] as usize,
            };
            // SAFETY: rows first_row.. and columns first_column.. of the caller's `out`.
            let corner = unsafe { out.at(first_row, first_column) };
            if whole && out.column_stride == 1 {
                let tile = Tile {
                    values: corner,
                    row_stride: out.row_stride,
                    read: read_dst,
                };
                run_tile(path, k, rows, &a, &panel, tile);
                continue;
            }
            // Otherwise through a full-width tile of its own: extra columns are dropped, and
            // the outputs are written with their strides.
            let at = |r: usize, c: usize| unsafe { out.at(first_row + r, first_column + c) };
            for r in 0..rows {
                let row = &mut buffered[r * PANEL..][..PANEL];
                row.fill(0.0);
                if read_dst {
                    // SAFETY: as above.
                    row[..columns]
                        .iter_mut()
                        .enumerate()
                        .for_each(|(c, v)| *v = unsafe { *at(r, c) });
                }
            }
            let tile = Tile {
                values: buffered.as_mut_ptr(),
                row_stride: PANEL,
                read: true,
            };
            run_tile(path, k, rows, &a, &panel, tile);
            for r in 0..rows {
                // SAFETY: as above.
                buffered[r * PANEL..][..columns]
                    .iter()
                    .enumerate()
                    .for_each(|(c, &v)| unsafe { *at(r, c) = v });
            }
        }
    }
}

/// Columns `first..first + columns` of `rhs [k, n]` into `packed` as `[k, PANEL]`, zero past
/// `columns`. A transposed operand (a layer's weight in a backward pass) is read along its
/// columns, which are then contiguous.
fn pack(packed: &mut Vec<f32>, rhs: Mat, first: usize, columns: usize) {
    let k = rhs.shape[0];
    let [row_stride, column_stride] = rhs.strides.map(|s| s as usize);
    packed.clear();
    packed.resize(k * PANEL, 0.0);
    if row_stride == 1 {
        for c in 0..columns {
            let column = &rhs.values[(first + c) * column_stride..][..k];
            for (row, &value) in packed.chunks_exact_mut(PANEL).zip(column) {
                row[c] = value;
            }
        }
        return;
    }
    for (p, panel_row) in packed.chunks_exact_mut(PANEL).enumerate() {
        let start = p * row_stride + first * column_stride;
        for (c, value) in panel_row[..columns].iter_mut().enumerate() {
            *value = rhs.values[start + c * column_stride];
        }
    }
}

/// A tile's left operand: value `(r, p)` at `r * row_stride + p * step`.
struct Rows<'a> {
    values: &'a [f32],
    row_stride: usize,
    step: usize,
}

/// A panel of `PANEL` right-operand columns: step `p`'s at `p * step`.
struct Panel<'a> {
    values: &'a [f32],
    step: usize,
}

/// Where a tile's outputs are: row `r` at `values + r * row_stride`, `PANEL` wide; `read`:
/// they start from the values there, else from zero.
struct Tile {
    values: *mut f32,
    row_stride: usize,
    read: bool,
}

/// `tile (+)= a . panel` over `k` steps, for `rows` rows, on `path`.
fn run_tile(path: KernelPath, k: usize, rows: usize, a: &Rows, panel: &Panel, tile: Tile) {
    let last = |stride: usize, count: usize| stride * count.saturating_sub(1);
    assert!(
        k > 0
            && last(a.row_stride, rows) + last(a.step, k) < a.values.len()
            && last(panel.step, k) + PANEL <= panel.values.len(),
        "a tile's operands within their values"
    );
    macro_rules! by_rows {
        ($kernel:ident) => {
            match rows {
                1 => $kernel::<1>(k, a, panel, tile),
                2 => $kernel::<2>(k, a, panel, tile),
                3 => $kernel::<3>(k, a, panel, tile),
                4 => $kernel::<4>(k, a, panel, tile),
                5 => $kernel::<5>(k, a, panel, tile),
                6 => $kernel::<6>(k, a, panel, tile),
                7 => $kernel::<7>(k, a, panel, tile),
                8 => $kernel::<8>(k, a, panel, tile),
                9 => $kernel::<9>(k, a, panel, tile),
                10 => $kernel::<10>(k, a, panel, tile),
                11 => $kernel::<11>(k, a, panel, tile),
                12 => $kernel::<12>(k, a, panel, tile),
                rows => unreachable!("a tile of {rows} rows"),
            }
        };
    }
    // SAFETY: the operands are in bounds (checked above), the tile's rows are the caller's;
    // `chosen` and `available` give a SIMD path only where the CPU runs it.
    unsafe {
        match path {
            KernelPath::Scalar => by_rows!(scalar_tile),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => by_rows!(avx2_tile),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => by_rows!(avx512_tile),
            #[cfg(not(target_arch = "x86_64"))]
            _ => by_rows!(scalar_tile),
        }
    }
}

/// # Safety
/// As `run_tile` checks and guarantees.
unsafe fn scalar_tile<const R: usize>(k: usize, a: &Rows, panel: &Panel, tile: Tile) {
    // SAFETY: as `run_tile`'s.
    unsafe {
        let mut acc = [[0.0f32; PANEL]; R];
        if tile.read {
            for (r, acc) in acc.iter_mut().enumerate() {
                acc.copy_from_slice(std::slice::from_raw_parts(
                    tile.values.add(r * tile.row_stride),
                    PANEL,
                ));
            }
        }
        for p in 0..k {
            let b = &panel.values[p * panel.step..][..PANEL];
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = a.values[r * a.row_stride + p * a.step];
                acc.iter_mut()
                    .zip(b)
                    .for_each(|(acc, &b)| *acc = a.mul_add(b, *acc));
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            std::ptr::copy_nonoverlapping(acc.as_ptr(), tile.values.add(r * tile.row_stride), PANEL);
        }
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; the rest as `run_tile` checks and guarantees.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2_tile<const R: usize>(k: usize, a: &Rows, panel: &Panel, tile: Tile) {
    use std::arch::x86_64::*;
    let (a_values, b) = (a.values.as_ptr(), panel.values.as_ptr());
    // SAFETY: as `run_tile`'s.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        if tile.read {
            for (r, acc) in acc.iter_mut().enumerate() {
                let row = tile.values.add(r * tile.row_stride);
                *acc = [_mm256_loadu_ps(row), _mm256_loadu_ps(row.add(8))];
            }
        }
        for p in 0..k {
            let b0 = _mm256_loadu_ps(b.add(p * panel.step));
            let b1 = _mm256_loadu_ps(b.add(p * panel.step + 8));
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = _mm256_broadcast_ss(&*a_values.add(r * a.row_stride + p * a.step));
                acc[0] = _mm256_fmadd_ps(a, b0, acc[0]);
                acc[1] = _mm256_fmadd_ps(a, b1, acc[1]);
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let row = tile.values.add(r * tile.row_stride);
            _mm256_storeu_ps(row, acc[0]);
            _mm256_storeu_ps(row.add(8), acc[1]);
        }
    }
}

/// # Safety
/// The CPU must have AVX-512F; the rest as `run_tile` checks and guarantees.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_tile<const R: usize>(k: usize, a: &Rows, panel: &Panel, tile: Tile) {
    use std::arch::x86_64::*;
    let (a_values, b) = (a.values.as_ptr(), panel.values.as_ptr());
    // SAFETY: as `run_tile`'s.
    unsafe {
        let mut acc = [_mm512_setzero_ps(); R];
        if tile.read {
            for (r, acc) in acc.iter_mut().enumerate() {
                *acc = _mm512_loadu_ps(tile.values.add(r * tile.row_stride));
            }
        }
        for p in 0..k {
            let b = _mm512_loadu_ps(b.add(p * panel.step));
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = _mm512_set1_ps(*a_values.add(r * a.row_stride + p * a.step));
                *acc = _mm512_fmadd_ps(a, b, *acc);
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            _mm512_storeu_ps(tile.values.add(r * tile.row_stride), *acc);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len as u32)
            .map(|i| {
                ((i.wrapping_mul(2_654_435_761) ^ seed.wrapping_mul(40_503)) % 2001) as f32 / 1000.0 - 1.0
            })
            .collect()
    }

    /// Each output as the chain written out one multiply-add at a time.
    fn chains(init: &[f32], lhs: Mat, rhs: Mat) -> Vec<f32> {
        let ([m, k], [_, n]) = (lhs.shape, rhs.shape);
        let at = |x: Mat, i: usize, j: usize| x.values[i * x.strides[0] as usize + j * x.strides[1] as usize];
        let mut out = init.to_vec();
        for i in 0..m {
            for j in 0..n {
                for p in 0..k {
                    out[i * n + j] = at(lhs, i, p).mul_add(at(rhs, p, j), out[i * n + j]);
                }
            }
        }
        out
    }

    /// Every path this CPU runs gives the chains' bits, for shapes off every block edge, with
    /// transposed operands and with the output's values added to.
    #[test]
    fn every_path_computes_the_same_chains() {
        for &(m, n, k) in &[
            (1, 1, 1),
            (5, 17, 3),
            (13, 4, 36),
            (25, 33, 70),
            (80, 128, 256),
            (7, 1, 300),
        ] {
            for [lhs_t, rhs_t] in [[false, false], [true, false], [false, true]] {
                let (a, b) = (values(m * k, 1), values(k * n, 2));
                let lhs = if lhs_t {
                    Mat::new(&a, k, m).t()
                } else {
                    Mat::new(&a, m, k)
                };
                let rhs = if rhs_t {
                    Mat::new(&b, n, k).t()
                } else {
                    Mat::new(&b, k, n)
                };
                let init = values(m * n, 3);
                let expected = chains(&init, lhs, rhs);
                for path in KernelPath::available() {
                    let mut out = init.clone();
                    // SAFETY: `out` holds m * n initialised values; the views are in bounds.
                    unsafe { gemm(path, out.as_mut_ptr(), true, lhs, rhs) };
                    let same = out.iter().zip(&expected).all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(
                        same,
                        "{path:?} on [{m}, {k}] . [{k}, {n}], transposed {lhs_t} {rhs_t}"
                    );
                    let mut fresh = vec![f32::NAN; m * n];
                    // SAFETY: room for m * n values, none read.
                    unsafe { gemm(path, fresh.as_mut_ptr(), false, lhs, rhs) };
                    let zero_start = chains(&vec![0.0; m * n], lhs, rhs);
                    assert!(
                        fresh
                            .iter()
                            .zip(&zero_start)
                            .all(|(x, y)| x.to_bits() == y.to_bits())
                    );
                }
            }
        }
    }
}
