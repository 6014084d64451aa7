"""What `pytwip sil` prints agrees with summary.json, and the figures it prints
mean what they say: like beside like, 'not settled' when a signal did not
settle, a stated steady-state window, floats printed for people."""
import json
import math
import re
import socket
import threading
import time

import numpy as np
import pytest

from hil_sim.runner import run_sil
from pytwip import compare as cmp
from pytwip import metrics as M
from pytwip.cli import main

NEVER = "the vehicle was never released"
LONG_FLOAT = re.compile(r"\d\.\d{7,}")          # e.g. 0.20500000000000002


def _sil(tmp_path, capsys, *args):
    out = tmp_path / "run"
    rc = main(["sil", "--no-plot", "--out", str(out), *args])
    captured = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    return rc, captured.out, captured.err, summary


def _duration_line(stdout):
    return next(line for line in stdout.splitlines() if line.strip().startswith("duration "))


def test_released_run_says_nothing_about_never_being_released(tmp_path, capsys):
    rc, out, err, s = _sil(tmp_path, capsys, "--traj", "hexagon", "--duration", "2")
    assert s["released"] is True and s["ended_by"] == "duration" and s["diverged"] is False
    assert NEVER not in out and NEVER not in err
    assert f"ended by {s['ended_by']}" in _duration_line(out)
    assert "  diverged: no" in out.splitlines()
    assert f"released {s['link']['release_at_boot_s']:.3f} s after boot" in out
    assert not LONG_FLOAT.search(out), LONG_FLOAT.search(out)


def test_diverged_run_prints_the_time_of_summary_json_readably(tmp_path, capsys):
    # P-D with the Ziegler-Nichols gains (tools/tuning/ziegler_nichols.py's ZN_PARAMS)
    # falls soon after the release; the LQR defaults balance
    zn = {"CTRL_P_KP": 2.56678, "CTRL_P_KI": 46.2121, "CTRL_P_KD": 0.035642,
          "CTRL_P_VKP": 0.001, "CTRL_P_VKI": 2.51189, "CTRL_P_WKP": 0.0143285,
          "CTRL_P_WKI": 0.0405217}
    sets = [a for k, v in zn.items() for a in ("--set", f"{k}={v}")]
    rc, out, err, s = _sil(tmp_path, capsys, "--traj", "circle", "--ctrl", "P-D",
                           "--profile", "paper", "--duration", "3", *sets)
    assert s["released"] is True and s["diverged"] is True
    assert NEVER not in out
    line = next(ln for ln in out.splitlines() if "DIVERGED" in ln)
    assert line.strip() == (f"DIVERGED at t = {M.fmt_num(s['diverged_at_s'])} s "
                            f"({s['diverged_reason']})")
    assert float(line.split("=")[1].split()[0]) == pytest.approx(s["diverged_at_s"], abs=5e-4)
    assert f"ended by {s['ended_by']}" in _duration_line(out)
    assert not LONG_FLOAT.search(out), LONG_FLOAT.search(out)


def _free_port():
    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        return sk.getsockname()[1]


@pytest.mark.slow
def test_unreleased_run_says_so_and_agrees_with_summary_json(tmp_path, capsys):
    port = _free_port()

    def idle_client():                      # connects and never arms the vehicle
        for _ in range(200):
            try:
                sk = socket.create_connection(("127.0.0.1", port), timeout=1)
                break
            except OSError:
                time.sleep(0.05)
        else:
            return
        time.sleep(4.0)
        sk.close()

    th = threading.Thread(target=idle_client, daemon=True)
    th.start()
    rc, out, err, s = _sil(tmp_path, capsys, "--traj", "circle", "--gcs",
                           f"tcp:127.0.0.1:{port}", "--wait-timeout", "1")
    th.join(10)
    assert s["released"] is False and s["ended_by"] == "wait_timeout"
    assert f"{NEVER} (armed in BALANCE/TRACK); ended by wait_timeout" in out
    assert "never released" in out.split("link:")[1].splitlines()[0]
    assert rc == 1


# ------------------------------------------------------------ like with like

