"""pytwip mc: the population benchmark's figures, percentiles, targets and report."""
import json
import math

import numpy as np
import pytest

from hil_sim.runner import run_sil
from pytwip import mc
from pytwip.cli import main
from pytwip.metrics import back_within, rms, wheel_rates

from twiptest import run_pytwip


def test_nearest_rank_percentile_counts_missing_figures_as_failures():
    a = np.arange(1, 101, dtype=float)            # 1 .. 100
    assert mc.percentile(a, 50) == 50 and mc.percentile(a, 95) == 95
    assert mc.percentile(a, 99) == 99 and mc.percentile(a, 100) == 100
    assert mc.percentile([3.0, 1.0, 2.0], 50) == 2.0
    b = a.copy()
    b[:6] = np.nan                                # 6 % of the figures do not exist
    assert mc.percentile(b, 95) == math.inf and mc.percentile(b, 94) == 100


def _figs(n=500, **over):
    f = {"fell": np.zeros(n, dtype=bool), "rms_x_5s_m": np.full(n, 0.03),
         "rms_y_5s_m": np.full(n, 0.03), "max_tilt_3p5s_rad": np.full(n, math.radians(1.0)),
         "max_tilt_2s_rad": np.full(n, math.radians(5.0)), "peak_wheel_frac": np.full(n, 0.5)}
    f.update(over)
    return f


def test_targets_pass_and_fail_on_synthetic_figures():
    tg = mc.TARGETS[("default", "circle", False)]
    rows = mc.check_targets(tg, _figs(), 500)
    assert [r["verdict"] for r in rows] == ["PASS"] * 4
    assert all(r["note"] == "" for r in rows)
    # one fall fails the falls target; 6 % of the vehicles above 0.05 m fail the p95
    rx = np.full(500, 0.03)
    rx[:30] = 0.06
    fell = np.zeros(500, dtype=bool)
    fell[7] = True
    rows = mc.check_targets(tg, _figs(fell=fell, rms_x_5s_m=rx), 500)
    assert [r["verdict"] for r in rows] == ["FAIL", "FAIL", "PASS", "PASS"]
    assert rows[0]["measured"] == 1.0 and rows[1]["measured"] == 0.06
    # 4 % above: the p95 holds
    rx[20:] = 0.03
    assert mc.check_targets(tg, _figs(rms_x_5s_m=rx), 500)[1]["verdict"] == "PASS"
    # a tilt figure that does not exist (NaN) counts as +inf
    th = np.full(500, math.radians(1.0))
    th[:26] = np.nan
    r = mc.check_targets(tg, _figs(max_tilt_3p5s_rad=th), 500)[3]
    assert r["verdict"] == "FAIL" and r["measured"] == "inf"
    # fewer vehicles than the target asks for: said so
    assert "N = 4 < the 500" in mc.check_targets(tg, _figs(4), 4)[0]["note"]


def test_hexagon_targets_lift_off_is_not_measured_until_a_column_exists():
    tg = mc.TARGETS[("default", "hexagon", False)]
    rows = {r["target"]: r for r in mc.check_targets(tg, _figs(), 500)}
    assert rows["no lift-off"]["verdict"] == "NOT MEASURED"
    lift = np.zeros(500)
    lift[3] = 0.01
    rows = {r["target"]: r for r in mc.check_targets(tg, _figs(peak_lift_off_m=lift), 500)}
    assert rows["no lift-off"]["verdict"] == "FAIL" and rows["no lift-off"]["measured"] == 1
    wheel = np.full(500, 0.5)
    wheel[0] = 0.91                               # one vehicle over 90 % of free run
    rows = {r["target"]: r for r in mc.check_targets(tg, _figs(peak_wheel_frac=wheel), 500)}
    assert rows["peak wheel speed <= 90 % of free run (every vehicle)"]["verdict"] == "FAIL"


