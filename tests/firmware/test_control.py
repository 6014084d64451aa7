"""Tests of firmware/src/control.c (2S inner x B outer, docs/model.md §1.3, §2)."""
import math
import sys

import numpy as np
import pytest

from pytwip._twip import ffi, lib

# the independent model (docs/model.md §1.3, Table 1 in double) and the factories
from twiptest import G, L, M, P_, Q_, ROOT, make_module, ref, ref_terms, snapshot, state
from twiptest import control_cfg as cfg_default


def make_ctl(**over):
    return make_module("control", **over)


# ------------------------------------------------------------ model terms

def test_model_terms_at_upright_match_model_md():
    t = ffi.new("twip_model_terms_t *")
    pp = ffi.addressof(lib.twip_plant_params_default)
    assert lib.twip_control_model_terms(pp, 0.0, 0.0, 0.0, t) == lib.TWIP_OK
    # numbers quoted in docs/model.md §1.3
    assert t.g1_radps2_per_nm == pytest.approx(986.9, abs=0.1)
    assert t.g2_mps2_per_nm == pytest.approx(93.47, abs=0.01)
    assert t.g3_radps2_per_nm == pytest.approx(-856.3, abs=0.1)
    assert (t.f1_radps2, t.f2_mps2, t.f3_radps2) == (0.0, 0.0, 0.0)
    # and the intermediate constants of docs/model.md §1.3
    ctl = make_ctl()
    assert ctl.P_kgm2 == pytest.approx(0.0230, abs=1e-6)
    assert ctl.Q_kg == pytest.approx(2.0996, abs=1e-4)
    assert ctl.alpha_kgm2 == pytest.approx(0.004307, abs=1e-6)


@pytest.mark.parametrize("th,thd,w", [(0.3, 1.0, 2.0), (-0.7, -2.5, 0.4), (0.05, 4.0, -6.0)])
def test_model_terms_off_upright_against_independent_formula(th, thd, w):
    t = ffi.new("twip_model_terms_t *")
    pp = ffi.addressof(lib.twip_plant_params_default)
    assert lib.twip_control_model_terms(pp, th, thd, w, t) == lib.TWIP_OK
    got = (t.f1_radps2, t.f2_mps2, t.f3_radps2, t.g1_radps2_per_nm, t.g2_mps2_per_nm,
           t.g3_radps2_per_nm)
    for a, b in zip(got, ref_terms(th, thd, w)):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-5)


def test_open_loop_tilt_pole_from_terms():
    """Linearised open-loop tilt pole sqrt(d f3 / d theta) ~ +22.3 rad/s (docs/model.md §1.3)."""
    t = ffi.new("twip_model_terms_t *")
    pp = ffi.addressof(lib.twip_plant_params_default)
    h = 1e-3
    lib.twip_control_model_terms(pp, h, 0.0, 0.0, t)
    a = t.f3_radps2
    lib.twip_control_model_terms(pp, -h, 0.0, 0.0, t)
    assert math.sqrt((a - t.f3_radps2) / (2 * h)) == pytest.approx(22.3, abs=0.1)


# ---------------------------------------------------- linearised sliding dynamics

def sliding_poles_4x4(c2, c3, c4, K=5.0):
    """Closed loop of (e_s, v, theta, theta_rate) about upright, v_d = 0, with
    the equivalent control and a linear reaching term s2' = -K s2 (docs/model.md §2.5),
    built independently of the C code."""
    f1, f2, f3, g1, g2, g3 = ref_terms(0.0, 0.0, 0.0)
    beta0 = P_ * Q_ - (M * L) ** 2
    a2 = -(M * L) ** 2 * G / beta0  # d f2 / d theta
    a3 = Q_ * M * G * L / beta0     # d f3 / d theta
    b2 = g3 - c4 * g2
    # phi2 = c4 (c2 e_v - a2 th) + c3 thd + a3 th with e_v = -v;  s2 = c4 (c2 e_s - v) + c3 th + thd
    phi = np.array([0.0, -c4 * c2, -c4 * a2 + a3, c3])
    s2 = np.array([c4 * c2, -c4, c3, 1.0])
    tau = -(phi + K * s2) / b2          # row vector: tau = tau . x
    A = np.zeros((4, 4))
    A[0, 1] = -1.0                      # e_s' = e_v = -v
    A[1] = np.array([0, 0, a2, 0]) + g2 * tau
    A[2, 3] = 1.0
    A[3] = np.array([0, 0, a3, 0]) + g3 * tau
    return np.linalg.eigvals(A)


