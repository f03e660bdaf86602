#!/usr/bin/env bash
# Side-by-side benchmark of gsis's Poisson stage against a scipy DCT solver of the same discrete
# problem on the same 640x480 field, one core each. Usage: bench/poisson/run.sh [reps]
set -euo pipefail
cd "$(dirname "$0")/../.."
REPS="${1:-50}"
VENV=bench/poisson/.venv
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet numpy scipy
fi
# gsis: criterion medians (one-thread rayon pool inside the benchmark).
cargo bench -p gsis --bench poisson -- --warm-up-time 1 --measurement-time 5 1core >/dev/null
PEER_JSON=$("$VENV/bin/python" bench/poisson/peer.py "$REPS")
"$VENV/bin/python" - "$PEER_JSON" <<'PY'
import json, sys, pathlib
peer = json.loads(sys.argv[1])
root = pathlib.Path("target/criterion")
def med_ms(name):
    est = json.loads((root / name / "new" / "estimates.json").read_text())
    return est["median"]["point_estimate"] / 1e6
rows = [
    ("fast solve, Neumann (DCT-II both axes)", med_ms("poisson_fast_neumann_640x480_1core"), peer["solve_ms"]),
    ("line_integral (divergence + solve + zero level)", med_ms("poisson_line_integral_640x480_1core"), peer["line_integral_ms"]),
    ("fast solve, Dirichlet rows (DST-I x DCT-II)", med_ms("poisson_fast_dirichlet_rows_640x480_1core"), None),
]
print(f"scipy {peer['scipy_version']}, numpy {peer['numpy_version']}; 640x480, one core, medians")
print(f"{'case':52s} {'gsis ms':>9s} {'scipy ms':>9s} {'scipy/gsis':>10s}")
for name, g, p in rows:
    ps = f"{p:9.2f}" if p is not None else f"{'-':>9s}"
    rs = f"{p / g:10.2f}" if p is not None else f"{'-':>10s}"
    print(f"{name:52s} {g:9.2f} {ps} {rs}")
print(f"scipy peer peak-normalised RMS vs analytic rho*: {peer['peak_normalised_rms']:.2e}")
PY
