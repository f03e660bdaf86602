#!/usr/bin/env bash
# Overhead of the Python path against the CLI on one frame (issue 25): `gsis run` and
# `gsis.run` on data/lab-pipe-independent (6 cameras, 640x480, one frame), no pictures, both
# into a fresh folder each run. Needs the CLI built (target/release/gsis), the package
# installed in PY's environment and hyperfine.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY="${PY:-python3}"
ds=data/lab-pipe-independent
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
hyperfine --warmup 1 --runs "${RUNS:-5}" --export-json "${JSON:-$tmp/overhead.json}" \
    --prepare "rm -rf $tmp/cli $tmp/py" \
    -n cli "target/release/gsis run $ds --out $tmp/cli --no-pictures --quiet" \
    -n python "$PY -c 'import gsis; gsis.run(\"$ds\", \"$tmp/py\", pictures=False)'"
