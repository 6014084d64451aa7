"""The MPU-6050 as a register-level device model (for the ``realistic`` world).

The firmware talks to it through ``i2c_write`` / ``i2c_read`` exactly as to the
real part; the simulation feeds it the physical specific force and angular
rate at the mount point (body axes, ``hil_sim.sensors.specific_force_body`` /
``body_angular_velocity``) through ``update``. Numbers are from
the InvenSense datasheet PS-MPU-6000A rev 3.4 and the
register map RM-MPU-6000A rev 4.2::

    dev = Mpu6050Device(seed=0)                     # one simulated unit
    dev.i2c_write(0x6B, b"\\x01")                    # wake, PLL on gyro X
    dev.i2c_write(0x19, bytes([0, 3, 0x08, 0x08]))  # 1 kHz, DLPF 3, +-500 dps, +-4 g
    dev.update(t_s, f_body_mps2, omega_body_radps)  # at the plant rate (>= 1 kHz)
    raw = dev.i2c_read(0x3B, 14)                    # the burst the board delivers

Register behaviour (RM p.8 reset values, §1.2):

* Power-on / DEVICE_RESET: every register 0x00 except PWR_MGMT_1 = 0x40 (SLEEP)
  and WHO_AM_I = 0x68 (``who_am_i=`` makes a wrong part for fault tests). The
  part powers up asleep: the data registers 0x3B..0x48 stay 0 until woken.
* Reads and writes auto-increment the register address (wrapping 0x7F -> 0x00).
  Writes to read-only registers (INT_STATUS, the data registers, FIFO_COUNT,
  WHO_AM_I, ...) and to unmapped addresses are acknowledged and ignored.
  Register addresses 0x80..0xFF are not acknowledged (``False`` / ``None``).
* PWR_MGMT_1 0x6B: DEVICE_RESET (bit 7) restores the reset values at once and
  reads back 0 (self-clearing; the real part needs ~100 ms, not modelled; the
  rest of that write is dropped). SLEEP (bit 6) stops sampling. CLKSEL (bits
  2:0) 0..3 run the sample clock (internal 8 MHz or gyro PLL); 4/5 select an
  external clock this board has not got and 6 (reserved) / 7 stop the clock, so
  no new samples. TEMP_DIS (bit 3) freezes TEMP_OUT. CYCLE (bit 5) and
  PWR_MGMT_2 standby bits are stored but not modelled.
* CONFIG 0x1A DLPF_CFG (bits 2:0): bandwidth / group delay per the table
  below; 7 (reserved) behaves as 0. EXT_SYNC_SET is ignored.
* SMPLRT_DIV 0x19: sample rate = gyro output rate / (1 + SMPLRT_DIV), the gyro
  output rate being 8 kHz with DLPF_CFG = 0 or 7 and 1 kHz otherwise (RM p.12);
  the accel path always samples at 1 kHz (above 1 kHz the same accel sample
  repeats). The data registers change only at that sample rate.
* GYRO_CONFIG 0x1B / ACCEL_CONFIG 0x1C: FS_SEL / AFS_SEL in bits 4:3
  (+-250/500/1000/2000 deg/s = 131/65.5/32.8/16.4 LSB/(deg/s); +-2/4/8/16 g =
  16384/8192/4096/2048 LSB/g, PS p.12-13). The self-test bits 7:5 are stored,
  self-test response is not modelled.
* INT_ENABLE 0x38 bit 0 DATA_RDY_EN: while set, every data-register update sets
  INT_STATUS 0x3A bit 0 (DATA_RDY); reading INT_STATUS clears it (any read
  clears it when INT_PIN_CFG 0x37 bit 4 INT_RD_CLEAR is set).
* Data 0x3B..0x48: ACCEL_X/Y/Z, TEMP, GYRO_X/Y/Z, big-endian int16, two's
  complement; TEMP_OUT = (T - 36.53) * 340 (RM §4.18). Values are rounded to the
  nearest LSB and saturate at -32768 / +32767 (16-bit ADC, PS p.13). A burst is
  always one sampling instant (reads happen between ``update`` calls).
* SIGNAL_PATH_RESET 0x68 (bits 2:0) and USER_CTRL 0x6A bit 0 (SIG_COND_RESET,
  which also clears the data registers) restart the filters; both self-clear.
  FIFO, I2C master and the DMP are not modelled (FIFO_COUNT reads 0, writes to
  FIFO_R_W are dropped).

Signal model (``ideal=False``), per axis::

    out = M (DLPF(truth)) + offset + noise,   M = I + diag(scale) + cross

* DLPF: a pure delay D (linear interpolation between samples) followed by a
  first-order low-pass with ramp lag tau (y += T/(tau+T) (x - y), whose
  steady-state ramp lag is exactly tau); tau = 1/(2 pi BW) of the table and
  D = delay - tau, so a ramp comes out late by the table's group delay. For
  DLPF_CFG 5 and 6 a first-order filter at the nominal BW would already lag
  more than the table (15.9 > 13.4 ms, 31.8 > 18.6 ms); there tau = the table
  delay and D = 0, i.e. the signal bandwidth is 11.9 / 8.6 Hz (gyro) instead of
  10 / 5 Hz. Accel DLPF_CFG 0 has 0 ms delay in the table: no filter.
  The filters run at the internal sample clock (1 kHz, gyro 8 kHz with the DLPF
  off), whatever the ``update`` cadence: inputs between two ``update`` calls
  are interpolated linearly. After a wake or reset the filters start in steady
  state on the first input (no start-up transient; the 30 ms ZRO settling of
  PS p.12 is not modelled).
* Noise: white with the datasheet densities (gyro 0.005 deg/s/sqrt(Hz), accel
  400 ug/sqrt(Hz), PS p.12-13) through a first-order low-pass at the table's
  nominal bandwidth, so sigma = ND sqrt(pi/2 BW) (§1.5: 0.041 deg/s and 3.2 mg at
  DLPF 3). It is drawn as the exact discretisation of that continuous process
  (AR(1), a = exp(-T/tau_n)), pre-generated in numpy blocks.
* Per-unit errors, drawn once from the seed (all overridable):
  gyro ZRO N(0, 2 deg/s) per axis, clipped to the +-20 deg/s tolerance (PS p.12).
  The datasheet's +-20 deg/s is a worst-case bound on initial tolerance; a
  typical unit sits at a few deg/s, so sigma = 2 deg/s makes calibration
  indispensable (2 deg/s integrates to 0.6 deg of tilt in 0.3 s) while keeping
  the worst case reachable with ``gyro_bias_dps=``. Accel zero-g offset
  N(0, 20 mg) X/Y, N(0, 30 mg) Z, clipped to +-50 / +-80 mg (PS p.13). Scale
  error N(0, 1 %) clipped to +-3 % (PS p.12-13 sensitivity tolerance).
  Cross-axis N(0, 0.5 %) clipped to +-2 % (PS p.12-13).
  Not modelled: temperature drift, nonlinearity, linear-acceleration
  sensitivity of the gyro, supply sensitivity.

``ideal=True`` (the paper profile): no noise, no per-unit errors, no DLPF
filter or delay: the data registers hold exactly what
``hil_sim.sensors.encode_mpu6050`` gives for the last input and the configured
ranges (still only at the configured sample rate). Explicit overrides still
apply on top of ``ideal`` (e.g. ``ideal=True, gyro_bias_dps=(0, 1, 0)``).

Faults: ``set_fault(bus_dead=True)`` -> every read returns None and every write
False (the device keeps running); ``set_fault(stuck=True)`` -> the data
registers freeze at their current contents (sampling and DATA_RDY go on).
"""
from __future__ import annotations

