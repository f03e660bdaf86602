#!/usr/bin/env bash
# End-to-end accuracy of `gsis run` (flow → Poisson → tomography → plume figures) against the
# truth of simulated scenes and of the independent dataset: peak density, mean diameter, beam
# path lengths and column densities, measured vs true. Scenes are simulated once and cached.
# Usage: bench/tomo/pipeline_accuracy.sh [CACHE_DIR]   (default /tmp/gsis-bench)
set -euo pipefail
cd "$(dirname "$0")/../.."
CACHE=${1:-/tmp/gsis-bench}
BIN=./target/release/gsis
cargo build --release -q -p gsis-cli
mkdir -p "$CACHE"
SCENES="lab-co2-50 lab-co2-70 lab-co2-100 hot-air lab-pipe"
for s in $SCENES; do
  [ -f "$CACHE/$s/truth/truth.json" ] || "$BIN" simulate "$s" --out "$CACHE/$s" >/dev/null
done
run() { rm -rf "$CACHE/out-$1"; "$BIN" run "$2" --out "$CACHE/out-$1" --no-pictures >/dev/null 2>&1; }
for s in $SCENES; do run "$s" "$CACHE/$s"; done
run lab-pipe-independent data/lab-pipe-independent
python3 - "$CACHE" $SCENES lab-pipe-independent <<'PY'
import json, sys
cache, scenes = sys.argv[1], sys.argv[2:]
def pct(m, t): return f"{100*(m-t)/t:+.1f} %" if t else "n/a"
print("| scene | quantity | measured | true | error |")
print("| --- | --- | --- | --- | --- |")
for s in scenes:
    root = "data/lab-pipe-independent" if s == "lab-pipe-independent" else f"{cache}/{s}"
    t = json.load(open(f"{root}/truth/truth.json"))
    m = json.load(open(f"{cache}/out-{s}/summary.json"))
    f = m["frames"][0]
    rows = [("peak ρ kg/m³", f["peak_density_kg_m3"], t["peak_density_kg_m3"]),
            ("peak Δρ kg/m³", f["peak_delta_density_kg_m3"], t["peak_delta_density_kg_m3"])]
    sl = f.get("slices", [])
    if sl:
        rows.append(("mean diameter mm", sum(x["diameter_mm"] for x in sl)/len(sl), t["diameter_mm"]))
    tb = {b["name"]: b for b in t["beams"]}
    for b in f["beams"]:
        if b["name"] in tb:
            rows.append((f"{b['name']} path mm", b["path_length_mm"], tb[b["name"]]["path_length_mm"]))
            rows.append((f"{b['name']} column kg/m²", b["column_density_kg_m2"], tb[b["name"]]["column_density_kg_m2"]))
    for q, mv, tv in rows:
        print(f"| {s} | {q} | {mv:.5g} | {tv:.5g} | {pct(mv, tv)} |")
    print(f"| {s} | tomo time s | {m['timing_s'].get('tomo', float('nan')):.3f} | | |")
PY
