"""What docs/model.md §5.11's time-correlated and geometric sensor errors cost the
closed loop: N vehicles (seeds 0..N-1) of the realistic world, 2S-B, through
hil_sim.batch.run_batch, per path and per world; prints falls and the percentiles
of ``steady_rms_pos_m`` as one JSON line per case.

Worlds: ``off`` (every §5.11 error 0: the world before them), ``default`` (the
registry's defaults), ``gm`` / ``misalign`` / ``vibration`` / ``recommended`` (the
defaults plus those that are 0 by default, at their recommended values: one, or all),
and ``only-NAME`` (every §5.11 error 0 but NAME at its default or recommended value),
NAME one of the keys of ALONE.

    python tools/sensor_errors_study.py --traj circle,hexagon \
        --world off,default,gm,misalign,vibration,recommended
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hil_sim.batch import run_batch

#: every §5.11 error switched off
OFF = {"uwb.gm_sigma_m": 0.0, "uwb.latency_s": 0.0, "uwb.survey_sigma_m": 0.0,
       "uwb.body_radius_m": 0.0, "imu.gyro_rw_dps_rts": 0.0, "imu.vib_accel_mg_per_radps": 0.0,
       "imu.vib_gyro_dps_per_radps": 0.0, "imu.misalign_sigma_deg": 0.0, "imu.jitter_max_s": 0.0}
#: the recommended values of the two that are 0 by default (docs/model.md §5.11)
RECOMMENDED = {"uwb.gm_sigma_m": 0.03, "imu.misalign_sigma_deg": 0.5,
               "imu.vib_accel_mg_per_radps": 1.0, "imu.vib_gyro_dps_per_radps": 0.01}
#: the worlds "gm", "misalign", "vibration": the defaults plus these
PLUS = {"gm": ("uwb.gm_sigma_m",), "misalign": ("imu.misalign_sigma_deg",),
        "vibration": ("imu.vib_accel_mg_per_radps", "imu.vib_gyro_dps_per_radps"),
        "recommended": tuple(RECOMMENDED)}
#: one error alone: the registry names it switches back on (None: the default value)
ALONE = {"gm": {"uwb.gm_sigma_m": 0.03}, "latency": {"uwb.latency_s": None},
         "survey": {"uwb.survey_sigma_m": None}, "shadow": {"uwb.body_radius_m": None},
         "gyro_rw": {"imu.gyro_rw_dps_rts": None},
         "vibration": {"imu.vib_accel_mg_per_radps": 1.0, "imu.vib_gyro_dps_per_radps": 0.01},
         "misalign": {"imu.misalign_sigma_deg": 0.5}, "jitter": {"imu.jitter_max_s": None}}


def world(name: str) -> dict:
    """The --sensor overrides of a world name (see the module docstring)."""
    if name == "off":
        return dict(OFF)
    if name == "default":
        return {}
    if name in PLUS:
        return {k: RECOMMENDED[k] for k in PLUS[name]}
    if name.startswith("only-") and name[5:] in ALONE:
        s = dict(OFF)
        for k, v in ALONE[name[5:]].items():
            if v is None:
                del s[k]
            else:
                s[k] = v
        return s
    raise SystemExit(f"unknown world {name!r}")


def run(traj: str, name: str, n: int, ctrl: str = "2S-B") -> dict:
    t0 = time.perf_counter()
    r = run_batch(traj, ctrl, seeds=np.arange(n), profile="realistic", sensor=world(name))
    m = r.metrics
    rms = np.asarray(m["steady_rms_pos_m"], dtype=float)
    ok = np.isfinite(rms)
    p50, p95, p99 = (np.percentile(rms[ok], [50, 95, 99]) if ok.any() else [float("nan")] * 3)
    return {"traj": traj, "world": name, "n": n, "falls": int(np.sum(m["diverged"])),
            "fallen_seeds": [int(i) for i in np.flatnonzero(m["diverged"])],
            "rms_p50_m": round(float(p50), 4), "rms_p95_m": round(float(p95), 4),
            "rms_p99_m": round(float(p99), 4), "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--traj", default="circle,hexagon")
    ap.add_argument("--world", default="off,default,gm,misalign,vibration,recommended")
    ap.add_argument("-n", type=int, default=200)
    a = ap.parse_args(argv)
    for traj in a.traj.split(","):
        for name in a.world.split(","):
            print(json.dumps(run(traj, name, a.n)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
