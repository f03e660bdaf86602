#!/usr/bin/env bash
# Displacement benchmark: gsis (Farneback default, Farneback at OpenCV's parameters, DIC)
# against OpenCV calcOpticalFlowFarneback and OpenPIV windef on the same random-dot pairs,
# in one run. Usage: bench/flow/run.sh [REPS]   (from anywhere; creates bench/flow/.venv)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
reps="${1:-5}"
if [ ! -x "$here/.venv/bin/python" ]; then
  python3 -m venv "$here/.venv"
  "$here/.venv/bin/pip" install -q --upgrade pip
  "$here/.venv/bin/pip" install -q numpy opencv-python-headless openpiv
fi
(cd "$root" && cargo build -q --release -p gsis-bench --bin flow_pairs)
bin="$root/target/release/flow_pairs"
pairs="$here/pairs"
rm -rf "$pairs" && mkdir -p "$pairs"
"$bin" write "$pairs" >/dev/null
"$here/.venv/bin/python" "$here/bench.py" "$bin" "$pairs" "$reps"
