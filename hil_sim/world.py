"""The simulated world: plant parameters, sensors, actuators and faults of a profile.

``make_world(profile, *, seed, plant_overrides=None, sensor_overrides=None,
faults=(), ...)`` returns a :class:`World` the runner drives per tick:

* ``world.plant_params``: the simulated vehicle (``--plant m=2.4,l=0.12``
  overrides Table 1; the firmware keeps its nominal model).
* ``world.sample(tick, state, acc, t_run_s)`` -> ``WorldFrame`` (IMU burst and
  its ``imu_ok``, 16-bit encoder counters, UWB ranges + new mask), with the
  faults active at ``t_run_s`` applied (``None`` before release: no fault).
* ``world.actuators``: ``command(tau_l, tau_r)`` once per tick, then
  ``substep(h_s)`` per plant substep -> the torques applied over it.
* ``world.apply_instant_faults(plant, t_run_s)``: pushes (a velocity jump).
* ``world.imu_device``: the MPU-6050 register model (``hil_sim.mpu6050``) when
  it is available, else ``None`` (the noise-free ``PaperImu`` is sampled).

Profiles:

``paper``  exact sensors (``hil_sim.sensors`` paper models), torques as
           commanded, no delay, UWB on all anchors every 100 ms at once.
``realistic``  UWB with noise, per-anchor bias, a range-dependent bias, NLOS
           bursts, gross outliers and dropouts, anchors staggered in time;
           encoders quantised (as in paper) with the glitch fault; actuators
           with a per-wheel torque limit, a first-order motor lag and one tick
           of computation delay; the MPU-6050 device model (non-ideal) if present.

Sensor overrides (``--sensor uwb.sigma_m=0.2,act.lag_s=0.02``): groups
``uwb.`` (:class:`UwbConfig`), ``enc.`` (:class:`EncoderConfig`), ``act.``
(:class:`ActuatorConfig`) and ``imu.`` (keyword arguments of
``Mpu6050Device``). Short aliases: ``uwb.sigma``, ``act.tau_max``, ``act.lag``.
"""
from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from typing import Dict, Mapping, NamedTuple, Optional, Sequence, Tuple

from .faults import Fault, FaultSchedule
from .plant import IPHI_L, IPHI_R, ITHETA, ITHETA_RATE, IV, Plant, PlantParams
from .sensors import (ENCODER_CPR_DEFAULT, H_IMU_DEFAULT_M, H_TAG_DEFAULT_M, TICK_RATE_DEFAULT_HZ, TWO_PI,
                      UWB_ANCHORS_DEFAULT, PaperEncoders, PaperImu, PaperUwb, UwbSample,
                      body_angular_velocity, body_point_position, specific_force_body)

PROFILES = ("realistic", "paper")
MPU_ADDR_DATA = 0x3B
MPU_BURST_LEN = 14


