//! The learner's matrix products, with the same bits on every machine.
//!
//! `dst = a·b` (or `dst += a·b`) where every output element is **one chain of fused
//! multiply-adds over k in index order**, starting from 0 (or from the destination's value):
//!
//! ```text
//! acc = dst[i][j] (or 0);  for p in 0..k { acc = fma(a[i][p], b[p][j], acc) };  dst[i][j] = acc
//! ```
//!
//! A fused multiply-add is exactly rounded (IEEE 754 `fusedMultiplyAdd`), so that chain has
//! one result whatever computes it. The kernels only decide how many outputs are computed
//! side by side — a tile of `MR` rows × `NR` columns held in registers, `NR` a multiple of
//! the vector width — never the order of the sum: there is no splitting of k, no tree
//! reduction, no threads, and nothing depends on cache sizes. So every [`Kernel`] gives
//! identical bits, which the tests check against [`Kernel::Scalar`] on odd shapes and on
//! whole training runs.
//!
//! The kernels are one generic tile loop ([`tile`], `f32::mul_add` on fixed-size arrays)
//! compiled for each instruction set: AVX-512F and AVX2+FMA (x86-64, chosen at run time),
//! NEON (aarch64, where FMA is baseline), and the portable fallback (the same loop for the
//! baseline target; `mul_add` is then libm's `fmaf`, exactly rounded too, only slower).
//!
//! Layout and packing: a row-major `b` (unit column stride) is read in place, so a layer's
//! forward pass — `x·W` with `W` row-major `fan_in × fan_out` — never copies its weights;
//! only the columns of a last, partial tile are copied into a zero-padded panel. A transposed
//! row-major `b` (the weights `Wᵀ` of a backward pass: unit row stride) is read in place too,
//! by tiles whose vectors run down the rows of `dst` instead (`MT × NT`, `a` packed into
//! `MT`-row panels, one value of each of the tile's `NT` columns of `b` broadcast per step):
//! a column of `Wᵀ` is a contiguous row of `W`. Any other `b` is packed into panels of `NR`
//! columns once per product. `a` is packed into row panels (the rows interleaved, padded with
//! zeros), once per product. Padding only adds outputs that are never stored, so it cannot
//! change a stored one.

use std::cell::{Cell, RefCell};
use std::sync::OnceLock;

/// A read-only matrix view: `rows × cols`, element (i, j) at `i·row_stride + j·col_stride`.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> Mat<'a> {
    /// A row-major `rows × cols` matrix.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert!(data.len() >= rows * cols, "matrix buffer too short");
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose (a view, no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.row_stride + j * self.col_stride]
    }
}

/// An implementation of the matrix product. Every kernel gives the same bits; they differ
/// only in speed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// The portable tile loop for the baseline target (any CPU).
    Scalar,
    /// x86-64 with AVX2 and FMA: tiles of 6 × 16 (16 × 6 for a transposed `b`).
    Avx2Fma,
    /// x86-64 with AVX-512F: tiles of 6 × 32 (32 × 6 for a transposed `b`).
    Avx512f,
    /// aarch64 NEON: tiles of 6 × 16 (16 × 6 for a transposed `b`).
    Neon,
}

impl Kernel {
    /// Every kernel this crate has, the fastest first.
    pub const ALL: [Kernel; 4] = [
        Kernel::Avx512f,
        Kernel::Avx2Fma,
        Kernel::Neon,
        Kernel::Scalar,
    ];

