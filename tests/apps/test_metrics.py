"""Metrics against hand-computed values on synthetic signals."""
import json
import math

import numpy as np
import pytest

from pytwip import metrics as M
from pytwip import paper as P


# ----------------------------------------------------------------- kanayama

def test_kanayama_hand_cases():
    # heading 0: body frame = inertial frame
    ex, ey, ed = M.kanayama_errors(0.0, 0.0, 0.0, 1.0, 2.0, 0.5)
    assert (ex, ey, ed) == pytest.approx((1.0, 2.0, 0.5), abs=1e-12)
    assert isinstance(ex, float)
    # heading +90 deg: a reference 1 m along +X is 1 m to the vehicle's right
    ex, ey, ed = M.kanayama_errors(0.0, 0.0, math.pi / 2, 1.0, 0.0, math.pi / 2)
    assert (ex, ey, ed) == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)
    # circle start of docs/model.md §3: (1.3, -0.3), delta0 = 2pi/3, ref (1, 0), pi/2
    ex, ey, ed = M.kanayama_errors(1.3, -0.3, 2 * math.pi / 3, 1.0, 0.0, math.pi / 2)
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    assert ex == pytest.approx(-0.3 * c + 0.3 * s, abs=1e-12)
    assert ey == pytest.approx(0.3 * s + 0.3 * c, abs=1e-12)
    assert ed == pytest.approx(-math.pi / 6, abs=1e-12)


def test_kanayama_angle_wrap():
    # delta_r - delta = -6 rad -> -6 + 2 pi
    _, _, ed = M.kanayama_errors(0, 0, 3.0, 0, 0, -3.0)
    assert ed == pytest.approx(2 * math.pi - 6.0, abs=1e-12)
    _, _, ed = M.kanayama_errors(0, 0, -3.0, 0, 0, 3.0)
    assert ed == pytest.approx(6.0 - 2 * math.pi, abs=1e-12)
    # the interval is (-pi, pi]: both +pi and -pi map to +pi
    _, _, ed = M.kanayama_errors(0, 0, 0.0, 0, 0, math.pi)
    assert ed == pytest.approx(math.pi, abs=1e-12)
    _, _, ed = M.kanayama_errors(0, 0, math.pi, 0, 0, 0.0)
    assert ed == pytest.approx(math.pi, abs=1e-12)
    assert M.wrap_pi(7 * math.pi) == pytest.approx(math.pi)
    assert M.wrap_pi(-7 * math.pi) == pytest.approx(math.pi)


def test_kanayama_vectorised_matches_scalar():
    rng = np.random.default_rng(1)
    a = rng.uniform(-10, 10, size=(6, 50))
    ex, ey, ed = M.kanayama_errors(*a)
    assert ex.shape == ey.shape == ed.shape == (50,)
    for i in range(0, 50, 7):
        sx, sy, sd = M.kanayama_errors(*a[:, i])
        assert (ex[i], ey[i], ed[i]) == pytest.approx((sx, sy, sd), abs=1e-12)
    assert np.all(ed > -math.pi) and np.all(ed <= math.pi)
    # error magnitude is frame independent
    np.testing.assert_allclose(np.hypot(ex, ey), np.hypot(a[3] - a[0], a[4] - a[1]), atol=1e-12)
    # broadcasting a scalar reference
    ex2, _, _ = M.kanayama_errors(a[0], a[1], a[2], 0.0, 0.0, 0.0)
    assert ex2.shape == (50,)


# ----------------------------------------------------------------- settling

T = np.linspace(0.0, 10.0, 10001)


def test_settling_exponential_two_percent_band():
    tau = 0.5
    s = np.exp(-T / tau)               # |s0| = 1 -> band 0.02 > floor
    assert M.settling_time(T, s, 0.01) == pytest.approx(tau * math.log(50.0), abs=1e-5)
    # sign of s0 does not matter
    assert M.settling_time(T, -s, 0.01) == pytest.approx(tau * math.log(50.0), abs=1e-5)


