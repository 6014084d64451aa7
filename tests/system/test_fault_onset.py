"""A fault that has not started yet changes nothing.

For every fault kind of ``hil_sim.faults`` and both profiles, a run with the
fault at T is identical, sample for sample and in every log column, to the
run without it up to T (and differs after T, so the fault does act). The same
for the batch runner's faults (``fault.*`` sensor parameters).

The regression this pins: an ``imu-stuck`` fault anywhere in the run used to
switch the runner off the compiled plant + IMU block path onto a path that
never fed the MPU-6050 after release, so the IMU froze at release and the
vehicle fell about 0.2 s later whatever T was.
"""
import numpy as np
import pytest

from hil_sim.faults import FAULT_KINDS
from hil_sim.runner import run_sil

T_S = 3.0
DURATION_S = 4.0
#: one spec per kind, all starting at T_S
SPECS = {
    "uwb-dropout": f"uwb-dropout@{T_S:g}+0.5",
    "uwb-nlos": f"uwb-nlos@{T_S:g}+0.5:0.5:1",
    "push": f"push@{T_S:g}:0.5",
    "imu-stuck": f"imu-stuck@{T_S:g}+0.5",
    "encoder-glitch": f"encoder-glitch@{T_S:g}:both",
    "link-loss": f"link-loss@{T_S:g}+0.5",
    # (a stall acts once it outlasts SAFE_TICK_STALL, 0.25 s: a tick fault)
    "tick-stall": f"tick-stall@{T_S:g}+0.5",
    "tick-jump": f"tick-jump@{T_S:g}:2000",
    "link-garbage": f"link-garbage@{T_S:g}+0.5:8000",
}


def test_every_fault_kind_is_covered():
    assert set(SPECS) == set(FAULT_KINDS)


_BASE = {}


def _base(profile):
    if profile not in _BASE:
        _BASE[profile] = run_sil("circle", duration_s=DURATION_S, profile=profile)
    return _BASE[profile]


def _first_difference(a_log, b_log, upto_s):
    """(column, t) of the first sample with t < upto_s where the logs differ, or None."""
    t = a_log["t_s"]
    assert set(a_log) == set(b_log)
    n = min(len(t), len(b_log["t_s"]))
    keep = t[:n] < upto_s
    assert keep.sum() > 0
    for name in a_log:
        a, b = np.asarray(a_log[name])[:n][keep], np.asarray(b_log[name])[:n][keep]
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        if not same.all():
            return name, float(t[:n][keep][np.flatnonzero(~same)[0]])
    return None


@pytest.mark.parametrize("profile", ["paper", "realistic"])
@pytest.mark.parametrize("kind", sorted(SPECS))
def test_fault_before_its_start_changes_nothing(profile, kind):
    base = _base(profile)
    r = run_sil("circle", duration_s=DURATION_S, profile=profile, faults=(SPECS[kind],))
    assert r.summary["released"]
    t = r.log["t_s"]
    # the hold before release is as long, and every column agrees up to T
    assert int(np.sum(t < 0)) == int(np.sum(base.log["t_s"] < 0))
    assert _first_difference(base.log, r.log, T_S) is None
    # ... and the fault does act from T on (the comparison is not vacuous)
    assert _first_difference(base.log, r.log, np.inf) is not None
    assert np.all(r.log["fault_mask"][t < T_S] == 0) and r.log["fault_mask"][t >= T_S][0] == 1


def test_fault_mask_is_zero_without_faults():
    log = _base("paper").log
    assert np.all(log["fault_mask"] == 0)


@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_imu_stuck_single_run_equals_batch_vehicle_and_starts_inside_a_tick(profile):
    """One compiled world for both runners: an imu-stuck fault (at a tick, and
    starting inside a tick) gives the single run and the batch vehicle the same
    log in every column; the start inside the tick (1.0012 s, the IMU's 1 kHz
    clock freezes the burst from its next sample) changes nothing before the
    tick it falls in and does change the run against a start at 1.0 s."""
    from hil_sim.batch import run_batch

    logs = {}
    for spec in ("imu-stuck@1+0.2", "imu-stuck@1.0012+0.2"):
        kw = dict(traj="circle", duration_s=2.0, profile=profile, faults=(spec,))
        single = run_sil(link="none", **kw)
        b = run_batch(seeds=[0], columns=None, log_every=1, **kw)
        n = len(single.log["t_s"])       # a fall ends the single run 0.5 s later
        assert b.log["t_s"][0].size >= n
        vehicle = {k: v[0][:n] for k, v in b.log.items()}
        assert _first_difference(single.log, vehicle, np.inf) is None
        logs[spec] = single.log
    a, c = logs["imu-stuck@1+0.2"], logs["imu-stuck@1.0012+0.2"]
    assert _first_difference(a, c, 1.0) is None
    assert _first_difference(a, c, np.inf) is not None


@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_batch_faults_before_their_start_change_nothing(profile):
    from hil_sim.batch import run_batch
    from hil_sim.world import PARAMS

    faults = {
        "uwb-dropout": {"fault.uwb_dropout_t_s": T_S, "fault.uwb_dropout_s": 0.5},
        "uwb-nlos": {"fault.nlos_t_s": T_S, "fault.nlos_s": 0.5, "fault.nlos_bias_m": 0.5,
                     "fault.nlos_anchor": 1},
    }
    # every fault the batch runner has is exercised here
    starts = {k for k in PARAMS if k.startswith("fault.") and k.endswith("_t_s")}
    assert starts == {k for f in faults.values() for k in f if k.endswith("_t_s")}
    kw = dict(traj="circle", n=2, duration_s=DURATION_S, profile=profile, log_every=1,
              columns=None)
    base = run_batch(**kw)
    t = base.log["t_s"]
    for sensor in faults.values():
        r = run_batch(sensor=sensor, **kw)
        assert set(r.log) == set(base.log)
        before = t < T_S
        for name, col in base.log.items():
            assert np.array_equal(np.asarray(col)[before], np.asarray(r.log[name])[before],
                                  equal_nan=True), name
        assert any(not np.array_equal(col, r.log[name], equal_nan=True)
                   for name, col in base.log.items())
