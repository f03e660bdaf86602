#!/usr/bin/env bash
# Side-by-side benchmark of `gsis tomo` against scikit-image and ASTRA (CPU) on the same exact
# six-view sinograms (issue 5), then the speed of the default method alone: one N = 320 slice per
# phantom on one thread, and the 240² × 640-slice volume through reconstruct_batch on 1 and 2
# threads (medians of 5). Usage: bench/tomo/run.sh [--sizes 160,320,640] [--repeats 3]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${GSIS_BENCH_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q numpy scipy scikit-image astra-toolbox
fi
(cd "$root" && cargo build --release -q -p gsis-cli && cargo build --release -q -p gsis-bench --bin tomo_speed)
uptime
"$venv/bin/python" "$here/compare.py" --gsis "$root/target/release/gsis" "$@"
speed="$root/target/release/tomo_speed"
uptime
RAYON_NUM_THREADS=1 "$speed" slice 320 21
for t in 1 2; do
  RAYON_NUM_THREADS=$t "$speed" volume 640 5
done
uptime
