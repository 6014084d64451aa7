"""Nonlinear TWIP plant of docs/model.md §1.3 and §1.6 (the simulated world).

State (11 floats, in this order, see ``STATE_NAMES``; the first 9 are the
rigid vehicle's, the last two each wheel's spin rate)::

    x, y        axle-centre position in the inertial frame [m]
    delta       heading from X toward Y [rad]  (continuous, NOT wrapped)
    v           forward speed of the axle centre [m/s]
    w           yaw rate omega = d(delta)/dt [rad/s]
    theta       body tilt, positive leaning forward [rad]
    theta_rate  d(theta)/dt [rad/s]
    phi_l/phi_r absolute wheel angles [rad] (not relative to the body);
                d(phi_l)/dt = phi_l_rate, d(phi_r)/dt = phi_r_rate
    phi_l_rate, phi_r_rate
                each wheel's spin rate [rad/s]: (v - D w)/r_l and (v + D w)/r_r
                while it rolls (always, in the paper's model); a state of its own
                while it slips or is off the floor (docs/model.md §1.7)

Input: wheel torques tau_l, tau_r [N m] applied between body and wheel
(tau_v = tau_l + tau_r, tau_w = tau_r - tau_l).

Dynamics, two models (``Plant(params, model=...)``):

* ``"paper"``: the paper's equations, docs/model.md §1.3 (explicit form
  w_dot = f1 + g1 tau_w, v_dot = f2 + g2 tau_v, theta_ddot = f3 + g3 tau_v);
  the paper profile's plant.
* ``"full"``: the full model, docs/model.md §1.6 (the realistic profile's
  plant): the paper's terms plus -m l sin(theta) w^2 in the forward equation
  and +m l sin(theta) v w in the yaw equation, and the yaw inertia with both
  wheels' spin and diametral inertia (:attr:`PlantParams.alpha_full`), with
  the wheel-floor contact of §1.7 (:class:`ContactParams`: traction up to
  mu N per wheel, slip, lift-off, each wheel's own radius). It steps with
  :meth:`Plant.step` as the world does (``twip_sim_contact_step``).

Integration is classical RK4 with the torques held constant over the step.
Plain Python floats and ``math`` are used on purpose: for a 9-state system
they are several times faster than numpy. This class is the equations'
statement in Python; every run integrates the same RK4, operation for
operation, compiled in the world (``hil_sim/csrc/simcore.c``, called by
``twip_world.c``; ``tests/sim/test_simcore.py`` checks the two bit for bit).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Sequence

import numpy as np

STATE_NAMES = ("x", "y", "delta", "v", "w", "theta", "theta_rate", "phi_l", "phi_r",
               "phi_l_rate", "phi_r_rate")
IX, IY, IDELTA, IV, IW, ITHETA, ITHETA_RATE, IPHI_L, IPHI_R, IPHI_L_RATE, IPHI_R_RATE = range(11)
N_STATE = 11
#: the rigid vehicle's states (the first 9; :meth:`Plant.linearize`'s)
N_RIGID = 9
INPUT_NAMES = ("tau_l", "tau_r")

#: a wheel's contact mode (twip_sim.h TWIP_SIM_CM_*): rolling, slipping with a
#: positive / negative slip velocity, off the floor
STICK, SLIP_POS, SLIP_NEG, OFF = 0, 1, 2, 3
#: fine RK4 steps per step while a wheel slips or is off (simcore.h TWIP_SIM_SLIP_SUBSTEPS)
SLIP_SUBSTEPS = 8
#: a rolling wheel's |slip velocity| above this [m/s] (a state set from outside) slips
STICK_TOL_MPS = 1e-9
_E_SIDE = (-1.0, 1.0)


@dataclass(frozen=True)
class ContactParams:
    """The wheel-floor contact of docs/model.md §1.7 (the full model only)."""

    mu: float = 0.7               #: friction coefficient (floor.mu) [1]
    radius_scale_l: float = 1.0   #: left wheel radius / r (wheel.radius_scale_l) [1]
    radius_scale_r: float = 1.0   #: right wheel radius / r [1]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_positive_finite(f.name, getattr(self, f.name))


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters (docs/model.md §1.2, Table 1), SI units."""

    m: float = 2.0           #: body mass [kg]
    M_w: float = 0.03        #: mass of each wheel [kg]
    r: float = 0.04          #: wheel radius [m]
    l: float = 0.1           #: axle to body CoM [m]
    J_w: float = 3.17e-5     #: wheel inertia about its axle [kg m^2]
    J_theta: float = 0.003   #: body pitch inertia about the CoM [kg m^2]
    J_delta: float = 0.002   #: body yaw inertia [kg m^2]
    D: float = 0.17          #: half the distance between the wheels [m]
    g: float = 9.8           #: gravity [m/s^2]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_positive_finite(f.name, getattr(self, f.name))

    # ---- derived quantities -------------------------------------------
    @property
    def P(self) -> float:
        """P = m l^2 + J_theta."""
        return self.m * self.l ** 2 + self.J_theta

    @property
    def Q(self) -> float:
        """Q = m + 2 M_w + 2 J_w / r^2."""
        return self.m + 2.0 * self.M_w + 2.0 * self.J_w / self.r ** 2

    @property
    def alpha(self) -> float:
        """alpha = D^2 (2 M_w + J_w / r^2) + J_delta (as coded in [3p])."""
        return self.D ** 2 * (2.0 * self.M_w + self.J_w / self.r ** 2) + self.J_delta

    @property
    def alpha_full(self) -> float:
        """The full model's upright yaw inertia (docs/model.md §1.6):
        J_delta + 2 D^2 (M_w + J_w / r^2) + J_w (two wheels: mass, spin, and
        the diametral inertia J_w / 2 of a thin wheel each)."""
        return self.D ** 2 * (2.0 * self.M_w + 2.0 * self.J_w / self.r ** 2) + self.J_w + self.J_delta

    def beta(self, theta: float) -> float:
        """beta(theta) = P Q - m^2 l^2 cos^2(theta)."""
        c = math.cos(theta)
        return self.P * self.Q - (self.m * self.l * c) ** 2

    def I_w(self, theta: float) -> float:
        """Yaw inertia I_omega(theta) = alpha + m l^2 sin^2(theta)."""
        s = math.sin(theta)
        return self.alpha + self.m * self.l ** 2 * s * s

    # ---- construction -------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple:
        return tuple(f.name for f in dataclasses.fields(cls))

    def with_overrides(self, overrides: Mapping[str, float]) -> "PlantParams":
        """A copy with some parameters replaced, e.g. ``{"m": 2.4}``.

        Raises KeyError for an unknown name and ValueError for a value that is
        not a positive finite number.
        """
        names = self.field_names()
        unknown = [k for k in overrides if k not in names]
        if unknown:
            raise KeyError(
                f"unknown plant parameter(s) {unknown}; valid names: {', '.join(names)}")
        clean = {}
        for k, val in overrides.items():
            clean[k] = _check_positive_finite(k, val)
        return dataclasses.replace(self, **clean)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_firmware(self) -> dict:
        """The parameters keyed by the C ``twip_plant_params_t`` field names."""
        return {c: getattr(self, p) for p, c in _FW_FIELDS.items()}