def test_hexagon_summary_sets_the_paper_tilt_beside_the_release_transient():
    r = run_sil("hexagon", profile="paper", link="none", duration_s=9.0)
    s = r.summary
    assert s["n_reference_jumps"] >= 1
    lines = M.format_summary(s).splitlines()
    whole = next(ln for ln in lines if "tilt settling over the whole run" in ln)
    release = next(ln for ln in lines if "tilt settling of the release transient" in ln)
    assert "paper" not in whole
    assert "paper sim ≈ 2.30 s" in release
    assert f"{s['tilt_settling_release_s']:.2f}" in release
    # compare: the paper's hexagon figure is judged against the release transient
    fig = cmp._paper.SIMULATION[("hexagon", "2S-B")]["tilt_settling_release_s"]
    verdict, ours = cmp.figure_verdict(s, "tilt_settling_release_s", fig)
    assert ours == f"{s['tilt_settling_release_s']:.2f} s"
    assert cmp.paper_cell("hexagon", "2S-B") == "θ ts rel ≈ 2.30 s"


def test_realistic_circle_settling_and_a_noise_crossing_is_not_a_settling_time():
    """The realistic circle's tilt used to be noise inside and outside the 0.01 rad
    band; its last crossing into it, 0.2 s before the end, used to print as a
    settling time of 29.8 s. With the estimator's scale states and the stand's
    longer UWB calibration (docs/firmware.md) this run's tilt stays inside the band
    from 3.3 s on: a settling time by the definition, which is checked here; the
    noise-crossing rule is tests below (test_settling_needs_the_dwell_before_the_end)
    and its report is checked on this summary with that outcome."""
    # (the paper's raw circle, REF_MODE = 0, where the 3.5 s below was measured;
    # and the ideal actuator, motor.model 0, the world the 1.5 deg settling below
    # was checked in)
    r = run_sil("circle", profile="realistic", params={"REF_MODE": 0.0},
                sensor_overrides={"motor.model": 0})
    s = r.summary
    t, th = r.log["t_s"], r.log["theta_rad"]
    ts01 = s["tilt_settling_s"]
    assert s["settled"]["tilt_settling_s"] is True and 0 < ts01 < t[-1] - 1.0
    assert np.abs(th[t >= ts01]).max() <= 0.01 < np.abs(th[(t >= 0) & (t < ts01)]).max()
    why = "outside the band at the end"
    ns = dict(s, tilt_settling_s=None, settled=dict(s["settled"], tilt_settling_s=False),
              not_settled_why=dict(s["not_settled_why"], tilt_settling_s=why))
    line = next(ln for ln in M.format_summary(ns).splitlines()
                if ln.strip().startswith("tilt settling [s]"))
    assert f"not settled ({why})" in line
    assert cmp.table_rows([cmp.RunResult("circle", "2S-B", dict(ns, error=None), None,
                                         0.0)])[0]["theta_settling_s"] == "n.s."
    # the experiment's +/-1.5 deg criterion does settle, and says so: from its
    # settling time on the tilt stays in the band. (The paper experiment's 3.5 s is
    # tests/system/test_realistic.py's, seeds 1-5. This seed-0 run settled at 1.2 s
    # before docs/model.md §5.12's errors; with them one excursion to 1.54 deg at
    # 11.8 s made it 11.85 s, a legitimate settling time: the bound was seed-picked.
    # With STV_K2 45 and the hard defaults but the ideal actuator: 0.50 s; in the
    # gearmotor world, motor.model 1, this seed's tilt swings +-25 deg to the end.)
    assert s["settled"]["tilt_settling_1p5deg_s"] is True
    ts = s["tilt_settling_1p5deg_s"]
    t, th = r.log["t_s"], r.log["theta_rad"]
    assert 0 < ts < t[-1] - 1.0
    assert np.abs(th[t >= ts]).max() <= math.radians(1.5)
    assert np.abs(th[(t >= 0) & (t < ts)]).max() > math.radians(1.5)
    # ... and the steady-state figures exist for this realistic run
    assert s["steady_from_s"] == M.STEADY_FROM_S == 10.0
    for k in ("steady_rms_x_m", "steady_rms_y_m", "steady_rms_pos_m", "steady_max_abs_tilt_rad"):
        assert s[k] is not None and s[k] > 0, k
    assert s["steady_rms_pos_m"] == pytest.approx(
        math.hypot(s["steady_rms_x_m"], s["steady_rms_y_m"]), rel=1e-9)
    row = cmp.table_rows([cmp.RunResult("circle", "2S-B", dict(s, error=None), None, 0.0)])[0]
    assert row["theta_settling_s"] == f"{ts01:.2f}"
    assert row["steady_rms_x_m"] == f"{s['steady_rms_x_m']:.4f}"


# ------------------------------------------------------------ metric rules

def _flat_log(t, theta, dx=None):
    z = np.zeros_like(t)
    return {"t_s": t, "x_m": z if dx is None else dx, "y_m": z, "theta_rad": theta,
            "ref_x_m": z, "ref_y_m": z, "delta_rad": z, "ref_delta_rad": z}


