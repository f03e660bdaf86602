//! Run-time choice of an AVX2-compiled copy of a hot loop (the same arithmetic in wider
//! lanes, so the same bits as the baseline copy).

/// Defines `$name(args) -> ret` that calls the `#[inline(always)]` function (or method path)
/// `$body` with the same arguments through a copy compiled for AVX2 where the CPU has it, and
/// through the baseline copy elsewhere. Only for bodies whose every copy computes the same bits
/// (no fused multiply-adds: Rust does not contract `a * b + c`).
macro_rules! avx2_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:path) => {
        $(#[$m])*
        #[inline]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn wide($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU was just checked to have AVX2.
                    return unsafe { wide($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use avx2_fn;