#: the plant's equations: docs/model.md §1.3 (paper) and §1.6 (full no-slip);
#: the value is the registry's ``plant.model`` (hil_sim.world)
MODELS = {"paper": 0, "full": 1}


#: Python field name -> twip_plant_params_t field name (firmware/common.h)
_FW_FIELDS = {
    "m": "m_kg", "M_w": "mw_kg", "r": "r_m", "l": "l_m", "J_w": "jw_kgm2",
    "J_theta": "jtheta_kgm2", "J_delta": "jdelta_kgm2", "D": "d_m", "g": "g_mps2",
}
FIRMWARE_FIELDS = dict(_FW_FIELDS)


def _check_positive_finite(name: str, val) -> float:
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise ValueError(f"plant parameter {name!r} must be a number, got {val!r}")
    val = float(val)
    if not math.isfinite(val) or val <= 0.0:
        raise ValueError(f"plant parameter {name!r} must be positive and finite, got {val!r}")
    return val


class Accelerations(NamedTuple):
    v_dot: float        #: [m/s^2]
    w_dot: float        #: [rad/s^2]
    theta_ddot: float   #: [rad/s^2]


class Linearization(NamedTuple):
    A: "object"          #: 9x9 numpy array, d(state_dot)/d(state) at upright rest
    B: "object"          #: 9x2 numpy array, d(state_dot)/d(tau_l, tau_r)
    tilt_pole: float     #: the unstable real pole [rad/s] (≈ +22.3 for Table 1)
    eigenvalues: "object"


