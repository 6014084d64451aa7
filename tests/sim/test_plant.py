"""Tests of the nonlinear plant (hil_sim/plant.py) against docs/model.md §1.3."""
import math
import random

import numpy as np
import pytest

from hil_sim.plant import (IDELTA, IPHI_L, IPHI_R, ITHETA, ITHETA_RATE, IV, IW, IX, IY,
                           STATE_NAMES, Plant, PlantParams)
from twiptest import max_rel_energy_drift

P0 = PlantParams()


def _round_sig(x, sig):
    return float(f"{x:.{sig}g}")


# ---------------------------------------------------------------- parameters
def test_table1_defaults():
    assert (P0.m, P0.M_w, P0.r, P0.l, P0.J_w, P0.J_theta, P0.J_delta, P0.D, P0.g) == (
        2.0, 0.03, 0.04, 0.1, 3.17e-5, 0.003, 0.002, 0.17, 9.8)


def test_model_md_check_values_at_upright():
    # printed precision of docs/model.md §1.3: P=0.0230, Q=2.0996, alpha=0.004307,
    # beta=0.008291, g1=986.9, g2=93.47, g3=-856.3
    assert round(P0.P, 4) == 0.0230
    assert round(P0.Q, 4) == 2.0996
    assert round(P0.alpha, 6) == 0.004307
    assert round(P0.beta(0.0), 6) == 0.008291
    t = Plant(P0).explicit_terms((0.0,) * 9)
    assert round(t["g1"], 1) == 986.9
    assert round(t["g2"], 2) == 93.47
    assert round(t["g3"], 1) == -856.3
    assert t["f1"] == t["f2"] == t["f3"] == 0.0


def test_derived_by_hand():
    # hand arithmetic: P = 2*0.01 + 0.003; Q = 2 + 0.06 + 2*3.17e-5/0.0016
    assert P0.P == pytest.approx(0.023, rel=1e-14)
    assert P0.Q == pytest.approx(2.099625, rel=1e-14)
    assert P0.alpha == pytest.approx(0.0289 * (0.06 + 0.0198125) + 0.002, rel=1e-14)
    th = 0.7
    assert P0.beta(th) == pytest.approx(0.023 * 2.099625 - 0.04 * math.cos(th) ** 2, rel=1e-13)
    assert P0.I_w(th) == pytest.approx(P0.alpha + 0.02 * math.sin(th) ** 2, rel=1e-13)


def test_with_overrides():
    p = P0.with_overrides({"m": 2.4, "D": 0.2})
    assert p.m == 2.4 and p.D == 0.2 and p.l == P0.l
    assert P0.m == 2.0  # original untouched
    assert p.P == pytest.approx(2.4 * 0.01 + 0.003)
    with pytest.raises(KeyError, match="unknown plant parameter.*valid names"):
        P0.with_overrides({"mass": 2.0})
    for bad in (0.0, -1.0, float("nan"), float("inf"), "2", None, True):
        with pytest.raises(ValueError):
            P0.with_overrides({"m": bad})
    with pytest.raises(ValueError):
        PlantParams(r=-0.04)


def test_firmware_field_mapping():
    fw = P0.to_firmware()
    assert fw == {"m_kg": 2.0, "mw_kg": 0.03, "r_m": 0.04, "l_m": 0.1, "jw_kgm2": 3.17e-5,
                  "jtheta_kgm2": 0.003, "jdelta_kgm2": 0.002, "d_m": 0.17, "g_mps2": 9.8}


# ---------------------------------------------------------------- dynamics
def _random_state(rng):
    return [rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, 4),
            rng.uniform(-2, 2), rng.uniform(-4, 4), rng.uniform(-1.3, 1.3),
            rng.uniform(-5, 5), rng.uniform(-50, 50), rng.uniform(-50, 50)]


