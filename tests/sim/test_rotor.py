"""The gearmotors' rotors in the plant (docs/model.md §1.8): each engaged
rotor J_m turns with its wheel relative to the body, so the contact model's
accelerations and floor forces (hil_sim/csrc/simcore.c, through
twip_sim_contact_acc) must satisfy the documented balances in every contact
mode; the rolling vehicle's mass matrix is §1.3's with Q + 2 J_m / r²,
P + 2 J_m, α + 2 D² J_m / r² and the coupling m l cos θ − 2 J_m / r; and the
firmware's model (MDL_JM, firmware/src/control.c) is that same mass matrix."""
import math
import random

import numpy as np
import pytest

from hil_sim.world import PARAMS, contact_consts, plant_params
from pytwip._twip import ffi, lib

from twiptest import make_world

JM = PARAMS["motor.jm_kgm2"].default
STICK, SLIP_POS, SLIP_NEG, OFF = 0, 1, 2, 3


def gear_world(rotor=1, **sensor):
    w = make_world("realistic", sensor={"motor.model": 1, "motor.rotor_in_plant": rotor,
                                        **sensor})
    return w, ffi.addressof(w.veh, 0)


def evaluate(v, x, tl, tr, mode):
    acc = ffi.new("double[5]")
    fn = ffi.new("double[4]")
    md = ffi.new("int[2]", list(mode))
    posed = lib.twip_sim_contact_acc(v, list(x), tl, tr, md, acc, fn)
    return posed, list(acc), list(fn)


def constants(w):
    """The vehicle's own parameters (drawn), as the world holds them."""
    pp = plant_params(w.vals, 0)
    m, q0, i0, jw, _mw2r, mu, rl, rr = contact_consts(pp, float(w.vals["floor.mu"][0]),
                                                     float(w.vals["wheel.radius_scale_l"][0]),
                                                     float(w.vals["wheel.radius_scale_r"][0]))
    return pp, dict(m=m, q0=q0, i0=i0, jw=jw, mu=mu, r=(rl, rr))


def residuals(pp, k, jm, x, tl, tr, mode, acc, fn):
    """The balances of docs/model.md §1.7 with §1.8's rotors, written out: each
    is 0 when the solver is right."""
    v, w, th, thd = x[0], x[1], x[2], x[3]
    vd, wd, tdd = acc[0], acc[1], acc[2]
    s, c = math.sin(th), math.cos(th)
    ml, ml2, D, P = pp.m * pp.l, pp.m * pp.l ** 2, pp.D, pp.m * pp.l ** 2 + pp.J_theta
    e = (-1.0, 1.0)
    tq = (tl, tr)
    out = []
    for i in range(2):
        ri = k["r"][i]
        # the wheel: (J_w + J_m) phi_dd - J_m theta_dd = tau - r F
        out.append(((k["jw"] + jm[i]) * acc[3 + i] - jm[i] * tdd - (tq[i] - ri * fn[i])) / 1e-3)
        if mode[i] == STICK:
            out.append(acc[3 + i] - (vd + e[i] * D * wd) / ri)
        elif mode[i] == OFF:
            out.append(fn[i])
        else:
            sg = 1.0 if mode[i] == SLIP_POS else -1.0
            out.append(fn[i] - sg * k["mu"] * fn[2 + i])
    # forward, pitch (with the rotors' reaction) and yaw
    out.append(k["q0"] * vd + ml * c * tdd - ml * s * (thd ** 2 + w ** 2) - fn[0] - fn[1])
    out.append(ml * c * vd + P * tdd + sum(jm[i] * (tdd - acc[3 + i]) for i in range(2))
               + (tl + tr) - ml * pp.g * s - ml2 * s * c * w ** 2)
    out.append((k["i0"] + ml2 * s * s) * wd + ml2 * 2 * s * c * thd * w + ml * s * v * w
               - D * (fn[1] - fn[0]))
    return out


MODES = [(STICK, STICK), (SLIP_POS, STICK), (STICK, SLIP_NEG), (SLIP_NEG, SLIP_POS),
         (OFF, STICK), (SLIP_POS, OFF)]


@pytest.mark.parametrize("rotor", [1, 0])
@pytest.mark.parametrize("mode", MODES)
def test_the_contact_balances_hold_with_the_rotors(rotor, mode):
    w, v = gear_world(rotor)
    pp, k = constants(w)
    jm = (JM, JM) if rotor else (0.0, 0.0)
    rng = random.Random(7 + 10 * mode[0] + mode[1])
    checked = 0
    for _ in range(40):
        x = (rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-0.3, 0.3),
             rng.uniform(-2, 2), rng.uniform(-30, 30), rng.uniform(-30, 30))
        tl, tr = rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)
        posed, acc, fn = evaluate(v, x, tl, tr, mode)
        if not posed:
            continue                  # Painleve: the balances are dropped on purpose
        for r in residuals(pp, k, jm, x, tl, tr, mode, acc, fn):
            assert abs(r) < 1e-9, (x, tl, tr, mode)
        checked += 1
    assert checked >= 20


def test_without_a_rotor_engaged_it_is_the_old_arithmetic_bit_for_bit():
    a, va = gear_world(1)
    b, vb = gear_world(0)
    for i in range(2):
        va.mot_engaged[i] = 0         # both gaps open: no rotor in the plant
    x = (0.4, -0.7, 0.12, 0.9, 11.0, 9.0)
    for mode in MODES:
        assert evaluate(va, x, 0.3, -0.2, mode) == evaluate(vb, x, 0.3, -0.2, mode)


