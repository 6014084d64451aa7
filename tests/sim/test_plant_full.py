"""The full no-slip plant (docs/model.md §1.6, ``Plant(model="full")``, the
realistic profile's equations) against an independent statement of the same
mechanics: the Lagrangian of the bodies in the six coordinates
q = (x, y, δ, θ, φ_l, φ_r), built point by point from the kinematics, with
the three rolling constraints A(q) q̇ = 0 enforced by Lagrange multipliers
(M q̈ + C = Q + Aᵀ λ,  A q̈ + Ȧ q̇ = 0). The paper's equations (§1.3) miss two
of its terms and half the wheels' spin share of the yaw inertia; those tests
show it does not match."""
import math
import random

import numpy as np
import pytest

from hil_sim.plant import ITHETA, ITHETA_RATE, IV, IW, Plant, PlantParams
from twiptest import max_rel_energy_drift

P0 = PlantParams()


# ------------------------------------------------------------- the oracle
def _mass_matrix(pp, q):
    """M(q) of T = ½ q̇ᵀ M q̇ from the bodies: the body (mass m at its CoM,
    pitch inertia J_θ about the axle direction, J_δ about the vertical and
    the body's forward axis alike), two wheels (mass M_w at their centres,
    J_w about the axle, J_w / 2 about a diameter: a thin wheel)."""
    _, _, dl, th = q[0], q[1], q[2], q[3]
    cd, sd, c, s = math.cos(dl), math.sin(dl), math.cos(th), math.sin(th)
    l, D = pp.l, pp.D
    # velocity Jacobians (3 x 6) of the body CoM (x + l s cosδ, y + l s sinδ, l c)
    # and of the wheel centres (x, y) ± D (-sinδ, cosδ): partial derivatives by hand
    Jb = np.zeros((3, 6))
    Jb[0, 0] = Jb[1, 1] = 1.0
    Jb[:, 2] = (-l * s * sd, l * s * cd, 0.0)
    Jb[:, 3] = (l * c * cd, l * c * sd, -l * s)
    Jl = np.zeros((3, 6))
    Jl[0, 0] = Jl[1, 1] = 1.0
    Jl[:, 2] = (-D * cd, -D * sd, 0.0)
    Jr = np.zeros((3, 6))
    Jr[0, 0] = Jr[1, 1] = 1.0
    Jr[:, 2] = (D * cd, D * sd, 0.0)
    M = pp.m * Jb.T @ Jb + pp.M_w * (Jl.T @ Jl + Jr.T @ Jr)
    # rotations: body ω = δ̇ z + θ̇ e_axle, wheel ω = δ̇ z + φ̇ e_axle
    M[2, 2] += pp.J_delta + 2.0 * (0.5 * pp.J_w)
    M[3, 3] += pp.J_theta
    M[4, 4] += pp.J_w
    M[5, 5] += pp.J_w
    return M


def _constraints(pp, q):
    """A(q): the contact points do not move (forward, each wheel; sideways)."""
    dl = q[2]
    cd, sd = math.cos(dl), math.sin(dl)
    return np.array([[cd, sd, -pp.D, 0.0, -pp.r, 0.0],
                     [cd, sd, pp.D, 0.0, 0.0, -pp.r],
                     [-sd, cd, 0.0, 0.0, 0.0, 0.0]])


