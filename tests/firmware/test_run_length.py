"""A run's default length after release is the firmware's (twip_traj_run_time,
docs/model.md §3.6), for the built-ins, for open and closed user paths and for
changed trajectory parameters; the simulator and the CLI use that figure."""
import io
import math

import numpy as np
import pytest

from hil_sim import runner
from hil_sim.batch import BatchError, run_batch
from pytwip.firmware import TRAJ_PATH, TRAJECTORIES, Firmware, default_duration_s, ffi, lib
from pytwip.paths import load_path_csv, resolve_traj

from twiptest import ROOT


def fw_parts(fw):
    r = ffi.new("twip_traj_run_t *")
    assert lib.twip_get_run_time(fw.raw, r) == lib.TWIP_OK
    return r


def fw_period(fw):
    p = ffi.new("float *")
    assert lib.twip_traj_period(ffi.addressof(fw.raw[0], "traj"), p) == lib.TWIP_OK
    return p[0]


@pytest.mark.parametrize("traj", sorted(TRAJECTORIES))
def test_builtin_defaults_are_the_firmwares(traj):
    fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj]})
    r = fw_parts(fw)
    got = runner.default_duration_s(traj)
    assert got == fw.run_duration_s() == r.n_units * r.unit_s + r.hold_s
    assert got == pytest.approx(r.run_s, rel=1e-7)          # the float32 figure agrees
    assert got == default_duration_s(traj)                   # runner's is the firmware's


def test_builtin_values_unchanged():
    """The values the rig used before the firmware owned them: circle and hexagon
    the same double; the trifolium the firmware's float32 pi/c, 2.7 us from the
    double pi/0.05, the same number of control ticks at every SYS_RATE_HZ."""
    assert runner.default_duration_s("circle") == 30.0
    assert runner.default_duration_s("hexagon") == 48.0
    tri = runner.default_duration_s("trifolium")
    assert tri == fw_period(Firmware({"TRAJ_TYPE": TRAJECTORIES["trifolium"]}))
    assert abs(tri - math.pi / 0.05) <= float(np.spacing(np.float32(tri)))
    for rate in (100, 200, 250, 400, 500, 1000):
        assert (math.floor(tri * rate + 1e-9) == math.floor(math.pi / 0.05 * rate + 1e-9))


@pytest.mark.parametrize("traj,params,expected", [
    ("hexagon", {"TRAJ_HEX_V": 1.0}, 24.0),          # two laps of 6 x 2 m / 1 m/s
    ("hexagon", {"TRAJ_HEX_R": 3.0}, 72.0),          # two laps of 6 x 3 m / 0.5 m/s
    ("hexagon", {"TRAJ_HEX_R": 1.0, "TRAJ_HEX_V": 0.25}, 48.0),
    ("trifolium", {"TRAJ_TRI_C": 0.1}, float(np.float32(np.float32(math.pi) / np.float32(0.1)))),
    ("circle", {"TRAJ_CIRC_R": 2.0, "TRAJ_CIRC_V": 0.25}, 30.0),   # the experiment's 30 s
])
def test_trajectory_parameters_change_the_default(traj, params, expected):
    got = runner.default_duration_s(traj, params)
    assert got == pytest.approx(expected, rel=1e-6)
    fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj], **params})
    assert got == fw.run_duration_s()
    if traj != "circle":   # one period or two laps of the configured trajectory
        assert got == fw_period(fw) * (2 if traj == "hexagon" else 1)


def test_unknown_trajectory_refused():
    with pytest.raises(ValueError, match="unknown trajectory 'square'"):
        runner.default_duration_s("square")


def test_closed_path_one_lap_exactly_in_double():
    """figure8: 12 segments of float32(40/12) s. Its default is n_seg x seg_s in
    double (39.999999046 s) as before, not the float32 product (40.0 s), which
    would be one control tick more."""
    _label, spec = resolve_traj(str(ROOT / "examples" / "paths" / "figure8.csv"))
    assert spec.closed
    fw = Firmware({"TRAJ_TYPE": TRAJ_PATH}, path=spec)
    r = fw_parts(fw)
    assert (r.n_units, r.unit_s, r.hold_s) == (spec.n_seg, spec.seg_s, 0.0)
    got = runner.default_duration_s(spec)
    assert got == spec.n_seg * spec.seg_s == spec.duration_s
    assert r.run_s == 40.0 and got != 40.0
    rate = fw.get_param("SYS_RATE_HZ")
    assert math.floor(got * rate + 1e-9) == math.floor(r.run_s * rate + 1e-9) - 1


def test_open_path_plus_the_final_hold():
    csv = "x,y,speed\n0,0,0.5\n2,0,0.25\n2,1,\n"        # open: 4 s + 4 s of legs
    spec = load_path_csv(io.StringIO(csv))
    assert not spec.closed
    fw = Firmware({"TRAJ_TYPE": TRAJ_PATH}, path=spec)
    r = fw_parts(fw)
    assert (r.n_units, r.unit_s, r.hold_s) == (spec.n_seg, spec.seg_s, 5.0)
    assert runner.default_duration_s(spec) == spec.n_seg * spec.seg_s + 5.0


def test_run_sil_takes_its_default_from_the_configured_firmware():
    """A trifolium 50 x slower lasts pi / 0.001 s by default: longer than a run may
    last, refused before anything runs (it would be 62.8 s if the rig restated it)."""
    with pytest.raises(ValueError, match=r"duration 3141\.59 s is longer than"):
        runner.run_sil("trifolium", params={"TRAJ_TRI_C": 0.001}, link="none")


def test_batch_refuses_vehicles_with_different_default_lengths():
    with pytest.raises(BatchError, match="default run lengths differ"):
        run_batch("hexagon", n=2, params={"TRAJ_HEX_V": [0.5, 1.0]})
