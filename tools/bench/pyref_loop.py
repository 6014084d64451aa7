#!/usr/bin/env python3
"""A benchmark, not part of the product: a pure-Python port of the SIL closed
loop, to put the compiled loop's speed in proportion.

    python tools/bench/pyref_loop.py [--traj hexagon|circle] [--repeat 3] [--json]

Times this loop interleaved with ``run_sil(traj, profile="realistic",
link="none")`` (the same closed loop without the command link, which this port
does not have) and prints the ratio of the best walls (and CPU times), python /
ours. Before it prints the ratio it checks itself (``self_check``): the port
must stay upright and track the path within 20 % of the firmware's RMS path
error and peak tilt in the same world, or the speed comparison would be
against a loop that does not do the same work; a failed check is exit status 1.
Nothing in ``pytwip/`` or ``hil_sim/`` (nor in ``tests/``) imports this file:
a firmware change can leave the port behind, and then its self-check says so.

The loop: the same simulated world as ``run_sil(..., link="none")`` (the Python
:class:`~hil_sim.plant.Plant` RK4 at the plant rate, the actuators, the
MPU-6050 register model in its pure-Python mode, encoders and UWB from
:func:`hil_sim.world.make_world`) driven by a port to Python of the firmware's
algorithms, tick for tick, with no cffi in the loop:

* IMU decode of the 14-byte burst (``imu.c``) and the stand gyro calibration
  (mean rate over ``CAL_TIME_S`` while held, then attitude and odometry
  restart, ``twip.c`` ``cal_step``);
* the complementary tilt filter with the mount-point acceleration removed and
  the accelerometer gate (``attitude.c``);
* encoder odometry: 16-bit differences, the glitch allowance, the second-order
  wheel-rate tracking loop, the filtered forward acceleration, the pose from
  the exact increments (``odometry.c``);
* the UWB stand calibration of range offsets (``uwb_cal_step``), a
  Gauss-Newton fix when all four anchors have reported anew, the start-up
  confirmation and the fix check (``twip_estimator_uwb_offer_fix``), and the EKF on (x, y, delta)
  with odometry prediction and one scalar range update per new range, NIS gate
  and quarantine (``estimator.c``);
* the trajectory (``trajectory.c``: circle, hexagon) and the 2S-B controller:
  the B outer law with its prefilters and anti-windup, the 2S inner loop with
  the adaptive super-twisting channels and the balance-priority torque
  allocation (``control.c``).

Configuration (gains, rates, anchors) is read once from the firmware's
parameter table (``Firmware().params()``) at set-up, so the port runs the
firmware's numbers; the arithmetic is double precision, not float32, so the
runs are close to, not bit-identical with, the firmware's. Not ported (not
needed to balance and track): the command link, the mode machine beyond hold
-> TRACK, failsafes, the trifolium, manual mode.
"""
from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time
from pathlib import Path
from typing import Dict, Optional

try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

from hil_sim.mpu6050 import Mpu6050Device, wake_and_configure
from hil_sim.plant import Plant
from hil_sim.runner import THETA0_RAD, default_duration_s, run_sil
from hil_sim.world import make_world
from pytwip.firmware import TRAJECTORIES, Firmware

TWO_PI = 2.0 * math.pi
_BE7 = struct.Struct(">7h")
VAR_FLOOR, POS_VAR_MAX, YAW_VAR_MAX = 1.0e-9, 1.0e4, 10.0


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _sgn(x: float) -> float:
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


# ----------------------------------------------------------------- attitude
class Attitude:
    """attitude.c: complementary filter, k = tau / (tau + dt)."""

    def __init__(self, p: Dict[str, float], dt: float) -> None:
        self.dt, self.h, self.g = dt, p["ATT_MOUNT_H"], p["ATT_G"]
        self.k = p["ATT_TAU_S"] / (p["ATT_TAU_S"] + dt)
        self.gate = p["ATT_ACC_GATE"]
        self.bias = (0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        self.theta = self.rate = self.yaw_rate = 0.0
        self.initialised = False

    def _tilt(self, f, theta, a_fwd, rate, thdd):
        c, s = math.cos(theta), math.sin(theta)
        fx = f[0] - a_fwd * c - self.h * thdd
        fz = f[2] - a_fwd * s + self.h * rate * rate
        return math.atan2(-fx, fz), math.sqrt(fx * fx + f[1] * f[1] + fz * fz)

    def update(self, acc, gyro, a_fwd: float) -> None:
        b = self.bias
        gx, gy, gz = gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2]
        rate = gy
        if not self.initialised:
            theta = 0.0
            for _ in range(3):
                theta, _n = self._tilt(acc, theta, a_fwd, rate, 0.0)
        else:
            thdd = (rate - self.rate) / self.dt
            pred = self.theta + 0.5 * (self.rate + rate) * self.dt
            th_acc, norm = self._tilt(acc, pred, a_fwd, rate, thdd)
            if abs(norm / self.g - 1.0) < self.gate:
                theta = pred + (1.0 - self.k) * _wrap(th_acc - pred)
            else:
                theta = pred
        theta = _wrap(theta)
        self.theta, self.rate = theta, rate
        self.yaw_rate = gz * math.cos(theta) - gx * math.sin(theta)
        self.initialised = True