def c_poles(c2, c3, c4):
    a = ffi.new("float[3]")
    pp = ffi.addressof(lib.twip_plant_params_default)
    assert lib.twip_control_sliding_charpoly(pp, c2, c3, c4, a, a + 1, a + 2) == lib.TWIP_OK
    return np.roots([1.0, a[0], a[1], a[2]])


def test_default_surface_gains_are_hurwitz_and_match_independent_4x4():
    cfg = lib.twip_control_cfg_default
    c2, c3, c4 = cfg.c2, cfg.c3, cfg.c4
    assert c4 < 0
    full = sliding_poles_4x4(c2, c3, c4, K=5.0)
    assert np.all(full.real < 0)
    # the 4x4 has the three sliding poles plus the reaching pole -K
    k = np.argmin(np.abs(full + 5.0))
    assert full[k].real == pytest.approx(-5.0, abs=1e-6)
    rest = np.sort_complex(np.delete(full, k))
    mine = np.sort_complex(c_poles(c2, c3, c4))
    assert np.allclose(rest, mine, atol=2e-3 * np.max(np.abs(rest)))
    assert np.max(mine.real) < -2.0  # slowest sliding pole of the tuned gains


def test_positive_c4_has_rhp_pole_and_model_md_examples():
    # docs/model.md §2.5: ~ +0.5 rad/s at c4 = 0.2 with the 3p gains (c2, c3) = (0.4, 4)
    full = sliding_poles_4x4(0.4, 4.0, 0.2)
    assert np.max(full.real) == pytest.approx(0.53, abs=0.05)
    assert np.max(c_poles(0.4, 4.0, 0.2).real) == pytest.approx(0.53, abs=0.05)
    for c2, c3 in [(1, 5), (2, 8), (0.4, 4), (3, 8)]:
        for c4 in [0.05, 0.2, 1.0, 3.0]:
            assert np.max(sliding_poles_4x4(c2, c3, c4).real) > 0
    # the two stable examples quoted in docs/model.md §2.5
    assert np.max(sliding_poles_4x4(2, 8, -5).real) == pytest.approx(-3.5, abs=0.05)
    assert np.max(sliding_poles_4x4(1, 5, -2).real) == pytest.approx(-1.77, abs=0.05)


@pytest.mark.parametrize("c4", [0.2, 0.0, 1.0])
def test_init_refuses_nonnegative_c4(c4):
    ctl = ffi.new("twip_control_t *")
    assert lib.twip_control_init(ctl, cfg_default(c4=c4)) == lib.TWIP_ERR_RANGE


def test_init_refuses_non_hurwitz_surface():
    # c3 tiny with c4 < 0: check against the independent model first
    assert np.max(sliding_poles_4x4(3.0, 0.05, -6.0).real) > 0
    ctl = ffi.new("twip_control_t *")
    assert lib.twip_control_init(ctl, cfg_default(c3=0.05)) == lib.TWIP_ERR_RANGE


def test_init_refuses_c4_where_b2_can_vanish():
    # b2 = g3 - c4 g2 vanishes at theta = 0 for c4 = g3/g2 ~ -9.16
    ctl = ffi.new("twip_control_t *")
    assert lib.twip_control_init(ctl, cfg_default(c4=-9.2)) == lib.TWIP_ERR_RANGE


# ------------------------------------------------------------ init refusals

