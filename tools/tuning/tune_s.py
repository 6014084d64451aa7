"""Grid search of the S inner loop's reaching gains and boundary layers.

The surfaces c1..c4 are the 2S ones (system defaults, twip_cfg_defaults());
only K1, K2 (docs/model.md §2.5; 3p ranges K1 5-20, K2 21-30) and the
boundary-layer widths phi1 = phi2 = phi are searched. Each candidate runs
the full SIL (``run_sil``, paper profile, no link) on the circle (30 s) and
the hexagon (48 s), controller S-B. Cost (smaller is better):

    tilt settling (circle) + tilt settling of the hexagon's release
    + re-settling after the worst hexagon vertex + 10 (CFI circle + CFI hexagon)

a diverged run costs 1e3. Inside the boundary layer the reaching term is
linear, s' = -(K/phi) s, so K/phi is the reaching rate and K the largest
correction; a thin layer (large K/phi) chatters at the sampling rate.

    PYTHONPATH=. python tools/tuning/tune_s.py
"""
from __future__ import annotations

import itertools

from hil_sim.runner import run_sil


def evaluate(k1: float, k2: float, phi: float, verbose: bool = True) -> float:
    params = {"CTRL_S_K1": k1, "CTRL_S_K2": k2, "CTRL_S_PHI1": phi, "CTRL_S_PHI2": phi}
    cost = 0.0
    figs = {}
    for traj in ("circle", "hexagon"):
        s = run_sil(traj, ctrl="S-B", profile="paper", link="none", params=params).summary
        if s["diverged"]:
            cost += 1e3
            figs[traj] = "diverged"
            continue
        if traj == "circle":
            cost += s["tilt_settling_s"] + 10.0 * s["cfi"]
            figs[traj] = (round(s["tilt_settling_s"], 3), round(s["cfi"], 4),
                          round(s["peak_tau_v_nm"], 3), round(s["peak_tau_w_nm"], 3))
        else:
            worst = s.get("tilt_settling_after_jump_max_s") or 0.0
            cost += s["tilt_settling_release_s"] + worst + 10.0 * s["cfi"]
            figs[traj] = (round(s["tilt_settling_release_s"], 3), round(worst, 3),
                          round(s["cfi"], 4), round(s["peak_tau_v_nm"], 3),
                          round(s["peak_tau_w_nm"], 3))
    if verbose:
        print(f"K1 {k1:5.1f} K2 {k2:5.1f} phi {phi:4.2f}: cost {cost:8.3f} {figs}", flush=True)
    return cost


def main():
    best = None
    for k1, k2, phi in itertools.product((5.0, 10.0, 20.0), (21.0, 25.0, 30.0), (0.5, 1.0, 2.0)):
        c = evaluate(k1, k2, phi)
        if best is None or c < best[0]:
            best = (c, k1, k2, phi)
    print(f"best: K1 = {best[1]}, K2 = {best[2]}, phi1 = phi2 = {best[3]} (cost {best[0]:.3f})")


if __name__ == "__main__":
    main()
