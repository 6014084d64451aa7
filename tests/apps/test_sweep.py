"""pytwip sweep: the study file, its expansion, the engines and the result file."""
import math

import numpy as np
import pytest

from hil_sim.batch import run_batch
from pytwip.cli import main
from pytwip.sweep import (METRIC_COLUMNS, StudyError, expand, load_study, parse_study,
                          read_results, run_sweep)

from twiptest import PKG_ROOT, ROOT

EXAMPLES = ROOT / "examples" / "studies"

TINY = """
[study]
name = "t"
profile = "realistic"
controllers = ["2S-B"]
trajectories = ["circle", "hexagon"]
runs = 3
seed = 3
duration_s = 1.5
batch_size = 2

[vary.m]
dist = "uniform"
low = 0.8
high = 1.2
relative = true

[vary.CTRL_TAU_MAX]
dist = "choice"
values = [0.6, 0.8]

[vary."uwb.sigma_m"]
dist = "grid"
values = [0.05, 0.2]

[fixed]
"act.lag_s" = 0.012
"""


def test_example_studies_parse():
    for p in sorted(EXAMPLES.glob("*.toml")):
        s = load_study(p)
        assert s.runs >= 1 and s.controllers and s.trajectories, p


def test_expansion_draws_and_scales():
    s = parse_study(TINY)
    cols = expand(s)
    n = 2 * 2 * 3                      # trajectories x grid points x runs
    assert cols["run"].size == n
    assert np.all((cols["m"] >= 1.6) & (cols["m"] <= 2.4))       # x nominal 2.0 kg
    assert len(set(cols["m"].tolist())) == n                      # drawn per run
    assert set(cols["CTRL_TAU_MAX"].tolist()) <= {0.6, 0.8}
    assert sorted(set(cols["uwb.sigma_m"].tolist())) == [0.05, 0.2]
    assert (cols["uwb.sigma_m"] == 0.2).sum() == n // 2
    assert len(set(cols["seed"].tolist())) == n
    # deterministic from the study's seed, different with another seed
    again = expand(parse_study(TINY))
    np.testing.assert_array_equal(again["m"], cols["m"])
    other = expand(parse_study(TINY.replace("seed = 3", "seed = 4")))
    assert not np.array_equal(other["m"], cols["m"])


BAD = [
    ("[study\nruns=1", "not valid TOML"),
    ("[vary.m]\ndist='uniform'\nlow=1\nhigh=2", "needs a \\[study\\] table"),
    ("[study]\nruns=1\ncolour='red'", "unknown key"),
    ("[study]\nprofile='paper'", "needs runs"),
    ("[study]\nruns=0", "positive integer"),
    ("[study]\nruns=1\nprofile='bumpy'", "profile"),
    ("[study]\nruns=1\ncontrollers=['3S-X']", "controller"),
    ("[study]\nruns=1\ntrajectories=['square']", "square"),
    ("[study]\nruns=1\n[vary.m]\ndist='lognormal'", "dist must be one of"),
    ("[study]\nruns=1\n[vary.m]\ndist='uniform'\nlow=3\nhigh=2", "low .* > high"),
    ("[study]\nruns=1\n[vary.m]\ndist='uniform'\nlow=1", "needs low and high"),
    ("[study]\nruns=1\n[vary.m]\ndist='normal'\nmean=2\nsd=-1", "sd must be"),
    ("[study]\nruns=1\n[vary.m]\ndist='choice'\nvalues=[]", "non-empty list"),
    ("[study]\nruns=1\n[vary.m]\ndist='choice'\nvalues=['a']", "finite number"),
    ("[study]\nruns=1\n[vary.m]\ndist='uniform'\nlow=1\nhigh=2\nstep=3", "unknown key"),
    ("[study]\nruns=1\n[vary.mass]\ndist='uniform'\nlow=1\nhigh=2", "unknown parameter 'mass'"),
    ("[study]\nruns=1\n[vary.\"uwb.sigmaa\"]\ndist='uniform'\nlow=1\nhigh=2", "unknown world"),
    ("[study]\nruns=1\n[vary.CTRL_NOPE]\ndist='uniform'\nlow=1\nhigh=2", "unknown firmware"),
    # the firmware's range-checked table refuses it before anything runs
    ("[study]\nruns=4\n[vary.CTRL_TAU_MAX]\ndist='uniform'\nlow=0.5\nhigh=500",
     "CTRL_TAU_MAX: value .* outside its range"),
    ("[study]\nruns=2\n[vary.ODO_CPR]\ndist='choice'\nvalues=[1560.5]", "integer"),
    ("[study]\nruns=1\nprofile='paper'\n[vary.\"uwb.sigma_m\"]\ndist='uniform'\nlow=0\nhigh=1",
     "paper profile"),
    ("[study]\nruns=1\nprofile='realistic'\n[vary.\"uwb.dropout_p\"]\ndist='uniform'\nlow=0\nhigh=2",
     "probability"),
    ("[study]\nruns=1\n[vary.m]\ndist='uniform'\nlow=-1\nhigh=0", "must be positive"),
    # a UWB rate must divide the tick rate (the world refuses it; checked before anything runs)
    ("[study]\nruns=2\nprofile='realistic'\n[vary.\"uwb.rate_hz\"]\ndist='choice'\nvalues=[10, 7]",
     "does not divide the tick rate"),
    ("[study]\nruns=1\nprofile='realistic'\n[fixed]\n\"uwb.rate_hz\"=7", "does not divide"),
    ("[study]\nruns=1\n[fixed]\nm=2.0\n[vary.m]\ndist='uniform'\nlow=1\nhigh=2", "both fixed"),
    ("[study]\nruns=1\n[extra]\na=1", "unknown top-level"),
    ("[study]\nruns=1\nplant_rate_hz=50", "plant_rate_hz"),
    ("[study]\nruns=1\nplant_lag=\"held\"", "plant_lag"),
]