# ----------------------------------------------------------------- odometry
class Odometry:
    """odometry.c: wheel-rate tracking loop per wheel, speeds, pose."""

    def __init__(self, p: Dict[str, float], dt: float) -> None:
        self.dt, self.r, self.D = dt, p["ODO_WHEEL_R"], p["ODO_HALF_TRACK"]
        self.q = TWO_PI / p["ODO_CPR"]
        self.max_counts = p["ODO_MAX_WSPD"] * dt / self.q
        self.sign = (int(p["ODO_SIGN_L"]), int(p["ODO_SIGN_R"]))
        self.acc_tau = p["ODO_ACC_TAU"]
        wn_t = TWO_PI * p["ODO_VEL_BW"] * dt
        z = p["ODO_VEL_ZETA"]
        a = z * wn_t
        c = (math.exp(-a) * math.cos(wn_t * math.sqrt(1.0 - z * z)) if z < 1.0
             else math.exp(-a) * math.cosh(wn_t * math.sqrt(z * z - 1.0)))
        self.alpha = 1.0 - math.exp(-2.0 * a)
        self.beta = 2.0 - self.alpha - 2.0 * c
        self.reset()

    def reset(self) -> None:
        self.latched = False
        self.last = [0, 0]
        self.glitch_run = [0, 0]
        self.loop_err = [0.0, 0.0]
        self.rate_cps = [0.0, 0.0]
        self.theta_prev = self.theta_rate = 0.0
        self.v = self.w = self.dv = 0.0
        self.x = self.y = self.delta = 0.0

    def update(self, cl: int, cr: int, theta: float, theta_rate: float) -> None:
        if not self.latched:
            self.last = [cl, cr]
            self.theta_prev, self.theta_rate = theta, theta_rate
            self.latched = True
            return
        dt, q = self.dt, self.q
        acc = [0, 0]
        th_cps = 0.5 * (self.theta_rate + theta_rate) / q
        for wi, cnt in enumerate((cl, cr)):
            du = (cnt - self.last[wi]) & 0xFFFF
            d = self.sign[wi] * (du - 65536 if du >= 32768 else du)
            allowance = self.max_counts * (self.glitch_run[wi] + 1)
            self.loop_err[wi] += (self.rate_cps[wi] - th_cps) * dt
            if abs(d) > allowance:
                self.glitch_run[wi] += 1
                if self.glitch_run[wi] >= 3:
                    self.last[wi] = cnt
                    self.glitch_run[wi] = 0
                    self.loop_err[wi] = 0.0
                continue
            self.glitch_run[wi] = 0
            self.last[wi] = cnt
            acc[wi] = d
            e = self.loop_err[wi] - d
            resid = -e
            self.loop_err[wi] = e + self.alpha * resid
            self.rate_cps[wi] += (self.beta / dt) * resid
        rl, rr = self.rate_cps[0] * q, self.rate_cps[1] * q
        v = 0.5 * self.r * (rl + rr)
        g = dt / (self.acc_tau + dt)
        self.dv += g * ((v - self.v) / dt - self.dv)
        self.v = v
        self.w = self.r * (rr - rl) / (2.0 * self.D)
        dth = _wrap(theta - self.theta_prev)
        dl, dr = acc[0] * q + dth, acc[1] * q + dth
        ds = 0.5 * self.r * (dl + dr)
        dd = self.r * (dr - dl) / (2.0 * self.D)
        mid = self.delta + 0.5 * dd
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.delta = _wrap(self.delta + dd)
        self.theta_prev, self.theta_rate = theta, theta_rate