def oracle_accelerations(pp, state, tau_l, tau_r, eps=1e-6):
    """(v̇, ω̇, θ̈) of the constrained Lagrangian, solved numerically."""
    dl, v, w, th, thd = state[2], state[IV], state[IW], state[ITHETA], state[ITHETA_RATE]
    q = np.array([state[0], state[1], dl, th, 0.0, 0.0])
    qd = np.array([v * math.cos(dl), v * math.sin(dl), w, thd, (v - pp.D * w) / pp.r,
                   (v + pp.D * w) / pp.r])
    M = _mass_matrix(pp, q)
    dM = []
    for k in range(6):                       # ∂M/∂q_k, central differences
        e = np.zeros(6)
        e[k] = eps
        dM.append((_mass_matrix(pp, q + e) - _mass_matrix(pp, q - e)) / (2 * eps))
    Mdot = sum(dM[k] * qd[k] for k in range(6))
    dT = np.array([0.5 * qd @ dM[k] @ qd for k in range(6)])
    C = Mdot @ qd - dT
    Qg = np.zeros(6)
    Qg[3] = pp.m * pp.g * pp.l * math.sin(th) - (tau_l + tau_r)   # gravity, motor reaction
    Qg[4], Qg[5] = tau_l, tau_r
    A = _constraints(pp, q)
    dA = sum((_constraints(pp, q + e) - _constraints(pp, q - e)) / (2 * eps) * qd[k]
             for k, e in enumerate(np.eye(6) * eps))
    K = np.block([[M, -A.T], [A, np.zeros((3, 3))]])
    sol = np.linalg.solve(K, np.concatenate([Qg - C, -dA @ qd]))
    qdd = sol[:6]
    v_dot = qdd[0] * math.cos(dl) + qdd[1] * math.sin(dl) + w * (-qd[0] * math.sin(dl)
                                                                 + qd[1] * math.cos(dl))
    return np.array([v_dot, qdd[2], qdd[3]])


def _states(n, seed=1):
    rng = random.Random(seed)
    for _ in range(n):
        s = [0.0] * 9
        s[0], s[1], s[2] = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, 4)
        s[IV], s[IW] = rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        s[ITHETA], s[ITHETA_RATE] = rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)
        yield s, rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)


# ------------------------------------------------------------- the tests
@pytest.mark.parametrize("over", [{}, {"m": 2.6, "l": 0.13, "J_w": 1e-4, "D": 0.2}])
def test_full_model_is_the_constrained_lagrangian(over):
    pp = P0.with_overrides(over)
    plant = Plant(pp, model="full")
    for s, tl, tr in _states(40):
        ref = oracle_accelerations(pp, s, tl, tr)
        got = np.array(plant.accelerations(s, tl, tr))
        scale = np.abs(ref) + np.array([1.0, 1.0, 1.0])
        assert np.all(np.abs(got - ref) / scale < 1e-7), (s, got, ref)


def test_paper_model_is_not_the_constrained_lagrangian():
    """The paper's equations differ from the oracle by exactly the terms §1.6
    adds: -m l sinθ ω² (forward), m l sinθ v ω (yaw) and the yaw inertia."""
    plant = Plant(P0, model="paper")
    worst = np.zeros(3)
    for s, tl, tr in _states(40):
        ref = oracle_accelerations(P0, s, tl, tr)
        got = np.array(plant.accelerations(s, tl, tr))
        worst = np.maximum(worst, np.abs(got - ref))
    # v̇, ω̇ and θ̈ are all off, by far more than the oracle's accuracy (1e-7);
    # measured 1.1 m/s², 140 rad/s², 8.7 rad/s²
    assert worst[0] > 0.5 and worst[1] > 50.0 and worst[2] > 4.0, worst


def test_full_minus_paper_is_the_two_terms_and_the_inertia():
    """Term by term (docs/model.md §1.6): solving the (v, θ) pair with the
    extra m l sinθ ω² on the forward equation's right-hand side, and the yaw
    equation with I_full(θ) and the extra -m l sinθ v ω."""
    pp = P0
    full, paper = Plant(pp, model="full"), Plant(pp, model="paper")
    for s, tl, tr in _states(20, seed=5):
        v, w, th = s[IV], s[IW], s[ITHETA]
        sn, c = math.sin(th), math.cos(th)
        beta = pp.beta(th)
        f_extra = pp.m * pp.l * sn * w * w
        af, ap = full.accelerations(s, tl, tr), paper.accelerations(s, tl, tr)
        assert af.v_dot - ap.v_dot == pytest.approx(pp.P * f_extra / beta, rel=1e-8, abs=1e-12)
        assert af.theta_ddot - ap.theta_ddot == pytest.approx(
            -pp.m * pp.l * c * f_extra / beta, rel=1e-8, abs=1e-12)
        i_full = pp.alpha_full + pp.m * pp.l ** 2 * sn * sn
        i_paper = pp.I_w(th)
        assert af.w_dot * i_full + pp.m * pp.l * sn * v * w == pytest.approx(
            ap.w_dot * i_paper, rel=1e-9, abs=1e-12)


