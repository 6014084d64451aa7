"""The six controllers with their default gains in the `realistic` world: falls and
steady-state position RMS over seeds 0..N-1 (not a tuning: the gains are the
paper-world defaults; docs/results_discussion.md quotes the table).

    PYTHONPATH=. python tools/tuning/realistic_six.py [--n 100] [--traj circle hexagon]
                                                      [--set NAME=VALUE ...]

Each (path, controller) is one ``hil_sim.batch.run_batch`` of N vehicles (seed k =
vehicle k), default duration. Prints per row: falls (the run's ``diverged``, with
the earliest time), and p50 / p95 of ``steady_rms_pos_m`` over the vehicles that
did not fall (the RMS distance to the reference for t >= 10 s after release).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from hil_sim.batch import run_batch

CTRLS = ("P-D", "P-B", "S-D", "S-B", "2S-D", "2S-B")


def row(traj: str, ctrl: str, n: int, params: dict) -> dict:
    t0 = time.perf_counter()
    r = run_batch(traj, ctrl=ctrl, n=n, profile="realistic", params=params or None)
    m = r.metrics
    div = np.asarray(m["diverged"], bool)
    rms = np.asarray(m["steady_rms_pos_m"], float)[~div]
    rms = rms[np.isfinite(rms)]
    at = np.asarray(m.get("diverged_at_s", np.full(n, np.nan)), float)[div]
    return {"traj": traj, "ctrl": ctrl, "n": n, "falls": int(div.sum()),
            "first_fall_s": float(np.nanmin(at)) if div.any() and np.isfinite(at).any() else None,
            "p50": float(np.percentile(rms, 50)) if rms.size else None,
            "p95": float(np.percentile(rms, 95)) if rms.size else None,
            "wall_s": time.perf_counter() - t0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--traj", nargs="+", default=["circle", "hexagon"])
    ap.add_argument("--ctrl", nargs="+", default=list(CTRLS))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    a = ap.parse_args(argv)
    params = {k: float(v) for k, v in (s.split("=", 1) for s in a.set)}
    f = lambda v, nd=4: "-" if v is None else f"{v:.{nd}f}"  # noqa: E731
    print(f"realistic profile, seeds 0..{a.n - 1}, default gains"
          + (f" with {params}" if params else ""))
    print("| path | ctrl | falls | first fall s | steady RMS pos p50 m | p95 m |")
    print("|---|---|---|---|---|---|")
    rows = []
    for traj in a.traj:
        for ctrl in a.ctrl:
            r = row(traj, ctrl, a.n, params)
            rows.append(r)
            print(f"| {traj} | {ctrl} | {r['falls']} of {r['n']} | {f(r['first_fall_s'], 2)} | "
                  f"{f(r['p50'])} | {f(r['p95'])} |", flush=True)
    return rows


if __name__ == "__main__":
    main()
