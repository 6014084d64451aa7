"""Plot files are written and non-trivial for synthetic logs."""
import math

import numpy as np
import pytest
from matplotlib.image import imread

from pytwip import metrics as M
from pytwip import plots


def _closed_loop_log(t_end=20.0, dt=0.01, lam=(1.0, 1.0, 20.0, 5.0), t_pre=0.5,
                     diverge_at=None):
    """Kinematic unicycle on the circle of docs/model.md §3 driven by the D outer law
    (docs/model.md §2.2), with a decaying synthetic tilt; enough to exercise the plots."""
    _, l2, l3, l4 = lam
    w_r, v_r = 0.5, 0.5
    n_pre = int(round(t_pre / dt))
    n = int(round(t_end / dt)) + 1
    t = np.concatenate([-dt * np.arange(n_pre, 0, -1), dt * np.arange(n)])
    N = t.size
    cols = {k: np.zeros(N) for k in M.LOG_COLUMNS}
    cols["t_s"] = t
    x, y, d = 1.3, -0.3, 2 * math.pi / 3
    rng = np.random.default_rng(0)
    for i, ti in enumerate(t):
        tp = max(ti, 0.0)
        xr, yr, dr = math.cos(w_r * tp), math.sin(w_r * tp), w_r * tp + math.pi / 2
        ex, ey, ed = M.kanayama_errors(x, y, d, xr, yr, dr)
        if ti < 0:
            v, w = 0.0, 0.0
        else:
            v = v_r * math.cos(ed) + l2 * ex
            w = w_r + 2 * l3 * v_r * ey * math.cos(ed / 2) + l4 * math.sin(ed / 2)
        th = 0.2 if ti < 0 else 0.2 * math.exp(-1.5 * tp) * math.cos(3.0 * tp)
        if diverge_at is not None and ti > diverge_at:
            th = 0.2 + 2.0 * (ti - diverge_at)
        row = dict(x_m=x, y_m=y, delta_rad=d, v_mps=v, w_radps=w, theta_rad=th,
                   est_x_m=x + 0.02 * rng.standard_normal(), est_y_m=y + 0.02 * rng.standard_normal(),
                   est_delta_rad=d, est_v_mps=v, est_w_radps=w,
                   est_theta_rad=th + 0.003 * rng.standard_normal(),
                   ref_x_m=xr, ref_y_m=yr, ref_delta_rad=dr, ref_v_mps=v_r, ref_w_radps=w_r,
                   e_x_m=ex, e_y_m=ey, e_delta_rad=ed,
                   tau_v_nm=-2.0 * th, tau_w_nm=0.05 * (w - w_r),
                   v_d_mps=v, w_d_radps=w, mode=1.0 if ti < 0 else 2.0)
        for k, val in row.items():
            cols[k][i] = val
        if ti >= 0:
            x += v * math.cos(d) * dt
            y += v * math.sin(d) * dt
            d += w * dt
    cols["tau_l_nm"] = 0.5 * (cols["tau_v_nm"] - cols["tau_w_nm"])
    cols["tau_r_nm"] = 0.5 * (cols["tau_v_nm"] + cols["tau_w_nm"])
    return cols


def _check_png(path, min_w, min_h):
    assert path.exists()
    assert path.stat().st_size > 40_000
    img = imread(str(path))
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h
    rgb = img[..., :3].reshape(-1, 3)
    # non-trivial: many colours, and a good share of non-white pixels
    q = (rgb * 255).astype(np.uint32)
    assert np.unique(q[:, 0] * 65536 + q[:, 1] * 256 + q[:, 2]).size > 200
    assert np.mean(np.all(rgb > 0.97, axis=1)) < 0.97
    return img


def test_closed_loop_log_tracks():
    log = _closed_loop_log()
    s = M.summarize(log, traj="circle", ctrl="S-D", profile="paper")
    assert s["diverged"] is False
    assert s["ex_settling_s"] is not None and s["ex_settling_s"] < 15.0
    assert s["cfi"] is not None and 0.0 < s["cfi"] < 0.5


@pytest.mark.slow
def test_plot_run_writes_png(tmp_path):
    log = _closed_loop_log()
    s = M.summarize(log, traj="circle", ctrl="2S-B", profile="paper", duration_s=20.0, wall_s=1.0)
    out = plots.plot_run(log, s, tmp_path / "sub" / "run.png",
                         spans=[(5.0, 6.0, "UWB dropout"), (12.0, 12.5)],
                         anchors=[(-3, -3, 2.0), (3, -3, 2.5), (3, 3, 2.0), (-3, 3, 2.5)])
    assert out == tmp_path / "sub" / "run.png"
    _check_png(out, 1500, 1000)


@pytest.mark.slow
def test_plot_run_without_summary_estimate_or_torques(tmp_path):
    log = _closed_loop_log(t_pre=0.0)
    for k in list(log):
        if k.startswith("est_") or k.startswith("tau_") or k.startswith("e_"):
            del log[k]
    out = plots.plot_run(log, None, tmp_path / "bare.png")
    _check_png(out, 1500, 1000)


@pytest.mark.slow
def test_plot_run_with_overlays_and_divergence(tmp_path):
    good = _closed_loop_log()
    bad = _closed_loop_log(diverge_at=4.0)
    sb = M.summarize(bad, traj="circle", ctrl="P-D", profile="paper")
    assert sb["diverged"] is True
    out = plots.plot_run(bad, sb, tmp_path / "ov.png", overlays={"good": good},
                         title="overlay test")
    _check_png(out, 1500, 1000)
    out2 = plots.plot_run(good, None, tmp_path / "ov2.png", overlays=[("bad", bad)])
    _check_png(out2, 1500, 1000)


@pytest.mark.slow
def test_plot_compare(tmp_path):
    logs = {
        "2S-B": _closed_loop_log(),
        "S-D": _closed_loop_log(lam=(1.0, 0.5, 5.0, 2.0)),
        "P-D": _closed_loop_log(diverge_at=6.0),
    }
    out = plots.plot_compare(logs, tmp_path / "cmp.png", spans=[(2.0, 3.0, "kick")])
    _check_png(out, 1500, 1100)
    with pytest.raises(ValueError):
        plots.plot_compare({}, tmp_path / "none.png")


@pytest.mark.slow
def test_plot_run_from_csv_roundtrip(tmp_path):
    log = _closed_loop_log(t_end=5.0)
    M.write_log_csv(log, tmp_path / "log.csv")
    back = M.read_log_csv(tmp_path / "log.csv")
    out = plots.plot_run(back, M.summarize(back), tmp_path / "csv.png")
    _check_png(out, 1500, 1000)
