//! The one place that chooses between the portable copy of a hot loop and the copies compiled
//! for wider vector units (AVX, AVX2, AVX2 + FMA, AVX-512 F/VL).
//!
//! Every site asks this module: the two macros `dispatch!` (a body compiled three times:
//! AVX-512, AVX2 + FMA, portable) and `avx2_fn!` (an existing function compiled twice: AVX2,
//! portable), and the hand-written intrinsics paths through `avx`, `avx2` and
//! `avx2_fma`. What the CPU has is detected once; `GSIS_SIMD=portable` in the environment
//! (read once, the first time any site asks) makes every one of them answer "no", so the whole
//! run takes the portable copies. `GSIS_SIMD=native` or an unset or empty variable keeps the
//! detection; the command line refuses any other value ([`check_env`]).
//!
//! # Same bits in every copy
//! The compiled copies run the same Rust arithmetic in wider lanes: Rust never contracts
//! `a * b + c` into a fused multiply-add, and `f32::mul_add` is fused in every copy, so enabling
//! `fma` as a target feature changes the instructions but not one result. The hand-written
//! intrinsics paths (the B-spline warp of the Farnebäck iteration, the fixed point that inverts
//! `w`, the DCT's line packing and transposes, the projector's gathers) do the portable code's
//! operations in its order, and give its bits too.
//!
//! The one exception is the B-spline look-up of the pixel-scale refinement
//! (`flow::refine::spline`), whose AVX2 path evaluates the spline weights by Horner's rule with
//! fused multiply-adds: each sample agrees with the portable one to a relative `1e-4` (the
//! look-up's own test). Through the refinement's iterations, the Poisson solve and the
//! tomography this moves every output array of a run by at most [`REFINE_FMA_REL`] of its
//! largest magnitude (checked by gsis-cli's `tests/simd.rs` on the independent example; on
//! lab-pipe, road-car and that example the largest difference was 2.3e-5 of the peak, in a
//! camera's ρ*). A run without the refinement (`--refine none`) is the same to the last bit
//! either way.
//!
//! The FFT library (rustfft) picks its own vector code from the CPU alone, the same in both
//! modes, so it is not a difference between them.

use std::sync::OnceLock;

/// Largest difference allowed between a native and a portable run with the refinement on, as a
/// fraction of each output's largest magnitude (see the module's documentation).
pub const REFINE_FMA_REL: f64 = 1e-4;

/// The widest vector unit a site may use, in the order each includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Level {
    Portable,
    Avx,
    Avx2,
    Avx2Fma,
    Avx512,
}

/// Why `GSIS_SIMD` holds an unusable value.
fn parse(value: Option<&str>) -> Result<bool, String> {
    match value.map(str::trim) {
        None | Some("") | Some("native") => Ok(false),
        Some("portable") => Ok(true),
        Some(other) => Err(format!("GSIS_SIMD: unknown value {other:?} (portable or native)")),
    }
}

/// Whether `GSIS_SIMD` asks for the portable copies (an unusable value counts as native here:
/// the command line has refused it before any work, see [`check_env`]).
fn portable_requested() -> bool {
    parse(std::env::var("GSIS_SIMD").ok().as_deref()).unwrap_or(false)
}

/// Checks the `GSIS_SIMD` variable: an error naming it and its value if it is neither unset,
/// empty, `native` nor `portable`.
pub fn check_env() -> Result<(), String> {
    parse(std::env::var("GSIS_SIMD").ok().as_deref()).map(|_| ())
}

/// Whether this process runs the portable copies everywhere (`GSIS_SIMD=portable`).
pub fn portable() -> bool {
    level() == Level::Portable
}

fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| if portable_requested() { Level::Portable } else { detected() })
}

/// The widest unit this CPU has.
fn detected() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        use std::is_x86_feature_detected as has;
        let fma = has!("avx2") && has!("fma");
        if fma && has!("avx512f") && has!("avx512vl") {
            Level::Avx512
        } else if fma {
            Level::Avx2Fma
        } else if has!("avx2") {
            Level::Avx2
        } else if has!("avx") {
            Level::Avx
        } else {
            Level::Portable
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Level::Portable
    }
}

/// Whether a site may run AVX code.
#[inline]
pub(crate) fn avx() -> bool {
    level() >= Level::Avx
}

/// Whether a site may run AVX2 code.
#[inline]
pub(crate) fn avx2() -> bool {
    level() >= Level::Avx2
}

/// Whether a site may run AVX2 code with fused multiply-adds.
#[inline]
pub(crate) fn avx2_fma() -> bool {
    level() >= Level::Avx2Fma
}

/// Whether a site may run AVX-512 (F, VL) code, with AVX2 and FMA.
#[inline]
pub(crate) fn avx512() -> bool {
    level() >= Level::Avx512
}

/// Defines `$name` with the given body, which is compiled as an `#[inline(always)]` inner
/// function and called through an AVX-512 or AVX2 + FMA copy when [`avx512`] or [`avx2_fma`]
/// allows it, else through the portable one.
/// The bodies never ask for fused multiply-adds, so every copy computes the same bits: only
/// the vector width differs.
macro_rules! dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        #[inline]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn wider_copy($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn wide_copy($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if $crate::simd::avx512() {
                    // SAFETY: the CPU was checked to have AVX-512 F and VL.
                    return unsafe { wider_copy($($arg),*) };
                }
                if $crate::simd::avx2_fma() {
                    // SAFETY: the CPU was checked to have AVX2 and FMA.
                    return unsafe { wide_copy($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use dispatch;

/// Defines `$name(args) -> ret` that calls the `#[inline(always)]` function (or method path)
/// `$body` with the same arguments through a copy compiled for AVX2 where [`avx2`] allows it,
/// and through the portable copy elsewhere. Only for bodies whose every copy computes the same
/// bits (no fused multiply-adds).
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
                if $crate::simd::avx2() {
                    // SAFETY: the CPU was checked to have AVX2.
                    return unsafe { wide($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use avx2_fn;

#[cfg(test)]
mod tests {
    use super::*;

    /// The variable's accepted values, and an error that names it for any other.
    #[test]
    fn parses_the_variable() {
        assert_eq!(parse(None), Ok(false));
        assert_eq!(parse(Some("")), Ok(false));
        assert_eq!(parse(Some("native")), Ok(false));
        assert_eq!(parse(Some("portable")), Ok(true));
        let e = parse(Some("avx9")).unwrap_err();
        assert!(e.contains("GSIS_SIMD") && e.contains("avx9"), "{e}");
    }

    /// `GSIS_SIMD=portable` turns every site to the portable copy; otherwise the levels follow
    /// the CPU (each including the narrower ones).
    #[test]
    fn the_variable_decides() {
        if portable_requested() {
            assert!(portable() && !avx() && !avx2() && !avx2_fma() && !avx512());
        } else {
            assert_eq!(level(), detected());
            assert!(!avx512() || avx2_fma());
            assert!(!avx2_fma() || avx2());
            assert!(!avx2() || avx());
        }
    }
}
