#!/usr/bin/env python3
"""Falls, tracking and wheel speed of 2S-B over seeds 0..N-1 in the realistic world,
with and without the gearmotor (docs/model.md §5.11). One batch per path
(hil_sim.batch.run_batch: vehicle k is the single run with seed k).

    python tools/motor_population.py                       # motor.model 0 and 1, circle + hexagon, N = 200
    python tools/motor_population.py --set motor.backlash_deg=0 --paths circle

Per path and world: the falls; of the vehicles that stay up, how many have an RMS
x or y error above 0.05 m over t >= 10 s, and the 95th percentile of each RMS;
the peak |wheel speed relative to the body| (the motor's speed: (v -+ D w)/r -
theta_rate from the plant's state, the world's truth) as 50th / 95th percentile and
maximum, and how many vehicles exceed the motor's free-run speed (34.6 rad/s).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(ROOT))

from hil_sim.batch import run_batch  # noqa: E402
from hil_sim.plant import PlantParams  # noqa: E402

FREE_RADPS = 34.6


def one(traj: str, n: int, sensor: dict, ctrl: str) -> str:
    t0 = time.perf_counter()
    b = run_batch(traj, ctrl, n=n, profile="realistic", sensor=sensor, columns=None)
    L, t = b.log, b.log["t_s"]
    fell = np.array([bool(x) for x in b.metrics["diverged"]])
    after = t >= 10.0
    with np.errstate(invalid="ignore"):
        rx = np.sqrt(np.nanmean(np.where(after, L["x_m"] - L["ref_x_m"], np.nan) ** 2, axis=1))
        ry = np.sqrt(np.nanmean(np.where(after, L["y_m"] - L["ref_y_m"], np.nan) ** 2, axis=1))
    pp = PlantParams()
    rel = t >= 0
    wl = np.abs((L["v_mps"] - pp.D * L["w_radps"]) / pp.r - L["theta_rate_radps"])
    wr = np.abs((L["v_mps"] + pp.D * L["w_radps"]) / pp.r - L["theta_rate_radps"])
    pw = np.nanmax(np.where(rel, np.maximum(wl, wr), np.nan), axis=1)
    up = ~fell
    p95 = (lambda a: float(np.nanpercentile(a[up], 95)) if up.any() else float("nan"))
    return (f"{traj:8s} {sensor or 'defaults'}: falls {int(fell.sum())}/{n}; standing with RMS > "
            f"0.05 m (x or y, t >= 10 s): {int(np.sum(up & ((rx > 0.05) | (ry > 0.05))))}; "
            f"p95 RMS x {p95(rx):.3f} m, y {p95(ry):.3f} m; peak wheel speed p50/p95/max "
            f"{np.nanpercentile(pw, 50):.1f}/{np.nanpercentile(pw, 95):.1f}/{np.nanmax(pw):.1f} "
            f"rad/s, above free run ({FREE_RADPS:g}): {int(np.sum(pw > FREE_RADPS))} "
            f"[{time.perf_counter() - t0:.0f} s]")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="vehicles (seeds 0..N-1)")
    ap.add_argument("--paths", default="circle,hexagon")
    ap.add_argument("--ctrl", default="2S-B")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=V",
                    help="a world parameter for both worlds (repeatable)")
    ap.add_argument("--worlds", default="0,1", help="motor.model values to run")
    a = ap.parse_args(argv)
    extra = {}
    for kv in a.set:
        k, _, v = kv.partition("=")
        extra[k.strip()] = float(v)
    for model in (int(x) for x in a.worlds.split(",")):
        for traj in a.paths.split(","):
            print(one(traj, a.n, {"motor.model": model, **extra}, a.ctrl), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
