#!/usr/bin/env bash
# CI: the Python package built from source in a fresh venv, its pytest suite (against the CLI
# built here) and the example notebook. Needs python3 (>= 3.10) with venv and pip; PyPI gives
# numpy, pytest, scipy (the suite writes .mat files with it), maturin and the notebook's set.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
cargo build --release -p gsis-cli
venv="$root/target/ci-venv"
rm -rf "$venv"
python3 -m venv "$venv"
py="$venv/bin/python"
"$py" -m pip install --quiet --upgrade pip
"$py" -m pip install --quiet numpy pytest scipy maturin nbconvert nbclient ipykernel matplotlib pyvista
# The README's install command; maturin builds into the workspace's target/, so the library
# compiled for the tests above is reused instead of built a second time.
CARGO_TARGET_DIR="$root/target" "$py" -m pip install --quiet ./crates/gsis-py
# From outside the source tree, so `import gsis` is the installed package.
cd "$root/target"
set +e
GSIS_BIN="$root/target/release/gsis" "$py" -m pytest -q "$root/crates/gsis-py/tests"
rc=$?
set -e
# Exit 5 is pytest's "no test collected": a failure here.
if [ "$rc" -ne 0 ]; then
    echo "python.sh: pytest exited $rc" >&2
    exit 1
fi
GSIS_BIN="$root/target/release/gsis" "$venv/bin/jupyter" nbconvert --to notebook --execute \
    --ExecutePreprocessor.timeout=900 --output-dir "$root/target/nb-out" \
    "$root/examples/python/quickstart.ipynb"
