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
