"""Overhead of the Python path against the CLI on one frame (issue 25), interleaved: pairs of
`gsis run DS --out X --no-pictures --quiet` and `python -c 'import gsis; gsis.run(DS, X,
pictures=False)'`, the order inside each pair alternating, each into a fresh folder; wall and
user+system CPU of each child process, and the seconds of the gsis.run call inside its
interpreter. Usage: python overhead.py [PAIRS] (default 4), with the
CLI at target/release/gsis and the package importable by this interpreter."""

import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

root = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
ds = os.path.join(root, "data", "lab-pipe-independent")
gsis_bin = os.path.join(root, "target", "release", "gsis")
pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 4
tmp = tempfile.mkdtemp()
cmds = {
    "cli": [gsis_bin, "run", ds, "--out", os.path.join(tmp, "out"), "--no-pictures", "--quiet"],
    # The child prints the seconds of the gsis.run call itself: the cost of the call in an
    # interpreter that is already running (a notebook), without its start and imports.
    "python": [sys.executable, "-c", "import time, gsis; t = time.perf_counter(); "
               f"gsis.run({ds!r}, {os.path.join(tmp, 'out')!r}, pictures=False); "
               "print(time.perf_counter() - t)"],
}


def once(name):
    shutil.rmtree(os.path.join(tmp, "out"), ignore_errors=True)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmds[name], check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    call = float(p.stdout.strip()) if name == "python" else wall
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), call


try:
    once("cli")  # warm-up: page cache
    res = {"cli": [], "python": []}
    for i in range(pairs):
        for name in (["cli", "python"] if i % 2 == 0 else ["python", "cli"]):
            res[name].append(once(name))
    for name, v in res.items():
        w, c = [x[0] for x in v], [x[1] for x in v]
        print(f"{name:7s} wall {statistics.mean(w):.3f} ± {statistics.stdev(w):.3f} s  cpu {statistics.mean(c):.3f} s  walls {' '.join(f'{x:.3f}' for x in w)}")
    ratios = [p[0] / c[0] for p, c in zip(res["python"], res["cli"])]
    cpu = statistics.mean(x[1] for x in res["python"]) / statistics.mean(x[1] for x in res["cli"])
    print(f"python/cli wall per pair: median {statistics.median(ratios):.4f} ({' '.join(f'{r:.3f}' for r in ratios)}); cpu {cpu:.4f}")
    calls = [p[2] for p in res["python"]]
    cr = [p[2] / c[0] for p, c in zip(res["python"], res["cli"])]
    print(f"gsis.run call alone {statistics.mean(calls):.3f} ± {statistics.stdev(calls):.3f} s; "
          f"call/cli wall per pair: median {statistics.median(cr):.4f} ({' '.join(f'{r:.3f}' for r in cr)})")
finally:
    shutil.rmtree(tmp, ignore_errors=True)
