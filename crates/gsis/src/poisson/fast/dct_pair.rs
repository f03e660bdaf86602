//! DCT-II and its inverse for two real lines at once through one complex FFT (Makhoul's
//! N-point algorithm with the two-for-one packing), the transform of the Neumann axes of
//! [`crate::poisson::fast`].
//!
//! Forward: `X_k = Σ_n x_n cos(πk(2n+1)/(2N))` (unnormalised DCT-II). With `v` the even samples
//! followed by the odd ones reversed, `X_k = Re(e^{−iπk/2N} V_k)`, `V = FFT(v)`. Two real lines
//! `a`, `b` share one FFT of `v_a + i·v_b`. Inverse: `V_k = e^{iπk/2N}(X_k − i·X_{N−k})`,
//! `v = IFFT(V)`; unnormalised, so `inverse(forward(x)) = N·x`. Generic over the float type:
//! f64 for the solver, f32 for preconditioners.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::num_traits::Float;
use rustfft::{Fft, FftNum, FftPlanner};

use super::pack::Pack;

/// A planned pair transform of length `n`.
pub(crate) struct DctPair<T: FftNum = f64> {
    n: usize,
    forward: Arc<dyn Fft<T>>,
    inverse: Arc<dyn Fft<T>>,
    /// `e^{−iπk/2N}`.
    twiddle: Vec<Complex<T>>,
    scratch_len: usize,
}

impl<T: FftNum + Float + Pack> DctPair<T> {
    pub(crate) fn new(planner: &mut FftPlanner<T>, n: usize) -> Self {
        let forward = planner.plan_fft_forward(n);
        let inverse = planner.plan_fft_inverse(n);
        let twiddle = (0..n)
            .map(|k| {
                let a = -std::f64::consts::PI * k as f64 / (2.0 * n as f64);
                Complex::new(T::from_f64(a.cos()).unwrap(), T::from_f64(a.sin()).unwrap())
            })
            .collect();
        let scratch_len = n + forward.get_inplace_scratch_len().max(inverse.get_inplace_scratch_len());
        DctPair { n, forward, inverse, twiddle, scratch_len }
    }

    /// Complex scratch length of one call.
    pub(crate) fn scratch_len(&self) -> usize {
        self.scratch_len
    }

    /// DCT-II of `a` and `b` (each length `n`) in place.
    #[inline(always)]
    pub(crate) fn forward(&self, a: &mut [T], b: &mut [T], scratch: &mut [Complex<T>]) {
        let (z, fs) = scratch.split_at_mut(self.n);
        Self::load(a, b, z);
        self.finish_forward(z, fs, a, b);
    }

    /// [`Self::forward`] of `sa` and `sb` into `a` and `b` (no copy of the input first).
    #[inline(always)]
    pub(crate) fn forward_from(
        &self,
        sa: &[T],
        sb: &[T],
        a: &mut [T],
        b: &mut [T],
        scratch: &mut [Complex<T>],
    ) {
        let (z, fs) = scratch.split_at_mut(self.n);
        Self::load(sa, sb, z);
        self.finish_forward(z, fs, a, b);
    }

    /// The packed FFT input: even samples first, then the odd ones reversed.
    #[inline(always)]
    fn load(a: &[T], b: &[T], z: &mut [Complex<T>]) {
        T::pack(a, b, z);
    }

    /// The FFT of the packed `z` and the two lines' DCT-II from it into `a` and `b`.
    #[inline(always)]
    fn finish_forward(&self, z: &mut [Complex<T>], fs: &mut [Complex<T>], a: &mut [T], b: &mut [T]) {
        self.forward.process_with_scratch(z, fs);
        // V_a = (Z_k + conj Z_{N−k})/2, V_b = (Z_k − conj Z_{N−k})/(2i); X = Re(t·V).
        let half_t = T::from_f64(0.5).unwrap();
        let post = |zk: Complex<T>, zr: Complex<T>, t: Complex<T>| -> (T, T) {
            let (va_re, va_im) = (half_t * (zk.re + zr.re), half_t * (zk.im - zr.im));
            let (vb_re, vb_im) = (half_t * (zk.im + zr.im), half_t * (zr.re - zk.re));
            (t.re * va_re - t.im * va_im, t.re * vb_re - t.im * vb_im)
        };
        let (x, y) = post(z[0], z[0], self.twiddle[0]);
        a[0] = x;
        b[0] = y;
        let pairs = z[1..].iter().zip(z[1..].iter().rev());
        for (((ak, bk), t), (zk, zr)) in a[1..].iter_mut().zip(&mut b[1..]).zip(&self.twiddle[1..]).zip(pairs)
        {
            let (x, y) = post(*zk, *zr, *t);
            *ak = x;
            *bk = y;
        }
    }

    /// Inverse of [`Self::forward`] up to the factor `n` (`inverse(forward(x)) = n·x`).
    #[inline(always)]
    pub(crate) fn inverse(&self, a: &mut [T], b: &mut [T], scratch: &mut [Complex<T>]) {
        let n = self.n;
        let (z, fs) = scratch.split_at_mut(n);
        // V = conj(t)·(X_k − i·X_{N−k}) per line; Z = V_a + i·V_b.
        let pre = |xa: T, xa_n: T, xb: T, xb_n: T, t: Complex<T>| -> Complex<T> {
            let (c, s) = (t.re, -t.im);
            let (va_re, va_im) = (c * xa + s * xa_n, s * xa - c * xa_n);
            let (vb_re, vb_im) = (c * xb + s * xb_n, s * xb - c * xb_n);
            Complex::new(va_re - vb_im, va_im + vb_re)
        };
        z[0] = pre(a[0], T::zero(), b[0], T::zero(), self.twiddle[0]);
        let ar = a[1..].iter().zip(a[1..].iter().rev());
        let br = b[1..].iter().zip(b[1..].iter().rev());
        for (((zk, t), (xa, xa_n)), (xb, xb_n)) in z[1..].iter_mut().zip(&self.twiddle[1..]).zip(ar).zip(br) {
            *zk = pre(*xa, *xa_n, *xb, *xb_n, *t);
        }
        self.inverse.process_with_scratch(z, fs);
        T::unpack(z, a, b);
    }
}
