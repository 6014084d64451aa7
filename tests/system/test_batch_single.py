"""Issue 14's acceptance tests: one world for single runs and batches.

* Vehicle k of a realistic batch (``run_batch(seeds=[s1..s4], columns=None,
  log_every=1)``) is, column for column and sample for sample, the log of the
  single run ``pytwip sil --seed s_k --link none`` — bit-identical, over the
  single run's length (a single run ends 0.5 s after a fall, a batch goes on).
  Checked in-process with ``run_sil`` for every seed, through the real CLI
  (subprocess: its log.csv holds repr floats, its summary.json round-trips
  floats) for one, with a fault spec and a sensor override, and on the paper
  profile.
* A ``pytwip sweep`` row carries figures that ``pytwip sil --seed SEED --link
  none --duration D`` with the row's varied values reproduces exactly (the
  issue's example: a realistic sweep row with seed 1548154768).
"""
import json
import math

import numpy as np
import pytest

from hil_sim.batch import BATCH_SUMMARY_KEYS, run_batch
from hil_sim.runner import run_sil
from pytwip.metrics import read_log_csv
from pytwip.sweep import METRIC_COLUMNS, parse_study, read_results, run_sweep

from twiptest import run_pytwip

pytestmark = pytest.mark.slow

#: the issue's seed first; the others small, mid-range and the largest a sweep draws
SEEDS = [1548154768, 3, 987654, 2**31 - 2]
TRAJ, CTRL, DURATION_S = "hexagon", "2S-B", 8.0


def _assert_vehicle_is_single(batch, i, single, label):
    """Every column of the single run's log equals vehicle i's, bit for bit,
    over the single run's samples; the batch has no fewer samples."""
    assert set(batch.log) == set(single.log), label
    n = single.log["t_s"].size
    assert n > 0
    for col, want in single.log.items():
        got = batch.log[col][i]
        assert got.size >= n, (label, col)
        assert np.array_equal(got[:n], want, equal_nan=True), f"{label}: column {col} differs"
    if not single.summary["diverged"]:
        assert batch.log["t_s"][i].size == n, label


def _assert_metrics_are_summary(batch, i, summary, label):
    """The batch's metrics of vehicle i are the single run's summary figures,
    equal (NaN where the summary has null); a vehicle that fell is compared on
    the fall time only (the single run stopped 0.5 s later, the batch did not)."""
    assert bool(batch.metrics["diverged"][i]) is summary["diverged"], label
    keys = ("diverged_at_s",) if summary["diverged"] else BATCH_SUMMARY_KEYS
    for key in keys:
        want, got = summary[key], batch.metrics[key][i]
        if want is None:
            assert math.isnan(got), (label, key)
        else:
            assert got == want, (label, key, got, want)


@pytest.fixture(scope="module")
def realistic_batch():
    return run_batch(TRAJ, CTRL, seeds=SEEDS, duration_s=DURATION_S, profile="realistic",
                     columns=None, log_every=1)


def test_realistic_batch_of_4_is_4_single_runs(realistic_batch):
    b = realistic_batch
    runs = [run_sil(TRAJ, CTRL, duration_s=DURATION_S, seed=s, profile="realistic",
                    link="none") for s in SEEDS]
    for i, (s, r) in enumerate(zip(SEEDS, runs)):
        _assert_vehicle_is_single(b, i, r, f"seed {s}")
        _assert_metrics_are_summary(b, i, r.summary, f"seed {s}")
        assert r.summary["world"]["seed"] == s
    # the seeds give four different worlds (the comparison could fail)
    for i in range(1, len(SEEDS)):
        assert not np.array_equal(b.log["tau_l_nm"][0], b.log["tau_l_nm"][i])
    # and the single runs' worlds are the batch's: the same per-unit draws
    for i, r in enumerate(runs):
        assert r.summary["world"]["imu_unit"] == b.world.summary(i)["imu_unit"]
        assert r.summary["world"]["uwb_anchor_bias_m"] == b.world.summary(i)["uwb_anchor_bias_m"]


def test_pytwip_sil_cli_reproduces_a_batch_vehicle(realistic_batch, tmp_path):
    """`pytwip sil --seed S --link none` (a subprocess, the installed command's
    code path): its summary.json figures and its log.csv are vehicle 0's."""
    b, i = realistic_batch, 0
    out = tmp_path / "run"
    p = run_pytwip("sil", "--traj", TRAJ, "--ctrl", CTRL, "--seed", str(SEEDS[i]),
                   "--link", "none", "--duration", f"{DURATION_S:g}", "--no-plot",
                   "--out", str(out), cwd=tmp_path)
    assert p.returncode in (0, 3), p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == SEEDS[i] and summary["profile"] == "realistic"
    assert summary["link_kind"] == "none"
    _assert_metrics_are_summary(b, i, summary, "cli")
    log = read_log_csv(out / "log.csv")
    n = log["t_s"].size
    assert summary["n_samples"] == int(np.count_nonzero(log["t_s"] >= 0.0)) > 0
    if not summary["diverged"]:
        assert n == b.log["t_s"][i].size
    for col, want in log.items():
        assert col in b.log, col
        got = np.asarray(b.log[col][i][:n], dtype=float)
        assert np.array_equal(got, want, equal_nan=True), f"log.csv column {col} differs"


