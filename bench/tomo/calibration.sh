#!/usr/bin/env bash
# Calibration of the 95 % intervals (docs/dataset.md section 8) on round plumes under field
# conditions: each base scene is simulated clean and with shifts + rolls, exposure and blur at
# issue 23's limits, run with `--intervals`, and every beam's path-length and column interval is
# scored against truth (`calibration.py`: coverage, z = error / (half-width / 1.96), the widths
# and the flags). Scenes are cached in CACHE.
# Usage: bench/tomo/calibration.sh [CACHE_DIR] [SEEDS]   (default /tmp/gsis-cal "1 2 3")
set -euo pipefail
cd "$(dirname "$0")/../.."
CACHE=${1:-/tmp/gsis-cal}
SEEDS=${2:-"1 2 3"}
BASES=${BASES:-"lab-pipe data/scenes/pipe-offcentre.toml hot-air"}
BIN=./target/release/gsis
mkdir -p "$CACHE"
declare -A FAM=(
  [clean]=""
  [shift-roll]="--shift-px 1.5 --roll-deg 0.25"
  [exposure]="--gain-range 0.7,1.3"
  [blur]="--blur-px 0.7"
)
for base in $BASES; do
  for seed in $SEEDS; do
    for fam in clean shift-roll exposure blur; do
      ds="$CACHE/$(basename "$base" .toml)-$fam-$seed"
      if [ ! -f "$ds/truth/truth.json" ]; then
        # shellcheck disable=SC2086
        "$BIN" simulate "$base" --out "$ds" --seed "$seed" --field-seed "$((seed * 7 + 3))" ${FAM[$fam]} --force -q >/dev/null 2>&1
      fi
      [ -f "$ds-out/summary.json" ] || "$BIN" run "$ds" --out "$ds-out" --no-pictures --intervals -q >/dev/null 2>&1 || true
    done
  done
done
python3 bench/tomo/calibration.py "$CACHE"
