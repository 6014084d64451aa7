"""Plot files are written and non-trivial for synthetic logs."""
import numpy as np
import pytest
from matplotlib.image import imread

from pytwip import metrics as M
from pytwip import plots

from twiptest import closed_loop_log as _closed_loop_log  # a synthetic run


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


def test_plot_uwb_event_times():
    """The plot's UWB markers: rejections from the firmware's counters (the EKF's
    gated mask when it has one), corrupted ranges from the world's mask.
    (Moved here from tests/sim/test_world.py, which now tests the world only.)"""
    t = np.arange(6) * 0.1
    nan = np.full(6, np.nan)
    log = {"t_s": t, "fw_gated_mask": nan, "fw_fix_rejected": np.array([0, 0, 1, 1, 3, 3.0]),
           "fw_uwb_rejected": np.array([0, 1, 1, 1, 1, 1.0]),
           "uwb_corrupt_mask": np.array([0, 0, 0, 4, 0, 1.0])}
    rej, cor = plots._uwb_event_times(log)
    assert np.allclose(rej, [0.1, 0.2, 0.4]) and np.allclose(cor, [0.3, 0.5])
    log["fw_gated_mask"] = np.array([0, 0, 0, 0, 0, 2.0])      # the EKF's mask wins
    rej, _ = plots._uwb_event_times(log)
    assert np.allclose(rej, [0.5])
