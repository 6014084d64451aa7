"""Closed loop through the whole firmware (sensing, estimation, 2S-B) against
the simulated vehicle in the paper profile — the targets of issue 2.

Settling times follow docs/model.md §4 (last time outside ±max(2 % of |s(0)|,
0.01 rad / 0.01 m)). The hexagon's 60° heading jumps kick the tilt out of that
band at every vertex, so for it the release transient (before the first
vertex) is what the paper's 2.3 s is compared with; the vertices are tested
separately (each one re-settles long before the next)."""
import math

import numpy as np
import pytest

from hil_sim.runner import run_sil
from pytwip.firmware import Firmware
from twiptest import outer_lag_scale

TAU_MAX = Firmware().get_param("CTRL_TAU_MAX")


@pytest.fixture(scope="module")
def runs():
    return {traj: run_sil(traj, "2S-B") for traj in ("circle", "trifolium", "hexagon")}


@pytest.fixture(scope="module")
def runs_by_ctrl(runs):
    """(traj, ctrl) -> run: 2S-B (the default, shared with ``runs``) and 2S-D."""
    out = {(traj, "2S-B"): r for traj, r in runs.items()}

    def get(traj, ctrl):
        if (traj, ctrl) not in out:
            out[(traj, ctrl)] = run_sil(traj, ctrl)
        return out[(traj, ctrl)]
    return get


def pos_err(log):
    return np.hypot(log["x_m"] - log["ref_x_m"], log["y_m"] - log["ref_y_m"])


@pytest.mark.slow
@pytest.mark.parametrize("traj", ["circle", "trifolium", "hexagon"])
def test_no_divergence_and_torques_within_limit(runs, traj):
    r = runs[traj]
    s, log = r.summary, r.log
    assert not s["diverged"]
    assert s["t_end_s"] == pytest.approx(s["duration_s"], abs=0.01)   # ran to the end
    assert np.nanmax(np.abs(log["tau_l_nm"])) <= TAU_MAX + 1e-6
    assert np.nanmax(np.abs(log["tau_r_nm"])) <= TAU_MAX + 1e-6
    t = log["t_s"]
    assert np.all(log["mode"][t >= 0] == 2)                               # TRACK throughout
    assert np.all(log["mode"][t < 0] == 0)                                # IDLE while held


@pytest.mark.slow
def test_circle_meets_paper_targets(runs):
    s, log = runs["circle"].summary, runs["circle"].log
    assert s["tilt_settling_s"] <= 1.55                  # paper: 1.55 s
    assert s["ex_settling_s"] <= 8.0 and s["ey_settling_s"] <= 8.0
    assert s["rms_x_m"] < 0.005 and s["rms_y_m"] < 0.005
    t = log["t_s"]
    assert pos_err(log)[t > 8].max() < 0.01
    assert np.abs(log["theta_rad"][t > 2]).max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", ["2S-B", "2S-D"])
def test_hexagon_release_transient_and_vertices(runs_by_ctrl, ctrl):
    r = runs_by_ctrl("hexagon", ctrl)
    s, log = r.summary, r.log
    assert s["n_reference_jumps"] == 12                  # two laps: vertices at 4, 8, ..., 48 s
    assert s["tilt_settling_release_s"] <= 2.3           # paper: 2.3 s
    assert s["tilt_settling_after_jump_max_s"] <= 1.5    # each vertex re-settles within 1.5 s
    assert s["tilt_peak_after_jumps_rad"] < 0.2
    t = log["t_s"]
    # tracking: back within 3 cm of the path before each vertex (set on D's loop; B's
    # smaller lambda2 lags by outer_lag_scale more: 2.6 cm before most vertices, 1.6 with D)
    for k in range(2, 12):
        w = (t > 4 * k - 0.2) & (t < 4 * k - 0.01)
        assert pos_err(log)[w].max() < 0.03 * outer_lag_scale(ctrl), k
    assert np.abs(log["theta_rad"][(t > 43) & (t < 44)]).max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", ["2S-B", "2S-D"])
def test_trifolium_tracks(runs_by_ctrl, ctrl):
    r = runs_by_ctrl("trifolium", ctrl)
    s, log = r.summary, r.log
    t = log["t_s"]
    # 12 s was set on D's loop (9.7 s); B's errors decay at its smaller lambda2 (12.5 s)
    ts_max = 12 * outer_lag_scale(ctrl)
    assert s["ex_settling_s"] <= ts_max and s["ey_settling_s"] <= ts_max
    assert pos_err(log)[t > 12].max() < 0.05
    # the path's own accelerations need ~0.011 rad of lean; nothing beyond that
    assert np.abs(log["theta_rad"][t > 8]).max() < 0.02


@pytest.mark.slow
def test_estimator_follows_truth(runs):
    for traj, r in runs.items():
        s = r.summary
        assert s["est_rms_pos_err_m"] < 0.01, traj
        assert s["est_rms_theta_err_rad"] < 0.005, traj
        assert s["est_rms_delta_err_rad"] < 0.01, traj


def test_runs_are_deterministic():
    a = run_sil("circle", duration_s=3)
    b = run_sil("circle", duration_s=3)
    for k in ("theta_rad", "x_m", "tau_l_nm", "est_x_m"):
        assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k


@pytest.mark.slow
def test_model_mismatch_still_balances():
    """A vehicle 30 % heavier than the controller's model still tracks the circle."""
    from hil_sim.plant import PlantParams
    r = run_sil("circle", duration_s=15, plant_params=PlantParams().with_overrides({"m": 2.6}))
    assert not r.summary["diverged"]
    assert r.summary["tilt_settling_s"] < 5