# ----------------------------------------------------------------- estimator
class Ekf:
    """estimator.c: (x, y, delta) EKF, odometry prediction, scalar range updates."""

    def __init__(self, p: Dict[str, float], dt: float, anchors) -> None:
        self.dt = dt
        self.q_v, self.q_w, self.q_p = p["EST_Q_V"], p["EST_Q_W"], p["EST_Q_P"]
        self.R = p["EST_UWB_SIG"] ** 2
        self.gate, self.qgate = p["EST_UWB_GATE"], p["EST_QUAR_GATE"]
        self.quar_n, self.reacq_n = int(p["EST_QUAR_N"]), int(p["EST_UWB_REACQ"])
        self.tag_h, self.axle_h = p["EST_TAG_H"], p["MDL_R"]
        self.yaw0_var, self.pos0_var = p["EST_YAW0_SIG"] ** 2, p["EST_POS0_SIG"] ** 2
        self.anchors = anchors
        self.x = self.y = 0.0
        self.delta = _wrap(p["EST_YAW0"])
        self.v = self.w = self.theta = self.theta_rate = 0.0
        self.P = [[POS_VAR_MAX, 0.0, 0.0], [0.0, POS_VAR_MAX, 0.0], [0.0, 0.0, self.yaw0_var]]
        self.pos_valid = False
        self.pos_init = False
        self.reacquire = False
        self.n_consec = 0
        self.init_n, self.init_tol = int(p["EST_INIT_FIXES"]), p["EST_INIT_TOL"]
        self.fix_gate, self.lost_n = p["EST_FIX_GATE"], int(p["EST_FIX_LOST_N"])
        self.n_confirm = self.n_disagree = 0
        self.cand = None                    # an unconfirmed estimate's disagreeing fix (axle)
        self.quar = [0] * len(anchors)
        self.n_accepted = self.n_gated = 0

    def _condition(self) -> None:
        P = self.P
        vmax = (POS_VAR_MAX, POS_VAR_MAX, YAW_VAR_MAX)
        for i in range(3):
            if P[i][i] < VAR_FLOOR:
                P[i][i] = VAR_FLOOR
            if P[i][i] > vmax[i]:
                k = math.sqrt(vmax[i] / P[i][i])
                for j in range(3):
                    P[i][j] *= k
                    P[j][i] *= k
                P[i][i] = vmax[i]
        for i in range(3):
            for j in range(i + 1, 3):
                v = 0.5 * (P[i][j] + P[j][i])
                lim = 0.999 * math.sqrt(P[i][i] * P[j][j])
                v = _clamp(v, -lim, lim)
                P[i][j] = P[j][i] = v

    def predict(self, theta: float, theta_rate: float, v: float, w: float) -> None:
        dt = self.dt
        mid = self.delta + 0.5 * w * dt
        c, s = math.cos(mid), math.sin(mid)
        self.x += v * c * dt
        self.y += v * s * dt
        if self.cand is not None:
            self.cand = (self.cand[0] + v * c * dt, self.cand[1] + v * s * dt)
        self.delta = _wrap(self.delta + w * dt)
        self.v, self.w, self.theta, self.theta_rate = v, w, theta, theta_rate
        P = self.P
        f0, f1 = -v * s * dt, v * c * dt
        A = [[P[0][j] + f0 * P[2][j] for j in range(3)],
             [P[1][j] + f1 * P[2][j] for j in range(3)], list(P[2])]
        for i in range(3):
            P[i][0] = A[i][0] + f0 * A[i][2]
            P[i][1] = A[i][1] + f1 * A[i][2]
            P[i][2] = A[i][2]
        qv, qp = self.q_v * self.q_v * dt, self.q_p * self.q_p * dt
        P[0][0] += qv * c * c + qp
        P[0][1] += qv * c * s
        P[1][0] += qv * c * s
        P[1][1] += qv * s * s + qp
        P[2][2] += self.q_w * self.q_w * dt
        self._condition()

    def _snap(self, ax: float, ay: float) -> None:
        self.x, self.y = ax, ay
        yv = max(self.P[2][2], self.yaw0_var) if self.reacquire else self.P[2][2]
        self.P = [[self.pos0_var, 0.0, 0.0], [0.0, self.pos0_var, 0.0], [0.0, 0.0, max(yv, VAR_FLOOR)]]
        self.pos_init, self.reacquire, self.n_consec = True, False, 0
        self.n_confirm, self.n_disagree, self.cand = 1, 0, None
        if self.n_confirm >= self.init_n:
            self.pos_valid = True

    def offer_fix(self, tx: float, ty: float) -> bool:
        """twip_estimator_uwb_offer_fix: True when the fix snapped the position."""
        arm = self.tag_h * math.sin(self.theta)
        ax = tx - arm * math.cos(self.delta)
        ay = ty - arm * math.sin(self.delta)
        if not self.pos_init or self.reacquire:
            self._snap(ax, ay)
            return True
        e = math.hypot(ax - self.x, ay - self.y)
        if self.n_confirm < self.init_n:
            if e <= self.init_tol:
                self.n_confirm += 1
                self.cand = None
                if self.n_confirm >= self.init_n:
                    self.pos_valid = True
                return False
            if self.cand is not None and math.hypot(ax - self.cand[0], ay - self.cand[1]) <= self.init_tol:
                self._snap(0.5 * (ax + self.cand[0]), 0.5 * (ay + self.cand[1]))
                self.n_confirm = 2
                if self.n_confirm >= self.init_n:
                    self.pos_valid = True
                return True
            self.cand = (ax, ay)
            return False
        if not e <= self.fix_gate:
            self.n_disagree += 1
            if self.lost_n > 0 and self.n_disagree >= self.lost_n:
                self.reacquire, self.n_disagree = True, 0
        else:
            self.n_disagree = 0
        return False

    def range(self, i: int, r: float) -> bool:
        ax, ay, az = self.anchors[i]
        sd, cd = math.sin(self.delta), math.cos(self.delta)
        a = self.tag_h * math.sin(self.theta)
        dx = self.x + a * cd - ax
        dy = self.y + a * sd - ay
        dz = self.axle_h + self.tag_h * math.cos(self.theta) - az
        h = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not (h > 1e-3) or not (math.hypot(dx, dy) > 1e-3 * h):
            return False
        H = (dx / h, dy / h, a * (-dx * sd + dy * cd) / h)
        P = self.P
        PH = [P[k][0] * H[0] + P[k][1] * H[1] + P[k][2] * H[2] for k in range(3)]
        S = H[0] * PH[0] + H[1] * PH[1] + H[2] * PH[2] + self.R
        nu = r - h
        nis = nu * nu / S
        if nis > (self.qgate if self.quar[i] > 0 else self.gate):
            self.quar[i] = self.quar_n
            self.n_gated += 1
            self.n_consec += 1
            if self.n_consec >= self.reacq_n:
                self.reacquire = True
            return False
        K = [PH[k] / S for k in range(3)]
        self.x += K[0] * nu
        self.y += K[1] * nu
        self.delta = _wrap(self.delta + K[2] * nu)
        IKH = [[(1.0 if a_ == b_ else 0.0) - K[a_] * H[b_] for b_ in range(3)] for a_ in range(3)]
        A = [[IKH[a_][0] * P[0][b_] + IKH[a_][1] * P[1][b_] + IKH[a_][2] * P[2][b_]
              for b_ in range(3)] for a_ in range(3)]
        R = self.R
        self.P = [[A[a_][0] * IKH[b_][0] + A[a_][1] * IKH[b_][1] + A[a_][2] * IKH[b_][2]
                   + K[a_] * R * K[b_] for b_ in range(3)] for a_ in range(3)]
        self._condition()
        if self.quar[i] > 0:
            self.quar[i] -= 1
        self.n_consec = 0
        self.n_accepted += 1
        return True


