//! The SIMD width of the host kernels' element-wise loops, chosen at run time.

/// `simd_dispatch! { pub(crate) fn name(a: A, b: B) -> R = body; }` defines `name`, which
/// runs `body` (an `#[inline(always)]` function of the same arguments) compiled for
/// AVX-512F or AVX2 when the CPU has them and the thread's matrix kernel goes as wide
/// ([`crate::matmul::current_kernel`], `MCQR_KERNEL`), else for the baseline target.
///
/// `body` must be element-wise IEEE arithmetic in a fixed order with no fused
/// multiply-add (Rust never contracts `a * b + c` on its own), so every width gives the
/// same bits: the wider ones only process more lanes at once.
macro_rules! simd_dispatch {
    (
        $(#[$attr:meta])*
        $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? = $body:path;
    ) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                use $crate::matmul::SimdWidth;
                let width = $crate::matmul::current_kernel().simd_width();
                if width >= SimdWidth::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F (checked on the line above).
                    #[allow(unsafe_code)]
                    return unsafe { avx512($($arg),*) };
                }
                if width >= SimdWidth::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (checked on the line above).
                    #[allow(unsafe_code)]
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

pub(crate) use simd_dispatch;

/// Σ x over `xs` in f32, in one order fixed independently of the CPU: eight running sums
/// of eight lanes each (element `i` of a block of 64 goes to sum `i / 8`, lane `i % 8`), the
/// eight sums combined as `((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))` lane by lane,
/// the remaining whole groups of eight added lane by lane, the eight lanes reduced as
/// `((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7))`, and last the remaining 0–7 values
/// one by one. Only IEEE additions, no fused multiply-add: the same bits on every CPU and
/// at every SIMD width.
///
/// This is the order the tensor library's own sum takes on an AVX2 CPU (eight f32 lanes),
/// so the parameter-space reductions of meta-training keep the bits they had there; the
/// library's sum itself follows the vector width of the CPU it runs on (four lanes on NEON,
/// sixteen on AVX-512F) and so gives other bits on other CPUs, which is why no result path
/// uses it.
pub(crate) fn sum_f32(xs: &[f32]) -> f32 {
    const L: usize = 8;
    let mut s = [[0f32; L]; 8];
    let blocks = xs.chunks_exact(8 * L);
    let rest = blocks.remainder();
    for b in blocks {
        for (a, sa) in s.iter_mut().enumerate() {
            for (l, x) in sa.iter_mut().enumerate() {
                *x += b[a * L + l];
            }
        }
    }
    let mut sum = [0f32; L];
    for (l, x) in sum.iter_mut().enumerate() {
        *x = ((s[0][l] + s[1][l]) + (s[2][l] + s[3][l]))
            + ((s[4][l] + s[5][l]) + (s[6][l] + s[7][l]));
    }
    let groups = rest.chunks_exact(L);
    let tail = groups.remainder();
    for g in groups {
        for (x, &y) in sum.iter_mut().zip(g) {
            *x += y;
        }
    }
    let h = [
        sum[0] + sum[4],
        sum[1] + sum[5],
        sum[2] + sum[6],
        sum[3] + sum[7],
    ];
    let lanes = (h[0] + h[2]) + (h[1] + h[3]);
    lanes + tail.iter().copied().sum::<f32>()
}

/// ⟨x, y⟩ in f32: the products `x[i]·y[i]` (each rounded, no fused multiply-add) summed by
/// [`sum_f32`].
pub(crate) fn dot_f32(x: &[f32], y: &[f32]) -> f32 {
    assert_eq!(x.len(), y.len(), "vectors of one length");
    let p: Vec<f32> = x.iter().zip(y).map(|(a, b)| a * b).collect();
    sum_f32(&p)
}

#[cfg(test)]
mod tests {
    /// [`super::sum_f32`] is the order of the tensor library's sum on an AVX2 CPU: on such a
    /// CPU the two give the same bits on every length (so the reductions moved off the
    /// library kept the bits recorded there). On other CPUs the library's order differs,
    /// which is the point of not using it; the test then says so and checks nothing.
    #[test]
    fn sum_f32_takes_the_order_of_the_libraries_avx2_sum() {
        use burn::prelude::*;
        #[cfg(target_arch = "x86_64")]
        let avx2_only = std::arch::is_x86_feature_detected!("avx2")
            && !std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2_only = false;
        if !avx2_only {
            eprintln!(
                "not an AVX2-without-AVX-512 CPU: the library's sum takes another order here"
            );
            return;
        }
        let device = Device::flex();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for n in [1usize, 7, 8, 9, 63, 64, 65, 127, 200, 1003, 4099] {
            let v: Vec<f32> = (0..n)
                .map(|i| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let u = (x >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                    if i % 3 == 0 { u * 1e6 } else { u }
                })
                .collect();
            let lib: f32 = Tensor::<1>::from_data(TensorData::new(v.clone(), [n]), &device)
                .sum()
                .into_scalar();
            assert_eq!(super::sum_f32(&v).to_bits(), lib.to_bits(), "n = {n}");
        }
    }
}
