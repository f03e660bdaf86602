"""scipy peer of gsis's Poisson stage: the same discrete problem (5-point Laplacian, measured
flux on every edge = least-squares integration of g = -c*w_ray, cell-centred Neumann, DCT-II)
solved with scipy.fft.dctn/idctn on one worker, on the same 640x480 side-jet field as
crates/gsis/benches/poisson.rs. Prints JSON with median timings (ms) and the accuracy."""
import json
import sys
import time

import numpy as np
import scipy
import scipy.fft as sf

W, H, C = 640, 480, 1.1e-3


def side_jet():
    u = np.arange(W, dtype=np.float64)[None, :]
    v = np.arange(H, dtype=np.float64)[:, None]
    a, vc, s0, k = 0.0132, 236.0, 20.0, 0.04
    s = s0 + k * (u + 80.0)
    t = v - vc
    g = np.exp(-t * t / (2 * s * s))
    ph = 2 * np.pi * u / 320.0 + 0.5
    pulse = 1 + 0.3 * np.sin(ph)
    dpulse = 0.3 * np.cos(ph) * 2 * np.pi / 320.0
    amp = a * s0 / s * pulse
    damp = a * s0 * (dpulse / s - pulse * k / (s * s))
    dg = g * t * t / (s * s * s) * k
    rho = amp * g
    w = np.empty((H, W, 2), dtype=np.float32)
    w[..., 0] = -(damp * g + amp * dg) / C
    w[..., 1] = (amp * g * t / (s * s)) / C
    return w, rho


def divergence(w, c):
    g = -c * w.astype(np.float64)
    gu, gv = g[..., 0], g[..., 1]
    f = np.zeros((H, W))
    eu = 0.5 * (gu[:, 1:] + gu[:, :-1])  # faces between columns; outer faces cancel
    ev = 0.5 * (gv[1:, :] + gv[:-1, :])
    f[:, :-1] += eu
    f[:, 1:] -= eu
    f[:-1, :] += ev
    f[1:, :] -= ev
    return f


LAM = (-4 * np.sin(0.5 * np.pi * np.arange(H) / H) ** 2)[:, None] + (
    -4 * np.sin(0.5 * np.pi * np.arange(W) / W) ** 2
)[None, :]
LAM[0, 0] = 1.0


def solve(f):
    fh = sf.dctn(f, type=2, norm="ortho", workers=1)
    fh /= LAM
    fh[0, 0] = 0.0
    return sf.idctn(fh, type=2, norm="ortho", workers=1)


def line_integral(w, c):
    rho = solve(divergence(w, c))
    edge = np.concatenate([rho[:2].ravel(), rho[-2:].ravel()])
    return rho - np.median(edge)


def timings_ms(fn, reps):
    fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.min(ts))


def main():
    reps = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    w, truth = side_jet()
    f = divergence(w, C)
    rho = line_integral(w, C)
    err = float(np.sqrt(np.mean((rho - truth) ** 2)) / np.abs(truth).max())
    solve_med, solve_min = timings_ms(lambda: solve(f), reps)
    li_med, li_min = timings_ms(lambda: line_integral(w, C), reps)
    out = {
        "scipy_version": scipy.__version__,
        "numpy_version": np.__version__,
        "solve_ms": solve_med,
        "solve_min_ms": solve_min,
        "line_integral_ms": li_med,
        "line_integral_min_ms": li_min,
        "peak_normalised_rms": err,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
