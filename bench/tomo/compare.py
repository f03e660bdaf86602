"""gsis tomo against scikit-image and ASTRA (CPU) on the same exact six-view sinograms.

Phantoms and their analytic line integrals are written here in numpy, independently of the
Rust code. Every method sees the same sinogram; errors are relative L2 over the disc against
the phantom's area-averaged voxels; times are medians of wall-clock seconds per slice (`gsis <method>`
includes its process start and .npy I/O; `gsis tv in-process` is the median of 9 in-process
reconstructions with the projector set up once, as the peers run).
"""
import argparse, os, resource, subprocess, sys, tempfile, time
import numpy as np

ANGLES = np.array([40.0, 60.0, 80.0, 100.0, 120.0, 140.0])
D_MM = 120.0
PHANTOMS = {
    "jet": [("g", -8.0, 6.0, 8.0, 0.6)],
    "pipe": [("d", 12.0, -8.0, 11.0, 0.59)],
    "blobs": [("g", -14.0, 8.0, 6.0, 0.5), ("g", 12.0, -6.0, 4.0, 0.35)],
}


def line_integrals_mm(ph, theta_deg, t):
    s, c = np.sin(np.radians(theta_deg)), np.cos(np.radians(theta_deg))
    out = np.zeros_like(t)
    for kind, x, y, w, a in ph:
        d = t - (-x * s + y * c)
        if kind == "g":
            out += a * w * np.sqrt(2 * np.pi) * np.exp(-d * d / (2 * w * w))
        else:
            out += 2 * a * np.sqrt(np.clip(w * w - d * d, 0, None))
    return out


def sample(ph, n, ss=4):
    h = D_MM / n
    c = (np.arange(n) - (n - 1) / 2) * h
    off = ((np.arange(ss) + 0.5) / ss - 0.5) * h
    acc = np.zeros((n, n))
    for oy in off:
        for ox in off:
            X, Y = np.meshgrid(c + ox, c + oy)
            for kind, x, y, w, a in ph:
                r2 = (X - x) ** 2 + (Y - y) ** 2
                acc += a * np.exp(-r2 / (2 * w * w)) if kind == "g" else a * (r2 <= w * w)
    X, Y = np.meshgrid(c, c)
    disc = X**2 + Y**2 <= (D_MM / 2) ** 2
    return acc / ss**2 * disc, disc


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def half_max_diameter(x, h):
    peak = x.flat[np.argmax(np.abs(x))]
    return 2 * np.sqrt(np.count_nonzero(np.sign(peak) * x >= 0.5 * abs(peak)) * h * h / np.pi)