def _lagrange_mass_matrix_accelerations(p, state, tau_l, tau_r):
    """Independent derivation: Lagrange's equations in q = [phi_l, phi_r, theta].

    The kinetic energy is built body by body (not from the T formula of docs/model.md §1.3):
    body CoM velocity from its position, body rotation, wheel translation and
    spin. The yaw inertia is the one docs/model.md §1.2 codes (alpha), which is the
    physical wheel term 2 D^2 (M_w + J_w/r^2) minus D^2 J_w / r^2; that
    documented correction is added explicitly. The mass matrix M(theta) is
    extracted from T by polarisation, dM/dtheta by a central difference, and
    M qdd = Q_gen - Mdot qd + dT/dq - dV/dq is solved with numpy.
    """
    r, D, l = p.r, p.D, p.l

    def kinetic(qd, th, delta=0.3):
        pld, prd, thd = qd
        v = r * (pld + prd) / 2.0
        w = r * (prd - pld) / (2.0 * D)
        # body CoM at axle + R(delta, theta) (0, 0, l): differentiate by hand
        cd, sd, ct, st = math.cos(delta), math.sin(delta), math.cos(th), math.sin(th)
        vc = np.array([v * cd + l * ct * thd * cd - l * st * sd * w,
                       v * sd + l * ct * thd * sd + l * st * cd * w,
                       -l * st * thd])
        T_body = 0.5 * p.m * vc @ vc + 0.5 * p.J_theta * thd ** 2 + 0.5 * p.J_delta * w ** 2
        vl, vr = v - D * w, v + D * w          # wheel centre speeds
        T_wheels = 0.5 * p.M_w * (vl ** 2 + vr ** 2) + 0.5 * p.J_w * (pld ** 2 + prd ** 2)
        T_alpha_fix = -0.5 * D ** 2 * p.J_w / r ** 2 * w ** 2
        return T_body + T_wheels + T_alpha_fix

    def mass(th):
        M = np.zeros((3, 3))
        E = np.eye(3)
        for i in range(3):
            for j in range(3):
                # T(a+b) - T(a-b) = 2 a^T M b for T = 1/2 qd^T M qd
                M[i, j] = (kinetic(E[i] + E[j], th) - kinetic(E[i] - E[j], th)) / 2.0
        return M

    v, w, th, thd = state[IV], state[IW], state[ITHETA], state[ITHETA_RATE]
    qd = np.array([(v - D * w) / r, (v + D * w) / r, thd])
    M = mass(th)
    e = 1e-6
    dM = (mass(th + e) - mass(th - e)) / (2 * e)
    dT_dq = np.array([0.0, 0.0, 0.5 * qd @ dM @ qd])
    dV_dq = np.array([0.0, 0.0, -p.m * p.g * l * math.sin(th)])
    Qg = np.array([tau_l, tau_r, -(tau_l + tau_r)])
    qdd = np.linalg.solve(M, Qg - (dM * thd) @ qd + dT_dq - dV_dq)
    v_dot = r * (qdd[0] + qdd[1]) / 2.0
    w_dot = r * (qdd[1] - qdd[0]) / (2.0 * D)
    return v_dot, w_dot, qdd[2]


@pytest.mark.slow
def test_explicit_form_equals_mass_matrix_lagrange():
    rng = random.Random(1234)
    plant = Plant(P0)
    params = [P0, P0.with_overrides({"m": 1.3, "l": 0.17, "D": 0.11, "J_w": 1e-4})]
    for p in params:
        plant = Plant(p)
        for _ in range(200):
            s = _random_state(rng)
            tl, tr = rng.uniform(-1, 1), rng.uniform(-1, 1)
            ref = _lagrange_mass_matrix_accelerations(p, s, tl, tr)
            got = plant.accelerations(s, tl, tr)
            scale = 1.0 + max(abs(a) for a in ref)
            for a, b in zip(got, ref):
                assert abs(a - b) < 1e-6 * scale, (s, tl, tr, got, ref)


def test_derivatives_kinematics():
    plant = Plant(P0)
    s = [1.0, 2.0, 0.4, 0.7, -0.9, 0.1, 0.2, 3.0, 4.0]
    d = plant.derivatives(s, 0.1, -0.05)
    acc = plant.accelerations(s, 0.1, -0.05)
    assert d[IX] == pytest.approx(0.7 * math.cos(0.4))
    assert d[IY] == pytest.approx(0.7 * math.sin(0.4))
    assert d[IDELTA] == -0.9
    assert d[ITHETA] == 0.2
    assert (d[IV], d[IW], d[ITHETA_RATE]) == tuple(acc)
    assert d[IPHI_L] == pytest.approx((0.7 + 0.17 * 0.9) / 0.04)
    assert d[IPHI_R] == pytest.approx((0.7 - 0.17 * 0.9) / 0.04)


def test_torque_signs():
    plant = Plant(P0)
    up = (0.0,) * 9
    a = plant.accelerations(up, 0.05, 0.05)     # equal forward torque
    assert a.v_dot > 0 and a.theta_ddot < 0 and a.w_dot == 0.0
    a = plant.accelerations(up, -0.02, 0.02)    # right wheel forward: turn left
    assert a.w_dot > 0 and a.v_dot == 0.0 and a.theta_ddot == 0.0
    assert a.w_dot == pytest.approx(986.8616782743853 * 0.04, rel=1e-12)