def test_init_null_and_unknown_types():
    ctl = ffi.new("twip_control_t *")
    cfg = cfg_default()
    assert lib.twip_control_init(ffi.NULL, cfg) == lib.TWIP_ERR_NULL
    assert lib.twip_control_init(ctl, ffi.NULL) == lib.TWIP_ERR_NULL
    # (the six implemented combinations: tests/system/test_controllers.py)
    for inner, outer in [(3, lib.TWIP_OUTER_B), (7, lib.TWIP_OUTER_D), (lib.TWIP_INNER_P, 2),
                         (lib.TWIP_INNER_2S, 9)]:
        assert lib.twip_control_init(ctl, cfg_default(inner=inner, outer=outer)) == \
            lib.TWIP_ERR_INVALID
    assert ctl.initialised == 0


BAD = [
    ("dt_s", 0.0, "RANGE"), ("dt_s", 0.5, "RANGE"), ("dt_s", float("nan"), "NAN"),
    ("lambda2", 0.0, "RANGE"), ("lambda1", -0.1, "RANGE"), ("lambda4", float("inf"), "NAN"),
    ("c1", 0.0, "RANGE"), ("c2", -1.0, "RANGE"), ("b_w_ey_gain", 1.5, "RANGE"),
    ("tau_wheel_max_nm", 0.0, "RANGE"), ("tau_wheel_max_nm", float("nan"), "NAN"),
    ("v_filter_hz", 0.0, "RANGE"), ("v_filter_hz", 50.0, "RANGE"), ("w_filter_hz", -1.0, "RANGE"),
    ("e_s_max_m", 0.0, "RANGE"), ("v_d_max_mps", 0.0, "RANGE"), ("w_d_max_radps", 100.0, "RANGE"),
    ("plant.m_kg", 0.0, "RANGE"), ("plant.r_m", float("nan"), "NAN"), ("plant.jw_kgm2", -1.0, "RANGE"),
    ("sta_v.k1_init", 50.0, "RANGE"), ("sta_v.k1_min", 30.0, "RANGE"), ("sta_w.z_max", 0.0, "RANGE"),
    ("sta_w.k2", -1.0, "RANGE"), ("sta_v.eps", float("nan"), "NAN"),
    ("theta_cmd_max_rad", 0.0, "RANGE"), ("theta_cmd_max_rad", 2.0, "RANGE"),
]


@pytest.mark.parametrize("field,val,code", BAD)
def test_init_refusals_leave_ctx_unchanged(field, val, code):
    ctl = make_ctl()
    ctl.z_v = 1.25
    before = snapshot(ctl)
    assert lib.twip_control_init(ctl, cfg_default(**{field: val})) == getattr(lib, "TWIP_ERR_" + code)
    assert snapshot(ctl) == before


def test_step_before_init_and_null():
    ctl = ffi.new("twip_control_t *")
    out = ffi.new("twip_control_out_t *")
    assert lib.twip_control_step_hold(ctl, state(), 0.0, 0.0, out) == lib.TWIP_ERR_STATE
    assert lib.twip_control_reset(ctl) == lib.TWIP_ERR_STATE
    ctl = make_ctl()
    assert lib.twip_control_step_track(ctl, ffi.NULL, ref(), out) == lib.TWIP_ERR_NULL
    assert lib.twip_control_step_track(ctl, state(), ffi.NULL, out) == lib.TWIP_ERR_NULL
    assert lib.twip_control_step_track(ctl, state(), ref(), ffi.NULL) == lib.TWIP_ERR_NULL
    assert lib.twip_control_step_hold(ctl, state(), 0.0, 0.0, ffi.NULL) == lib.TWIP_ERR_NULL


# ------------------------------------------------------------ NaN refusal