import collections
import math
import struct
from typing import NamedTuple, Sequence

import numpy as np

try:                                   # the compiled world core (setup.py)
    from ._simcore import ffi as _cffi, lib as _clib
    _CDATA = _cffi.CData
except ImportError:                    # pragma: no cover - an unbuilt checkout
    _cffi = _clib = _CDATA = None
from .sensors import (ACCEL_LSB_PER_G, G0_MPS2, GYRO_LSB_PER_DPS, H_IMU_DEFAULT_M,
                      MPU6050_TEMP_LSB_PER_C, MPU6050_TEMP_OFFSET_C, to_int16,
                      body_angular_velocity, specific_force_body)

# ----------------------------------------------------------------- register map
REG_SELF_TEST_X = 0x0D
REG_SMPLRT_DIV = 0x19
REG_CONFIG = 0x1A
REG_GYRO_CONFIG = 0x1B
REG_ACCEL_CONFIG = 0x1C
REG_FIFO_EN = 0x23
REG_INT_PIN_CFG = 0x37
REG_INT_ENABLE = 0x38
REG_INT_STATUS = 0x3A
REG_ACCEL_XOUT_H = 0x3B
REG_TEMP_OUT_H = 0x41
REG_GYRO_XOUT_H = 0x43
REG_GYRO_ZOUT_L = 0x48
REG_SIGNAL_PATH_RESET = 0x68
REG_USER_CTRL = 0x6A
REG_PWR_MGMT_1 = 0x6B
REG_PWR_MGMT_2 = 0x6C
REG_FIFO_COUNTH = 0x72
REG_FIFO_R_W = 0x74
REG_WHO_AM_I = 0x75

BURST_LEN = 14
WHO_AM_I_DEFAULT = 0x68
PWR_MGMT_1_RESET = 0x40

PWR1_DEVICE_RESET = 0x80
PWR1_SLEEP = 0x40
PWR1_TEMP_DIS = 0x08
PWR1_CLKSEL_MASK = 0x07
INT_DATA_RDY = 0x01
INT_PIN_CFG_RD_CLEAR = 0x10
USER_CTRL_SIG_COND_RESET = 0x01

#: registers a write reaches (RM p.8: R/W or W); all others ignore writes
WRITABLE_REGISTERS = frozenset(
    list(range(0x0D, 0x11)) + list(range(0x19, 0x1D)) + [REG_FIFO_EN]
    + list(range(0x24, 0x36)) + [REG_INT_PIN_CFG, REG_INT_ENABLE]
    + list(range(0x63, 0x68)) + [REG_SIGNAL_PATH_RESET, 0x69, REG_USER_CTRL,
                                 REG_PWR_MGMT_1, REG_PWR_MGMT_2])
# FIFO_R_W (0x74) feeds the FIFO, which is not modelled: writes are dropped.

#: DLPF_CFG -> (accel BW Hz, accel delay s, gyro BW Hz, gyro delay s, gyro output rate Hz)
#: (register map RM-MPU-6000A, CONFIG table); 7 is reserved and behaves as 0.
DLPF_TABLE = {
    0: (260.0, 0.0e-3, 256.0, 0.98e-3, 8000.0),
    1: (184.0, 2.0e-3, 188.0, 1.9e-3, 1000.0),
    2: (94.0, 3.0e-3, 98.0, 2.8e-3, 1000.0),
    3: (44.0, 4.9e-3, 42.0, 4.8e-3, 1000.0),
    4: (21.0, 8.5e-3, 20.0, 8.3e-3, 1000.0),
    5: (10.0, 13.8e-3, 10.0, 13.4e-3, 1000.0),
    6: (5.0, 19.0e-3, 5.0, 18.6e-3, 1000.0),
}
DLPF_TABLE[7] = DLPF_TABLE[0]

#: the internal time base: 8 kHz ticks (the fastest gyro clock)
BASE_RATE_HZ = 8000
ACCEL_RATE_HZ = 1000
_ACC_EVERY = BASE_RATE_HZ // ACCEL_RATE_HZ

GYRO_NOISE_DPS_RTHZ = 0.005       # PS p.12
ACCEL_NOISE_UG_RTHZ = 400.0       # PS p.13
GYRO_ZRO_SIGMA_DPS = 2.0          # assumption against the +-20 deg/s worst case
GYRO_ZRO_LIMIT_DPS = 20.0         # PS p.12
ACCEL_OFFSET_SIGMA_MG = (20.0, 20.0, 30.0)
ACCEL_OFFSET_LIMIT_MG = (50.0, 50.0, 80.0)   # PS p.13
SCALE_SIGMA = 0.01
SCALE_LIMIT = 0.03                # PS p.12-13
CROSS_SIGMA = 0.005
CROSS_LIMIT = 0.02                # PS p.12-13

_BE7 = struct.Struct(">7h")
_BE1 = struct.Struct(">h")
_DEG = math.pi / 180.0
_NOISE_BLOCK = 4096


class Mpu6050Unit(NamedTuple):
    """The per-unit errors of one simulated part (SI units, fractions)."""
    gyro_bias_radps: tuple          #: ZRO per axis
    accel_offset_mps2: tuple        #: zero-g offset per axis
    gyro_matrix: tuple              #: 3x3 rows: I + diag(scale) + cross
    accel_matrix: tuple