def test_settling_exponential_floor_band():
    tau = 0.5
    s = 0.2 * np.exp(-T / tau)         # 2 % of 0.2 = 0.004 < floor 0.01 -> band 0.01
    assert M.settling_time(T, s, 0.01) == pytest.approx(tau * math.log(20.0), abs=1e-5)
    # with no floor the 2 % band applies again
    assert M.settling_time(T, s, 0.0) == pytest.approx(tau * math.log(50.0), abs=1e-5)


def test_settling_interpolates_the_crossing():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    s = np.array([1.0, 1.0, 0.0, 0.0])
    # band 0.02; s falls linearly from 1 to 0 on [1, 2] -> crosses 0.02 at 1.98
    assert M.settling_time(t, s, 0.01) == pytest.approx(1.98, abs=1e-12)


def test_settling_oscillating_against_dense_brute_force():
    t = np.linspace(0.0, 8.0, 4001)
    s = 0.3 * np.exp(-0.8 * t) * np.cos(2 * math.pi * t)
    band = max(0.02 * 0.3, 0.01)
    tf = np.linspace(0.0, 8.0, 2_000_001)
    sf = 0.3 * np.exp(-0.8 * tf) * np.cos(2 * math.pi * tf)
    expected = tf[np.nonzero(np.abs(sf) > band)[0][-1]]
    assert M.settling_time(t, s, 0.01) == pytest.approx(expected, abs=2e-3)


def test_settling_edge_cases():
    assert M.settling_time(T, 0.005 * np.ones_like(T), 0.01) == 0.0     # never outside
    assert M.settling_time(T, np.zeros_like(T), 0.01) == 0.0
    # the band is around zero: a constant 1 never enters +/-2 % of 1 -> not settled
    assert M.settling_time(T, 1.0 + 0.0 * T, 0.0) == math.inf
    s = np.exp(-T)
    s[-1] = 0.5                                                        # outside at the end
    assert M.settling_time(T, s, 0.01) == math.inf
    s = np.exp(-T)
    s[5000] = np.nan                                                   # NaN counts as outside
    assert M.settling_time(T, s, 0.01) == pytest.approx(T[5001])
    assert math.isnan(M.settling_time(np.array([-1.0]), np.array([1.0]), 0.01))


def test_settling_ignores_negative_time():
    tau = 0.5
    t_pre = np.linspace(-2.0, -0.001, 200)
    t = np.concatenate([t_pre, T])
    s = np.concatenate([5.0 * np.ones_like(t_pre), 0.2 * np.exp(-T / tau)])
    # s(0) is the sample at t = 0 (0.2), not the held value 5 (which would make the band 0.1)
    assert M.settling_time(t, s, 0.01) == pytest.approx(tau * math.log(20.0), abs=1e-5)


# ---------------------------------------------------------------- overshoot

def test_overshoot_known_percent():
    t = np.arange(5.0)
    assert M.overshoot_pct(t, [1.0, 0.5, -0.3, -0.1, 0.0]) == pytest.approx(30.0)
    assert M.overshoot_pct(t, [-2.0, -0.5, 0.5, 0.1, 0.0]) == pytest.approx(25.0)


def test_overshoot_damped_cosine_analytic():
    # s = e^-t cos(pi t): first trough at tan(pi t) = -1/pi
    t = np.linspace(0.0, 6.0, 600001)
    s = np.exp(-t) * np.cos(math.pi * t)
    ts = 1.0 - math.atan(1.0 / math.pi) / math.pi
    expected = 100.0 * math.exp(-ts) * math.pi / math.sqrt(1.0 + math.pi ** 2)
    assert M.overshoot_pct(t, s) == pytest.approx(expected, rel=1e-6)
    assert M.overshoot_pct(t, -0.2 * s) == pytest.approx(expected, rel=1e-6)


def test_overshoot_none_and_zero_start():
    assert M.overshoot_pct(T, np.exp(-T)) == 0.0
    assert M.overshoot_pct(T, np.sin(T)) == 0.0        # s(0) = 0: defined as 0
    t = np.concatenate([[-1.0], T])
    s = np.concatenate([[-100.0], np.exp(-T)])          # held sample ignored
    assert M.overshoot_pct(t, s) == 0.0