@pytest.mark.parametrize("where,field", [("est", "theta_rad"), ("est", "x_m"), ("est", "w_radps"),
                                         ("ref", "x_m"), ("ref", "dw_radps2"), ("ref", "v_mps")])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nan_refused_ctx_unchanged_out_zero(where, field, bad):
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    est, rf = state(theta_rad=0.1, x_m=1.0), ref(x_m=1.2, v_mps=0.5)
    assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_OK
    assert out.tau_v_nm != 0.0
    before = snapshot(ctl)
    setattr(est if where == "est" else rf, field, bad)
    assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_ERR_NAN
    assert snapshot(ctl) == before
    assert (out.tau_l_nm, out.tau_r_nm, out.tau_v_nm, out.tau_w_nm) == (0.0, 0.0, 0.0, 0.0)


def test_hold_refuses_nan_and_range():
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    before = snapshot(ctl)
    assert lib.twip_control_step_hold(ctl, state(), float("nan"), 0.0, out) == lib.TWIP_ERR_NAN
    assert lib.twip_control_step_hold(ctl, state(), 0.0, 1e3, out) == lib.TWIP_ERR_RANGE
    assert lib.twip_control_step_hold(ctl, state(theta_rad=float("nan")), 0.0, 0.0, out) == \
        lib.TWIP_ERR_NAN
    assert snapshot(ctl) == before


# ------------------------------------------------------------ outer loop

def test_kanayama_errors_circle_start():
    """Circle start (1.3, -0.3, 2pi/3) against reference (1, 0, pi/2) at t = 0,
    hand computed: dx = -0.3, dy = 0.3."""
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    d = 2 * math.pi / 3
    est = state(x_m=1.3, y_m=-0.3, delta_rad=d, theta_rad=0.2)
    rf = ref(x_m=1.0, y_m=0.0, delta_rad=math.pi / 2, v_mps=0.5, w_radps=0.5)
    assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_OK
    ex = -0.3 * math.cos(d) + 0.3 * math.sin(d)
    ey = 0.3 * math.sin(d) + 0.3 * math.cos(d)
    assert out.e_x_m == pytest.approx(ex, abs=1e-6) and ex == pytest.approx(0.4098, abs=1e-4)
    assert out.e_y_m == pytest.approx(ey, abs=1e-6) and ey == pytest.approx(0.1098, abs=1e-4)
    assert out.e_delta_rad == pytest.approx(-math.pi / 6, abs=1e-6)


def test_heading_error_is_wrapped():
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    assert lib.twip_control_step_track(ctl, state(delta_rad=3.0), ref(delta_rad=-3.0), out) == 0
    assert out.e_delta_rad == pytest.approx(2 * math.pi - 6.0, abs=1e-5)


def b_law(ex, ey, ed, vr, wr, dwr, l1, l2, l3, l4, gain):
    """docs/model.md §2.3: z = e_x - l1 tanh(w_r) e_y, z' = -l2 z, with the yaw rate of
    the error kinematics at w = w_r and the reference's own dw_r."""
    th = math.tanh(wr)
    wd = wr + 2 * l3 * vr * ey * math.cos(ed / 2) + l4 * math.sin(ed / 2)
    vd = (vr * math.cos(ed) + l2 * ex + gain * wr * ey + l1 * th * wr * ex
          - l1 * th * (vr * math.sin(ed) + l2 * ey) - l1 * (1 - th * th) * dwr * ey)
    return vd, wd


@pytest.mark.parametrize("gain", [0.0, 1.0])
def test_b_law_outputs_first_tick(gain):
    """The B law by hand, with the reference's yaw acceleration in the l1 term."""
    l1, l2, l3, l4 = 0.4, 1.3, 2.0, 3.0
    ctl = make_ctl(lambda1=l1, lambda2=l2, lambda3=l3, lambda4=l4, b_w_ey_gain=gain,
                   v_d_max_mps=10.0, w_d_max_radps=50.0)
    out = ffi.new("twip_control_out_t *")
    est = state(x_m=0.1, y_m=-0.2, delta_rad=0.3, w_radps=0.8, v_mps=0.2)
    rf = ref(x_m=0.5, y_m=0.1, delta_rad=0.9, v_mps=0.6, w_radps=0.2, dw_radps2=0.7)
    assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_OK
    vd, wd = b_law(out.e_x_m, out.e_y_m, out.e_delta_rad, 0.6, 0.2, 0.7, l1, l2, l3, l4, gain)
    assert out.v_d_mps == pytest.approx(vd, rel=1e-5)
    assert out.w_d_radps == pytest.approx(wd, rel=1e-5)
    assert out.dv_d_mps2 == 0.0 and out.dw_d_radps2 == 0.0  # first tick: zero
    assert out.v_ref_mps == pytest.approx(0.2) and out.w_ref_radps == pytest.approx(0.8)


