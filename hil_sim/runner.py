"""The lockstep SIL runner: the simulation owns time.

Per control tick k (period dt = 1/SYS_RATE_HZ):
  1. the sensor models sample the plant's state at t_k in the raw formats the
     board delivers (MPU-6050 burst, 16-bit encoder counters, UWB ranges with
     "new" flags) — the accelerometer sees the accelerations produced by the
     torque held since the previous tick;
  2. the firmware's twip_step() runs on those inputs and returns wheel torques;
  3. the actuators apply them and the plant integrates [t_k, t_k + dt) with RK4
     at the plant rate (substeps per tick), torques held.

Start-up: the rig holds the vehicle still on the trajectory's start pose at the
paper's initial tilt (theta0 = 0.2 rad) for ``hold_s`` while the firmware
boots (attitude filter initialised, UWB position acquired, still in IDLE). At
the release tick a scripted ground station arms the firmware and switches it
to TRACK; that instant is t = 0 of every metric and of the trajectory clock.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from pytwip.firmware import Firmware, TRAJECTORIES, parse_ctrl
from pytwip.metrics import LOG_COLUMNS, kanayama_errors, summarize, write_log_csv

from .actuators import make_actuators
from .plant import Accelerations, Plant, PlantParams
from .sensors import make_sensors

THETA0_RAD = 0.2
PLANT_RATE_HZ = 1000.0
HOLD_S = 1.0
FELL_RAD = math.pi / 2
AFTER_FALL_S = 0.5


def default_duration_s(traj: str) -> float:
    """Durations that show the whole path: circle 30 s, trifolium one period
    (pi/c), hexagon two laps (2 x 6 sides x side/speed)."""
    if traj == "circle":
        return 30.0
    if traj == "trifolium":
        return math.pi / 0.05
    if traj == "hexagon":
        return 2 * 6 * 2.0 / 0.5
    raise ValueError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")


@dataclasses.dataclass
class SilResult:
    log: Dict[str, np.ndarray]
    summary: dict
    params: Dict[str, float]
    anchors_m: list


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def run_sil(traj: str = "hexagon", ctrl: str = "2S-B", duration_s: Optional[float] = None,
            seed: int = 0, profile: str = "paper", params: Optional[Dict[str, float]] = None,
            hold_s: float = HOLD_S, plant_rate_hz: float = PLANT_RATE_HZ,
            theta0_rad: float = THETA0_RAD, plant_params: Optional[PlantParams] = None) -> SilResult:
    """Run one closed-loop simulation; returns the log and the summary."""
    if traj not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")
    inner, outer = parse_ctrl(ctrl)
    if duration_s is None:
        duration_s = default_duration_s(traj)
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError("duration must be positive")
    fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj], "CTRL_INNER": inner, "CTRL_OUTER": outer})
    for name, value in (params or {}).items():
        fw.set_param(name, value)

    rate_hz = fw.get_param("SYS_RATE_HZ")
    dt = 1.0 / rate_hz
    substeps = max(1, round(plant_rate_hz / rate_hz))
    pp = plant_params or PlantParams()

    x0, y0, d0 = fw.start_pose()
    fw.set_param("EST_YAW0", d0)      # the stand places the vehicle at a known heading
    anchors = [[fw.get_param(f"UWB_A{i}_{a}") for a in "XYZ"] for i in range(4)]
    # the rig is built to the firmware's configuration (same ranges, CPR, mount, anchors)
    sensors = make_sensors(profile, pp, tick_hz=rate_hz, h_imu_m=fw.get_param("ATT_MOUNT_H"),
                           accel_fs_sel=int(fw.get_param("IMU_ACC_FS")),
                           gyro_fs_sel=int(fw.get_param("IMU_GYRO_FS")),
                           cpr=int(fw.get_param("ODO_CPR")), anchors_m=anchors,
                           h_tag_m=fw.get_param("EST_TAG_H"))
    sensors.reset(seed)
    actuators = make_actuators(profile)
    actuators.reset(seed)
    plant = Plant(pp, {"x": x0, "y": y0, "delta": d0, "theta": theta0_rad}, substeps=substeps)

    n_hold = int(round(hold_s * rate_hz))
    n_run = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    n = n_hold + n_run
    cols = {k: np.full(n, np.nan) for k in LOG_COLUMNS}
    inp, fwp = fw.inputs, fw.raw
    ranges = inp.uwb_range_m
    held = Accelerations(0.0, 0.0, 0.0)   # the rig holds the body still: no acceleration
    acc = held
    released = False
    k_end = n
    fell_at = None
    t_wall0 = time.perf_counter()
    for k in range(n):
        t = (k - n_hold) * dt
        if k == n_hold:
            fw.arm()
            fw.set_mode("TRACK")
            released = True
        s = plant.state
        frame = sensors.sample(k, s, acc)
        inp.tick = k
        inp.imu_ok = 1
        fw.set_imu_burst(frame.imu_raw)
        inp.enc_left = frame.enc_left
        inp.enc_right = frame.enc_right
        inp.uwb_new_mask = frame.uwb_new_mask
        if frame.uwb_new_mask:
            for i, r in enumerate(frame.uwb_ranges_m):
                ranges[i] = r
        out = fw.step()
        tau_l, tau_r = out.tau_left_nm, out.tau_right_nm

        est, ref, co = fwp.state, fwp.ref, fwp.ctrl_out
        cols["t_s"][k] = t
        cols["x_m"][k], cols["y_m"][k] = s[0], s[1]
        cols["delta_rad"][k] = _wrap(s[2])
        cols["v_mps"][k], cols["w_radps"][k] = s[3], s[4]
        cols["theta_rad"][k], cols["theta_rate_radps"][k] = s[5], s[6]
        cols["est_x_m"][k], cols["est_y_m"][k] = est.x_m, est.y_m
        cols["est_delta_rad"][k] = est.delta_rad
        cols["est_v_mps"][k], cols["est_w_radps"][k] = est.v_mps, est.w_radps
        cols["est_theta_rad"][k], cols["est_theta_rate_radps"][k] = est.theta_rad, est.theta_rate_radps
        if released:
            cols["ref_x_m"][k], cols["ref_y_m"][k] = ref.x_m, ref.y_m
            cols["ref_delta_rad"][k] = ref.delta_rad
            cols["ref_v_mps"][k], cols["ref_w_radps"][k] = ref.v_mps, ref.w_radps
        cols["tau_l_nm"][k], cols["tau_r_nm"][k] = tau_l, tau_r
        cols["tau_v_nm"][k], cols["tau_w_nm"][k] = tau_l + tau_r, tau_r - tau_l
        cols["s1"][k], cols["s2"][k] = co.s1_radps, co.s2_radps
        cols["v_d_mps"][k], cols["w_d_radps"][k] = co.v_d_mps, co.w_d_radps
        cols["mode"][k] = out.mode

        if released:
            tl, tr = actuators.apply(k, tau_l, tau_r)
            plant.step(tl, tr, dt)
            acc = plant.accelerations()
            if fell_at is None and abs(plant.state[5]) > FELL_RAD:
                fell_at = k
            if fell_at is not None and k - fell_at > AFTER_FALL_S * rate_hz:
                k_end = k + 1
                break
    wall_s = time.perf_counter() - t_wall0

    log = {name: col[:k_end] for name, col in cols.items()}
    run = log["t_s"] >= 0
    ex, ey, ed = kanayama_errors(log["x_m"], log["y_m"], log["delta_rad"],
                                 log["ref_x_m"], log["ref_y_m"], log["ref_delta_rad"])
    for name, e in (("e_x_m", ex), ("e_y_m", ey), ("e_delta_rad", ed)):
        log[name] = np.where(run, e, np.nan)
    summary = summarize(log, traj=traj, ctrl=ctrl, profile=profile, duration_s=duration_s,
                        wall_s=wall_s)
    summary["seed"] = seed
    summary["rate_hz"] = rate_hz
    summary["plant_rate_hz"] = rate_hz * substeps
    summary["hold_s"] = n_hold * dt
    return SilResult(log=log, summary=summary, params=fw.params(), anchors_m=anchors)


def write_outputs(result: SilResult, out_dir, plot: bool = True) -> Path:
    """summary.json, log.csv, params.json and (optionally) plot.png into out_dir."""
    from pytwip.metrics import json_safe

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(json_safe(result.summary), indent=2) + "\n")
    (out / "params.json").write_text(json.dumps(json_safe(result.params), indent=2) + "\n")
    write_log_csv(result.log, out / "log.csv")
    if plot:
        from pytwip.plots import plot_run

        plot_run(result.log, result.summary, out / "plot.png",
                 anchors=[a[:2] for a in result.anchors_m])
    return out