def test_settling_needs_the_dwell_before_the_end():
    t = np.arange(0.0, 10.0 + 1e-9, 0.005)
    late = np.where(t < 9.8, 0.1, 0.0)          # inside the band only the last 0.2 s
    ts, why = M.settling_status(t, late, 0.01)
    assert math.isinf(ts) and why == "inside the band only for the last 0.20 s, 1 s needed"
    assert M.settling_time(t, late, 0.01) == pytest.approx(9.8, abs=0.006)   # no dwell asked
    assert math.isinf(M.settling_time(t, late, 0.01, M.SETTLE_MIN_DWELL_S))
    early = np.where(t < 8.0, 0.1, 0.0)         # 2 s inside at the end: settled
    ts, why = M.settling_status(t, early, 0.01)
    assert why is None and ts == pytest.approx(8.0, abs=0.006)
    out = np.full_like(t, 0.1)
    assert M.settling_status(t, out, 0.01) == (math.inf, "outside the band at the end")
    # a signal that wanders in and out: its final 2 s stay proves nothing after an
    # earlier 3 s stay that ended outside the band
    wander = np.where((t >= 2.0) & (t < 5.0) | (t >= 8.0), 0.0, 0.1)
    ts, why = M.settling_status(t, wander, 0.01)
    assert math.isinf(ts)
    assert why == ("inside the band only for the last 2.00 s, after an earlier stay of "
                   "3.00 s that ended outside it")
    assert math.isinf(M.settling_time(t, wander, 0.01, M.SETTLE_MIN_DWELL_S))
    settles = np.where((t >= 2.0) & (t < 4.0) | (t >= 6.0), 0.0, 0.1)   # 4 s > 2 s
    assert M.settling_status(t, settles, 0.01)[1] is None
    s = M.summarize(_flat_log(t, late))
    assert s["tilt_settling_s"] is None and s["settled"]["tilt_settling_s"] is False
    assert s["settling_min_dwell_s"] == 1.0
    json.dumps(s, allow_nan=False)


def test_steady_window_figures_hand_computed():
    t = np.arange(-0.5, 20.0 + 1e-9, 0.005)
    dx = np.where(t < 10.0, 1.0, 0.03)          # big before the window, 3 cm inside it
    theta = np.where(t < 10.0, 0.2, 0.004 * np.sin(t))
    s = M.summarize(_flat_log(t, theta, dx))
    assert s["steady_rms_x_m"] == pytest.approx(0.03, rel=1e-12)
    assert s["steady_rms_y_m"] == 0.0
    assert s["steady_rms_pos_m"] == pytest.approx(0.03, rel=1e-12)
    assert s["steady_max_abs_tilt_rad"] == pytest.approx(0.004, rel=1e-4)
    assert s["steady_n_samples"] == int(np.sum(t >= 10.0))
    assert s["steady_window"] == f"t >= 10 s after release ({s['steady_n_samples']} samples)"
    txt = M.format_summary(s, False)
    assert "steady-state window: t >= 10 s after release" in txt
    assert M.STEADY_DEFINITION in txt
    # a run that ends before the window: no figure, and the output says why
    short = M.summarize(_flat_log(t[t < 5.0], theta[t < 5.0], dx[t < 5.0]))
    assert short["steady_rms_x_m"] is None and short["steady_n_samples"] == 0
    assert "no samples" in short["steady_window"]
    assert "n/a (run ends before the window)" in M.format_summary(short, False)


@pytest.mark.parametrize("value, text", [
    (0.20500000000000002, "0.205"), (30.0, "30"), (47.985488645897576, "47.985"),
    (-0.0001, "0"), (None, "n/a"), (float("inf"), "n/a"), (2, "2")])
def test_fmt_num(value, text):
    assert M.fmt_num(value) == text


def test_format_summary_prints_floats_for_people():
    s = {"traj": "circle", "ctrl": "2S-B", "profile": "realistic", "duration_s": 30.0,
         "t_end_s": 0.7050000000000001, "n_samples": 142, "diverged": True,
         "diverged_at_s": 0.20500000000000002, "diverged_reason": "fell", "ended_by": "fell"}
    txt = M.format_summary(s, False)
    assert "DIVERGED at t = 0.205 s (fell)" in txt
    assert "duration 30 s (logged to 0.705 s, ended by fell), 142 samples" in txt
    assert not LONG_FLOAT.search(txt)