# ---------------------------------------------------------------------- CFI

def _polar(d, phi=0.7):
    return d * math.cos(phi), d * math.sin(phi)


def test_cfi_linear_ramp_is_half():
    Tt = 20.0
    t = np.linspace(0.0, Tt, 1001)
    assert M.cfi(t, *_polar(1.0 - t / Tt)) == pytest.approx(0.5, abs=1e-12)
    # normalisation removes offset and scale
    assert M.cfi(t, *_polar(3.0 - 2.0 * t / Tt)) == pytest.approx(0.5, abs=1e-12)


def test_cfi_constant_then_zero():
    t = np.arange(5.0)
    d = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    # trapezoid: 1 (on [0,1]) + 0.5 (on [1,2]) over T = 4
    assert M.cfi(t, *_polar(d)) == pytest.approx(1.5 / 4.0, abs=1e-12)
    t = np.linspace(0.0, 10.0, 100001)
    d = np.where(t < 2.5, 0.7, 0.1)
    assert M.cfi(t, *_polar(d)) == pytest.approx(0.25, abs=2e-4)


def test_cfi_non_uniform_time_is_time_weighted():
    t = np.array([0.0, 0.1, 0.5, 2.0, 4.0])
    d = 1.0 - t / 4.0
    assert M.cfi(t, *_polar(d)) == pytest.approx(0.5, abs=1e-12)
    assert np.mean(d) > 0.6   # a sample mean would be wrong here


def test_cfi_ignores_negative_time_and_degenerate():
    Tt = 10.0
    t = np.linspace(0.0, Tt, 101)
    tt = np.concatenate([[-2.0, -1.0], t])
    d = np.concatenate([[100.0, 50.0], 1.0 - t / Tt])
    assert M.cfi(tt, *_polar(d)) == pytest.approx(0.5, abs=1e-12)
    assert math.isnan(M.cfi(t, *_polar(np.ones_like(t))))
    assert math.isnan(M.cfi(t[:1], [1.0], [0.0]))
    assert "max d - min d" in M.CFI_DEFINITION


# ---------------------------------------------------------------------- RMS

def test_rms_after_settling_on_sinusoid():
    t = np.linspace(0.0, 20.0, 200001)
    A = 0.3
    s = np.where(t < 4.0, 5.0, A * np.sin(2 * math.pi * t))
    assert M.rms(t, s, 4.0) == pytest.approx(A / math.sqrt(2.0), rel=1e-6)
    assert M.rms(t, s, 0.0) > 2.0
    assert math.isnan(M.rms(t, s, math.inf))
    assert M.peak_abs(t, s, 4.0) == pytest.approx(A, rel=1e-6)


# --------------------------------------------------------------- divergence

def test_divergence_detection():
    t = np.linspace(-1.0, 5.0, 601)
    th = np.where(t < 0, 2.0, 0.5 * t)              # held sample > pi/2 is ignored
    pos = np.zeros_like(t)
    dv, when, why = M.divergence(t, th, pos)
    first = t[(t >= 0) & (0.5 * t > math.pi / 2)][0]
    assert dv and why == "fell" and when == pytest.approx(first)
    th = 0.1 * np.ones_like(t)
    pos = np.where(t > 3.0, 2.5, 0.1)
    dv, when, why = M.divergence(t, th, pos)
    assert dv and why == "position_error" and when == pytest.approx(t[t > 3.0][0])
    assert M.divergence(t, th, pos, max_pos_err_m=3.0) == (False, None, None)
    th[400] = np.nan
    assert M.divergence(t, th, 0 * pos)[2] == "non_finite"
    # no reference (NaN position error: the firmware left TRACK) is not a divergence
    th[400] = 0.1
    gap = np.where((t > 2.0) & (t < 4.0), np.nan, 0.1)
    assert M.divergence(t, th, gap) == (False, None, None)
    th[450] = 2.0                                       # but a fall during the gap is
    assert M.divergence(t, th, gap)[2] == "fell"


