#!/usr/bin/env python3
"""Scene-level harness of issue 24: runs `gsis run` on simulated datasets and scores the
figures against the simulator's truth (truth/truth.json and truth/<frame>/delta_density.npy).

    python3 bench/tomo/nonround.py GSIS DATASET [DATASET ...] [--run-args "..."]

Per dataset: each beam's path length error and whether the truth lies in its
path_length_ci95_mm / column_density_ci95_kg_m2, the mean slice diameter error, the volume's
relative L2 error and the centre error of the slices; then the coverage over all beams.
Only the standard library: .npy files are read by their header.
"""
import ast
import json
import math
import os
import shlex
import struct
import subprocess
import sys
import time


def read_npy(path):
    with open(path, "rb") as f:
        magic = f.read(6)
        assert magic == b"\x93NUMPY", path
        major = f.read(2)[0]
        hlen = struct.unpack("<H" if major == 1 else "<I", f.read(2 if major == 1 else 4))[0]
        header = ast.literal_eval(f.read(hlen).decode())
        assert header["descr"] == "<f4" and not header["fortran_order"], header
        n = 1
        for d in header["shape"]:
            n *= d
        data = struct.unpack("<%df" % n, f.read(4 * n))
    return header["shape"], data


def main():
    args = sys.argv[1:]
    run_args = []
    if "--run-args" in args:
        i = args.index("--run-args")
        run_args = shlex.split(args[i + 1])
        del args[i : i + 2]
    gsis, datasets = args[0], args[1:]
    inside = total = misses = misses_flagged = low = 0
    widths = []
    rows = []

    def width_of(ci, lt):
        return (ci[1] - ci[0]) / lt
    for ds in datasets:
        out = os.path.join(ds, "gsis-out-nonround")
        t0 = time.time()
        subprocess.run([gsis, "run", ds, "--out", out, "--no-pictures", "-q"] + run_args, check=True)
        wall = time.time() - t0
        truth = json.load(open(os.path.join(ds, "truth", "truth.json")))
        summ = json.load(open(os.path.join(out, "summary.json")))
        frame = summ["frames"][0]
        name = truth.get("scene", os.path.basename(ds))
        # Beams.
        perr = []
        for bt, bm in zip(truth["beams"], frame["beams"]):
            lt, lm = bt["path_length_mm"], bm["path_length_mm"]
            ct, cm = bt["column_density_kg_m2"], bm["column_density_kg_m2"]
            ci = bm.get("path_length_ci95_mm")
            cci = bm.get("column_density_ci95_kg_m2")
            hit = ci is not None and ci[0] <= lt <= ci[1]
            chit = cci is not None and cci[0] <= ct <= cci[1]
            if lt == 0:
                # A beam that misses the true plume: what counts is its misses_plume flag.
                print(f"{name:14} {bm['name']:15} misses the plume; flags {bm.get('flags')}")
                misses += 1
                misses_flagged += "misses_plume" in bm.get("flags", [])
                continue
            if ci is not None:
                total += 2
                inside += hit + chit
                widths.append(width_of(ci, lt))
                low += "low_confidence" in bm.get("flags", [])
            rel = (lm / lt - 1.0) if lt > 0 else float("nan")
            if lt > 0:
                perr.append(abs(rel))
            width = (ci[1] - ci[0]) / lt if (ci and lt > 0) else float("nan")
            print(
                f"{name:14} {bm['name']:15} path {lm:7.2f} true {lt:7.2f} ({rel:+.3f}) "
                f"ci {ci} width {width:.3f} in {hit} | column {cm:.4e} true {ct:.4e} "
                f"({(cm / ct - 1) if ct else float('nan'):+.3f}) in {chit} | valid {bm.get('valid')} {bm.get('flags')}"
            )
        # Slices: mean diameter and centre error over the slices both list.
        ts = {round(s["z_mm"], 6): s for s in truth["slices"]}
        derr, cerr, dcov = [], [], 0
        for s in frame["slices"]:
            t = ts.get(round(s["z_mm"], 6))
            if not t:
                continue
            derr.append(s["diameter_mm"] / t["diameter_mm"] - 1.0)
            cerr.append(math.dist(s["centre_mm"], t["centre_mm"]))
            c = s.get("diameter_ci95_mm")
            dcov += bool(c and c[0] <= t["diameter_mm"] <= c[1])
        # Volume relative L2.
        shp, rec = read_npy(os.path.join(out, frame["frame"], "delta_density.npy"))
        _, tru = read_npy(os.path.join(ds, "truth", frame["frame"], "delta_density.npy"))
        num = sum((a - b) ** 2 for a, b in zip(rec, tru))
        den = sum(b * b for b in tru)
        rl2 = math.sqrt(num / den)
        md = sum(derr) / len(derr) if derr else float("nan")
        mc = sum(cerr) / len(cerr) if cerr else float("nan")
        mp = sum(perr) / len(perr) if perr else float("nan")
        fill = frame.get("wedge_fill")
        rows.append((name, mp, md, rl2, mc, dcov, len(derr), wall, fill))
    print()
    print("| scene | mean abs path error | mean diameter error | volume rel. L2 | mean centre error (mm) | diameter in CI | run (s) | wedge fill |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for name, mp, md, rl2, mc, dcov, nd, wall, fill in rows:
        f = "" if not fill else f"{'filled' if fill['filled'] else 'not filled'} (hold-out {fill['holdout_error_rel']:.3f})"
        print(f"| {name} | {mp:.3f} | {md:+.3f} | {rl2:.3f} | {mc:.2f} | {dcov}/{nd} | {wall:.1f} | {f} |")
    if total:
        print(f"\ncoverage: {inside}/{total} = {inside / total:.3f} (path and column intervals of the beams that cross the true plume)")
        ws = sorted(widths)
        print(f"path interval width / true path: median {ws[len(ws) // 2]:.3f}, max {ws[-1]:.3f}; low_confidence {low}/{len(ws)} beams")
    print(f"beams that miss the true plume: {misses}, flagged misses_plume: {misses_flagged}")


if __name__ == "__main__":
    main()
