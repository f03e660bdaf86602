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
def min_ms(name):
    s = json.loads((root / name / "new" / "sample.json").read_text())
    return min(t / i for t, i in zip(s["times"], s["iters"])) / 1e6
N = "poisson_fast_neumann_640x480_1core"
L = "poisson_line_integral_640x480_1core"
D = "poisson_fast_dirichlet_rows_640x480_1core"
S = "poisson_spectral32_neumann_640x480_1core"
rows = [
    ("fast solve, Neumann (DCT-II both axes), median", med_ms(N), peer["solve_ms"]),
    ("fast solve, Neumann (DCT-II both axes), min", min_ms(N), peer["solve_min_ms"]),
    ("line_integral (div + solve + zero level), median", med_ms(L), peer["line_integral_ms"]),
    ("line_integral (div + solve + zero level), min", min_ms(L), peer["line_integral_min_ms"]),
    ("fast solve, Dirichlet rows (DST-I x DCT-II), median", med_ms(D), None),
    ("fast solve, Dirichlet rows (DST-I x DCT-II), min", min_ms(D), None),
    ("f32 spectral Neumann (refine preconditioner), median", med_ms(S), None),
    ("f32 spectral Neumann (refine preconditioner), min", min_ms(S), None),
]
print(f"scipy {peer['scipy_version']}, numpy {peer['numpy_version']}; 640x480, one core")
print(f"{'case':54s} {'gsis ms':>9s} {'scipy ms':>9s} {'scipy/gsis':>10s}")
for name, g, p in rows:
    ps = f"{p:9.2f}" if p is not None else f"{'-':>9s}"
    rs = f"{p / g:10.2f}" if p is not None else f"{'-':>10s}"
    print(f"{name:54s} {g:9.2f} {ps} {rs}")
print(f"scipy peer peak-normalised RMS vs analytic rho*: {peer['peak_normalised_rms']:.2e}")
PY