#: override name -> default (non-ideal). None = drawn per unit from the seed.
OVERRIDES = {
    "gyro_noise_dps_rthz": GYRO_NOISE_DPS_RTHZ,
    "accel_noise_ug_rthz": ACCEL_NOISE_UG_RTHZ,
    "gyro_bias_sigma_dps": GYRO_ZRO_SIGMA_DPS,
    "gyro_bias_dps": None,              # 3 values [deg/s]
    "accel_offset_sigma_mg": ACCEL_OFFSET_SIGMA_MG,   # 1 or 3 values
    "accel_offset_mg": None,            # 3 values [mg]
    "scale_sigma": SCALE_SIGMA,
    "gyro_scale_error": None,           # 3 fractions
    "accel_scale_error": None,          # 3 fractions
    "cross_axis_sigma": CROSS_SIGMA,
    "gyro_cross_axis": None,            # 3x3 fractions (diagonal ignored)
    "accel_cross_axis": None,
    "dlpf_filter": True,                # False: no DLPF delay/filter on the signal
    "temp_c": 25.0,
}
_IDEAL = {"gyro_noise_dps_rthz": 0.0, "accel_noise_ug_rthz": 0.0, "gyro_bias_sigma_dps": 0.0,
          "accel_offset_sigma_mg": 0.0, "scale_sigma": 0.0, "cross_axis_sigma": 0.0,
          "dlpf_filter": False}


