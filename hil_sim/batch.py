"""The batch runner: N vehicles stepped together (issue 8, "Batch and Monte Carlo").

One tick of the whole batch is

  1. the sensor models, vectorised over vehicles (the IMU's and encoders'
     values in one C pass, twip_sim_sense; UWB with numpy), sample the N
     plant states in the board's raw formats (MPU-6050 burst as big-endian
     int16, 16-bit encoder counters, UWB ranges with "new" masks) straight
     into a numpy structured array laid out exactly as ``twip_inputs_t[N]``
     (offsets checked against cffi's ``ffi.offsetof`` at import);
  2. **one** C call, ``twip_step_batch(fws, in, out, N)``, steps the N
     firmware instances (a ``twip_fw_t[N]`` array) and writes
     ``twip_outputs_t[N]``, again a numpy structured array;
  3. the actuators (numpy) and the plant (docs/model.md §1.3, simcore.c's
     equations: one C call for all vehicles) advance every vehicle. By default
     one RK4 step per 200 Hz tick with the motor lag solved exactly at the
     stage times (``plant_lag="exact"``); ``**RUN_SIL_PLANT`` is run_sil's
     plant (RK4 at 1 kHz, the lag stepped per substep and held), the same
     operations as :class:`hil_sim.plant.Plant`.

No per-tick, per-vehicle Python object exists: the firmware's estimate and
reference are read through strided numpy views into the ``twip_fw_t`` array.

Start-up follows ``run_sil(..., link="none")``: the firmware instances are
configured through the parameter table (trajectory, controller, the stand's
position for the UWB range-offset calibration, the study's overrides, the
start heading), booted on an ideal MPU-6050 register model when
``IMU_BOOT_REQ`` = 1 (the firmware's own I2C start-up and gyro calibration),
held still at ``theta0`` for ``hold_s`` (at least CAL_TIME_S + 0.5 s), then
armed and switched to TRACK through the C API; that tick is t = 0. There is
no command link in batch mode (``link="none"`` semantics: no telemetry is
consumed, no ground station, no link faults).

Profiles:

``paper``  exactly the sensors of run_sil's paper world (ideal MPU-6050:
           noise-free, no DLPF, quantised to the LSB; exact encoders; UWB on
           all anchors every 100 ms); torques as commanded (clamped to
           CTRL_TAU_MAX). A batch of one reproduces ``run_sil(profile="paper",
           link="none")`` (tests/sim/test_batch.py).
``realistic``  a vectorised subset of run_sil's realistic world (the
           statistics, not the random streams, of hil_sim.world): UWB white
           noise, per-anchor bias U(-b, b), signal-level bias, NLOS bursts
           (two-state Markov chain), gross outliers, dropouts, staggered
           anchors; IMU per-unit gyro ZRO / accel offset / scale errors, white
           noise at the DLPF bandwidth's sigma and a first-order DLPF lag at the
           tick rate (not the register model's delay line); actuators with the
           torque limit, ``act.delay_ticks`` of delay and the first-order lag.

Per vehicle (arrays of length N or scalars): plant parameters (``m``, ``l``,
... of :class:`PlantParams`), sensor parameters (``uwb.*``, ``act.*``,
``imu.*``), floor bumps (``bump.rate_hz``: Poisson rate of horizontal
impulses at the CoM, ``bump.impulse_ns``: their standard deviation),
faults (``fault.uwb_dropout_t_s`` / ``fault.uwb_dropout_s``: a UWB outage;
``fault.nlos_t_s`` / ``fault.nlos_s`` / ``fault.nlos_bias_m`` /
``fault.nlos_anchor``: a positive bias on one anchor), firmware parameters
(any entry of the parameter table, range-checked by the firmware) and a
seed. Every random number of vehicle k comes from its own generator
(``numpy.random.default_rng(seed_k)``), drawn in blocks, so vehicle k of a
batch equals a batch of one with the same seed and parameters.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Dict, Mapping, Optional, Sequence

import numpy as np

from pytwip.firmware import MODES, TRAJECTORIES, Firmware, boot_imu, ffi, lib, parse_ctrl, run_duration_s
from pytwip.metrics import DEFAULT_DIVERGE_POS_ERR_M, summarize, wrap_pi

from .mpu6050 import DLPF_TABLE, Mpu6050Device
from .plant import PlantParams
from .runner import CAL_MARGIN_S, HOLD_S, PLANT_RATE_HZ, THETA0_RAD
from .sensors import (ACCEL_LSB_PER_G, G0_MPS2, GYRO_LSB_PER_DPS, MPU6050_TEMP_LSB_PER_C,
                      MPU6050_TEMP_OFFSET_C, to_int16)
from .world import UwbConfig

PROFILES = ("paper", "realistic")
#: the batch default plant step: one RK4 step per 200 Hz tick with the motor lag
#: solved exactly at the stage times (plant_lag="exact"; the accuracy study is in
#: docs/performance.md, "Plant integrator of the batch"). run_sil's plant is
#: RUN_SIL_PLANT: RK4 at 1 kHz, the lag stepped once per substep and held.
BATCH_PLANT_RATE_HZ = 200.0
PLANT_LAGS = ("exact", "step")
RUN_SIL_PLANT = {"plant_rate_hz": PLANT_RATE_HZ, "plant_lag": "step"}
N_ANCHORS = int(lib.TWIP_UWB_NUM_ANCHORS)
TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------- C structs as numpy dtypes
def _struct_dtype(ctype: str, fields: Sequence[tuple]) -> np.dtype:
    """A numpy structured dtype with the exact layout of a C struct (offsets
    and item size from cffi; each field's byte size checked too)."""
    ctypes = dict(ffi.typeof(ctype).fields)
    names, formats, offsets = [], [], []
    for name, fmt in fields:
        if np.dtype(fmt).itemsize != ffi.sizeof(ctypes[name].type):
            raise RuntimeError(f"{ctype}.{name}: numpy {fmt} does not match the C field's size")
        names.append(name)
        formats.append(fmt)
        offsets.append(ffi.offsetof(ctype, name))
    if sorted(names) != sorted(ctypes):
        raise RuntimeError(f"{ctype}: the numpy dtype does not cover every C field")
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": ffi.sizeof(ctype)})


#: twip_inputs_t; imu_burst is viewed as the seven big-endian int16 registers
INPUTS_DTYPE = _struct_dtype("twip_inputs_t", (
    ("tick", "<u4"), ("imu_ok", "u1"), ("imu_burst", (">i2", (7,))), ("enc_left", "<u2"),
    ("enc_right", "<u2"), ("uwb_new_mask", "u1"), ("uwb_range_m", ("<f4", (N_ANCHORS,)))))
OUTPUTS_DTYPE = _struct_dtype("twip_outputs_t", (
    ("tau_left_nm", "<f4"), ("tau_right_nm", "<f4"), ("mode", "u1"), ("flags", "<u4"),
    ("status", "<i4")))


class BatchError(ValueError):
    """A batch could not be set up (bad parameter, firmware refused a value)."""


# ----------------------------------------------------------------- per-vehicle parameters
PLANT_NAMES = PlantParams.field_names()
#: sensor / disturbance / fault parameters of the batch world, with defaults
SENSOR_DEFAULTS = {
    "uwb.sigma_m": UwbConfig.sigma_m, "uwb.bias_max_m": UwbConfig.bias_max_m,
    "uwb.sig_bias_m": UwbConfig.sig_bias_m, "uwb.nlos_p": UwbConfig.nlos_p,
    "uwb.nlos_len": UwbConfig.nlos_len, "uwb.nlos_mean_m": UwbConfig.nlos_mean_m,
    "uwb.outlier_p": UwbConfig.outlier_p, "uwb.outlier_m": UwbConfig.outlier_m,
    "uwb.dropout_p": UwbConfig.dropout_p,
    "act.tau_max_nm": 0.0, "act.lag_s": 0.010, "act.delay_ticks": 1.0,
    "imu.gyro_noise_dps_rthz": 0.005, "imu.accel_noise_ug_rthz": 400.0,
    "imu.gyro_bias_sigma_dps": 2.0, "imu.accel_offset_sigma_mg": 20.0, "imu.scale_sigma": 0.01,
    "bump.rate_hz": 0.0, "bump.impulse_ns": 0.0,
    "fault.uwb_dropout_t_s": 0.0, "fault.uwb_dropout_s": 0.0,
    "fault.nlos_t_s": 0.0, "fault.nlos_s": 0.0, "fault.nlos_bias_m": 0.0, "fault.nlos_anchor": 0.0,
}
#: names the paper profile accepts (its sensors are exact; disturbances and faults still apply)
PAPER_OK = tuple(k for k in SENSOR_DEFAULTS if k.startswith(("bump.", "fault.", "act.tau_max")))
ALIASES = {"uwb.sigma": "uwb.sigma_m", "act.tau_max": "act.tau_max_nm", "act.lag": "act.lag_s",
           "act.delay": "act.delay_ticks"}


def sensor_names() -> list:
    return sorted(SENSOR_DEFAULTS)


def _vec(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise BatchError(f"{name}: expected a scalar or {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise BatchError(f"{name}: values must be finite")
    return a


def check_sensor(name: str, a: np.ndarray) -> None:
    """Refuse values of sensor parameter ``name`` (canonical, see ALIASES) out of
    its range (BatchError); pytwip sweep checks a study's draws with it."""
    nonneg = not name.startswith("fault.nlos_anchor")
    if nonneg and np.any(a < 0):
        raise BatchError(f"sensor parameter {name} must be >= 0")
    if name == "act.tau_max_nm" and np.any(a <= 0):
        # 0 stands for the firmware's CTRL_TAU_MAX only when the name is left out
        raise BatchError("sensor parameter act.tau_max_nm must be > 0 (leave it out for the "
                         "firmware's CTRL_TAU_MAX)")
    if name in ("uwb.nlos_p", "uwb.outlier_p", "uwb.dropout_p") and np.any(a > 1):
        raise BatchError(f"sensor parameter {name} must be a probability in [0, 1]")
    if name == "uwb.nlos_len" and np.any(a < 1):
        raise BatchError("uwb.nlos_len must be >= 1 (ranges)")
    if name == "act.delay_ticks" and (np.any(a != np.round(a)) or np.any(a > 100)):
        raise BatchError("act.delay_ticks must be an integer 0..100")
    if name == "fault.nlos_anchor" and (np.any(a != np.round(a)) or np.any(a < 0)
                                        or np.any(a >= N_ANCHORS)):
        raise BatchError(f"fault.nlos_anchor must be an anchor index 0..{N_ANCHORS - 1}")


@dataclasses.dataclass
class BatchResult:
    """What a batch returns: per-vehicle metrics (arrays of length N), the
    decimated logs (``log[name]`` of shape (N, n_samples)) and timing."""

    metrics: Dict[str, np.ndarray]
    log: Dict[str, np.ndarray]
    n: int
    seeds: np.ndarray
    simulated_s: float            #: per vehicle, hold included
    run_s: float                  #: per vehicle, from release
    wall_s: float
    timing: Dict[str, float]      #: CPU seconds of this process per part (firmware, plant, ...)
    profile: str
    traj: str
    ctrl: str
    cpu_s: float = 0.0            #: CPU seconds of this process for the whole batch

    @property
    def rtf(self) -> float:
        """Aggregate real-time factor: simulated vehicle-seconds per wall second."""
        return self.n * self.simulated_s / max(self.wall_s, 1e-12)

    @property
    def rtf_cpu(self) -> float:
        """Simulated vehicle-seconds per CPU second of this process (one core)."""
        return self.n * self.simulated_s / max(self.cpu_s, 1e-12)


# ----------------------------------------------------------------- the plant, vectorised
class BatchPlant:
    """:class:`hil_sim.plant.Plant` over N vehicles: state (9, N), RK4 with the
    torques held, the same operations in the same order as the scalar plant."""

    def __init__(self, params: Mapping[str, np.ndarray], state0: np.ndarray) -> None:
        p = {k: np.asarray(params[k], dtype=float) for k in PLANT_NAMES}
        self.m, self.l, self.r, self.D, self.g = p["m"], p["l"], p["r"], p["D"], p["g"]
        self.P = self.m * self.l ** 2 + p["J_theta"]
        self.Q = self.m + 2.0 * p["M_w"] + 2.0 * p["J_w"] / self.r ** 2
        self.alpha = self.D ** 2 * (2.0 * p["M_w"] + p["J_w"] / self.r ** 2) + p["J_delta"]
        self.PQ = self.P * self.Q
        self.ml = self.m * self.l
        self.ml2 = self.m * self.l * self.l
        self.m2l2 = (self.m * self.l) ** 2
        # constant factors of _acc, folded once (same values as the scalar's products)
        self._m2l2g = self.m2l2 * self.g
        self._m2l2l = self.m2l2 * self.l
        self._2Pml = 2.0 * self.P * self.ml
        self._Qml2 = self.Q * self.ml2
        self._2Qmlg = 2.0 * self.Q * self.ml * self.g
        self._Dr = self.D
        self._ir = 1.0 / self.r
        self.state = np.array(state0, dtype=float)
        if self.state.ndim != 2 or self.state.shape[0] != 9:
            raise ValueError("state0 must have shape (9, N)")

    def acc(self, w, th, thd, tv, tw):
        ml2 = self.ml2
        s = np.sin(th)
        c = np.cos(th)
        s2 = 2.0 * s * c
        iw = self.alpha + ml2 * s * s
        beta = self.PQ - self.m2l2 * c * c
        r = self.r
        w2 = w * w
        thd2 = thd * thd
        inv2b = 0.5 / beta
        w_dot = (-ml2 * s2 * thd * w + self.D * tw / r) / iw
        v_dot = ((-self.m2l2 * self.g * s2 - self.m2l2 * self.l * s2 * c * w2
                  + 2.0 * self.P * self.ml * s * thd2) * inv2b
                 + (self.P + self.ml * r * c) * tv / (beta * r))
        th_dd = ((-self.m2l2 * s2 * thd2 + self.Q * ml2 * s2 * w2
                  + 2.0 * self.Q * self.ml * self.g * s) * inv2b
                 - (self.Q * r + self.ml * c) * tv / (beta * r))
        return v_dot, w_dot, th_dd

    def accelerations(self, tau_l, tau_r):
        s = self.state
        return self.acc(s[4], s[5], s[6], tau_l + tau_r, tau_r - tau_l)

    def rk4(self, tau_l, tau_r, dt: float) -> None:
        tv = tau_l + tau_r
        tw = tau_r - tau_l
        acc = self.acc
        x, y, dl, v, w, th, thd, pl, pr = self.state
        h2 = 0.5 * dt
        a1v, a1w, a1t = acc(w, th, thd, tv, tw)
        k1x = v * np.cos(dl)
        k1y = v * np.sin(dl)
        dl2 = dl + h2 * w; v2 = v + h2 * a1v; w2 = w + h2 * a1w
        th2 = th + h2 * thd; thd2 = thd + h2 * a1t
        a2v, a2w, a2t = acc(w2, th2, thd2, tv, tw)
        k2x = v2 * np.cos(dl2)
        k2y = v2 * np.sin(dl2)
        dl3 = dl + h2 * w2; v3 = v + h2 * a2v; w3 = w + h2 * a2w
        th3 = th + h2 * thd2; thd3 = thd + h2 * a2t
        a3v, a3w, a3t = acc(w3, th3, thd3, tv, tw)
        k3x = v3 * np.cos(dl3)
        k3y = v3 * np.sin(dl3)
        dl4 = dl + dt * w3; v4 = v + dt * a3v; w4 = w + dt * a3w
        th4 = th + dt * thd3; thd4 = thd + dt * a3t
        a4v, a4w, a4t = acc(w4, th4, thd4, tv, tw)
        k4x = v4 * np.cos(dl4)
        k4y = v4 * np.sin(dl4)
        h6 = dt / 6.0
        sv = v + 2.0 * (v2 + v3) + v4
        sw = w + 2.0 * (w2 + w3) + w4
        D, ir = self.D, self._ir
        new = self.state
        new[0] = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
        new[1] = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y)
        new[2] = dl + h6 * sw
        new[3] = v + h6 * (a1v + 2.0 * (a2v + a3v) + a4v)
        new[4] = w + h6 * (a1w + 2.0 * (a2w + a3w) + a4w)
        new[5] = th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4)
        new[6] = thd + h6 * (a1t + 2.0 * (a2t + a3t) + a4t)
        new[7] = pl + h6 * (sv - D * sw) * ir
        new[8] = pr + h6 * (sv + D * sw) * ir

    def push(self, impulse_ns: np.ndarray) -> None:
        """A horizontal impulse at the CoM per vehicle (hil_sim.world.push_velocity_jump)."""
        th = self.state[5]
        c = np.cos(th)
        m12 = self.m * self.l * c
        det = self.Q * self.P - m12 * m12
        b1, b2 = impulse_ns, impulse_ns * self.l * c
        self.state[3] += (self.P * b1 - m12 * b2) / det
        self.state[6] += (-m12 * b1 + self.Q * b2) / det


def plant_consts(p: BatchPlant) -> np.ndarray:
    """The (TWIP_SIM_NCONST, N) constants array of the C kernel (twip_sim.h)."""
    rows = (p.m, p.l, p.r, p.D, p.g, p.P, p.Q, p.alpha, p.PQ, p.ml, p.ml2, p.m2l2)
    if len(rows) != lib.TWIP_SIM_NCONST:
        raise RuntimeError("twip_sim.h and hil_sim.batch disagree on the constants")
    return np.ascontiguousarray(np.stack(rows), dtype=np.float64)


def plant_step_c(p: BatchPlant, tau_l, tau_r, h: float, substeps: int = 1) -> np.ndarray:
    """One call of the C kernel on a BatchPlant's state (no actuator lag);
    returns the accelerations (3, N). For tests and benchmarks."""
    n = p.state.shape[1]
    if not p.state.flags.c_contiguous:
        raise ValueError("state must be C-contiguous")
    cmd = np.ascontiguousarray(np.stack([np.broadcast_to(tau_l, n), np.broadcast_to(tau_r, n)]),
                               dtype=np.float64)
    y = cmd.copy()
    a = np.ones(n)
    acc = np.zeros((3, n))
    consts = plant_consts(p)
    dp = lambda arr: ffi.cast("double *", ffi.from_buffer(arr))  # noqa: E731
    lib.twip_sim_plant_step(dp(p.state), dp(cmd), dp(y), dp(a), dp(consts), n, float(h),
                            int(substeps), dp(acc))
    return acc


def replay_open_loop(log, veh, i0, n_ticks: int, plant_rate_hz: float, plant_lag: str,
                     lag_s: float, dt: float = 0.005) -> np.ndarray:
    """Replay windows of a ``run_batch(log_state=True, log_every=1)`` log open loop
    with another integrator (the accuracy study, tools/bench/batch_plant_step.py):
    window w starts from vehicle veh[w]'s logged state and motor torques at log
    index i0[w] and follows its logged commands for n_ticks ticks of dt, with
    the nominal plant and a motor lag of lag_s. Returns (x, y, delta, theta)
    at every tick, shape (n_ticks + 1, 4, windows)."""
    veh = np.asarray(veh)
    i0 = np.asarray(i0)
    w = veh.size
    st = np.stack([log[c][veh, i0] for c in ("x_m", "y_m", "delta_raw_rad", "v_mps", "w_radps",
                                             "theta_rad", "theta_rate_radps", "phi_l_rad",
                                             "phi_r_rad")])
    bp = BatchPlant({k: np.full(w, v) for k, v in PlantParams().as_dict().items()},
                    np.ascontiguousarray(st))
    consts = plant_consts(bp)
    y = np.ascontiguousarray(np.stack([log["y_l_nm"][veh, i0], log["y_r_nm"][veh, i0]]))
    sub = max(1, round(plant_rate_hz * dt))
    h = dt / sub
    a = np.full(w, 1.0 - np.exp(-h / lag_s) if lag_s > 0 else 1.0)
    eh = np.full(w, np.exp(-0.5 * h / lag_s) if lag_s > 0 else 0.0)
    ef = np.full(w, np.exp(-h / lag_s) if lag_s > 0 else 0.0)
    acc = np.zeros((3, w))
    cmd = np.zeros((2, w))
    dp = lambda arr: ffi.cast("double *", ffi.from_buffer(arr))  # noqa: E731
    out = np.zeros((n_ticks + 1, 4, w))
    out[0] = bp.state[[0, 1, 2, 5]]
    for k in range(n_ticks):
        cmd[0] = log["cmd_l_nm"][veh, i0 + k]
        cmd[1] = log["cmd_r_nm"][veh, i0 + k]
        if plant_lag == "exact":
            lib.twip_sim_plant_step_exact(dp(bp.state), dp(cmd), dp(y), dp(eh), dp(ef),
                                          dp(consts), w, h, sub, dp(acc))
        else:
            lib.twip_sim_plant_step(dp(bp.state), dp(cmd), dp(y), dp(a), dp(consts), w, h, sub,
                                    dp(acc))
        out[k + 1] = bp.state[[0, 1, 2, 5]]
    return out


# ----------------------------------------------------------------- sensors, vectorised
def specific_force(state, acc, h_m, g):
    """hil_sim.sensors.specific_force_body over vehicles: (fx, fy, fz)."""
    v, w, th, thd = state[3], state[4], state[5], state[6]
    vd, wd, thdd = acc
    s, c = np.sin(th), np.cos(th)
    return (c * vd + h_m * (thdd - w * w * s * c) - g * s,
            v * w + h_m * (wd * s + 2.0 * w * c * thd),
            s * vd - h_m * (w * w * s * s + thd * thd) + g * c)


# ----------------------------------------------------------------- the runner
def _fw_view(fws, n: int, ctype_field: str, sub: str) -> np.ndarray:
    """A live float32 numpy view of fws[i].<field>.<sub> over i (strided)."""
    size = ffi.sizeof("twip_fw_t")
    off = ffi.offsetof("twip_fw_t", ctype_field, sub)
    if off % 4 or size % 4:
        raise RuntimeError("unaligned firmware field")
    flat = np.frombuffer(ffi.buffer(fws), dtype=np.float32)
    return flat.reshape(n, size // 4)[:, off // 4]


def run_batch(traj: str = "circle", ctrl: str = "2S-B", n: Optional[int] = None,
              duration_s: Optional[float] = None, profile: str = "paper",
              seeds=None, plant: Optional[Mapping[str, object]] = None,
              sensor: Optional[Mapping[str, object]] = None,
              params: Optional[Mapping[str, object]] = None,
              hold_s: float = HOLD_S, theta0_rad: float = THETA0_RAD,
              plant_rate_hz: float = BATCH_PLANT_RATE_HZ, log_every: int = 4,
              noise_block: int = 1000, plant_engine: str = "c", progress=None,
              plant_lag: str = "exact", log_state: bool = False) -> BatchResult:
    """Run N closed-loop vehicles together; returns per-vehicle metrics.

    ``seeds``: N ints (default 0..N-1); ``n`` defaults to len(seeds). ``plant``
    / ``sensor`` / ``params``: name -> scalar or N values (plant parameters of
    :class:`PlantParams`; :data:`SENSOR_DEFAULTS` names; firmware parameter
    table names, written through the firmware's range-checked table: an
    out-of-range value raises :class:`BatchError` before anything runs).
    ``log_every``: log decimation in ticks (metrics are computed from the
    decimated log). ``plant_engine``: ``"c"`` (default; the C kernel
    ``twip_sim_plant_step`` of hil_sim/csrc, one call per tick for all
    vehicles and substeps) or ``"numpy"`` (:class:`BatchPlant`, the same
    equations vectorised with numpy: the reference, ~5x slower at N = 500).
    Both reproduce :class:`hil_sim.plant.Plant` (tests/sim/test_batch.py).
    ``plant_rate_hz`` (default :data:`BATCH_PLANT_RATE_HZ`, one RK4 step per
    tick) and ``plant_lag``: ``"exact"`` (default; the first-order motor lag
    solved analytically at the RK4 stage times, C engine only) or ``"step"``
    (run_sil's: y += a (cmd - y) once per substep, held over it).
    ``**RUN_SIL_PLANT`` (1 kHz, "step") is run_sil's plant; without motor lag
    (the paper profile) both lags are the same arithmetic.
    ``log_state``: also log the rest of the plant state (``v_mps``, ``w_radps``,
    ``theta_rate_radps``, ``phi_l_rad``, ``phi_r_rad``, unwrapped ``delta_raw_rad``),
    the motor torques at the tick's start (``y_l_nm``, ``y_r_nm``) and the
    command the actuators follow over the tick (``cmd_l_nm``, ``cmd_r_nm``,
    after limit and delay; NaN before release): enough to replay the plant
    open loop (tools/bench/batch_plant_step.py).
    ``progress``: optional callable(fraction), called every 200 ticks.
    """
    if plant_engine not in ("c", "numpy"):
        raise BatchError(f"unknown plant_engine {plant_engine!r}; choose 'c' or 'numpy'")
    if plant_lag not in PLANT_LAGS:
        raise BatchError(f"unknown plant_lag {plant_lag!r}; choose from {list(PLANT_LAGS)}")
    t_wall0 = time.perf_counter()
    t_cpu0 = time.process_time()
    if traj not in TRAJECTORIES:
        raise BatchError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")
    if profile not in PROFILES:
        raise BatchError(f"unknown profile {profile!r}; choose from {list(PROFILES)}")
    try:
        inner, outer = parse_ctrl(ctrl)
    except ValueError as e:
        raise BatchError(str(e)) from None
    if seeds is None:
        if n is None:
            raise BatchError("give n or seeds")
        seeds = np.arange(n)
    seeds = np.asarray(seeds, dtype=np.int64).ravel()
    if n is None:
        n = int(seeds.size)
    if n < 1 or seeds.size != n:
        raise BatchError(f"need n >= 1 and one seed per vehicle (n={n}, {seeds.size} seeds)")
    if np.any(seeds < 0):
        raise BatchError("seeds must be >= 0")
    if duration_s is not None and not (duration_s > 0 and math.isfinite(duration_s)):
        raise BatchError("duration must be positive")
    if isinstance(log_every, bool) or not isinstance(log_every, int) or log_every < 1:
        raise BatchError("log_every must be a positive int")
    if not (isinstance(plant_rate_hz, (int, float)) and math.isfinite(plant_rate_hz)
            and plant_rate_hz > 0):
        raise BatchError(f"plant_rate_hz must be a positive number, got {plant_rate_hz!r}")

    # ---- plant parameters per vehicle
    base_pp = PlantParams().as_dict()
    pvals = {}
    for k, v in (plant or {}).items():
        if k not in PLANT_NAMES:
            raise BatchError(f"unknown plant parameter {k!r}; valid names: {', '.join(PLANT_NAMES)}")
        a = _vec(f"plant {k}", v, n)
        if np.any(a <= 0):
            raise BatchError(f"plant parameter {k!r} must be positive")
        pvals[k] = a
    pp = {k: pvals.get(k, np.full(n, base_pp[k])) for k in PLANT_NAMES}

    # ---- sensors per vehicle
    sv = {}
    for k, v in (sensor or {}).items():
        name = ALIASES.get(k.strip().lower(), k.strip().lower())
        if name not in SENSOR_DEFAULTS:
            raise BatchError(f"unknown sensor parameter {k!r}; valid names: {', '.join(sensor_names())}")
        if profile == "paper" and name not in PAPER_OK:
            raise BatchError(f"sensor parameter {k!r} needs profile realistic (the paper "
                             f"profile's sensors are exact; it accepts {', '.join(PAPER_OK)})")
        a = _vec(f"sensor {k}", v, n)
        check_sensor(name, a)
        sv[name] = a
    S = {k: sv.get(k, np.full(n, float(d))) for k, d in SENSOR_DEFAULTS.items()}

    # ---- the firmware instances, configured through the parameter table
    overrides = {}
    for k, v in (params or {}).items():
        overrides[k.upper()] = _vec(f"parameter {k}", v, n)
    base = {"TRAJ_TYPE": float(TRAJECTORIES[traj]), "CTRL_INNER": float(inner),
            "CTRL_OUTER": float(outer)}
    try:
        rig = Firmware(base)
    except Exception as e:
        raise BatchError(f"controller {ctrl} / trajectory {traj}: {e}") from None
    fws = ffi.new("twip_fw_t[]", n)
    cfg = ffi.new("twip_cfg_t *")
    lib.twip_cfg_defaults(cfg)
    idx_cache: Dict[str, int] = {}

    def pidx(name):
        if name not in idx_cache:
            i = lib.twip_param_index(name.encode())
            if i < 0:
                raise BatchError(f"unknown firmware parameter {name!r}")
            idx_cache[name] = i
        return idx_cache[name]

    def write(fw, name, value, veh):
        st = lib.twip_param_write(fw, pidx(name), float(value))
        if st != lib.TWIP_OK:
            msg = ffi.string(lib.twip_status_str(st)).decode()
            raise BatchError(f"vehicle {veh}: firmware refused {name}={value:g}: {msg} (status {st})")

    x0, y0, d0 = rig.start_pose()
    stand = {"UWB_CAL_X": x0, "UWB_CAL_Y": y0, "UWB_CAL_EN": 1.0}
    fw_ptrs = [ffi.addressof(fws, i) for i in range(n)]
    for i, fw in enumerate(fw_ptrs):
        st = lib.twip_init(fw, cfg)
        if st != lib.TWIP_OK:
            raise BatchError(f"twip_init failed (status {st})")
        for name, value in base.items():
            write(fw, name, value, i)
        for name, value in stand.items():
            write(fw, name, value, i)
        for name, arr in overrides.items():
            write(fw, name, arr[i], i)
        write(fw, "EST_YAW0", d0, i)
    if duration_s is None:   # the firmware's default for each vehicle's trajectory (run_sil's)
        lengths = {run_duration_s(fw) for fw in fw_ptrs}
        if len(lengths) > 1:
            raise BatchError("the vehicles' default run lengths differ (their trajectory "
                             "parameters differ): give duration_s")
        duration_s = lengths.pop()

    def fwparam(name, i=0):
        v = ffi.new("float *")
        lib.twip_param_read(fw_ptrs[i], pidx(name), v)
        return float(v[0])

    rate_hz = fwparam("SYS_RATE_HZ")
    if any(fwparam("SYS_RATE_HZ", i) != rate_hz for i in range(n)):
        raise BatchError("SYS_RATE_HZ must be the same for every vehicle of a batch")
    dt = 1.0 / rate_hz
    substeps = max(1, round(plant_rate_hz / rate_hz))
    h_sub = dt / substeps
    # the world is built to each firmware's configuration
    per_fw = lambda name: np.array([fwparam(name, i) for i in range(n)])  # noqa: E731
    h_imu = per_fw("ATT_MOUNT_H")
    h_tag = per_fw("EST_TAG_H")
    cpr = per_fw("ODO_CPR")
    acc_fs = per_fw("IMU_ACC_FS").astype(int)
    gyr_fs = per_fw("IMU_GYRO_FS").astype(int)
    dlpf = per_fw("IMU_DLPF").astype(int)
    tau_fw = per_fw("CTRL_TAU_MAX")
    tau_lim = np.where(S["act.tau_max_nm"] > 0, S["act.tau_max_nm"], tau_fw)
    anchors = np.array([[fwparam(f"UWB_A{j}_{a}") for a in "XYZ"] for j in range(N_ANCHORS)])
    a_k = np.array(ACCEL_LSB_PER_G)[acc_fs] / G0_MPS2
    g_k = np.array(GYRO_LSB_PER_DPS)[gyr_fs] * (180.0 / math.pi)
    temp_raw = to_int16((25.0 - MPU6050_TEMP_OFFSET_C) * MPU6050_TEMP_LSB_PER_C)
    cal_time = max(fwparam("CAL_TIME_S", i) for i in range(n))
    hold_s = max(hold_s, cal_time + CAL_MARGIN_S)

    # the firmware's own IMU start-up, on an ideal register model (once per vehicle)
    if any(fwparam("IMU_BOOT_REQ", i) for i in range(n)):
        for i, fw in enumerate(fw_ptrs):
            try:
                boot_imu(fw, Mpu6050Device(seed=0, ideal=True, h_imu_m=float(h_imu[i])))
            except Exception as e:
                raise BatchError(f"vehicle {i}: IMU start-up failed: {e}") from None

    realistic = profile == "realistic"
    rngs = [np.random.default_rng(int(s)) for s in seeds]

    # ---- per-unit draws (vehicle k's own generator; fixed order)
    uwb_period = int(round(rate_hz / UwbConfig.rate_hz))
    n_hold = int(round(hold_s * rate_hz))
    n_run = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    n_ticks = n_hold + n_run
    n_ranges = n_ticks // uwb_period + 2
    gbias = np.zeros((3, n)); aoff = np.zeros((3, n)); gscale = np.ones((3, n))
    ascale = np.ones((3, n)); ubias = np.zeros((N_ANCHORS, n))
    # UWB randoms for the whole run: (n_ranges, anchors, 6) per vehicle, float32
    uwb_u = np.zeros((n, n_ranges, N_ANCHORS, 6), dtype=np.float32) if realistic else None
    for k, rng in enumerate(rngs):
        if realistic:
            u = rng.standard_normal(12)
            gb = np.clip(u[0:3] * S["imu.gyro_bias_sigma_dps"][k], -20.0, 20.0) * (math.pi / 180)
            ao = np.clip(u[3:6] * S["imu.accel_offset_sigma_mg"][k] * np.array([1, 1, 1.5]),
                         [-50, -50, -80], [50, 50, 80]) * 1e-3 * G0_MPS2
            sc = np.clip(u[6:12] * S["imu.scale_sigma"][k], -0.03, 0.03)
            gbias[:, k], aoff[:, k] = gb, ao
            gscale[:, k], ascale[:, k] = 1.0 + sc[0:3], 1.0 + sc[3:6]
            ubias[:, k] = rng.uniform(-1.0, 1.0, N_ANCHORS) * S["uwb.bias_max_m"][k]
            blk = rng.random((n_ranges, N_ANCHORS, 6), dtype=np.float32)
            uwb_u[k] = blk
    # stagger: anchor j reports on ticks phase_j + i * period (realistic), all at 0 (paper)
    phase = np.array([(j * uwb_period) // N_ANCHORS if realistic else 0 for j in range(N_ANCHORS)])

    # IMU noise sigma per vehicle (white, the DLPF's nominal bandwidth) and the DLPF lag
    bw_a = np.array([DLPF_TABLE[int(c)][0] for c in dlpf])
    bw_g = np.array([DLPF_TABLE[int(c)][2] for c in dlpf])
    dly_a = np.array([DLPF_TABLE[int(c)][1] for c in dlpf])
    dly_g = np.array([DLPF_TABLE[int(c)][3] for c in dlpf])
    sig_g = S["imu.gyro_noise_dps_rthz"] * (math.pi / 180) * np.sqrt(math.pi / 2 * bw_g)
    sig_a = S["imu.accel_noise_ug_rthz"] * 1e-6 * G0_MPS2 * np.sqrt(math.pi / 2 * bw_a)
    lag_a = np.where(dly_a > 0, 1.0 - np.exp(-dt / np.maximum(dly_a, 1e-12)), 1.0)
    lag_g = np.where(dly_g > 0, 1.0 - np.exp(-dt / np.maximum(dly_g, 1e-12)), 1.0)
    imu_sig = np.stack([sig_a, sig_a, sig_a, sig_g, sig_g, sig_g])      # (6, n)
    imu_lag = np.stack([lag_a, lag_a, lag_a, lag_g, lag_g, lag_g])
    # per vehicle, contiguous: (n, noise_block, 6) (one generator's block in one write)
    imu_noise = np.zeros((n, noise_block, 6), dtype=np.float32) if realistic else None
    bump_p = 1.0 - np.exp(-S["bump.rate_hz"] * dt)
    bump_u = np.zeros((noise_block, 2, n), dtype=np.float32)
    need_bumps = bool(np.any(bump_p > 0) and np.any(S["bump.impulse_ns"] > 0))

    def refill(b):
        for k, rng in enumerate(rngs):
            if realistic:
                rng.standard_normal((noise_block, 6), dtype=np.float32, out=imu_noise[k])
            if need_bumps:
                bump_u[:, :, k] = rng.random((noise_block, 2), dtype=np.float32)

    # ---- actuators
    lag_s = S["act.lag_s"] if realistic else np.zeros(n)
    delay = S["act.delay_ticks"].astype(int) if realistic else np.zeros(n, dtype=int)
    max_delay = int(delay.max()) if n else 0
    fifo = np.zeros((max_delay + 1, 2, n))
    a_lag = np.where(lag_s > 0, 1.0 - np.exp(-h_sub / np.maximum(lag_s, 1e-12)), 1.0)
    y_act = np.zeros((2, n))
    has_lag = bool(np.any(lag_s > 0))
    if plant_engine == "numpy" and plant_lag == "exact" and has_lag:
        raise BatchError("plant_lag='exact' with motor lag needs plant_engine='c' "
                         "(the numpy engine steps the lag: plant_lag='step')")

    # ---- state, inputs, outputs
    s0 = np.zeros((9, n))
    s0[0], s0[1], s0[2], s0[5] = x0, y0, d0, theta0_rad
    plant_b = BatchPlant(pp, s0)
    dp = lambda a: ffi.cast("double *", ffi.from_buffer(a))  # noqa: E731
    k6 = np.stack([a_k, a_k, a_k, g_k, g_k, g_k])
    imu_scale = np.concatenate([ascale, gscale])
    imu_off = np.concatenate([aoff, gbias])
    use_c = plant_engine == "c"
    if use_c:
        consts = plant_consts(plant_b)
        cmd_c = np.zeros((2, n))
        acc_c = np.zeros((3, n))
        y_act = np.zeros((2, n))
        a_lag_c = np.where(lag_s > 0, a_lag, 1.0)
        lag_pos = np.maximum(lag_s, 1e-300)
        e_half = np.where(lag_s > 0, np.exp(-0.5 * h_sub / lag_pos), 0.0)
        e_full = np.where(lag_s > 0, np.exp(-h_sub / lag_pos), 0.0)
        exact = plant_lag == "exact"
        c_state, c_cmd, c_y, c_alag, c_consts, c_acc, c_eh, c_ef = (
            dp(plant_b.state), dp(cmd_c), dp(y_act), dp(a_lag_c), dp(consts), dp(acc_c),
            dp(e_half), dp(e_full))
    plant_stepped = False
    if use_c:
        cont = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        s_keep = [cont(h_imu), cont(plant_b.g), cont(cpr), cont(k6), cont(imu_lag),
                  cont(imu_scale), cont(imu_off), cont(imu_sig)]
        c_himu, c_g, c_cpr, c_k6, c_ilag, c_iscale, c_ioff, c_isig = (dp(a) for a in s_keep)
        imu_lsb = np.zeros((6, n))
        enc = np.zeros((2, n))
        filt_c = np.zeros((6, n))
        acc0 = np.zeros((3, n))
        c_imu_lsb, c_enc, c_acc0 = dp(imu_lsb), dp(enc), dp(acc0)
        c_filt = dp(filt_c) if realistic else ffi.NULL
        if realistic:
            p_noise = ffi.cast("float *", ffi.from_buffer(imu_noise))
            noise_rows = [p_noise + 6 * j for j in range(noise_block)]
    inp = np.zeros(n, dtype=INPUTS_DTYPE)
    out = np.zeros(n, dtype=OUTPUTS_DTYPE)
    c_in = ffi.cast("twip_inputs_t *", ffi.from_buffer(inp))
    c_out = ffi.cast("twip_outputs_t *", ffi.from_buffer(out))
    ref_x = _fw_view(fws, n, "ref", "x_m")
    ref_y = _fw_view(fws, n, "ref", "y_m")
    ref_d = _fw_view(fws, n, "ref", "delta_rad")
    est_x = _fw_view(fws, n, "state", "x_m")
    est_y = _fw_view(fws, n, "state", "y_m")
    est_th = _fw_view(fws, n, "state", "theta_rad")
    ranges = np.full((N_ANCHORS, n), np.nan)       # held ranges: NaN before the first (as run_sil)
    nlos = np.zeros((N_ANCHORS, n), dtype=bool)
    filt = None                                        # realistic DLPF state (6, n)
    tau = np.zeros((2, n))
    acc = (np.zeros(n), np.zeros(n), np.zeros(n))      # held: no acceleration
    zero_acc = acc

    # ---- logs (decimated)
    n_log = (n_ticks + log_every - 1) // log_every
    LOGC = ("t_s", "x_m", "y_m", "delta_rad", "theta_rad", "ref_x_m", "ref_y_m", "ref_delta_rad",
            "tau_l_nm", "tau_r_nm", "est_x_m", "est_y_m", "est_theta_rad")
    if log_state:
        LOGC = LOGC + ("v_mps", "w_radps", "theta_rate_radps", "phi_l_rad", "phi_r_rad",
                       "delta_raw_rad", "y_l_nm", "y_r_nm", "cmd_l_nm", "cmd_r_nm")
    log = {c: np.full((n, n_log), np.nan, dtype=np.float64) for c in LOGC}
    track = MODES["TRACK"]
    timing = {"firmware": 0.0, "plant": 0.0, "sensors": 0.0, "actuators": 0.0, "logging": 0.0,
              "noise": 0.0}
    # the split is in CPU time of this process (time.process_time): on a shared
    # machine wall-clock deltas would also count the time other processes ran
    pc = time.process_time
    t_setup = pc() - t_cpu0
    armed_fail = np.zeros(n, dtype=bool)
    err_ticks = np.zeros(n, dtype=np.int64)
    released = False
    j_log = 0
    for k in range(n_ticks):
        t0 = pc()
        b = k % noise_block
        if b == 0 and (realistic or need_bumps):
            refill(k // noise_block)
        t1 = pc()
        timing["noise"] += t1 - t0
        if k == n_hold:
            for i, fw in enumerate(fw_ptrs):
                if (lib.twip_arm(fw, True) != lib.TWIP_OK
                        or lib.twip_set_mode(fw, track) != lib.TWIP_OK):
                    armed_fail[i] = True
            released = True
        t_run = (k - n_hold) * dt
        st = plant_b.state
        t1 = pc()
        # IMU (physical values in LSB) and encoders (unwrapped counts); the C
        # helper rounds, saturates, wraps and packs them into twip_inputs_t
        th = st[5]
        if use_c:
            # one C pass, the numpy branch's operations in its order
            lib.twip_sim_sense(n, c_state, c_acc if plant_stepped else c_acc0, c_himu, c_g,
                               c_cpr, c_k6, c_filt, int(k == 0), c_ilag, c_iscale, c_ioff,
                               noise_rows[b] if realistic else ffi.NULL, 6 * noise_block,
                               c_isig, c_imu_lsb, c_enc)
        else:
            fx, fy, fz = specific_force(st, acc, h_imu, plant_b.g)
            w = st[4]
            x6 = np.stack([fx, fy, fz, -w * np.sin(th), st[6], w * np.cos(th)])
            if realistic:
                if filt is None:
                    filt = x6.copy()
                else:
                    filt += imu_lag * (x6 - filt)
                x6 = filt * imu_scale + imu_off + imu_noise[:, b, :].T * imu_sig
            imu_lsb = x6 * k6
            enc = (st[7:9] - th) * cpr / TWO_PI
        # UWB
        due = [j for j in range(N_ANCHORS) if k >= phase[j] and (k - phase[j]) % uwb_period == 0]
        mask = np.zeros(n, dtype=np.uint8)
        if due:
            hs = h_tag * np.sin(th)
            px = st[0] + hs * np.cos(st[2])
            py = st[1] + hs * np.sin(st[2])
            pz = plant_b.r + h_tag * np.cos(th)
            drop_f = (released & (S["fault.uwb_dropout_s"] > 0)
                      & (t_run >= S["fault.uwb_dropout_t_s"])
                      & (t_run < S["fault.uwb_dropout_t_s"] + S["fault.uwb_dropout_s"]))
            nlos_f = (released & (S["fault.nlos_s"] > 0) & (t_run >= S["fault.nlos_t_s"])
                      & (t_run < S["fault.nlos_t_s"] + S["fault.nlos_s"]))
            for j in due:
                ax, ay, az = anchors[j]
                d = np.sqrt((px - ax) ** 2 + (py - ay) ** 2 + (pz - az) ** 2)
                ok = ~drop_f
                if realistic:
                    u = uwb_u[:, (k - phase[j]) // uwb_period, j, :].T.astype(np.float64)  # (6, n)
                    u_drop, u_nlos, u_enl, u_out, u_eout, u_g = u
                    p_exit = 1.0 / S["uwb.nlos_len"]
                    nlos[j] = np.where(nlos[j], u_nlos >= p_exit, u_nlos < S["uwb.nlos_p"])
                    ok &= u_drop >= S["uwb.dropout_p"]
                    # Exp(mean) and N(0, sigma) by inversion of the block's uniforms
                    e_nlos = -S["uwb.nlos_mean_m"] * np.log1p(-np.minimum(u_enl, 0.9999999))
                    g = _norm_ppf(u_g) * S["uwb.sigma_m"]
                    sig_b = S["uwb.sig_bias_m"] * np.log10(np.maximum(d, 0.1) / UwbConfig.sig_ref_m)
                    r = d + ubias[j] + sig_b + g
                    r = r + np.where(nlos[j], e_nlos, 0.0)
                    r = r + np.where(u_out < S["uwb.outlier_p"],
                                     (2.0 * u_eout - 1.0) * S["uwb.outlier_m"], 0.0)
                else:
                    r = d
                r = r + np.where(nlos_f & (S["fault.nlos_anchor"] == j), S["fault.nlos_bias_m"], 0.0)
                r = np.maximum(r, 0.0) if realistic else r
                ranges[j] = np.where(ok, r, ranges[j])
                mask |= ok.astype(np.uint8) << np.uint8(j)
        lib.twip_sim_pack_inputs(c_in, n, k, dp(imu_lsb), temp_raw, dp(enc), dp(ranges),
                                 ffi.cast("uint8_t *", ffi.from_buffer(mask)))
        t2 = pc()
        timing["sensors"] += t2 - t1
        n_bad = lib.twip_step_batch(fws, c_in, c_out, n)
        t3 = pc()
        timing["firmware"] += t3 - t2
        if n_bad:
            err_ticks += out["status"] != lib.TWIP_OK
        tau[0] = out["tau_left_nm"]
        tau[1] = out["tau_right_nm"]
        # log (truth before the step, reference of this tick: as run_sil)
        if k % log_every == 0:
            log["t_s"][:, j_log] = (k - n_hold) * dt
            log["x_m"][:, j_log] = st[0]
            log["y_m"][:, j_log] = st[1]
            log["delta_rad"][:, j_log] = wrap_pi(st[2])
            log["theta_rad"][:, j_log] = st[5]
            if released:
                in_track = out["mode"] == track
                log["ref_x_m"][:, j_log] = np.where(in_track, ref_x, np.nan)
                log["ref_y_m"][:, j_log] = np.where(in_track, ref_y, np.nan)
                log["ref_delta_rad"][:, j_log] = np.where(in_track, ref_d, np.nan)
            pos_ok = (out["flags"] & lib.TWIP_FLAG_POS_INIT) != 0   # as run_sil's log
            log["est_x_m"][:, j_log] = np.where(pos_ok, est_x, np.nan)
            log["est_y_m"][:, j_log] = np.where(pos_ok, est_y, np.nan)
            log["est_theta_rad"][:, j_log] = est_th
            log["tau_l_nm"][:, j_log] = tau[0]
            log["tau_r_nm"][:, j_log] = tau[1]
            if log_state:
                for c, row in (("v_mps", 3), ("w_radps", 4), ("theta_rate_radps", 6),
                               ("phi_l_rad", 7), ("phi_r_rad", 8), ("delta_raw_rad", 2)):
                    log[c][:, j_log] = st[row]
                log["y_l_nm"][:, j_log] = y_act[0]
                log["y_r_nm"][:, j_log] = y_act[1]
            j_log += 1
        t4 = pc()
        timing["logging"] += t4 - t3
        if not released:
            continue
        # actuators: clamp -> delay -> first-order lag per substep
        cmd = np.clip(tau, -tau_lim, tau_lim)
        if max_delay:
            fifo[1:] = fifo[:-1].copy()
            fifo[0] = cmd
            cmd = fifo[delay, :, np.arange(n)].T
        if log_state and k % log_every == 0:
            log["cmd_l_nm"][:, j_log - 1] = cmd[0]
            log["cmd_r_nm"][:, j_log - 1] = cmd[1]
        if need_bumps:
            hit = bump_u[b, 0] < bump_p
            if hit.any():
                imp = np.where(hit, _norm_ppf(bump_u[b, 1].astype(float)) * S["bump.impulse_ns"], 0.0)
                plant_b.push(imp)
        t5 = pc()
        timing["actuators"] += t5 - t4
        if use_c:
            cmd_c[...] = cmd
            if exact:
                lib.twip_sim_plant_step_exact(c_state, c_cmd, c_y, c_eh, c_ef, c_consts, n, h_sub,
                                              substeps, c_acc)
            else:
                lib.twip_sim_plant_step(c_state, c_cmd, c_y, c_alag, c_consts, n, h_sub,
                                        substeps, c_acc)
            acc = (acc_c[0], acc_c[1], acc_c[2])
            plant_stepped = True
        else:
            for _ in range(substeps):
                if has_lag:
                    y_act = np.where(lag_s > 0, y_act + a_lag * (cmd - y_act), cmd)
                else:
                    y_act = cmd
                plant_b.rk4(y_act[0], y_act[1], h_sub)
            acc = plant_b.accelerations(y_act[0], y_act[1])
        timing["plant"] += pc() - t5
        if progress is not None and k % 200 == 0:
            progress(k / n_ticks)
    timing["setup"] = t_setup
    t_m = pc()
    metrics = batch_metrics(log)
    metrics["seed"] = seeds.copy()
    metrics["arm_failed"] = armed_fail
    metrics["fw_error_ticks"] = err_ticks
    timing["metrics"] = pc() - t_m
    wall = time.perf_counter() - t_wall0
    cpu = time.process_time() - t_cpu0
    if progress is not None:
        progress(1.0)
    return BatchResult(metrics=metrics, log=log, n=n, seeds=seeds, simulated_s=n_ticks * dt,
                       run_s=n_run * dt, wall_s=wall, timing=timing, profile=profile, traj=traj,
                       ctrl=ctrl, cpu_s=cpu)


def _norm_ppf(u):
    """Standard normal quantile (Acklam's rational approximation, |rel err| < 1.2e-9)."""
    u = np.clip(np.asarray(u, dtype=float), 1e-12, 1.0 - 1e-12)
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
         1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
         6.680131188771972e+01, -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
         -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
         3.754408661907416e+00)
    lo = u < 0.02425
    hi = u > 1 - 0.02425
    q = u - 0.5
    r = q * q
    x = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
         / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1))
    if lo.any() or hi.any():
        ut = np.where(lo, u, 1 - u)
        qt = np.sqrt(-2 * np.log(ut))
        xt = ((((((c[0] * qt + c[1]) * qt + c[2]) * qt + c[3]) * qt + c[4]) * qt + c[5])
              / ((((d[0] * qt + d[1]) * qt + d[2]) * qt + d[3]) * qt + 1))
        x = np.where(lo, xt, np.where(hi, -xt, x))
    return x


# ----------------------------------------------------------------- metrics
#: the per-vehicle figures of a batch: each is ``pytwip.metrics.summarize``'s key
#: of the same name, computed by ``summarize`` itself on that vehicle's log
#: (NaN where it gives ``None``: not settled, undefined)
BATCH_SUMMARY_KEYS = ("diverged_at_s", "tilt_settling_s", "tilt_settling_1p5deg_s",
                      "ex_settling_s", "ey_settling_s", "rms_x_m", "rms_y_m",
                      "rms_x_full_m", "rms_y_full_m", "steady_rms_x_m", "steady_rms_y_m",
                      "steady_rms_pos_m", "steady_max_abs_tilt_rad", "max_pos_err_m",
                      "max_abs_tilt_rad", "peak_tau_l_nm", "peak_tau_r_nm")


def batch_metrics(log: Mapping[str, np.ndarray],
                  max_pos_err_m: float = DEFAULT_DIVERGE_POS_ERR_M) -> Dict[str, np.ndarray]:
    """Per-vehicle figures of a batch log (arrays of shape (N,)): ``diverged``
    and the ``BATCH_SUMMARY_KEYS``, each from ``pytwip.metrics.summarize`` run
    on that vehicle's own log, so that a sweep row carries the figures a
    single run's summary gives for the same samples (one metric code); plus
    ``rms_pos_m`` / ``rms_pos_full_m``, the hypot of the x and y figures."""
    n = int(np.shape(log["t_s"])[0])
    rows = [summarize({k: v[i] for k, v in log.items()}, max_pos_err_m=max_pos_err_m)
            for i in range(n)]
    m: Dict[str, np.ndarray] = {"diverged": np.array([bool(r["diverged"]) for r in rows],
                                                     dtype=bool)}
    for key in BATCH_SUMMARY_KEYS:
        m[key] = np.array([math.nan if r[key] is None else float(r[key]) for r in rows])
    m["rms_pos_m"] = np.hypot(m["rms_x_m"], m["rms_y_m"])
    m["rms_pos_full_m"] = np.hypot(m["rms_x_full_m"], m["rms_y_full_m"])
    return m


# ----------------------------------------------------------------- benchmark helper
def _bench_part(args):
    profile, seeds, duration_s, traj, plant_rate_hz, plant_lag = args
    r = run_batch(traj, "2S-B", seeds=seeds, duration_s=duration_s, profile=profile,
                  plant_rate_hz=plant_rate_hz, plant_lag=plant_lag)
    return {"sim_s": r.simulated_s * r.n, "ticks": r.n * int(round(r.simulated_s * 200.0)),
            "timing": r.timing, "cpu_s": r.cpu_s, "diverged": int(r.metrics["diverged"].sum())}


def _bench_warm(_=None) -> int:
    return os.getpid()


def measure_batch_rtf(ns=(1, 10, 100, 1000), profiles=("paper", "realistic"),
                      duration_s: float = 30.0, workers: Optional[int] = None,
                      traj: str = "circle", report=None,
                      plant_rate_hz: float = BATCH_PLANT_RATE_HZ,
                      plant_lag: str = "exact") -> list:
    """The aggregate real-time factor of the batch runner (tools/bench/batch_rtf.py,
    ``batch_rtf`` of ``pytwip bench --json``): for each profile and N, N vehicles of
    ``traj`` (2S-B) for ``duration_s`` split into one batch per worker process
    (the sweep's local engine), pool started beforehand. Returns one dict per
    (profile, N): wall_s, rtf (simulated vehicle-seconds incl. the hold / wall
    second), rtf_cpu (/ the busiest worker's CPU seconds) and us_per_vehicle_tick
    (CPU time per part, summed over workers). ``report(row)`` is called per row.
    The plant defaults to run_batch's (:data:`BATCH_PLANT_RATE_HZ`, exact lag);
    ``**RUN_SIL_PLANT`` measures run_sil's 1 kHz plant."""
    workers = workers or os.cpu_count() or 1
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as ex:
        list(ex.map(_bench_warm, range(2 * workers)))
        for profile in profiles:
            for n in ns:
                k = min(workers, int(n))
                chunks = [list(range(i, int(n), k)) for i in range(k)]
                t0 = time.perf_counter()
                parts = list(ex.map(_bench_part, [(profile, c, duration_s, traj, plant_rate_hz,
                                                   plant_lag) for c in chunks]))
                wall = time.perf_counter() - t0
                sim = sum(p["sim_s"] for p in parts)
                ticks = sum(p["ticks"] for p in parts)
                tim: Dict[str, float] = {}
                for p in parts:
                    for key, v in p["timing"].items():
                        tim[key] = tim.get(key, 0.0) + v
                cpu_max = max(p["cpu_s"] for p in parts)
                row = {"profile": profile, "n": int(n), "batches": k, "wall_s": wall,
                       "plant_rate_hz": plant_rate_hz, "plant_lag": plant_lag,
                       "simulated_vehicle_s": sim, "rtf": sim / wall, "rtf_cpu": sim / cpu_max,
                       "diverged": sum(p["diverged"] for p in parts),
                       "us_per_vehicle_tick": {key: 1e6 * v / ticks for key, v in tim.items()}}
                rows.append(row)
                if report is not None:
                    report(row)
    return rows


def batch_rtf(n: int = 1000, profile: str = "realistic", duration_s: float = 30.0) -> dict:
    """``batch_rtf`` of ``pytwip bench --json``: :func:`measure_batch_rtf` for one
    (profile, N) in the default configuration (run_batch's plant, 2S-B, circle,
    one batch per core). Returns its row with ``batch_rtf`` = the wall-clock
    aggregate RTF and ``batch_rtf_cpu`` = the CPU-bound one."""
    row = measure_batch_rtf(ns=(n,), profiles=(profile,), duration_s=duration_s)[0]
    return {**row, "batch_rtf": row["rtf"], "batch_rtf_cpu": row["rtf_cpu"]}
