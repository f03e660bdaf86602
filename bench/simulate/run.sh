#!/usr/bin/env bash
# Times `gsis simulate` on every built-in scene (median of 3 runs) and checks the lab-pipe
# truth against the independent dataset data/lab-pipe-independent (same contract, other code)
# with numpy. Usage: bench/simulate/run.sh   (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
. bench/require.sh
require /usr/bin/time
cargo build --release -q -p gsis-cli
GSIS=target/release/gsis
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
python3 -m venv "$TMP/venv" && "$TMP/venv/bin/pip" install -q numpy
printf "%-12s %8s %8s\n" scene "real_s" "user_s"
for s in lab-pipe lab-co2-100 hot-air lab-blobs road-car; do
  ts=()
  for i in 1 2 3; do
    rm -rf "$TMP/$s"
    /usr/bin/time -f "%e %U" -o "$TMP/t" "$GSIS" simulate "$s" --out "$TMP/$s" >/dev/null
    ts+=("$(cat "$TMP/t")")
  done
  printf "%s\n" "${ts[@]}" | sort -n | sed -n 2p | awk -v s="$s" '{printf "%-12s %8.2f %8.2f\n", s, $1, $2}'
done
"$TMP/venv/bin/python" - "$TMP/lab-pipe" <<'PY'
import json, sys, numpy as np
me, ex = sys.argv[1] + "/truth/", "data/lab-pipe-independent/truth/"
a, b = json.load(open(me + "truth.json")), json.load(open(ex + "truth.json"))
print("\nlab-pipe truth: gsis vs independent (ratio)")
for k in ["peak_delta_density_kg_m3", "diameter_mm"]:
    print(f"  {k:28s} {a[k]:.6g} {b[k]:.6g} ({a[k]/b[k]:.5f})")
for k in ["path_length_mm", "column_density_kg_m2", "equivalent_path_length_mm"]:
    x, y = a["beams"][0][k], b["beams"][0][k]
    print(f"  beam {k:23s} {x:.6g} {y:.6g} ({x/y:.5f})")
for f in ["line_integral", "displacement_ray", "displacement"]:
    x, y = np.load(me + "frame_0001/cam0/" + f + ".npy"), np.load(ex + "frame_0001/cam0/" + f + ".npy")
    core = np.abs(y) > 0.05 * np.abs(y).max()
    print(f"  {f:20s} max |gsis| {np.abs(x).max():.4g} indep {np.abs(y).max():.4g}; "
          f"median |diff| where indep > 5 % of peak: {np.median(np.abs(x - y)[core]):.3g}")
PY