def timed(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, float(np.median(ts))


def calibrate(project, truth, sino_px):
    """Finds the angle offset and flips that make a peer's projector match the contract."""
    best = None
    for off in (90.0, -90.0, 0.0, 180.0):
        for flip_t in (False, True):
            for flip_img in (False, True):
                img = truth[::-1] if flip_img else truth
                p = project(img, ANGLES + off)
                p = p[:, ::-1] if flip_t else p
                e = rel_l2(p, sino_px)
                if best is None or e < best[0]:
                    best = (e, off, flip_t, flip_img)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gsis", required=True)
    ap.add_argument("--sizes", default="160,320,640")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    import skimage
    from skimage.transform import iradon, iradon_sart, radon
    from skimage.filters import gaussian
    try:
        import astra
    except ImportError:
        astra = None
    rows = []
    tmp = tempfile.mkdtemp()
    for n in [int(s) for s in args.sizes.split(",")]:
        h = D_MM / n
        t = (np.arange(n) - (n - 1) / 2) * h
        for name, ph in PHANTOMS.items():
            truth, disc = sample(ph, n)
            sino = np.stack([line_integrals_mm(ph, a, t) for a in ANGLES])  # kg/m³·mm
            sino_kg_m2 = (1e-3 * sino).astype(np.float32)
            sino_px = sino / h  # peers integrate in pixel units
            path = os.path.join(tmp, "sino.npy")
            np.save(path, sino_kg_m2)
            res = {}
            for m in ("tv", "sart", "paper"):
                out = os.path.join(tmp, f"out_{m}.npy")
                cmd = [args.gsis, "tomo", path, "--angles-deg", ",".join(f"{a:g}" for a in ANGLES),
                       "--pixel-mm", repr(h), "--out", out, "--method", m]
                _, dt = timed(lambda: subprocess.run(cmd, check=True), args.repeats if m != "paper" else 1)
                res[f"gsis {m}"] = (np.load(out), dt)
                if m == "tv":
                    # In-process as the peers run: the projector set up once, median of 9.
                    r = subprocess.run(cmd + ["--time-repeats", "9"], check=True, capture_output=True, text=True)
                    ms = float(r.stdout.split("median ")[1].split(" ms")[0])
                    res["gsis tv in-process"] = (np.load(out), ms * 1e-3)
            # scikit-image: radon's convention found by matching its projection of the truth.
            sk_proj = lambda img, ang: radon(img, theta=ang, circle=True).T
            e, off, flip_t, flip_img = calibrate(sk_proj, truth, sino_px)
            sk_sino = (sino_px[:, ::-1] if flip_t else sino_px).T.copy()
            sk_theta = ANGLES + off
            fix = (lambda x: x[::-1]) if flip_img else (lambda x: x)

            def sk_sart():
                x = iradon_sart(sk_sino, theta=sk_theta)
                for _ in range(9):
                    x = iradon_sart(sk_sino, theta=sk_theta, image=x)
                return fix(x)

            res["skimage iradon_sart x10"] = timed(sk_sart, 1)
            res["skimage iradon"] = timed(lambda: fix(iradon(sk_sino, theta=sk_theta, circle=True)), 1)
            if n <= 320:
                # The paper's scheme with scikit-image, as the paper ran it.
                ext_angles = np.arange(180.0)
                def sk_paper():
                    full = np.concatenate([sino_px, sino_px[:, ::-1]])
                    full_ang = np.concatenate([ANGLES, ANGLES + 180.0])
                    order = np.argsort(full_ang)
                    fa, fs = full_ang[order], full[order]
                    fa = np.concatenate([fa - 360, fa, fa + 360]); fs = np.concatenate([fs, fs, fs])
                    ext = np.stack([np.array([np.interp(a, fa, fs[:, j]) for j in range(n)]) for a in ext_angles])
                    ext = ext[:, ::-1] if flip_t else ext
                    x = iradon_sart(ext.T.copy(), theta=ext_angles + off)
                    return fix(gaussian(x, sigma=1))
                res["skimage paper scheme"] = timed(sk_paper, 1)
            if astra is not None:
                vol = astra.create_vol_geom(n, n)
                def astra_proj(img, ang):
                    pg = astra.create_proj_geom("parallel", 1.0, n, np.radians(ang))
                    pid = astra.create_projector("linear", pg, vol)
                    sid, s = astra.create_sino(img, pid)
                    astra.data2d.delete(sid); astra.projector.delete(pid)
                    return s
                e_a, off_a, ft_a, fi_a = calibrate(astra_proj, truth, sino_px)
                pg = astra.create_proj_geom("parallel", 1.0, n, np.radians(ANGLES + off_a))
                pid = astra.create_projector("linear", pg, vol)
                a_sino = sino_px[:, ::-1] if ft_a else sino_px
                def astra_run(alg, iters, nonneg):
                    sid = astra.data2d.create("-sino", pg, a_sino)
                    rid = astra.data2d.create("-vol", vol, 0)
                    cfg = astra.astra_dict(alg)
                    cfg["ProjectorId"], cfg["ProjectionDataId"], cfg["ReconstructionDataId"] = pid, sid, rid
                    if nonneg:
                        cfg["option"] = {"MinConstraint": 0.0}
                    aid = astra.algorithm.create(cfg)
                    astra.algorithm.run(aid, iters if alg != "SART" else iters * len(ANGLES))
                    x = astra.data2d.get(rid)
                    astra.algorithm.delete(aid); astra.data2d.delete(rid); astra.data2d.delete(sid)
                    return x[::-1] if fi_a else x
                res["astra SIRT>=0 x200"] = timed(lambda: astra_run("SIRT", 200, True), 1)
                res["astra SART>=0 x10"] = timed(lambda: astra_run("SART", 10, True), 1)
                astra.projector.delete(pid)
            for k, (x, dt) in res.items():
                x = np.where(disc, x, 0.0)
                rows.append((n, name, k, rel_l2(x, truth), half_max_diameter(x, h), dt))
            print(f"N={n} {name}: skimage convention offset {off:+.0f} flip_t {flip_t} flip_img {flip_img} "
                  f"(projection mismatch {e:.3f})", file=sys.stderr)
    # Table: per N and method, mean error over phantoms, pipe diameter, median time.
    methods = list(dict.fromkeys(r[2] for r in rows))
    print(f"| N | method | jet | pipe | blobs | mean rel L2 | pipe half-max diameter (22 mm) | median s/slice | time / gsis tv |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in sorted(set(r[0] for r in rows)):
        sel = [r for r in rows if r[0] == n]
        t_tv = np.median([r[5] for r in sel if r[2] == "gsis tv"])
        for m in methods:
            mr = [r for r in sel if r[2] == m]
            if not mr:
                continue
            err = {r[1]: r[3] for r in mr}
            pipe_d = [r[4] for r in mr if r[1] == "pipe"][0]
            t_med = float(np.median([r[5] for r in mr]))
            print(f"| {n} | {m} | {err['jet']:.3f} | {err['pipe']:.3f} | {err['blobs']:.3f} | "
                  f"{np.mean(list(err.values())):.3f} | {pipe_d:.2f} | {t_med:.3f} | {t_med / t_tv:.1f} |")


if __name__ == "__main__":
    main()