def test_b_law_ignores_measured_yaw_rate_and_prefilter_derivative():
    """B's v_d depends on the reference's w_r and dw_r, not on the measured yaw rate nor on
    the w_d prefilter's derivative state (which steps with w_d; docs/model.md §2.3): two
    ticks whose measured w differs by 2 rad/s, the second after a w_d step, give the
    same v_d as the formula."""
    l1, l2, l3, l4 = 0.8, 0.3, 20.0, 25.0
    rf = ref(x_m=0.3, y_m=0.15, delta_rad=0.5, v_mps=0.5, w_radps=0.5, dw_radps2=-0.4)
    for w_meas in (-1.0, 1.0):
        ctl = make_ctl(lambda1=l1, lambda2=l2, lambda3=l3, lambda4=l4,
                       v_d_max_mps=10.0, w_d_max_radps=50.0)
        out = ffi.new("twip_control_out_t *")
        assert lib.twip_control_step_track(ctl, state(w_radps=0.0), ref(), out) == lib.TWIP_OK
        est = state(x_m=0.05, y_m=-0.1, delta_rad=0.1, w_radps=w_meas, v_mps=0.3)
        assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_OK
        assert abs(out.dw_d_radps2) > 10.0            # the prefilter derivative moved
        vd, _ = b_law(out.e_x_m, out.e_y_m, out.e_delta_rad, 0.5, 0.5, -0.4, l1, l2, l3, l4, 0.0)
        assert out.v_d_mps == pytest.approx(vd, rel=1e-5)


def test_b_law_lambda1_term_moves_v_d():
    """B's own term is active at the firmware's defaults: on the paper circle's
    w_r = 0.5 rad/s, a 0.1 m lateral error (e_x = e_d = 0) moves B's v_d by
    -lambda1 tanh(w_r) lambda2 e_y against the same B with lambda1 = 0
    (docs/model.md §2.3)."""
    from pytwip.firmware import Firmware
    fw = Firmware()
    names = ("CTRL_L1", "CTRL_L2", "CTRL_L3", "CTRL_L4", "CTRL_B_WEY")
    l1, l2, l3, l4, gain = (fw.get_param(k) for k in names)
    assert l1 >= 0.2 / math.tanh(0.5)           # the bound of docs/model.md §2.3
    est = state(x_m=0.0, y_m=0.0, delta_rad=0.0, w_radps=0.5, v_mps=0.5)
    rf = ref(x_m=0.0, y_m=0.1, delta_rad=0.0, v_mps=0.5, w_radps=0.5)
    vds = {}
    for lam1 in (l1, 0.0):
        ctl = make_ctl(lambda1=lam1, lambda2=l2, lambda3=l3, lambda4=l4, b_w_ey_gain=gain)
        out = ffi.new("twip_control_out_t *")
        assert lib.twip_control_step_track(ctl, est, rf, out) == lib.TWIP_OK
        vds[lam1] = out.v_d_mps
    th = math.tanh(0.5)
    assert vds[l1] - vds[0.0] == pytest.approx(-l1 * th * l2 * 0.1, rel=1e-4)
    assert vds[l1] - vds[0.0] < -0.005          # 5 mm/s for a 0.1 m lateral error


