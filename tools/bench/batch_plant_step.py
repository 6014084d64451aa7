#!/usr/bin/env python3
"""The batch plant integrator's accuracy study (docs/performance.md, "Plant integrator
of the batch").

    python tools/bench/batch_plant_step.py [--n 300] [--duration 30] [--workers 2]
                                           [--skip-open] [--skip-paper] [--skip-realistic]

1. Open loop: closed-loop runs (circle, 2S-B, run_sil's 1 kHz plant) record the
   full plant state, the motor torques and the command the actuators follow per
   tick (run_batch(log_state=True)). Every 1 s window of those runs is replayed
   open loop (same initial state, same commands) by each integrator; the error
   against a 5 kHz reference (RK4 at 0.2 ms, exact lag) is the largest
   difference over the window (0.2 s windows every 0.5 s: the plant is unstable
   open loop with a time constant of about 0.1 s, so longer windows measure
   how the fall amplifies an error, not the integrator). Realistic runs (10 ms motor
   lag, 1 tick delay) and paper runs (no lag).
2. Closed loop, paper profile (deterministic): circle and hexagon, masses 1.4 /
   2.0 / 2.6 kg, each integrator against run_sil's 1 kHz plant: largest
   trajectory differences and the metrics.
3. Closed loop, realistic profile: N seeds, circle and hexagon: the metric
   distributions (success rate, mean / p50 / p95 of the whole-run RMS position
   error, max |theta|, max position error) per integrator, beside the same
   figures of the 1 kHz plant on N other seeds (the sampling spread of N runs).
A study, not a test: it prints figures.
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

CONFIGS = {                      # name: (plant_rate_hz, plant_lag)
    "1k step (run_sil)": (1000.0, "step"),
    "1k exact": (1000.0, "exact"),
    "400 exact": (400.0, "exact"),
    "200 exact (default)": (200.0, "exact"),
    "200 step": (200.0, "step"),
}


def open_loop(duration_s: float, win_s: float = 0.2) -> None:
    from hil_sim.batch import RUN_SIL_PLANT, replay_open_loop, run_batch

    print(f"\n== open loop: {win_s:g} s windows replayed, largest error over the window vs RK4 "
          "5 kHz exact lag ==")
    for profile, lag_s in (("realistic", 0.010), ("paper", 0.0)):
        r = run_batch("circle", "2S-B", seeds=[0, 1, 2, 3], duration_s=duration_s,
                      profile=profile, log_every=1, log_state=True, **RUN_SIL_PLANT)
        log = r.log
        t = log["t_s"][0]
        n_win = int(round(win_s / 0.005))
        starts = [int(np.searchsorted(t, s)) for s in np.arange(0.0, duration_s - win_s, 0.5)]
        ok = [(v, i) for v in range(r.n) for i in starts
              if np.all(np.isfinite(log["cmd_l_nm"][v, i:i + n_win]))]
        veh = np.array([v for v, _ in ok])
        i0 = np.array([i for _, i in ok])
        ref = replay_open_loop(log, veh, i0, n_win, 5000.0, "exact", lag_s)
        print(f"-- {profile} runs (motor lag {lag_s * 1e3:g} ms), {veh.size} windows; "
              "median / p95 / max over windows")
        cfgs = dict(CONFIGS)
        cfgs["5k step"] = (5000.0, "step")
        cfgs["10k exact"] = (10000.0, "exact")
        for name, (hz, lag) in cfgs.items():
            o = replay_open_loop(log, veh, i0, n_win, hz, lag, lag_s)
            dpos = np.hypot(o[:, 0] - ref[:, 0], o[:, 1] - ref[:, 1]).max(axis=0)
            dth = np.abs(o[:, 3] - ref[:, 3]).max(axis=0)
            ddl = np.abs(o[:, 2] - ref[:, 2]).max(axis=0)
            f = lambda a: f"{np.median(a):.2e} / {np.percentile(a, 95):.2e} / {a.max():.2e}"  # noqa
            print(f"   {name:<20} pos [m] {f(dpos)}   theta [rad] {f(dth)}   delta [rad] {f(ddl)}")


def _cl(args):
    from hil_sim.batch import run_batch

    traj, profile, seeds, duration_s, hz, lag, plant = args
    r = run_batch(traj, "2S-B", seeds=seeds, duration_s=duration_s, profile=profile,
                  plant_rate_hz=hz, plant_lag=lag, plant=plant, log_every=1 if plant else 4)
    keep = ("x_m", "y_m", "theta_rad") if plant else ()
    return {"metrics": r.metrics, "log": {k: r.log[k] for k in keep}}


def paper(ex, duration_s: float) -> None:
    print("\n== closed loop, paper profile: vs run_sil's plant (1 kHz, step), masses 1.4/2.0/2.6 kg ==")
    masses = {"m": [1.4, 2.0, 2.6]}
    for traj in ("circle", "hexagon"):
        jobs = {name: (traj, "paper", [0, 1, 2], duration_s, hz, lag, masses)
                for name, (hz, lag) in CONFIGS.items()}
        res = dict(zip(jobs, ex.map(_cl, jobs.values())))
        ref = res["1k step (run_sil)"]
        print(f"-- {traj}: largest over the 3 vehicles")
        for name, r in res.items():
            dpos = np.nanmax(np.hypot(r["log"]["x_m"] - ref["log"]["x_m"],
                                      r["log"]["y_m"] - ref["log"]["y_m"]))
            dth = np.nanmax(np.abs(r["log"]["theta_rad"] - ref["log"]["theta_rad"]))
            dm = {k: np.max(np.abs(r["metrics"][k] - ref["metrics"][k]))
                  for k in ("rms_pos_m", "rms_pos_full_m", "max_abs_tilt_rad", "max_pos_err_m")}
            rms = r["metrics"]["rms_pos_m"]
            print(f"   {name:<20} path diff {dpos:.2e} m  tilt diff {dth:.2e} rad  "
                  f"rms_pos {np.round(rms * 1e3, 4)} mm (|d| {dm['rms_pos_m']:.1e})  "
                  f"rms_pos_full {np.round(r['metrics']['rms_pos_full_m'] * 1e3, 3)} mm "
                  f"(|d| {dm['rms_pos_full_m']:.1e})  "
                  f"|d max_tilt| {dm['max_abs_tilt_rad']:.1e}  |d max_pos_err| "
                  f"{dm['max_pos_err_m']:.1e}  diverged {int(r['metrics']['diverged'].sum())}")


def realistic(ex, n: int, duration_s: float, workers: int) -> None:
    print(f"\n== closed loop, realistic profile: distributions over {n} seeds ==")
    cfgs = dict(CONFIGS)
    for traj in ("circle", "hexagon"):
        rows = {}
        for name, (hz, lag) in list(cfgs.items()) + [("1k step, other seeds", (1000.0, "step"))]:
            base = n if name.endswith("other seeds") else 0
            chunks = [list(range(base + i, base + n, workers)) for i in range(workers)]
            parts = list(ex.map(_cl, [(traj, "realistic", c, duration_s, hz, lag, None)
                                      for c in chunks]))
            m = {k: np.concatenate([p["metrics"][k] for p in parts]) for k in parts[0]["metrics"]}
            order = np.argsort(m["seed"])
            rows[name] = {k: v[order] for k, v in m.items()}
        print(f"-- {traj}: success; rms_pos_full [mm] mean/p50/p95; max|theta| [rad] mean/p95; "
              "max pos err [m] mean/p95; paired |d rms_pos_full| vs 1k step p50/p95 [mm]")
        ref = rows["1k step (run_sil)"]
        for name, m in rows.items():
            ok = ~m["diverged"] & ~m["arm_failed"]
            rp = m["rms_pos_full_m"][ok] * 1e3
            mt = m["max_abs_tilt_rad"][ok]
            mp = m["max_pos_err_m"][ok]
            pair = ""
            if not name.endswith("other seeds"):
                both = ok & ~ref["diverged"]
                d = np.abs(m["rms_pos_full_m"][both] - ref["rms_pos_full_m"][both]) * 1e3
                pair = f"{np.median(d):.2f} / {np.percentile(d, 95):.2f}"
            print(f"   {name:<22} {ok.sum():4d}/{ok.size}  {rp.mean():6.1f} {np.median(rp):6.1f} "
                  f"{np.percentile(rp, 95):6.1f}   {mt.mean():.4f} {np.percentile(mt, 95):.4f}   "
                  f"{mp.mean():.4f} {np.percentile(mp, 95):.4f}   {pair}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--skip-open", action="store_true")
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument("--skip-realistic", action="store_true")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}")
    if not a.skip_open:
        open_loop(a.duration)
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        if not a.skip_paper:
            paper(ex, a.duration)
        if not a.skip_realistic:
            realistic(ex, a.n, a.duration, a.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
