"""The board's sensor data formats: the MPU-6050's registers (docs/model.md §5.2).

The sensor *models* are the world's (hil_sim.world, in C: hil_sim/csrc/twip_world.c);
this module holds the part's fixed numbers — full-scale sensitivities, the
temperature scale, the burst's register layout — and the conversions between
physical values and the 14-byte burst the firmware decodes (for tools and
tests, e.g. a sample put into the register model hil_sim.mpu6050; the firmware
has its own decoder).

Frames (project convention): inertial X forward, Y left, Z up; body x forward,
y left, z up along the body (axle -> CoM); R = Rz(delta) Ry(theta); tilt
theta > 0 leaning forward is a positive rotation about body y.
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple, Sequence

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
#: the IMU's height above the axle on the reference vehicle (ATT_MOUNT_H) [m]
H_IMU_DEFAULT_M = 0.1

_BE7 = struct.Struct(">7h")
IV, IW, ITHETA, ITHETA_RATE = 3, 4, 5, 6


# ----------------------------------------------------------------- motion at the mount
# The Python statement of the IMU kinematics of docs/model.md §5.2: the world computes
# them in C (twip_world.c, imu_sense); tests/sim/test_sensors.py checks one against the other.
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
    MPU-6050's registers; the world's C model rounds the same way)."""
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
