"""The six inner x outer combinations (docs/model.md §2): outer D, inner S and P,
checked against hand computations in Python, their selection and parameter
rules, and a closed-loop run of each combination on each path."""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib
from pytwip.firmware import TwipError

from twiptest import BareFirmware as Firmware  # hand-fed bursts (no MPU-6050 start-up)
from twiptest import ROOT, feed, hold_upright, ref, ref_terms, snapshot, state, tilted
from twiptest import control_cfg as cfg_default

INNERS = {"P": lib.TWIP_INNER_P, "S": lib.TWIP_INNER_S, "2S": lib.TWIP_INNER_2S}
OUTERS = {"D": lib.TWIP_OUTER_D, "B": lib.TWIP_OUTER_B}
COMBOS = [f"{i}-{o}" for i in INNERS for o in OUTERS]


def f32(x):
    return float(np.float32(x))


def init(**over):
    ctl = ffi.new("twip_control_t *")
    st = lib.twip_control_init(ctl, cfg_default(**over))
    assert st == lib.TWIP_OK, st
    return ctl


def prefilter(x, dx, u, f_hz, dt):
    wf = 2 * math.pi * f_hz
    dx = dx + dt * (wf * wf * (u - x) - 2 * wf * dx)
    return x + dt * dx, dx


def clamp(x, lo, hi):
    return min(max(x, lo), hi)


# ------------------------------------------------------------------ selection

@pytest.mark.parametrize("combo", COMBOS)
def test_each_combination_initialises_and_steps(combo):
    i, o = combo.split("-")
    ctl = init(inner=INNERS[i], outer=OUTERS[o])
    assert ctl.cfg.inner == INNERS[i] and ctl.cfg.outer == OUTERS[o]
    out = ffi.new("twip_control_out_t *")
    est = state(x_m=1.3, y_m=-0.3, delta_rad=2.0, theta_rad=0.1)
    for _ in range(3):
        assert lib.twip_control_step_track(ctl, est, ref(x_m=1.0, delta_rad=math.pi / 2,
                                                         v_mps=0.5, w_radps=0.5), out) == lib.TWIP_OK
    assert math.isfinite(out.tau_l_nm) and math.isfinite(out.tau_r_nm)
    assert out.v_d_mps != 0.0 and out.e_x_m != 0.0
    # leaning forward at rest: every inner loop drives the wheels under the body
    ctl = init(inner=INNERS[i], outer=OUTERS[o])
    assert lib.twip_control_step_hold(ctl, state(theta_rad=0.1), 0.0, 0.0, out) == lib.TWIP_OK
    assert out.tau_v_nm > 0.0


def test_unknown_types_are_invalid_and_change_nothing():
    ctl = init()
    before = snapshot(ctl)
    for inner, outer in ((3, lib.TWIP_OUTER_B), (255, lib.TWIP_OUTER_D), (lib.TWIP_INNER_S, 2),
                         (lib.TWIP_INNER_P, 5)):
        assert lib.twip_control_init(ctl, cfg_default(inner=inner, outer=outer)) == lib.TWIP_ERR_INVALID
    assert snapshot(ctl) == before


BAD_SP = [("s_k1_radps2", 0.0, "RANGE"), ("s_k2_radps2", -1.0, "RANGE"), ("s_k2_radps2", 2e4, "RANGE"),
          ("s_phi1_radps", 0.0, "RANGE"), ("s_phi2_radps", 200.0, "RANGE"),
          ("s_phi2_radps", float("nan"), "NAN"), ("p_kp_nm_per_rad", 0.0, "RANGE"),
          ("p_kp_nm_per_rad", 101.0, "RANGE"), ("p_ki_nm_per_rads", -1.0, "RANGE"),
          ("p_kd_nms_per_rad", float("inf"), "NAN"), ("p_vkp_rad_per_mps", 11.0, "RANGE"),
          ("p_vki_rad_per_m", -0.1, "RANGE"), ("p_wkp_nms_per_rad", -0.1, "RANGE"),
          ("p_wki_nm_per_rad", 1001.0, "RANGE"), ("p_wkd_nms2_per_rad", 11.0, "RANGE"),
          ("p_i_max_nm", 0.0, "RANGE"), ("p_i_max_nm", float("nan"), "NAN")]


@pytest.mark.parametrize("field,value,code", BAD_SP)
@pytest.mark.parametrize("inner", ["P", "S", "2S"])
def test_s_and_p_gains_are_validated(field, value, code, inner):
    ctl = init()
    before = snapshot(ctl)
    st = lib.twip_control_init(ctl, cfg_default(inner=INNERS[inner], **{field: value}))
    assert st == getattr(lib, f"TWIP_ERR_{code}")
    assert snapshot(ctl) == before


def test_surface_checks_apply_to_s_and_2s_not_p():
    # c4 = -9.2: b2 = g3 - c4 g2 vanishes near upright (test_control.py); c2 = 0.01,
    # c3 = 0.01 with c4 = -6 fails the Routh test
    for over in ({"c4": -9.2}, {"c3": 0.01, "c2": 900.0}):
        for inner in ("S", "2S"):
            ctl = ffi.new("twip_control_t *")
            assert lib.twip_control_init(ctl, cfg_default(inner=INNERS[inner], **over)) == \
                lib.TWIP_ERR_RANGE, (inner, over)
        init(inner=lib.TWIP_INNER_P, **over)   # P does not use the surfaces


# ------------------------------------------------------------------ outer D

