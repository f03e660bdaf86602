#!/usr/bin/env bash
# Interleaved A/B of two gsis binaries on one dataset: the two run one after the other, ROUNDS
# times, so that the host's drift falls on both alike. Prints medians of wall time, CPU time
# (user + sys), peak RSS (/usr/bin/time) and of the summary's total, tomo and plume stages.
# Works for streams too (pass --stream): each run starts from an empty OUT.
# Usage: bench/pipeline/ab.sh OLD_BIN NEW_BIN ROUNDS DATASET [gsis run flags...]
#   e.g. bench/pipeline/ab.sh /tmp/gsis-old target/release/gsis 7 \
#          /tmp/gsis-bench-scenes/lab-pipe-all-columns --no-pictures
#        bench/pipeline/ab.sh /tmp/gsis-old target/release/gsis 4 SEQ --stream --no-pictures
set -euo pipefail
. "$(dirname "$0")/../require.sh"
require /usr/bin/time python3
OLD=$1; NEW=$2; ROUNDS=$3; DS=$4; shift 4
OUT=$(mktemp -d); LOG=$OUT/times.txt
for _ in $(seq "$ROUNDS"); do
  for b in old new; do
    bin=$OLD; [ $b = new ] && bin=$NEW
    rm -rf "${OUT:?}/$b"
    /usr/bin/time -f "$b wall %e %M %U %S" -a -o "$LOG" "$bin" run "$DS" --out "$OUT/$b" -q "$@"
    python3 - "$OUT/$b/summary.json" "$b" >> "$LOG" <<'PY'
import json, sys
t = json.load(open(sys.argv[1]))["timing_s"]
for k in ("total", "tomo", "plume"):
    print(sys.argv[2], k, t.get(k, 0.0))
PY
  done
done
python3 - "$LOG" <<'PY'
import collections, statistics as st, sys
v = collections.defaultdict(list); rss = collections.defaultdict(list)
for line in open(sys.argv[1]):
    p = line.split()
    v[(p[0], p[1])].append(float(p[2]))
    if p[1] == "wall":
        rss[p[0]].append(int(p[3]) / 1024)
        v[(p[0], "cpu")].append(float(p[4]) + float(p[5]))
for (b, k), xs in sorted(v.items()):
    extra = f", peak RSS median {st.median(rss[b]):.0f} MiB" if k == "wall" else ""
    print(f"{b} {k}: median {st.median(xs):.3f} s, min {min(xs):.3f} s{extra}")
for k in ("wall", "cpu"):
    if v[("old", k)] and v[("new", k)]:
        print(f"{k} new / old (medians): {st.median(v[('new', k)]) / st.median(v[('old', k)]):.3f}")
PY
rm -rf "$OUT"