def kanayama(x, y, d, xr, yr, dr):
    dx, dy = xr - x, yr - y
    return (dx * math.cos(d) + dy * math.sin(d), -dx * math.sin(d) + dy * math.cos(d),
            (dr - d + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("gain,exact", [(1.0, True), (0.0, False)])
def test_backstepping_derivation_zdot(gain, exact):
    """Drive the true kinematics with v = v_d and the vehicle turning at the reference's
    w_r (which itself accelerates, dw_r != 0, on a turning reference) and check
    z' = -l2 z for z = e_x - l1 tanh(w_r) e_y by finite differences: exact with the
    derived w e_y term, off by +w_r e_y without (3p)."""
    l1, l2 = 0.5, 1.5
    wr, dwr, vr, dr = 0.9, 0.6, 0.5, 0.4
    x, y, d = 0.0, 0.0, 0.1
    xr, yr = 0.3, 0.25
    ex, ey, ed = kanayama(x, y, d, xr, yr, dr)
    vd, _ = b_law(ex, ey, ed, vr, wr, dwr, l1, l2, 1.0, 1.0, gain)
    h = 1e-6
    x2, y2, d2 = x + h * vd * math.cos(d), y + h * vd * math.sin(d), d + h * wr
    xr2, yr2, dr2 = xr + h * vr * math.cos(dr), yr + h * vr * math.sin(dr), dr + h * wr
    ex2, ey2, _ = kanayama(x2, y2, d2, xr2, yr2, dr2)
    z1 = ex - l1 * math.tanh(wr) * ey
    z2 = ex2 - l1 * math.tanh(wr + h * dwr) * ey2
    zdot = (z2 - z1) / h
    if exact:
        assert zdot == pytest.approx(-l2 * z1, abs=1e-5)
    else:
        assert zdot == pytest.approx(-l2 * z1 + wr * ey, abs=1e-5)
        assert abs(wr * ey) > 1e-2


# ------------------------------------------------------------ inner loop

def test_torque_split_and_limits():
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    for th, w_d in [(0.05, 0.0), (0.01, 1.0), (-0.3, 2.0), (0.6, -3.0)]:
        lib.twip_control_reset(ctl)
        assert lib.twip_control_step_hold(ctl, state(theta_rad=th), 0.0, w_d, out) == lib.TWIP_OK
        assert out.tau_v_nm == pytest.approx(out.tau_l_nm + out.tau_r_nm, abs=1e-6)
        assert out.tau_w_nm == pytest.approx(out.tau_r_nm - out.tau_l_nm, abs=1e-6)
        assert abs(out.tau_l_nm) <= 0.8 + 1e-6 and abs(out.tau_r_nm) <= 0.8 + 1e-6


def test_lean_limit_clamps_speed_part_of_s2():
    """A 1 m/s speed error asks for at most theta_cmd_max of lean: s2 on an
    upright vehicle is the clamped speed part -c3 theta_cmd_max (c4 < 0)."""
    cfg = lib.twip_control_cfg_default
    ctl = make_ctl(v_filter_hz=15.0)
    out = ffi.new("twip_control_out_t *")
    for _ in range(100):  # prefilter settles at v_d = 1 while the state stays at rest
        lib.twip_control_step_hold(ctl, state(), 1.0, 0.0, out)
    es = ctl.e_s_m  # integrated only while e_v was still small
    for _ in range(100):
        lib.twip_control_step_hold(ctl, state(), 1.0, 0.0, out)
    assert out.v_ref_mps == pytest.approx(1.0, abs=1e-3)
    assert out.s2_radps == pytest.approx(-cfg.c3 * cfg.theta_cmd_max_rad, rel=1e-5)
    assert ctl.e_s_m == es  # frozen while clamped
    lib.twip_control_reset(ctl)
    for _ in range(200):
        lib.twip_control_step_hold(ctl, state(), 0.01, 0.0, out)
    assert out.s2_radps == pytest.approx(cfg.c4 * (cfg.c2 * ctl.e_s_m + 0.01), rel=0.05)


def test_balance_torque_sign_and_equivalent_control():
    """Upright at rest, theta small: first tick (z = 0, e_s = 0, filters 0):
    tau_v = (w2 - phi2)/b2 with s2 = c3 theta, computed independently."""
    cfg = lib.twip_control_cfg_default
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    th = 0.02
    assert lib.twip_control_step_hold(ctl, state(theta_rad=th), 0.0, 0.0, out) == lib.TWIP_OK
    f1, f2, f3, g1, g2, g3 = ref_terms(th, 0.0, 0.0)
    s2 = cfg.c3 * th
    w2 = -cfg.sta_v.k1_init * math.sqrt(abs(s2)) * math.copysign(1, s2) - cfg.sta_v.k2 * s2
    phi2 = cfg.c4 * (0.0 - f2) + f3
    tau_v = (w2 - phi2) / (g3 - cfg.c4 * g2)
    assert out.s2_radps == pytest.approx(s2, rel=1e-5)
    assert out.tau_v_nm == pytest.approx(tau_v, rel=1e-4)
    assert out.tau_v_nm > 0  # leaning forward -> drive the wheels forward
    assert out.tau_w_nm == pytest.approx(0.0, abs=1e-7)


def test_anti_windup_under_sustained_saturation():
    """Hold a large constant tilt with a tiny torque limit: the actuator is
    saturated every tick, so z, k1 and the integrators must not wind up."""
    ctl = make_ctl(tau_wheel_max_nm=0.01)
    out = ffi.new("twip_control_out_t *")
    est = state(theta_rate_radps=0.0, theta_rad=0.3)
    zs = []
    for _ in range(4000):  # 20 s
        assert lib.twip_control_step_hold(ctl, est, 0.0, 0.0, out) == lib.TWIP_OK
        assert out.saturated
        zs.append((ctl.z_v, ctl.z_w, ctl.k1_v, ctl.e_s_m))
    zs = np.array(zs)
    cfg = lib.twip_control_cfg_default
    assert np.all(np.abs(zs[:, 0]) <= cfg.sta_v.z_max) and np.all(np.abs(zs[:, 1]) <= cfg.sta_w.z_max)
    # frozen: the integrator would push deeper into the limit, so it stays at 0
    assert np.max(np.abs(zs[:, 0])) == 0.0
    assert np.max(zs[:, 2]) <= cfg.sta_v.k1_init + 1e-6
    assert np.max(np.abs(zs[:, 3])) == 0.0
    # s2 changing sign while still saturated: z may unwind, but stays bounded
    ctl3 = make_ctl(tau_wheel_max_nm=0.01)
    est3 = state(theta_rad=0.3, v_mps=-0.5, w_radps=-1.0)
    for _ in range(4000):
        lib.twip_control_step_hold(ctl3, est3, 0.0, 0.0, out)
        assert out.saturated
        assert abs(ctl3.z_v) <= cfg.sta_v.z_max and abs(ctl3.z_w) <= cfg.sta_w.z_max
        assert ctl3.k1_v <= cfg.sta_v.k1_init + 1e-6
    # the same situation without saturation does move z (so the check can fail)
    ctl2 = make_ctl(tau_wheel_max_nm=100.0)
    for _ in range(200):
        lib.twip_control_step_hold(ctl2, est, 0.0, 0.0, out)
    assert not out.saturated
    assert abs(ctl2.z_v) > 1.0


def test_z_bound_without_saturation():
    ctl = make_ctl(tau_wheel_max_nm=100.0, **{"sta_v.z_max": 0.5})
    out = ffi.new("twip_control_out_t *")
    est = state(theta_rad=0.3)
    for _ in range(2000):
        lib.twip_control_step_hold(ctl, est, 0.0, 0.0, out)
        assert abs(ctl.z_v) <= 0.5
    assert abs(ctl.z_v) == pytest.approx(0.5)


def test_adaptive_gain_bounded_and_reset():
    ctl = make_ctl(tau_wheel_max_nm=100.0)
    out = ffi.new("twip_control_out_t *")
    est = state(theta_rad=0.3)
    cfg = lib.twip_control_cfg_default
    for _ in range(4000):
        lib.twip_control_step_hold(ctl, est, 0.0, 0.0, out)
        assert cfg.sta_v.k1_min <= ctl.k1_v <= cfg.sta_v.k1_max
    assert ctl.k1_v == pytest.approx(cfg.sta_v.k1_max)  # |s| > mu all the time -> grows to max
    assert lib.twip_control_reset(ctl) == lib.TWIP_OK
    assert ctl.k1_v == cfg.sta_v.k1_init and ctl.z_v == 0.0 and ctl.e_s_m == 0.0
    assert ctl.have_prev == 0
    lib.twip_control_step_hold(ctl, est, 0.3, 0.0, out)
    assert out.dv_d_mps2 == 0.0  # first tick after reset: zero derivative


def test_prefilter_derivative_is_consistent():
    """The derivative fed forward is the derivative of the tracked (filtered) command."""
    ctl = make_ctl()
    out = ffi.new("twip_control_out_t *")
    vals = []
    for _ in range(200):
        lib.twip_control_step_hold(ctl, state(), 0.5, 1.0, out)
        vals.append((out.v_ref_mps, out.dv_d_mps2, out.w_ref_radps, out.dw_d_radps2))
    v = np.array(vals)
    dt = 0.005
    assert np.allclose(np.diff(v[:, 0]) / dt, v[1:, 1], atol=1e-3)
    assert np.allclose(np.diff(v[:, 2]) / dt, v[1:, 3], atol=1e-3)
    assert v[-1, 0] == pytest.approx(0.5, abs=1e-3) and v[-1, 2] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(v[:, 0]) >= -1e-7)  # critically damped: no overshoot


# ------------------------------------------------------------ closed loop with the plant

sys.path.insert(0, str(ROOT / "tools" / "tuning"))
plant_mod = pytest.importorskip("hil_sim.plant")
import closed_loop  # noqa: E402


@pytest.fixture(scope="module")
def runs():
    out = {}
    for kind in ("circle", "trifolium", "hexagon"):
        log, div = closed_loop.run(kind)
        out[kind] = (log, div, closed_loop.metrics(log, div))
    return out


@pytest.mark.slow
def test_closed_loop_no_divergence_and_torque_limits(runs):
    for kind, (log, div, m) in runs.items():
        assert not div, kind
        assert log[-1, 0] > {"circle": 29.9, "trifolium": 62.7, "hexagon": 47.9}[kind]
        assert m["max_tau_wheel"] <= 0.8 + 1e-6
        assert np.max(np.abs(log[:, 3])) < 0.3  # lean limit 0.25 rad + transient


@pytest.mark.slow
def test_closed_loop_circle_targets():
    # the paper's targets with the paper world's speed-tilt gain, k2 = 10: the shipped
    # STV_K2 = 45 (robust to the vehicle population, docs/model.md §2.6.1) settles the
    # nominal vehicle's tilt in 1.98 s, not the paper's 1.55 s
    log, div = closed_loop.run("circle", cfg=closed_loop.make_cfg(**{"sta_v.k2": 10.0}))
    m = closed_loop.metrics(log, div)
    assert m["ts_theta"] <= 1.55          # paper: 1.55 s
    for k in ("ts_ex", "ts_ey", "ts_ed"):
        assert m[k] <= 7.0, k
    assert m["max_pos_err_after5"] < 0.05


@pytest.mark.slow
def test_closed_loop_trifolium_tracks(runs):
    m = runs["trifolium"][2]
    for k in ("ts_ex", "ts_ey", "ts_ed"):
        assert m[k] <= 8.0, k
    assert m["max_pos_err_after5"] < 0.1
    # the trifolium's own accelerations need ~0.011 rad of tilt: stays near that
    assert m["max_theta_after5"] < 0.02


@pytest.mark.slow
def test_closed_loop_hexagon_initial_transient(runs):
    """Tilt settles from theta0 = 0.2 rad well before the first vertex (t = 4 s)."""
    m = runs["hexagon"][2]
    assert m["ts_theta_first4s"] <= 2.3