# ---------------------------------------------------------------- summarize

def _log(n=4001, t_end=20.0, t_pre=0.5):
    """Synthetic log with analytic signals (no controller)."""
    t = np.concatenate([np.linspace(-t_pre, -t_pre / 10, 10), np.linspace(0.0, t_end, n)])
    tp = np.clip(t, 0.0, None)
    w = 0.5
    xr, yr = np.cos(w * tp), np.sin(w * tp)
    dr = w * tp + math.pi / 2
    ex = 0.5 * np.exp(-tp / 0.4)
    ey = 0.2 * np.exp(-tp / 0.8)
    ed = -0.5 * np.exp(-tp / 0.3)
    delta = dr - ed
    # place the vehicle so that its Kanayama errors are exactly (ex, ey, ed)
    c, s = np.cos(delta), np.sin(delta)
    dx, dy = ex * c - ey * s, ex * s + ey * c      # = xr - x, yr - y
    th = 0.2 * np.exp(-tp) * np.cos(math.pi * tp)
    log = {
        "t_s": t, "x_m": xr - dx, "y_m": yr - dy, "delta_rad": delta,
        "v_mps": 0.5 + 0 * t, "w_radps": w + 0 * t, "theta_rad": th,
        "theta_rate_radps": np.gradient(th, t),
        "est_x_m": xr - dx + 0.01, "est_y_m": yr - dy, "est_delta_rad": delta,
        "est_v_mps": 0.5 + 0 * t, "est_w_radps": w + 0 * t, "est_theta_rad": th + 0.002,
        "est_theta_rate_radps": np.gradient(th, t),
        "ref_x_m": xr, "ref_y_m": yr, "ref_delta_rad": dr, "ref_v_mps": 0.5 + 0 * t,
        "ref_w_radps": w + 0 * t, "e_x_m": ex, "e_y_m": ey, "e_delta_rad": ed,
        "tau_l_nm": 0.1 * np.sin(tp), "tau_r_nm": -0.3 * np.exp(-tp),
        "s1": 0 * t, "s2": 0 * t, "v_d_mps": 0.5 + 0 * t, "w_d_radps": w + 0 * t,
        "mode": np.where(t < 0, 1.0, 2.0),
    }
    log["tau_v_nm"] = log["tau_l_nm"] + log["tau_r_nm"]
    log["tau_w_nm"] = log["tau_r_nm"] - log["tau_l_nm"]
    return log


def test_summary_figures_hand_computed():
    log = _log()
    s = M.summarize(log, traj="circle", ctrl="2S-B", profile="paper", duration_s=20.0,
                    wall_s=4.0)
    assert s["ex_settling_s"] == pytest.approx(0.4 * math.log(50.0), abs=1e-3)
    assert s["ey_settling_s"] == pytest.approx(0.8 * math.log(20.0), abs=1e-3)
    assert s["edelta_settling_s"] == pytest.approx(0.3 * math.log(50.0), abs=1e-3)
    assert s["ex_band_m"] == pytest.approx(0.01) and s["edelta_band_rad"] == pytest.approx(0.01)
    ts = 1.0 - math.atan(1.0 / math.pi) / math.pi
    assert s["tilt_overshoot_pct"] == pytest.approx(
        100 * math.exp(-ts) * math.pi / math.sqrt(1 + math.pi ** 2), rel=1e-3)
    assert s["ex_overshoot_pct"] == 0.0
    assert s["rms_from_s"] == pytest.approx(s["ey_settling_s"])
    assert s["rms_window"] == "after e_x/e_y settling"
    assert s["diverged"] is False
    # simulated span includes the 0.5 s hold before release: 20.5 s in 4 s of wall time
    assert s["simulated_s"] == pytest.approx(20.5)
    assert s["realtime_factor"] == pytest.approx(20.5 / 4.0)
    # estimator: constant 1 cm in x, 0.002 rad in theta
    assert s["est_rms_pos_err_m"] == pytest.approx(0.01, rel=1e-9)
    assert s["est_rms_theta_err_rad"] == pytest.approx(0.002, rel=1e-9)
    assert s["peak_tau_r_nm"] == pytest.approx(0.3)
    # max |theta| after tilt settling is inside the band, and below the whole-run max 0.2
    assert s["max_abs_tilt_rad"] == pytest.approx(0.2)
    assert 0.0 < s["max_abs_tilt_after_settling_rad"] <= s["tilt_band_rad"] + 1e-12
    assert s["n_samples"] == 4001


