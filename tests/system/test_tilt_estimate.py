"""The firmware's tilt estimate in the realistic world (docs/firmware.md, "The tilt
estimate in the realistic world"): the level calibration each vehicle had before its
run measures its own accelerometer's trim, and over a population the estimate's
error est_theta - theta is a fraction of what it was without the level trim and the
online rate-bias estimate.

The population bounds were derived from `pytwip mc`'s per-vehicle figure
(``tilt_est_rms_rad``: RMS of est_theta - theta over t >= 2 s) on the same 30
vehicles (seeds 0..29, default population, circle, 20 s), measured on the tree
before the fix and after it:

=========================================  ===========  ==========  =====
figure (deg)                               before       after       bound
=========================================  ===========  ==========  =====
p50, the realistic world as it is          1.115        0.531       0.75
p90, nominal motors, no gearbox backlash   2.145        0.358       0.6
=========================================  ===========  ==========  =====

The second world leaves out the two causes of the 3 Hz limit cycle other work
addresses (the units' Ke/R spread against the drive's nominal back-EMF
feed-forward, and the 1 deg backlash): there the estimate's error is what the
sensors leave, not what a +-10 deg oscillation does to any complementary filter.
Its p90 (the 27th of 30) leaves out the one vehicle of the 30 that falls there,
with and without the fix.
"""
import math

import numpy as np
import pytest

from hil_sim.runner import run_sil
from pytwip import mc

N = 30
DURATION_S = 20.0
QUIET = {"motor.kt_scale_l": 1.0, "motor.kt_scale_r": 1.0, "motor.r_scale_l": 1.0,
         "motor.r_scale_r": 1.0, "motor.backlash_deg": 0.0}
IMU_ERRORS = ("imu.accel_offset_sigma_mg", "imu.misalign_sigma_deg", "imu.gyro_rw_dps_rts",
              "imu.vib_accel_mg_per_radps", "imu.vib_gyro_dps_per_radps", "imu.jitter_max_s",
              "imu.scale_sigma", "imu.cross_axis_sigma", "imu.accel_noise_ug_rthz",
              "imu.gyro_noise_dps_rthz", "imu.gyro_bias_sigma_dps")


def _est_err_deg(sensor=None):
    res = mc.run_mc("default", "circle", n=N, duration_s=DURATION_S, sensor=sensor, jobs=1,
                    batch_size=N)
    return np.degrees(res.figures["tilt_est_rms_rad"])


@pytest.mark.slow
def test_population_tilt_estimate_error_on_the_circle():
    e = _est_err_deg()
    assert mc.percentile(e, 50) <= 0.75, np.round(np.sort(e), 3)


@pytest.mark.slow
def test_population_tilt_estimate_error_without_the_limit_cycle():
    e = _est_err_deg(QUIET)
    assert mc.percentile(e, 90) <= 0.6, np.round(np.sort(e), 3)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 11])
def test_level_calibration_measures_the_units_own_mount(seed):
    """With only the mount's misalignment on, the trim the firmware measured on
    the level bench (the run's ATT_TRIM_Y) is the world's pitch misalignment, to
    the accelerometer's resolution; with only the zero-g offsets, it is the tilt
    they fake, atan2(-b_x, g + b_z). The firmware never sees either (it measures)."""
    only_mis = {k: 0.0 for k in IMU_ERRORS if k != "imu.misalign_sigma_deg"}
    r = run_sil("circle", seed=seed, profile="realistic", link="none", duration_s=0.5,
                sensor_overrides=only_mis)
    mis = r.summary["world"]["imu_misalign_rad"]
    assert abs(mis[1]) > math.radians(0.05)
    assert r.params["ATT_TRIM_Y"] == pytest.approx(mis[1], abs=1.5e-4)

    only_off = {k: 0.0 for k in IMU_ERRORS if k != "imu.accel_offset_sigma_mg"}
    r = run_sil("circle", seed=seed, profile="realistic", link="none", duration_s=0.5,
                sensor_overrides=only_off)
    b = r.summary["world"]["imu_unit"]["accel_offset_mps2"]
    assert r.params["ATT_TRIM_Y"] == pytest.approx(math.atan2(-b[0], 9.80665 + b[2]), abs=1.5e-4)


def test_paper_world_has_no_level_calibration_and_no_bias_estimate():
    """The paper's ideal IMU: nothing written, the firmware's defaults (0, off)."""
    r = run_sil("circle", seed=0, profile="paper", link="none", duration_s=0.2)
    assert r.params["ATT_TRIM_Y"] == 0.0 and r.params["ATT_BIAS_TAU"] == 0.0
    assert r.params["ATT_TRIM_CAL"] == 0.0