def test_outer_d_speed_law_by_hand():
    l2, l3, l4 = 0.7, 12.0, 9.0
    # D reads its own gains (d_lambda*); B's lambda1..4 set to other values must not matter
    ctl = init(inner=lib.TWIP_INNER_S, outer=lib.TWIP_OUTER_D, lambda1=1.5, lambda2=2 * l2,
               lambda3=2 * l3, lambda4=2 * l4, b_w_ey_gain=1.0, d_lambda2=l2, d_lambda3=l3,
               d_lambda4=l4)
    x, y, d = 0.2, -0.1, 0.3
    # a turning reference: B's coupling is scheduled on w_r (docs/model.md §2.3)
    xr, yr, dr, vr, wr = 0.5, 0.1, 0.6, 0.4, 0.8
    out = ffi.new("twip_control_out_t *")
    assert lib.twip_control_step_track(ctl, state(x_m=x, y_m=y, delta_rad=d, w_radps=0.8),
                                       ref(x_m=xr, y_m=yr, delta_rad=dr, v_mps=vr, w_radps=wr),
                                       out) == lib.TWIP_OK
    ex = (xr - x) * math.cos(d) + (yr - y) * math.sin(d)
    ey = -(xr - x) * math.sin(d) + (yr - y) * math.cos(d)
    ed = dr - d
    # D ignores lambda1..4 and the w e_y term of B (docs/model.md §2.2)
    assert out.v_d_mps == pytest.approx(vr * math.cos(ed) + l2 * ex, rel=1e-5)
    assert out.w_d_radps == pytest.approx(wr + 2 * l3 * vr * ey * math.cos(ed / 2) + l4 * math.sin(ed / 2),
                                          rel=1e-5)
    # B with the same lambda2..4 differs (lambda1, w e_y), and has the same w_d
    ctb = init(inner=lib.TWIP_INNER_S, outer=lib.TWIP_OUTER_B, lambda1=1.5, lambda2=l2,
               lambda3=l3, lambda4=l4, b_w_ey_gain=1.0, d_lambda2=2 * l2, d_lambda3=2 * l3,
               d_lambda4=2 * l4)
    ob = ffi.new("twip_control_out_t *")
    lib.twip_control_step_track(ctb, state(x_m=x, y_m=y, delta_rad=d, w_radps=0.8),
                                ref(x_m=xr, y_m=yr, delta_rad=dr, v_mps=vr, w_radps=wr), ob)
    assert abs(ob.v_d_mps - out.v_d_mps) > 0.05
    assert ob.w_d_radps == out.w_d_radps


def test_outer_d_clamps_v_d():
    ctl = init(outer=lib.TWIP_OUTER_D, v_d_max_mps=0.5)
    out = ffi.new("twip_control_out_t *")
    lib.twip_control_step_track(ctl, state(), ref(x_m=10.0, v_mps=0.3), out)
    assert out.v_d_mps == pytest.approx(0.5)
    assert out.e_x_m == pytest.approx(10.0)


def test_d_equals_b_when_lambda1_and_w_ey_are_zero():
    """With lambda1 = 0, CTRL_B_WEY = 0 and D's gains equal to B's, the B law is
    the D law (the defaults differ: test_d_and_b_defaults_differ_as_the_laws_do)."""
    g = dict(lambda2=0.6, lambda3=15.0, lambda4=12.0)
    d = dict(d_lambda2=0.6, d_lambda3=15.0, d_lambda4=12.0)
    a = init(outer=lib.TWIP_OUTER_D, lambda1=0.0, b_w_ey_gain=0.0, **g, **d)
    b = init(outer=lib.TWIP_OUTER_B, lambda1=0.0, b_w_ey_gain=0.0, **g, **d)
    oa, ob = ffi.new("twip_control_out_t *"), ffi.new("twip_control_out_t *")
    rng = np.random.default_rng(1)
    for _ in range(50):
        est = state(x_m=rng.normal(), y_m=rng.normal(), delta_rad=rng.uniform(-3, 3),
                    v_mps=rng.normal(0, 0.3), w_radps=rng.normal(0, 0.5), theta_rad=rng.normal(0, 0.05))
        r = ref(x_m=rng.normal(), y_m=rng.normal(), delta_rad=rng.uniform(-3, 3), v_mps=0.5, w_radps=0.3)
        lib.twip_control_step_track(a, est, r, oa)
        lib.twip_control_step_track(b, est, r, ob)
        assert (oa.v_d_mps, oa.tau_l_nm, oa.tau_r_nm) == (ob.v_d_mps, ob.tau_l_nm, ob.tau_r_nm)


# ------------------------------------------------------------------ inner S

def s_reference(c, est, vf, dvf, wf, dwf, e_s, e_psi):
    """docs/model.md §2.5 in the brief's form: tau_w = [c1 e_w + w_d' - f1 + K1 sat(s1/phi1)]/g1,
    tau_v = [c4 (c2 e_v + v_d' - f2) + c3 theta' + f3 + K2 sat(s2/phi2)]/(c4 g2 - g3)."""
    th, thd, w, v = est["theta_rad"], est["theta_rate_radps"], est["w_radps"], est["v_mps"]
    f1, f2, f3, g1, g2, g3 = ref_terms(th, thd, w)
    e_w, e_v = wf - w, vf - v
    s1 = c.c1 * e_psi + e_w
    us_lim = c.c3 * c.theta_cmd_max_rad
    us_raw = c.c4 * (c.c2 * e_s + e_v)
    clamped = abs(us_raw) > us_lim
    s2 = clamp(us_raw, -us_lim, us_lim) + c.c3 * th + thd
    c4e = 0.0 if clamped else c.c4
    sat = lambda x: clamp(x, -1.0, 1.0)
    tau_w = (c.c1 * e_w + dwf - f1 + c.s_k1_radps2 * sat(s1 / c.s_phi1_radps)) / g1
    tau_v = (c4e * (c.c2 * e_v + dvf - f2) + c.c3 * thd + f3 +
             c.s_k2_radps2 * sat(s2 / c.s_phi2_radps)) / (c4e * g2 - g3)
    return tau_w, tau_v, s1, s2, clamped