def test_summary_rms_inertial_after_settling():
    log = _log()
    t = log["t_s"]
    A, om = 0.05, 2.0
    # replace the inertial errors by sinusoids, keep the Kanayama columns
    log["x_m"] = log["ref_x_m"] + A * np.sin(om * t)
    log["y_m"] = log["ref_y_m"] + 2 * A * np.cos(om * t)
    s = M.summarize(log)
    # the window holds the samples at t >= rms_from_s (the interpolated settling time)
    t0, t1 = t[t >= s["rms_from_s"]][0], 20.0

    def ms_sin(a, b):   # mean of sin^2(om t) over [a, b]
        return 0.5 - (math.sin(2 * om * b) - math.sin(2 * om * a)) / (4 * om * (b - a))
    assert s["rms_x_m"] == pytest.approx(A * math.sqrt(ms_sin(t0, t1)), rel=1e-5)
    assert s["rms_y_m"] == pytest.approx(2 * A * math.sqrt(1 - ms_sin(t0, t1)), rel=1e-5)
    assert s["rms_x_full_m"] == pytest.approx(A * math.sqrt(ms_sin(0.0, t1)), rel=1e-5)
    assert s["max_abs_x_err_m"] == pytest.approx(A, rel=1e-4)
    # explicit window
    s2 = M.summarize(log, rms_from_s=10.0)
    assert s2["rms_x_m"] == pytest.approx(A * math.sqrt(ms_sin(10.0, t1)), rel=1e-5)
    # within-0.1 m fraction: |d| = A sqrt(sin^2 + 4 cos^2) < 0.1 <=> cos^2 < 1 -> almost all
    d = np.hypot(A * np.sin(om * t), 2 * A * np.cos(om * t))[t >= 0]
    assert s["frac_within_0p1m"] == pytest.approx(np.mean(d < 0.1))


def test_summary_json_safe_with_divergence_and_nan():
    log = _log()
    t = log["t_s"]
    log["theta_rad"] = np.where(t > 3.0, 2.0, log["theta_rad"])     # falls at t = 3
    log["tau_v_nm"] = np.where(t > 3.5, np.nan, log["tau_v_nm"])
    log["e_x_m"] = np.where(t > 3.0, 1.0, log["e_x_m"])              # never settles
    s = M.summarize(log, traj="circle", ctrl="P-D", profile="paper", duration_s=20.0)
    txt = json.dumps(s, allow_nan=False)
    back = json.loads(txt)
    assert back["diverged"] is True and back["diverged_reason"] == "fell"
    assert back["diverged_at_s"] == pytest.approx(t[t > 3.0][0])
    assert back["tilt_settling_s"] is None and back["ex_settling_s"] is None
    assert back["rms_x_m"] is None and back["max_abs_tilt_after_settling_rad"] is None
    assert back["peak_tau_v_nm"] is None       # inf (non-finite torque) -> null
    assert back["wall_s"] is None and back["realtime_factor"] is None
    for k in ("traj", "ctrl", "profile", "duration_s", "diverged", "tilt_settling_s",
              "tilt_overshoot_pct", "ex_settling_s", "ey_settling_s", "edelta_settling_s",
              "cfi", "rms_x_m", "rms_y_m", "max_abs_tilt_after_settling_rad",
              "peak_tau_v_nm", "peak_tau_w_nm", "wall_s", "realtime_factor",
              "ex_overshoot_pct", "ey_overshoot_pct", "edelta_overshoot_pct"):
        assert k in back


