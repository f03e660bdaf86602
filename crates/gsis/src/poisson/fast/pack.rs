//! The data movement of Makhoul's DCT (see [`super::dct_pair`]): two real lines `a`, `b` packed
//! into one complex line `z` (even samples in order, then the odd ones reversed) and unpacked
//! again after the inverse FFT. Stride-two and reversed accesses do not vectorise by
//! themselves; AVX2 shuffles do them eight f32 (four f64) samples at a time where the CPU has
//! it. Pure moves: every path gives the same bits.

use rustfft::num_complex::Complex;

/// Packing and unpacking of a line pair, for the float types of the transforms.
pub(crate) trait Pack: Copy {
    /// `z[i] = a[2i] + i·b[2i]` for `i < ⌈n/2⌉`, `z[n−1−i] = a[2i+1] + i·b[2i+1]` for the rest.
    fn pack(a: &[Self], b: &[Self], z: &mut [Complex<Self>]) {
        // SAFETY: `lanes` checked AVX2, an even n and a, b of n samples.
        let from = if lanes(z.len(), a.len(), b.len()) { unsafe { Self::pack_lanes(a, b, z) } } else { 0 };
        pack_scalar(a, b, z, from)
    }

    /// The inverse of [`Pack::pack`]: `a`, `b` from `z`.
    fn unpack(z: &[Complex<Self>], a: &mut [Self], b: &mut [Self]) {
        // SAFETY: as for `pack`.
        let from = if lanes(z.len(), a.len(), b.len()) { unsafe { Self::unpack_lanes(z, a, b) } } else { 0 };
        unpack_scalar(z, a, b, from)
    }

    /// The AVX2 path of [`Pack::pack`] (see [`avx`]): the pairs it did.
    ///
    /// # Safety
    /// [`lanes`] must hold for the lengths.
    unsafe fn pack_lanes(a: &[Self], b: &[Self], z: &mut [Complex<Self>]) -> usize;

    /// The AVX2 path of [`Pack::unpack`]: the pairs it did.
    ///
    /// # Safety
    /// As for [`Pack::pack_lanes`].
    unsafe fn unpack_lanes(z: &[Complex<Self>], a: &mut [Self], b: &mut [Self]) -> usize;
}

/// [`Pack::pack`] of the pairs `i ≥ from` (all of them from 0), one sample at a time.
fn pack_scalar<T: Copy>(a: &[T], b: &[T], z: &mut [Complex<T>], from: usize) {
    let n = z.len();
    let half = n.div_ceil(2);
    for i in from..half {
        z[i] = Complex::new(a[2 * i], b[2 * i]);
    }
    for i in from..n - half {
        z[n - 1 - i] = Complex::new(a[2 * i + 1], b[2 * i + 1]);
    }
}

/// [`Pack::unpack`] of the pairs `i ≥ from`, one sample at a time.
fn unpack_scalar<T: Copy>(z: &[Complex<T>], a: &mut [T], b: &mut [T], from: usize) {
    let n = z.len();
    let half = n.div_ceil(2);
    for i in from..half {
        (a[2 * i], b[2 * i]) = (z[i].re, z[i].im);
    }
    for i in from..n - half {
        let zi = z[n - 1 - i];
        (a[2 * i + 1], b[2 * i + 1]) = (zi.re, zi.im);
    }
}

/// Whether the AVX2 paths may run on lines of length `n` (even: as many odd samples as even).
#[inline]
fn lanes(n: usize, a: usize, b: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        n % 2 == 0 && a >= n && b >= n && crate::simd::avx2()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (n, a, b);
        false
    }
}

/// The lane paths of one float type (none off x86-64, where [`lanes`] never holds).
macro_rules! lane_paths {
    ($t:ty, $pack:ident, $unpack:ident) => {
        impl Pack for $t {
            unsafe fn pack_lanes(a: &[$t], b: &[$t], z: &mut [Complex<$t>]) -> usize {
                #[cfg(target_arch = "x86_64")]
                return avx::$pack(a, b, z);
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = (a, b, z);
                    0
                }
            }

            unsafe fn unpack_lanes(z: &[Complex<$t>], a: &mut [$t], b: &mut [$t]) -> usize {
                #[cfg(target_arch = "x86_64")]
                return avx::$unpack(z, a, b);
                #[cfg(not(target_arch = "x86_64"))]
                {
                    let _ = (z, a, b);
                    0
                }
            }
        }
    };
}
lane_paths!(f32, pack_f32, unpack_f32);
lane_paths!(f64, pack_f64, unpack_f64);