def test_rk4_matches_fine_reference():
    """RK4 steps vs. a 64-sub-step reference: tiny error at 1 ms, order ~4-5."""
    s0 = {"theta": 0.2, "v": 0.5, "w": 1.0, "theta_rate": 0.3, "delta": 0.4}
    ref = Plant(P0, s0, substeps=64)
    ref.step(0.03, -0.01, 1e-3)
    p = Plant(P0, s0)
    p.step(0.03, -0.01, 1e-3)
    assert max(abs(a - b) for a, b in zip(p.state, ref.state)) < 1e-9
    # a long 20 ms step shows the order of the local error
    ref = Plant(P0, s0, substeps=64)
    ref.step(0.03, -0.01, 0.02)
    errs = []
    for n in (1, 2):
        p = Plant(P0, s0, substeps=n)
        p.step(0.03, -0.01, 0.02)
        errs.append(max(abs(a - b) for a, b in zip(p.state, ref.state)))
    assert 12.0 < errs[0] / errs[1] < 40.0     # ~2^4..2^5: fourth-order method


def test_equilibrium_at_rest_stays_at_rest():
    plant = Plant(P0, {"x": 1.0, "y": -2.0, "delta": 0.5, "phi_l": 3.0, "phi_r": -1.0})
    s0 = plant.state
    for _ in range(5000):
        plant.step(0.0, 0.0, 1e-3)
    assert plant.state == s0
    assert plant.t == pytest.approx(5.0)


def test_upright_is_unstable():
    plant = Plant(P0, {"theta": 1e-4})
    for _ in range(200):
        plant.step(0.0, 0.0, 1e-3)
    # linear growth ~ cosh(22.28 t): 1e-4 * cosh(4.456) = 4.3e-3
    assert plant.state[ITHETA] == pytest.approx(1e-4 * math.cosh(22.2785 * 0.2), rel=2e-3)


# ---------------------------------------------------------------- energy
def test_energy_formula_by_hand():
    plant = Plant(P0, {"theta": 0.3, "v": 0.5, "w": 1.0, "theta_rate": 0.5})
    c = math.cos(0.3)
    T = (0.5 * 2.099625 * 0.25 + 0.2 * c * 0.5 * 0.5 + 0.5 * 0.023 * 0.25
         + 0.5 * (P0.alpha + 0.02 * math.sin(0.3) ** 2) * 1.0)
    assert plant.energy() == pytest.approx(T + 2 * 9.8 * 0.1 * c, rel=1e-14)


@pytest.mark.slow
def test_energy_conserved_falling_tilted_moving_turning():
    """Free fall from a tilted, moving, turning state: the body falls over and
    swings through the bottom at up to ~44 rad/s (there is no ground), the
    worst case for the integrator. 5 s at a 1 kHz call rate."""
    s0 = {"theta": 0.2, "v": 0.5, "w": 1.0, "theta_rate": 0.3}
    # one RK4 step per 1 ms: truncation-limited (measured ~5e-6)
    d1 = max_rel_energy_drift(Plant(P0, s0, substeps=1), 5.0, 1e-3)
    # two RK4 sub-steps per 1 ms call meet the 1e-6 requirement
    d2 = max_rel_energy_drift(Plant(P0, s0, substeps=2), 5.0, 1e-3)
    assert d2 < 1e-6
    # the drift is integration error, not a model inconsistency: it shrinks
    # with the step like a 4th/5th-order method (a wrong term would not)
    assert d1 / d2 > 16.0


def test_energy_conserved_hanging_swing_one_step_per_ms():
    """Tilted (hanging side), moving and turning free motion at 1 kHz, one
    RK4 step per tick: relative drift < 1e-6 over 5 s."""
    s0 = {"theta": math.pi - 0.5, "v": 0.4, "w": 1.5, "theta_rate": 1.0}
    assert max_rel_energy_drift(Plant(P0, s0), 5.0, 1e-3) < 1e-6


