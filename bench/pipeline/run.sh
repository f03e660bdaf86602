#!/usr/bin/env bash
# End-to-end accuracy and time of `gsis run` on the built-in scenes and the independent
# example: simulates each scene once (cached under $CACHE), runs the pipeline, prints measured
# against true, and times the runs with hyperfine (Debian's `hyperfine`).
# Usage: bench/pipeline/run.sh [RUNS]   (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
. bench/require.sh
require hyperfine
RUNS=${1:-5}
CACHE=${CACHE:-/tmp/gsis-bench-scenes}
cargo build --release --bin gsis -q
GSIS=$PWD/target/release/gsis
mkdir -p "$CACHE"
for scene in lab-pipe lab-co2-50 lab-co2-70 lab-co2-100 hot-air road-car; do
  [ -f "$CACHE/$scene/truth/truth.json" ] || "$GSIS" simulate "$scene" --out "$CACHE/$scene" >/dev/null
done
python3 - "$GSIS" "$CACHE" "$PWD/data/lab-pipe-independent" <<'PY'
import json, subprocess, sys, os
gsis, cache, indep = sys.argv[1:]
cases = [("lab-pipe-independent", indep)] + [(s, os.path.join(cache, s)) for s in
         ["lab-pipe", "lab-co2-50", "lab-co2-70", "lab-co2-100", "hot-air", "road-car"]]
print("| dataset | quantity | measured | true | error |\n|---|---|---:|---:|---:|")
for name, ds in cases:
    out = os.path.join(cache, name + "-out")
    subprocess.run([gsis, "run", ds, "--out", out, "--no-pictures", "-q"], check=True)
    s = json.load(open(os.path.join(out, "summary.json")))
    t = json.load(open(os.path.join(ds, "truth", "truth.json")))
    f = s["frames"][0]
    rows = [("peak density (kg/m³)", f["peak_density_kg_m3"], t["peak_density_kg_m3"])]
    sl = f["slices"]
    if sl:
        rows.append(("mean diameter (mm)", sum(x["diameter_mm"] for x in sl) / len(sl), t["diameter_mm"]))
    for b in f["beams"]:
        tb = next(x for x in t["beams"] if x["name"] == b["name"])
        rows.append((b["name"] + " path (mm)", b["path_length_mm"], tb["path_length_mm"]))
        rows.append((b["name"] + " column (kg/m²)", b["column_density_kg_m2"], tb["column_density_kg_m2"]))
    for q, m, tr in rows:
        print(f"| {name} | {q} | {m:.5g} | {tr:.5g} | {100 * (m / tr - 1):+.2f} % |")
PY
hyperfine -N --warmup 0 --runs "$RUNS" \
  "$GSIS run $PWD/data/lab-pipe-independent --out $CACHE/t1 --no-pictures -q" \
  "$GSIS run $CACHE/lab-co2-100 --out $CACHE/t2 --no-pictures -q" \
  "$GSIS run $CACHE/lab-co2-100 --out $CACHE/t3 -q"