def test_alpha_full_by_hand():
    # J_delta + 2 D^2 (M_w + J_w / r^2) + J_w with Table 1
    want = 0.002 + 2 * 0.0289 * (0.03 + 3.17e-5 / 0.0016) + 3.17e-5
    assert P0.alpha_full == pytest.approx(want, rel=1e-14)
    assert round(P0.alpha_full, 6) == 0.004911
    assert P0.alpha_full / P0.alpha == pytest.approx(1.140, abs=1e-3)


def _energy_drift(model, h, seconds=2.0):
    s0 = {"theta": 0.3, "v": 0.6, "w": 1.5, "theta_rate": -0.8}
    return max_rel_energy_drift(Plant(P0, s0, model=model), seconds, h)


def test_full_model_conserves_its_energy_to_the_integrators_accuracy():
    """E = ½ Q v² + m l cosθ v θ̇ + ½ P θ̇² + ½ (α_full + m l² sin²θ) ω² + m g l cosθ
    is conserved with zero torque (the constraint forces do no work): the drift
    of a turning, leaning, falling motion shrinks like h⁴ (RK4)."""
    d1 = _energy_drift("full", 1e-3)          # measured 2.3e-6
    d2 = _energy_drift("full", 5e-4)          # measured 1.4e-7
    assert d2 < 5e-7
    assert d1 / d2 > 12.0, (d1, d2)           # h^4: 16
    # only one of the two terms (forward without yaw) is not conservative:
    # dE/dt = m l sinθ v ω² (docs/model.md §1.6), so a model with just one of
    # them would drift at first order; the full model does not
    p = Plant(P0, {"theta": 0.3, "v": 0.6, "w": 1.5, "theta_rate": -0.8}, model="full")
    a = p.accelerations()
    s = p.state
    sn, c = math.sin(s[ITHETA]), math.cos(s[ITHETA])
    v, w, thd = s[IV], s[IW], s[ITHETA_RATE]
    i_full = P0.alpha_full + P0.m * P0.l ** 2 * sn * sn
    dEdt = (v * (P0.Q * a.v_dot + P0.m * P0.l * c * a.theta_ddot - P0.m * P0.l * sn * thd ** 2)
            + thd * (P0.m * P0.l * c * a.v_dot + P0.P * a.theta_ddot
                     - P0.m * P0.g * P0.l * sn)
            + w * (i_full * a.w_dot + P0.m * P0.l ** 2 * sn * c * thd * w))
    assert abs(dEdt) < 1e-12


def test_the_yaw_term_in_a_hexagon_vertex():
    """At a hexagon vertex the body leans and turns at once (realistic runs:
    the tilt rings to ~0.5 rad at up to 0.5-1.7 m/s and yaw rates of several
    rad/s). At θ = 0.3 rad, v = 0.5 m/s, ω = 2 rad/s with a 0.1 N m yaw torque
    (D τ_ω / r = 0.425 N m) the new yaw term m l sinθ v ω = 0.059 N m takes
    13.9 % of the yaw torque budget, so ω̇ is 16 % smaller than the paper
    model's (docs/model.md §1.6 gives the closed-loop figures)."""
    pp = P0
    s = [0.0] * 9
    s[IV], s[IW], s[ITHETA], s[ITHETA_RATE] = 0.5, 2.0, 0.3, 0.0
    tl, tr = -0.05, 0.05
    a = Plant(pp, model="full").accelerations(s, tl, tr)
    term = pp.m * pp.l * math.sin(0.3) * 0.5 * 2.0
    i_full = pp.alpha_full + pp.m * pp.l ** 2 * math.sin(0.3) ** 2
    budget = pp.D * (tr - tl) / pp.r                     # θ̇ = 0: no Coriolis term
    assert i_full * a.w_dot + term == pytest.approx(budget, rel=1e-12)
    assert term / budget == pytest.approx(0.1391, abs=1e-4)
    # and the paper model, without it, turns faster by that share
    ap = Plant(pp, model="paper").accelerations(s, tl, tr)
    assert ap.w_dot * pp.I_w(0.3) == pytest.approx(i_full * a.w_dot + term, rel=1e-12)


def test_model_argument_checked():
    with pytest.raises(ValueError, match="unknown plant model"):
        Plant(P0, model="newton")
    assert Plant(P0).model == "paper"
