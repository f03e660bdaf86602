#!/usr/bin/env bash
# Throughput of `gsis batch` against the same datasets run one after another with `gsis run`,
# interleaved REPS times: a campaign of N copies of data/lab-pipe-independent (6 cameras,
# 640×480, one frame). Prints CPU (user + sys) and wall seconds of each, and their ratios.
# Usage: bench/campaign/throughput.sh [N=6] [REPS=3]
set -euo pipefail
cd "$(dirname "$0")/../.."
n="${1:-6}"; reps="${2:-3}"
cargo build --release -q -p gsis-cli
g="$(pwd)/target/release/gsis"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
for i in $(seq 1 "$n"); do
  mkdir -p "$work/camp/p$i"
  cp -al data/lab-pipe-independent/cam* "$work/camp/p$i/"
  cp data/lab-pipe-independent/rig.toml "$work/camp/p$i/"
done
for r in $(seq 1 "$reps"); do
  rm -rf "$work/outb" "$work/seq"
  b=$( { /usr/bin/time -f "%U %S %e" "$g" batch "$work/camp" --out "$work/outb" -q; } 2>&1 | tail -1)
  s=$( { /usr/bin/time -f "%U %S %e" bash -c "for i in \$(seq 1 $n); do '$g' run '$work/camp/p'\$i --out '$work/seq/p'\$i --no-pictures -q; done"; } 2>&1 | tail -1)
  echo "$b $s" | awk -v n="$n" '{cb=$1+$2; cs=$4+$5; printf "batch cpu %.2f s wall %.2f s | one by one cpu %.2f s wall %.2f s | cpu ratio %.3f wall ratio %.3f | %.2f CPU-s a pass\n", cb, $3, cs, $6, cb/cs, $3/$6, cb/n}'
done
du -sh "$work/outb/runs/p1" "$work/camp/p1" | awk '{print "size: " $2 " " $1}'