def test_summary_computes_kanayama_if_missing():
    log = _log()
    full = M.summarize(log)
    for k in ("e_x_m", "e_y_m", "e_delta_rad"):
        del log[k]
    part = M.summarize(log)
    for k in ("ex_settling_s", "ey_settling_s", "edelta_settling_s", "cfi"):
        assert part[k] == pytest.approx(full[k], abs=1e-9)


def test_summary_rejects_bad_logs():
    log = _log()
    del log["theta_rad"]
    with pytest.raises(KeyError):
        M.summarize(log)
    log = _log()
    log["x_m"] = log["x_m"][:-1]
    with pytest.raises(ValueError):
        M.summarize(log)


def test_csv_roundtrip(tmp_path):
    log = _log(n=101)
    p = tmp_path / "log.csv"
    M.write_log_csv(log, p)
    back = M.read_log_csv(p)
    assert list(back) == list(log)
    for k in log:
        np.testing.assert_array_equal(back[k], np.asarray(log[k], dtype=float))


# ---------------------------------------------------------- paper & format

def test_paper_numbers_encoded():
    c = P.numbers_for("circle", "2s-b")
    assert c["simulation"]["tilt_settling_s"].value == 1.55
    assert c["simulation"]["tilt_settling_s"].relation == "≈"
    assert c["simulation"]["ex_settling_s"].value == 0.95
    # the experiment's figures are set beside our steady-state window
    assert c["experiment"]["steady_rms_x_m"].value == 0.1036
    assert c["experiment"]["steady_rms_y_m"].value == 0.0841
    assert c["experiment"]["steady_max_abs_tilt_rad"].value == pytest.approx(
        1.5 * math.pi / 180)
    # the hexagon's tilt figures are release transients
    h = P.numbers_for("hexagon", "2S-B")["simulation"]
    assert "tilt_settling_s" not in h and h["tilt_settling_release_s"].value == 2.3
    assert P.numbers_for("circle", "P-D")["simulation"]["tilt_settling_s"].value == 7.06
    assert P.numbers_for("circle", "PD")["simulation"]["ex_settling_s"].value == 4.44
    for tr in ("trifolium", "hexagon"):
        for ct in ("P-D", "P-B"):
            assert P.numbers_for(tr, ct)["simulation"]["diverged"].relation == "diverges"
    tri = P.SIMULATION
    assert tri[("trifolium", "S-D")]["tilt_settling_s"].value == 2.3
    assert tri[("trifolium", "S-B")]["tilt_settling_s"].value == 4.37
    assert tri[("trifolium", "S-B")]["peak_tau_w_nm"].relation == "<"
    assert tri[("trifolium", "2S-D")]["peak_tau_w_nm"].value == 20.0
    assert tri[("hexagon", "2S-B")]["tilt_settling_release_s"].value == 2.3
    assert tri[("hexagon", "S-D")]["tilt_settling_release_s"].value == 3.3
    assert tri[("hexagon", "2S-D")]["ey_settling_s"].value == 7.0
    assert P.numbers_for("circle", "S-D")["simulation"] == {}
    json.dumps(P.as_json(), allow_nan=False, ensure_ascii=False)
    # every key used by the paper table exists in a summary
    keys = set(M.summarize(_log()))
    for table in (P.SIMULATION, P.EXPERIMENT):
        for figs in table.values():
            assert set(figs) <= keys


