"""The estimator: dead reckoning, UWB correction with lever arm, gating, refusals."""
import math

import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg


def make(**over):
    return make_module("estimator", **over)


def test_init_refuses_bad_config_and_leaves_ctx():
    est = make()
    est.s.x_m = 1.25
    cfg = module_cfg("estimator")
    cfg.uwb_sigma_m = float("nan")
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_NAN
    cfg.uwb_sigma_m = 0.0
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_RANGE
    cfg.uwb_sigma_m = 0.1
    cfg.dt_s = 0.5
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_RANGE
    assert est.s.x_m == 1.25
    assert lib.twip_estimator_init(ffi.NULL, cfg) == lib.TWIP_ERR_NULL


def test_dead_reckoning_straight_and_circle():
    est = make(dt_s=0.005)
    lib.twip_estimator_set_heading(est, math.pi / 2)
    for _ in range(200):  # 1 s at 0.5 m/s heading +Y
        assert lib.twip_estimator_predict(est, 0.0, 0.0, 0.5, 0.0) == lib.TWIP_OK
    assert est.s.x_m == pytest.approx(0.0, abs=1e-5)
    assert est.s.y_m == pytest.approx(0.5, abs=1e-5)
    # full circle of radius 1: v = 0.5, w = 0.5 for 4*pi seconds returns to start
    est = make(dt_s=0.005)
    n = round(4 * math.pi / 0.005)
    for _ in range(n):
        lib.twip_estimator_predict(est, 0.0, 0.0, 0.5, 0.5)
    # midpoint integration: closing error is second order in dt
    assert math.hypot(est.s.x_m, est.s.y_m) < 2e-3
    assert abs(lib.twip_wrap_pi(est.s.delta_rad - (n * 0.005 * 0.5))) < 1e-3


def test_predict_refuses_nan_and_changes_nothing():
    est = make()
    lib.twip_estimator_predict(est, 0.1, 0.2, 0.3, 0.4)
    before = (est.s.x_m, est.s.y_m, est.s.delta_rad, est.s.theta_rad)
    assert lib.twip_estimator_predict(est, float("nan"), 0.0, 0.0, 0.0) == lib.TWIP_ERR_NAN
    assert lib.twip_estimator_predict(est, 0.0, 0.0, float("inf"), 0.0) == lib.TWIP_ERR_NAN
    assert (est.s.x_m, est.s.y_m, est.s.delta_rad, est.s.theta_rad) == before


def test_first_fix_snaps_with_lever_arm_then_only_ranges_update():
    h = 0.15
    est = make(tag_height_m=h, pos0_sigma_m=0.2)
    lib.twip_estimator_set_heading(est, 0.0)
    theta = 0.2
    lib.twip_estimator_predict(est, theta, 0.0, 0.0, 0.0)
    # ranges are refused until a least-squares fix has initialised the position
    assert lib.twip_estimator_uwb_range(est, 0, 5.0) == lib.TWIP_ERR_STATE
    # tag leans forward (+X) by h sin(theta): the axle is behind the tag
    assert lib.twip_estimator_uwb_fix(est, 1.0, 2.0) == lib.TWIP_OK
    assert est.s.x_m == pytest.approx(1.0 - h * math.sin(theta), abs=1e-6)
    assert est.s.y_m == pytest.approx(2.0, abs=1e-6)
    assert est.pos_valid and est.n_fix_snaps == 1
    assert est.P[0][0] == pytest.approx(0.04, rel=1e-6) and est.P[0][1] == 0.0
    # while the filter runs, further fixes are not used (the ranges are)
    assert lib.twip_estimator_uwb_fix(est, 1.2, 2.0) == lib.TWIP_ERR_STATE
    assert est.s.x_m == pytest.approx(1.0 - h * math.sin(theta), abs=1e-6)
    assert lib.twip_estimator_uwb_fix(est, float("nan"), 0.0) == lib.TWIP_ERR_NAN
    assert lib.twip_estimator_uwb_fix(est, 2000.0, 0.0) == lib.TWIP_ERR_RANGE
    assert est.n_fix_snaps == 1
