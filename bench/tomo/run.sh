#!/usr/bin/env bash
# Side-by-side benchmark of `gsis tomo` against scikit-image and ASTRA (CPU) on the same exact
# six-view sinograms (issue 5). Usage: bench/tomo/run.sh [--sizes 160,320,640] [--repeats 3]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${GSIS_BENCH_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q numpy scipy scikit-image astra-toolbox
fi
(cd "$root" && cargo build --release -q -p gsis-cli)
"$venv/bin/python" "$here/compare.py" --gsis "$root/target/release/gsis" "$@"
