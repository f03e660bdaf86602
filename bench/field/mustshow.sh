#!/usr/bin/env bash
# Field conditions (issue 23) against truth: each base scene is simulated clean and with every
# family of conditions at the issue's limits (shifts up to 1.5 px, rolls up to 0.25°, exposure
# ×0.7–1.3, illumination ramps ±15 %, blur up to σ 0.7 px, a body over up to a quarter of each view,
# and all of them together; beyond the issue's list, 1 % frame noise alone and with all of them),
# then run; the figures are compared with the scene's truth and the
# reported corrections with truth/field.json.  Knocks (10 px, 1°, 25 px + 2°) and swapped frames
# must be named.  Prints one Markdown table; scenes are cached in CACHE.
# Usage: bench/field/mustshow.sh [CACHE_DIR] [SEEDS]   (default /tmp/gsis-field 1 2)
set -euo pipefail
cd "$(dirname "$0")/../.."
CACHE=${1:-/tmp/gsis-field}
SEEDS=${2:-"1 2"}
BASES=${BASES:-"lab-pipe lab-co2-70 hot-air lab-blobs"}
BIN=./target/release/gsis
mkdir -p "$CACHE"
declare -A FAM=(
  [clean]=""
  [shift-roll]="--shift-px 1.5 --roll-deg 0.25"
  [exposure]="--gain-range 0.7,1.3"
  [ramp]="--illumination-ramp 0.15"
  [blur]="--blur-px 0.7"
  [body]="--occluder-frac 0.25"
  [all]="--shift-px 1.5 --roll-deg 0.25 --gain-range 0.7,1.3 --illumination-ramp 0.15 --blur-px 0.7 --occluder-frac 0.25"
  [all-noise]="--shift-px 1.5 --roll-deg 0.25 --gain-range 0.7,1.3 --illumination-ramp 0.15 --blur-px 0.7 --occluder-frac 0.25 --frame-noise 0.01"
  [noise]="--frame-noise 0.01"
  [knock25]="--knock cam2"
  [swap]="--swap cam1,cam4"
)
cat > "$CACHE/knock10.toml" <<'T'
[field.cam3]
motion_px = [10.0, 0.0]
T
cat > "$CACHE/knock1deg.toml" <<'T'
[field.cam3]
roll_deg = 1.0
T
FAM[knock10]="--field $CACHE/knock10.toml"
FAM[knock1deg]="--field $CACHE/knock1deg.toml"
ORDER=${FAMILIES:-"clean shift-roll exposure ramp blur body all noise all-noise knock10 knock1deg knock25 swap"}
for base in $BASES; do
  for seed in $SEEDS; do
    for fam in $ORDER; do
      ds="$CACHE/$(basename "$base" .toml)-$fam-$seed"
      if [ ! -f "$ds/truth/truth.json" ]; then
        # shellcheck disable=SC2086
        "$BIN" simulate "$base" --out "$ds" --seed "$seed" --field-seed "$((seed * 7 + 3))" ${FAM[$fam]} --force >/dev/null 2>&1
      fi
      if [ ! -f "$ds-out/summary.json" ]; then
        "$BIN" run "$ds" --out "$ds-out" --no-pictures >/dev/null 2>"$ds-out.log" || true
      fi
    done
  done
done
python3 bench/field/compare.py "$CACHE" "$(for b in $BASES; do basename "$b" .toml; done | xargs)" "$SEEDS" "$ORDER"