def test_targets_exist_for_the_issues_cases_only():
    res = mc.McResult("default", "circle", "2S-B", "realistic", 4, 0, 0.0, 30.0, {}, [], 0, 0)
    assert len(mc.targets_for(res)) == 4
    res.push_ns = 3.0
    assert [t.n_ref for t in mc.targets_for(res)] == [200, 200]
    res.population = "nominal"
    assert mc.targets_for(res) == ()
    res.population, res.push_ns, res.ctrl = "default", 0.0, "P-D"
    assert mc.targets_for(res) == ()


def test_push_plan_is_per_seed_within_the_window():
    plans = [mc.push_plan(s, 30.0, 3.0) for s in range(300)]
    t = np.array([p[0] for p in plans])
    psi = np.array([p[1] for p in plans])
    assert t.min() >= 3.0 and t.max() <= 27.0 and t.max() - t.min() > 22.0
    assert psi.min() >= 0 and psi.max() < 2 * math.pi
    for (tt, ps, fwd) in plans:
        assert fwd == pytest.approx(3.0 * math.cos(ps))
    assert mc.push_plan(5, 30.0, 3.0) == plans[5]
    with pytest.raises(mc.McError):
        mc.push_plan(0, 6.0, 3.0)


def test_back_within_and_wheel_rates():
    t = np.arange(-1.0, 10.0, 0.005)
    e = np.where((t > 4.0) & (t < 5.2), 0.3, 0.05)
    assert back_within(t, e, 4.0, 0.15) == pytest.approx(1.2, abs=0.006)
    assert back_within(t, np.full(t.size, 0.05), 4.0, 0.15) == 0.0
    assert math.isnan(back_within(t, np.where(t > 9.9, 0.2, 0.05), 4.0, 0.15))
    wl, wr = wheel_rates(np.array([0.4]), np.array([1.0]), np.array([2.0]), 0.04, 0.05, 0.17)
    assert wl[0] == pytest.approx((0.4 - 0.17) / 0.04 - 2.0)
    assert wr[0] == pytest.approx((0.4 + 0.17) / 0.05 - 2.0)


@pytest.mark.slow
def test_a_vehicle_of_mc_is_the_single_run_with_its_seed():
    """The figures of vehicle k come from the log `pytwip sil --seed SEED0+k` gives."""
    res = mc.run_mc("default", "circle", n=3, seed0=11, duration_s=7.0, jobs=1, push_ns=3.0)
    assert list(res.figures["seed"]) == [11, 12, 13]
    assert res.drawn[:3] == ["plant.m", "plant.l", "plant.J_theta"]
    r = run_sil("circle", seed=12, profile="realistic", link="none", duration_s=7.0,
                faults=[f"push@{mc.push_plan(12, 7.0, 3.0)[0]!r}:"
                        f"{mc.push_plan(12, 7.0, 3.0)[2]!r}"])
    L = r.log
    # (NaN when it fell: the same NaN)
    np.testing.assert_equal(res.figures["rms_x_5s_m"][1],
                            rms(L["t_s"], L["x_m"] - L["ref_x_m"], 5.0))
    assert res.figures["vehicle.plant.m"][1] == r.summary["vehicle"]["drawn"]["plant.m"]
    # the push acts on the first tick at or after its time
    assert 0 <= r.summary["world"]["pushes"][0]["t_s"] - res.figures["push_t_s"][1] <= 0.005
    np.testing.assert_equal(res.figures["push_back_s"][1], back_within(
        L["t_s"], np.hypot(L["x_m"] - L["ref_x_m"], L["y_m"] - L["ref_y_m"]),
        res.figures["push_t_s"][1], 0.15))
    fell = np.abs(L["theta_rad"][L["t_s"] >= 0]) > math.pi / 2
    assert res.figures["fell"][1] == fell.any()
    rep = mc.build_report(res, "pytwip mc test", "abc")
    assert [row["key"] for row in rep["table"]][:len(mc.ROWS)] == [r[0] for r in mc.ROWS]