def uwb_fix(ranges, anchors, tag_z: float, x0: float = 0.0, y0: float = 0.0, iters: int = 3):
    """Gauss-Newton least-squares tag position from the ranges (uwb.c's fix),
    the tag height known; None if degenerate."""
    x, y = x0, y0
    for _ in range(iters):
        a11 = a12 = a22 = b1 = b2 = 0.0
        for (ax, ay, az), r in zip(anchors, ranges):
            dx, dy, dz = x - ax, y - ay, tag_z - az
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < 1e-6:
                return None
            jx, jy, res = dx / d, dy / d, r - d
            a11 += jx * jx
            a12 += jx * jy
            a22 += jy * jy
            b1 += jx * res
            b2 += jy * res
        det = a11 * a22 - a12 * a12
        if abs(det) < 1e-9:
            return None
        x += (a22 * b1 - a12 * b2) / det
        y += (a11 * b2 - a12 * b1) / det
    return x, y


# ----------------------------------------------------------------- control
class Trajectory:
    """trajectory.c: circle and hexagon references (t = 0 at release)."""

    def __init__(self, kind: str, p: Dict[str, float]) -> None:
        self.kind = kind
        if kind == "circle":
            self.R, self.V = p["TRAJ_CIRC_R"], p["TRAJ_CIRC_V"]
            self.period = TWO_PI * self.R / self.V
        elif kind == "hexagon":
            self.R, self.V = p["TRAJ_HEX_R"], p["TRAJ_HEX_V"]
            self.period = 6.0 * self.R / self.V
        else:
            raise ValueError(f"pyref has circle and hexagon, not {kind!r}")

    def eval(self, t: float):
        tr = math.fmod(t, self.period)
        if tr >= self.period:
            tr = 0.0
        if self.kind == "circle":
            w = self.V / self.R
            ph = w * tr
            return (self.R * math.cos(ph), self.R * math.sin(ph), _wrap(ph + 0.5 * math.pi),
                    self.V, w, 0.0, 0.0)
        side = self.R / self.V
        k = min(max(int(tr / side), 0), 5)
        ts = max(tr - k * side, 0.0)
        a0 = k * (math.pi / 3.0)
        hd = a0 + 2.0 * math.pi / 3.0
        return (self.R * math.cos(a0) + self.V * ts * math.cos(hd),
                self.R * math.sin(a0) + self.V * ts * math.sin(hd), _wrap(hd), self.V, 0.0,
                0.0, 0.0)


class Sta:
    """One adaptive super-twisting channel (control.c sta_w_term / sta_update)."""

    def __init__(self, p: Dict[str, float], pre: str) -> None:
        g = {k: p[f"{pre}_{k.upper()}"] for k in ("k1_init", "k1_min", "k1_max", "k2", "k4",
                                                   "varpi", "gamma", "mu", "eps", "eta")}
        g["z_max"] = p[f"{pre}_ZMAX"]
        self.g = g
        self.reset()

    def reset(self) -> None:
        self.k1, self.z = self.g["k1_init"], 0.0

    def w(self, s: float) -> float:
        return -self.k1 * math.sqrt(abs(s)) * _sgn(s) - self.g["k2"] * s + self.z

    def update(self, dt, s, b, tau_cmd, tau_applied, sat) -> None:
        g = self.g
        zdot = -2.0 * g["eps"] * self.k1 * _sgn(s) - g["k4"] * s
        if not (sat and (tau_cmd - tau_applied) * (zdot / b) > 0.0):
            self.z = _clamp(self.z + dt * zdot, -g["z_max"], g["z_max"])
        rate = (g["varpi"] * math.sqrt(0.5 * g["gamma"]) * _sgn(abs(s) - g["mu"])
                if self.k1 > g["k1_min"] else g["eta"])
        if sat and rate > 0.0:
            rate = 0.0
        self.k1 = _clamp(self.k1 + dt * rate, g["k1_min"], g["k1_max"])