@pytest.mark.parametrize("est,cmd", [
    (dict(theta_rad=0.05, theta_rate_radps=-0.3, v_mps=0.1, w_radps=0.2), (0.3, 0.5)),   # in the layer
    (dict(theta_rad=-0.02, theta_rate_radps=0.8, v_mps=-0.05, w_radps=-0.4), (0.0, 1.5)),  # s1 saturated
    (dict(theta_rad=0.15, theta_rate_radps=2.0, v_mps=0.0, w_radps=0.0), (0.2, 0.0)),     # s2 saturated
])
def test_inner_s_torques_by_hand(est, cmd):
    K1, K2, PHI1, PHI2 = 7.0, 23.0, 0.8, 1.3
    ctl = init(inner=lib.TWIP_INNER_S, s_k1_radps2=K1, s_k2_radps2=K2, s_phi1_radps=PHI1,
               s_phi2_radps=PHI2, tau_wheel_max_nm=50.0)
    c = ctl.cfg
    # a state in the middle of a run: prefilters, integrators
    ctl.have_prev = 1
    ctl.v_f_mps, ctl.dv_f_mps2, ctl.w_f_radps, ctl.dw_f_radps2 = 0.2, 0.4, 0.3, -0.5
    ctl.e_s_m, ctl.e_psi_rad = 0.03, -0.02
    vf, dvf = prefilter(f32(0.2), f32(0.4), cmd[0], c.v_filter_hz, c.dt_s)
    wf, dwf = prefilter(f32(0.3), f32(-0.5), cmd[1], c.w_filter_hz, c.dt_s)
    out = ffi.new("twip_control_out_t *")
    assert lib.twip_control_step_hold(ctl, state(**est), cmd[0], cmd[1], out) == lib.TWIP_OK
    tw, tv, s1, s2, clamped = s_reference(c, est, vf, dvf, wf, dwf, f32(0.03), f32(-0.02))
    assert out.s1_radps == pytest.approx(s1, rel=1e-4, abs=1e-6)
    assert out.s2_radps == pytest.approx(s2, rel=1e-4, abs=1e-6)
    assert out.tau_w_nm == pytest.approx(tw, rel=1e-4, abs=1e-7)
    assert out.tau_v_nm == pytest.approx(tv, rel=1e-4, abs=1e-7)
    assert not out.saturated
    # integrators e_s (unless the lean clamp is active) and e_psi advance by dt e
    assert ctl.e_psi_rad == pytest.approx(f32(-0.02) + c.dt_s * (wf - est["w_radps"]), rel=1e-5)
    exp_es = f32(0.03) if clamped else f32(0.03) + c.dt_s * (vf - est["v_mps"])
    assert ctl.e_s_m == pytest.approx(exp_es, rel=1e-5)
    assert out.k1_v == 0.0 and out.z_v == 0.0      # no super-twisting state in S


def test_inner_s_sign_matches_2s_form():
    """u = (w - phi)/b with w = -K sat(s/phi): a positive s2 outside the layer
    lowers s2' (s2' = phi2 + b2 tau_v = -K2)."""
    ctl = init(inner=lib.TWIP_INNER_S, tau_wheel_max_nm=50.0)
    out = ffi.new("twip_control_out_t *")
    est = dict(theta_rad=0.1, theta_rate_radps=0.5, v_mps=0.0, w_radps=0.0)
    lib.twip_control_step_hold(ctl, state(**est), 0.0, 0.0, out)
    f1, f2, f3, g1, g2, g3 = ref_terms(est["theta_rad"], est["theta_rate_radps"], 0.0)
    c = ctl.cfg
    assert out.s2_radps > c.s_phi2_radps          # outside the layer
    # s2' = c4 (e_v' ...) + c3 theta' + theta''; with e_v = v_d' = 0 on the first tick:
    s2dot = c.c4 * (-(f2 + g2 * out.tau_v_nm)) + c.c3 * est["theta_rate_radps"] + f3 + g3 * out.tau_v_nm
    assert s2dot == pytest.approx(-c.s_k2_radps2, rel=1e-3)


def test_inner_s_antiwindup_freezes_integrators_while_saturated():
    ctl = init(inner=lib.TWIP_INNER_S, tau_wheel_max_nm=0.05)
    out = ffi.new("twip_control_out_t *")
    for _ in range(20):
        lib.twip_control_step_hold(ctl, state(theta_rad=0.3, v_mps=0.2, w_radps=0.5), 0.0, 0.0, out)
        assert out.saturated
    assert ctl.e_s_m == 0.0 and ctl.e_psi_rad == 0.0


# ------------------------------------------------------------------ inner P

