"""Sensor synthesis for the simulated world: MPU-6050, wheel encoders, UWB.

Profile ``paper`` (docs/model.md §1.5): noise-free, exact, but in the formats the
firmware decodes (register bytes, wrapping counters, ranges at their own rate).

Seams: every sensor model has the same two methods, so a ``realistic`` model
(noise, bias, DLPF delay, outliers, dropouts) can replace one without touching
the runner::

    model.reset(seed)                 # re-initialise (seed: int or None)
    model.sample(tick, state, acc)    # one sim tick -> the model's output

``tick`` is the integer sim tick (0, 1, 2, ...), ``state`` the plant's 9-tuple
(hil_sim.plant.STATE_NAMES order), ``acc`` the plant's (v_dot, w_dot,
theta_ddot) at that state with the torques being held (``plant.accelerations()``).

Frames (project convention): inertial X forward, Y left, Z up; body x forward,
y left, z up along the body (axle -> CoM); R = Rz(delta) Ry(theta); tilt
theta > 0 leaning forward is a positive rotation about body y.
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple, Sequence

from .plant import IDELTA, IPHI_L, IPHI_R, ITHETA, ITHETA_RATE, IV, IW, IX, IY, PlantParams

# ----------------------------------------------------------------- constants
#: standard gravity used by the MPU-6050's "g" unit [m/s^2]
G0_MPS2 = 9.80665
#: LSB per g for ACCEL_CONFIG AFS_SEL = 0..3 (+-2, 4, 8, 16 g)
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
#: LSB per deg/s for GYRO_CONFIG FS_SEL = 0..3 (+-250, 500, 1000, 2000 deg/s)
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
#: first data register of the 14-byte burst (ACCEL_XOUT_H) and its length
MPU6050_REG_ACCEL_XOUT_H = 0x3B
MPU6050_BURST_LEN = 14
#: TEMP_OUT = (T - 36.53) * 340
MPU6050_TEMP_OFFSET_C = 36.53
MPU6050_TEMP_LSB_PER_C = 340.0

ENCODER_CPR_DEFAULT = 1560
#: anchors A0..A3 [m]: corners (+-6, +-6), heights 2.0 / 2.5 alternating
UWB_ANCHORS_DEFAULT = ((6.0, 6.0, 2.0), (-6.0, 6.0, 2.5), (-6.0, -6.0, 2.0), (6.0, -6.0, 2.5))
H_IMU_DEFAULT_M = 0.1
H_TAG_DEFAULT_M = 0.15
UWB_RATE_DEFAULT_HZ = 10.0
TICK_RATE_DEFAULT_HZ = 1000.0

_BE7 = struct.Struct(">7h")
#: 2 pi (encoder counts per wheel turn: counts = phi * cpr / TWO_PI; hil_sim.world uses it too)
TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------- geometry
def body_rotation(delta: float, theta: float) -> tuple:
    """R = Rz(delta) Ry(theta) as a row-major 3x3 tuple (body -> inertial)."""
    cd, sd, ct, st = math.cos(delta), math.sin(delta), math.cos(theta), math.sin(theta)
    return ((cd * ct, -sd, cd * st),
            (sd * ct, cd, sd * st),
            (-st, 0.0, ct))


def body_point_position(state: Sequence[float], h_m: float, r_m: float) -> tuple:
    """Inertial position of the body point h_m above the axle along body z.

    p = (x + h sin(theta) cos(delta), y + h sin(theta) sin(delta), r + h cos(theta)).
    """
    d, th = state[IDELTA], state[ITHETA]
    hs = h_m * math.sin(th)
    return (state[IX] + hs * math.cos(d), state[IY] + hs * math.sin(d), r_m + h_m * math.cos(th))


def body_angular_velocity(state: Sequence[float]) -> tuple:
    """Body-frame angular velocity (-w sin(theta), theta_rate, w cos(theta)) [rad/s]."""
    th, w = state[ITHETA], state[IW]
    return (-w * math.sin(th), state[ITHETA_RATE], w * math.cos(th))


def specific_force_body(state: Sequence[float], acc: Sequence[float], h_m: float,
                        g_mps2: float) -> tuple:
    """Specific force f = R^T (a_point - g_vec), g_vec = (0, 0, -g), in body axes.

    a_point is the inertial acceleration of the body point h_m above the axle.
    With Omega = (-w s, thd, w c) and its body-frame derivative
    Omega_dot = (-wd s - w c thd, thdd, wd c - w s thd)::

        R^T a_axle      = (c vd, v w, s vd)
        Omega_dot x h ez = h (thdd, wd s + w c thd, 0)
        Omega x (Omega x h ez) = h (-w^2 s c, thd w c, -w^2 s^2 - thd^2)
        R^T (0, 0, g)   = (-g s, 0, g c)

    so at rest tilted by theta it reads (-g sin(theta), 0, g cos(theta)).
    """
    v, w, th, thd = state[IV], state[IW], state[ITHETA], state[ITHETA_RATE]
    vd, wd, thdd = acc[0], acc[1], acc[2]
    s, c = math.sin(th), math.cos(th)
    return (c * vd + h_m * (thdd - w * w * s * c) - g_mps2 * s,
            v * w + h_m * (wd * s + 2.0 * w * c * thd),
            s * vd - h_m * (w * w * s * s + thd * thd) + g_mps2 * c)


# ----------------------------------------------------------------- MPU-6050 format
def _check_fs(name: str, fs) -> int:
    if isinstance(fs, bool) or not isinstance(fs, int) or not 0 <= fs <= 3:
        raise ValueError(f"{name} must be an int 0..3, got {fs!r}")
    return fs


def to_int16(x: float) -> int:
    """Round to nearest (halves away from zero) and saturate to int16 (the
    MPU-6050's registers; hil_sim.mpu6050 and hil_sim.batch use it too)."""
    if not math.isfinite(x):
        raise ValueError(f"non-finite sensor value {x!r}")
    if x >= 32767.0:
        return 32767
    if x <= -32768.0:
        return -32768
    return int(math.floor(x + 0.5)) if x >= 0.0 else -int(math.floor(-x + 0.5))


def encode_mpu6050(accel_mps2: Sequence[float], gyro_radps: Sequence[float],
                   temp_c: float = 25.0, accel_fs_sel: int = 1, gyro_fs_sel: int = 1) -> bytes:
    """The 14 bytes of registers 0x3B..0x48 (big-endian int16).

    Order: ACCEL_X, ACCEL_Y, ACCEL_Z, TEMP, GYRO_X, GYRO_Y, GYRO_Z.
    accel in m/s^2 (1 g = 9.80665 m/s^2), gyro in rad/s, temperature in deg C.
    """
    a_k = ACCEL_LSB_PER_G[_check_fs("accel_fs_sel", accel_fs_sel)] / G0_MPS2
    g_k = GYRO_LSB_PER_DPS[_check_fs("gyro_fs_sel", gyro_fs_sel)] * (180.0 / math.pi)
    return _BE7.pack(
        to_int16(accel_mps2[0] * a_k), to_int16(accel_mps2[1] * a_k),
        to_int16(accel_mps2[2] * a_k),
        to_int16((temp_c - MPU6050_TEMP_OFFSET_C) * MPU6050_TEMP_LSB_PER_C),
        to_int16(gyro_radps[0] * g_k), to_int16(gyro_radps[1] * g_k),
        to_int16(gyro_radps[2] * g_k))


class Mpu6050Reading(NamedTuple):
    accel_mps2: tuple
    temp_c: float
    gyro_radps: tuple
    raw: tuple          #: the seven int16 register values


def decode_mpu6050(data: bytes, accel_fs_sel: int = 1, gyro_fs_sel: int = 1) -> Mpu6050Reading:
    """Inverse of ``encode_mpu6050`` (for tests and tools; not the firmware)."""
    if len(data) != MPU6050_BURST_LEN:
        raise ValueError(f"MPU-6050 burst must be {MPU6050_BURST_LEN} bytes, got {len(data)}")
    raw = _BE7.unpack(bytes(data))
    a_k = G0_MPS2 / ACCEL_LSB_PER_G[_check_fs("accel_fs_sel", accel_fs_sel)]
    g_k = (math.pi / 180.0) / GYRO_LSB_PER_DPS[_check_fs("gyro_fs_sel", gyro_fs_sel)]
    return Mpu6050Reading(tuple(v * a_k for v in raw[0:3]),
                          raw[3] / MPU6050_TEMP_LSB_PER_C + MPU6050_TEMP_OFFSET_C,
                          tuple(v * g_k for v in raw[4:7]), raw)


# ----------------------------------------------------------------- validation helpers
def _finite(name: str, x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"{name} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _nonneg(name: str, x) -> float:
    x = _finite(name, x)
    if x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {x!r}")
    return x


def _check_tick(tick) -> int:
    if isinstance(tick, bool) or not isinstance(tick, int) or tick < 0:
        raise ValueError(f"tick must be a non-negative int, got {tick!r}")
    return tick


# ----------------------------------------------------------------- paper models
class PaperImu:
    """Noise-free MPU-6050 at height ``h_imu_m`` above the axle along body z.

    ``sample(tick, state, acc)`` -> 14 bytes (registers 0x3B..0x48).
    """

    def __init__(self, params: PlantParams | None = None, h_imu_m: float = H_IMU_DEFAULT_M,
                 accel_fs_sel: int = 1, gyro_fs_sel: int = 1, temp_c: float = 25.0) -> None:
        self.params = params if params is not None else PlantParams()
        self.h_imu_m = _nonneg("h_imu_m", h_imu_m)
        self.accel_fs_sel = _check_fs("accel_fs_sel", accel_fs_sel)
        self.gyro_fs_sel = _check_fs("gyro_fs_sel", gyro_fs_sel)
        self.temp_c = _finite("temp_c", temp_c)
        self._g = self.params.g
        self._a_k = ACCEL_LSB_PER_G[self.accel_fs_sel] / G0_MPS2
        self._g_k = GYRO_LSB_PER_DPS[self.gyro_fs_sel] * (180.0 / math.pi)
        self._temp_raw = to_int16((self.temp_c - MPU6050_TEMP_OFFSET_C) * MPU6050_TEMP_LSB_PER_C)

    def reset(self, seed: int | None = None) -> None:
        """Nothing random in the paper profile."""

    def truth(self, state: Sequence[float], acc: Sequence[float]) -> tuple:
        """(specific force [m/s^2], angular velocity [rad/s]) in body axes."""
        return (specific_force_body(state, acc, self.h_imu_m, self._g),
                body_angular_velocity(state))

    def sample(self, tick: int, state: Sequence[float], acc: Sequence[float]) -> bytes:
        # same result as encode_mpu6050(*self.truth(state, acc), ...), inlined for speed
        fx, fy, fz = specific_force_body(state, acc, self.h_imu_m, self._g)
        th, w = state[ITHETA], state[IW]
        a_k, g_k, q = self._a_k, self._g_k, to_int16
        return _BE7.pack(q(fx * a_k), q(fy * a_k), q(fz * a_k), self._temp_raw,
                         q(-w * math.sin(th) * g_k), q(state[ITHETA_RATE] * g_k),
                         q(w * math.cos(th) * g_k))


def encoder_count(phi_rel_rad: float, cpr: int) -> int:
    """Unwrapped count floor(phi_rel * CPR / 2 pi)."""
    return math.floor(phi_rel_rad * cpr / TWO_PI)


class PaperEncoders:
    """Exact quadrature encoders on the motor shafts (wheel angle relative to
    the body, phi_rel = phi - theta), as 16-bit unsigned wrapping counters.

    Both wheels count up when their wheel rolls forward. The counter reads
    floor(phi_rel * CPR / 2 pi) & 0xFFFF: no power-on zeroing, so with the
    plant's default phi = 0 a tilted start shows a small negative (wrapped)
    count; firmware must take its first reading as the reference.

    ``sample(tick, state, acc=None)`` -> (left_u16, right_u16).
    """

    def __init__(self, cpr: int = ENCODER_CPR_DEFAULT) -> None:
        if isinstance(cpr, bool) or not isinstance(cpr, int) or cpr <= 0:
            raise ValueError(f"cpr must be a positive int, got {cpr!r}")
        self.cpr = cpr

    def reset(self, seed: int | None = None) -> None:
        """Nothing random in the paper profile."""

    def counts(self, state: Sequence[float]) -> tuple:
        """Unwrapped (left, right) counts."""
        th = state[ITHETA]
        return (encoder_count(state[IPHI_L] - th, self.cpr),
                encoder_count(state[IPHI_R] - th, self.cpr))

    def sample(self, tick: int, state: Sequence[float], acc=None) -> tuple:
        cl, cr = self.counts(state)
        return (cl & 0xFFFF, cr & 0xFFFF)


class UwbSample(NamedTuple):
    ranges_m: tuple     #: latest range per anchor (NaN before its first one) [m]
    new_mask: int       #: bit i set on the tick anchor i's range arrives


class PaperUwb:
    """Exact tag-anchor ranges at their own rate.

    The tag sits ``h_tag_m`` above the axle along body z. Anchor i delivers a
    range on ticks where ``tick >= phase_i`` and ``(tick - phase_i) % period_ticks
    == 0`` (default: all anchors on ticks 0, 100, 200, ... = 10 Hz at 1 kHz);
    between arrivals the last value is held and its bit is clear.

    ``sample(tick, state, acc=None)`` -> UwbSample(ranges_m, new_mask).
    """

    MAX_ANCHORS = 16

    def __init__(self, params: PlantParams | None = None,
                 anchors_m: Sequence[Sequence[float]] = UWB_ANCHORS_DEFAULT,
                 h_tag_m: float = H_TAG_DEFAULT_M, period_ticks: int = 100,
                 phase_ticks: int | Sequence[int] = 0) -> None:
        self.params = params if params is not None else PlantParams()
        anchors = []
        for i, a in enumerate(anchors_m):
            if len(a) != 3:
                raise ValueError(f"anchor {i} must be (x, y, z), got {a!r}")
            anchors.append(tuple(_finite(f"anchor {i}", c) for c in a))
        if not 1 <= len(anchors) <= self.MAX_ANCHORS:
            raise ValueError(f"need 1..{self.MAX_ANCHORS} anchors, got {len(anchors)}")
        self.anchors_m = tuple(anchors)
        self.h_tag_m = _nonneg("h_tag_m", h_tag_m)
        if isinstance(period_ticks, bool) or not isinstance(period_ticks, int) or period_ticks < 1:
            raise ValueError(f"period_ticks must be a positive int, got {period_ticks!r}")
        self.period_ticks = period_ticks
        n = len(anchors)
        phases = [phase_ticks] * n if isinstance(phase_ticks, int) else list(phase_ticks)
        if len(phases) != n or any(isinstance(p, bool) or not isinstance(p, int) or p < 0
                                   for p in phases):
            raise ValueError(f"phase_ticks must be a non-negative int or {n} of them")
        self.phase_ticks = tuple(phases)
        self._r = self.params.r
        self.reset()

    @classmethod
    def at_rate(cls, rate_hz: float = UWB_RATE_DEFAULT_HZ,
                tick_hz: float = TICK_RATE_DEFAULT_HZ, **kw) -> "PaperUwb":
        """Build with ``period_ticks = tick_hz / rate_hz`` (must be a whole number)."""
        rate_hz = _finite("rate_hz", rate_hz)
        tick_hz = _finite("tick_hz", tick_hz)
        if rate_hz <= 0.0 or tick_hz <= 0.0:
            raise ValueError("rates must be positive")
        period = tick_hz / rate_hz
        n = round(period)
        if n < 1 or abs(period - n) > 1e-9 * period:
            raise ValueError(f"tick_hz / rate_hz = {period} is not a whole number of ticks")
        return cls(period_ticks=int(n), **kw)

    def reset(self, seed: int | None = None) -> None:
        self._last = tuple(math.nan for _ in self.anchors_m)

    def tag_position(self, state: Sequence[float]) -> tuple:
        return body_point_position(state, self.h_tag_m, self._r)

    def true_ranges(self, state: Sequence[float]) -> tuple:
        px, py, pz = self.tag_position(state)
        return tuple(math.sqrt((px - ax) ** 2 + (py - ay) ** 2 + (pz - az) ** 2)
                     for ax, ay, az in self.anchors_m)

    def sample(self, tick: int, state: Sequence[float], acc=None) -> UwbSample:
        _check_tick(tick)
        P = self.period_ticks
        mask = 0
        for i, ph in enumerate(self.phase_ticks):
            if tick >= ph and (tick - ph) % P == 0:
                mask |= 1 << i
        if mask:
            true = self.true_ranges(state)
            last = list(self._last)
            for i in range(len(last)):
                if mask >> i & 1:
                    last[i] = true[i]
            self._last = tuple(last)
        return UwbSample(self._last, mask)


# ----------------------------------------------------------------- suite
class SensorFrame(NamedTuple):
    imu_raw: bytes          #: 14 bytes, MPU-6050 registers 0x3B..0x48
    enc_left: int           #: uint16 counter
    enc_right: int          #: uint16 counter
    uwb_ranges_m: tuple     #: per anchor, held between arrivals (NaN before the first)
    uwb_new_mask: int       #: bit i: anchor i's range is new this tick


class SensorSuite:
    """The three sensor models behind one call; any of them can be swapped."""

    def __init__(self, imu, encoders, uwb) -> None:
        self.imu = imu
        self.encoders = encoders
        self.uwb = uwb

    def reset(self, seed: int | None = None) -> None:
        # independent, reproducible child seeds per model
        for k, model in enumerate((self.imu, self.encoders, self.uwb)):
            model.reset(None if seed is None else seed * 7919 + k)

    def sample(self, tick: int, state: Sequence[float], acc: Sequence[float]) -> SensorFrame:
        raw = self.imu.sample(tick, state, acc)
        el, er = self.encoders.sample(tick, state, acc)
        u = self.uwb.sample(tick, state, acc)
        return SensorFrame(raw, el, er, u.ranges_m, u.new_mask)


PROFILES = ("paper",)


def make_sensors(profile: str = "paper", params: PlantParams | None = None, *,
                 tick_hz: float = TICK_RATE_DEFAULT_HZ, h_imu_m: float = H_IMU_DEFAULT_M,
                 accel_fs_sel: int = 1, gyro_fs_sel: int = 1, temp_c: float = 25.0,
                 cpr: int = ENCODER_CPR_DEFAULT,
                 anchors_m: Sequence[Sequence[float]] = UWB_ANCHORS_DEFAULT,
                 h_tag_m: float = H_TAG_DEFAULT_M, uwb_rate_hz: float = UWB_RATE_DEFAULT_HZ,
                 uwb_phase_ticks: int | Sequence[int] = 0) -> SensorSuite:
    """Sensor suite for a profile. Only ``paper`` exists so far."""
    if profile != "paper":
        if profile == "realistic":
            raise NotImplementedError("the realistic sensors live in hil_sim.world (make_world(\"realistic\"))")
        raise ValueError(f"unknown sensor profile {profile!r}; known: {PROFILES}")
    params = params if params is not None else PlantParams()
    suite = SensorSuite(
        PaperImu(params, h_imu_m=h_imu_m, accel_fs_sel=accel_fs_sel, gyro_fs_sel=gyro_fs_sel,
                 temp_c=temp_c),
        PaperEncoders(cpr=cpr),
        PaperUwb.at_rate(uwb_rate_hz, tick_hz, params=params, anchors_m=anchors_m,
                         h_tag_m=h_tag_m, phase_ticks=uwb_phase_ticks))
    suite.reset()
    return suite
