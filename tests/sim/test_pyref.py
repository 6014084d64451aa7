"""hil_sim.pyref, the pure-Python reference loop of ``pytwip bench``, really
closes the loop: it balances from the 0.2 rad start and tracks the path on the
realistic world (so its speed comparison with the compiled loop is honest).
Measured (seed 0): hexagon path error RMS 0.053 m, max 0.20 m (the corners)
after 10 s, peak tilt 0.549 rad (a vertex); circle RMS 0.039 m, max 0.060 m,
peak tilt 0.023 rad after 2 s. The firmware in the same world (run_sil,
link none): hexagon RMS 0.054 m, peak tilt 0.551 rad; circle 0.039 m, 0.022
rad: the port is faithful, not only stable."""
import numpy as np
import math

import pytest

from hil_sim.pyref import run_pyref, tracking_errors
from hil_sim.runner import run_sil


@pytest.mark.slow
@pytest.mark.parametrize("traj,rms_max,max_max,tilt_max",
                         [("hexagon", 0.10, 0.35, 0.65), ("circle", 0.08, 0.15, 0.05)])
def test_pyref_balances_and_tracks_like_the_firmware(traj, rms_max, max_max, tilt_max):
    r = run_pyref(traj)
    assert not r["fell"]
    L = r["log"]
    assert L["t_s"][-1] >= 29.9                          # ran the whole duration
    tilt = max(abs(th) for t, th in zip(L["t_s"], L["theta_rad"]) if t >= 2.0)
    assert tilt < tilt_max                               # upright after the release
    e = tracking_errors(r, t_from_s=10.0)
    assert e["n"] > 3000
    assert e["rms_m"] < rms_max and e["max_m"] < max_max
    # the EKF used the UWB ranges (most accepted, a few gated)
    assert r["ekf_ranges_accepted"] > 1000 and r["ekf_ranges_gated"] < r["ekf_ranges_accepted"] / 5
    est = [math.hypot(x - ex, y - ey) for x, y, ex, ey in
           zip(L["x_m"], L["y_m"], L["est_x_m"], L["est_y_m"])]
    assert sum(est) / len(est) < 0.1
    # and close to the firmware's own closed loop in the same world
    fw = run_sil(traj, profile="realistic", link="none").log
    run = fw["t_s"] >= 10.0
    fw_rms = float(np.sqrt(np.nanmean(np.hypot(fw["x_m"] - fw["ref_x_m"],
                                               fw["y_m"] - fw["ref_y_m"])[run] ** 2)))
    fw_tilt = float(np.nanmax(np.abs(fw["theta_rad"][fw["t_s"] >= 2.0])))
    assert abs(e["rms_m"] - fw_rms) < 0.2 * fw_rms
    assert abs(tilt - fw_tilt) < 0.2 * fw_tilt


def test_pyref_without_the_controller_gains_falls():
    """Sanity: the tracking is the controller's doing (no tilt gain: it falls)."""
    from hil_sim.pyref import firmware_config

    cfg = firmware_config("circle")
    cfg["CTRL_C3"] = 0.0
    cfg["STV_K2"] = 0.0
    cfg["STV_K1_INIT"] = cfg["STV_K1_MIN"] = cfg["STV_K1_MAX"] = 0.0
    r = run_pyref("circle", duration_s=5.0, config=cfg)
    assert r["fell"]