@pytest.mark.slow
def test_mc_cli_end_to_end_tiny(tmp_path):
    out = tmp_path / "mc"
    p = run_pytwip("mc", "--population", "default", "--path", "circle", "-n", "4",
                   "--duration", "6", "-j", "2", "--out", str(out), cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Percentiles" in p.stdout and "Falls:" in p.stdout and "Targets (issue 15)" in p.stdout
    for name in ("report.json", "report.md", "vehicles.csv", "hist.png", "cdf.png"):
        assert (out / name).stat().st_size > 0, name
    rep = json.loads((out / "report.json").read_text())
    assert rep["command"].startswith("pytwip mc --population default --path circle -n 4")
    assert "revision" in rep and rep["n"] == 4 and rep["population"] == "default"
    assert {r["key"] for r in rep["table"]} >= {"rms_x_5s_m", "rms_y_5s_m", "max_tilt_3p5s_rad",
                                                "max_tilt_2s_rad", "peak_wheel_frac"}
    for row in rep["table"]:
        assert set(row) >= {"p50", "p95", "p99", "max", "label", "unit"}
    assert [t["target"] for t in rep["targets"]][0] == "falls (0 of 500)"
    assert all(t["verdict"] in ("PASS", "FAIL", "NOT MEASURED") for t in rep["targets"])
    assert rep["n_falls"] == len(rep["falls"])
    lines = (out / "vehicles.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("seed,")
    md = (out / "report.md").read_text()
    assert "| figure | unit | p50 | p95 | p99 | max |" in md and rep["command"] in md
    # the same folder again (a previous mc run) is accepted; a sil folder is not
    assert run_pytwip("mc", "-n", "1", "--duration", "1", "--no-plot", "--out", str(out),
                      cwd=tmp_path, timeout=300).returncode == 0


@pytest.mark.parametrize("argv, msg", [
    (["--population", "heavy"], "unknown population"),
    (["--push", "3", "--duration", "5"], "--push needs a run longer than 6 s"),
    (["--push", "-1"], "out of range"),
    (["--plant", "mass=3"], "unknown plant parameter"),
])
def test_mc_refuses_bad_input(tmp_path, capsys, argv, msg):
    try:
        rc = main(["mc", "-n", "2", "--out", str(tmp_path / "o"), *argv])
    except SystemExit as e:                      # argparse's own refusals
        rc = e.code
    assert rc == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "o").exists()



@pytest.mark.slow
def test_dask_engine_gives_the_local_figures():
    pytest.importorskip("distributed")
    kw = dict(population="stress", traj="circle", n=3, seed0=2, duration_s=1.0, jobs=2,
              batch_size=2)
    a = mc.run_mc(engine="local", **kw)
    b = mc.run_mc(engine="dask", **kw)
    assert b.engine == "dask" and b.jobs == 2
    assert set(a.figures) == set(b.figures)
    for k in a.figures:
        assert np.array_equal(a.figures[k], b.figures[k], equal_nan=True), k


def test_vehicle_figures_of_a_synthetic_log():
    t = np.arange(-0.5, 8.0, 0.005)
    z = np.zeros(t.size)
    th = np.where(t >= 6.0, 2.0, np.where(t >= 3.0, 0.05, 0.2))
    log = {"t_s": t, "x_m": np.where(t >= 5.0, 0.02, 0.5), "y_m": z, "ref_x_m": z,
           "ref_y_m": z, "theta_rad": th, "v_mps": np.full(t.size, 0.4), "w_radps": z,
           "theta_rate_radps": z}
    f = mc.vehicle_figures(log, r_l_m=0.04, r_r_m=0.04, d_m=0.17, push_t_s=4.0)
    assert f["rms_x_5s_m"] == pytest.approx(0.02) and f["rms_y_5s_m"] == 0.0
    assert f["max_tilt_3p5s_rad"] == 2.0 and f["fell_at_s"] == pytest.approx(6.0)
    assert f["peak_wheel_frac"] == pytest.approx(10.0 / mc.MOTOR_FREE_RUN_RADPS)
    assert f["push_back_s"] == pytest.approx(1.0)
    assert "tilt_est_rms_rad" not in f                # no estimate logged: no figure
    # the tilt-estimate error est_theta - theta after 2 s: 0.01 rad from 2 s to 4 s,
    # -0.03 rad (and 0.5 rad before 2 s, left out) after
    est = th + np.where(t >= 4.0, -0.03, np.where(t >= 2.0, 0.01, 0.5))
    f = mc.vehicle_figures({**log, "est_theta_rad": est}, r_l_m=0.04, r_r_m=0.04, d_m=0.17)
    assert f["tilt_est_max_rad"] == pytest.approx(0.03)
    assert f["tilt_est_rms_rad"] == pytest.approx(math.sqrt((2 * 0.01**2 + 4 * 0.03**2) / 6),
                                                  rel=5e-3)
    log["theta_rad"] = np.minimum(th, 0.3)
    assert math.isnan(mc.vehicle_figures(log, r_l_m=0.04, r_r_m=0.04, d_m=0.17)["fell_at_s"])


def test_new_columns_are_picked_up(monkeypatch):
    """The slip / lift-off / current columns of the motor and contact models become
    figures of their own once the world logs them."""
    assert mc.extra_columns() == tuple(c for c in mc.ALL_COLUMNS if c not in mc.MC_COLUMNS
                                       and any(p in c for p in mc.EXTRA_PATTERNS))
    monkeypatch.setattr(mc, "ALL_COLUMNS", mc.ALL_COLUMNS + ("slip_l_mps", "motor_current_l_a",
                                                             "tau_x_nm"))
    assert {"slip_l_mps", "motor_current_l_a"} <= set(mc.extra_columns())
    assert "tau_x_nm" not in mc.extra_columns()
    t = np.arange(0.0, 6.0, 0.005)
    z = np.zeros(t.size)
    log = {"t_s": t, "x_m": z, "y_m": z, "ref_x_m": z, "ref_y_m": z, "theta_rad": z,
           "v_mps": z, "w_radps": z, "theta_rate_radps": z, "slip_l_mps": np.sin(t),
           "motor_current_l_a": np.where(t > 3, -4.0, 1.0)}
    f = mc.vehicle_figures(log, r_l_m=0.04, r_r_m=0.04, d_m=0.17)
    assert f["peak_slip_l_mps"] == pytest.approx(1.0, abs=1e-4)
    assert f["peak_motor_current_l_a"] == 4.0
    rows = mc.table_rows({k: np.array([v]) for k, v in f.items()})
    assert [r["key"] for r in rows][-2:] == ["peak_slip_l_mps", "peak_motor_current_l_a"]


@pytest.mark.slow
def test_sil_population_option(tmp_path, capsys):
    """`pytwip sil --population stress --seed 1`: seed 1 is the stress corner
    (m +30 %, l -30 %); the summary names the vehicle; --plant wins over the draw."""
    argv = ["sil", "--traj", "circle", "--population", "stress", "--seed", "1", "--duration",
            "0.5", "--link", "none", "--no-plot", "--json"]
    assert main(argv + ["--out", str(tmp_path / "a")]) in (0, 3)
    s = json.loads(capsys.readouterr().out)
    assert s["vehicle"]["population"] == "stress"
    assert s["vehicle"]["drawn"]["plant.m"] == pytest.approx(2.6)
    assert s["vehicle"]["drawn"]["plant.l"] == pytest.approx(0.07)
    assert s["world"]["plant"]["m"] == pytest.approx(2.6)
    assert main(argv + ["--plant", "m=2.1", "--out", str(tmp_path / "b")]) in (0, 3)
    s = json.loads(capsys.readouterr().out)
    assert "plant.m" not in s["vehicle"]["drawn"] and s["world"]["plant"]["m"] == 2.1
    assert s["vehicle"]["drawn"]["plant.l"] == pytest.approx(0.07)
