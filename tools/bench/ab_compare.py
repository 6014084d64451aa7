"""Before/after, side by side: alternate the same SIL runs between two source
trees (each built in place: python setup.py build_ext --inplace), each run in
a fresh interpreter, so machine load hits both alike.

    python tools/bench/ab_compare.py --base /tmp/old-checkout [--new .] [--runs 5]

Prints per case (hexagon realistic + SPP link, hexagon paper + SPP link, the
end-to-end ``pytwip sil --traj hexagon --no-plot``) the best and median wall
real-time factor and the best CPU-time one.

The two figures of ``pytwip bench`` that the targets are stated in (single
hexagon RTF, batch_rtf at N = 1000), old against new: tools/bench/ab_bench.py.
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CODE = r'''
import json, sys, time
from hil_sim.runner import run_sil
c0, w0 = time.process_time(), time.perf_counter()
r = run_sil(sys.argv[1], profile=sys.argv[2], link="spp")
print(json.dumps({"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0,
                  "sim": r.summary["simulated_s"]}))
'''
CASES = (("hexagon", "realistic"), ("hexagon", "paper"))


def one(root, traj, profile):
    env = dict(os.environ, PYTHONPATH=str(root))
    p = subprocess.run([sys.executable, "-c", CODE, traj, profile], cwd=root, env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def e2e(root):
    env = dict(os.environ, PYTHONPATH=str(root))
    with tempfile.TemporaryDirectory() as d:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        w0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pytwip.cli", "sil", "--traj", "hexagon", "--no-plot",
                        "--out", d], cwd=root, env=env, capture_output=True, check=True)
        w = time.perf_counter() - w0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return w, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", required=True)
    ap.add_argument("--new", default=str(Path(__file__).resolve().parents[2]))
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    trees = {"before": Path(a.base).resolve(), "after": Path(a.new).resolve()}
    res = {(n, c): [] for n in trees for c in CASES + (("e2e", ""),)}
    for _ in range(a.runs):
        for case in CASES:
            for name, root in trees.items():
                res[(name, case)].append(one(root, *case))
        for name, root in trees.items():
            res[(name, ("e2e", ""))].append(e2e(root))
    print(f"{a.runs} alternating runs each; load average now {os.getloadavg()[0]:.2f}")
    for case in CASES:
        for name in trees:
            rs = res[(name, case)]
            sim = rs[0]["sim"]
            w = [r["wall"] for r in rs]
            c = [r["cpu"] for r in rs]
            print(f"  {case[0]} {case[1]:<9} {name:<6}: RTF best {sim / min(w):6.1f}x, median "
                  f"{sim / statistics.median(w):6.1f}x, CPU-time {sim / min(c):6.1f}x "
                  f"(run_sil incl. set-up, {sim:.2f} s simulated)")
    for name in trees:
        w = [x[0] for x in res[(name, ("e2e", ""))]]
        c = [x[1] for x in res[(name, ("e2e", ""))]]
        print(f"  pytwip sil --traj hexagon --no-plot {name:<6}: wall best {min(w):.2f} s, "
              f"median {statistics.median(w):.2f} s; CPU time best {min(c):.2f} s")


if __name__ == "__main__":
    main()
