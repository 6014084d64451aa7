#!/usr/bin/env python3
"""The raw against the feasible reference on a population of seeds (docs/model.md §3.7).

Runs the realistic world's vehicles of seeds 0..N-1 on a path through the batch runner,
once with the paper's raw references (``REF_MODE=0``) and once with the feasible
reference (``REF_MODE=1``, the realistic profile's default; ``--corner`` picks the
hexagon's vertex strategy), and prints per mode:

- falls: runs whose vehicle diverged (``diverged``, docs/model.md §4.5);
- ``steady_rms_pos_m`` p50 / p95 / p99 (the steady window t >= 10 s, §4.4; over the
  runs that did not fall);
- max |theta| after 2 s, p99 (the truth; after the release transient);
- peak motor speed, p99: max over the run after release (and after 2 s) of
  |(v -+ D w)/r - theta_dot|, each wheel's speed relative to the body (what the
  gearmotor turns; the truth, the nominal r and D), beside the 37D 30:1's free run
  34.6 rad/s at 12 V.

    python tools/study/reference_population.py --traj hexagon --n 200
    python tools/study/reference_population.py --traj hexagon --n 50 --corner 1 --json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
try:  # the installed pytwip, or (an in-place build) the checkout's
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(ROOT))

from hil_sim.batch import run_batch  # noqa: E402
from hil_sim.rig import BATCH_COLUMNS  # noqa: E402
from pytwip.firmware import Firmware  # noqa: E402

#: the gearmotor's free-run speed at 12 V (Pololu 37D 30:1), rad/s
FREE_RUN_RADPS = 34.6
#: max |theta| counts from this time after the release (the release transient before)
AFTER_S = 2.0
COLUMNS = tuple(BATCH_COLUMNS) + ("v_mps", "w_radps", "theta_rate_radps")


def population(traj: str, seeds, params: dict, chunk: int = 50, profile: str = "realistic",
               duration_s=None) -> dict:
    """Per-seed figures of the vehicles ``seeds`` (numpy arrays, one value per seed)."""
    fw = Firmware()
    r_m, d_m = fw.get_param("MDL_R"), fw.get_param("MDL_D")
    out = {k: [] for k in ("seed", "fell", "steady_rms_pos_m", "max_tilt_after_rad",
                           "peak_motor_radps", "peak_motor_after_radps")}
    seeds = np.asarray(seeds)
    for i in range(0, seeds.size, chunk):
        part = seeds[i:i + chunk]
        b = run_batch(traj, "2S-B", seeds=part, profile=profile, params=params,
                      columns=COLUMNS, duration_s=duration_s)
        L = b.log
        t = L["t_s"]
        after = t >= AFTER_S
        after0 = t >= 0.0
        th = np.where(after, np.abs(L["theta_rad"]), 0.0)
        wl = (L["v_mps"] - d_m * L["w_radps"]) / r_m - L["theta_rate_radps"]
        wr = (L["v_mps"] + d_m * L["w_radps"]) / r_m - L["theta_rate_radps"]
        wm = np.where(after0, np.maximum(np.abs(wl), np.abs(wr)), 0.0)
        fell = b.metrics["diverged"].astype(bool)
        out["seed"].append(part)
        out["fell"].append(fell)
        out["steady_rms_pos_m"].append(b.metrics["steady_rms_pos_m"])
        out["max_tilt_after_rad"].append(np.nanmax(th, axis=-1))
        out["peak_motor_radps"].append(np.nanmax(wm, axis=-1))
        out["peak_motor_after_radps"].append(np.nanmax(np.where(after, wm, 0.0), axis=-1))
    return {k: np.concatenate(v) for k, v in out.items()}


def table(fig: dict) -> dict:
    ok = ~fig["fell"]

    def pct(a, q):
        a = a[ok & np.isfinite(a)]
        return float(np.percentile(a, q)) if a.size else float("nan")
    rms = fig["steady_rms_pos_m"]
    return {"n": int(fig["fell"].size), "falls": int(fig["fell"].sum()),
            "steady_rms_pos_m_p50": pct(rms, 50), "steady_rms_pos_m_p95": pct(rms, 95),
            "steady_rms_pos_m_p99": pct(rms, 99),
            "max_tilt_after_2s_deg_p99": float(np.degrees(pct(fig["max_tilt_after_rad"], 99))),
            "peak_motor_radps_p99": pct(fig["peak_motor_radps"], 99),
            "peak_motor_radps_max": pct(fig["peak_motor_radps"], 100),
            "peak_motor_after_2s_radps_p99": pct(fig["peak_motor_after_radps"], 99)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--traj", default="hexagon", choices=("circle", "trifolium", "hexagon"))
    ap.add_argument("--n", type=int, default=200, help="seeds 0..n-1")
    ap.add_argument("--corner", type=int, default=None, help="REF_HEX_CORNER (default: the firmware's)")
    ap.add_argument("--modes", default="0,1", help="REF_MODE values to run (0 raw, 1 feasible)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    extra = {}
    for s in a.set:
        k, _, v = s.partition("=")
        extra[k.upper()] = float(v)
    rows = {}
    for mode in (int(m) for m in a.modes.split(",")):
        params = {"REF_MODE": float(mode), **extra}
        if a.corner is not None:
            params["REF_HEX_CORNER"] = float(a.corner)
        rows[f"REF_MODE={mode}"] = table(population(a.traj, range(a.n), params))
    if a.json:
        print(json.dumps({"traj": a.traj, "seeds": f"0-{a.n - 1}", "rows": rows}, indent=1))
        return 0
    print(f"realistic {a.traj}, 2S-B, seeds 0-{a.n - 1}; free run {FREE_RUN_RADPS} rad/s")
    keys = list(next(iter(rows.values())).keys())
    print("%-30s" % "" + "".join("%14s" % m for m in rows))
    for k in keys:
        print("%-30s" % k + "".join("%14.4g" % r[k] for r in rows.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