    /// Its name (`avx512f`, `avx2+fma`, `neon`, `scalar`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Avx2Fma => "avx2+fma",
            Kernel::Avx512f => "avx512f",
            Kernel::Neon => "neon",
        }
    }

    /// Whether this CPU can run it.
    pub fn is_available(self) -> bool {
        match self {
            Kernel::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512f => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// The kernels this CPU can run, the fastest first.
    pub fn available() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }

    /// The process's kernel, resolved once: the one [`KERNEL_VAR`] names, else the fastest
    /// this CPU can run. The first call reads the variable; every later call, on any
    /// thread, returns what the first resolved, and the variable is never read again. An
    /// unknown name, or one this CPU cannot run, is an error naming the variable and the
    /// values allowed here; nothing is resolved then, so the error repeats — unless a
    /// product ran in between ([`Kernel::detected`] then settles on the fastest kernel). The
    /// command line and the Python learners call this before any product; `detected` is
    /// what the products read.
    pub fn resolve() -> Result<Kernel, String> {
        if let Some(k) = PROCESS_KERNEL.get() {
            return Ok(*k);
        }
        let chosen = kernel_from_env()?.unwrap_or_else(|| Kernel::available()[0]);
        Ok(*PROCESS_KERNEL.get_or_init(|| chosen))
    }

    /// The kernel products use unless [`with_kernel`] says otherwise: the one
    /// [`Kernel::resolve`] resolved. A process that computes without resolving first (a
    /// library caller) resolves here, taking the fastest kernel where the variable names
    /// none this CPU runs; the front ends resolve first, so they refuse such a value.
    pub fn detected() -> Kernel {
        Kernel::resolve().unwrap_or_else(|_| *PROCESS_KERNEL.get_or_init(|| Kernel::available()[0]))
    }

    /// The widest element-wise SIMD the host loops may use beside this kernel: AVX-512F
    /// beside the AVX-512 kernel, AVX2 beside the AVX2 one, the baseline target beside the
    /// others. So a process running as a CPU with a narrower kernel would
    /// ([`KERNEL_VAR`]) runs its element-wise loops as that CPU would too. (Only x86-64 has
    /// more than the baseline width to choose from.)
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn simd_width(self) -> SimdWidth {
        match self {
            Kernel::Avx512f => SimdWidth::Avx512,
            Kernel::Avx2Fma => SimdWidth::Avx2,
            Kernel::Scalar | Kernel::Neon => SimdWidth::Baseline,
        }
    }
}

/// The widest SIMD of the element-wise host loops ([`Kernel::simd_width`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) enum SimdWidth {
    Baseline,
    Avx2,
    Avx512,
}

/// The environment variable that picks the kernel: `auto` (or unset) for the fastest this
/// CPU can run, or a kernel's name ([`Kernel::name`]) to compute as a CPU whose best kernel
/// is that one — `scalar` for a CPU without AVX2, FMA or NEON. Every kernel gives the same
/// bits, so this changes only the speed; it lets one machine check the bits another kind
/// of CPU gives.
pub const KERNEL_VAR: &str = "MCQR_KERNEL";

