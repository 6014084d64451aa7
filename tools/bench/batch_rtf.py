#!/usr/bin/env python3
"""Aggregate real-time factor of the batch runner (issue 8, "Batch and Monte Carlo").

    python tools/bench/batch_rtf.py [--n 1 10 100 1000] [--profiles paper realistic]
                                    [--duration 30] [--workers 2] [--json]

For every N and profile: N vehicles on the circle (2S-B) for --duration s
(after the 1 s hold), split into one batch per worker process (the local
engine of ``pytwip sweep``: one twip_step_batch call per tick per batch).
Prints the aggregate real-time factor = simulated vehicle-seconds (hold
included) / wall seconds, and the cost per vehicle-tick split into firmware
(twip_step_batch), sensors (the world's sensors, one C call per tick), plant
(the world's actuators and plant, one C call), logging and the rest (set-up,
metrics),
summed over the workers, in CPU time (time.process_time), so a busy shared
machine does not inflate them. "CPU-bound" RTF = simulated vehicle-seconds /
the busiest worker's CPU seconds: the wall-clock figure when each worker has
its core to itself. The worker pool is started before the clock starts. A
benchmark, not a test: it prints figures (hil_sim.batch.measure_batch_rtf).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

PARTS = ("firmware", "plant", "sensors", "logging")


def _print(row):
    per = row["us_per_vehicle_tick"]
    other = sum(v for k, v in per.items() if k not in PARTS)
    print(f"{row['profile']:<9} N={row['n']:<5} batches={row['batches']} wall {row['wall_s']:7.2f} s  "
          f"aggregate RTF {row['rtf']:7.0f}x (CPU-bound: {row['rtf_cpu']:7.0f}x)  "
          "CPU us per vehicle-tick: " + "  ".join(f"{k} {per.get(k, 0.0):.2f}" for k in PARTS)
          + f"  other {other:.2f}  (diverged {row['diverged']})", flush=True)


def main(argv=None) -> int:
    from hil_sim.batch import measure_batch_rtf

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 10, 100, 1000])
    ap.add_argument("--profiles", nargs="+", default=["paper", "realistic"],
                    choices=["paper", "realistic"])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--plant-rate", type=float, default=None,
                    help="plant RK4 rate [Hz] (default: the profile's, hil_sim.world."
                         "PLANT_INTEGRATOR: paper 1000, realistic 200)")
    ap.add_argument("--plant-lag", default=None, choices=["exact", "step"],
                    help="motor lag: exact at the RK4 stage times or stepped per substep "
                         "(default: the profile's)")
    ap.add_argument("--json", action="store_true", help="also print the figures as JSON")
    a = ap.parse_args(argv)
    print(f"batch RTF: circle, 2S-B, {a.duration:g} s (+ 1 s hold) per vehicle, "
          f"plant {a.plant_rate or 'the profile'} Hz, lag {a.plant_lag or 'the profile'}, "
          f"{a.workers} worker process(es), {os.cpu_count()} cores; load average "
          f"{os.getloadavg()[0]:.2f} at start")
    rows = measure_batch_rtf(a.n, a.profiles, a.duration, a.workers, report=_print,
                             plant_rate_hz=a.plant_rate, plant_lag=a.plant_lag)
    best = max((r for r in rows if r["n"] == max(a.n)), key=lambda r: r["rtf"])
    print(f"batch_rtf (N={best['n']}, {best['profile']}): {best['rtf']:.0f} wall-clock; "
          f"{best['rtf_cpu']:.0f} from the workers' CPU time (the figure of an unloaded machine)")
    if a.json:
        print(json.dumps({"batch_rtf": best["rtf"], "batch_rtf_cpu": best["rtf_cpu"],
                          "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
