#!/usr/bin/env python3
"""Aggregate real-time factor of the batch runner (issue 8, "Batch and Monte Carlo").

    python tools/bench/batch_rtf.py [--n 1 10 100 1000] [--profiles paper realistic]
                                    [--duration 30] [--workers 2] [--json]

For every N and profile: N vehicles on the circle for --duration s (after the
1 s hold), split into one batch per worker process (the local engine of
``pytwip sweep``: N / workers vehicles per batch, one twip_step_batch call per
tick per batch). Prints the aggregate real-time factor = simulated
vehicle-seconds (hold included) / wall seconds, the wall time, and the cost
per vehicle-tick split into firmware (the C call), plant (the C RK4 kernel),
sensors (numpy IMU/encoder/UWB synthesis and input packing), actuators,
logging (decimated) and the rest (noise blocks, set-up, metrics), summed
over the workers, in CPU time (time.process_time), so a busy shared machine
does not inflate them. "CPU-bound" RTF = simulated vehicle-seconds / the
largest worker's CPU seconds: what the wall-clock figure is when each worker
has its core to itself. The worker pool is started (and has imported everything)
before the clock starts. A benchmark, not a test: it prints figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def _warm(_=None) -> int:
    import hil_sim.batch  # noqa: F401
    return os.getpid()


def _one(args):
    from hil_sim.batch import run_batch

    profile, seeds, duration = args
    r = run_batch("circle", "2S-B", seeds=seeds, duration_s=duration, profile=profile)
    return {"n": r.n, "sim_s": r.simulated_s * r.n, "ticks": r.n * round(r.simulated_s * 200),
            "timing": r.timing, "wall_s": r.wall_s, "cpu_s": r.cpu_s,
            "diverged": int(r.metrics["diverged"].sum())}


def bench(ns, profiles, duration, workers):
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as ex:
        pids = set(ex.map(_warm, range(workers * 2)))
        for profile in profiles:
            for n in ns:
                k = min(workers, n)
                chunks = [list(range(i, n, k)) for i in range(k)]
                t0 = time.perf_counter()
                parts = list(ex.map(_one, [(profile, c, duration) for c in chunks]))
                wall = time.perf_counter() - t0
                sim = sum(p["sim_s"] for p in parts)
                ticks = sum(p["ticks"] for p in parts)
                tim = {}
                for p in parts:
                    for key, v in p["timing"].items():
                        tim[key] = tim.get(key, 0.0) + v
                per = {key: 1e6 * v / ticks for key, v in tim.items()}
                cpu_max = max(p["cpu_s"] for p in parts)
                rows.append({"profile": profile, "n": n, "batches": k, "wall_s": wall,
                             "simulated_vehicle_s": sim, "rtf": sim / wall,
                             "cpu_s_per_worker_max": cpu_max, "rtf_cpu": sim / cpu_max,
                             "diverged": sum(p["diverged"] for p in parts),
                             "us_per_vehicle_tick": per})
                print(f"{profile:<9} N={n:<5} batches={k} wall {wall:7.2f} s  "
                      f"aggregate RTF {sim / wall:7.0f}x (CPU-bound: {sim / cpu_max:7.0f}x)  "
                      f"CPU us per vehicle-tick: "
                      + "  ".join(f"{key} {per.get(key, 0.0):.2f}" for key in
                                  ("firmware", "plant", "sensors", "actuators", "logging"))
                      + f"  other {sum(v for key, v in per.items() if key not in ('firmware', 'plant', 'sensors', 'actuators', 'logging')):.2f} us"
                      + f"  (diverged {rows[-1]['diverged']})", flush=True)
    return rows, len(pids)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 10, 100, 1000])
    ap.add_argument("--profiles", nargs="+", default=["paper", "realistic"],
                    choices=["paper", "realistic"])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", action="store_true", help="also print the figures as JSON")
    a = ap.parse_args(argv)
    print(f"batch RTF: circle, 2S-B, {a.duration:g} s (+ 1 s hold) per vehicle, "
          f"{a.workers} worker process(es), {os.cpu_count()} cores; load average "
          f"{os.getloadavg()[0]:.2f} at start")
    rows, _ = bench(a.n, a.profiles, a.duration, a.workers)
    best = max((r for r in rows if r["n"] == max(a.n)), key=lambda r: r["rtf"])
    print(f"batch_rtf (N={best['n']}, {best['profile']}): {best['rtf']:.0f} wall-clock; "
          f"{best['rtf_cpu']:.0f} from the workers' CPU time (the figure of an unloaded machine)")
    if a.json:
        print(json.dumps({"batch_rtf": best["rtf"], "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