class PRef:
    """inner_p of control.c written out in Python (control.h, inner P)."""

    def __init__(self, c):
        self.c = c
        self.i_th = 0.0
        self.e_s = 0.0
        self.e_psi = 0.0
        self.w_prev = None
        self.vf = self.dvf = self.wf = self.dwf = None

    def step(self, est, vd, wd):
        c = self.c
        dt = c.dt_s
        if self.vf is None:
            self.vf, self.dvf, self.wf, self.dwf = est["v_mps"], 0.0, est["w_radps"], 0.0
        else:
            self.vf, self.dvf = prefilter(self.vf, self.dvf, vd, c.v_filter_hz, dt)
            self.wf, self.dwf = prefilter(self.wf, self.dwf, wd, c.w_filter_hz, dt)
        e_v = self.vf - est["v_mps"]
        e_w = self.wf - est["w_radps"]
        raw = c.p_vkp_rad_per_mps * e_v + c.p_vki_rad_per_m * self.e_s
        th_ref = clamp(raw, -c.theta_cmd_max_rad, c.theta_cmd_max_rad)
        e_th = est["theta_rad"] - th_ref
        P, I, D = (c.p_kp_nm_per_rad * e_th, c.p_ki_nm_per_rads * self.i_th,
                   c.p_kd_nms_per_rad * est["theta_rate_radps"])
        dw = 0.0 if self.w_prev is None else (est["w_radps"] - self.w_prev) / dt
        tau_v = P + I + D
        tau_w = c.p_wkp_nms_per_rad * e_w + c.p_wki_nm_per_rad * self.e_psi - c.p_wkd_nms2_per_rad * dw
        self.w_prev = est["w_radps"]
        # unsaturated here (large torque limit): plain clamped integration
        if c.p_ki_nm_per_rads > 0:
            lim = c.p_i_max_nm / c.p_ki_nm_per_rads
            self.i_th = clamp(self.i_th + dt * e_th, -lim, lim)
        if not (th_ref != raw and raw * e_v > 0):
            self.e_s = clamp(self.e_s + dt * e_v, -c.e_s_max_m, c.e_s_max_m)
        lim = min(c.e_psi_max_rad, c.p_i_max_nm / c.p_wki_nm_per_rad) if c.p_wki_nm_per_rad > 0 \
            else c.e_psi_max_rad
        self.e_psi = clamp(self.e_psi + dt * e_w, -lim, lim)
        return dict(tau_v=tau_v, tau_w=tau_w, P=P, I=I, D=D, th_ref=th_ref)


P_GAINS = dict(p_kp_nm_per_rad=2.0, p_ki_nm_per_rads=30.0, p_kd_nms_per_rad=0.05,
               p_vkp_rad_per_mps=0.6, p_vki_rad_per_m=1.5, p_wkp_nms_per_rad=0.02,
               p_wki_nm_per_rad=0.05, p_wkd_nms2_per_rad=0.001, p_i_max_nm=0.3)


def test_inner_p_pid_terms_over_ticks_by_hand():
    ctl = init(inner=lib.TWIP_INNER_P, tau_wheel_max_nm=50.0, **P_GAINS)
    pr = PRef(ctl.cfg)
    out = ffi.new("twip_control_out_t *")
    seq = [dict(theta_rad=0.05, theta_rate_radps=0.2, v_mps=0.0, w_radps=0.0),
           dict(theta_rad=0.04, theta_rate_radps=-0.4, v_mps=0.05, w_radps=0.1),
           dict(theta_rad=0.02, theta_rate_radps=-0.6, v_mps=0.1, w_radps=0.25),
           dict(theta_rad=-0.01, theta_rate_radps=-0.3, v_mps=0.12, w_radps=0.3),
           dict(theta_rad=-0.02, theta_rate_radps=0.1, v_mps=0.1, w_radps=0.28),
           dict(theta_rad=0.0, theta_rate_radps=0.3, v_mps=0.08, w_radps=0.3)]
    for k, est in enumerate(seq):
        assert lib.twip_control_step_hold(ctl, state(**est), 0.4, 0.5, out) == lib.TWIP_OK
        exp = pr.step(est, 0.4, 0.5)
        assert out.theta_ref_rad == pytest.approx(exp["th_ref"], rel=1e-4, abs=1e-7), k
        assert out.tau_v_nm == pytest.approx(exp["tau_v"], rel=1e-4, abs=1e-6), k
        assert out.tau_w_nm == pytest.approx(exp["tau_w"], rel=1e-4, abs=1e-7), k
        assert ctl.p_i_theta_rads == pytest.approx(pr.i_th, rel=1e-4, abs=1e-9), k
        assert ctl.e_s_m == pytest.approx(pr.e_s, rel=1e-4, abs=1e-9), k
        assert ctl.e_psi_rad == pytest.approx(pr.e_psi, rel=1e-4, abs=1e-9), k
        assert out.s1_radps == 0.0 and out.s2_radps == 0.0
    # every term has been active
    assert pr.i_th != 0.0 and pr.e_s != 0.0 and pr.e_psi != 0.0


def test_inner_p_signs():
    """Leaning forward drives the wheels forward; a speed deficit asks for a
    forward lean, which first pushes the wheels back; a yaw-rate deficit
    turns left (tau_w > 0)."""
    ctl = init(inner=lib.TWIP_INNER_P, **P_GAINS)
    out = ffi.new("twip_control_out_t *")
    lib.twip_control_step_hold(ctl, state(theta_rad=0.05), 0.0, 0.0, out)
    assert out.tau_v_nm > 0
    ctl = init(inner=lib.TWIP_INNER_P, **P_GAINS)
    ctl.have_prev = 1
    ctl.v_f_mps, ctl.w_f_radps = 0.3, 0.5     # commands already reached by the prefilter
    lib.twip_control_step_hold(ctl, state(), 0.3, 0.5, out)
    assert out.theta_ref_rad > 0 and out.tau_v_nm < 0 and out.tau_w_nm > 0


