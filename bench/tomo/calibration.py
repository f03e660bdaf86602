"""Scores the intervals of `calibration.sh`'s runs against truth: per beam and figure the error,
the interval's width and whether it holds the truth; then per scene and figure the coverage,
the RMS of z = error / (half-width / 1.96) (1 for a calibrated Gaussian interval, below 1 for
one too wide, above for one too narrow), the median width and the share of runs that raised a
warning."""
import glob, json, os, re, statistics, sys
from collections import defaultdict

cache = sys.argv[1]
by = defaultdict(list)  # (scene, figure) -> [(err, width, inside, z)]
warned = defaultdict(lambda: [0, 0])
for out in sorted(glob.glob(f"{cache}/*-out/summary.json")):
    ds = out[: -len("-out/summary.json")]
    scene = re.sub(r"-(clean|shift-roll|exposure|blur)-\d+$", "", os.path.basename(ds))
    t = json.load(open(f"{ds}/truth/truth.json"))
    s = json.load(open(out))
    truth = {b["name"]: b for b in t["beams"]}
    warned[scene][0] += 1
    warned[scene][1] += any(w["code"] == "low_confidence" for w in s.get("warnings", []))
    for b in s["frames"][0]["beams"]:
        tb = truth.get(b["name"])
        if not tb or tb["path_length_mm"] <= 0:
            continue
        for fig, key, ck in [("path", "path_length_mm", "path_length_ci95_mm"),
                             ("column", "column_density_kg_m2", "column_density_ci95_kg_m2")]:
            ci = b.get(ck)
            if ci is None:
                continue
            v, tv = b[key], tb[key]
            sd = (ci[1] - ci[0]) / 2 / 1.96
            by[(scene, fig)].append(((v - tv) / abs(tv), (ci[1] - ci[0]) / abs(v), ci[0] <= tv <= ci[1],
                                     (v - tv) / sd if sd > 0 else float("inf")))
print("| scene | figure | beams | truth in interval | RMS z | mean error | median width | runs warned low_confidence |")
print("|---|---|---:|---:|---:|---:|---:|---:|")
tot = [0, 0]
for (scene, fig), r in sorted(by.items()):
    n, inside = len(r), sum(x[2] for x in r)
    tot[0] += inside
    tot[1] += n
    rz = (sum(x[3] ** 2 for x in r) / n) ** 0.5
    print(f"| {scene} | {fig} | {n} | {inside}/{n} | {rz:.2f} | {100 * statistics.mean(x[0] for x in r):+.2f} % "
          f"| {100 * statistics.median(x[1] for x in r):.1f} % | {warned[scene][1]}/{warned[scene][0]} |")
print(f"\nAll together: {tot[0]}/{tot[1]} = {100 * tot[0] / max(tot[1], 1):.0f} % of the intervals hold the truth.")