/// The kernel [`KERNEL_VAR`] asks for: `None` when it is unset or `auto`, the named kernel
/// when this CPU can run it, else an error naming the variable, its value and the values
/// allowed on this CPU.
pub fn kernel_from_env() -> Result<Option<Kernel>, String> {
    let Some(value) = std::env::var_os(KERNEL_VAR) else {
        return Ok(None);
    };
    let value = value.to_string_lossy();
    if value == "auto" {
        return Ok(None);
    }
    let allowed = || {
        let names: Vec<&str> = Kernel::available().iter().map(|k| k.name()).collect();
        format!("auto, {}", names.join(", "))
    };
    match Kernel::ALL.into_iter().find(|k| k.name() == value) {
        Some(k) if k.is_available() => Ok(Some(k)),
        Some(k) => Err(format!(
            "{KERNEL_VAR} = {value:?}: this CPU cannot run the {k} kernel; allowed here: {}",
            allowed()
        )),
        None => Err(format!(
            "{KERNEL_VAR} = {value:?}: no such kernel; allowed here: {}",
            allowed()
        )),
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The process's kernel once [`Kernel::resolve`] has resolved it.
static PROCESS_KERNEL: OnceLock<Kernel> = OnceLock::new();

thread_local! {
    static FORCED: Cell<Option<Kernel>> = const { Cell::new(None) };
    static FLOPS: Cell<u64> = const { Cell::new(0) };
    static PACK: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
    static GEMM_BASELINE: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with this thread's products computed by the general-purpose `gemm` crate these
/// kernels replace, for side-by-side benchmarks only: its bits depend on the CPU (it picks
/// its vector kernels and blocking at run time), so no result is computed this way.
#[doc(hidden)]
pub fn with_gemm_baseline<R>(f: impl FnOnce() -> R) -> R {
    let before = GEMM_BASELINE.with(|c| c.replace(true));
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            GEMM_BASELINE.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(before);
    f()
}

/// The `gemm` crate's product (see [`with_gemm_baseline`]).
#[allow(unsafe_code)]
fn gemm_baseline(dst: &mut [f32], a: Mat, b: Mat, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // SAFETY: `matmul` checked that `dst` is exactly m × n row-major and that every element
    // of `a` (m × k) and `b` (k × n) read through the strides lies inside its slice; the
    // three do not alias (`dst` is the only mutable borrow). gemm reads `dst` only when
    // `read_dst`, and computes dst := alpha·dst + beta·a·b.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Runs `f` with every matrix product of this thread computed by `kernel` (the tests and
/// benches compare kernels this way; the bits are the same, only the speed differs).
///
/// # Panics
/// If this CPU cannot run `kernel`.
pub fn with_kernel<R>(kernel: Kernel, f: impl FnOnce() -> R) -> R {
    assert!(
        kernel.is_available(),
        "the {kernel} kernel needs instructions this CPU does not have"
    );
    let before = FORCED.with(|c| c.replace(Some(kernel)));
    struct Restore(Option<Kernel>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(before);
    f()
}

/// The kernel this thread's products use now.
pub fn current_kernel() -> Kernel {
    FORCED.with(Cell::get).unwrap_or_else(Kernel::detected)
}

/// Floating-point operations of the matrix products this thread has run so far (2·m·n·k per
/// product: every forward and backward pass of the networks, in training, meta-gradients and
/// acting). Take the difference around a piece of work to count its FLOPs (the stage profile).
pub fn thread_flops() -> u64 {
    FLOPS.with(Cell::get)
}

/// `dst = a·b`, or `dst += a·b` when `accumulate`; `dst` is row-major `a.rows × b.cols`.
/// Each element is the fused multiply-add chain of the module docs, whichever kernel runs.
///
/// # Panics
/// If the shapes disagree or a view reaches past its slice.
pub(crate) fn matmul(dst: &mut [f32], a: Mat, b: Mat, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions agree");
    assert_eq!(dst.len(), m * n, "destination is m × n");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    let end = |x: &Mat| (x.rows - 1) * x.row_stride + (x.cols - 1) * x.col_stride;
    assert!(
        end(&a) < a.data.len() && end(&b) < b.data.len(),
        "views in bounds"
    );
    FLOPS.with(|f| f.set(f.get() + 2 * (m * n * k) as u64));
    if GEMM_BASELINE.with(Cell::get) {
        return gemm_baseline(dst, a, b, accumulate);
    }
    let kernel = current_kernel();
    PACK.with(|p| {
        let (apack, bpack) = &mut *p.borrow_mut();
        run_kernel(kernel, dst, a, b, accumulate, apack, bpack);
    });
}

/// `dst = op(a)·op(b)` on row-major buffers, `(m, k, n)` the product's shape and
/// `op` the transpose where `transposed` says so (`a` is then stored `k × m`, `b` `n × k`):
/// the product of this module for benchmarks outside the crate.
#[doc(hidden)]
pub fn bench_matmul(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    (m, k, n): (usize, usize, usize),
    transposed: (bool, bool),
) {
    let a = if transposed.0 {
        Mat::rows(a, k, m).t()
    } else {
        Mat::rows(a, m, k)
    };
    let b = if transposed.1 {
        Mat::rows(b, n, k).t()
    } else {
        Mat::rows(b, k, n)
    };
    matmul(dst, a, b, false);
}

/// [`matmul`] with an explicit kernel (which the caller has checked is available).
pub(crate) fn run_kernel(
    kernel: Kernel,
    dst: &mut [f32],
    a: Mat,
    b: Mat,
    accumulate: bool,
    apack: &mut Vec<f32>,
    bpack: &mut Vec<f32>,
) {
    // `$product` compiled with `#[target_feature(enable = $features)]`, and called.
    #[cfg(target_arch = "x86_64")]
    macro_rules! with_features {
        ($features:literal, $product:expr) => {{
            #[target_feature(enable = $features)]
            fn featured(
                dst: &mut [f32],
                a: Mat,
                b: Mat,
                acc: bool,
                ap: &mut Vec<f32>,
                bp: &mut Vec<f32>,
            ) {
                $product(dst, a, b, acc, ap, bp)
            }
            // SAFETY: `matmul` runs a kernel only when `is_available`: the CPU has the
            // features it is compiled for.
            #[allow(unsafe_code)]
            unsafe {
                featured(dst, a, b, accumulate, apack, bpack)
            }
        }};
    }
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512f => with_features!("avx512f,fma", product::<6, 32, 32, 6, 128, 16>),
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2Fma => with_features!("avx2,fma", product::<6, 16, 16, 6, 64, 8>),
        // NEON and FMA are baseline on aarch64: the generic loop vectorises as it is.
        #[cfg(target_arch = "aarch64")]
        Kernel::Neon => product::<6, 16, 16, 6, 32, 8>(dst, a, b, accumulate, apack, bpack),
        _ => product::<4, 8, 8, 4, 16, 4>(dst, a, b, accumulate, apack, bpack),
    }
}

/// The product: tiles of `MR × NR` (rows × columns of `dst`, the columns in vectors) where
/// `b`'s rows can be read as vectors, and tiles of `MT × NT` (the rows in vectors) where `b` is
/// a transposed row-major matrix (see the module docs for the layout). Fewer than `MR` rows
/// (acting on one observation) take tiles of one row × `NV` columns, so no row is padded, and
/// a last panel of at most `NH` columns takes tiles of `MR × NH`.
#[inline(always)]
fn product<
    const MR: usize,
    const NR: usize,
    const MT: usize,
    const NT: usize,
    const NV: usize,
    const NH: usize,
>(
    dst: &mut [f32],
    a: Mat,
    b: Mat,
    accumulate: bool,
    apack: &mut Vec<f32>,
    bpack: &mut Vec<f32>,
) {
    if MR > 1 && a.rows < MR {
        return product::<1, NV, MT, NT, NV, NH>(dst, a, b, accumulate, apack, bpack);
    }
    if MR > 1 && b.row_stride == 1 && b.col_stride != 1 {
        return product_t::<MT, NT>(dst, a, b, accumulate, apack, bpack);
    }
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let full_panels = n / NR;
    // A row-major b is read in place (a forward pass never copies its weights); only a
    // partial last panel is copied, zero-padded. Any other b (the transposed weights of a
    // backward pass) is packed into panels of k rows × NR values.
    let packed_from = if b.col_stride == 1 { full_panels } else { 0 };
    let panels = n.div_ceil(NR);
    let len = (panels - packed_from) * k * NR;
    // 64 bytes of slack so the panels can start on a cache line
    bpack.clear();
    bpack.resize(len + 16, 0.0);
    let align = bpack.as_ptr().align_offset(64).min(16);
    let bpack = &mut bpack[align..align + len];
    for (p, panel) in (packed_from..panels).zip(bpack.chunks_exact_mut(k * NR)) {
        let j0 = p * NR;
        let w = NR.min(n - j0);
        if b.col_stride == 1 {
            for (kk, row) in panel.chunks_exact_mut(NR).enumerate() {
                let s = kk * b.row_stride + j0;
                row[..w].copy_from_slice(&b.data[s..s + w]);
            }
        } else {
            for (kk, row) in panel.chunks_exact_mut(NR).enumerate() {
                for (c, v) in row[..w].iter_mut().enumerate() {
                    *v = b.at(kk, j0 + c);
                }
            }
        }
    }
    let apack = pack_rows::<MR>(a, apack);
    // Column blocks of b small enough to stay in L2 (≈ 256 KB) while every row tile passes
    // over them; within one, row tile outer: its packed a (k × MR) stays in L1 while the
    // panels of the block stream by. (The order of tiles never changes a bit.)
    let block_panels = (L2_FLOATS / (k * NR)).max(1);
    for first in (0..panels).step_by(block_panels) {
        for (blk, ablock) in apack.chunks_exact(k * MR).enumerate() {
            let i0 = blk * MR;
            let h = MR.min(m - i0);
            for p in first..panels.min(first + block_panels) {
                let j0 = p * NR;
                let w = NR.min(n - j0);
                let (bdata, bstride, boff): (&[f32], usize, usize) = if p < packed_from {
                    (b.data, b.row_stride, j0)
                } else {
                    let at = (p - packed_from) * k * NR;
                    (&bpack[at..at + k * NR], NR, 0)
                };
                let at = Tile { i0, j0, h, w, n };
                if w <= NH {
                    // a narrow last panel (a head of 55 actions): half-width tiles over the
                    // same packed panel, so fewer padded columns are computed
                    tile_into::<MR, NH>(ablock, bdata, bstride, boff, dst, at, accumulate);
                } else {
                    tile_into::<MR, NR>(ablock, bdata, bstride, boff, dst, at, accumulate);
                }
            }
        }
    }
}

/// Where a tile's outputs go in a row-major `dst` with `n` columns: rows `i0 .. i0 + h`,
/// columns `j0 .. j0 + w`.
#[derive(Clone, Copy)]
struct Tile {
    i0: usize,
    j0: usize,
    h: usize,
    w: usize,
    n: usize,
}

/// One `MR × W` tile of [`tile`] from and into `dst` (its starting values when
/// `accumulate`, else 0).
#[inline(always)]
fn tile_into<const MR: usize, const W: usize>(
    ablock: &[f32],
    bdata: &[f32],
    bstride: usize,
    boff: usize,
    dst: &mut [f32],
    Tile { i0, j0, h, w, n }: Tile,
    accumulate: bool,
) {
    let mut acc = [[0f32; W]; MR];
    // (fixed-size copies for whole tiles: a copy of a run-time length is a call)
    let whole = h == MR && w == W;
    if accumulate {
        for (r, row) in acc[..h].iter_mut().enumerate() {
            let s = (i0 + r) * n + j0;
            if whole {
                row.copy_from_slice(&dst[s..s + W]);
            } else {
                row[..w].copy_from_slice(&dst[s..s + w]);
            }
        }
    }
    tile::<MR, W>(ablock, bdata, bstride, boff, &mut acc);
    for (r, row) in acc[..h].iter().enumerate() {
        let s = (i0 + r) * n + j0;
        if whole {
            dst[s..s + W].copy_from_slice(row);
        } else {
            dst[s..s + w].copy_from_slice(&row[..w]);
        }
    }
}

/// `a` in panels of `R` rows, `panel[kk·R + r] = a[block·R + r][kk]`, zero-padded to whole
/// panels, in `buf` from a 64-byte boundary; returns the panels.
#[inline(always)]
fn pack_rows<'p, const R: usize>(a: Mat, buf: &'p mut Vec<f32>) -> &'p [f32] {
    let (m, k) = (a.rows, a.cols);
    let len = m.div_ceil(R) * k * R;
    buf.clear();
    buf.resize(len + 16, 0.0);
    let align = buf.as_ptr().align_offset(64).min(16);
    let panels = &mut buf[align..align + len];
    for (blk, panel) in panels.chunks_exact_mut(k * R).enumerate() {
        let i0 = blk * R;
        let h = R.min(m - i0);
        if a.row_stride == 1 {
            // a transposed row-major matrix: a column of `a` is contiguous
            for (kk, col) in panel.chunks_exact_mut(R).enumerate() {
                let s = kk * a.col_stride + i0;
                col[..h].copy_from_slice(&a.data[s..s + h]);
            }
        } else {
            for r in 0..h {
                let s = (i0 + r) * a.row_stride;
                for (kk, col) in panel.chunks_exact_mut(R).enumerate() {
                    col[r] = a.data[s + kk * a.col_stride];
                }
            }
        }
    }
    panels
}

/// The product for a transposed row-major `b` (the weights `Wᵀ` of a backward pass): column
/// j of `b` is row j of `W`, contiguous. Tiles of `MT` rows × `NT` columns of `dst`, the rows
/// in vectors: `a` is packed into `MT`-row panels, and each of the tile's `NT` columns of `b`
/// is read in place, one value at a time, down its contiguous row of `W` — `b` is never
/// copied (only the columns of a last, partial tile, into a zero-padded block). Each output
/// is still the one FMA chain over k in order.
#[inline(always)]
fn product_t<const MT: usize, const NT: usize>(
    dst: &mut [f32],
    a: Mat,
    b: Mat,
    accumulate: bool,
    apack: &mut Vec<f32>,
    bpad: &mut Vec<f32>,
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let ldw = b.col_stride;
    let apack = pack_rows::<MT>(a, apack);
    let full = n / NT;
    bpad.clear();
    if n % NT != 0 {
        bpad.resize(NT * k, 0.0);
        for (c, row) in (full * NT..n).zip(bpad.chunks_exact_mut(k)) {
            row.copy_from_slice(&b.data[c * ldw..c * ldw + k]);
        }
    }
    for (blk, ablock) in apack.chunks_exact(k * MT).enumerate() {
        let i0 = blk * MT;
        let h = MT.min(m - i0);
        for g in 0..n.div_ceil(NT) {
            let j0 = g * NT;
            let w = NT.min(n - j0);
            let (cols, stride): (&[f32], usize) = if g < full {
                (&b.data[j0 * ldw..], ldw)
            } else {
                (&bpad[..], k)
            };
            // acc[c][r] is dst[i0 + r][j0 + c]
            let mut acc = [[0f32; MT]; NT];
            if accumulate {
                for (c, col) in acc[..w].iter_mut().enumerate() {
                    for (r, v) in col[..h].iter_mut().enumerate() {
                        *v = dst[(i0 + r) * n + j0 + c];
                    }
                }
            }
            tile_t::<MT, NT>(ablock, cols, stride, &mut acc);
            for r in 0..h {
                let row = &mut dst[(i0 + r) * n + j0..][..w];
                for (c, v) in row.iter_mut().enumerate() {
                    *v = acc[c][r];
                }
            }
        }
    }
}

/// `acc[c][r] = fma(a[r][kk], col_c[kk], acc[c][r])` for kk = 0, 1, …, k − 1 in order, with
/// `a` an `MT`-row panel (`k × MT`, rows interleaved) and column c of the tile at
/// `cols[c·stride ..][..k]`. Each column of `acc` lives in `MT / width` vector registers, and
/// each step broadcasts one value of each column.
#[inline(always)]
#[allow(unsafe_code)]
fn tile_t<const MT: usize, const NT: usize>(
    a: &[f32],
    cols: &[f32],
    stride: usize,
    acc: &mut [[f32; MT]; NT],
) {
    let k = a.len() / MT;
    if k == 0 {
        return;
    }
    // Every value read is inside its slice (checked once here, not in the loop).
    assert!(
        a.len() == k * MT && (NT - 1) * stride + k <= cols.len(),
        "panel in bounds"
    );
    let mut t = *acc;
    let (ap, cp) = (a.as_ptr(), cols.as_ptr());
    for kk in 0..k {
        // SAFETY: row kk < k of the panel is `a[kk·MT..][..MT]`, and `cols[c·stride + kk]`
        // with c < NT, kk < k is in bounds (the assert above); the read of the row is
        // unaligned-tolerant.
        let ak = unsafe { ap.add(kk * MT).cast::<[f32; MT]>().read_unaligned() };
        for (c, col) in t.iter_mut().enumerate() {
            // SAFETY: as above.
            let x = unsafe { *cp.add(c * stride + kk) };
            for r in 0..MT {
                col[r] = ak[r].mul_add(x, col[r]);
            }
        }
    }
    *acc = t;
}

/// The values of b one column block may hold (256 KB: half of a small L2).
const L2_FLOATS: usize = 64 * 1024;

/// `acc[r][c] = fma(a[r][kk], b[kk][c], acc[r][c])` for kk = 0, 1, …, k − 1 in order, with
/// `a` an `MR`-row panel (`k × MR`, rows interleaved) and row kk of `b` at
/// `b[boff + kk·bstride ..][..NR]`. The arrays are fixed-size, so the loops unroll and each
/// row of `acc` lives in `NR / width` vector registers.
#[inline(always)]
#[allow(unsafe_code)]
fn tile<const MR: usize, const NR: usize>(
    a: &[f32],
    b: &[f32],
    bstride: usize,
    boff: usize,
    acc: &mut [[f32; NR]; MR],
) {
    let k = a.len() / MR;
    if k == 0 {
        return;
    }
    // Every row kk < k of the panel is inside `b` (checked once here, not in the loop).
    assert!(
        a.len() == k * MR && boff + (k - 1) * bstride + NR <= b.len(),
        "panel in bounds"
    );
    let mut t = *acc;
    let (mut ap, mut bp) = (a.as_ptr(), b[boff..].as_ptr());
    // SAFETY (every `fma_row` below): `ap` walks the k rows of MR values of `a` and `bp` the
    // k panel rows of NR values at stride `bstride` from `boff`, all in bounds (the assert
    // above); the reads are unaligned-tolerant (`read_unaligned`), and the pointers are
    // advanced with `wrapping_add`, one past the last row at most, never dereferenced there.
    // Four steps of k per trip (the same chain, in the same order: each step reads the
    // accumulators the previous one wrote), so the loop's own bookkeeping is amortised.
    for _ in 0..k / 4 {
        for _ in 0..4 {
            unsafe { fma_row(&mut t, &mut ap, &mut bp, bstride) };
        }
    }
    for _ in 0..k % 4 {
        unsafe { fma_row(&mut t, &mut ap, &mut bp, bstride) };
    }
    *acc = t;
}

/// One step kk of [`tile`]: `t[r][c] = fma(a[r][kk], b[kk][c], t[r][c])` from the row of `a`
/// at `*ap` and the row of `b` at `*bp`, then both pointers to the next row.
///
/// # Safety
/// `*ap` must point to `MR` readable values and `*bp` to `NR`.
#[inline(always)]
#[allow(unsafe_code)]
unsafe fn fma_row<const MR: usize, const NR: usize>(
    t: &mut [[f32; NR]; MR],
    ap: &mut *const f32,
    bp: &mut *const f32,
    bstride: usize,
) {
    // SAFETY: the caller's contract; unaligned-tolerant reads.
    let (ak, bk) = unsafe {
        (
            ap.cast::<[f32; MR]>().read_unaligned(),
            bp.cast::<[f32; NR]>().read_unaligned(),
        )
    };
    for r in 0..MR {
        let x = ak[r];
        for c in 0..NR {
            t[r][c] = x.mul_add(bk[c], t[r][c]);
        }
    }
    *ap = ap.wrapping_add(MR);
    *bp = bp.wrapping_add(bstride);
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    use super::*;

    fn random(len: usize, rng: &mut Pcg64) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-2.0f32..2.0)).collect()
    }

    /// The definition, element by element.
    fn reference(dst: &mut [f32], a: Mat, b: Mat, accumulate: bool) {
        for i in 0..a.rows {
            for j in 0..b.cols {
                let mut acc = if accumulate { dst[i * b.cols + j] } else { 0.0 };
                for p in 0..a.cols {
                    acc = a.at(i, p).mul_add(b.at(p, j), acc);
                }
                dst[i * b.cols + j] = acc;
            }
        }
    }

    /// Checks every kernel the CPU has against the definition on one shape and layout.
    fn check(
        (m, k, n): (usize, usize, usize),
        (ta, tb, accumulate): (bool, bool, bool),
        rng: &mut Pcg64,
    ) {
        let adata = random(m * k, rng);
        let bdata = random(k * n, rng);
        let a = if ta {
            Mat::rows(&adata, k, m).t()
        } else {
            Mat::rows(&adata, m, k)
        };
        let b = if tb {
            Mat::rows(&bdata, n, k).t()
        } else {
            Mat::rows(&bdata, k, n)
        };
        let start = random(m * n, rng);
        let mut want = start.clone();
        reference(&mut want, a, b, accumulate);
        for kernel in Kernel::available() {
            let mut got = start.clone();
            with_kernel(kernel, || matmul(&mut got, a, b, accumulate));
            let same = got
                .iter()
                .zip(&want)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same,
                "{kernel}: m {m} k {k} n {n}, aᵀ {ta}, bᵀ {tb}, accumulate {accumulate}"
            );
        }
    }

    /// Every kernel the CPU has gives the bits of the definition, on odd shapes from 1 to
    /// 1,000, with and without transposed operands and accumulation.
    #[test]
    fn every_kernel_gives_the_bits_of_the_fma_chain() {
        let mut rng = Pcg64::seed_from_u64(7);
        let dims = [
            1usize, 2, 3, 5, 7, 15, 17, 31, 33, 63, 65, 97, 255, 257, 1000,
        ];
        assert!(Kernel::available().contains(&Kernel::Scalar));
        let mut cases = 0;
        for case in 0..120 {
            let pick = |rng: &mut Pcg64| dims[rng.random_range(0..dims.len())];
            let (m, k, n) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
            // keep the scalar reference affordable
            if m * k * n > 12_000_000 {
                continue;
            }
            let layout = (case % 2 == 1, case % 3 == 1, case % 5 < 2);
            check((m, k, n), layout, &mut rng);
            cases += 1;
        }
        assert!(cases >= 60, "only {cases} shapes ran");
    }

    /// Every tile path — fewer rows than a tile (one observation), a partial last tile of
    /// rows or columns, the transposed-`b` tiles — on every layout, against the definition.
    #[test]
    fn every_tile_edge_gives_the_bits_of_the_fma_chain() {
        let mut rng = Pcg64::seed_from_u64(11);
        for m in [1usize, 2, 5, 6, 7, 15, 16, 17, 31, 32, 33] {
            for n in [1usize, 5, 6, 7, 16, 17, 33, 64, 65, 129] {
                for k in [1usize, 5, 13] {
                    for layout in 0..8 {
                        let layout = (layout & 1 == 1, layout & 2 == 2, layout & 4 == 4);
                        check((m, k, n), layout, &mut rng);
                    }
                }
            }
        }
    }

    /// The FMA chain is a product: close to an f64 sum, and k = 0 gives 0 (or leaves dst).
    #[test]
    fn products_are_products() {
        let mut rng = Pcg64::seed_from_u64(3);
        let (m, k, n) = (9, 70, 13);
        let a = random(m * k, &mut rng);
        let b = random(k * n, &mut rng);
        let mut got = vec![0f32; m * n];
        matmul(&mut got, Mat::rows(&a, m, k), Mat::rows(&b, k, n), false);
        for i in 0..m {
            for j in 0..n {
                let exact: f64 = (0..k)
                    .map(|p| f64::from(a[i * k + p]) * f64::from(b[p * n + j]))
                    .sum();
                assert!(
                    (f64::from(got[i * n + j]) - exact).abs() < 1e-4,
                    "({i}, {j})"
                );
            }
        }
        let mut d = vec![5f32; 6];
        matmul(&mut d, Mat::rows(&[], 2, 0), Mat::rows(&[], 0, 3), true);
        assert_eq!(d, vec![5.0; 6]);
        matmul(&mut d, Mat::rows(&[], 2, 0), Mat::rows(&[], 0, 3), false);
        assert_eq!(d, vec![0.0; 6]);
    }

    #[test]
    fn forcing_a_kernel_is_scoped_to_the_call() {
        let before = current_kernel();
        with_kernel(Kernel::Scalar, || {
            assert_eq!(current_kernel(), Kernel::Scalar)
        });
        assert_eq!(current_kernel(), before);
        assert_eq!(before, Kernel::detected());
    }
}