def test_format_summary_shows_paper_beside_ours():
    s = M.summarize(_log(), traj="circle", ctrl="2S-B", profile="paper", duration_s=20.0,
                    wall_s=2.05)
    txt = M.format_summary(s, P.numbers_for("circle", "2S-B"))
    lines = txt.splitlines()
    tilt = next(line for line in lines if line.strip().startswith("tilt settling"))
    assert f"{s['tilt_settling_s']:.2f}" in tilt and "paper sim ≈ 1.55 s" in tilt
    exp_tilt = next(line for line in lines if line.strip().startswith("tilt settling into"))
    assert "paper exp ≈ 3.50 s" in exp_tilt and "paper exp" not in tilt
    exl = next(line for line in lines if line.strip().startswith("e_x settling"))
    assert f"{s['ex_settling_s']:.2f}" in exl and "0.95 s" in exl
    # the experiment's RMS errors beside our steady-state ones (t >= 10 s), not
    # beside the after-settling ones
    rmsx = next(line for line in lines if "RMS x - x_r (steady state)" in line)
    assert "[m]" in rmsx and "paper exp 0.1036 m" in rmsx
    assert f"{s['steady_rms_x_m']:.4f}" in rmsx
    rmsy = next(line for line in lines if "RMS y - y_r (steady state)" in line)
    assert "0.0841" in rmsy
    after = next(line for line in lines if "RMS x - x_r (after e_x/e_y settling)" in line)
    assert "paper" not in after
    assert "steady-state window: t >= 10 s after release" in txt
    assert M.CFI_DEFINITION in txt
    assert "realtime factor 10.0x" in txt
    # default lookup gives the same text
    assert M.format_summary(s) == txt
    # a case without paper numbers has none, but still the CFI definition
    s2 = dict(s, traj="circle", ctrl="S-D")
    t2 = M.format_summary(s2)
    assert "paper sim" not in t2 and "paper exp" not in t2 and M.CFI_DEFINITION in t2


def test_format_summary_divergence_and_not_settled():
    log = _log()
    t = log["t_s"]
    log["theta_rad"] = np.where(t > 3.0, 2.0, log["theta_rad"])
    s = M.summarize(log, traj="trifolium", ctrl="P-D", profile="paper")
    txt = M.format_summary(s)
    assert "DIVERGED at t = " in txt and "fell" in txt
    assert "paper sim: diverges" in txt
    tilt = next(line for line in txt.splitlines() if line.strip().startswith("tilt settling"))
    assert "not settled" in tilt


def test_reference_jumps_and_segment_settling():
    """A hand-made hexagon-like log: heading jumps at t = 4 and 8 s; the tilt
    decays from 0.2 rad after release and is kicked to 0.1 rad at each jump."""
    from pytwip.metrics import reference_jumps, segment_settling
    dt = 0.001
    t = np.arange(-0.5, 12.0, dt)
    ref_delta = np.where(t < 4, 0.0, np.where(t < 8, np.pi / 3, 2 * np.pi / 3))
    tau = 0.25
    theta = np.where(t < 0, 0.2, 0.2 * np.exp(-np.clip(t, 0, None) / tau))
    for tj in (4.0, 8.0):
        theta = theta + np.where(t >= tj, 0.1 * np.exp(-(t - tj) / tau), 0.0)
    jumps = reference_jumps(t, ref_delta)
    assert jumps == pytest.approx([4.0, 8.0], abs=dt)
    seg = segment_settling(t, theta, jumps, 0.01)
    # release: band 0.01 (floor) from 0.2 → tau ln(20); after a jump: 0.1 → tau ln(10)
    assert seg[0] == pytest.approx(tau * np.log(20), abs=2e-3)
    assert seg[1] == pytest.approx(tau * np.log(10), abs=2e-3)
    assert seg[2] == pytest.approx(tau * np.log(10), abs=2e-3)
    # a continuous heading (circle) has no jumps
    assert reference_jumps(t, 0.5 * t).size == 0
    log = {"t_s": t, "x_m": 0 * t, "y_m": 0 * t, "theta_rad": theta, "ref_x_m": 0 * t,
           "ref_y_m": 0 * t, "ref_delta_rad": ref_delta, "delta_rad": ref_delta}
    s = M.summarize(log, traj="hexagon", ctrl="2S-B", profile="paper", duration_s=12, wall_s=1)
    assert s["n_reference_jumps"] == 2
    assert s["tilt_settling_release_s"] == pytest.approx(seg[0], abs=1e-9)
    assert s["tilt_settling_after_jump_max_s"] == pytest.approx(max(seg[1:]), abs=1e-9)
    assert s["tilt_peak_after_jumps_rad"] == pytest.approx(0.1 + 0.2 * np.exp(-4 / tau), abs=1e-3)
    # over the whole run the last kick sets the crossing (8 + tau ln 10), but the run
    # ends 3.42 s later, no longer than the stay between the two kicks (4.58 .. 8 s)
    # that ended outside the band: the whole run does not show a settling
    assert s["tilt_settling_s"] is None and s["settled"]["tilt_settling_s"] is False
    assert "after an earlier stay of 3.42 s" in s["not_settled_why"]["tilt_settling_s"]
    # a longer final stay shows it
    keep = t < 12.0
    t2 = np.concatenate([t[keep], np.arange(12.0, 13.0, dt)])
    th2 = np.concatenate([theta[keep], 0.1 * np.exp(-(np.arange(12.0, 13.0, dt) - 8.0) / tau)])
    rd2 = np.concatenate([ref_delta[keep], np.full(t2.size - keep.sum(), 2 * np.pi / 3)])
    z = 0 * t2
    s2 = M.summarize({"t_s": t2, "x_m": z, "y_m": z, "theta_rad": th2, "ref_x_m": z,
                      "ref_y_m": z, "ref_delta_rad": rd2, "delta_rad": rd2})
    assert s2["tilt_settling_s"] == pytest.approx(8 + tau * np.log(10), abs=2e-3)