def test_inner_p_integrator_clamps():
    g = dict(P_GAINS, p_ki_nm_per_rads=100.0, p_wki_nm_per_rad=10.0, p_i_max_nm=0.1)
    ctl = init(inner=lib.TWIP_INNER_P, tau_wheel_max_nm=50.0, **g)
    out = ffi.new("twip_control_out_t *")
    ctl.have_prev = 1
    ctl.w_f_radps = 2.0
    for _ in range(400):
        lib.twip_control_step_hold(ctl, state(theta_rad=0.1), 0.0, 2.0, out)
    # |Ki int e| <= I_MAX in both PID channels
    assert ctl.p_i_theta_rads == pytest.approx(0.1 / 100.0, rel=1e-5)
    assert ctl.e_psi_rad == pytest.approx(0.1 / 10.0, rel=1e-5)
    # the speed integral stops at the lean clamp
    ctl = init(inner=lib.TWIP_INNER_P, **P_GAINS)
    ctl.have_prev = 1
    ctl.v_f_mps = 1.0
    for _ in range(50):
        lib.twip_control_step_hold(ctl, state(), 1.0, 0.0, out)
    assert out.theta_ref_rad == pytest.approx(ctl.cfg.theta_cmd_max_rad)
    assert ctl.e_s_m == 0.0          # 0.6 * 1.0 m/s > 0.25 rad from the first tick: frozen


def test_inner_p_antiwindup_against_torque_limit():
    ctl = init(inner=lib.TWIP_INNER_P, tau_wheel_max_nm=0.05, **P_GAINS)
    out = ffi.new("twip_control_out_t *")
    for _ in range(30):
        lib.twip_control_step_hold(ctl, state(theta_rad=0.2), 0.0, 0.0, out)
        assert out.saturated and out.tau_v_nm == pytest.approx(0.1)
    assert ctl.p_i_theta_rads == 0.0      # integrating e_th > 0 would push tau_v further up
    # clamped high by the D term, a negative tilt error still integrates (it
    # pulls tau_v back from the limit)
    ctl.p_i_theta_rads = 0.001
    for _ in range(5):
        lib.twip_control_step_hold(ctl, state(theta_rad=-0.01, theta_rate_radps=5.0), 0.0, 0.0, out)
        assert out.saturated and out.tau_v_nm == pytest.approx(0.1)
    assert ctl.p_i_theta_rads < 0.001


def test_inner_p_reset_zeroes_state():
    ctl = init(inner=lib.TWIP_INNER_P, **P_GAINS)
    out = ffi.new("twip_control_out_t *")
    for _ in range(10):
        lib.twip_control_step_hold(ctl, state(theta_rad=0.05, w_radps=0.2), 0.2, 0.1, out)
    assert ctl.p_i_theta_rads != 0.0 and ctl.p_w_prev_radps != 0.0
    assert lib.twip_control_reset(ctl) == lib.TWIP_OK
    assert (ctl.p_i_theta_rads, ctl.p_w_prev_radps, ctl.e_s_m, ctl.e_psi_rad, ctl.have_prev) == (0, 0, 0, 0, 0)


# ------------------------------------------------------------------ parameters

NEW_PARAMS = ["CTRL_S_K1", "CTRL_S_K2", "CTRL_S_PHI1", "CTRL_S_PHI2", "CTRL_P_KP", "CTRL_P_KI",
              "CTRL_P_KD", "CTRL_P_VKP", "CTRL_P_VKI", "CTRL_P_WKP", "CTRL_P_WKI", "CTRL_P_WKD",
              "CTRL_P_I_MAX"]


def test_new_parameters_in_table_and_validated():
    table = {r["name"]: r for r in Firmware.param_table()}
    fw = Firmware()
    for name in NEW_PARAMS:
        r = table[name]
        assert r["unit"] and not r["armed_ok"]
        before = fw.params()
        for bad in (float("nan"), r["max"] * 2 + 1, r["min"] - 1):
            with pytest.raises(TwipError):
                fw.set_param(name, bad)
        assert fw.params() == before
        fw.set_param(name, r["max"])
        assert fw.get_param(name) == pytest.approx(r["max"])
        fw.set_param(name, r["default"])


@pytest.mark.parametrize("combo", COMBOS)
def test_combination_selectable_by_parameters(combo):
    i, o = combo.split("-")
    fw = Firmware({"CTRL_INNER": INNERS[i], "CTRL_OUTER": OUTERS[o]})
    assert fw.raw.ctrl.cfg.inner == INNERS[i] and fw.raw.ctrl.cfg.outer == OUTERS[o]
    assert fw.raw.ctrl.initialised == 1


def test_unknown_selection_refused_by_parameter():
    fw = Firmware()
    before = fw.params()
    for name, v in (("CTRL_INNER", 3), ("CTRL_OUTER", 2), ("CTRL_INNER", 0.5)):
        with pytest.raises(TwipError):
            fw.set_param(name, v)
    assert fw.params() == before


