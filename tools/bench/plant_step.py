"""Plant step-size study: the same SIL run with the plant (RK4, motor lag and
the IMU's input samples) at 1 kHz (the reference), 400 Hz and 200 Hz
(whole substeps of the 200 Hz tick: 5, 2, 1).
Prints, per trajectory and profile, the summary metrics and the largest
difference of the vehicle's path and tilt from the 1 kHz run.

    PYTHONPATH=. python tools/bench/plant_step.py [--link spp|none]

At 400 / 200 Hz the world's MPU-6050 still samples at 1 kHz (it interpolates
its inputs linearly between ticks, hil_sim/csrc/twip_world.c) and the motor lag
is applied per plant step, so the lag's torque profile within a tick changes
with the step.
"""
import argparse
import time

import numpy as np

from hil_sim.runner import run_sil

METRICS = ("rms_x_m", "rms_y_m", "max_pos_err_m", "est_rms_pos_err_m", "est_rms_theta_err_rad")


def compare(traj, profile, rates, link="none", seed=0):
    runs = {}
    for hz in rates:
        t0 = time.process_time()
        r = run_sil(traj, profile=profile, link=link, plant_rate_hz=hz, seed=seed)
        runs[hz] = (r, time.process_time() - t0)
    ref = runs[rates[0]][0]
    rows = []
    for hz, (r, cpu) in runs.items():
        n = min(len(ref.log["t_s"]), len(r.log["t_s"]))
        d_path = np.hypot(r.log["x_m"][:n] - ref.log["x_m"][:n], r.log["y_m"][:n] - ref.log["y_m"][:n])
        d_th = np.abs(r.log["theta_rad"][:n] - ref.log["theta_rad"][:n])
        row = {"plant_hz": hz, "cpu_s": cpu, "max_path_diff_m": float(np.nanmax(d_path)),
               "max_theta_diff_rad": float(np.nanmax(d_th)), "diverged": r.summary.get("diverged")}
        for m in METRICS:
            row[m] = r.summary.get(m)
        rows.append(row)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", default="none")
    args = ap.parse_args()
    for profile in ("realistic", "paper"):
        for traj in ("hexagon", "circle"):
            print(f"{traj} / {profile} (link {args.link}):")
            for row in compare(traj, profile, (1000.0, 400.0, 200.0), link=args.link):
                print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                       for k, v in row.items()))


if __name__ == "__main__":
    main()