@pytest.mark.parametrize("text,msg", BAD)
def test_malformed_studies_are_clear_errors(text, msg):
    with pytest.raises(StudyError, match=msg):
        parse_study(text)


@pytest.mark.slow
def test_sweep_local_end_to_end(tmp_path):
    s = parse_study(TINY)
    res = run_sweep(s, engine="local", workers=2, out_dir=tmp_path, fmt="csv")
    n = 12
    assert res.path == tmp_path / "results.csv"
    back = read_results(res.path)
    want = ["run", "controller", "trajectory", "profile", "seed", "duration_s", "m",
            "CTRL_TAU_MAX", "uwb.sigma_m", "act.lag_s"] + list(METRIC_COLUMNS)
    assert list(back) == want
    assert all(len(v) == n for v in back.values())
    np.testing.assert_array_equal(back["run"], np.arange(n))
    np.testing.assert_allclose(back["m"], res.columns["m"])
    assert back["success"].dtype == bool
    assert np.all(np.isfinite(back["max_abs_tilt_rad"]))
    for name in ("success.png", "errors.png", "sensitivity.png", "study.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert res.summary["runs"] == n and res.summary["aggregate_rtf"] > 0
    assert {r["trajectory"] for r in res.summary["success_rate"]} == {"circle", "hexagon"}


@pytest.mark.slow
def test_results_do_not_depend_on_batching():
    """Run k is the same whether it shares a batch with others or not."""
    a = run_sweep(parse_study(TINY), workers=1, plots=False)
    b = run_sweep(parse_study(TINY.replace("batch_size = 2", "batch_size = 6")), workers=1,
                  plots=False)
    for k in ("max_abs_tilt_rad", "max_pos_err_m", "rms_x_full_m", "seed", "m"):
        np.testing.assert_array_equal(a.columns[k], b.columns[k], err_msg=k)


@pytest.mark.slow
def test_the_varied_parameters_reach_the_runs():
    """A firmware torque limit far below what the recovery needs must show in
    the commanded torques of exactly those runs. (CTRL_TAU_MAX is the limit
    of the tracking controller; a push recovery, on in the realistic world,
    catches a falling body with its own RCV_TAU_MAX, recovery.h, so it is off
    here: the release from 0.2 rad with 0.05 N m would start one.)"""
    text = TINY.replace("values = [0.6, 0.8]", "values = [0.05, 0.8]").replace(
        '[fixed]\n', '[fixed]\nRCV_ENABLE = 0\n')
    r = run_sweep(parse_study(text), workers=1, plots=False).columns
    low = r["CTRL_TAU_MAX"] == 0.05
    assert low.any() and (~low).any()
    assert np.all(r["peak_tau_l_nm"][low] <= 0.05 + 1e-6)
    assert np.all(r["peak_tau_l_nm"][~low] > 0.05)


@pytest.mark.slow
def test_sweep_on_a_dask_local_cluster(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    # the cluster's worker processes import the pytwip this test imported (not a
    # source tree without its compiled extension in the working directory)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PYTHONPATH", str(PKG_ROOT))
    text = TINY.replace("runs = 3", "runs = 1")
    local = run_sweep(parse_study(text), workers=1, plots=False)
    dask = run_sweep(parse_study(text), engine="dask", workers=2, plots=False)
    assert dask.summary["engine"] == "dask"
    for k in ("max_abs_tilt_rad", "max_pos_err_m", "success"):
        np.testing.assert_array_equal(local.columns[k], dask.columns[k], err_msg=k)


def test_engine_arguments_are_checked():
    s = parse_study(TINY)
    with pytest.raises(StudyError, match="unknown engine"):
        run_sweep(s, engine="ray")
    with pytest.raises(StudyError, match="--address is for --engine dask"):
        run_sweep(s, engine="local", address="tcp://127.0.0.1:8786")


def test_parquet_needs_pyarrow(tmp_path):
    s = parse_study(TINY.replace("runs = 3", "runs = 1"))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(StudyError, match="pyarrow"):
            run_sweep(s, workers=1, out_dir=tmp_path, fmt="parquet", plots=False)
        res = run_sweep(s, workers=1, out_dir=tmp_path, fmt="auto", plots=False)
        assert res.path.name == "results.csv"
    else:
        res = run_sweep(s, workers=1, out_dir=tmp_path, fmt="auto", plots=False)
        assert res.path.name == "results.parquet"
        back = read_results(res.path)
        np.testing.assert_allclose(back["m"], res.columns["m"])


def test_cli_sweep(tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text(TINY.replace("runs = 3", "runs = 1"))
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--no-plot", "--workers", "1",
                 "--format", "csv"]) == 0
    text = capsys.readouterr().out
    assert "4 runs" in text and "success" in text
    assert (out / "results.csv").exists() and not (out / "success.png").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[study]\nruns = 1\n[vary.CTRL_TAU_MAX]\ndist='choice'\nvalues=[1000.0]\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "CTRL_TAU_MAX" in err and "range" in err
    assert not (tmp_path / "o2").exists()          # nothing ran
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2


def test_success_table_reports_steady_state_percentiles_over_successful_runs():
    """study.json's per-cell figures: the steady-state RMS median and p95 over the
    successful runs only (a diverged run's figure is left out), and the printed
    summary says which window they are."""
    from pytwip.sweep import format_summary, success_table

    n = 21
    steady = np.linspace(0.010, 0.030, n)
    success = np.ones(n, dtype=bool)
    success[-1] = False                       # the largest value is a failed run
    table = {"controller": np.array(["2S-B"] * n), "trajectory": np.array(["circle"] * n),
             "success": success, "rms_pos_m": np.full(n, np.nan),
             "rms_pos_full_m": steady + 0.01, "steady_rms_pos_m": steady}
    (row,) = success_table(table)
    ok = steady[:-1]
    assert row["success"] == n - 1 and row["settled"] == 0
    assert row["steady_rms_pos_median_m"] == float(np.median(ok))
    assert row["steady_rms_pos_p95_m"] == float(np.percentile(ok, 95))
    text = format_summary({"study": "t", "runs": n, "profile": "realistic", "engine": "local",
                           "wall_s": 1.0, "aggregate_rtf": 1.0, "success_rate": [row]})
    assert "steady state, t >= 10 s" in text and f"{1000 * np.median(ok):.1f} mm" in text


@pytest.mark.slow
def test_a_study_draws_its_population():
    """[study] population: the sweep's vehicles are drawn from it (a vehicle of
    the study = run_batch with that population and seed)."""
    text = TINY_STUDY
    st = parse_study(text.replace('population = "stress"', ""))
    assert st.population is None
    st = parse_study(text)
    assert st.population == "stress"
    res = run_sweep(st, workers=1, plots=False)
    assert res.summary["population"] == "stress"
    seeds = res.columns["seed"]
    b = run_batch("circle", "2S-B", seeds=seeds, duration_s=1.0, profile="realistic",
                  population="stress")
    assert np.array_equal(res.columns["max_abs_tilt_rad"], b.metrics["max_abs_tilt_rad"])
    nominal = run_batch("circle", "2S-B", seeds=seeds, duration_s=1.0, profile="realistic",
                        population="nominal")
    assert not np.array_equal(res.columns["max_abs_tilt_rad"], nominal.metrics["max_abs_tilt_rad"])
    with pytest.raises(StudyError, match="population must be one of"):
        parse_study(text.replace('"stress"', '"heavy"'))


TINY_STUDY = """
[study]
profile = "realistic"
controllers = ["2S-B"]
trajectories = ["circle"]
runs = 3
seed = 0
duration_s = 1.0
population = "stress"
"""