def test_switching_refused_while_armed_and_changes_nothing():
    fw = Firmware()
    hold_upright(fw, ticks=50)
    fw.arm()
    fw.set_mode("BALANCE")
    feed(fw, tilted(0.05), 40)
    before = fw.params()
    ctrl_before = bytes(ffi.buffer(ffi.addressof(fw.raw, "ctrl")))
    for name, v in (("CTRL_INNER", 0), ("CTRL_OUTER", 0), ("CTRL_P_KP", 5.0), ("CTRL_S_K2", 22.0)):
        with pytest.raises(TwipError) as e:
            fw.set_param(name, v)
        assert e.value.status == lib.TWIP_ERR_STATE
    assert fw.params() == before
    assert bytes(ffi.buffer(ffi.addressof(fw.raw, "ctrl"))) == ctrl_before
    # disarmed: the write is accepted and the controller starts from a reset state
    fw.disarm()
    assert fw.raw.ctrl.have_prev == 1 and fw.raw.ctrl.z_v != 0.0
    fw.set_param("CTRL_INNER", 0)
    c = fw.raw.ctrl
    assert c.cfg.inner == lib.TWIP_INNER_P
    assert (c.have_prev, c.e_s_m, c.e_psi_rad, c.z_v, c.p_i_theta_rads) == (0, 0.0, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------ closed loop

DURATION = {"circle": 30.0, "trifolium": 62.8, "hexagon": 48.0}
#: with the defaults every combination tracks every path of the paper world (the
#: LQR-tuned P included; the Ziegler-Nichols P falls: test_zn_alternative_falls_...)
EXPECT_DIVERGED = {"P": False, "S": False, "2S": False}


@pytest.fixture(scope="module")
def runs():
    from hil_sim.runner import run_sil
    cache = {}

    def get(combo, traj):
        if (combo, traj) not in cache:
            cache[(combo, traj)] = run_sil(traj, ctrl=combo, profile="paper", link="none",
                                           duration_s=DURATION[traj])
        return cache[(combo, traj)]
    return get


@pytest.mark.slow
@pytest.mark.parametrize("traj", list(DURATION))
@pytest.mark.parametrize("combo", COMBOS)
def test_closed_loop(runs, combo, traj):
    r = runs(combo, traj)
    s = r.summary
    inner = combo.split("-")[0]
    assert s["diverged"] is EXPECT_DIVERGED[inner], s.get("diverged_reason")
    if s["diverged"]:
        assert s["diverged_reason"] == "fell" and s["diverged_at_s"] < 2.0
        return
    # non-diverging: the release transient settles, the tilt stays small, the
    # vehicle ends on the path
    # (the trifolium's own accelerations need ~0.011 rad of lean, just outside the
    # strict 0.01 rad band: there the experiment's +-1.5 deg criterion is used)
    key = "tilt_settling_1p5deg_s" if traj == "trifolium" else "tilt_settling_release_s"
    if inner != "P":
        assert s[key] < 1.5
    elif traj != "hexagon":
        # the LQR-tuned P is slower: its bound is the design's own (the hexagon's
        # first vertex comes at 4 s, before the predicted 4.4 s: checked per vertex below)
        assert s[key] < _p_tilt_bound_s()
    t = r.log["t_s"]
    # the tilt stays small once the transient is over (the whole-run settling, on
    # which this used to rest, is 'not settled' on the trifolium and the hexagon:
    # its tilt leaves the strict band again at tight turns / every vertex)
    if traj == "hexagon":
        from pytwip.metrics import reference_jumps
        jumps = reference_jumps(t, r.log["ref_delta_rad"])
        edges = list(jumps) + [t[np.isfinite(t)].max()]
        for a, b in zip(edges[:-1], edges[1:]):      # after each vertex's re-settling
            w = (t >= a + 1.5) & (t < b)
            if w.any():
                assert np.abs(r.log["theta_rad"][w]).max() < 0.02, a
    else:
        assert s["steady_max_abs_tilt_rad"] < 0.02
    end = t > t[np.isfinite(t)].max() - 5.0
    err = np.hypot(r.log["e_x_m"][end], r.log["e_y_m"][end])
    # (P, a linear cascade without the reference's acceleration as feed-forward, lags
    # on the trifolium's curves: 0.055 m; it gets the hexagon's bound on every path)
    assert np.nanmax(err) < (0.1 if traj == "hexagon" or inner == "P" else 0.02)
    assert s["peak_tau_v_nm"] <= 1.6 + 1e-6
    assert s["cfi"] < 0.2


# ------------------------------------------------------------------ ZN defaults

def _zn():
    import importlib.util
    path = ROOT / "tools" / "tuning" / "ziegler_nichols.py"
    spec = importlib.util.spec_from_file_location("ziegler_nichols", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_zn_alternative_follows_the_zn_rules():
    """The Ziegler-Nichols set (no longer the default: ZN_PARAMS of the script)."""
    g = _zn().ZN_PARAMS
    kp, ki, kd = g["CTRL_P_KP"], g["CTRL_P_KI"], g["CTRL_P_KD"]
    # Kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8 -> Ki Kd = Kp^2 / 4, and Tu = 8 Kd / Kp
    assert ki * kd == pytest.approx(kp * kp / 4.0, rel=1e-4)
    tu = 8.0 * kd / kp
    assert tu == pytest.approx(0.1111, abs=0.0005)          # docs/firmware.md
    # yaw: WKP = w_c / g1 with w_c = w_u / 4, WKI = WKP w_c / 5, WKD = 0
    g1 = 986.86
    wc = 2 * math.pi / tu / 4
    assert g["CTRL_P_WKP"] == pytest.approx(wc / g1, rel=1e-3)
    assert g["CTRL_P_WKI"] == pytest.approx(g["CTRL_P_WKP"] * wc / 5, rel=1e-3)
    assert g["CTRL_P_WKD"] == 0.0


def test_zn_ultimate_gain_brackets_the_observed_limit():
    """Below Ku the tilt-only experiment (KD0 damping) decays, above it the
    oscillation grows, at the period Tu."""
    zn = _zn()
    g = zn.ZN_PARAMS
    ku = g["CTRL_P_KP"] / 0.6
    r_lo, _ = zn.growth(*zn.experiment(0.95 * ku))
    r_hi, p_hi = zn.growth(*zn.experiment(1.05 * ku))
    assert r_lo < 0.0 < r_hi
    tu = 8.0 * g["CTRL_P_KD"] / g["CTRL_P_KP"]
    assert p_hi == pytest.approx(tu, rel=0.05)


def test_p_speed_rule_on_the_linearised_cascade():
    zn = _zn()
    g = zn.ZN_PARAMS
    k = (g["CTRL_P_KP"], g["CTRL_P_KI"], g["CTRL_P_KD"])
    assert zn.slowest_decay(*k, g["CTRL_P_VKP"], g["CTRL_P_VKI"]) < -0.1    # stable
    assert zn.slowest_decay(*k, 0.82, 1.16) > 100.0      # the rejected bandwidth rule


def test_zn_alternative_falls_from_the_papers_release():
    """The finding docs/results.md keeps: with the ZN gains P-B falls soon after the
    0.2 rad release on the paper circle (its dominant pair is nearly undamped)."""
    from hil_sim.runner import run_sil
    s = run_sil("circle", ctrl="P-B", profile="paper", link="none", duration_s=3.0,
                params=_zn().ZN_PARAMS).summary
    assert s["diverged"] and s["diverged_reason"] == "fell" and s["diverged_at_s"] < 1.0


# ------------------------------------------------------------------ the tuning scripts

def _tool(name):
    import importlib.util
    import sys
    path = ROOT / "tools" / "tuning" / f"{name}.py"
    sys.path.insert(0, str(path.parent))
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(path.parent))
    return mod


def test_lqr_script_gives_the_p_defaults():
    """tools/tuning/lqr_p.py (discrete LQR on the linearised model, mapped onto the
    PID cascade) reproduces the firmware's P defaults."""
    g = _tool("lqr_p").gains(verbose=False)
    fw = Firmware()
    for name, v in g.items():
        assert fw.get_param(name) == pytest.approx(v, rel=1e-5, abs=1e-9), name


def test_lqr_mapping_is_the_state_feedback():
    """The mapping of lqr_p.py is exact: at v_d = 0 the firmware's P cascade gives the
    LQR's tau_v = -K s (s = x, v, theta, theta'; x = -e_s) on a mid-run state."""
    lq = _tool("lqr_p")
    m = lq.model()
    import numpy as np_
    a = np_.array([[0, 1, 0, 0], [0, 0, m["A2"], 0], [0, 0, 0, 1], [0, 0, m["A3"], 0]], float)
    b = np_.array([[0], [m["g2"]], [0], [m["g3"]]], float)
    ad, bd = lq.zoh(a, b, m["dt"])
    q = np_.diag([1 / lq.X_M ** 2, 1 / lq.V_M ** 2, 1 / lq.TH_M ** 2, 1 / lq.THD_M ** 2])
    k, _ = lq.dlqr(ad, bd, q, np_.array([[1 / m["tau_m"] ** 2]]))
    fw = Firmware()
    ctl = init(inner=lib.TWIP_INNER_P, tau_wheel_max_nm=50.0,
               **{f: getattr(fw.raw.ctrl.cfg, f) for f in (
                   "p_kp_nm_per_rad", "p_ki_nm_per_rads", "p_kd_nms_per_rad", "p_vkp_rad_per_mps",
                   "p_vki_rad_per_m", "p_wkp_nms_per_rad", "p_wki_nm_per_rad",
                   "p_wkd_nms2_per_rad", "p_i_max_nm")})
    ctl.have_prev = 1                 # prefilters at rest on v_d = 0
    x, v, th, thd = 0.07, -0.12, 0.03, 0.4
    ctl.e_s_m = -x
    out = ffi.new("twip_control_out_t *")
    assert lib.twip_control_step_hold(ctl, state(v_mps=v, theta_rad=th, theta_rate_radps=thd),
                                      0.0, 0.0, out) == lib.TWIP_OK
    assert out.tau_v_nm == pytest.approx(float(-(k @ np_.array([x, v, th, thd]))[0]), rel=1e-4)


def test_d_and_b_defaults_differ_as_the_laws_do(runs):
    """At the defaults the -D and -B runs differ (they were identical to the last digit
    while B's tuning ended at lambda1 = 0): on the paper circle 2S-B's speed command
    differs from 2S-D's, and it is B's own term that makes B differ from B at lambda1 = 0;
    both balance and track (test_closed_loop checks every combination and path)."""
    from hil_sim.runner import run_sil
    d, b = runs("2S-D", "circle"), runs("2S-B", "circle")
    b0 = run_sil("circle", ctrl="2S-B", profile="paper", link="none",
                 duration_s=DURATION["circle"], params={"CTRL_L1": 0.0})
    for r in (d, b, b0):
        assert not r.summary["diverged"]
    t = np.asarray(b.log["t_s"])
    after = t >= 1.0                  # past the release transient
    vd = {k: np.asarray(r.log["v_d_mps"])[after] for k, r in (("D", d), ("B", b), ("B0", b0))}
    # (before: exactly 0; now 9 mm/s and 35 mm/s)
    assert np.abs(vd["B"] - vd["D"]).max() > 0.005
    assert np.abs(vd["B"] - vd["B0"]).max() > 0.02
    assert d.summary["cfi"] != b.summary["cfi"]
    # the paths differ, and both vehicles end on the circle (test_closed_loop's bound)
    assert np.abs(np.asarray(b.log["x_m"]) - np.asarray(d.log["x_m"]))[after].max() > 1e-3
    for r in (d, b):
        end = t > t.max() - 5.0
        assert np.nanmax(np.hypot(np.asarray(r.log["e_x_m"])[end],
                                  np.asarray(r.log["e_y_m"])[end])) < 0.02


def _p_tilt_bound_s(theta0=0.2, band=0.01):
    """Tilt settling predicted by the LQR design: the slowest closed-loop mode of the
    linearised speed-tilt loop decays from theta0 into the band; the run may take half
    as long again (the outer loop's commands and the torque clamp are not in it)."""
    lq = _tool("lqr_p")
    m = lq.model()
    a = np.array([[0, 1, 0, 0], [0, 0, m["A2"], 0], [0, 0, 0, 1], [0, 0, m["A3"], 0]], float)
    b = np.array([[0], [m["g2"]], [0], [m["g3"]]], float)
    ad, bd = lq.zoh(a, b, m["dt"])
    q = np.diag([1 / lq.X_M ** 2, 1 / lq.V_M ** 2, 1 / lq.TH_M ** 2, 1 / lq.THD_M ** 2])
    _, z = lq.dlqr(ad, bd, q, np.array([[1 / m["tau_m"] ** 2]]))
    slowest = min(abs((z / m["dt"]).real))
    return 1.5 * math.log(theta0 / band) / slowest


@pytest.mark.slow
@pytest.mark.parametrize("combo", ["P-D", "P-B"])
def test_p_balances_on_the_paper_circle(runs, combo):
    """With the LQR gains P stays up from the paper's 0.2 rad release and its tilt
    settles within the design's prediction (with the ZN gains it falls at 0.27 s)."""
    s = runs(combo, "circle").summary
    assert not s["diverged"], (s["diverged_reason"], s["diverged_at_s"])
    assert s["tilt_settling_s"] is not None
    assert s["tilt_settling_s"] <= _p_tilt_bound_s()
    assert s["steady_max_abs_tilt_rad"] < 0.01


def _outer_neighbours(mod, law):
    """The shipped defaults and, per gain, the grid points one step either side."""
    d = mod.defaults(law)
    pts = [dict(d)]
    for k, vals in mod.GRIDS[law].items():
        vals = list(vals)
        i = min(range(len(vals)), key=lambda j: abs(vals[j] - d[k]))
        assert vals[i] == pytest.approx(d[k], rel=1e-6), f"{k} = {d[k]} is not a grid point"
        for j in (i - 1, i + 1):
            if 0 <= j < len(vals):
                pts.append(dict(d, **{k: vals[j]}))
    if law == "B":      # B's grid is constrained on its whole e_x gain (tune_outer.points)
        pts = [p for p in pts if mod.b_ex_gain(p) <= mod.L2_MAX]
    return pts


@pytest.mark.slow
@pytest.mark.parametrize("law", ["D", "B"])
def test_outer_defaults_are_the_tuning_optimum(law):
    """tools/tuning/tune_outer.py: each law's shipped gains are grid points of its own
    search, inside the cascade constraint, and no grid neighbour has a smaller cost
    (the full grid is the script's; this re-runs the cheap part)."""
    mod = _tool("tune_outer")
    d = mod.defaults(law)
    l2 = d["CTRL_D_L2" if law == "D" else "CTRL_L2"]
    assert l2 <= mod.L2_MAX
    if law == "B":      # B's own term active, its whole e_x gain in the constraint
        assert d["CTRL_L1"] >= mod.L1_MIN and mod.b_ex_gain(d) <= mod.L2_MAX
    costs = [mod.evaluate((law, p))[0] for p in _outer_neighbours(mod, law)]
    assert costs[0] < 1e3
    assert costs[0] <= min(costs) + 1e-12, costs


def test_d_reads_its_own_gains_at_the_defaults():
    """The firmware's defaults give D its own parameters (CTRL_D_L2..L4): changing B's
    lambda2..4 changes no -D command, changing D's does."""
    fw = Firmware()
    base = {f: getattr(fw.raw.ctrl.cfg, f) for f in ("lambda2", "lambda3", "lambda4",
                                                      "d_lambda2", "d_lambda3", "d_lambda4")}
    est = state(x_m=0.2, y_m=-0.1, delta_rad=0.3, w_radps=0.8)
    r = ref(x_m=0.5, y_m=0.1, delta_rad=0.6, v_mps=0.4, w_radps=0.2)

    def vw(**over):
        c = init(outer=lib.TWIP_OUTER_D, **dict(base, **over))
        o = ffi.new("twip_control_out_t *")
        assert lib.twip_control_step_track(c, est, r, o) == lib.TWIP_OK
        return o.v_d_mps, o.w_d_radps
    ref_vw = vw()
    assert vw(lambda2=2 * base["lambda2"], lambda3=2 * base["lambda3"],
              lambda4=2 * base["lambda4"]) == ref_vw
    v2, w2 = vw(d_lambda2=0.5 * base["d_lambda2"], d_lambda3=0.5 * base["d_lambda3"],
                d_lambda4=0.5 * base["d_lambda4"])     # halved: doubled, w_d clamps
    assert v2 != ref_vw[0] and w2 != ref_vw[1]


#: tools/tuning/tune_outer.py --separation 0 (no cascade constraint): each law's optimum
UNCONSTRAINED = {"B": {"CTRL_L1": 1.2, "CTRL_B_WEY": 0.0, "CTRL_L2": 1.4, "CTRL_L3": 40.0,
                       "CTRL_L4": 5.0},
                 "D": {"CTRL_D_L2": 2.0, "CTRL_D_L3": 40.0, "CTRL_D_L4": 10.0}}


@pytest.mark.slow
def test_b_law_tracks_better_than_d_once_the_outer_loop_is_fast():
    """The finding docs/results.md reports: without the cascade constraint each law's own
    optimum differs, and B's (with its lambda1 tanh(w_r) coupling active) has the lower
    cost; the same B gains without the coupling lose that advantage, so it is the term
    that buys it."""
    mod = _tool("tune_outer")
    j_b = mod.evaluate(("B", UNCONSTRAINED["B"]))[0]
    j_d = mod.evaluate(("D", UNCONSTRAINED["D"]))[0]
    j_b0 = mod.evaluate(("B", dict(UNCONSTRAINED["B"], CTRL_L1=0.0, CTRL_B_WEY=0.0)))[0]
    assert j_b < j_d < 1e3
    assert j_b < j_b0