def test_batch_equals_single_with_a_fault_and_a_sensor_override():
    # one fault list per vehicle: seed 1548154768 gets a 0.3 N s push it survives,
    # seed 3 an 8 N s push that fells it (its single run ends 0.5 s after the fall,
    # the batch goes on to 8 s). (Before, both got a 0.3 N s push and seed 2**31 - 2
    # fell from it: its accelerometer was gated out for good and its tilt was the
    # gyro's alone; with the gate against the unit's own 1 g (docs/firmware.md) none
    # of SEEDS falls from such a push, so the falling vehicle gets a push that fells
    # any vehicle.)
    seeds = [SEEDS[0], SEEDS[1]]
    faults = [["uwb-nlos@2+3:0.8:1", "push@4:0.3"], ["uwb-nlos@2+3:0.8:1", "push@4:8"]]
    sensor = {"uwb.sigma_m": 0.2, "act.lag_s": 0.012}
    raw = {"REF_MODE": 0.0}
    b = run_batch(TRAJ, CTRL, seeds=seeds, duration_s=DURATION_S, profile="realistic",
                  faults=faults, sensor=sensor, params=raw, columns=None, log_every=1)
    base = run_batch(TRAJ, CTRL, seeds=seeds[:1], duration_s=DURATION_S, profile="realistic",
                     params=raw, columns=None, log_every=1)
    for i, s in enumerate(seeds):
        r = run_sil(TRAJ, CTRL, duration_s=DURATION_S, seed=s, profile="realistic", link="none",
                    faults=faults[i], sensor_overrides=sensor, params=raw)
        _assert_vehicle_is_single(b, i, r, f"seed {s} with faults")
        _assert_metrics_are_summary(b, i, r.summary, f"seed {s} with faults")
        assert [f["spec"] for f in r.summary["faults"]] == faults[i]
        assert b.world.summary(i)["pushes"] == r.summary["world"]["pushes"]
        assert len(r.summary["world"]["pushes"]) == 1
    assert [bool(d) for d in b.metrics["diverged"]] == [False, True]
    assert b.log["t_s"][1][-1] == DURATION_S
    # the fault and the override act: the same seed without them differs
    assert not np.array_equal(b.log["x_m"][0], base.log["x_m"][0])


def test_paper_batch_equals_single_runs():
    seeds = [0, SEEDS[0]]
    b = run_batch("circle", CTRL, seeds=seeds, duration_s=DURATION_S, profile="paper",
                  plant={"m": [2.0, 2.3]}, columns=None, log_every=1)
    for i, (s, m) in enumerate(zip(seeds, (2.0, 2.3))):
        r = run_sil("circle", CTRL, duration_s=DURATION_S, seed=s, profile="paper",
                    link="none", plant_overrides={"m": m})
        _assert_vehicle_is_single(b, i, r, f"paper seed {s}")
        _assert_metrics_are_summary(b, i, r.summary, f"paper seed {s}")
    assert not np.array_equal(b.log["theta_rad"][0], b.log["theta_rad"][1])


STUDY = """
[study]
name = "rows"
profile = "realistic"
controllers = ["2S-B"]
trajectories = ["hexagon"]
runs = 2
seed = 11                      # run 0 gets seed 1548154768 (the issue's example)
duration_s = 8.0
batch_size = 2

[vary.m]
dist = "uniform"
low = 0.8
high = 1.2
relative = true

[vary."uwb.sigma_m"]
dist = "uniform"
low = 0.05
high = 0.3

[vary.CTRL_TAU_MAX]
dist = "choice"
values = [0.7, 0.9]
"""


def test_sweep_row_is_reproduced_by_pytwip_sil(tmp_path):
    res = run_sweep(parse_study(STUDY), workers=1, out_dir=tmp_path / "sweep", fmt="csv",
                    plots=False)
    rows = read_results(res.path)
    assert rows["seed"][0] == 1548154768
    for k in ("seed", "m", "uwb.sigma_m", "CTRL_TAU_MAX"):
        np.testing.assert_array_equal(rows[k], np.asarray(res.columns[k], dtype=float), k)
    j = 0
    seed = int(rows["seed"][j])
    out = tmp_path / "sil"
    p = run_pytwip("sil", "--traj", "hexagon", "--ctrl", "2S-B", "--seed", str(seed),
                   "--link", "none", "--duration", "8", "--profile", "realistic",
                   "--plant", f"m={float(rows['m'][j])!r}",
                   "--sensor", f"uwb.sigma_m={float(rows['uwb.sigma_m'][j])!r}",
                   "--set", f"CTRL_TAU_MAX={float(rows['CTRL_TAU_MAX'][j])!r}",
                   "--no-plot", "--out", str(out), cwd=tmp_path)
    assert p.returncode in (0, 3), p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["world"]["plant"]["m"] == rows["m"][j]
    assert s["world"]["config"]["uwb.sigma_m"] == rows["uwb.sigma_m"][j]
    assert s["diverged"] is bool(rows["diverged"][j])
    # the figures: RMS of x - x_r and y - y_r (after settling and whole run)
    compared = 0
    for key in METRIC_COLUMNS:
        if key not in s or key in ("diverged",):
            continue
        want, got = s[key], rows[key][j]
        if want is None:
            assert math.isnan(got), key
        else:
            assert got == want, (key, got, want)
        compared += 1
    assert compared >= 10
    for key in ("rms_x_full_m", "rms_y_full_m"):
        assert math.isfinite(rows[key][j]) and rows[key][j] == s[key]