# ----------------------------------------------------------------- validation
def _num(name, x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _nonneg(name, x) -> float:
    x = _num(name, x)
    if x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {x!r}")
    return x


def _vec3(name, v, lo=None, hi=None) -> tuple:
    try:
        vals = tuple(v)
    except TypeError:
        raise ValueError(f"{name} must be 3 numbers, got {v!r}") from None
    if len(vals) != 3:
        raise ValueError(f"{name} must be 3 numbers, got {v!r}")
    out = tuple(_num(name, c) for c in vals)
    if lo is not None and any(not lo[i] <= out[i] <= hi[i] for i in range(3)):
        raise ValueError(f"{name} = {out} outside [{lo}, {hi}]")
    return out


def _sigma3(name, v) -> tuple:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = (v, v, v)
    out = _vec3(name, v)
    if any(c < 0.0 for c in out):
        raise ValueError(f"{name} must be >= 0, got {out}")
    return out


def _mat3(name, m, lim) -> tuple:
    try:
        rows = [tuple(r) for r in m]
    except TypeError:
        raise ValueError(f"{name} must be a 3x3 matrix, got {m!r}") from None
    if len(rows) != 3 or any(len(r) != 3 for r in rows):
        raise ValueError(f"{name} must be a 3x3 matrix, got {m!r}")
    out = tuple(tuple(0.0 if i == j else _num(name, rows[i][j]) for j in range(3))
                for i in range(3))
    if any(abs(c) > lim for r in out for c in r):
        raise ValueError(f"{name} entries must be within +-{lim}")
    return out


def _clipped_normal(rng, sigma, limit) -> float:
    return float(np.clip(rng.normal(0.0, sigma), -limit, limit)) if sigma > 0.0 else 0.0


class _Filter:
    """Pure delay (linear interpolation) + first-order low-pass, 3 channels."""

    __slots__ = ("n", "f", "alpha", "buf", "y", "plain")

    def __init__(self, bw_hz: float, delay_s: float, rate_hz: float, enabled: bool) -> None:
        T = 1.0 / rate_hz
        if not enabled or delay_s <= 0.0:
            tau, d = 0.0, 0.0
        else:
            tau_n = 1.0 / (2.0 * math.pi * bw_hz)
            tau, d = (tau_n, delay_s - tau_n) if tau_n <= delay_s else (delay_s, 0.0)
        ds = d / T
        self.n = int(math.floor(ds + 1e-9))
        self.f = max(0.0, ds - self.n)
        self.alpha = T / (tau + T)
        self.plain = self.n == 0 and self.f == 0.0 and self.alpha == 1.0
        self.buf = collections.deque(maxlen=self.n + 2)
        self.y = None

    def carry(self, old: "_Filter") -> None:
        """Continue from another filter's output (a DLPF_CFG change mid-run)."""
        if old.y is not None:
            y = tuple(old.y)
            for _ in range(self.n + 2):
                self.buf.append(y)
            self.y = list(y)

    def run(self, xs, off: int, n: int, emit_j: int):
        """``n`` steps on ``xs[6 j + off : 6 j + off + 3]`` (the filter has an
        output already); returns the output after step ``emit_j`` (a tuple;
        None for -1). The same arithmetic as ``n`` calls of :meth:`step`."""
        y = self.y
        out = None
        if self.plain:
            o = 6 * (n - 1) + off
            y[0], y[1], y[2] = xs[o], xs[o + 1], xs[o + 2]
            if emit_j >= 0:
                o = 6 * emit_j + off
                out = (xs[o], xs[o + 1], xs[o + 2])
            return out
        buf, nn, f, al = self.buf, self.n, self.f, self.alpha
        g = 1.0 - f
        y0, y1, y2 = y
        for j in range(n):
            o = 6 * j + off
            buf.append((xs[o], xs[o + 1], xs[o + 2]))
            if f == 0.0:
                x0, x1, x2 = buf[-1 - nn]
            else:
                a, b = buf[-1 - nn], buf[-2 - nn]
                x0 = g * a[0] + f * b[0]
                x1 = g * a[1] + f * b[1]
                x2 = g * a[2] + f * b[2]
            y0 += al * (x0 - y0)
            y1 += al * (x1 - y1)
            y2 += al * (x2 - y2)
            if j == emit_j:
                out = (y0, y1, y2)
        y[0], y[1], y[2] = y0, y1, y2
        return out

    def step(self, x0: float, x1: float, x2: float) -> list:
        y = self.y
        if self.plain:
            if y is None:
                self.y = y = [x0, x1, x2]
            else:
                y[0] = x0
                y[1] = x1
                y[2] = x2
            return y
        buf = self.buf
        if y is None:
            for _ in range(self.n + 2):
                buf.append((x0, x1, x2))
            self.y = [x0, x1, x2]
            return self.y
        buf.append((x0, x1, x2))
        n, f = self.n, self.f
        if f == 0.0:
            x0, x1, x2 = buf[-1 - n]
        else:
            a, b = buf[-1 - n], buf[-2 - n]
            g = 1.0 - f
            x0 = g * a[0] + f * b[0]
            x1 = g * a[1] + f * b[1]
            x2 = g * a[2] + f * b[2]
        al = self.alpha
        y[0] += al * (x0 - y[0])
        y[1] += al * (x1 - y[1])
        y[2] += al * (x2 - y[2])
        return y


class _CFilter:
    """:class:`_Filter` with its state in the compiled core
    (``twip_sim_dlpf_t``): the same arithmetic, bit for bit, and ``run`` over a
    whole block in one call."""

    __slots__ = ("n", "f", "alpha", "plain", "c", "_out")

    def __init__(self, bw_hz: float, delay_s: float, rate_hz: float, enabled: bool) -> None:
        ref = _Filter(bw_hz, delay_s, rate_hz, enabled)
        self.n, self.f, self.alpha, self.plain = ref.n, ref.f, ref.alpha, ref.plain
        if self.n > _clib.TWIP_SIM_DLPF_MAXN:
            raise ValueError(f"DLPF delay of {self.n} samples exceeds the core's "
                             f"{_clib.TWIP_SIM_DLPF_MAXN}")
        c = _cffi.new("twip_sim_dlpf_t *")
        c.n, c.f, c.alpha, c.plain = self.n, self.f, self.alpha, int(self.plain)
        self.c = c
        self._out = _cffi.new("double[3]")

    @property
    def y(self):
        c = self.c
        return [c.y[0], c.y[1], c.y[2]] if c.has_y else None

    @y.setter
    def y(self, value) -> None:
        if value is None:
            self.c.has_y = 0
        else:
            self.c.y[0:3] = value
            self.c.has_y = 1

    def carry(self, old) -> None:
        _clib.twip_sim_dlpf_carry(self.c, old.c)

    def step(self, x0: float, x1: float, x2: float) -> list:
        c = self.c
        _clib.twip_sim_dlpf_step(c, x0, x1, x2)
        y = c.y
        return [y[0], y[1], y[2]]

    def run(self, xs, off: int, n: int, emit_j: int):
        o = self._out
        _clib.twip_sim_dlpf_run(self.c, xs, off, n, emit_j, o)
        return (o[0], o[1], o[2]) if emit_j >= 0 else None


_ZERO3 = (0.0, 0.0, 0.0)
_IN_BLOCK = object()    # "in the compiled block struct" (Mpu6050Device._resolve_block)


class _Noise:
    """3-channel stationary AR(1): first-order low-passed white noise sampled at
    ``rate_hz`` (exact discretisation, a = exp(-2 pi BW / rate)), stationary
    sigma per channel; drawn from numpy in blocks."""

    __slots__ = ("rng", "a", "sigma", "block", "cblock", "i", "last", "compiled")

    def __init__(self, rng, compiled: bool = True) -> None:
        self.rng = rng
        self.compiled = compiled and _clib is not None
        self.a = 0.0
        self.sigma = 0.0
        self.block = None
        self.cblock = None
        self.i = 0
        self.last = None

    def configure(self, sigma: float, bw_hz: float, rate_hz: float) -> None:
        self.sigma = sigma
        self.a = math.exp(-2.0 * math.pi * bw_hz / rate_hz)
        self.block = None

    def _refill(self) -> None:
        s, a = self.sigma, self.a
        w = self.rng.standard_normal((_NOISE_BLOCK, 3)) * (s * math.sqrt(1.0 - a * a))
        if self.last is None:
            y0, y1, y2 = (self.rng.standard_normal(3) * s).tolist()
        else:
            y0, y1, y2 = self.last
        if self.compiled:
            # the same recursion in C over the whole block (bit-identical); the
            # block stays a C array, read three doubles at a time
            w = np.ascontiguousarray(w)
            y = _cffi.new("double[3]", [y0, y1, y2])
            cb = _cffi.cast("double *", _cffi.from_buffer(w))
            _clib.twip_sim_ar1(cb, _NOISE_BLOCK, a, y)
            self.block = w
            self.cblock = cb
            self.last = (y[0], y[1], y[2])
            self.i = 0
            return
        self.cblock = None
        w = w.tolist()
        out = []
        app = out.append
        for w0, w1, w2 in w:
            y0 = a * y0 + w0
            y1 = a * y1 + w1
            y2 = a * y2 + w2
            app((y0, y1, y2))
        self.block = out
        self.last = (y0, y1, y2)
        self.i = 0

    def take(self, n: int, j: int) -> tuple:
        """Advance by ``n`` values (as ``n`` calls of :meth:`next`); returns
        (value ``j`` of them or None for -1, the last of them)."""
        if self.sigma == 0.0:
            return (_ZERO3 if j >= 0 else None), _ZERO3
        i = self.i
        cb = self.cblock
        if self.block is not None and cb is not None and i + n <= _NOISE_BLOCK:
            self.i = i + n
            o = 3 * (i + n - 1)
            last = (cb[o], cb[o + 1], cb[o + 2])
            if j < 0:
                return None, last
            o = 3 * (i + j)
            return (cb[o], cb[o + 1], cb[o + 2]), last
        vals = [self.next() for _ in range(n)]
        return (vals[j] if j >= 0 else None), vals[-1]

    def next(self):
        if self.sigma == 0.0:
            return _ZERO3
        i = self.i
        if self.block is None or i >= _NOISE_BLOCK:
            self._refill()
            i = 0
        self.i = i + 1
        cb = self.cblock
        if cb is not None:
            o = 3 * i
            return (cb[o], cb[o + 1], cb[o + 2])
        return self.block[i]


# ----------------------------------------------------------------- the device
class Mpu6050Device:
    """One simulated MPU-6050 on the board's I2C bus (see the module docstring).

    ``unit`` holds the per-unit errors drawn from ``seed``; ``config`` the
    resolved overrides (names and defaults: ``OVERRIDES``).
    """

    OVERRIDES = OVERRIDES

    def __init__(self, *, seed: int | None = 0, ideal: bool = False,
                 h_imu_m: float = H_IMU_DEFAULT_M, who_am_i: int = WHO_AM_I_DEFAULT,
                 compiled: bool = True, **overrides) -> None:
        if not isinstance(ideal, bool):
            raise ValueError(f"ideal must be a bool, got {ideal!r}")
        if not isinstance(compiled, bool):
            raise ValueError(f"compiled must be a bool, got {compiled!r}")
        #: use the compiled core (hil_sim._simcore) when built; False: pure Python
        #: (the same numbers; the benchmark tools/bench/pyref_loop.py uses it for its all-Python loop)
        self.compiled = compiled and _clib is not None
        if isinstance(who_am_i, bool) or not isinstance(who_am_i, int) or not 0 <= who_am_i <= 255:
            raise ValueError(f"who_am_i must be an int 0..255, got {who_am_i!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        unknown = set(overrides) - set(OVERRIDES)
        if unknown:
            raise ValueError(f"unknown MPU-6050 override(s) {sorted(unknown)}; "
                             f"known: {sorted(OVERRIDES)}")
        cfg = dict(OVERRIDES)
        if ideal:
            cfg.update(_IDEAL)
        cfg.update(overrides)
        self.seed = seed
        self.ideal = ideal
        self.h_imu_m = _nonneg("h_imu_m", h_imu_m)
        self.who_am_i = who_am_i
        self.config = cfg
        self.gyro_noise_radps_rthz = _nonneg("gyro_noise_dps_rthz", cfg["gyro_noise_dps_rthz"]) * _DEG
        self.accel_noise_mps2_rthz = (_nonneg("accel_noise_ug_rthz", cfg["accel_noise_ug_rthz"])
                                      * 1e-6 * G0_MPS2)
        if not isinstance(cfg["dlpf_filter"], bool):
            raise ValueError("dlpf_filter must be a bool")
        self.dlpf_filter = cfg["dlpf_filter"]
        self.temp_c = _num("temp_c", cfg["temp_c"])
        if not -40.0 <= self.temp_c <= 85.0:
            raise ValueError(f"temp_c must be within the operating range -40..85, got {self.temp_c}")
        self._temp_raw = to_int16((self.temp_c - MPU6050_TEMP_OFFSET_C) * MPU6050_TEMP_LSB_PER_C)
        ss = np.random.SeedSequence(seed)
        unit_ss, noise_ss = ss.spawn(2)
        self.unit = self._draw_unit(np.random.default_rng(unit_ss), cfg)
        noise_rng = np.random.default_rng(noise_ss)
        self._gnoise = _Noise(noise_rng, self.compiled)
        self._anoise = _Noise(noise_rng, self.compiled)
        self._identity = (self.unit.gyro_matrix == _I3 and self.unit.accel_matrix == _I3)
        self._ma = tuple(c for row in self.unit.accel_matrix for c in row)
        self._mg = tuple(c for row in self.unit.gyro_matrix for c in row)
        self._cunit = self._cblk = None
        if self.compiled:                 # the compiled fast path (update_block, _emit)
            cu = _cffi.new("twip_sim_mpu_unit_t *")
            cu.identity = int(self._identity)
            cu.ma[0:9], cu.mg[0:9] = self._ma, self._mg
            cu.ao[0:3], cu.gb[0:3] = self.unit.accel_offset_mps2, self.unit.gyro_bias_radps
            self._cunit, self._cblk = cu, _cffi.new("twip_sim_mpu_block_t *")
            self._out14 = _cffi.new("unsigned char[14]")
            self._out14_buf = _cffi.buffer(self._out14)
        self.registers = bytearray(128)
        self.bus_dead = False
        self.stuck = False
        self._n = -1                 # last processed 8 kHz base tick
        self._t_prev = None
        self._x_prev = None
        self._power_on()

    # ------------------------------------------------------------- unit draw
    @staticmethod
    def _draw_unit(rng, cfg) -> Mpu6050Unit:
        gs = _nonneg("gyro_bias_sigma_dps", cfg["gyro_bias_sigma_dps"])
        draws_gb = [_clipped_normal(rng, gs, GYRO_ZRO_LIMIT_DPS) for _ in range(3)]
        asg = _sigma3("accel_offset_sigma_mg", cfg["accel_offset_sigma_mg"])
        draws_ao = [_clipped_normal(rng, asg[i], ACCEL_OFFSET_LIMIT_MG[i]) for i in range(3)]
        ss = _nonneg("scale_sigma", cfg["scale_sigma"])
        draws_gsc = [_clipped_normal(rng, ss, SCALE_LIMIT) for _ in range(3)]
        draws_asc = [_clipped_normal(rng, ss, SCALE_LIMIT) for _ in range(3)]
        cs = _nonneg("cross_axis_sigma", cfg["cross_axis_sigma"])
        draws_gc = [[0.0 if i == j else _clipped_normal(rng, cs, CROSS_LIMIT) for j in range(3)]
                    for i in range(3)]
        draws_ac = [[0.0 if i == j else _clipped_normal(rng, cs, CROSS_LIMIT) for j in range(3)]
                    for i in range(3)]
        # explicit values replace the draws (the draws still happen: the other
        # parameters of a seed do not change when one is overridden)
        lim = GYRO_ZRO_LIMIT_DPS
        gb = draws_gb if cfg["gyro_bias_dps"] is None else _vec3(
            "gyro_bias_dps", cfg["gyro_bias_dps"], (-lim,) * 3, (lim,) * 3)
        ao = draws_ao if cfg["accel_offset_mg"] is None else _vec3(
            "accel_offset_mg", cfg["accel_offset_mg"],
            tuple(-c for c in ACCEL_OFFSET_LIMIT_MG), ACCEL_OFFSET_LIMIT_MG)
        sl = (-0.5,) * 3, (0.5,) * 3
        gsc = draws_gsc if cfg["gyro_scale_error"] is None else _vec3(
            "gyro_scale_error", cfg["gyro_scale_error"], *sl)
        asc = draws_asc if cfg["accel_scale_error"] is None else _vec3(
            "accel_scale_error", cfg["accel_scale_error"], *sl)
        gc = draws_gc if cfg["gyro_cross_axis"] is None else _mat3(
            "gyro_cross_axis", cfg["gyro_cross_axis"], 0.5)
        ac = draws_ac if cfg["accel_cross_axis"] is None else _mat3(
            "accel_cross_axis", cfg["accel_cross_axis"], 0.5)

        def mat(sc, cr):
            return tuple(tuple((1.0 + sc[i] if i == j else 0.0) + cr[i][j] for j in range(3))
                         for i in range(3))

        return Mpu6050Unit(tuple(c * _DEG for c in gb), tuple(c * 1e-3 * G0_MPS2 for c in ao),
                           mat(gsc, gc), mat(asc, ac))

    # ------------------------------------------------------------- state
    def _power_on(self) -> None:
        self._afilt = self._gfilt = None
        r = self.registers
        r[:] = bytes(128)
        r[REG_PWR_MGMT_1] = PWR_MGMT_1_RESET
        r[REG_WHO_AM_I] = self.who_am_i
        self._reconfigure()

    def _reconfigure(self) -> None:
        """(Re)build the filters and noise for the current CONFIG register."""
        cfg = self.registers[REG_CONFIG] & 0x07
        abw, adl, gbw, gdl, grate = DLPF_TABLE[cfg]
        self._dlpf_cfg = cfg
        self._gyro_every = int(BASE_RATE_HZ // grate)
        F = _CFilter if self.compiled else _Filter
        af = F(abw, adl, ACCEL_RATE_HZ, self.dlpf_filter)
        gf = F(gbw, gdl, grate, self.dlpf_filter)
        if getattr(self, "_afilt", None) is not None:
            af.carry(self._afilt)      # a CONFIG change keeps the filtered values
            gf.carry(self._gfilt)
        self._afilt, self._gfilt = af, gf
        self._gnoise.configure(self.gyro_noise_radps_rthz * math.sqrt(math.pi / 2.0 * gbw),
                               gbw, grate)
        self._anoise.configure(self.accel_noise_mps2_rthz * math.sqrt(math.pi / 2.0 * abw),
                               abw, float(ACCEL_RATE_HZ))
        if af.y is None:
            self._acc_out = None
        self._acc_noise = _ZERO3

    def _restart_filters(self) -> None:
        self._afilt.y = None
        self._gfilt.y = None
        self._acc_out = None

    def reset(self) -> None:
        """Power cycle: reset values, filters restarted (per-unit errors kept)."""
        self._power_on()

    def set_fault(self, bus_dead: bool = False, stuck: bool = False) -> None:
        """Fault hooks: a dead bus (no ACK) and/or frozen data registers."""
        if not isinstance(bus_dead, bool) or not isinstance(stuck, bool):
            raise ValueError("set_fault flags must be bools")
        self.bus_dead = bus_dead
        self.stuck = stuck

    # ------------------------------------------------------------- views
    @property
    def dlpf_cfg(self) -> int:
        return self._dlpf_cfg

    @property
    def gyro_output_rate_hz(self) -> float:
        return DLPF_TABLE[self._dlpf_cfg][4]

    @property
    def sample_rate_hz(self) -> float:
        """Gyro output rate / (1 + SMPLRT_DIV): the data-register update rate."""
        return self.gyro_output_rate_hz / (1 + self.registers[REG_SMPLRT_DIV])

    @property
    def gyro_fs_sel(self) -> int:
        return (self.registers[REG_GYRO_CONFIG] >> 3) & 3

    @property
    def accel_fs_sel(self) -> int:
        return (self.registers[REG_ACCEL_CONFIG] >> 3) & 3

    @property
    def running(self) -> bool:
        """Awake with a running sample clock (CLKSEL 0..3)."""
        p = self.registers[REG_PWR_MGMT_1]
        return not (p & PWR1_SLEEP) and (p & PWR1_CLKSEL_MASK) <= 3

    def burst(self) -> bytes:
        """The 14 data bytes 0x3B..0x48 as they are (no bus, no side effects)."""
        return bytes(self.registers[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN])

    # ------------------------------------------------------------- I2C
    def i2c_write(self, reg: int, data) -> bool:
        """Write bytes from ``reg`` on, auto-incrementing. False = NACK (bus dead
        or a register address above 0x7F)."""
        if self.bus_dead:
            return False
        if isinstance(reg, bool) or not isinstance(reg, int) or not 0 <= reg <= 0xFF:
            raise ValueError(f"register address must be an int 0..255, got {reg!r}")
        if reg > 0x7F:
            return False
        try:
            if isinstance(data, (int, str)):
                raise TypeError
            vals = bytes(data)
        except (TypeError, ValueError):
            raise ValueError(f"data must be bytes (values 0..255), got {data!r}") from None
        r = self.registers
        for k, b in enumerate(vals):
            a = (reg + k) & 0x7F
            if a not in WRITABLE_REGISTERS:
                continue
            if a == REG_PWR_MGMT_1:
                if b & PWR1_DEVICE_RESET:
                    self._power_on()
                    return True
                was_running = self.running
                r[a] = b
                if not was_running and self.running:
                    self._restart_filters()
            elif a == REG_CONFIG:
                old = r[a] & 0x07
                r[a] = b
                if (b & 0x07) != old:
                    self._reconfigure()
            elif a == REG_SIGNAL_PATH_RESET:
                if b & 0x07:
                    self._restart_filters()
                r[a] = 0
            elif a == REG_USER_CTRL:
                r[a] = b & ~USER_CTRL_SIG_COND_RESET & 0xFF
                if b & USER_CTRL_SIG_COND_RESET:
                    self._restart_filters()
                    r[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN] = bytes(BURST_LEN)
            else:
                r[a] = b
        return True

    def i2c_read(self, reg: int, n: int) -> bytes | None:
        """Read ``n`` bytes from ``reg`` on, auto-incrementing (wrapping at 0x7F).
        None = bus dead or a register address above 0x7F."""
        if self.bus_dead:
            return None
        r = self.registers
        if (type(reg) is int and type(n) is int and REG_INT_STATUS < reg and 0 < n
                and reg + n <= 0x80):
            # fast path (the per-tick burst): inside 0x3B..0x7F, INT_STATUS not read
            if r[REG_INT_PIN_CFG] & INT_PIN_CFG_RD_CLEAR:
                r[REG_INT_STATUS] &= ~INT_DATA_RDY & 0xFF
            return bytes(r[reg:reg + n])
        if isinstance(reg, bool) or not isinstance(reg, int) or not 0 <= reg <= 0xFF:
            raise ValueError(f"register address must be an int 0..255, got {reg!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 256:
            raise ValueError(f"read length must be an int 0..256, got {n!r}")
        if reg > 0x7F:
            return None
        r = self.registers
        if reg + n <= 0x80:
            out = bytes(r[reg:reg + n])
        else:
            out = bytes(r[(reg + k) & 0x7F] for k in range(n))
        covers = (reg <= REG_INT_STATUS < reg + n
                  or (reg + n > 0x80 and REG_INT_STATUS < reg + n - 0x80))
        if n and (covers or r[REG_INT_PIN_CFG] & INT_PIN_CFG_RD_CLEAR):
            r[REG_INT_STATUS] &= ~INT_DATA_RDY & 0xFF
        return out

    # ------------------------------------------------------------- physics
    def update_state(self, t_s: float, state: Sequence[float], acc: Sequence[float],
                     g_mps2: float = G0_MPS2) -> None:
        """``update`` from the plant's 9-state and accelerations (sensors.py helpers)."""
        self.update(t_s, specific_force_body(state, acc, self.h_imu_m, g_mps2),
                    body_angular_velocity(state))

    def update(self, t_s: float, specific_force_body_mps2: Sequence[float],
               omega_body_radps: Sequence[float]) -> None:
        """Advance the internal sampling to ``t_s`` with the physical values at
        that instant (mount point, body axes). Samples due between the previous
        call and this one see the inputs interpolated linearly in time."""
        fx, fy, fz = specific_force_body_mps2
        wx, wy, wz = omega_body_radps
        try:
            ok = math.isfinite(fx + fy + fz + wx + wy + wz + t_s)
        except TypeError:
            ok = False
        if not ok:
            raise ValueError("MPU-6050 update: time and inputs must be finite numbers")
        t_prev = self._t_prev
        if t_prev is not None and t_s < t_prev:
            raise ValueError(f"MPU-6050 update: time went backwards ({t_s} < {t_prev})")
        x = (fx, fy, fz, wx, wy, wz)
        n_target = math.floor(t_s * BASE_RATE_HZ + 1e-6)
        n0 = self._n
        if (n_target > n0 and self._gyro_every == _ACC_EVERY and not n_target & 7
                and n_target - n0 <= 8 and abs(n_target * (1.0 / BASE_RATE_HZ) - t_s) < 1e-9
                and self.running and self._afilt.y is not None):
            # fast path: exactly one 1 kHz sample, at t_s itself
            self._acc_out = a = self._afilt.step(fx, fy, fz)
            self._acc_noise = an = self._anoise.next()
            g = self._gfilt.step(wx, wy, wz)
            gn = self._gnoise.next()
            if (n_target >> 3) % (1 + self.registers[REG_SMPLRT_DIV]) == 0:
                self._emit(a, an, g, gn)
        elif n_target > n0 and self.running:
            self._resolve_block()
            ge = self._gyro_every
            k = (n0 // ge + 1) * ge
            x_prev = self._x_prev
            div1 = 1 + self.registers[REG_SMPLRT_DIV]
            out = None
            afilt, gfilt = self._afilt, self._gfilt
            while k <= n_target:
                tk = k / BASE_RATE_HZ
                if x_prev is None or abs(tk - t_s) < 1e-9:
                    xi = x
                else:
                    u = (tk - t_prev) / (t_s - t_prev)
                    xi = tuple(p + u * (c - p) for p, c in zip(x_prev, x))
                if k % _ACC_EVERY == 0 or self._acc_out is None:
                    self._acc_out = afilt.step(xi[0], xi[1], xi[2])
                    self._acc_noise = self._anoise.next()
                g = gfilt.step(xi[3], xi[4], xi[5])
                gn = self._gnoise.next()
                if (k // ge) % div1 == 0:
                    out = (self._acc_out[:], self._acc_noise, g[:], gn)
                k += ge
            if out is not None:
                # only the last data-register update of this call can be read
                self._emit(*out)
        if n_target > n0:
            self._n = n_target
        self._t_prev = t_s
        self._x_prev = x

    def update_block(self, t_base_s: float, h_s: float, n: int, x) -> None:
        """``n`` calls of :meth:`update` in one: sample j (0-based) at
        ``t_base_s + (j + 1) * h_s`` with the inputs ``x[6 j : 6 j + 6]``
        (specific force xyz, body rate xyz; a flat list, e.g. the unpacked
        ``PlantCore.imu``).

        The same result, register for register and noise draw for noise draw, as
        the separate calls (tests/sim/test_mpu6050.py checks it). When every sample
        is one 1 kHz sample at its own instant (the fast path of ``update``), the
        filters and noise run over the block in one go and only the last
        data-register update of the block is written: nothing can read the
        registers between the samples of one block. Otherwise each sample goes
        through :meth:`update`."""
        afilt = self._afilt
        if (self._cblk is not None and isinstance(x, _CDATA) and 0 < n
                and self._gyro_every == _ACC_EVERY):
            p = self.registers[REG_PWR_MGMT_1]     # running: awake, sample clock on
            tp = self._t_prev
            if (not p & PWR1_SLEEP and (p & PWR1_CLKSEL_MASK) <= 3 and afilt.c.has_y
                    and (tp is None or t_base_s + h_s >= tp)
                    and self._block_c(t_base_s, h_s, n, x)):
                return
        ts = [t_base_s + (j + 1) * h_s for j in range(n)]
        fast = (n > 0 and self._gyro_every == _ACC_EVERY and afilt.y is not None and self.running
                and (self._t_prev is None or ts[0] >= self._t_prev))
        if fast:
            n0 = self._n
            nts = []
            floor = math.floor
            for t in ts:
                nt = floor(t * BASE_RATE_HZ + 1e-6)
                if not (nt > n0 and not nt & 7 and nt - n0 <= 8
                        and abs(nt * (1.0 / BASE_RATE_HZ) - t) < 1e-9):
                    fast = False
                    break
                n0 = nt
                nts.append(nt)
            if fast and self.compiled:
                if not isinstance(x, _cffi.CData):
                    try:
                        x = _cffi.new("double[]", [float(v) for v in x[:6 * n]])
                    except (TypeError, ValueError):
                        x = None
                fast = x is not None and bool(_clib.twip_sim_all_finite(x, 6 * n))
                if x is None:
                    raise ValueError("MPU-6050 update: time and inputs must be finite numbers")
            elif fast:
                try:
                    fast = math.isfinite(sum(x[:6 * n]))
                except TypeError:
                    fast = False
        if not fast:
            for j in range(n):
                o = 6 * j
                self.update(ts[j], (x[o], x[o + 1], x[o + 2]), (x[o + 3], x[o + 4], x[o + 5]))
            return
        div1 = 1 + self.registers[REG_SMPLRT_DIV]
        emit_j = -1
        for j in range(n - 1, -1, -1):
            if (nts[j] >> 3) % div1 == 0:
                emit_j = j
                break
        a = afilt.run(x, 0, n, emit_j)
        g = self._gfilt.run(x, 3, n, emit_j)
        an, an_last = self._anoise.take(n, emit_j)
        gn, _ = self._gnoise.take(n, emit_j)
        self._acc_out = afilt.y
        self._acc_noise = an_last
        o = 6 * n - 6
        self._n = nts[-1]
        self._t_prev = ts[-1]
        self._x_prev = (x[o], x[o + 1], x[o + 2], x[o + 3], x[o + 4], x[o + 5])
        if emit_j >= 0:
            self._emit(a, an, g, gn)

    def _block_c(self, t_base_s: float, h_s: float, n: int, x) -> bool:
        """update_block's fast path in the compiled core; False (nothing
        changed) when it does not apply."""
        b = self._cblk
        an_, gn_ = self._anoise, self._gnoise
        a_on, g_on = an_.sigma != 0.0, gn_.sigma != 0.0
        if a_on:
            if an_.cblock is None or an_.block is None or an_.i + n > _NOISE_BLOCK:
                return False             # a noise block boundary: the Python path refills
            b.anoise, b.a_i = an_.cblock, an_.i
        else:
            b.anoise = _cffi.NULL
        if g_on:
            if gn_.cblock is None or gn_.block is None or gn_.i + n > _NOISE_BLOCK:
                return False
            b.gnoise, b.g_i = gn_.cblock, gn_.i
        else:
            b.gnoise = _cffi.NULL
        b.t_base_s, b.h_s, b.n, b.n0 = t_base_s, h_s, n, self._n
        b.div1 = 1 + self.registers[REG_SMPLRT_DIV]
        if _clib.twip_sim_mpu_block(b, self._afilt.c, self._gfilt.c, x):
            return False
        if a_on:
            an_.i += n
        if g_on:
            gn_.i += n
        self._n, self._t_prev = b.n_last, b.t_last_s
        # what only update()'s general path reads stays in the block struct
        # until then (_resolve_block), instead of three conversions per tick
        self._x_prev = self._acc_out = self._acc_noise = _IN_BLOCK
        if b.emit_j >= 0:
            self._emit(b.a, b.an, b.g, b.gn)
        return True

    def _resolve_block(self) -> None:
        """The last block's input sample, accel output and accel noise as the
        general path of update() keeps them."""
        b = self._cblk
        if self._x_prev is _IN_BLOCK:
            self._x_prev = tuple(b.x_last)
        if self._acc_out is _IN_BLOCK:
            self._acc_out = self._afilt.y
        if self._acc_noise is _IN_BLOCK:
            self._acc_noise = tuple(b.an_last)

    def _emit(self, a, an, g, gn) -> None:
        """A data-register update: per-unit errors, noise, quantisation, DATA_RDY."""
        r = self.registers
        if self._cunit is not None:       # the compiled path: the same numbers in C
            if not self.stuck:
                if r[REG_PWR_MGMT_1] & PWR1_TEMP_DIS:
                    traw = _BE1.unpack_from(r, REG_TEMP_OUT_H)[0]
                else:
                    traw = self._temp_raw
                _clib.twip_sim_mpu_emit(
                    self._cunit, a, an, g, gn,
                    ACCEL_LSB_PER_G[(r[REG_ACCEL_CONFIG] >> 3) & 3] / G0_MPS2,
                    GYRO_LSB_PER_DPS[(r[REG_GYRO_CONFIG] >> 3) & 3] * (180.0 / math.pi),
                    traw, self._out14)
                r[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN] = self._out14_buf
            if r[REG_INT_ENABLE] & INT_DATA_RDY:
                r[REG_INT_STATUS] |= INT_DATA_RDY
            return
        u = self.unit
        a0, a1, a2 = a
        g0, g1, g2 = g
        if self._identity:
            ax, ay, az = a0, a1, a2
            gx, gy, gz = g0, g1, g2
        else:
            m00, m01, m02, m10, m11, m12, m20, m21, m22 = self._ma
            ax = m00 * a0 + m01 * a1 + m02 * a2
            ay = m10 * a0 + m11 * a1 + m12 * a2
            az = m20 * a0 + m21 * a1 + m22 * a2
            m00, m01, m02, m10, m11, m12, m20, m21, m22 = self._mg
            gx = m00 * g0 + m01 * g1 + m02 * g2
            gy = m10 * g0 + m11 * g1 + m12 * g2
            gz = m20 * g0 + m21 * g1 + m22 * g2
        ao, gb = u.accel_offset_mps2, u.gyro_bias_radps
        ak = ACCEL_LSB_PER_G[(r[REG_ACCEL_CONFIG] >> 3) & 3] / G0_MPS2
        gk = GYRO_LSB_PER_DPS[(r[REG_GYRO_CONFIG] >> 3) & 3] * (180.0 / math.pi)
        if r[REG_PWR_MGMT_1] & PWR1_TEMP_DIS:
            traw = _BE1.unpack_from(r, REG_TEMP_OUT_H)[0]
        else:
            traw = self._temp_raw
        if not self.stuck:
            # as sensors.to_int16 (inlined): round half away from zero, saturate
            v = [(32767 if x >= 32766.5 else int(x + 0.5)) if x >= 0.0 else
                 (-32768 if x <= -32767.5 else -int(0.5 - x))
                 for x in ((ax + ao[0] + an[0]) * ak, (ay + ao[1] + an[1]) * ak,
                           (az + ao[2] + an[2]) * ak, (gx + gb[0] + gn[0]) * gk,
                           (gy + gb[1] + gn[1]) * gk, (gz + gb[2] + gn[2]) * gk)]
            r[REG_ACCEL_XOUT_H:REG_ACCEL_XOUT_H + BURST_LEN] = _BE7.pack(
                v[0], v[1], v[2], traw, v[3], v[4], v[5])
        if r[REG_INT_ENABLE] & INT_DATA_RDY:
            r[REG_INT_STATUS] |= INT_DATA_RDY


_I3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def wake_and_configure(dev, *, smplrt_div: int = 0, dlpf_cfg: int = 3, gyro_fs_sel: int = 1,
                       accel_fs_sel: int = 1, clksel: int = 1) -> bool:
    """The start-up writes a firmware would do (for tools and tests that run
    without the firmware's own boot): wake with CLKSEL, then SMPLRT_DIV, CONFIG,
    GYRO_CONFIG, ACCEL_CONFIG in one auto-incrementing write. False on a NACK."""
    for name, v, hi in (("smplrt_div", smplrt_div, 255), ("dlpf_cfg", dlpf_cfg, 7),
                        ("gyro_fs_sel", gyro_fs_sel, 3), ("accel_fs_sel", accel_fs_sel, 3),
                        ("clksel", clksel, 7)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
            raise ValueError(f"{name} must be an int 0..{hi}, got {v!r}")
    return (dev.i2c_write(REG_PWR_MGMT_1, bytes([clksel]))
            and dev.i2c_write(REG_SMPLRT_DIV, bytes([smplrt_div, dlpf_cfg, gyro_fs_sel << 3,
                                                      accel_fs_sel << 3])))
