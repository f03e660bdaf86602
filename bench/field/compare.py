"""Table of bench/field/mustshow.sh: figures against truth, corrections against field.json."""
import json
import math
import sys
from pathlib import Path

cache, bases, seeds, fams = Path(sys.argv[1]), sys.argv[2].split(), sys.argv[3].split(), sys.argv[4].split()
EXPECT = {"knock10": ("camera_moved", ["cam3"]), "knock1deg": ("camera_moved", ["cam3"]),
          "knock25": ("camera_moved", ["cam2"]), "swap": ("frames_swapped", ["cam1", "cam4"])}


def figures(s, t):
    f = s["frames"][0]
    sl = f.get("slices", [])
    dia = sum(x["diameter_mm"] for x in sl) / len(sl) if sl else float("nan")
    tb = {b["name"]: b for b in t["beams"]}
    paths = [(b["path_length_mm"], tb[b["name"]]["path_length_mm"]) for b in f["beams"] if b["name"] in tb]
    path_err = max((abs(m / tv - 1) for m, tv in paths if tv > 0), default=float("nan"))
    peak = f.get("peak_delta_density_kg_m3")
    peak_err = peak / t["peak_delta_density_kg_m3"] - 1 if peak is not None else float("nan")
    return (peak_err, dia / t["diameter_mm"] - 1, path_err)


W, H = 640, 480


def sums(u0, u1, v0, v1):
    """Pixel count and the sums of u and v over integer u0 <= u < u1, v0 <= v < v1."""
    nu, nv = max(u1 - u0, 0), max(v1 - v0, 0)
    return nu * nv, nv * (u0 + u1 - 1) * nu / 2, nu * (v0 + v1 - 1) * nv / 2


def background_gain(a, w, h):
    """Section 8's gain of a camera whose frame is `gain * L(u, v) * reference`: the frame's mean
    brightness over the reference's over the background, i.e. `gain` times the mean of the
    illumination L (linear across the image, as `simulate::field` writes it) over the pixels no
    body covers (the reference's texture taken as uniform on average)."""
    g = a.get("gain", 1.0)
    il = a.get("illumination")
    if not il:
        return g
    n, su, sv = sums(0, w, 0, h)
    rect = a.get("occluder_rect")
    if rect is None and a.get("occluded"):
        rect = [0.0, a["occluded"][0], a["occluded"][1], 1.0]
    if rect:
        ceil = lambda x: int(-(-x // 1))
        m, mu, mv = sums(ceil(rect[0] * w), ceil(rect[2] * w), ceil(rect[1] * h), ceil(rect[3] * h))
        n, su, sv = n - m, su - mu, sv - mv
    s, c = math.sin(math.radians(il["angle_deg"])), math.cos(math.radians(il["angle_deg"]))
    corners = [x * c + y * s for x in (0, w - 1) for y in (0, h - 1)]
    lo, hi = min(corners), max(corners)
    mean_p = (su * c + sv * s) / n
    return g * (il["from"] + (il["to"] - il["from"]) * (mean_p - lo) / (hi - lo))


def corrections(s, field):
    worst = [0.0, 0.0, 0.0]
    if not field:
        return worst
    cams = {c["camera"]: c for c in s["frames"][0].get("cameras", [])}
    for name, a in field["applied"].items():
        c = cams.get(name)
        if c is None or not c.get("used", True):
            continue
        for i in range(2):
            worst[0] = max(worst[0], abs(c["motion_px"][i] - a.get("motion_px", [0, 0])[i]))
        worst[1] = max(worst[1], abs(c["roll_deg"] - a.get("roll_deg", 0.0)))
        worst[2] = max(worst[2], abs(c["gain"] / background_gain(a, W, H) - 1))
    return worst


print("| scene | seed | conditions | peak | diameter | worst path | vs clean: peak, dia, path | motion px | roll ° | gain | warnings |")
print("| --- | --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | --- |")
clean = {}
fails = []
for base in bases:
    for seed in seeds:
        for fam in fams:
            ds = cache / f"{base}-{fam}-{seed}"
            out = Path(f"{ds}-out") / "summary.json"
            if not out.exists():
                print(f"| {base} | {seed} | {fam} | run failed: {Path(f'{ds}-out.log').read_text()[-200:]!r} |")
                fails.append((base, seed, fam, "run failed"))
                continue
            s, t = json.loads(out.read_text()), json.loads((ds / "truth/truth.json").read_text())
            fj = ds / "truth/field.json"
            field = json.loads(fj.read_text()) if fj.exists() else None
            peak, dia, path = figures(s, t)
            if fam == "clean":
                clean[(base, seed)] = (peak, dia, path)
            c0 = clean.get((base, seed), (float("nan"),) * 3)
            rel = f"{100*(peak-c0[0]):+.2f}, {100*(dia-c0[1]):+.2f}, {100*(path-c0[2]):+.2f}"
            mo, ro, ga = corrections(s, field)
            warns = sorted({(w["code"], w.get("camera") or "") for w in s.get("warnings", [])})
            wtext = ", ".join(f"{c}:{cam}" for c, cam in warns) or "none"
            print(f"| {base} | {seed} | {fam} | {100*peak:+.2f} % | {100*dia:+.2f} % | {100*path:.2f} % | {rel} "
                  f"| {mo:.3f} | {ro:.4f} | {100*ga:.2f} % | {wtext} |")
            if fam in EXPECT:
                code, cams = EXPECT[fam]
                named = {cam for c, cam in warns if c == code}
                excluded = {cam for c, cam in warns if c == "camera_excluded"}
                if not set(cams) <= named or not set(cams) <= excluded:
                    fails.append((base, seed, fam, f"{code} for {cams} not named"))
            else:
                if warns:
                    fails.append((base, seed, fam, f"warnings {wtext}"))
                if not (abs(path) <= 0.02 and abs(dia) <= 0.015 and abs(peak) <= 0.06):
                    fails.append((base, seed, fam, f"figures peak {100*peak:+.2f} dia {100*dia:+.2f} path {100*path:.2f}"))
                if mo > 0.05 or ro > 0.01 or ga > 0.01:
                    fails.append((base, seed, fam, f"corrections {mo:.3f} px {ro:.4f} deg {100*ga:.2f} %"))
print()
print(f"{len(fails)} outside the issue's bounds" + ("" if not fails else ":"))
for f in fails:
    print("-", *f)