class Control2SB:
    """control.c twip_control_step_track with INNER 2S, OUTER B."""

    THETA_B_MAX = 1.0       # CTL_THETA_B_MAX

    def __init__(self, p: Dict[str, float], dt: float) -> None:
        self.dt = dt
        m, mw, r, l = p["MDL_M"], p["MDL_MW"], p["MDL_R"], p["MDL_L"]
        jw, jth, jd, D, g = p["MDL_JW"], p["MDL_JTHETA"], p["MDL_JDELTA"], p["MDL_D"], p["MDL_G"]
        self.P = m * l * l + jth
        self.Q = m + 2.0 * mw + 2.0 * jw / (r * r)
        self.alpha = D * D * (2.0 * mw + jw / (r * r)) + jd
        self.ml, self.ml2, self.m2l2 = m * l, m * l * l, (m * l) ** 2
        self.r, self.D, self.g, self.l = r, D, g, l
        self.c1, self.c2, self.c3, self.c4 = p["CTRL_C1"], p["CTRL_C2"], p["CTRL_C3"], p["CTRL_C4"]
        self.l1, self.l2, self.l3, self.l4 = p["CTRL_L1"], p["CTRL_L2"], p["CTRL_L3"], p["CTRL_L4"]
        self.b_wey = p["CTRL_B_WEY"]
        self.tmax = p["CTRL_TAU_MAX"]
        self.vf_hz, self.wf_hz = p["CTRL_VFILT_HZ"], p["CTRL_WFILT_HZ"]
        self.es_max, self.epsi_max = p["CTRL_ES_MAX"], p["CTRL_EPSI_MAX"]
        self.vd_max, self.wd_max = p["CTRL_VD_MAX"], p["CTRL_WD_MAX"]
        self.lean_max = p["CTRL_LEAN_MAX"]
        self.aw = p["CTRL_OUTER_AW"] != 0.0
        self.sta_w, self.sta_v = Sta(p, "STW"), Sta(p, "STV")
        self.reset()

    def reset(self) -> None:
        self.e_s = self.e_psi = 0.0
        self.v_f = self.dv_f = self.w_f = self.dw_f = 0.0
        self.sat_v = self.sat_w = False
        self.first = True
        self.sta_w.reset()
        self.sta_v.reset()

    def terms(self, th, thd, w):
        s, c = math.sin(th), math.cos(th)
        s2 = 2.0 * s * c
        iw = self.alpha + self.ml2 * s * s
        beta = self.P * self.Q - self.m2l2 * c * c
        inv2b = 0.5 / beta
        f1 = -self.ml2 * s2 * thd * w / iw
        f2 = (-self.m2l2 * self.g * s2 - self.m2l2 * self.l * s2 * c * w * w
              + 2.0 * self.P * self.ml * s * thd * thd) * inv2b
        f3 = (-self.m2l2 * s2 * thd * thd + self.Q * self.ml2 * s2 * w * w
              + 2.0 * self.Q * self.ml * self.g * s) * inv2b
        g1 = self.D / (self.r * iw)
        g2 = (self.P + self.ml * self.r * c) / (beta * self.r)
        g3 = -(self.Q * self.r + self.ml * c) / (beta * self.r)
        return f1, f2, f3, g1, g2, g3

    def _prefilter(self, x, dx, u, x0, f_hz):
        if self.first:
            return x0, 0.0
        wf = TWO_PI * f_hz
        dx += self.dt * (wf * wf * (u - x) - 2.0 * wf * dx)
        return x + self.dt * dx, dx

    def step(self, est, ref):
        """est: (x, y, delta, v, w, theta, theta_rate); ref: trajectory tuple ->
        (tau_l, tau_r, v_d, w_d, s1, s2)."""
        x, y, dl, v, w, th, thd = est
        rx, ry, rd, vr, wr, _dvr, _dwr = ref
        cd, sd = math.cos(dl), math.sin(dl)
        dx, dy = rx - x, ry - y
        e_x, e_y = dx * cd + dy * sd, -dx * sd + dy * cd
        e_d = _wrap(rd - dl)
        dt = self.dt
        w_d = _clamp(wr + 2.0 * self.l3 * vr * e_y * math.cos(0.5 * e_d)
                     + self.l4 * math.sin(0.5 * e_d), -self.wd_max, self.wd_max)
        w_old = self.w_f
        self.w_f, self.dw_f = self._prefilter(self.w_f, self.dw_f, w_d, w, self.wf_hz)
        if not self.first and self.aw and self.sat_w and abs(self.w_f - w) > abs(w_old - w):
            self.w_f, self.dw_f = w_old, 0.0
        t = math.tanh(w)
        l1, l2 = self.l1, self.l2
        v_d = _clamp(vr * math.cos(e_d) + l2 * e_x + self.b_wey * w * e_y + l1 * t * w * e_x
                     - l1 * t * (vr * math.sin(e_d) + l2 * e_y) - l1 * (1.0 - t * t) * self.dw_f * e_y,
                     -self.vd_max, self.vd_max)
        v_old = self.v_f
        self.v_f, self.dv_f = self._prefilter(self.v_f, self.dv_f, v_d, v, self.vf_hz)
        if not self.first and self.aw and self.sat_v and abs(self.v_f - v) > abs(v_old - v):
            self.v_f, self.dv_f = v_old, 0.0
        self.first = False
        # inner 2S
        e_w, e_v = self.w_f - w, self.v_f - v
        s1 = self.c1 * self.e_psi + e_w
        us_raw = self.c4 * (self.c2 * self.e_s + e_v)
        us_lim = self.c3 * self.lean_max
        us_clamped = abs(us_raw) > us_lim
        s2 = _clamp(us_raw, -us_lim, us_lim) + self.c3 * th + thd
        f1, f2, f3, g1, g2, g3 = self.terms(th, thd, w)
        if abs(th) > self.THETA_B_MAX:
            _, _, _, _, g2, g3 = self.terms(self.THETA_B_MAX, 0.0, 0.0)
        b1 = -g1
        c4e = 0.0 if us_clamped else self.c4
        b2 = g3 - c4e * g2
        phi1 = self.c1 * e_w + self.dw_f - f1
        phi2 = c4e * (self.c2 * e_v + self.dv_f - f2) + self.c3 * thd + f3
        tw_cmd = (self.sta_w.w(s1) - phi1) / b1
        tv_cmd = (self.sta_v.w(s2) - phi2) / b2
        tmax = self.tmax
        tv = _clamp(tv_cmd, -2.0 * tmax, 2.0 * tmax)
        room = 2.0 * tmax - abs(tv)
        tw = _clamp(tw_cmd, -room, room)
        tl = _clamp(0.5 * (tv - tw), -tmax, tmax)
        tr = _clamp(0.5 * (tv + tw), -tmax, tmax)
        self.sat_v, self.sat_w = tv != tv_cmd, tw != tw_cmd
        self.sta_w.update(dt, s1, b1, tw_cmd, tw, self.sat_w)
        self.sta_v.update(dt, s2, b2, tv_cmd, tv, self.sat_v)
        if not self.sat_v and not us_clamped:
            self.e_s = _clamp(self.e_s + dt * e_v, -self.es_max, self.es_max)
        if not self.sat_w:
            self.e_psi = _clamp(self.e_psi + dt * e_w, -self.epsi_max, self.epsi_max)
        return tl, tr, v_d, w_d, s1, s2