class Plant:
    """The nonlinear TWIP. ``Plant(params, state0)``; ``step(tau_l, tau_r, dt)``.

    ``state0`` may be a 9-sequence in ``STATE_NAMES`` order, a mapping with any
    subset of those names (others are 0), or None (all zero: upright at rest).
    ``model``: ``"paper"`` (docs/model.md §1.3, the default) or ``"full"`` (§1.6).
    """

    def __init__(self, params: PlantParams | None = None, state0=None,
                 substeps: int = 1, model: str = "paper",
                 contact: ContactParams | None = None) -> None:
        self.params = params if params is not None else PlantParams()
        #: the wheel-floor contact (the full model's; docs/model.md §1.7)
        self.contact = contact if contact is not None else ContactParams()
        if model not in MODELS:
            raise ValueError(f"unknown plant model {model!r}; choose from {list(MODELS)}")
        #: "paper" or "full"
        self.model = model
        self._full = model == "full"
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be a positive int, got {substeps!r}")
        #: RK4 sub-steps per ``step`` call (torques held over all of them)
        self.substeps = substeps
        self._bind_constants()
        #: each wheel's contact mode (STICK, SLIP_POS, SLIP_NEG, OFF)
        self.mode = [STICK, STICK]
        #: the friction work while slipping so far [J]; slip / lift-off events
        self.work_j = 0.0
        self.n_ev = [0, 0]
        self.state: tuple = self._coerce_state(state0)
        self.t: float = 0.0
        #: torques applied during the most recent step (held by the actuators)
        self.tau_l: float = 0.0
        self.tau_r: float = 0.0

    # ------------------------------------------------------------------
    def _bind_constants(self) -> None:
        p = self.params
        self._m, self._l, self._r, self._D, self._g = p.m, p.l, p.r, p.D, p.g
        self._P, self._Q = p.P, p.Q
        self._alpha = p.alpha_full if self._full else p.alpha
        self._PQ = p.P * p.Q
        self._ml = p.m * p.l
        self._ml2 = p.m * p.l * p.l
        self._m2l2 = (p.m * p.l) ** 2
        # the contact model's (hil_sim.world.contact_consts, twip_sim.h TWIP_SIM_C_*)
        c = self.contact
        self._q0 = p.m + 2.0 * p.M_w
        self._i0 = p.J_delta + 2.0 * p.D ** 2 * p.M_w + p.J_w
        self._jw = p.J_w
        self._mw2r = 2.0 * p.M_w * p.r
        self._mu = c.mu
        self._rw = ((p.r * c.radius_scale_l, p.r * c.radius_scale_r) if self._full
                    else (p.r, p.r))

    def _coerce_state(self, state0) -> tuple:
        """A state from 9 or 11 values or a mapping: the wheels' spin rates left
        out are those of rolling."""
        if state0 is None:
            return (0.0,) * N_STATE
        if isinstance(state0, Mapping):
            unknown = [k for k in state0 if k not in STATE_NAMES]
            if unknown:
                raise KeyError(f"unknown state name(s) {unknown}; valid: {STATE_NAMES}")
            s = [float(state0.get(k, 0.0)) for k in STATE_NAMES[:N_RIGID]]
            rates = [state0.get(k) for k in STATE_NAMES[N_RIGID:]]
        else:
            s = [float(v) for v in state0]
            if len(s) not in (N_RIGID, N_STATE):
                raise ValueError(f"state must have {N_RIGID} or {N_STATE} entries, got {len(s)}")
            rates = s[N_RIGID:] or [None, None]
            s = s[:N_RIGID]
        for i in range(2):
            s.append(float(rates[i]) if rates[i] is not None
                     else (s[IV] + _E_SIDE[i] * self._D * s[IW]) / self._rw[i])
        if not all(math.isfinite(v) for v in s):
            raise ValueError("state must be finite")
        return tuple(s)

    def reset(self, state0=None) -> None:
        self.state = self._coerce_state(state0)
        self.t = 0.0
        self.tau_l = self.tau_r = 0.0
        self.mode = [STICK, STICK]
        self.work_j = 0.0
        self.n_ev = [0, 0]

    def state_dict(self) -> dict:
        return dict(zip(STATE_NAMES, self.state))

    # ------------------------------------------------------------------
    def accelerations(self, state: Sequence[float] | None = None,
                      tau_l: float | None = None, tau_r: float | None = None) -> Accelerations:
        """(v_dot, w_dot, theta_ddot) at ``state`` with torques ``tau_l, tau_r``.

        Defaults: the current state and the torques held during the last step.
        """
        s = self.state if state is None else state
        tl = self.tau_l if tau_l is None else tau_l
        tr = self.tau_r if tau_r is None else tau_r
        if self._full:
            if len(s) < N_STATE:
                s = self._coerce_state(s)
            a, _ = self.acc_contact((s[IV], s[IW], s[ITHETA], s[ITHETA_RATE], s[IPHI_L_RATE],
                                     s[IPHI_R_RATE]), tl, tr, self.mode)
            return Accelerations(a[0], a[1], a[2])
        return Accelerations(*self._acc(s[IV], s[IW], s[ITHETA], s[ITHETA_RATE], tl + tr,
                                        tr - tl))

    def floor_forces(self, state: Sequence[float] | None = None, tau_l: float | None = None,
                     tau_r: float | None = None, mode: Sequence[int] | None = None) -> tuple:
        """(F_l, F_r, N_l, N_r) [N]: the floor's forward and normal force on each
        wheel at ``state`` (the full model's contact, docs/model.md §1.7)."""
        s = self._coerce_state(self.state if state is None else state)
        tl = self.tau_l if tau_l is None else tau_l
        tr = self.tau_r if tau_r is None else tau_r
        _, fn = self.acc_contact((s[IV], s[IW], s[ITHETA], s[ITHETA_RATE], s[IPHI_L_RATE],
                                  s[IPHI_R_RATE]), tl, tr, self.mode if mode is None else mode)
        return tuple(fn)

    def slip_mps(self, state: Sequence[float] | None = None) -> tuple:
        """Each wheel's slip velocity r_i phi_i_rate - (v -+ D w) [m/s]."""
        s = self.state if state is None else state
        return tuple(self._slip(s, i) for i in range(2))

    # ---- the contact model (docs/model.md §1.7; simcore.c, operation for operation)
    def acc_contact(self, x, tl: float, tr: float, mode):
        """((v_dot, w_dot, theta_ddot, phi_l_ddot, phi_r_ddot), (F_l, F_r, N_l, N_r))
        at x = (v, w, theta, theta_rate, phi_l_rate, phi_r_rate), modes held."""
        v, w, th, thd = x[0], x[1], x[2], x[3]
        s = math.sin(th)
        c = math.cos(th)
        ml, ml2, D = self._ml, self._ml2, self._D
        thd2 = thd * thd
        w2 = w * w
        mlc = ml * c
        h = self._r + self._l * c
        half_n0 = 0.5 * (self._q0 * self._g - mlc * thd2)
        roll0 = (self._m * h * (v * w + 2.0 * self._l * c * thd * w) + self._mw2r * v * w) / (2.0 * D)
        nth = -0.5 * ml * s
        nw = self._m * h * self._l * s / (2.0 * D)
        tq = (tl, tr)
        posed = True
        for _pass in range(2):
            f0 = [0.0, 0.0]; fv = [0.0, 0.0]; fth = [0.0, 0.0]; fw = [0.0, 0.0]
            n0 = [0.0, 0.0]; nwi = [0.0, 0.0]
            for i in range(2):
                e = _E_SIDE[i]
                n0[i] = half_n0 + e * roll0
                nwi[i] = e * nw
                md = mode[i]
                if md == STICK:
                    ri = self._rw[i]
                    k = self._jw / (ri * ri)
                    f0[i] = tq[i] / ri
                    fv[i] = -k
                    fth[i] = 0.0
                    fw[i] = -e * D * k
                elif md == OFF:
                    pass
                else:
                    ms = self._mu if md == SLIP_POS else -self._mu
                    f0[i] = ms * n0[i]
                    fth[i] = ms * nth if posed else 0.0
                    fw[i] = ms * nwi[i] if posed else 0.0
            a11 = self._q0 - fv[0] - fv[1]
            a12 = mlc - fth[0] - fth[1]
            a13 = -fw[0] - fw[1]
            b1 = ml * s * (thd2 + w2) + f0[0] + f0[1]
            a21 = mlc
            a22 = self._P
            b2 = -(tl + tr) + ml * self._g * s + ml2 * s * c * w2
            a31 = D * (fv[0] - fv[1])
            a32 = D * (fth[0] - fth[1])
            a33 = self._i0 + ml2 * s * s + D * (fw[0] - fw[1])
            b3 = -ml2 * 2.0 * s * c * thd * w - ml * s * v * w + D * (f0[1] - f0[0])
            det = a11 * a22 * a33 - a12 * a21 * a33 + a13 * (a21 * a32 - a22 * a31)
            # Painleve (simcore.c): a singular or inconsistent slipping contact
            if posed and not (det > 0.02 * a11 * a22 * a33):
                posed = False
                continue
            vd = (b1 * a22 * a33 - a12 * b2 * a33 + a13 * (b2 * a32 - a22 * b3)) / det
            tdd = (a11 * b2 * a33 - b1 * a21 * a33 + a13 * (a21 * b3 - b2 * a31)) / det
            wd = (a11 * (a22 * b3 - b2 * a32) - a12 * (a21 * b3 - b2 * a31)
                  + b1 * (a21 * a32 - a22 * a31)) / det
            acc = [vd, wd, tdd, 0.0, 0.0]
            fn = [0.0, 0.0, 0.0, 0.0]
            for i in range(2):
                F = f0[i] + fv[i] * vd + fth[i] * tdd + fw[i] * wd
                fn[i] = F
                fn[2 + i] = n0[i] + nth * tdd + nwi[i] * wd
                acc[3 + i] = ((vd + _E_SIDE[i] * D * wd) / self._rw[i] if mode[i] == STICK
                              else (tq[i] - self._rw[i] * F) / self._jw)
            break
        self._posed = posed
        return acc, fn

    def _slip(self, st, i: int) -> float:
        return self._rw[i] * st[9 + i] - (st[3] + _E_SIDE[i] * self._D * st[4])

    def _fric_power(self, mode, fn, v, w, ol, orr) -> float:
        pw = 0.0
        om = (ol, orr)
        for i in range(2):
            if mode[i] == SLIP_POS or mode[i] == SLIP_NEG:
                pw += fn[i] * (self._rw[i] * om[i] - (v + _E_SIDE[i] * self._D * w))
        return pw

    def _rk4_contact(self, st, mode, tl, tr, dt):
        """One RK4 step of the 11-state, modes held: (new state, friction work)."""
        cos, sin = math.cos, math.sin
        acc, fp = self.acc_contact, self._fric_power
        x, y, dl, v, w, th, thd, pl, pr, ol, orr = st
        h2 = 0.5 * dt
        a1, fn = acc((v, w, th, thd, ol, orr), tl[0], tr[0], mode)
        p1 = fp(mode, fn, v, w, ol, orr)
        k1x = v * cos(dl); k1y = v * sin(dl)
        dl2 = dl + h2 * w; v2 = v + h2 * a1[0]; w2 = w + h2 * a1[1]
        th2 = th + h2 * thd; thd2 = thd + h2 * a1[2]
        ol2 = ol + h2 * a1[3]; or2 = orr + h2 * a1[4]
        a2, fn = acc((v2, w2, th2, thd2, ol2, or2), tl[1], tr[1], mode)
        p2 = fp(mode, fn, v2, w2, ol2, or2)
        k2x = v2 * cos(dl2); k2y = v2 * sin(dl2)
        dl3 = dl + h2 * w2; v3 = v + h2 * a2[0]; w3 = w + h2 * a2[1]
        th3 = th + h2 * thd2; thd3 = thd + h2 * a2[2]
        ol3 = ol + h2 * a2[3]; or3 = orr + h2 * a2[4]
        a3, fn = acc((v3, w3, th3, thd3, ol3, or3), tl[1], tr[1], mode)
        p3 = fp(mode, fn, v3, w3, ol3, or3)
        k3x = v3 * cos(dl3); k3y = v3 * sin(dl3)
        dl4 = dl + dt * w3; v4 = v + dt * a3[0]; w4 = w + dt * a3[1]
        th4 = th + dt * thd3; thd4 = thd + dt * a3[2]
        ol4 = ol + dt * a3[3]; or4 = orr + dt * a3[4]
        a4, fn = acc((v4, w4, th4, thd4, ol4, or4), tl[2], tr[2], mode)
        p4 = fp(mode, fn, v4, w4, ol4, or4)
        k4x = v4 * cos(dl4); k4y = v4 * sin(dl4)
        h6 = dt / 6.0
        out = [
            x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x),
            y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y),
            dl + h6 * (w + 2.0 * (w2 + w3) + w4),
            v + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
            w + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
            th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4),
            thd + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]),
            pl + h6 * (ol + 2.0 * (ol2 + ol3) + ol4),
            pr + h6 * (orr + 2.0 * (or2 + or3) + or4),
            ol + h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3]),
            orr + h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4]),
        ]
        for i in range(2):
            if mode[i] == STICK:
                out[9 + i] = (out[3] + _E_SIDE[i] * self._D * out[4]) / self._rw[i]
        return out, h6 * (p1 + 2.0 * (p2 + p3) + p4)

    def _decide_modes(self, st, mode, tl, tr) -> None:
        for _ in range(3):
            _, fn = self.acc_contact((st[3], st[4], st[5], st[6], st[9], st[10]), tl, tr, mode)
            if not self._posed:
                # Painleve: the slipping wheels jam (stick, a tangential impact)
                for i in range(2):
                    if mode[i] == SLIP_POS or mode[i] == SLIP_NEG:
                        mode[i] = STICK
                        st[9 + i] = (st[3] + _E_SIDE[i] * self._D * st[4]) / self._rw[i]
                return
            changed = False
            for i in range(2):
                F, N = fn[i], fn[2 + i]
                md = mode[i]
                u = self._slip(st, i)
                if md == STICK and abs(u) > STICK_TOL_MPS:
                    mode[i] = SLIP_POS if u > 0.0 else SLIP_NEG
                    self.n_ev[0] += 1
                    changed = True
                elif md != OFF and not (N > 0.0):
                    mode[i] = OFF
                    self.n_ev[1] += 1
                    changed = True
                elif md == STICK and abs(F) > self._mu * N:
                    mode[i] = SLIP_POS if F > 0.0 else SLIP_NEG
                    self.n_ev[0] += 1
                    changed = True
                elif md == OFF and N > 0.0:
                    mode[i] = SLIP_POS if u > 0.0 else (SLIP_NEG if u < 0.0 else STICK)
                    changed = True
            if not changed:
                return

    @staticmethod
    def _tq_at(t3, f: float) -> float:
        if t3[0] == t3[1] and t3[1] == t3[2]:
            return t3[0]
        return (t3[0] + f * (-3.0 * t3[0] + 4.0 * t3[1] - t3[2])
                + f * f * (2.0 * t3[0] - 4.0 * t3[1] + 2.0 * t3[2]))

    def _piece(self, st, mode, tl, tr, h, fa, fb):
        tq = self._tq_at
        fm = 0.5 * (fa + fb)
        return self._rk4_contact(st, mode, (tq(tl, fa), tq(tl, fm), tq(tl, fb)),
                                 (tq(tr, fa), tq(tr, fm), tq(tr, fb)), h * (fb - fa))

    def contact_step(self, tl, tr, h: float) -> None:
        """One plant step of h of the contact model (twip_sim_contact_step):
        ``tl``, ``tr`` the wheel torques at the step's start, middle and end."""
        st = list(self.state)
        mode = self.mode
        tq = self._tq_at
        self._decide_modes(st, mode, tl[0], tr[0])
        if mode[0] == STICK and mode[1] == STICK:
            st, wk = self._rk4_contact(st, mode, tl, tr, h)
            self.work_j += wk
            self.state = tuple(st)
            return
        nf = SLIP_SUBSTEPS
        for j in range(nf):
            f0 = float(j) / float(nf)
            f1 = float(j + 1) / float(nf)
            if j > 0:
                self._decide_modes(st, mode, tq(tl, f0), tq(tr, f0))
            fa = f0
            for _ev in range(4):
                if not fa < f1:
                    break
                s0 = list(st)
                u0 = (self._slip(st, 0), self._slip(st, 1))
                st, wk = self._piece(s0, mode, tl, tr, h, fa, f1)
                frac, ulo, uhi, sg, wi = 2.0, 0.0, 0.0, 0.0, -1
                for i in range(2):
                    if not (mode[i] == SLIP_POS or mode[i] == SLIP_NEG):
                        continue
                    u1 = self._slip(st, i)
                    si = 1.0 if mode[i] == SLIP_POS else -1.0
                    if si * u1 <= 0.0:
                        fr = u0[i] / (u0[i] - u1)
                        if fr < frac:
                            frac, wi, ulo, uhi, sg = fr, i, u0[i], u1, si
                if wi < 0:
                    self.work_j += wk
                    fa = f1
                    break
                lo, hi = 0.0, 1.0
                x = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
                for it in range(3):
                    st, wk = self._piece(s0, mode, tl, tr, h, fa, fa + x * (f1 - fa))
                    ux = self._slip(st, wi)
                    if abs(ux) < STICK_TOL_MPS:
                        break
                    if sg * ux > 0.0:
                        lo, ulo = x, ux
                    else:
                        hi, uhi = x, ux
                    if ulo - uhi == 0.0:
                        break
                    x = lo + (hi - lo) * ulo / (ulo - uhi)
                    if it == 2:
                        st, wk = self._piece(s0, mode, tl, tr, h, fa, fa + x * (f1 - fa))
                self.work_j += wk
                mode[wi] = STICK
                st[9 + wi] = (st[3] + _E_SIDE[wi] * self._D * st[4]) / self._rw[wi]
                fa = fa + x * (f1 - fa)
                self._decide_modes(st, mode, tq(tl, fa), tq(tr, fa))
            if fa < f1:
                st, wk = self._piece(st, mode, tl, tr, h, fa, f1)
                self.work_j += wk
        self.state = tuple(st)

    def _acc(self, v: float, w: float, th: float, thd: float, tau_v: float, tau_w: float):
        m_l, ml2 = self._ml, self._ml2
        s = math.sin(th)
        c = math.cos(th)
        s2 = 2.0 * s * c                          # sin(2 theta)
        iw = self._alpha + ml2 * s * s            # I_omega(theta)
        beta = self._PQ - self._m2l2 * c * c
        r = self._r
        w2 = w * w
        thd2 = thd * thd
        inv2b = 0.5 / beta
        if self._full:
            # docs/model.md §1.6; the same operations as simcore.c's full branch
            w_dot = (-ml2 * s2 * thd * w - m_l * s * v * w + self._D * tau_w / r) / iw
            v_dot = ((-self._m2l2 * self._g * s2 - self._m2l2 * self._l * s2 * c * w2
                      + 2.0 * self._P * m_l * s * (thd2 + w2)) * inv2b
                     + (self._P + m_l * r * c) * tau_v / (beta * r))
            th_dd = ((-self._m2l2 * s2 * (thd2 + w2) + self._Q * ml2 * s2 * w2
                      + 2.0 * self._Q * m_l * self._g * s) * inv2b
                     - (self._Q * r + m_l * c) * tau_v / (beta * r))
            return v_dot, w_dot, th_dd
        # f1 + g1 tau_w
        w_dot = (-ml2 * s2 * thd * w + self._D * tau_w / r) / iw
        # f2 + g2 tau_v
        v_dot = ((-self._m2l2 * self._g * s2 - self._m2l2 * self._l * s2 * c * w2
                  + 2.0 * self._P * m_l * s * thd2) * inv2b
                 + (self._P + m_l * r * c) * tau_v / (beta * r))
        # f3 + g3 tau_v
        th_dd = ((-self._m2l2 * s2 * thd2 + self._Q * ml2 * s2 * w2
                  + 2.0 * self._Q * m_l * self._g * s) * inv2b
                 - (self._Q * r + m_l * c) * tau_v / (beta * r))
        return v_dot, w_dot, th_dd

    def explicit_terms(self, state: Sequence[float]) -> dict:
        """f1, f2, f3, g1, g2, g3 of docs/model.md §1.3 at ``state`` (for the
        full model: its drift terms and input gains, §1.6)."""
        v, w, th, thd = state[IV], state[IW], state[ITHETA], state[ITHETA_RATE]
        v0, w0, t0 = self._acc(v, w, th, thd, 0.0, 0.0)
        p = self.params
        c = math.cos(th)
        beta = p.beta(th)
        return {
            "f1": w0, "f2": v0, "f3": t0,
            "g1": p.D / (p.r * (self._alpha + p.m * p.l ** 2 * math.sin(th) ** 2)),
            "g2": (p.P + p.m * p.l * p.r * c) / (beta * p.r),
            "g3": -(p.Q * p.r + p.m * p.l * c) / (beta * p.r),
        }

    def derivatives(self, state: Sequence[float], tau_l: float, tau_r: float) -> tuple:
        """d(state)/dt of the rigid vehicle rolling (no slip) as a 9-tuple."""
        x, y, dl, v, w, th, thd, pl, pr = state[:N_RIGID]
        v_dot, w_dot, th_dd = self._acc(v, w, th, thd, tau_l + tau_r, tau_r - tau_l)
        D = self._D
        return (v * math.cos(dl), v * math.sin(dl), w, v_dot, w_dot, thd, th_dd,
                (v - D * w) / self._rw[0], (v + D * w) / self._rw[1])

    def step(self, tau_l: float, tau_r: float, dt: float) -> tuple:
        """Advance by ``dt`` with RK4, torques held; returns the new state tuple."""
        tau_l = float(tau_l)
        tau_r = float(tau_r)
        if not (math.isfinite(tau_l) and math.isfinite(tau_r)):
            raise ValueError(f"non-finite torque ({tau_l}, {tau_r})")
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        n = self.substeps
        if self._full:
            t3l, t3r = (tau_l, tau_l, tau_l), (tau_r, tau_r, tau_r)
            h = dt if n == 1 else dt / n
            for _ in range(n):
                self.contact_step(t3l, t3r, h)
        elif n == 1:
            self._rk4(tau_l + tau_r, tau_r - tau_l, dt)
        else:
            h = dt / n
            for _ in range(n):
                self._rk4(tau_l + tau_r, tau_r - tau_l, h)
        self.t += dt
        self.tau_l = tau_l
        self.tau_r = tau_r
        return self.state

    def _rk4(self, tv: float, tw: float, dt: float) -> None:
        acc = self._acc
        cos, sin = math.cos, math.sin
        ir = 1.0 / self._r
        D = self._D
        x, y, dl, v, w, th, thd, pl, pr = self.state[:N_RIGID]
        h2 = 0.5 * dt

        # k1
        a1v, a1w, a1t = acc(v, w, th, thd, tv, tw)
        k1x = v * cos(dl); k1y = v * sin(dl)
        # k2 (midpoint with k1)
        dl2 = dl + h2 * w; v2 = v + h2 * a1v; w2 = w + h2 * a1w
        th2 = th + h2 * thd; thd2 = thd + h2 * a1t
        a2v, a2w, a2t = acc(v2, w2, th2, thd2, tv, tw)
        k2x = v2 * cos(dl2); k2y = v2 * sin(dl2)
        # k3 (midpoint with k2)
        dl3 = dl + h2 * w2; v3 = v + h2 * a2v; w3 = w + h2 * a2w
        th3 = th + h2 * thd2; thd3 = thd + h2 * a2t
        a3v, a3w, a3t = acc(v3, w3, th3, thd3, tv, tw)
        k3x = v3 * cos(dl3); k3y = v3 * sin(dl3)
        # k4 (end with k3)
        dl4 = dl + dt * w3; v4 = v + dt * a3v; w4 = w + dt * a3w
        th4 = th + dt * thd3; thd4 = thd + dt * a3t
        a4v, a4w, a4t = acc(v4, w4, th4, thd4, tv, tw)
        k4x = v4 * cos(dl4); k4y = v4 * sin(dl4)

        h6 = dt / 6.0
        sv = v + 2.0 * (v2 + v3) + v4        # sum of weighted v   (for phi)
        sw = w + 2.0 * (w2 + w3) + w4        # sum of weighted w   (for delta, phi)
        vn = v + h6 * (a1v + 2.0 * (a2v + a3v) + a4v)
        wn = w + h6 * (a1w + 2.0 * (a2w + a3w) + a4w)
        self.state = (
            x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x),
            y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y),
            dl + h6 * sw,
            v + h6 * (a1v + 2.0 * (a2v + a3v) + a4v),
            w + h6 * (a1w + 2.0 * (a2w + a3w) + a4w),
            th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4),
            thd + h6 * (a1t + 2.0 * (a2t + a3t) + a4t),
            pl + h6 * (sv - D * sw) * ir,
            pr + h6 * (sv + D * sw) * ir,
            # the wheels roll: their spin rates follow (twip_world.c sync_spin)
            (vn + (-D) * wn) / self._r,
            (vn + D * wn) / self._r,
        )

    # ------------------------------------------------------------------
    def energy(self, state: Sequence[float] | None = None) -> float:
        """T + V of docs/model.md §1.3 / §1.6 (V = m g l cos(theta), zero at the
        axle); the yaw inertia is the model's (alpha or alpha_full)."""
        s = self.state if state is None else state
        p = self.params
        v, w, th, thd = s[IV], s[IW], s[ITHETA], s[ITHETA_RATE]
        c = math.cos(th)
        sn = math.sin(th)
        if self._full:
            # docs/model.md §1.7: the wheels' spin energy from their own rates
            s = self._coerce_state(s)
            T = (0.5 * self._q0 * v * v + p.m * p.l * c * v * thd + 0.5 * p.P * thd * thd
                 + 0.5 * (self._i0 + p.m * p.l ** 2 * sn * sn) * w * w
                 + 0.5 * p.J_w * (s[IPHI_L_RATE] ** 2 + s[IPHI_R_RATE] ** 2))
            return T + p.m * p.g * p.l * c
        T = (0.5 * p.Q * v * v + p.m * p.l * c * v * thd + 0.5 * p.P * thd * thd
             + 0.5 * (self._alpha + p.m * p.l ** 2 * sn * sn) * w * w)
        return T + p.m * p.g * p.l * c

    def linearize(self, eps: float = 1e-6) -> Linearization:
        """A, B about upright rest (central-difference Jacobian) and the tilt pole."""
        x0 = [0.0] * N_RIGID
        A = np.zeros((N_RIGID, N_RIGID))
        B = np.zeros((N_RIGID, 2))
        for j in range(N_RIGID):
            xp = list(x0); xm = list(x0)
            xp[j] += eps; xm[j] -= eps
            A[:, j] = (np.array(self.derivatives(xp, 0.0, 0.0))
                       - np.array(self.derivatives(xm, 0.0, 0.0))) / (2 * eps)
        for j in range(2):
            up = [0.0, 0.0]; um = [0.0, 0.0]
            up[j] += eps; um[j] -= eps
            B[:, j] = (np.array(self.derivatives(x0, *up))
                       - np.array(self.derivatives(x0, *um))) / (2 * eps)
        ev = np.linalg.eigvals(A)
        tilt = float(max(ev.real))
        return Linearization(A, B, tilt, ev)