/// The AVX2 paths: each does the pairs `i < k` for the largest `k ≤ n/2` that its block divides
/// and returns `k`. Callers guarantee AVX2, an even `n = z.len()` and `a`, `b` of at least `n`.
#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;

    use rustfft::num_complex::Complex;

    // A complex f32 is one 64-bit lane and a complex f64 one 128-bit half (`Complex` is
    // `repr(C)`): the shuffles below move whole complex numbers as such.

    /// Four pairs a block: a[2i..2i+8] and b[2i..2i+8] give z[i..i+4] and z[n−4−i..n−i].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pack_f32(a: &[f32], b: &[f32], z: &mut [Complex<f32>]) -> usize {
        let n = z.len();
        let k = n / 2 / 4 * 4;
        let (pa, pb, pz) = (a.as_ptr(), b.as_ptr(), z.as_mut_ptr().cast::<f64>());
        for i in (0..k).step_by(4) {
            let (va, vb) = (_mm256_loadu_ps(pa.add(2 * i)), _mm256_loadu_ps(pb.add(2 * i)));
            // (a0 b0 a1 b1 | a4 b4 a5 b5) and (a2 b2 a3 b3 | a6 b6 a7 b7) as complex lanes.
            let lo = _mm256_castps_pd(_mm256_unpacklo_ps(va, vb));
            let hi = _mm256_castps_pd(_mm256_unpackhi_ps(va, vb));
            let even = _mm256_unpacklo_pd(lo, hi);
            let odd = _mm256_permute4x64_pd::<0x1B>(_mm256_unpackhi_pd(lo, hi));
            _mm256_storeu_pd(pz.add(i), even);
            _mm256_storeu_pd(pz.add(n - 4 - i), odd);
        }
        k
    }

    /// The inverse of [`pack_f32`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn unpack_f32(z: &[Complex<f32>], a: &mut [f32], b: &mut [f32]) -> usize {
        let n = z.len();
        let k = n / 2 / 4 * 4;
        let (pa, pb, pz) = (a.as_mut_ptr(), b.as_mut_ptr(), z.as_ptr().cast::<f64>());
        for i in (0..k).step_by(4) {
            let even = _mm256_loadu_pd(pz.add(i));
            let odd = _mm256_permute4x64_pd::<0x1B>(_mm256_loadu_pd(pz.add(n - 4 - i)));
            // (a0 b0 a1 b1 | a4 b4 a5 b5) and (a2 b2 a3 b3 | a6 b6 a7 b7).
            let lo = _mm256_castpd_ps(_mm256_unpacklo_pd(even, odd));
            let hi = _mm256_castpd_ps(_mm256_unpackhi_pd(even, odd));
            _mm256_storeu_ps(pa.add(2 * i), _mm256_shuffle_ps::<0x88>(lo, hi));
            _mm256_storeu_ps(pb.add(2 * i), _mm256_shuffle_ps::<0xDD>(lo, hi));
        }
        k
    }

    /// Two pairs a block: a[2i..2i+4] and b[2i..2i+4] give z[i..i+2] and z[n−2−i..n−i].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pack_f64(a: &[f64], b: &[f64], z: &mut [Complex<f64>]) -> usize {
        let n = z.len();
        let k = n / 2 / 2 * 2;
        let (pa, pb, pz) = (a.as_ptr(), b.as_ptr(), z.as_mut_ptr().cast::<f64>());
        for i in (0..k).step_by(2) {
            let (va, vb) = (_mm256_loadu_pd(pa.add(2 * i)), _mm256_loadu_pd(pb.add(2 * i)));
            let even = _mm256_unpacklo_pd(va, vb);
            let odd = _mm256_permute2f128_pd::<0x01>(_mm256_unpackhi_pd(va, vb), _mm256_unpackhi_pd(va, vb));
            _mm256_storeu_pd(pz.add(2 * i), even);
            _mm256_storeu_pd(pz.add(2 * (n - 2 - i)), odd);
        }
        k
    }

    /// The inverse of [`pack_f64`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn unpack_f64(z: &[Complex<f64>], a: &mut [f64], b: &mut [f64]) -> usize {
        let n = z.len();
        let k = n / 2 / 2 * 2;
        let (pa, pb, pz) = (a.as_mut_ptr(), b.as_mut_ptr(), z.as_ptr().cast::<f64>());
        for i in (0..k).step_by(2) {
            let even = _mm256_loadu_pd(pz.add(2 * i));
            let o = _mm256_loadu_pd(pz.add(2 * (n - 2 - i)));
            let odd = _mm256_permute2f128_pd::<0x01>(o, o);
            _mm256_storeu_pd(pa.add(2 * i), _mm256_unpacklo_pd(even, odd));
            _mm256_storeu_pd(pb.add(2 * i), _mm256_unpackhi_pd(even, odd));
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every length, even and odd, from 1: the packed line and the unpacked pair equal those of
    /// the one-sample loops (and unpack inverts pack), for f32 and f64.
    #[test]
    fn lanes_move_the_samples_of_the_scalar_loops() {
        fn check<T: Pack + PartialEq + std::fmt::Debug + Default + From<i16>>() {
            for n in 1..=41usize {
                let a: Vec<T> = (0..n).map(|i| T::from(3 * i as i16 + 1)).collect();
                let b: Vec<T> = (0..n).map(|i| T::from(-(7 * i as i16) - 2)).collect();
                let (mut z, mut want) = (vec![Complex::new(T::default(), T::default()); n], Vec::new());
                want.resize(n, Complex::new(T::default(), T::default()));
                T::pack(&a, &b, &mut z);
                pack_scalar(&a, &b, &mut want, 0);
                assert_eq!(z, want, "pack, n = {n}");
                let (mut a2, mut b2) = (vec![T::default(); n], vec![T::default(); n]);
                T::unpack(&z, &mut a2, &mut b2);
                assert_eq!((&a2, &b2), (&a, &b), "unpack, n = {n}");
            }
        }
        check::<f32>();
        check::<f64>();
    }
}
