"""The estimator: dead reckoning, UWB correction with lever arm, gating, refusals."""
import math

import pytest

from pytwip._twip import ffi, lib


def make(**over):
    cfg = ffi.new("twip_estimator_cfg_t *", lib.twip_estimator_cfg_default)
    for k, v in over.items():
        setattr(cfg, k, v)
    est = ffi.new("twip_estimator_t *")
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_OK
    return est


def test_init_refuses_bad_config_and_leaves_ctx():
    est = make()
    est.s.x_m = 1.25
    cfg = ffi.new("twip_estimator_cfg_t *", lib.twip_estimator_cfg_default)
    cfg.uwb_gain = float("nan")
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_NAN
    cfg.uwb_gain = 1.5
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_RANGE
    cfg.uwb_gain = 0.3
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


def test_first_fix_snaps_with_lever_arm_then_blends():
    h = 0.15
    est = make(tag_height_m=h, uwb_gain=0.5)
    lib.twip_estimator_set_heading(est, 0.0)
    theta = 0.2
    lib.twip_estimator_predict(est, theta, 0.0, 0.0, 0.0)
    # tag leans forward (+X) by h sin(theta): the axle is behind the tag
    assert lib.twip_estimator_uwb_fix(est, 1.0, 2.0) == lib.TWIP_OK
    assert est.s.x_m == pytest.approx(1.0 - h * math.sin(theta), abs=1e-6)
    assert est.s.y_m == pytest.approx(2.0, abs=1e-6)
    assert est.pos_valid
    # a second fix 0.2 m away blends in half of the innovation
    x0 = est.s.x_m
    assert lib.twip_estimator_uwb_fix(est, 1.2, 2.0) == lib.TWIP_OK
    assert est.s.x_m == pytest.approx(x0 + 0.1, abs=1e-6)
    assert est.n_fix_accepted == 2


def test_gate_rejects_outlier_then_reacquires():
    est = make(uwb_gate_m=0.5, uwb_reacquire_n=3)
    lib.twip_estimator_uwb_fix(est, 0.0, 0.0)
    for i in range(3):
        assert lib.twip_estimator_uwb_fix(est, 5.0, 0.0) == lib.TWIP_ERR_RANGE
        assert est.s.x_m == 0.0
    assert est.n_fix_rejected == 3
    # after reacquire_n consecutive rejections the next fix re-snaps
    assert lib.twip_estimator_uwb_fix(est, 5.0, 0.0) == lib.TWIP_OK
    assert est.s.x_m == pytest.approx(5.0)
    assert lib.twip_estimator_uwb_fix(est, float("nan"), 0.0) == lib.TWIP_ERR_NAN
    assert est.s.x_m == pytest.approx(5.0)
