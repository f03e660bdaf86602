#!/usr/bin/env bash
# Issue 8: the loopback acquisition figures (six sim nodes, 100 frames at 50 Hz) and, in the
# same run, the machine's own floor for the trigger spread (six bare FIFO threads waiting for
# the same instants: crates/gsis-acquire/examples/wake_floor.rs), alternated RUNS times.
# Usage: bench/acquire/run.sh [RUNS]   (from anywhere)
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${1:-3}
cargo build --release -q -p gsis-acquire --example wake_floor
cargo test --release -q -p gsis-acquire --test acquire --no-run 2>/dev/null
for i in $(seq "$RUNS"); do
  echo "run $i, load average $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 cargo test --release -q -p gsis-acquire --test acquire -- --nocapture six_sim_nodes_hundred_frames_into_a_dataset_gsis_runs 2>&1 \
    | grep -E "frames x|own lateness" || true
  target/release/examples/wake_floor 100 20
done