def test_one_rotor_per_engaged_gear_train():
    a, va = gear_world(1)
    x = (0.4, -0.7, 0.12, 0.9, 10.0, 10.0)
    both = evaluate(va, x, 0.3, 0.3, (STICK, STICK))[1]
    va.mot_engaged[1] = 0
    one = evaluate(va, x, 0.3, 0.3, (STICK, STICK))[1]
    pp, k = constants(a)
    res = residuals(pp, k, (JM, 0.0), x, 0.3, 0.3, (STICK, STICK), one,
                    evaluate(va, x, 0.3, 0.3, (STICK, STICK))[2])
    assert max(abs(r) for r in res) < 1e-9
    assert one[0] != both[0]          # less inertia forward
    assert abs(one[1]) > 1e-3         # the unequal inertias yaw the vehicle


def test_rolling_mass_matrix_of_the_documentation():
    """Both wheels rolling, equal radii, no yaw: (v_dot, theta_dd) solve §1.3's
    two balances with Q + 2 J_m / r^2, P + 2 J_m and M = m l cos(theta) - 2 J_m / r."""
    w, v = gear_world(1, **{"wheel.radius_scale_l": 1.0, "wheel.radius_scale_r": 1.0})
    pp, k = constants(w)
    r = k["r"][0]
    for th, thd, tau in [(0.0, 0.0, 0.2), (0.2, 1.5, -0.3), (-0.35, -2.0, 0.5)]:
        x = (0.5, 0.0, th, thd, 0.5 / r, 0.5 / r)
        _, acc, _ = evaluate(v, x, tau, tau, (STICK, STICK))
        s, c = math.sin(th), math.cos(th)
        ml = pp.m * pp.l
        Q = pp.m + 2 * pp.M_w + 2 * (pp.J_w + JM) / r ** 2
        P = pp.m * pp.l ** 2 + pp.J_theta + 2 * JM
        M = ml * c - 2 * JM / r
        A = np.array([[Q, M], [M, P]])
        b = np.array([ml * s * thd ** 2 + 2 * tau / r, ml * pp.g * s - 2 * tau])
        vd, tdd = np.linalg.solve(A, b)
        assert acc[0] == pytest.approx(vd, rel=1e-12, abs=1e-12)
        assert acc[2] == pytest.approx(tdd, rel=1e-12, abs=1e-12)
        assert acc[1] == pytest.approx(0.0, abs=1e-12)


def model_terms(jm, th, thd, w):
    pp = ffi.new("twip_plant_params_t *")
    pp[0] = lib.twip_plant_params_default
    pp.jm_kgm2 = jm
    t = ffi.new("twip_model_terms_t *")
    assert lib.twip_control_model_terms(pp, th, thd, w, t) == lib.TWIP_OK
    return pp, t


@pytest.mark.parametrize("th,thd,w", [(0.0, 0.0, 0.0), (0.3, 1.0, 2.0), (-0.7, -2.5, 0.4)])
def test_firmware_model_has_the_rotors(th, thd, w):
    """MDL_JM: the firmware's f/g terms are the rolling mass matrix with the rotors
    (the paper's structure, §1.3: its forward balance has m l sin(theta) theta_rate^2,
    its pitch balance m g l sin(theta) + m l^2 sin(theta) cos(theta) w^2)."""
    pp, t = model_terms(JM, th, thd, w)
    m, l, r, D = pp.m_kg, pp.l_m, pp.r_m, pp.d_m
    s, c = math.sin(th), math.cos(th)
    ml = m * l
    Q = m + 2 * pp.mw_kg + 2 * (pp.jw_kgm2 + JM) / r ** 2
    P = m * l * l + pp.jtheta_kgm2 + 2 * JM
    M = ml * c - 2 * JM / r
    A = np.array([[Q, M], [M, P]])
    f = np.linalg.solve(A, [ml * s * thd ** 2, ml * pp.g_mps2 * s + ml * l * s * c * w ** 2])
    g = np.linalg.solve(A, [1.0 / r, -1.0])
    alpha = D * D * (2 * pp.mw_kg + pp.jw_kgm2 / r ** 2) + pp.jdelta_kgm2 + 2 * D * D * JM / r ** 2
    iw = alpha + ml * l * s * s
    assert t.f2_mps2 == pytest.approx(f[0], rel=2e-4, abs=1e-5)
    assert t.f3_radps2 == pytest.approx(f[1], rel=2e-4, abs=1e-5)
    assert t.g2_mps2_per_nm == pytest.approx(g[0], rel=2e-4)
    assert t.g3_radps2_per_nm == pytest.approx(g[1], rel=2e-4)
    assert t.g1_radps2_per_nm == pytest.approx(D / (r * iw), rel=2e-4)
    assert t.f1_radps2 == pytest.approx(-ml * l * 2 * s * c * thd * w / iw, rel=2e-4, abs=1e-5)


def test_firmware_model_without_rotors_is_the_papers_exactly():
    for th, thd, w in [(0.0, 0.0, 0.0), (0.3, 1.0, 2.0)]:
        _, a = model_terms(0.0, th, thd, w)
        t = ffi.new("twip_model_terms_t *")
        lib.twip_control_model_terms(ffi.addressof(lib.twip_plant_params_default), th, thd, w, t)
        for f in ("f1_radps2", "f2_mps2", "f3_radps2", "g1_radps2_per_nm", "g2_mps2_per_nm",
                  "g3_radps2_per_nm"):
            assert getattr(a, f) == getattr(t, f)


def test_firmware_refuses_a_bad_rotor_inertia():
    from pytwip.firmware import Firmware
    fw = Firmware()
    for bad in (-1e-3, 2.0, float("nan")):
        with pytest.raises(Exception):
            fw.set_param("MDL_JM", bad)
    assert fw.get_param("MDL_JM") == 0.0