# ----------------------------------------------------------------- the loop
def firmware_config(traj: str) -> Dict[str, float]:
    """The firmware's parameter values for this trajectory (read once, via cffi,
    before the loop), with the SIL rig's stand settings."""
    fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj]})
    x0, y0, d0 = fw.start_pose()
    p = dict(fw.params())
    p.update({"EST_YAW0": d0, "UWB_CAL_X": x0, "UWB_CAL_Y": y0, "UWB_CAL_EN": 1.0})
    return p


def run_pyref(traj: str = "hexagon", duration_s: Optional[float] = None, seed: int = 0,
              profile: str = "realistic", plant_rate_hz: float = 1000.0,
              config: Optional[Dict[str, float]] = None) -> dict:
    """Run the all-Python closed loop; returns the logged paths and the wall time."""
    p = dict(config) if config is not None else firmware_config(traj)
    if duration_s is None:
        duration_s = default_duration_s(traj)
    rate = p["SYS_RATE_HZ"]
    dt = 1.0 / rate
    substeps = max(1, round(plant_rate_hz / rate))
    h = dt / substeps
    anchors = [tuple(p[f"UWB_A{i}_{a}"] for a in "XYZ") for i in range(4)]
    x0, y0, d0 = p["UWB_CAL_X"], p["UWB_CAL_Y"], p["EST_YAW0"]
    world = make_world(profile, seed=seed, tick_hz=rate, h_imu_m=p["ATT_MOUNT_H"],
                       accel_fs_sel=int(p["IMU_ACC_FS"]), gyro_fs_sel=int(p["IMU_GYRO_FS"]),
                       cpr=int(p["ODO_CPR"]), anchors_m=anchors, h_tag_m=p["EST_TAG_H"],
                       tau_max_nm=p["CTRL_TAU_MAX"])
    if world.imu_device is not None:      # the same unit, in its pure-Python mode
        world.imu_device = Mpu6050Device(seed=(int(seed) * 7919 + 3) & 0x7FFFFFFF, ideal=False,
                                         h_imu_m=p["ATT_MOUNT_H"], compiled=False)
        wake_and_configure(world.imu_device, smplrt_div=int(p["IMU_SMPLRT_DIV"]),
                           dlpf_cfg=int(p["IMU_DLPF"]), gyro_fs_sel=int(p["IMU_GYRO_FS"]),
                           accel_fs_sel=int(p["IMU_ACC_FS"]))
    dev = world.imu_device
    acts = world.actuators
    plant = Plant(world.plant_params, {"x": x0, "y": y0, "delta": d0, "theta": THETA0_RAD})
    per_sub = dev is not None or acts.lag_s > 0.0
    if not per_sub:
        plant.substeps = substeps

    g0 = 9.80665
    a_lsb = g0 / (16384.0, 8192.0, 4096.0, 2048.0)[int(p["IMU_ACC_FS"])]
    g_lsb = math.pi / 180.0 / (131.0, 65.5, 32.8, 16.4)[int(p["IMU_GYRO_FS"])]
    att, odo = Attitude(p, dt), Odometry(p, dt)
    ekf = Ekf(p, dt, anchors)
    ctrl = Control2SB(p, dt)
    ref_traj = Trajectory(traj, p)
    n_cal = int(round(p["CAL_TIME_S"] * rate))
    cal_sum = [0.0, 0.0, 0.0]
    cal_n = 0
    ucal_sum, ucal_n, ubias = [0.0] * 4, [0] * 4, [0.0] * 4
    tag_h, r_w = p["EST_TAG_H"], p["MDL_R"]
    n_hold = int(round(max(1.0, p["CAL_TIME_S"] + 0.5) * rate))
    n_run = int(math.floor(duration_s * rate + 1e-9)) + 1
    log = {k: [] for k in ("t_s", "x_m", "y_m", "theta_rad", "ref_x_m", "ref_y_m",
                           "est_x_m", "est_y_m")}
    acc = (0.0, 0.0, 0.0)
    held = (0.0, 0.0, 0.0)
    t_dev0 = dt
    if dev is not None:
        for j in range(substeps):
            world.advance_imu((j + 1) * h, plant.state, held)
    last_r = [math.nan] * 4
    fresh = 0
    fell = False
    t0 = time.perf_counter()
    for k in range(n_hold + n_run):
        released = k >= n_hold
        t_run = (k - n_hold) * dt if released else None
        fr = world.sample(k, plant.state, acc, t_run)
        ax, ay, az, _t, gx, gy, gz = _BE7.unpack(fr.imu_raw)
        a_s = (ax * a_lsb, ay * a_lsb, az * a_lsb)
        g_s = (gx * g_lsb, gy * g_lsb, gz * g_lsb)
        att.update(a_s, g_s, odo.dv)
        if cal_n < n_cal:                 # the stand gyro calibration
            for i in range(3):
                cal_sum[i] += g_s[i]
            cal_n += 1
            if cal_n == n_cal:
                att.bias = tuple(c / n_cal for c in cal_sum)
                att.reset()
                att.update(a_s, g_s, 0.0)
                odo.reset()
        th, thd = att.theta, att.rate
        odo.update(fr.enc_left, fr.enc_right, th, thd)
        mask = fr.uwb_new_mask
        if mask and not released and att.initialised:   # range offsets at the stand
            lean = tag_h * math.sin(th)
            tx, ty, tz = x0 + lean * math.cos(d0), y0 + lean * math.sin(d0), r_w + tag_h * math.cos(th)
            for i in range(4):
                if mask >> i & 1 and math.isfinite(fr.uwb_ranges_m[i]):
                    ax_, ay_, az_ = anchors[i]
                    res = fr.uwb_ranges_m[i] - math.sqrt((tx - ax_) ** 2 + (ty - ay_) ** 2 + (tz - az_) ** 2)
                    if abs(res) <= p["UWB_CAL_GATE"]:
                        ucal_sum[i] += res
                        ucal_n[i] += 1
                        ubias[i] = ucal_sum[i] / ucal_n[i]
        ekf.predict(th, thd, odo.v, att.yaw_rate)
        if mask:
            for i in range(4):
                if mask >> i & 1:
                    last_r[i] = fr.uwb_ranges_m[i] - ubias[i]
            fresh |= mask
            snapped = False
            if fresh == 0xF and all(math.isfinite(r) for r in last_r):
                fresh = 0                       # each range in one fix (uwb.c)
                f = uwb_fix(last_r, anchors, r_w + tag_h * math.cos(th))
                if f is not None:
                    snapped = ekf.offer_fix(*f)
            if not snapped and ekf.pos_init:
                for i in range(4):
                    if mask >> i & 1:
                        ekf.range(i, last_r[i])
        tl = tr = 0.0
        s = plant.state
        if released:
            if k == n_hold:
                ctrl.reset()
            ref = ref_traj.eval(t_run)
            est = (ekf.x, ekf.y, ekf.delta, ekf.v, ekf.w, ekf.theta, ekf.theta_rate)
            tl, tr = ctrl.step(est, ref)[:2]
            log["t_s"].append(t_run)
            log["x_m"].append(s[0])
            log["y_m"].append(s[1])
            log["theta_rad"].append(s[5])
            log["ref_x_m"].append(ref[0])
            log["ref_y_m"].append(ref[1])
            log["est_x_m"].append(ekf.x)
            log["est_y_m"].append(ekf.y)
            acts.command(tl, tr)
            world.apply_instant_faults(plant, t_run)
            if per_sub:
                for j in range(substeps):
                    a_l, a_r = acts.substep(h)
                    plant.step(a_l, a_r, h)
                    acc = plant.accelerations()
                    world.advance_imu(t_dev0 + k * dt + (j + 1) * h, plant.state, acc,
                                      t_run + (j + 1) * h)
            else:
                a_l, a_r = acts.substep(dt)
                plant.step(a_l, a_r, dt)
                acc = plant.accelerations()
            if abs(plant.state[5]) > math.pi / 2:
                fell = True
                break
        elif dev is not None:
            for j in range(substeps):
                world.advance_imu(t_dev0 + k * dt + (j + 1) * h, plant.state, held)
    wall = time.perf_counter() - t0
    sim_s = (k + 1) * dt
    return {"log": log, "wall_s": wall, "simulated_s": sim_s, "fell": fell,
            "realtime_factor": sim_s / max(wall, 1e-9), "n_ticks": k + 1,
            "ekf_ranges_accepted": ekf.n_accepted, "ekf_ranges_gated": ekf.n_gated}