def test_energy_balance_with_torque():
    """With torque, dE/dt = power of the motor torques on the relative wheel
    speeds: tau_l (phi_l_dot - theta_dot) + tau_r (phi_r_dot - theta_dot)."""
    plant = Plant(P0, {"theta": 0.1, "v": 0.3, "w": 0.5, "theta_rate": -0.2}, substeps=4)
    tl, tr = 0.02, -0.01
    e0 = plant.energy()
    work = 0.0
    dt = 1e-4
    for _ in range(2000):
        s = plant.state
        d = plant.derivatives(s, tl, tr)
        p_start = tl * (d[IPHI_L] - s[ITHETA_RATE]) + tr * (d[IPHI_R] - s[ITHETA_RATE])
        plant.step(tl, tr, dt)
        s = plant.state
        d = plant.derivatives(s, tl, tr)
        p_end = tl * (d[IPHI_L] - s[ITHETA_RATE]) + tr * (d[IPHI_R] - s[ITHETA_RATE])
        work += 0.5 * (p_start + p_end) * dt
    assert plant.energy() - e0 == pytest.approx(work, rel=1e-5, abs=1e-9)


# ---------------------------------------------------------------- linearisation
def test_linearised_tilt_pole():
    lin = Plant(P0).linearize()
    assert lin.tilt_pole == pytest.approx(22.3, abs=0.05)
    # by hand: sqrt(Q m g l / beta)
    assert lin.tilt_pole == pytest.approx(math.sqrt(2.099625 * 2 * 9.8 * 0.1 / 0.008291375),
                                          rel=1e-6)


def test_linearised_matrices_by_hand():
    lin = Plant(P0).linearize()
    A, B = lin.A, lin.B
    beta = 0.008291375
    assert A.shape == (9, 9) and B.shape == (9, 2)
    assert A[IX, IV] == pytest.approx(1.0)
    assert A[IDELTA, IW] == pytest.approx(1.0)
    assert A[ITHETA, ITHETA_RATE] == pytest.approx(1.0)
    assert A[IV, ITHETA] == pytest.approx(-(2 * 0.1) ** 2 * 9.8 / beta, rel=1e-6)
    assert A[ITHETA_RATE, ITHETA] == pytest.approx(2.099625 * 0.2 * 9.8 / beta, rel=1e-6)
    assert A[IPHI_L, IV] == pytest.approx(25.0) and A[IPHI_L, IW] == pytest.approx(-0.17 / 0.04)
    g2 = (0.023 + 0.2 * 0.04) / (beta * 0.04)
    g3 = -(2.099625 * 0.04 + 0.2) / (beta * 0.04)
    g1 = 0.17 / (0.04 * P0.alpha)
    assert B[IV, 0] == pytest.approx(g2, rel=1e-6) and B[IV, 1] == pytest.approx(g2, rel=1e-6)
    assert B[ITHETA_RATE, 0] == pytest.approx(g3, rel=1e-6)
    assert B[IW, 0] == pytest.approx(-g1, rel=1e-6) and B[IW, 1] == pytest.approx(g1, rel=1e-6)
    # everything else in A is zero except the entries checked
    nz = {(i, j) for i, j in zip(*np.nonzero(np.abs(A) > 1e-9))}
    assert nz == {(IX, IV), (IDELTA, IW), (ITHETA, ITHETA_RATE), (IV, ITHETA),
                  (ITHETA_RATE, ITHETA), (IPHI_L, IV), (IPHI_L, IW), (IPHI_R, IV),
                  (IPHI_R, IW)}


# ---------------------------------------------------------------- API
def test_state_input_validation():
    with pytest.raises(KeyError):
        Plant(P0, {"tilt": 0.1})
    with pytest.raises(ValueError):
        Plant(P0, [0.0] * 8)
    with pytest.raises(ValueError):
        Plant(P0, [float("nan")] + [0.0] * 8)
    plant = Plant(P0)
    s0 = plant.state
    for bad in ((float("nan"), 0.0, 1e-3), (0.0, float("inf"), 1e-3), (0.0, 0.0, 0.0),
                (0.0, 0.0, -1e-3)):
        with pytest.raises(ValueError):
            plant.step(*bad)
    assert plant.state == s0 and plant.t == 0.0
    with pytest.raises(ValueError):
        Plant(P0, substeps=0)
    # 9 rigid states, then each wheel's spin rate (docs/model.md §1.7)
    assert STATE_NAMES[ITHETA] == "theta" and len(STATE_NAMES) == 11
    plant = Plant(P0, {"theta": 0.2})
    assert plant.state_dict()["theta"] == 0.2


def test_step_records_held_torque_for_accelerations():
    plant = Plant(P0, {"theta": 0.1})
    plant.step(0.02, 0.03, 1e-3)
    assert (plant.tau_l, plant.tau_r) == (0.02, 0.03)
    assert plant.accelerations() == plant.accelerations(plant.state, 0.02, 0.03)
