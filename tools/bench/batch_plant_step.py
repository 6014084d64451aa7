#!/usr/bin/env python3
"""The plant integrator's accuracy study on the one world (docs/performance.md,
"Plant integrator").

    python tools/bench/batch_plant_step.py [--seeds 4] [--duration 30] [--window 0.2]
                                           [--every 0.5] [--traj circle]
                                           [--closed-n 100] [--skip-open] [--skip-closed]

1. Open loop (the integrator alone). Closed-loop runs (``run_batch``, 2S-B, seeds
   0..S-1, realistic and paper profiles) are recorded at the reference integrator
   of the recording, RK4 at 1 kHz with the motor lag stepped per substep
   (``plant_rate_hz=1000, plant_lag="step"``). From each run's log the tool takes,
   per tick, the plant state at the tick's start (``x_m`` .. ``theta_rate_radps``), the
   motor torques the lag holds (``tau_*_applied_nm`` of the tick before) and the
   command the world's actuators acted on: the firmware's torque (``tau_*_nm``)
   ``act.delay_ticks`` ticks earlier (zero in the first ticks after the release),
   clamped by the world. Every ``--window`` s window (one starting every
   ``--every`` s from 0.5 s after the release) is then replayed open loop through
   :class:`hil_sim.world.World`: one vehicle per window, its state and motor
   torques set through ``World.view``, ``World.act`` driven with the recorded
   commands in a ``twip_outputs_t[]`` array (the replay world has no delay: the
   commands are already the delayed ones) by each integrator. The error of a
   configuration is the largest difference over the window from the 5 kHz
   reference (RK4 at 0.2 ms, the lag solved exactly): position |(x, y)|, heading
   delta and tilt theta; median / p95 / max over the windows. The windows are
   short because the plant is unstable open loop (time constant about 0.1 s):
   longer windows measure how the fall amplifies an error, not the integrator.
   The row "recording's integrator" replays with the integrator the runs were
   recorded at and must give zero: it checks that the replay is the recording
   (up to the heading, which the log holds wrapped to [-pi, pi]).
2. Closed loop, realistic profile: ``--closed-n`` seeds, circle and hexagon, 30 s,
   each integrator: the metric distributions (success, mean / p50 / p95 of the
   whole-run RMS position error, max |theta|, max position error) and, per seed,
   the difference from the same seed at 1 kHz with the exact lag.

A benchmark tool, not a test: it prints figures (tests/apps/test_plant_study.py
runs it with tiny settings).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Dict, Sequence, Tuple

import numpy as np

try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hil_sim.batch import run_batch  # noqa: E402
from hil_sim.rig import BATCH_COLUMNS, OUT_DTYPE, STATE_COLUMNS, board_config  # noqa: E402
from hil_sim.world import PLANT_INTEGRATOR, World, resolve  # noqa: E402
from pytwip.firmware import Firmware, ffi  # noqa: E402

#: the recording's integrator (RK4 at 1 kHz, stepped lag: run_sil's before issue 14,
#: and still the paper profile's)
RECORD = (1000.0, "step")
#: the reference every configuration is measured against
REFERENCE = (5000.0, "exact")
#: name: (plant steps per second, motor-lag method)
CONFIGS: Dict[str, Tuple[float, str]] = {
    "1k step": (1000.0, "step"),
    "5k step": (5000.0, "step"),
    "200 step": (200.0, "step"),
    "1k exact": (1000.0, "exact"),
    "400 exact": (400.0, "exact"),
    "200 exact": (200.0, "exact"),
    "10k exact": (10000.0, "exact"),
}
#: the logged plant state (the wheel angles are not logged and not needed: nothing in the
#: plant's equations depends on them, docs/model.md §1.3; the replay starts them at 0)
PLANT_COLUMNS = STATE_COLUMNS[:7]
#: what the replay needs, beside what the batch's metrics need
REC_COLUMNS = tuple(dict.fromkeys(BATCH_COLUMNS + PLANT_COLUMNS + (
    "tau_l_nm", "tau_r_nm", "tau_l_applied_nm", "tau_r_applied_nm")))


def record(profile: str, seeds: Sequence[int], duration_s: float, traj: str = "circle"):
    """Closed-loop runs at the recording integrator; returns (log, the batch's world)."""
    # the nominal vehicle: the replay's world (resolve without seeds) is the nominal one
    # the ideal actuator (motor.model 0): the replay drives the world with the logged torques
    # and the lag's state; the gearmotor (the realistic default) is driven by duty
    r = run_batch(traj, "2S-B", seeds=list(seeds), duration_s=duration_s, profile=profile,
                  plant_rate_hz=RECORD[0], plant_lag=RECORD[1], columns=REC_COLUMNS,
                  log_every=1, population="nominal",
                  sensor={"motor.model": 0} if profile == "realistic" else None)
    return r.log, r.world


def windows(log: dict, delay_ticks: np.ndarray, n_win: int, every_s: float, start_s: float):
    """The replay windows: (vehicle, first sample) pairs, their start states (9, W),
    motor torques (W, 2) and commands (n_win, W, 2)."""
    t = log["t_s"][0]
    k_rel = int(np.searchsorted(t, 0.0))
    dt = float(t[1] - t[0])
    n_s = t.size
    tau = np.stack([log["tau_l_nm"], log["tau_r_nm"]], axis=-1)          # (N, S, 2)
    veh, i0 = [], []
    for v in range(tau.shape[0]):
        alive = np.isfinite(log["theta_rad"][v]) & (np.abs(log["theta_rad"][v]) < 1.5)
        for s in np.arange(start_s, t[-1] - n_win * dt, every_s):
            i = k_rel + int(round(s / dt))
            if i + n_win + 1 < n_s and alive[i:i + n_win + 1].all():
                veh.append(v)
                i0.append(i)
    veh, i0 = np.asarray(veh, dtype=int), np.asarray(i0, dtype=int)
    state0 = np.zeros((9, veh.size))
    state0[:7] = np.stack([log[c][veh, i0] for c in PLANT_COLUMNS])      # (9, W)
    y0 = np.stack([log["tau_l_applied_nm"][veh, i0 - 1],
                   log["tau_r_applied_nm"][veh, i0 - 1]], axis=-1)       # (W, 2)
    cmd = np.zeros((n_win, veh.size, 2))
    for j in range(n_win):
        src = i0 + j - delay_ticks[veh]
        ok = src >= k_rel
        cmd[j, ok] = tau[veh[ok], src[ok]]
    return veh, i0, state0, y0, cmd


def replay(profile: str, state0: np.ndarray, y0: np.ndarray, cmd: np.ndarray,
           plant_rate_hz: float, plant_lag: str) -> np.ndarray:
    """The windows open loop through World.act with one integrator; returns the
    states after each tick, (n_win, W, 9)."""
    n_win, w = cmd.shape[0], cmd.shape[1]
    fw = Firmware()
    board = board_config(fw.get_param)
    # the commands are already delayed (the paper profile has no delay anyway)
    vals = resolve(profile, w, sensor={"act.delay_ticks": 0, "motor.model": 0}
                   if profile == "realistic" else None)
    world = World(profile, list(range(w)), vals, [board] * w, state0,
                  plant_rate_hz=plant_rate_hz, plant_lag=plant_lag)
    world.view["y_nm"][:] = y0
    out = ffi.new("twip_outputs_t[]", w)
    ov = np.frombuffer(ffi.buffer(out), dtype=OUT_DTYPE)
    states = np.empty((n_win, w, 9))
    for j in range(n_win):
        ov["tau_left_nm"] = cmd[j, :, 0]         # the firmware's float32 values, exactly
        ov["tau_right_nm"] = cmd[j, :, 1]
        world.act(out, True, 1.0 + j * world.dt_s)
        states[j] = world.view["state"][:, :9]   # the rigid states (the 11-state's first 9)
    return states


def errors(o: np.ndarray, ref: np.ndarray) -> Dict[str, np.ndarray]:
    """Largest difference over each window: position, heading, tilt (W values each)."""
    return {"pos": np.hypot(o[..., 0] - ref[..., 0], o[..., 1] - ref[..., 1]).max(axis=0),
            "delta": np.abs(o[..., 2] - ref[..., 2]).max(axis=0),
            "theta": np.abs(o[..., 5] - ref[..., 5]).max(axis=0)}


def check_replay(log: dict, veh, i0, states: np.ndarray) -> Dict[str, float]:
    """The replay at the recording's integrator against the log (next ticks' states)."""
    n_win = states.shape[0]
    rec = np.stack([np.stack([log[c][veh, i0 + j + 1] for c in PLANT_COLUMNS], axis=-1)
                    for j in range(n_win)])
    d = rec - states[..., :7]
    d[..., 2] = np.angle(np.exp(1j * d[..., 2]))      # the log's heading is wrapped
    return {"pos": float(np.hypot(d[..., 0], d[..., 1]).max()),
            "delta": float(np.abs(d[..., 2]).max()), "theta": float(np.abs(d[..., 5]).max())}


def fmt(a: np.ndarray) -> str:
    return f"{np.median(a):.1e} / {np.percentile(a, 95):.1e} / {a.max():.1e}"


def open_loop(seeds: Sequence[int], duration_s: float, win_s: float, every_s: float,
              traj: str = "circle", configs: Dict[str, Tuple[float, str]] = CONFIGS,
              start_s: float = 0.5, out=print) -> dict:
    """Part 1; returns {profile: {"windows": W, "check": ..., config: errors}}."""
    res = {}
    for profile in ("realistic", "paper"):
        t0 = time.perf_counter()
        log, world = record(profile, seeds, duration_s, traj)
        dt = world.dt_s
        n_win = int(round(win_s / dt))
        delay = world.view["delay_ticks"].astype(int)
        veh, i0, state0, y0, cmd = windows(log, delay, n_win, every_s, start_s)
        lag_ms = float(world.view["lag_s"][0]) * 1e3
        out(f"-- {profile} ({traj}, seeds {list(seeds)}, {duration_s:g} s; motor lag "
            f"{lag_ms:g} ms, delay {int(delay[0])} tick(s)): {veh.size} windows of "
            f"{win_s:g} s; recorded in {time.perf_counter() - t0:.1f} s")
        ref = replay(profile, state0, y0, cmd, *REFERENCE)
        rec = replay(profile, state0, y0, cmd, *RECORD)
        chk = check_replay(log, veh, i0, rec)
        out(f"   replay at the recording's integrator vs the log: pos {chk['pos']:.1e} m, "
            f"delta {chk['delta']:.1e} rad, theta {chk['theta']:.1e} rad")
        out(f"   {'integrator':<26} {'position [m]':<27} {'heading [rad]':<27} tilt [rad]"
            "   (median / p95 / max over the windows)")
        row = {"windows": int(veh.size), "check": chk}
        for name, (hz, lag) in configs.items():
            e = errors(replay(profile, state0, y0, cmd, hz, lag), ref)
            row[name] = e
            mark = ""
            if (hz, lag) == PLANT_INTEGRATOR[profile]:
                mark = f" ({profile}'s)"
            out(f"   {name + mark:<26} {fmt(e['pos']):<27} {fmt(e['delta']):<27} "
                f"{fmt(e['theta'])}")
        res[profile] = row
    return res


def closed_loop(n: int, duration_s: float, out=print) -> None:
    """Part 2: the realistic metric distributions per integrator over n seeds."""
    names = ("rms_pos_full_m", "max_abs_tilt_rad", "max_pos_err_m")
    for traj in ("circle", "hexagon"):
        rows = {}
        for name in ("1k exact", "200 exact", "1k step", "200 step"):
            hz, lag = CONFIGS[name]
            r = run_batch(traj, "2S-B", seeds=list(range(n)), duration_s=duration_s,
                          profile="realistic", plant_rate_hz=hz, plant_lag=lag)
            rows[name] = r.metrics
        ref = rows["1k exact"]
        out(f"-- {traj}, realistic, {n} seeds, {duration_s:g} s: success; RMS pos whole run "
            "[mm] mean / p50 / p95; max |theta| [rad] mean / p95; max pos err [m] mean / p95; "
            "per seed |d RMS pos| vs 1k exact [mm] p50 / p95")
        for name, m in rows.items():
            ok = ~m["diverged"] & ~m["arm_failed"]
            rp, mt, mp = (m[k][ok] for k in names)
            rp = rp * 1e3
            both = ok & ~ref["diverged"] & ~ref["arm_failed"]
            d = np.abs(m["rms_pos_full_m"][both] - ref["rms_pos_full_m"][both]) * 1e3
            mark = " (realistic's)" if (CONFIGS[name] == PLANT_INTEGRATOR["realistic"]) else ""
            out(f"   {name + mark:<24} {ok.sum():4d}/{ok.size}  {rp.mean():6.1f} "
                f"{np.median(rp):6.1f} {np.percentile(rp, 95):6.1f}   {mt.mean():.4f} "
                f"{np.percentile(mt, 95):.4f}   {mp.mean():.4f} {np.percentile(mp, 95):.4f}   "
                f"{np.median(d):.2f} / {np.percentile(d, 95):.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4, help="recorded runs per profile")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--window", type=float, default=0.2, help="replay window [s]")
    ap.add_argument("--every", type=float, default=0.5, help="one window every S s")
    ap.add_argument("--traj", default="circle")
    ap.add_argument("--closed-n", type=int, default=100, help="seeds of the closed-loop part")
    ap.add_argument("--skip-open", action="store_true")
    ap.add_argument("--skip-closed", action="store_true")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}")
    if not a.skip_open:
        print(f"\n== open loop: {a.window:g} s windows replayed through World.act, largest "
              f"error over the window vs RK4 {REFERENCE[0] / 1e3:g} kHz with the exact lag ==")
        open_loop(range(a.seeds), a.duration, a.window, a.every, a.traj)
    if not a.skip_closed:
        print("\n== closed loop ==")
        closed_loop(a.closed_n, a.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
