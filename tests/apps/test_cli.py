"""The pytwip CLI: outputs, JSON, and clear errors."""
import json

import pytest

from pytwip.cli import main

from twiptest import run_pytwip  # python -m pytwip.cli, importing the pytwip under test

REQUIRED_KEYS = {"traj", "ctrl", "profile", "duration_s", "diverged", "tilt_settling_s",
                 "tilt_overshoot_pct", "ex_settling_s", "ey_settling_s", "edelta_settling_s",
                 "cfi", "rms_x_m", "rms_y_m", "max_abs_tilt_after_settling_rad",
                 "peak_tau_v_nm", "peak_tau_w_nm", "wall_s", "realtime_factor"}


@pytest.mark.slow
def test_sil_writes_outputs_and_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sil", "--traj", "circle", "--duration", "4", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    on_disk = json.loads((out / "summary.json").read_text())
    assert REQUIRED_KEYS <= set(on_disk)
    assert printed == on_disk
    assert on_disk["traj"] == "circle" and on_disk["ctrl"] == "2S-B" and on_disk["profile"] == "realistic"   # the default world
    assert on_disk["duration_s"] == 4.0
    header = (out / "log.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "x_m", "est_x_m", "ref_x_m", "e_x_m", "tau_l_nm", "s1", "s2", "theta_rad"):
        assert col in header
    png = (out / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000


def test_sil_readable_summary(tmp_path, capsys):
    assert main(["sil", "--traj", "hexagon", "--duration", "3", "--out", str(tmp_path), "--no-plot"]) == 0
    text = capsys.readouterr().out
    assert "tilt settling" in text and "CFI" in text and "realtime factor" in text
    assert not (tmp_path / "plot.png").exists()


def test_unknown_trajectory_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["sil", "--traj", "figure8"])
    assert e.value.code == 2
    assert "invalid choice: 'figure8'" in capsys.readouterr().err


def test_unknown_controller_is_a_clear_error(capsys):
    assert main(["sil", "--ctrl", "LQR", "--duration", "1"]) == 2
    assert "unknown controller 'LQR'" in capsys.readouterr().err


def test_bad_parameter_override_is_refused(tmp_path, capsys):
    assert main(["sil", "--duration", "1", "--set", "SYS_RATE_HZ=5", "--out", str(tmp_path)]) == 2
    assert "SYS_RATE_HZ" in capsys.readouterr().err


@pytest.mark.slow
def test_module_entry_point_runs_a_simulation(tmp_path):
    """`python -m pytwip.cli` from a neutral folder runs the same build as this test."""
    r = run_pytwip("sil", "--traj", "circle", "--duration", "1", "--no-plot", "--json", "--out", "out",
                   cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["traj"] == "circle"
    assert (tmp_path / "out" / "summary.json").exists()
