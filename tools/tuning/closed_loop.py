"""Closed-loop harness for tuning the 2S-B controller against hil_sim.plant.

Plant RK4 at 1 kHz, controller (C firmware through cffi) at 200 Hz fed the
TRUE state (delta wrapped), start pose of docs/model.md §3 with theta0 = 0.2 rad,
zero rates, trajectory time t = 0 at release.

    PYTHONPATH=. python tools/tuning/closed_loop.py          # report defaults
"""
from __future__ import annotations

import math
import sys

import numpy as np

from hil_sim.plant import Plant, PlantParams
from pytwip._twip import ffi, lib

TRAJ = {"circle": (lib.TWIP_TRAJ_CIRCLE, 30.0), "trifolium": (lib.TWIP_TRAJ_TRIFOLIUM, 62.8),
        "hexagon": (lib.TWIP_TRAJ_HEXAGON, 48.0)}


def make_cfg(**over):
    cfg = ffi.new("twip_control_cfg_t *")
    cfg[0] = lib.twip_control_cfg_default
    for k, v in over.items():
        if "." in k:
            a, b = k.split(".")
            setattr(getattr(cfg, a), b, v)
        else:
            setattr(cfg, k, v)
    return cfg


def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def run(kind="circle", T=None, cfg=None, theta0=0.2, plant_dt=1e-3, ratio=5, params=None):
    tcode, Tdef = TRAJ[kind]
    T = Tdef if T is None else T
    cfg = make_cfg() if cfg is None else cfg
    ctl = ffi.new("twip_control_t *")
    st = lib.twip_control_init(ctl, cfg)
    if st != lib.TWIP_OK:
        raise ValueError(f"control init: {ffi.string(lib.twip_status_str(st)).decode()}")
    tcfg = ffi.new("twip_traj_cfg_t *")
    tcfg[0] = lib.twip_traj_cfg_default
    tcfg.type = tcode
    tr = ffi.new("twip_traj_t *")
    assert lib.twip_traj_init(tr, tcfg) == lib.TWIP_OK
    x0, y0, d0 = ffi.new("float *"), ffi.new("float *"), ffi.new("float *")
    lib.twip_traj_start_pose(tr, x0, y0, d0)
    plant = Plant(params or PlantParams(),
                  {"x": x0[0], "y": y0[0], "delta": d0[0], "theta": theta0})
    est = ffi.new("twip_state_t *")
    ref = ffi.new("twip_ref_t *")
    out = ffi.new("twip_control_out_t *")
    n = int(round(T / (plant_dt * ratio)))
    log = np.zeros((n, 20))
    dtc = plant_dt * ratio
    diverged = False
    for i in range(n):
        t = i * dtc
        x, y, dl, v, w, th, thd = plant.state[:7]
        est.x_m, est.y_m, est.delta_rad = x, y, wrap(dl)
        est.v_mps, est.w_radps, est.theta_rad, est.theta_rate_radps = v, w, th, thd
        assert lib.twip_traj_eval(tr, t, ref) == lib.TWIP_OK
        s = lib.twip_control_step_track(ctl, est, ref, out)
        if s != lib.TWIP_OK:
            raise RuntimeError(f"step failed {s} at t={t}")
        log[i] = (t, x, y, th, v, w, out.e_x_m, out.e_y_m, out.e_delta_rad, out.tau_l_nm,
                  out.tau_r_nm, out.tau_v_nm, out.tau_w_nm, out.v_d_mps, out.w_d_radps,
                  out.s1_radps, out.s2_radps, out.k1_v, out.z_v, float(out.saturated))
        if abs(th) > math.pi / 2 or math.hypot(out.e_x_m, out.e_y_m) > 5.0:
            diverged = True
            log = log[: i + 1]
            break
        for _ in range(ratio):
            plant.step(out.tau_l_nm, out.tau_r_nm, plant_dt)
    return log, diverged


def settling(t, sig, floor):
    sig = np.asarray(sig)
    band = max(0.02 * abs(sig[0]), floor)
    out = np.nonzero(np.abs(sig) > band)[0]
    if len(out) == 0:
        return 0.0
    k = out[-1]
    return float(t[min(k + 1, len(t) - 1)])


def metrics(log, diverged, tau_max=None):
    t = log[:, 0]
    m = {
        "diverged": diverged,
        "ts_theta": settling(t, log[:, 3], 0.01),
        "ts_ex": settling(t, log[:, 6], 0.01),
        "ts_ey": settling(t, log[:, 7], 0.01),
        "ts_ed": settling(t, log[:, 8], 0.01),
        "max_tau_wheel": float(np.max(np.abs(log[:, 9:11]))),
        "max_tau_v": float(np.max(np.abs(log[:, 11]))),
        "max_tau_w": float(np.max(np.abs(log[:, 12]))),
        "sat_frac": float(np.mean(log[:, 19])),
    }
    k4 = t < 4.0  # before the first hexagon vertex
    m["ts_theta_first4s"] = settling(t[k4], log[k4, 3], 0.01)
    k5 = t > 5.0
    if np.any(k5):
        m["max_theta_after5"] = float(np.max(np.abs(log[k5, 3])))
        m["max_pos_err_after5"] = float(np.max(np.hypot(log[k5, 6], log[k5, 7])))
    return m


def report(cfg=None):
    res = {}
    for kind in TRAJ:
        log, div = run(kind, cfg=cfg)
        res[kind] = metrics(log, div)
        print(kind, {k: (round(v, 4) if isinstance(v, float) else v) for k, v in res[kind].items()})
    return res


if __name__ == "__main__":
    report()