def tracking_errors(result: dict, t_from_s: float = 0.0) -> dict:
    """RMS and max distance between the vehicle and its reference after ``t_from_s``."""
    L = result["log"]
    d = [math.hypot(x - rx, y - ry) for t, x, y, rx, ry in
         zip(L["t_s"], L["x_m"], L["y_m"], L["ref_x_m"], L["ref_y_m"]) if t >= t_from_s]
    if not d:
        return {"rms_m": math.nan, "max_m": math.nan, "n": 0}
    return {"rms_m": math.sqrt(sum(v * v for v in d) / len(d)), "max_m": max(d), "n": len(d)}


# ------------------------------------------------- the benchmark and its self-check
def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def rms_path_error(log, t_from_s: float) -> float:
    """RMS distance of the vehicle from its reference after ``t_from_s`` (a run_sil log)."""
    m = log["t_s"] >= t_from_s
    d = np.hypot(log["x_m"] - log["ref_x_m"], log["y_m"] - log["ref_y_m"])[m]
    return float(np.sqrt(np.nanmean(d ** 2)))


def self_check(ref: dict, ours_log, t_from_s: float = 10.0) -> list:
    """Why the port is not doing the firmware's work (empty: it is): it fell, it
    did not run the whole duration, or its RMS path error after ``t_from_s`` or
    its peak tilt after 2 s differ from the firmware's (``ours_log``, run_sil in
    the same world) by 20 % or more."""
    why = []
    if ref["fell"]:
        why.append("the Python port fell")
        return why
    L = ref["log"]
    if L["t_s"][-1] < ours_log["t_s"][-1] - 0.1:
        why.append(f"ran to t = {L['t_s'][-1]:.1f} s, not {ours_log['t_s'][-1]:.1f} s")
    err = tracking_errors(ref, t_from_s=t_from_s)
    fw_rms = rms_path_error(ours_log, t_from_s)
    if not abs(err["rms_m"] - fw_rms) < 0.2 * fw_rms:
        why.append(f"path error RMS {err['rms_m']:.3f} m vs the firmware's {fw_rms:.3f} m")
    tilt = max(abs(th) for t, th in zip(L["t_s"], L["theta_rad"]) if t >= 2.0)
    fw_tilt = float(np.nanmax(np.abs(ours_log["theta_rad"][ours_log["t_s"] >= 2.0])))
    if not abs(tilt - fw_tilt) < 0.2 * fw_tilt:
        why.append(f"peak tilt {tilt:.3f} rad vs the firmware's {fw_tilt:.3f} rad")
    return why