def test_experiment_tilt_criterion_in_summary():
    """The paper experiment's criterion: settled once the tilt stays within ±1.5°."""
    t = np.arange(0.0, 10.0, 0.001)
    theta = 0.2 * np.exp(-t / 0.5) + 0.015 * np.sin(2 * np.pi * t)   # never inside 0.01 rad
    z = 0 * t
    log = {"t_s": t, "x_m": z, "y_m": z, "theta_rad": theta, "ref_x_m": z, "ref_y_m": z,
           "delta_rad": z, "ref_delta_rad": z}
    s = M.summarize(log, traj="circle", ctrl="2S-B", profile="realistic", duration_s=10, wall_s=1)
    # the 0.01 rad band: the last crossing into it is at the very end, which is
    # not settling (it used to be reported as a settling time of ~9.9 s)
    assert s["tilt_settling_s"] is None and s["settled"]["tilt_settling_s"] is False
    assert s["not_settled_why"]["tilt_settling_s"].startswith("inside the band only for the last")
    want = M.settling_time(t, theta, math.radians(1.5))
    assert s["tilt_settling_1p5deg_s"] == pytest.approx(want) and 0.5 < want < 2.0


def _longest_earlier_stay_by_walking(t, inside):
    """The longest stay inside the band that ended with the signal leaving it,
    by walking the samples one by one (the definition, written plainly)."""
    best, enter = 0.0, (t[0] if inside[0] else None)
    for k in range(1, len(t)):
        if inside[k] and not inside[k - 1]:
            enter = t[k]
        elif not inside[k] and inside[k - 1] and enter is not None:
            best = max(best, t[k] - enter)
            enter = None
    return best


@pytest.mark.parametrize("seed", range(40))
def test_settling_earlier_stays_against_a_sample_walk(seed):
    """_settling_raw's longest earlier stay (the dwell rule's comparison) equals
    a sample-by-sample walk on random in/out patterns, starting inside or
    outside, ending inside or outside, with uneven time steps."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 200))
    t = np.cumsum(rng.uniform(0.001, 0.02, n))
    t -= t[0]
    s = np.where(rng.random(n) < rng.uniform(0.2, 0.8), 0.0, 1.0)   # 0 inside, 1 outside
    s[0] = float(rng.integers(0, 2)) if n > 2 else s[0]
    _, _, stay = M._settling_raw(t, s, floor=0.5)
    inside = np.abs(s) <= M.settling_band(s[0], 0.5)
    if inside.all():
        assert stay == 0.0
    else:
        assert stay == pytest.approx(_longest_earlier_stay_by_walking(t, inside), abs=1e-15)