# ----------------------------------------------------------------- configs
def _check_cfg(cfg) -> None:
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if f.type in ("int", int):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{type(cfg).__name__}.{f.name} must be an int, got {v!r}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{type(cfg).__name__}.{f.name} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class UwbConfig:
    """Realistic two-way-ranging UWB (DW1000-class: the figures below and their sources)."""

    rate_hz: float = 10.0          #: ranges per anchor per second
    sigma_m: float = 0.1           #: white range noise (DW1000 "10 cm")
    bias_max_m: float = 0.1        #: per-anchor constant bias ~ U(-b, b) (APS011 RSL span)
    sig_bias_m: float = 0.05       #: signal-level bias: sig_bias_m * log10(d / sig_ref_m)
    sig_ref_m: float = 5.0         #: range where the signal-level bias is zero
    nlos_p: float = 0.005          #: per-range chance an anchor enters an NLOS burst
    nlos_len: float = 10.0         #: mean NLOS burst length [ranges] (geometric)
    nlos_mean_m: float = 0.3       #: NLOS extra path ~ Exp(mean) [m], positive
    outlier_p: float = 0.01        #: gross-outlier probability per range
    outlier_m: float = 3.0         #: outlier offset ~ U(-outlier_m, +outlier_m)
    dropout_p: float = 0.02        #: probability a range is missing
    stagger: int = 1               #: 1: anchors spread over the period; 0: all on one tick

    def __post_init__(self) -> None:
        _check_cfg(self)
        if self.rate_hz <= 0:
            raise ValueError("uwb.rate_hz must be > 0")
        for name in ("sigma_m", "bias_max_m", "nlos_mean_m", "outlier_m", "sig_bias_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"uwb.{name} must be >= 0")
        if self.sig_ref_m <= 0:
            raise ValueError("uwb.sig_ref_m must be > 0")
        if self.nlos_len < 1:
            raise ValueError("uwb.nlos_len must be >= 1 (ranges)")
        for name in ("nlos_p", "outlier_p", "dropout_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"uwb.{name} must be a probability in [0, 1]")
        if self.stagger not in (0, 1):
            raise ValueError("uwb.stagger must be 0 or 1")


@dataclass(frozen=True)
class EncoderConfig:
    cpr: int = 0                   #: counts per wheel revolution (0: the firmware's ODO_CPR)
    glitch_counts: int = 1000      #: size of the encoder-glitch jump [counts]

    def __post_init__(self) -> None:
        _check_cfg(self)
        if self.cpr < 0:
            raise ValueError("enc.cpr must be > 0 (or 0 for the firmware's ODO_CPR)")


@dataclass(frozen=True)
class ActuatorConfig:
    """Per-wheel torque limit, first-order motor lag, computation delay.

    tau_max_nm 0 means the firmware's CTRL_TAU_MAX (0.8 N m: about 60 % of the
    1.37 N m stall of a Pololu 37D 30:1 gearmotor, pololu.com product 1442).
    lag_s 10 ms: the torque (current) of an iron-core gearmotor driven by a
    voltage-mode H-bridge rises with the electrical time constant plus the
    driver's current filtering; 5-20 ms covers small TWIP drives.
    delay_ticks 1: the torque computed at tick k reaches the motors at k + 1.
    """

    tau_max_nm: float = 0.0
    lag_s: float = 0.010
    delay_ticks: int = 1

    def __post_init__(self) -> None:
        _check_cfg(self)
        if self.tau_max_nm < 0 or self.lag_s < 0 or self.delay_ticks < 0:
            raise ValueError("act.tau_max_nm, act.lag_s and act.delay_ticks must be >= 0")
        if self.delay_ticks > 100:
            raise ValueError("act.delay_ticks must be <= 100")


SENSOR_GROUPS = {"uwb": UwbConfig, "enc": EncoderConfig, "act": ActuatorConfig}
ALIASES = {"uwb.sigma": "uwb.sigma_m", "uwb.rate": "uwb.rate_hz", "act.tau_max": "act.tau_max_nm",
           "act.lag": "act.lag_s", "act.delay": "act.delay_ticks", "encoders.cpr": "enc.cpr",
           "enc.glitch": "enc.glitch_counts"}


def sensor_names() -> list:
    out = []
    for g, cls in SENSOR_GROUPS.items():
        out += [f"{g}.{f.name}" for f in dataclasses.fields(cls)]
    return out + ["imu.<Mpu6050Device keyword>"]


def split_sensor_overrides(overrides: Optional[Mapping[str, float]]) -> Dict[str, dict]:
    """{"uwb.sigma_m": 0.2, "imu.gyro_bias_dps": 5} -> {"uwb": {...}, "imu": {...}};
    KeyError naming the valid names for anything unknown."""
    groups: Dict[str, dict] = {"uwb": {}, "enc": {}, "act": {}, "imu": {}}
    for key, val in (overrides or {}).items():
        k = ALIASES.get(key.strip().lower(), key.strip())
        g, dot, name = k.partition(".")
        g = g.lower()
        if not dot or not name or g not in groups:
            raise KeyError(f"unknown sensor parameter {key!r}; valid names: {', '.join(sensor_names())}")
        if g != "imu":
            fields = {f.name: f for f in dataclasses.fields(SENSOR_GROUPS[g])}
            if name not in fields:
                raise KeyError(f"unknown sensor parameter {key!r}; valid names: "
                               f"{', '.join(sensor_names())}")
            if fields[name].type in ("int", int):
                fv = float(val)
                if not math.isfinite(fv) or fv != int(fv):
                    raise ValueError(f"sensor parameter {key!r} must be an integer, got {val!r}")
                val = int(fv)
            else:
                val = float(val)
            if f"{g}.{name}" in _ZERO_IS_DEFAULT and not val > 0:
                # 0 is the dataclass's "the firmware's value" marker, never a user's value
                raise ValueError(f"sensor parameter {key!r} must be > 0, got {val!r} (leave it out "
                                 f"for {_ZERO_IS_DEFAULT[g + '.' + name]})")
        groups[g][name] = val
    return groups


#: overrides whose dataclass default 0 stands for the firmware's value: an
#: explicit value must be positive (refused, not silently read as the default)
_ZERO_IS_DEFAULT = {"enc.cpr": "the firmware's ODO_CPR", "act.tau_max_nm": "the firmware's CTRL_TAU_MAX"}


# ----------------------------------------------------------------- UWB
class RealisticUwb:
    """Tag-anchor ranges with the errors of UwbConfig, all from one seeded RNG.

    Anchor i reports on ticks ``phase_i + n * period`` (``stagger``: phase_i =
    i * period / n_anchors). Per range, in this order: dropout (no range, the
    bit stays clear), then ``r = d + b_i + sig_bias(d) + N(0, sigma)`` plus a
    positive NLOS extra path while the anchor is in a burst (two-state Markov
    chain per range), or with probability ``outlier_p`` a gross outlier
    U(-outlier_m, +outlier_m); ranges never go below 0.
    Faults: ``uwb-dropout`` (no ranges), ``uwb-nlos`` (+BIAS on one anchor).
    ``last_corrupt_mask``: the new ranges of this tick that carry an NLOS,
    outlier or fault error (for the log); ``stats`` counts them.
    """

    def __init__(self, cfg: UwbConfig, params: PlantParams,
                 anchors_m: Sequence[Sequence[float]] = UWB_ANCHORS_DEFAULT,
                 h_tag_m: float = H_TAG_DEFAULT_M, tick_hz: float = TICK_RATE_DEFAULT_HZ) -> None:
        self.cfg = cfg
        self.geom = PaperUwb(params, anchors_m=anchors_m, h_tag_m=h_tag_m)  # geometry helper
        self.anchors_m = self.geom.anchors_m
        n = len(self.anchors_m)
        period = tick_hz / cfg.rate_hz
        self.period_ticks = max(1, int(round(period)))
        if abs(period - self.period_ticks) > 1e-6 * period:
            raise ValueError(f"uwb.rate_hz {cfg.rate_hz} does not divide the tick rate {tick_hz}")
        self.phase_ticks = tuple((i * self.period_ticks) // n if cfg.stagger else 0
                                 for i in range(n))
        self._no_bias = (0.0,) * n
        self._due_by_phase: Dict[int, list] = {}
        for i, ph in enumerate(self.phase_ticks):
            self._due_by_phase.setdefault(ph % self.period_ticks, []).append(i)
        self.reset(0)

    def reset(self, seed: Optional[int] = 0) -> None:
        self.rng = random.Random(seed)
        c = self.cfg
        n = len(self.anchors_m)
        self.bias_m = tuple(self.rng.uniform(-c.bias_max_m, c.bias_max_m) for _ in range(n))
        self._nlos = [False] * n
        self._last = [math.nan] * n
        self._idle = None
        self.last_corrupt_mask = 0
        self.last_errors_m = [0.0] * n
        self.stats = {"ranges": 0, "dropped": 0, "fault_dropped": 0, "nlos": 0, "outliers": 0,
                      "fault_biased": 0}

    def signal_bias_m(self, d: float) -> float:
        c = self.cfg
        return c.sig_bias_m * math.log10(max(d, 0.1) / c.sig_ref_m)

    def sample(self, tick: int, state, acc=None, faults: Optional[FaultSchedule] = None,
               t_run_s: Optional[float] = None) -> UwbSample:
        P = self.period_ticks
        self.last_corrupt_mask = 0
        due = self._due_by_phase.get(tick % P)
        if due is not None:
            due = [i for i in due if tick >= self.phase_ticks[i]]
        if not due:
            if self._idle is None:     # no new range: the same sample until the next one
                self._idle = UwbSample(tuple(self._last), 0)
            return self._idle
        self._idle = None
        c, rng, st = self.cfg, self.rng, self.stats
        if faults is not None and faults.faults:
            fault_drop = faults.any_active("uwb-dropout", t_run_s)
            fbias = faults.nlos_bias_m(t_run_s, len(self.anchors_m))
        else:
            fault_drop, fbias = False, self._no_bias
        # the due anchors' true ranges (PaperUwb.true_ranges' arithmetic)
        px, py, pz = self.geom.tag_position(state)
        anchors = self.anchors_m
        true = {i: math.sqrt((px - anchors[i][0]) ** 2 + (py - anchors[i][1]) ** 2
                             + (pz - anchors[i][2]) ** 2) for i in due}
        mask = 0
        p_exit = 1.0 / c.nlos_len
        for i in due:
            # the random draws happen whatever the faults do, so a fault does not
            # shift the noise sequence of the rest of the run
            u_drop = rng.random()
            u_nlos = rng.random()
            e_nlos = rng.expovariate(1.0 / c.nlos_mean_m) if c.nlos_mean_m > 0 else 0.0
            u_out = rng.random()
            e_out = rng.uniform(-c.outlier_m, c.outlier_m)
            noise = rng.gauss(0.0, c.sigma_m) if c.sigma_m > 0 else 0.0
            self._nlos[i] = (u_nlos >= p_exit) if self._nlos[i] else (u_nlos < c.nlos_p)
            if fault_drop:
                st["fault_dropped"] += 1
                continue
            if u_drop < c.dropout_p:
                st["dropped"] += 1
                continue
            d = true[i]
            r = d + self.bias_m[i] + self.signal_bias_m(d) + noise
            corrupt = False
            if self._nlos[i]:
                r += e_nlos
                st["nlos"] += 1
                corrupt = True
            if u_out < c.outlier_p:
                r += e_out
                st["outliers"] += 1
                corrupt = True
            if fbias[i] > 0.0:
                r += fbias[i]
                st["fault_biased"] += 1
                corrupt = True
            r = max(r, 0.0)
            st["ranges"] += 1
            self.last_errors_m[i] = r - d
            self._last[i] = r
            mask |= 1 << i
            if corrupt:
                self.last_corrupt_mask |= 1 << i
        return UwbSample(tuple(self._last), mask)


class PaperUwbAdapter:
    """The paper UWB behind the realistic call signature (faults still apply)."""

    def __init__(self, uwb: PaperUwb) -> None:
        self.uwb = uwb
        self.anchors_m = uwb.anchors_m
        self.last_corrupt_mask = 0
        self.stats = {"ranges": 0, "fault_dropped": 0, "fault_biased": 0}

    def reset(self, seed=None) -> None:
        self.uwb.reset(seed)
        self.last_corrupt_mask = 0
        self.stats = {k: 0 for k in self.stats}

    def sample(self, tick, state, acc=None, faults=None, t_run_s=None) -> UwbSample:
        u = self.uwb.sample(tick, state, acc)
        self.last_corrupt_mask = 0
        if not u.new_mask or faults is None or not len(faults):
            self.stats["ranges"] += bin(u.new_mask).count("1")
            return u
        if faults.any_active("uwb-dropout", t_run_s):
            self.stats["fault_dropped"] += bin(u.new_mask).count("1")
            return UwbSample(u.ranges_m, 0)
        fb = faults.nlos_bias_m(t_run_s, len(self.anchors_m))
        r = list(u.ranges_m)
        for i, b in enumerate(fb):
            if b > 0.0 and u.new_mask >> i & 1:
                r[i] += b
                self.last_corrupt_mask |= 1 << i
                self.stats["fault_biased"] += 1
        self.stats["ranges"] += bin(u.new_mask).count("1")
        return UwbSample(tuple(r), u.new_mask)


# ----------------------------------------------------------------- encoders
class GlitchEncoders:
    """Quantised 16-bit wrapping encoders (``PaperEncoders``) plus the
    ``encoder-glitch`` fault: the counter of the wheel reads ``glitch_counts``
    more for exactly one sample."""

    def __init__(self, cpr: int, glitch_counts: int = 1000) -> None:
        self.inner = PaperEncoders(cpr=cpr)
        self.cpr = cpr
        self.glitch_counts = int(glitch_counts)
        self.n_glitches = 0

    def reset(self, seed=None) -> None:
        self.n_glitches = 0

    def sample(self, tick, state, acc=None, glitch: Tuple[bool, bool] = (False, False)) -> tuple:
        cl, cr = self.inner.counts(state)
        if glitch[0]:
            cl += self.glitch_counts
        if glitch[1]:
            cr += self.glitch_counts
        if glitch[0] or glitch[1]:
            self.n_glitches += 1
        return (cl & 0xFFFF, cr & 0xFFFF)


# ----------------------------------------------------------------- actuators
class RealisticActuators:
    """Per-wheel torque limit -> ``delay_ticks`` of computation delay -> first-order lag.

    ``command(tau_l, tau_r)`` once per control tick (the firmware's output of
    that tick); ``substep(h_s)`` per plant substep returns the torques over it.
    The command is clamped to +-tau_max_nm (the driver's current limit), held
    in a FIFO for ``delay_ticks`` ticks, and the motor torque y follows it
    with the exact discretisation y += (1 - exp(-h / lag_s)) (c - y) at the
    start of each substep (lag_s = 0: y = c). A convex combination of
    clamped values never exceeds the limit. ``max_abs_applied_nm`` records the
    largest torque ever applied.
    """

    def __init__(self, tau_max_nm: float, lag_s: float = 0.01, delay_ticks: int = 1) -> None:
        if not (tau_max_nm > 0 and math.isfinite(tau_max_nm)):
            raise ValueError(f"tau_max_nm must be positive and finite, got {tau_max_nm!r}")
        self.tau_max_nm = float(tau_max_nm)
        self.lag_s = float(lag_s)
        self.delay_ticks = int(delay_ticks)
        self.reset()

    def reset(self, seed=None) -> None:
        self._fifo = [(0.0, 0.0)] * self.delay_ticks
        self._cmd = (0.0, 0.0)
        self.y = [0.0, 0.0]
        self.saturated = False
        self.n_saturated = 0
        self.max_abs_applied_nm = 0.0

    def command(self, tau_l: float, tau_r: float) -> None:
        tl, tr = float(tau_l), float(tau_r)
        if not (math.isfinite(tl) and math.isfinite(tr)):
            raise ValueError(f"non-finite torque command ({tau_l!r}, {tau_r!r})")
        lim = self.tau_max_nm
        cl, cr = min(max(tl, -lim), lim), min(max(tr, -lim), lim)
        self.saturated = (cl != tl) or (cr != tr)
        self.n_saturated += int(self.saturated)
        if self.delay_ticks:
            self._fifo.append((cl, cr))
            self._cmd = self._fifo.pop(0)
        else:
            self._cmd = (cl, cr)

    @property
    def cmd(self) -> tuple:
        """The clamped command acting now (after ``delay_ticks``), (left, right) N m."""
        return self._cmd

    def substep(self, h_s: float) -> tuple:
        c = self._cmd
        if self.lag_s <= 0.0:
            self.y = [c[0], c[1]]
        else:
            a = 1.0 - math.exp(-h_s / self.lag_s)
            self.y = [self.y[0] + a * (c[0] - self.y[0]), self.y[1] + a * (c[1] - self.y[1])]
        m = max(abs(self.y[0]), abs(self.y[1]))
        if m > self.max_abs_applied_nm:
            self.max_abs_applied_nm = m
        return self.y[0], self.y[1]


class PaperActuators(RealisticActuators):
    """As commanded within the tick (no lag, no delay), clamped to the limit."""

    def __init__(self, tau_max_nm: float) -> None:
        super().__init__(tau_max_nm, lag_s=0.0, delay_ticks=0)


# ----------------------------------------------------------------- push
def push_velocity_jump(params: PlantParams, theta_rad: float, impulse_ns: float) -> tuple:
    """(dv, dtheta_rate) caused by a horizontal impulse J [N s] (forward > 0) at the body CoM.

    The CoM's forward coordinate is s + l sin(theta) (s: the axle's path
    coordinate), so the generalized impulse on (s, theta) is
    (J, J l cos(theta)); with the mass matrix of the (v, theta_rate) block
    M = [[Q, m l cos(theta)], [m l cos(theta), P]] the velocity jump is
    M^-1 (J, J l cos(theta)) (rolling without slip: the ground's impulse is a
    constraint force and does no virtual work on s).
    """
    p = params
    c = math.cos(theta_rad)
    m12 = p.m * p.l * c
    det = p.Q * p.P - m12 * m12
    b1, b2 = impulse_ns, impulse_ns * p.l * c
    dv = (p.P * b1 - m12 * b2) / det
    dthd = (-m12 * b1 + p.Q * b2) / det
    return dv, dthd


def apply_push(plant: Plant, impulse_ns: float) -> tuple:
    """Apply a push to the plant's state; returns (dv, dtheta_rate)."""
    s = list(plant.state)
    dv, dthd = push_velocity_jump(plant.params, s[ITHETA], impulse_ns)
    s[IV] += dv
    s[ITHETA_RATE] += dthd
    plant.state = tuple(s)
    return dv, dthd


def generalized_momentum(params: PlantParams, state) -> tuple:
    """(p_s, p_theta) = M (v, theta_rate) of the pitch-plane block."""
    c = math.cos(state[ITHETA])
    m12 = params.m * params.l * c
    v, thd = state[IV], state[ITHETA_RATE]
    return params.Q * v + m12 * thd, m12 * v + params.P * thd


# ----------------------------------------------------------------- the world
class WorldFrame(NamedTuple):
    imu_raw: bytes
    imu_ok: int
    enc_left: int
    enc_right: int
    uwb_ranges_m: tuple
    uwb_new_mask: int
    uwb_corrupt_mask: int


def _device_class():
    try:
        from .mpu6050 import Mpu6050Device  # the mpu branch
    except ImportError:
        return None
    return Mpu6050Device


class World:
    """Everything outside the firmware for one run (see the module docstring)."""

    def __init__(self, profile: str, seed: int, plant_params: PlantParams, imu_paper: PaperImu,
                 imu_device, encoders: GlitchEncoders, uwb, actuators: RealisticActuators,
                 faults: FaultSchedule, config: dict) -> None:
        self.profile = profile
        self.seed = seed
        self.plant_params = plant_params
        self.imu_paper = imu_paper
        self.imu_device = imu_device
        self.encoders = encoders
        self.uwb = uwb
        self.actuators = actuators
        self.faults = faults
        self.config = config
        self._frozen_burst: Optional[bytes] = None
        self._last_burst: bytes = bytes(MPU_BURST_LEN)
        self.push_log: list = []
        self.reset(seed)

    @property
    def imu(self):
        """The MPU-6050 device when modelled (``fw.boot_imu(world.imu)``), else the paper IMU."""
        return self.imu_device if self.imu_device is not None else self.imu_paper

    @property
    def imu_model(self) -> str:
        return "mpu6050-device" if self.imu_device is not None else "paper-exact"

    def reset(self, seed) -> None:
        base = 0 if seed is None else int(seed)
        self.encoders.reset(base * 7919 + 1)
        self.uwb.reset(base * 7919 + 2)
        self.actuators.reset()
        self.faults.reset()
        self._frozen_burst = None
        self.push_log = []

    # -- the IMU device path -------------------------------------------------
    def configure_device(self, accel_fs_sel: int, gyro_fs_sel: int, dlpf_cfg: int = 3,
                         smplrt_div: int = 0) -> None:
        """The rig's stand-in for the firmware's start-up (when the firmware has
        no ``boot_imu``): wake the part, set DLPF, sample rate and ranges."""
        dev = self.imu_device
        if dev is None:
            return
        ok = (dev.i2c_write(0x6B, bytes([0x01])) and dev.i2c_write(0x19, bytes([smplrt_div]))
              and dev.i2c_write(0x1A, bytes([dlpf_cfg & 7]))
              and dev.i2c_write(0x1B, bytes([(gyro_fs_sel & 3) << 3]))
              and dev.i2c_write(0x1C, bytes([(accel_fs_sel & 3) << 3])))
        if not ok:
            raise RuntimeError("the simulated MPU-6050 NACKed its configuration")

    def advance_imu(self, t_boot_s: float, state, acc, t_run_s: Optional[float] = None) -> None:
        """Feed the device the physical motion at the mount point (call per plant
        substep; ``t_run_s``: the same instant on the run clock, for imu-stuck)."""
        dev = self.imu_device
        if dev is None:
            return
        if len(self.faults) and hasattr(dev, "set_fault"):
            dev.set_fault(stuck=self.faults.any_active("imu-stuck", t_run_s))
        h, g = self.imu_paper.h_imu_m, self.plant_params.g
        dev.update(t_boot_s, specific_force_body(state, acc, h, g), body_angular_velocity(state))

    # -- per tick ---------------------------------------------------------------
    def sample(self, tick: int, state, acc, t_run_s: Optional[float]) -> WorldFrame:
        f = self.faults
        dev = self.imu_device
        if not f.faults and dev is not None and type(self.encoders) is GlitchEncoders:
            # no faults: the same calls without the fault bookkeeping
            if hasattr(dev, "set_fault") and (dev.stuck or dev.bus_dead):
                dev.set_fault(stuck=False)     # as the general path: set_fault every tick
            raw = dev.i2c_read(MPU_ADDR_DATA, MPU_BURST_LEN)
            imu_ok = 1
            if raw is None or len(raw) != MPU_BURST_LEN:
                raw, imu_ok = bytes(MPU_BURST_LEN), 0
            self._last_burst = raw
            # PaperEncoders.counts inlined: floor((phi - theta) CPR / 2 pi), 16-bit
            th, cpr = state[ITHETA], self.encoders.inner.cpr
            el = math.floor((state[IPHI_L] - th) * cpr / TWO_PI) & 0xFFFF
            er = math.floor((state[IPHI_R] - th) * cpr / TWO_PI) & 0xFFFF
            u = self.uwb.sample(tick, state, acc, faults=f, t_run_s=t_run_s)
            return WorldFrame(raw, imu_ok, el, er, u.ranges_m, u.new_mask,
                              self.uwb.last_corrupt_mask)
        stuck = f.any_active("imu-stuck", t_run_s)
        imu_ok = 1
        if self.imu_device is not None:
            if hasattr(self.imu_device, "set_fault"):
                self.imu_device.set_fault(stuck=stuck)
            raw = self.imu_device.i2c_read(MPU_ADDR_DATA, MPU_BURST_LEN)
            if raw is None or len(raw) != MPU_BURST_LEN:
                raw, imu_ok = bytes(MPU_BURST_LEN), 0
            raw = bytes(raw)
        else:
            if stuck:                  # the registers stop updating at T: frozen at that sample
                if self._frozen_burst is None:
                    self._frozen_burst = self.imu_paper.sample(tick, state, acc)
                raw = self._frozen_burst
            else:
                self._frozen_burst = None
                raw = self.imu_paper.sample(tick, state, acc)
        self._last_burst = raw
        glitch = (False, False)
        for g in f.fire("encoder-glitch", t_run_s):
            glitch = (glitch[0] or g.wheel in ("left", "both"), glitch[1] or g.wheel in ("right", "both"))
        el, er = self.encoders.sample(tick, state, acc, glitch=glitch)
        u = self.uwb.sample(tick, state, acc, faults=f, t_run_s=t_run_s)
        return WorldFrame(raw, imu_ok, el, er, u.ranges_m, u.new_mask, self.uwb.last_corrupt_mask)

    def apply_instant_faults(self, plant: Plant, t_run_s: Optional[float]) -> None:
        for fp in self.faults.fire("push", t_run_s):
            before = generalized_momentum(plant.params, plant.state)
            dv, dthd = apply_push(plant, fp.impulse_ns)
            self.push_log.append({"spec": fp.spec, "t_s": t_run_s, "dv_mps": dv,
                                  "dtheta_rate_radps": dthd,
                                  "dp_s_ns": generalized_momentum(plant.params, plant.state)[0]
                                  - before[0]})

    def link_down(self, t_run_s: Optional[float]) -> bool:
        return self.faults.any_active("link-loss", t_run_s)

    def summary(self) -> dict:
        return {
            "profile": self.profile,
            "seed": self.seed,
            "imu_model": self.imu_model,
            "plant": self.plant_params.as_dict(),
            "config": self.config,
            "uwb": dict(self.uwb.stats),
            "uwb_anchor_bias_m": list(getattr(self.uwb, "bias_m", ())),
            "encoder_glitches": self.encoders.n_glitches,
            "actuators": {"tau_max_nm": self.actuators.tau_max_nm, "lag_s": self.actuators.lag_s,
                          "delay_ticks": self.actuators.delay_ticks,
                          "max_abs_applied_nm": self.actuators.max_abs_applied_nm,
                          "saturated_ticks": self.actuators.n_saturated},
            "faults": self.faults.as_list(),
            "pushes": list(self.push_log),
        }


def make_world(profile: str = "realistic", *, seed: int = 0,
               plant_overrides: Optional[Mapping[str, float]] = None,
               sensor_overrides: Optional[Mapping[str, float]] = None,
               faults: Sequence = (), plant_params: Optional[PlantParams] = None,
               tick_hz: float = 200.0, h_imu_m: float = H_IMU_DEFAULT_M,
               accel_fs_sel: int = 1, gyro_fs_sel: int = 1, cpr: int = ENCODER_CPR_DEFAULT,
               anchors_m: Sequence[Sequence[float]] = UWB_ANCHORS_DEFAULT,
               h_tag_m: float = H_TAG_DEFAULT_M, tau_max_nm: float = 0.8,
               paper_device: bool = False) -> World:
    """Build the world of a profile (``realistic`` or ``paper``).

    ``plant_overrides`` go through ``PlantParams.with_overrides`` (KeyError /
    ValueError with the valid names); ``sensor_overrides`` through
    :func:`split_sensor_overrides` and the config dataclasses; ``faults``:
    spec strings or :class:`Fault` objects. The rest is the firmware's
    configuration the rig is built to (tick rate, mount heights, ranges, CPR,
    anchors, CTRL_TAU_MAX). ``paper_device``: the paper profile uses an ideal
    ``Mpu6050Device`` (noise-free, no DLPF delay) instead of ``PaperImu`` — for a
    firmware that insists on booting its IMU (IMU_BOOT_REQ = 1)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {list(PROFILES)}")
    pp = plant_params or PlantParams()
    if plant_overrides:
        pp = pp.with_overrides(plant_overrides)
    groups = split_sensor_overrides(sensor_overrides)
    uwb_cfg = UwbConfig(**groups["uwb"])
    enc_cfg = EncoderConfig(**groups["enc"])
    act_cfg = ActuatorConfig(**groups["act"])
    schedule = faults if isinstance(faults, FaultSchedule) else FaultSchedule.from_specs(
        faults, len(anchors_m))
    cpr_eff = enc_cfg.cpr or int(cpr)
    enc = GlitchEncoders(cpr_eff, enc_cfg.glitch_counts)
    tau_lim = act_cfg.tau_max_nm or float(tau_max_nm)
    paper_imu = PaperImu(pp, h_imu_m=h_imu_m, accel_fs_sel=accel_fs_sel, gyro_fs_sel=gyro_fs_sel)
    Dev = _device_class()
    device = None
    if profile == "paper":
        if groups["uwb"] or groups["act"] or groups["imu"]:
            raise ValueError("--sensor uwb./act./imu. overrides need --profile realistic "
                             "(the paper profile's sensors are exact)")
        uwb = PaperUwbAdapter(PaperUwb.at_rate(10.0, tick_hz, params=pp, anchors_m=anchors_m,
                                               h_tag_m=h_tag_m))
        act = PaperActuators(tau_lim)
        if paper_device:
            if Dev is None:
                raise ValueError("paper_device needs the MPU-6050 device model (hil_sim.mpu6050)")
            device = Dev(seed=0, ideal=True, h_imu_m=h_imu_m)
    else:
        uwb = RealisticUwb(uwb_cfg, pp, anchors_m=anchors_m, h_tag_m=h_tag_m, tick_hz=tick_hz)
        act = RealisticActuators(tau_lim, act_cfg.lag_s, act_cfg.delay_ticks)
        if Dev is not None:
            try:
                device = Dev(seed=(int(seed) * 7919 + 3) & 0x7FFFFFFF, ideal=False, h_imu_m=h_imu_m,
                             **groups["imu"])
            except TypeError as e:
                raise ValueError(f"bad imu.* sensor parameter: {e}") from None
        elif groups["imu"]:
            raise ValueError("imu.* overrides need the MPU-6050 device model (hil_sim.mpu6050), "
                             "which this build does not have")
    config = {"uwb": dataclasses.asdict(uwb_cfg) if profile == "realistic" else "exact",
              "enc": {"cpr": cpr_eff, "glitch_counts": enc_cfg.glitch_counts},
              "act": {"tau_max_nm": tau_lim, "lag_s": act.lag_s, "delay_ticks": act.delay_ticks},
              "imu": dict(groups["imu"]),
              "plant_overrides": dict(plant_overrides or {}),
              "sensor_overrides": dict(sensor_overrides or {})}
    return World(profile, seed, pp, paper_imu, device, enc, uwb, act, schedule, config)