def python_ref(traj: str, repeat: int) -> dict:
    """The port against run_sil(link="none"), interleaved; ratio of the best walls."""
    cfg = firmware_config(traj)
    py_w, py_c, ours_w, ours_c = [], [], [], []
    ref = ours = None
    for _ in range(repeat):
        ref, w, c = _timed(lambda: run_pyref(traj, config=cfg))
        py_w.append(w / ref["simulated_s"])
        py_c.append(c / ref["simulated_s"])
        ours, w, c = _timed(lambda: run_sil(traj, profile="realistic", link="none"))
        ours_w.append(w / ours.summary["simulated_s"])
        ours_c.append(c / ours.summary["simulated_s"])
    err = tracking_errors(ref, t_from_s=10.0)
    return {"traj": traj, "ratio": min(py_w) / min(ours_w), "ratio_cpu": min(py_c) / min(ours_c),
            "python_rtf": 1.0 / min(py_w), "ours_rtf": 1.0 / min(ours_w),
            "python_fell": ref["fell"], "python_rms_path_error_m": err["rms_m"],
            "ours_rms_path_error_m": rms_path_error(ours.log, 10.0),
            "self_check_failures": self_check(ref, ours.log), "repeat": repeat}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--traj", default="hexagon", choices=("hexagon", "circle"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if not 1 <= a.repeat <= 100:
        ap.error("--repeat must be 1..100")
    p = python_ref(a.traj, a.repeat)
    if a.json:
        print(json.dumps(p, indent=2))
    else:
        print(f"pure-Python port (benchmark, tools/bench/pyref_loop.py), {p['traj']}, best of "
              f"{p['repeat']}: {p['python_rtf']:.1f}x real time vs ours {p['ours_rtf']:.1f}x "
              f"(run_sil, link none) -> ratio {p['ratio']:.1f} (CPU time {p['ratio_cpu']:.1f}); "
              f"path error RMS after 10 s {p['python_rms_path_error_m']:.3f} m "
              f"(ours {p['ours_rms_path_error_m']:.3f} m)")
    for why in p["self_check_failures"]:
        print(f"self-check FAILED: {why} (the port no longer does the firmware's work; "
              f"the ratio is not meaningful)", file=sys.stderr)
    return 1 if p["self_check_failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
