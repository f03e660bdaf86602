#!/usr/bin/env bash
# Issue 7: one lab-pipe frame end to end, a 100-frame sequence streamed, and the same chain
# built from the peers (bench/pipeline/peer_chain.py: OpenCV Farneback + scikit-image
# alignment + SciPy DCT Poisson + scikit-image SART), all in one run on this machine.
# Medians of RUNS runs (hyperfine), peak memory from /usr/bin/time -v, per-stage seconds from
# summary.json. Usage: bench/pipeline/realtime.sh [RUNS] [FRAMES]   (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
. bench/require.sh
require hyperfine /usr/bin/time
RUNS=${1:-5}
FRAMES=${2:-100}
CACHE=${CACHE:-/tmp/gsis-bench-scenes}
VENV=bench/pipeline/.venv
[ -x "$VENV/bin/python" ] || { python3 -m venv "$VENV" && "$VENV/bin/pip" install -q numpy scipy scikit-image opencv-python-headless; }
cargo build --release -p gsis-cli -p gsis-bench --bin gsis --bin flow_floor -q
GSIS=$PWD/target/release/gsis
mkdir -p "$CACHE"
DS=$CACHE/lab-pipe
[ -f "$DS/truth/truth.json" ] || "$GSIS" simulate lab-pipe --out "$DS" >/dev/null
# The same scene with the default volume: every column of the images (no z_range_mm).
ALL=$CACHE/lab-pipe-all-columns
if [ ! -d "$ALL" ]; then
  mkdir -p "$ALL"
  for d in "$DS"/*/; do ln -s "$d" "$ALL/$(basename "$d")"; done
  grep -v '^z_range_mm' "$DS/rig.toml" > "$ALL/rig.toml"
fi
# A sequence: the frame repeated (hard links), the references and calibration shared.
SEQ=$CACHE/lab-pipe-seq$FRAMES
if [ ! -d "$SEQ" ]; then
  mkdir -p "$SEQ"; cp "$DS/rig.toml" "$SEQ/"; ln -s "$DS/calibration" "$SEQ/calibration"
  for c in "$DS"/cam*; do
    n=$(basename "$c"); mkdir -p "$SEQ/$n"; ln "$c/reference.png" "$SEQ/$n/"
    for i in $(seq -f %04g 1 "$FRAMES"); do ln "$c/frame_0001.png" "$SEQ/$n/frame_$i.png"; done
  done
fi
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)   RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-all}"
# The host's speed drifts from day to day (a shared VM): one fixed single-core workload, timed
# here, says how this run's absolute times compare with another day's (2026-12-16: 4.55 s).
python3 -c "import time; t = time.perf_counter(); sum(range(10**8)); print(f'host reference: python3 sum(range(10**8)) {time.perf_counter() - t:.2f} s')"
echo
echo "## one frame, peak memory and stages"
for v in "lab-pipe:$DS:" "lab-pipe --no-pictures:$DS:--no-pictures" "every column --no-pictures:$ALL:--no-pictures"; do
  IFS=: read -r label ds flags <<<"$v"
  rm -rf "$CACHE/rt-out"
  /usr/bin/time -v "$GSIS" run "$ds" --out "$CACHE/rt-out" -q $flags 2> "$CACHE/rt-time.txt"
  rss=$(awk -F': ' '/Maximum resident/ {printf "%.0f", $2/1024}' "$CACHE/rt-time.txt")
  python3 - "$CACHE/rt-out/summary.json" "$label" "$rss" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); t = s["timing_s"]; f = s["frames"][0]
g = s["grid"]
stages = ", ".join(f"{k} {v:.3f}" for k, v in t.items() if k != "total")
paths = ", ".join(f"{b['path_length_mm']:.3f}" for b in f["beams"])
print(f"- {sys.argv[2]}: grid {g['n']}²×{g['nz']}, total {t['total']:.3f} s, peak RSS {sys.argv[3]} MiB;"
      f" stages (s, summed over cameras): {stages}; beams {paths} mm")
PY
done
cp "$CACHE/rt-out/summary.json" "$CACHE/rt-summary-all.json"
rm -rf "$CACHE/rt-out"; "$GSIS" run "$DS" --out "$CACHE/rt-out" -q --no-pictures
cp "$CACHE/rt-out/summary.json" "$CACHE/rt-summary.json"
echo
echo "## one frame, wall time (hyperfine, $RUNS runs), against the peer chain"
hyperfine -N --warmup 1 --runs "$RUNS" --export-json "$CACHE/rt-hyperfine.json" \
  -n "gsis run (pictures)" "$GSIS run $DS --out $CACHE/rt-a -q" \
  -n "gsis run --no-pictures" "$GSIS run $DS --out $CACHE/rt-b -q --no-pictures" \
  -n "gsis run every column --no-pictures" "$GSIS run $ALL --out $CACHE/rt-c -q --no-pictures" \
  -n "peer chain" "$VENV/bin/python bench/pipeline/peer_chain.py $DS $CACHE/rt-summary.json" \
  -n "peer chain every column" "$VENV/bin/python bench/pipeline/peer_chain.py $ALL $CACHE/rt-summary-all.json" \
  2>&1 | grep -E "^Benchmark|Time \(mean|Range"
python3 - "$CACHE/rt-hyperfine.json" <<'PY'
import json, sys
r = {x["command"]: x for x in json.load(open(sys.argv[1]))["results"]}
med = {k: v["median"] for k, v in r.items()}
print("\n| command | median s | min s |\n|---|---:|---:|")
for k, v in r.items():
    print(f"| {k} | {v['median']:.3f} | {v['min']:.3f} |")
print(f"\npeer chain / gsis run (pictures): {med['peer chain'] / med['gsis run (pictures)']:.1f}x;"
      f" / --no-pictures: {med['peer chain'] / med['gsis run --no-pictures']:.1f}x;"
      f" every column: {med['peer chain every column'] / med['gsis run every column --no-pictures']:.1f}x")
print(f"100x the peer chain: {med['peer chain'] * 10:.1f} ms a lab-pipe frame (6 pairs), two cores")
PY
echo "peer chain output (stages, figures):"
"$VENV/bin/python" bench/pipeline/peer_chain.py "$DS" "$CACHE/rt-summary.json"
echo
echo "## the floor under point 3 (100x the peer chain), one thread"
# What any Farneback chain must do for one frame, timed alone: 100x the peer chain leaves
# (peer median)/100 for all of it, on two cores (printed with the ratios above).
RAYON_NUM_THREADS=1 target/release/flow_floor "$DS" 11
echo
echo "## $FRAMES-frame sequence, --stream --no-pictures"
rm -rf "$CACHE/rt-seq"
/usr/bin/time -v "$GSIS" run "$SEQ" --out "$CACHE/rt-seq" --stream --no-pictures 2> "$CACHE/rt-seq-time.txt" | tail -1
awk -F': ' '/Maximum resident/ {printf "peak RSS %.0f MiB\n", $2/1024} /Elapsed/ {print "wall " $2}' "$CACHE/rt-seq-time.txt"
