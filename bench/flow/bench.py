"""Side-by-side accuracy and time of gsis and its peers on the pairs written by flow_pairs.

Called by run.sh: bench.py FLOW_PAIRS_BINARY PAIRS_DIR REPS. Every method is scored by the same
code against the analytic truth w (content at q of the reference is at q + w(q) in the flow
image), 32 px border excluded; relative errors over pixels with |w| >= 0.1 px.
"""
import json
import os
import subprocess
import sys
import time

import numpy as np

BIN, PAIRS, REPS = sys.argv[1], sys.argv[2], int(sys.argv[3])
CASES = sorted(d for d in os.listdir(PAIRS) if os.path.isdir(os.path.join(PAIRS, d)))
BORDER = 32


def errors(est, truth):
    e = est[BORDER:-BORDER, BORDER:-BORDER].astype(np.float64)
    t = truth[BORDER:-BORDER, BORDER:-BORDER].astype(np.float64)
    epe = np.hypot(e[..., 0] - t[..., 0], e[..., 1] - t[..., 1])
    mt = np.hypot(t[..., 0], t[..., 1])
    me = np.hypot(e[..., 0], e[..., 1])
    sel = mt >= 0.1
    rel = np.mean(np.abs(me[sel] - mt[sel]) / mt[sel]) if sel.any() else float("nan")
    return {"mean_rel_pct": 100 * rel, "rms_px": float(np.sqrt(np.mean(epe ** 2)))}


def gsis(method, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    out = subprocess.run([BIN, "run", PAIRS, method, str(REPS)], env=env, check=True,
                         capture_output=True, text=True).stdout
    res = {}
    for line in out.splitlines():
        r = json.loads(line)
        est = np.load(os.path.join(PAIRS, r["case"], f"est_{method}.npy"))
        res[r["case"]] = (est, r["median_ms"])
    return res


def timed(fn):
    times, out = [], None
    for _ in range(REPS):
        t = time.perf_counter()
        out = fn()
        times.append(1e3 * (time.perf_counter() - t))
    return out, float(np.median(times))


def opencv_all():
    import cv2
    cv2.setNumThreads(1)
    res = {}
    for c in CASES:
        a = np.load(os.path.join(PAIRS, c, "reference.npy"))
        b = np.load(os.path.join(PAIRS, c, "flow.npy"))
        # OpenCV's Farneback wants 8-bit (its constants assume 0..255): 16-bit pairs are
        # scaled to 0..255 and rounded, the 8-bit pairs are passed as they are.
        scale = 255.0 / 65535.0 if a.max() > 255 else 1.0
        a8 = np.clip(np.round(a * scale), 0, 255).astype(np.uint8)
        b8 = np.clip(np.round(b * scale), 0, 255).astype(np.uint8)
        f, ms = timed(lambda: cv2.calcOpticalFlowFarneback(
            a8, b8, None, 0.5, 4, 31, 10, 7, 1.5, cv2.OPTFLOW_FARNEBACK_GAUSSIAN))
        res[c] = (f, ms)
    return res


def grid_to_pixels(x, y, u, v, shape):
    """Bilinear interpolation of a regular vector grid (centres x[0, :], y[:, 0]) to pixels."""
    h, w = shape
    xs, ys = x[0, :], y[:, 0]
    order = np.argsort(ys)
    ys, u, v = ys[order], u[order], v[order]
    out = np.zeros((h, w, 2))
    for k, comp in enumerate((u, v)):
        rows = np.array([np.interp(np.arange(w), xs, comp[j]) for j in range(comp.shape[0])])
        out[..., k] = np.array([np.interp(np.arange(h), ys, rows[:, i]) for i in range(w)]).T
    return out


def openpiv_all():
    from openpiv import windef
    res = {}
    for c in CASES:
        a = np.load(os.path.join(PAIRS, c, "reference.npy")).astype(np.float64)
        b = np.load(os.path.join(PAIRS, c, "flow.npy")).astype(np.float64)
        s = windef.PIVSettings()
        s.windowsizes, s.overlap, s.num_iterations = (64, 32, 16, 16), (32, 16, 8, 8), 4
        s.subpixel_method, s.deformation_method = "gaussian", "symmetric"
        s.sig2noise_validate, s.validation_first_pass, s.replace_vectors = True, True, True
        s.smoothn, s.show_plot, s.save_plot, s.show_all_plots = False, False, False, False

        def one():
            x, y, u, v, _ = windef.first_pass(a, b, s)
            u, v = np.ma.masked_array(u, mask=False), np.ma.masked_array(v, mask=False)
            for i in range(1, s.num_iterations):
                x, y, u, v, _, _ = windef.multipass_img_deform(a, b, i, x, y, u, v, s)
            return x, y, np.asarray(u), np.asarray(v)

        (x, y, u, v), ms = timed(one)
        res[c] = ((x, y, u, v), ms)
    return res


def main():
    rows = {}
    for name, fn in [("gsis default 1t", lambda: gsis("default", 1)),
                     ("gsis default 2t", lambda: gsis("default", 2)),
                     ("gsis default prepared-ref 2t", lambda: gsis("default-prepared", 2)),
                     ("gsis @opencv 1t", lambda: gsis("opencv", 1)),
                     ("gsis dic 2t", lambda: gsis("dic", 2))]:
        rows[name] = {c: (errors(e, np.load(os.path.join(PAIRS, c, "w.npy"))), ms)
                      for c, (e, ms) in fn().items()}
    try:
        rows["opencv 1t"] = {c: (errors(f, np.load(os.path.join(PAIRS, c, "w.npy"))), ms)
                             for c, (f, ms) in opencv_all().items()}
    except Exception as e:  # the peer failing must not hide the gsis figures
        print(f"OpenCV failed: {e!r}")
    try:
        piv = openpiv_all()
        # OpenPIV's sign of v is found on the first translation (it has changed across versions).
        c0 = "trans_1.3_-0.7"
        truth0 = np.load(os.path.join(PAIRS, c0, "w.npy"))
        x, y, u, v = piv[c0][0]
        sv = 1.0 if np.sign(np.nanmedian(v)) == np.sign(truth0[..., 1].mean()) else -1.0
        rows["openpiv windef 1t"] = {}
        for c, ((x, y, u, v), ms) in piv.items():
            truth = np.load(os.path.join(PAIRS, c, "w.npy"))
            est = grid_to_pixels(x, y, u, sv * v, truth.shape[:2])
            rows["openpiv windef 1t"][c] = (errors(est, truth), ms)
    except Exception as e:
        print(f"OpenPIV failed: {e!r}")
    names = list(rows)
    print(f"{REPS} repetitions, median time; mean relative error of |w| (%) / RMS endpoint error (px) / ms")
    print("| case | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for c in CASES:
        cells = []
        for n in names:
            if c in rows[n]:
                e, ms = rows[n][c]
                cells.append(f"{e['mean_rel_pct']:.3f} / {e['rms_px']:.4f} / {ms:.0f}")
            else:
                cells.append("-")
        print(f"| {c} | " + " | ".join(cells) + " |")
    if "opencv 1t" in rows:
        print("\nRatios gsis@opencv / OpenCV (accuracy: mean rel. error and RMS; time; < 1 is better):")
        for c in CASES:
            (eg, tg), (eo, to) = rows["gsis @opencv 1t"][c], rows["opencv 1t"][c]
            print(f"  {c:24s} rel {eg['mean_rel_pct'] / eo['mean_rel_pct']:.3f}  "
                  f"rms {eg['rms_px'] / eo['rms_px']:.3f}  time {tg / to:.2f}")


main()
