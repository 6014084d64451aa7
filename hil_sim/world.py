"""The simulated world: one definition for single runs and batches (docs/model.md §5).

Everything outside the firmware — the plant, the MPU-6050, the wheel
encoders, the UWB ranging, the motor drivers, floor bumps and injected
faults — is defined here once:

* :data:`PARAMS`, the registry: every world parameter with its default, unit,
  allowed range and aliases (``--sensor`` / ``--plant`` names, a sweep's
  ``vary`` names). The ``paper`` profile's exact sensors are the registry's
  values with the noise, lags and delays switched off (:data:`PAPER_VALUES`).
* :data:`POPULATIONS`, the vehicles: each seed draws its own vehicle around the
  nominal one (``default`` in the realistic profile, ``nominal`` in the paper's;
  docs/model.md §5.11), from a stream of its own; overrides win over the draws.
* :class:`World`, N vehicles (N = 1 for ``pytwip sil``): one C struct per
  vehicle (``twip_sim_vehicle_t``, hil_sim/csrc/twip_world.c) holding its
  parameters, its random streams (seeded from the vehicle's seed; one stream
  each for the unit's errors, the IMU noise, UWB and bumps, so that switching
  one on does not shift the others) and its state. Per control tick the rig
  calls :meth:`World.sense` (sensors -> ``twip_inputs_t[N]``), steps the
  firmware, then :meth:`World.act` (``twip_outputs_t[N]`` -> actuators ->
  plant). Vehicle k of a batch is, bit for bit, the single run with its seed.

The plant's equations are docs/model.md §1.3 (the paper's; profile paper) or
§1.6 (the full model; ``plant.model`` = 1, the realistic default) with §1.7's
wheel-floor contact (``floor.mu``, ``wheel.radius_scale_l/r``: slip, lift-off):
``hil_sim.plant.Plant(params, model=...)`` is their Python statement, the C
kernel their compiled one, checked equal by tests/sim/test_simcore.py; the
sensor and actuator models are §5.
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from pytwip.firmware import ffi, lib

from .faults import Fault, FaultSchedule
from .mpu6050 import DLPF_TABLE
from .plant import MODELS as PLANT_MODELS
from .plant import ContactParams, PlantParams
from .sensors import (ACCEL_LSB_PER_G, G0_MPS2, GYRO_LSB_PER_DPS, MPU6050_TEMP_LSB_PER_C,
                      MPU6050_TEMP_OFFSET_C, to_int16)

PROFILES = ("realistic", "paper")
N_ANCHORS = int(lib.TWIP_SIM_N_ANCHORS)
MAX_FAULTS = int(lib.TWIP_SIM_MAX_FAULTS)
#: the plant integrator of each profile: (plant steps per second, motor-lag method).
#: paper: RK4 at 1 kHz (the reproduction's integrator, unchanged); realistic: one
#: RK4 step per 200 Hz tick with the motor lag solved exactly at the stage times
#: (the accuracy study: docs/performance.md, "Plant integrator").
PLANT_INTEGRATOR = {"paper": (1000.0, "step"), "realistic": (200.0, "exact")}
PLANT_LAGS = ("exact", "step")
#: a vehicle has fallen once its tilt exceeds this [rad]
FELL_RAD = math.pi / 2


class WorldError(ValueError):
    """A world parameter is unknown, out of range or not allowed in the profile."""


# ----------------------------------------------------------------- the registry
@dataclass(frozen=True)
class Param:
    """One world parameter: ``name`` (group.field_unit), its default, unit and range."""

    name: str
    default: float
    unit: str
    lo: float
    hi: float
    doc: str
    integer: bool = False
    lo_open: bool = False          #: the value must be > lo (else >= lo)
    aliases: Tuple[str, ...] = ()
    paper: bool = False            #: also settable in the paper profile
    zero_means: str = ""           #: the default 0 stands for this firmware value

    def check(self, a: np.ndarray, key: str = "") -> None:
        key = key or self.name
        if not np.all(np.isfinite(a)):
            raise WorldError(f"world parameter {key} must be finite")
        if self.zero_means and np.any(a <= 0):
            raise WorldError(f"world parameter {key} must be > 0 (leave it out for "
                             f"{self.zero_means})")
        low = np.any(a <= self.lo) if self.lo_open else np.any(a < self.lo)
        if low or np.any(a > self.hi):
            lo = f"> {self.lo:g}" if self.lo_open else f">= {self.lo:g}"
            if self.lo == 0.0 and self.lo_open and self.hi == _INF:
                what = "positive"
            elif self.hi == _INF:
                what = lo
            elif self.unit == "1" and (self.lo, self.hi) == (0.0, 1.0):
                what = "a probability, >= 0 and <= 1"
            else:
                what = f"{lo} and <= {self.hi:g}"
            raise WorldError(f"world parameter {key} must be {what} [{self.unit}]")
        if self.integer and np.any(a != np.round(a)):
            raise WorldError(f"world parameter {key} must be an integer")


_INF = math.inf
_P = PlantParams()
_PLANT_DOC = {"m": ("kg", "body mass"), "M_w": ("kg", "mass of each wheel"),
              "r": ("m", "wheel radius"), "l": ("m", "axle to body CoM"),
              "J_w": ("kg m^2", "wheel inertia about its axle"),
              "J_theta": ("kg m^2", "body pitch inertia about the CoM"),
              "J_delta": ("kg m^2", "body yaw inertia"),
              "D": ("m", "half the distance between the wheels"), "g": ("m/s^2", "gravity")}
PLANT_PARAMS = tuple(
    Param(f"plant.{f.name}", getattr(_P, f.name), _PLANT_DOC[f.name][0], 0.0, _INF,
          _PLANT_DOC[f.name][1], lo_open=True, aliases=(f.name,), paper=True)
    for f in dataclasses.fields(PlantParams)) + (
    # the equations (not a vehicle property): the paper profile keeps the paper's
    Param("plant.model", 1.0, "0/1", 0.0, 1.0,
          "plant equations: 0 the paper's (§1.3), 1 the full no-slip model (§1.6)",
          integer=True, aliases=("model",)),)

SENSOR_PARAMS = (
    # UWB two-way ranging (DW1000 class)
    Param("uwb.rate_hz", 10.0, "Hz", 0.0, 1000.0, "ranges per anchor per second", lo_open=True,
          aliases=("uwb.rate",)),
    Param("uwb.sigma_m", 0.1, "m", 0.0, 10.0, "white range noise (DW1000 '10 cm')",
          aliases=("uwb.sigma",)),
    Param("uwb.bias_max_m", 0.1, "m", 0.0, 10.0, "per-anchor constant bias ~ U(-b, b)"),
    Param("uwb.sig_bias_m", 0.05, "m", 0.0, 10.0,
          "signal-level bias sig_bias_m log10(d / sig_ref_m)"),
    Param("uwb.sig_ref_m", 5.0, "m", 0.0, 1000.0, "range where the signal-level bias is 0",
          lo_open=True),
    Param("uwb.nlos_p", 0.005, "1", 0.0, 1.0, "per-range chance an anchor enters an NLOS burst"),
    Param("uwb.nlos_len", 10.0, "ranges", 1.0, 1e9, "mean NLOS burst length (geometric)"),
    Param("uwb.nlos_mean_m", 0.3, "m", 0.0, 100.0, "NLOS extra path ~ Exp(mean), positive"),
    Param("uwb.outlier_p", 0.01, "1", 0.0, 1.0, "gross-outlier probability per range"),
    Param("uwb.outlier_m", 3.0, "m", 0.0, 100.0, "outlier offset ~ U(-outlier_m, +outlier_m)"),
    Param("uwb.dropout_p", 0.02, "1", 0.0, 1.0, "probability a range is missing"),
    Param("uwb.stagger", 1.0, "0/1", 0.0, 1.0,
          "1: anchors spread over the period; 0: all on one tick", integer=True),
    # wheel encoders
    Param("enc.cpr", 0.0, "counts/rev", 0.0, 1e6, "counts per wheel revolution", integer=True,
          aliases=("encoders.cpr",), zero_means="the firmware's ODO_CPR"),
    Param("enc.glitch_counts", 1000.0, "counts", 0.0, 32767.0,
          "size of an encoder-glitch fault's jump", integer=True, aliases=("enc.glitch",)),
    # motor drivers
    Param("act.tau_max_nm", 0.0, "N m", 0.0, 100.0, "per-wheel torque limit (current limit)",
          aliases=("act.tau_max",), paper=True, zero_means="the firmware's CTRL_TAU_MAX"),
    Param("act.lag_s", 0.010, "s", 0.0, 1.0, "first-order motor torque lag",
          aliases=("act.lag",)),
    Param("act.delay_ticks", 1.0, "ticks", 0.0, float(lib.TWIP_SIM_MAX_DELAY),
          "computation delay: the torque of tick k acts from tick k + delay", integer=True,
          aliases=("act.delay",)),
    # MPU-6050 (PS-MPU-6000A rev 3.4)
    Param("imu.gyro_noise_dps_rthz", 0.005, "deg/s/rtHz", 0.0, 10.0, "gyro noise density"),
    Param("imu.accel_noise_ug_rthz", 400.0, "ug/rtHz", 0.0, 1e5, "accel noise density"),
    Param("imu.gyro_bias_sigma_dps", 2.0, "deg/s", 0.0, 20.0,
          "gyro zero-rate offset per axis ~ N(0, s), clipped to +-20 deg/s"),
    Param("imu.accel_offset_sigma_mg", 20.0, "mg", 0.0, 80.0,
          "accel zero-g offset ~ N(0, s) on x, y and N(0, 1.5 s) on z, clipped to 50/50/80 mg"),
    Param("imu.scale_sigma", 0.01, "1", 0.0, 0.03,
          "sensitivity error per axis ~ N(0, s), clipped to +-3 %"),
    Param("imu.cross_axis_sigma", 0.005, "1", 0.0, 0.02,
          "cross-axis sensitivity ~ N(0, s), clipped to +-2 %"),
    Param("imu.dlpf_filter", 1.0, "0/1", 0.0, 1.0,
          "1: the DLPF's delay and low-pass act on the signal", integer=True),
    Param("imu.temp_c", 25.0, "degC", -40.0, 85.0, "die temperature (TEMP_OUT)"),
    # time-correlated and geometric errors (docs/model.md §5.12)
    Param("uwb.gm_sigma_m", 0.03, "m", 0.0, 10.0,
          "per-anchor Gauss-Markov range bias: stationary sigma (§5.12)"),
    Param("uwb.gm_tau_s", 2.0, "s", 0.0, 1e6, "its correlation time", lo_open=True),
    Param("uwb.latency_s", 0.02, "s", 0.0, 0.1,
          "ranging latency: a range reports the geometry of this long ago"),
    Param("uwb.survey_sigma_m", 0.02, "m", 0.0, 1.0,
          "anchor survey error per axis ~ N(0, s): true anchor - the firmware's"),
    Param("uwb.body_radius_m", 0.06, "m", 0.0, 1.0,
          "radius of the body's shadow cylinder (0: no body shadowing)"),
    Param("uwb.body_top_m", 0.14, "m", 0.0, 10.0,
          "its top, above the axle along the body's axis (the tag 1 cm above it)"),
    Param("uwb.body_back_m", 0.0, "m", 0.0, 1.0,
          "its axis behind the tag's (> radius: the tag on the body's front face)"),
    Param("uwb.shadow_mean_m", 0.2, "m", 0.0, 100.0,
          "a shadowed range's extra path ~ Exp(mean), positive"),
    Param("uwb.shadow_drop_p", 0.1, "1", 0.0, 1.0,
          "probability a shadowed range is missing"),
    Param("imu.gyro_rw_dps_rts", 0.001, "deg/s/rts", 0.0, 1.0,
          "gyro bias random walk (rate random walk density), per axis"),
    Param("imu.vib_accel_mg_per_radps", 1.0, "mg/(rad/s)", 0.0, 100.0,
          "vibration: accel line amplitude per rad/s of each wheel's speed (§5.12)"),
    Param("imu.vib_gyro_dps_per_radps", 0.01, "(deg/s)/(rad/s)", 0.0, 10.0,
          "vibration: gyro line amplitude per rad/s of each wheel's speed (§5.12)"),
    Param("imu.vib_h2", 0.5, "1", 0.0, 10.0,
          "vibration: second harmonic's amplitude / the first's"),
    Param("imu.misalign_sigma_deg", 0.5, "deg", 0.0, 10.0,
          "mount misalignment per axis ~ N(0, s), clipped to +-3 s (§5.12)"),
    Param("imu.jitter_max_s", 0.0005, "s", 0.0, 0.002,
          "read-time jitter: the sample is the signal at t + U(-j, j)"),
    # floor
    Param("bump.rate_hz", 0.0, "1/s", 0.0, 1000.0,
          "Poisson rate of horizontal impulses at the CoM", paper=True),
    Param("bump.impulse_ns", 0.0, "N s", 0.0, 100.0, "their standard deviation", paper=True),
    # one fault of each kind as numbers (what a sweep can vary; --fault specs add more)
    Param("fault.uwb_dropout_t_s", 0.0, "s", 0.0, 1e6, "UWB outage start (run clock)",
          paper=True),
    Param("fault.uwb_dropout_s", 0.0, "s", 0.0, 1e6, "UWB outage length (0: none)", paper=True),
    Param("fault.nlos_t_s", 0.0, "s", 0.0, 1e6, "NLOS fault start", paper=True),
    Param("fault.nlos_s", 0.0, "s", 0.0, 1e6, "NLOS fault length (0: none)", paper=True),
    Param("fault.nlos_bias_m", 0.0, "m", 0.0, 100.0, "NLOS fault's extra range", paper=True),
    Param("fault.nlos_anchor", 0.0, "index", 0.0, float(N_ANCHORS - 1),
          "NLOS fault's anchor", integer=True, paper=True),
)

#: wheel-floor contact and each wheel's own radius (docs/model.md §1.7; the
#: realistic profile's full model only: plant.model = 1)
CONTACT_PARAMS = (
    Param("floor.mu", 0.7, "1", 0.05, 1.5,
          "tyre-floor friction coefficient (rolling: up to mu N; slipping: mu N); "
          "0.7 sealed wood / tile, docs/model.md §1.7", aliases=("mu", "floor.friction")),
    Param("wheel.radius_scale_l", 1.0, "1", 0.5, 1.5,
          "left wheel radius / plant.r (tyre wear; the firmware keeps its nominal r)"),
    Param("wheel.radius_scale_r", 1.0, "1", 0.5, 1.5,
          "right wheel radius / plant.r (tyre wear; the firmware keeps its nominal r)"),
)
#: the gearmotors, H-bridges and battery (docs/model.md, "Gearmotor, H-bridge and
#: battery"; hil_sim/csrc/twip_motor.c). The motor's constants are derived from its
#: datasheet figures (motor_constants); Pololu 37D 30:1 metal gearmotor at 12 V.
MOTOR_PARAMS = (
    Param("motor.model", 1.0, "0/1", 0.0, 1.0,
          "0 the ideal torque actuator (act.*: clamp, lag), 1 duty -> H-bridge -> battery -> "
          "gearmotor (the realistic default; docs/model.md §5.13)",
          integer=True),
    Param("motor.v_rated_v", 12.0, "V", 0.0, 100.0, "voltage of the datasheet figures",
          lo_open=True),
    Param("motor.stall_torque_nm", 1.37, "N m", 0.0, 100.0,
          "stall torque at the output at v_rated (37D 30:1: 1.37 N m = 14 kg cm)", lo_open=True),
    Param("motor.stall_current_a", 5.5, "A", 0.0, 100.0, "stall current at v_rated",
          lo_open=True),
    Param("motor.free_speed_radps", 34.6, "rad/s", 0.0, 1000.0,
          "free-run speed at the output at v_rated (330 rpm)", lo_open=True),
    Param("motor.free_current_a", 0.2, "A", 0.0, 100.0, "free-run current at v_rated"),
    Param("motor.coulomb_frac", 0.5, "1", 0.0, 1.0,
          "share of the free-run friction that is Coulomb (the rest viscous)"),
    Param("motor.w_stick_radps", 0.05, "rad/s", 0.0, 10.0,
          "Coulomb friction's stick band at the output", lo_open=True),
    Param("motor.backlash_deg", 1.0, "deg", 0.0, 30.0,
          "gearbox free play at the output (a dead zone of +-half)"),
    Param("motor.jm_kgm2", 2.7e-3, "kg m^2", 0.0, 1.0,
          "motor side's inertia at the output, rotor x ratio^2 (about 3e-6 x 30^2)",
          lo_open=True),
    Param("motor.rotor_in_plant", 1.0, "0/1", 0.0, 1.0,
          "1: the rotor turns with its wheel (relative to the body) in the plant while "
          "the gear train is engaged; 0: only in the backlash gap (docs/model.md §1.8)",
          integer=True),
    Param("motor.kt_scale_l", 1.0, "1", 0.0, 10.0,
          "left motor's Kt (and Ke) / nominal (unit spread)", lo_open=True),
    Param("motor.kt_scale_r", 1.0, "1", 0.0, 10.0, "right motor's Kt (and Ke) / nominal",
          lo_open=True),
    Param("motor.r_scale_l", 1.0, "1", 0.0, 10.0, "left motor's armature R / nominal",
          lo_open=True),
    Param("motor.r_scale_r", 1.0, "1", 0.0, 10.0, "right motor's armature R / nominal",
          lo_open=True),
    Param("hbridge.f_pwm_hz", 20000.0, "Hz", 0.0, 1e6, "PWM frequency", lo_open=True),
    Param("hbridge.t_dead_s", 1e-6, "s", 0.0, 1e-4,
          "dead time per PWM period (duty lost: f_pwm t_dead)"),
    Param("hbridge.duty_min", 0.01, "1", 0.0, 0.5, "|duty| below this gives no pulse"),
    Param("hbridge.i_max_a", 6.5, "A", 0.0, 100.0,
          "driver's current limit (TB9051FTG class, ~6.5 A)", lo_open=True),
    Param("batt.cells", 3.0, "cells", 1.0, 12.0, "LiPo cells in series", integer=True),
    Param("batt.capacity_ah", 2.2, "A h", 0.0, 100.0, "capacity (2200 mA h 3S pack)",
          lo_open=True),
    Param("batt.r_int_ohm", 0.05, "ohm", 0.0, 10.0,
          "pack internal resistance with wiring (3 x ~12 mOhm cells + ~15 mOhm)"),
    Param("batt.soc", 1.0, "1", 0.0, 1.0, "state of charge at the start (1 = full, 12.6 V)"),
    Param("batt.i_aux_a", 0.15, "A", 0.0, 10.0,
          "electronics' draw (MCU, IMU, UWB, Bluetooth, encoders)"),
)
#: the motor current-sense channels (docs/model.md §5.13, "Current sensing";
#: hil_sim/csrc/twip_motor.c): per motor a shunt and a current-sense amplifier
#: referenced to mid-rail (INA240A1 class: 20 V/V on 10 mOhm), read by the
#: board's 12-bit ADC (its reference: the firmware's ADC_VREF) in step with the
#: PWM. Gain error and offset are drawn per channel from the vehicle's seed.
ISENSE_PARAMS = (
    Param("isense.gain_v_per_a", 0.2, "V/A", 0.0, 10.0,
          "shunt x amplifier gain (10 mOhm x 20 V/V)", lo_open=True),
    Param("isense.zero_v", 1.65, "V", 0.0, 10.0,
          "output at 0 A (the amplifier's REF at mid-rail of 3.3 V)"),
    Param("isense.gain_err_max", 0.02, "1", 0.0, 0.5,
          "each channel's gain error ~ U(-max, max): shunt 1 % + amplifier 0.2 % + "
          "wiring, with margin"),
    Param("isense.offset_max_v", 0.02, "V", 0.0, 1.0,
          "each channel's zero offset ~ U(-max, max): mid-rail divider 1 % resistors "
          "(+-16 mV) + amplifier offset x gain"),
    Param("isense.noise_lsb", 2.0, "LSB", 0.0, 100.0,
          "white noise at the ADC, rms (PWM ripple residue, amplifier and ADC noise)"),
)

PARAMS: Dict[str, Param] = {p.name: p for p in
                         PLANT_PARAMS + SENSOR_PARAMS + CONTACT_PARAMS + MOTOR_PARAMS
                         + ISENSE_PARAMS}
ALIASES: Dict[str, str] = {a: p.name for p in PARAMS.values() for a in p.aliases}
PLANT_NAMES = tuple(f.name for f in dataclasses.fields(PlantParams))
#: what the paper profile's exact world sets (and refuses to change)
PAPER_VALUES = {"uwb.sigma_m": 0.0, "uwb.bias_max_m": 0.0, "uwb.sig_bias_m": 0.0,
                "uwb.nlos_p": 0.0, "uwb.outlier_p": 0.0, "uwb.dropout_p": 0.0,
                "uwb.stagger": 0.0, "act.lag_s": 0.0, "act.delay_ticks": 0.0,
                "imu.gyro_noise_dps_rthz": 0.0, "imu.accel_noise_ug_rthz": 0.0,
                "imu.gyro_bias_sigma_dps": 0.0, "imu.accel_offset_sigma_mg": 0.0,
                "imu.scale_sigma": 0.0, "imu.cross_axis_sigma": 0.0, "imu.dlpf_filter": 0.0,
                # §5.12's time-correlated and geometric errors
                "uwb.gm_sigma_m": 0.0, "uwb.latency_s": 0.0, "uwb.survey_sigma_m": 0.0,
                "uwb.body_radius_m": 0.0, "imu.gyro_rw_dps_rts": 0.0,
                "imu.vib_accel_mg_per_radps": 0.0, "imu.vib_gyro_dps_per_radps": 0.0,
                "imu.misalign_sigma_deg": 0.0, "imu.jitter_max_s": 0.0,
                # the paper's ideal torque actuator, not the gearmotor
                "motor.model": 0.0,
                # ... and no current-sense errors (the paper's drive does not read it)
                "isense.gain_err_max": 0.0, "isense.offset_max_v": 0.0,
                "isense.noise_lsb": 0.0}
#: ... and of the plant: the paper's equations (docs/model.md §1.3), not §1.6's
PAPER_PLANT_VALUES = {"plant.model": 0.0}
PAPER_OK = tuple(n for n, p in PARAMS.items() if p.paper and not n.startswith("plant."))


def sensor_names() -> List[str]:
    """The ``--sensor`` / sweep names (every non-plant parameter), sorted."""
    return sorted(n for n in PARAMS if not n.startswith("plant."))


def canonical(key: str, group: str = "sensor") -> str:
    """The registry name of ``key`` (an alias, any case; bare plant names with
    group="plant"); WorldError naming the valid names when unknown."""
    k = key.strip()
    if group == "plant":
        name = k if k.startswith("plant.") else "plant." + k
        if name in PARAMS:
            return name
        raise WorldError(f"unknown plant parameter {key!r}; valid names: "
                         f"{', '.join(PLANT_NAMES + ('model',))}")
    k = k.lower()
    name = ALIASES.get(k, k)
    if name in PARAMS and not name.startswith("plant."):
        return name
    raise WorldError(f"unknown sensor parameter {key!r}; valid names: {', '.join(sensor_names())}")


def resolve(profile: str, n: int, sensor: Optional[Mapping[str, object]] = None,
            plant: Optional[Mapping[str, object]] = None, seeds: Optional[Sequence[int]] = None,
            population: Optional[str] = None) -> Dict[str, np.ndarray]:
    """Every parameter of the registry for ``n`` vehicles (arrays of length n):
    the defaults, the profile's values, the vehicles drawn from ``population``
    (default the profile's, :data:`PROFILE_POPULATION`; needs ``seeds``, one per
    vehicle; without seeds and population the nominal vehicle), then the
    overrides (a scalar or n values each; an overridden name is not drawn),
    range-checked. WorldError for unknown names, values out of range, or a
    sensor override the paper profile does not allow."""
    if profile not in PROFILES:
        raise WorldError(f"unknown profile {profile!r}; choose from {list(PROFILES)}")
    vals = {name: np.full(n, float(p.default)) for name, p in PARAMS.items()}
    if profile == "paper":
        for name, v in {**PAPER_VALUES, **PAPER_PLANT_VALUES}.items():
            vals[name][:] = v
    if population is not None or seeds is not None:
        pop = PROFILE_POPULATION[profile] if population is None else population
        if seeds is None or len(seeds) != n:
            raise WorldError(f"population {pop!r}: needs one seed per vehicle ({n})")
        skip = overridden(sensor, plant)
        drawn = draw_population(pop, seeds, vals, skip)
        if profile == "paper":
            bad = [k for k in drawn if not PARAMS[k].paper]
            if bad:
                raise WorldError(f"population {pop!r} draws {', '.join(bad)}, which the "
                                 f"paper profile keeps exact; use profile realistic")
        vals.update(drawn)
    for group, over in (("plant", plant), ("sensor", sensor)):
        for key, v in (over or {}).items():
            name = canonical(key, group)
            p = PARAMS[name]
            if profile == "paper" and not p.paper:
                raise WorldError(
                    f"sensor parameter {key!r} needs profile realistic (the paper profile's "
                    f"sensors are exact; it accepts {', '.join(PAPER_OK)})")
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise WorldError(f"world parameter {key}: not a number: {v!r}") from None
            if a.ndim == 0:
                a = np.full(n, float(a))
            if a.shape != (n,):
                raise WorldError(f"{key}: expected a scalar or {n} values, got shape {a.shape}")
            p.check(a, key)
            vals[name] = a.copy()
    return vals


# ----------------------------------------------------------------- vehicle populations
@dataclass(frozen=True)
class Draw:
    """One entry of a population: registry parameter ``name`` drawn per vehicle
    from a uniform distribution over [lo, hi]: relative to the vehicle's nominal
    value (``rel``: value = nominal * (1 + U(lo, hi))) or absolute (value =
    U(lo, hi)). ``corner``: the entry takes part in the population's corner rule
    (:func:`draw_population`). ``why``: where the range comes from."""

    name: str
    lo: float
    hi: float
    rel: bool
    why: str
    corner: bool = False


#: a seed's own stream for its vehicle's draws (beside the world's other streams)
POP_STREAM = 0x504F50            # "POP"
#: corner rule: a population with k corner entries gives the seeds whose
#: seed % CORNER_PERIOD < 2**k the 2**k corners of those entries' box (bit j of
#: seed % CORNER_PERIOD: entry j at its hi end, else its lo end); every other
#: seed draws them uniformly
CORNER_PERIOD = 20

_DEFAULT_POP = (
    Draw("plant.m", -0.05, 0.25, True,
         "body mass 1.9 .. 2.5 kg: -5 % a lighter build, +25 % = +0.5 kg a payload"),
    Draw("plant.l", -0.10, 0.10, True, "CoM height +-10 % (battery and payload placement)"),
    Draw("plant.J_theta", -0.20, 0.20, True, "pitch inertia +-20 % (mass distribution)"),
    Draw("wheel.radius_scale_l", -0.01, 0.01, True, "left tyre radius +-1 % (wear)"),
    Draw("wheel.radius_scale_r", -0.01, 0.01, True,
         "right tyre radius +-1 %, drawn apart from the left"),
    Draw("motor.kt_scale_l", -0.10, 0.10, True, "left motor torque constant +-10 %"),
    Draw("motor.kt_scale_r", -0.10, 0.10, True, "right motor torque constant +-10 %"),
    Draw("motor.r_scale_l", -0.10, 0.10, True, "left winding resistance +-10 %"),
    Draw("motor.r_scale_r", -0.10, 0.10, True, "right winding resistance +-10 %"),
    Draw("batt.soc", 0.2, 1.0, False, "battery state of charge: full to 20 %"),
    Draw("floor.mu", 0.5, 0.9, False, "floor friction coefficient (carpet .. dry tile)"),
)
#: the named populations: registry parameter -> distribution, drawn per vehicle
#: from its seed (docs/model.md §5.11). ``nominal`` draws nothing (the vehicle of
#: the registry's defaults); ``default`` is the realistic profile's (ranges as wide
#: as real builds differ); ``stress`` is ``default`` with m and l each +-30 % and
#: their four corners included (CORNER_PERIOD)
POPULATIONS: Dict[str, Tuple[Draw, ...]] = {
    "nominal": (),
    "default": _DEFAULT_POP,
    "stress": tuple(
        Draw(d.name, -0.30, 0.30, True, f"stress: {d.name[6:]} +-30 %, corners included",
             corner=True) if d.name in ("plant.m", "plant.l") else d
        for d in _DEFAULT_POP),
}
#: each profile's population unless one is asked for (paper: the paper's vehicle)
PROFILE_POPULATION = {"realistic": "default", "paper": "nominal"}
#: table entries naming parameters other pieces of issue 15 add to the registry
#: (the motor, battery, wheel and floor models): skipped while the registry lacks
#: them, drawn as soon as it has them (tests/sim/test_population.py checks that
#: every table entry is a registry parameter or listed here)
POPULATION_PENDING: frozenset = frozenset()


def population_names() -> List[str]:
    """The names of :data:`POPULATIONS`."""
    return list(POPULATIONS)


def _population(name: str) -> Tuple[Draw, ...]:
    if name not in POPULATIONS:
        raise WorldError(f"unknown population {name!r}; choose from {population_names()}")
    return POPULATIONS[name]


def drawn_names(population: str, skip=()) -> List[str]:
    """The registry names ``population`` draws (in table order): its entries the
    registry has, less ``skip`` (the overridden names)."""
    skip = set(skip)
    return [d.name for d in _population(population) if d.name in PARAMS and d.name not in skip]


def _unit_draw(seed: int, name: str) -> float:
    """U(0, 1) for parameter ``name`` of the vehicle of ``seed``: a sub-stream of
    its own (keyed by the seed, POP_STREAM and a CRC-32 of the name), so that an
    entry's draw does not depend on the other entries, their order or number."""
    s = int(seed)
    key = [s & 0xFFFFFFFF, (s >> 32) & 0xFFFFFFFF, POP_STREAM, zlib.crc32(name.encode())]
    return float(np.random.default_rng(np.random.SeedSequence(key)).random())


def draw_population(population: str, seeds: Sequence[int], nominal: Mapping[str, np.ndarray],
                    skip=()) -> Dict[str, np.ndarray]:
    """The drawn values of every vehicle (``seeds``: one per vehicle) for the
    names :func:`drawn_names` gives: name -> array (len(seeds)). ``nominal``: the
    vehicles' values before the draw (relative draws scale them). A vehicle's
    draws depend on its seed only (vehicle k of a batch = the single run with
    seed k). Corner entries follow :data:`CORNER_PERIOD`'s rule."""
    table = _population(population)
    names = set(drawn_names(population, skip))
    corners = [d.name for d in table if d.corner]
    out: Dict[str, np.ndarray] = {}
    for d in table:
        if d.name not in names:
            continue
        a = np.empty(len(seeds))
        for i, seed in enumerate(seeds):
            c = int(seed) % CORNER_PERIOD
            if d.corner and c < 2 ** len(corners):
                frac = float((c >> corners.index(d.name)) & 1)
            else:
                frac = _unit_draw(int(seed), d.name)
            x = d.lo + (d.hi - d.lo) * frac
            a[i] = nominal[d.name][i] * (1.0 + x) if d.rel else x
        PARAMS[d.name].check(a, f"{d.name} (population {population})")
        out[d.name] = a
    return out


def vehicle_summary(vals: Mapping[str, np.ndarray], i: int, population: str,
                    skip=()) -> dict:
    """Vehicle i's drawn vehicle for the run summary: the population, the drawn
    values, and the table's entries the registry does not have yet."""
    return {"population": population,
            "drawn": {name: float(vals[name][i]) for name in drawn_names(population, skip)},
            "pending": [d.name for d in _population(population) if d.name not in PARAMS]}


def overridden(sensor: Optional[Mapping[str, object]] = None,
               plant: Optional[Mapping[str, object]] = None) -> List[str]:
    """The registry names the overrides set (they are not drawn)."""
    return ([canonical(k, "plant") for k in (plant or {})]
            + [canonical(k, "sensor") for k in (sensor or {})])


def uwb_period_ticks(uwb_rate_hz: float, tick_hz: float) -> int:
    """Control ticks per UWB ranging period; WorldError when ``uwb.rate_hz``
    does not divide the tick rate (``SYS_RATE_HZ``)."""
    period = tick_hz / uwb_rate_hz
    pt = max(1, int(round(period)))
    if abs(period - pt) > 1e-6 * period:
        raise WorldError(f"uwb.rate_hz {uwb_rate_hz:g} does not divide the tick rate "
                         f"{tick_hz:g}")
    return pt


def plant_params(vals: Mapping[str, np.ndarray], i: int) -> PlantParams:
    """Vehicle i's :class:`PlantParams` from :func:`resolve`'s values."""
    return PlantParams(**{k: float(vals["plant." + k][i]) for k in PLANT_NAMES})


def plant_model(vals: Mapping[str, np.ndarray], i: int) -> str:
    """Vehicle i's plant equations, ``"paper"`` or ``"full"`` (``plant.model``)."""
    return "full" if vals["plant.model"][i] else "paper"


def plant_consts(pp: PlantParams, model: str = "paper") -> list:
    """The C kernel's constants (twip_sim.h TWIP_SIM_M..MODEL) of a plant, computed
    as hil_sim.plant.Plant(pp, model=model) does."""
    P = pp.m * pp.l ** 2 + pp.J_theta
    Q = pp.m + 2.0 * pp.M_w + 2.0 * pp.J_w / pp.r ** 2
    alpha = pp.alpha_full if model == "full" else pp.alpha
    ml = pp.m * pp.l
    return [pp.m, pp.l, pp.r, pp.D, pp.g, P, Q, alpha, P * Q, ml, pp.m * pp.l * pp.l,
            (pp.m * pp.l) ** 2, float(PLANT_MODELS[model])]


def contact_consts(pp: PlantParams, mu: float = 0.7, scale_l: float = 1.0,
                   scale_r: float = 1.0) -> list:
    """The contact model's constants (twip_sim.h TWIP_SIM_C_M..RR), computed as
    hil_sim.plant.Plant(pp, model="full", contact=...) does."""
    return [pp.m, pp.m + 2.0 * pp.M_w, pp.J_delta + 2.0 * pp.D ** 2 * pp.M_w + pp.J_w, pp.J_w,
            2.0 * pp.M_w * pp.r, float(mu), pp.r * scale_l, pp.r * scale_r]


def contact_params(vals: Mapping[str, np.ndarray], i: int) -> "ContactParams":
    """Vehicle i's :class:`hil_sim.plant.ContactParams` from :func:`resolve`'s values."""
    return ContactParams(mu=float(vals["floor.mu"][i]),
                         radius_scale_l=float(vals["wheel.radius_scale_l"][i]),
                         radius_scale_r=float(vals["wheel.radius_scale_r"][i]))


def motor_constants(vals: Mapping[str, np.ndarray], i: int) -> dict:
    """Vehicle i's nominal gearmotor constants at the output shaft from the
    datasheet figures (docs/model.md, "Gearmotor, H-bridge and battery"):
    R = V / I_stall, Ke = (V - I_free R) / w_free, Kt = Ke (SI units); the
    free-run friction eta Kt I_free splits into Coulomb Tc (coulomb_frac) and
    viscous b w_free; the stall torque eta Kt I_stall - Tc fixes eta."""
    g = {k: float(vals["motor." + k][i]) for k in
         ("v_rated_v", "stall_torque_nm", "stall_current_a", "free_speed_radps",
          "free_current_a", "coulomb_frac")}
    R = g["v_rated_v"] / g["stall_current_a"]
    ke = (g["v_rated_v"] - g["free_current_a"] * R) / g["free_speed_radps"]
    if not ke > 0:
        raise WorldError("motor: free_current_a x R must be below v_rated_v")
    fr = g["coulomb_frac"]
    eta = g["stall_torque_nm"] / (ke * (g["stall_current_a"] - fr * g["free_current_a"]))
    if not 0 < eta <= 1:
        raise WorldError(f"motor: the datasheet figures give a gearbox efficiency {eta:.3f} "
                         f"outside (0, 1]")
    f0 = eta * ke * g["free_current_a"]
    return {"r_ohm": R, "ke_vs_per_rad": ke, "kt_nm_per_a": ke, "eta": eta,
            "tc_nm": fr * f0, "b_nms_per_rad": (1.0 - fr) * f0 / g["free_speed_radps"]}


def faults_from_params(vals: Mapping[str, np.ndarray], i: int) -> List[Fault]:
    """The faults the ``fault.*`` numbers of vehicle i describe (none when a
    length is 0)."""
    out = []
    t, d = float(vals["fault.uwb_dropout_t_s"][i]), float(vals["fault.uwb_dropout_s"][i])
    if d > 0:
        out.append(Fault("uwb-dropout", t, d, spec=f"uwb-dropout@{t:g}+{d:g}"))
    t, d = float(vals["fault.nlos_t_s"][i]), float(vals["fault.nlos_s"][i])
    b, a = float(vals["fault.nlos_bias_m"][i]), int(vals["fault.nlos_anchor"][i])
    if d > 0 and b > 0:
        out.append(Fault("uwb-nlos", t, d, bias_m=b, anchor=a,
                         spec=f"uwb-nlos@{t:g}+{d:g}:{b:g}:{a}"))
    return out


# ----------------------------------------------------------------- C struct views
_PRIM = {"float": "<f4", "double": "<f8", "uint8_t": "u1", "int8_t": "i1", "_Bool": "u1",
         "uint16_t": "<u2", "int16_t": "<i2", "uint32_t": "<u4", "int32_t": "<i4",
         "int": "<i4", "unsigned int": "<u4", "long": "<i8", "uint64_t": "<u8"}


def cstruct_dtype(ctype) -> np.dtype:
    """The numpy dtype with the exact layout of a C struct (nested structs and
    arrays included; offsets and size from cffi)."""
    t = ffi.typeof(ctype) if isinstance(ctype, str) else ctype
    if t.kind == "primitive":
        return np.dtype(_PRIM[t.cname])
    if t.kind == "enum":
        return np.dtype("<i4")
    if t.kind == "array":
        return np.dtype((cstruct_dtype(t.item), (t.length,)))
    if t.kind != "struct":
        raise TypeError(f"no numpy dtype for {t.cname}")
    names, formats, offsets = [], [], []
    for name, f in t.fields:
        names.append(name)
        formats.append(cstruct_dtype(f.type))
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": ffi.sizeof(t)})


VEHICLE_DTYPE = cstruct_dtype("twip_sim_vehicle_t")
_FAULT_KIND = {"uwb-dropout": lib.TWIP_SIM_F_UWB_DROPOUT, "uwb-nlos": lib.TWIP_SIM_F_UWB_NLOS,
               "push": lib.TWIP_SIM_F_PUSH, "imu-stuck": lib.TWIP_SIM_F_IMU_STUCK,
               "encoder-glitch": lib.TWIP_SIM_F_ENC_GLITCH,
               "tick-stall": lib.TWIP_SIM_F_TICK_STALL, "tick-jump": lib.TWIP_SIM_F_TICK_JUMP}
_WHEEL = {"left": 1, "right": 2, "both": 3}


# ----------------------------------------------------------------- the firmware's side
@dataclass(frozen=True)
class BoardConfig:
    """What the world takes from the firmware it is built for (the same ranges,
    CPR, mount heights, anchors, torque limit and rates), per vehicle."""

    rate_hz: float
    h_imu_m: float
    h_tag_m: float
    cpr: float
    tau_max_nm: float
    accel_fs_sel: int
    gyro_fs_sel: int
    dlpf_cfg: int
    smplrt_div: int
    anchors_m: Tuple[Tuple[float, float, float], ...]
    adc_vref_v: float = 3.3        #: the battery ADC's reference (ADC_VREF)
    batt_vdiv: float = 5.0         #: its divider ratio (BATT_VDIV)


def dlpf_filter(dlpf_cfg: int) -> Tuple[float, float, float, float]:
    """(accel alpha, accel delay samples, gyro alpha, gyro delay samples) of the
    DLPF at the 1 kHz sample clock: a first-order low-pass with ramp lag
    tau = 1/(2 pi BW) after a pure delay of (table delay - tau); where tau
    would exceed the table's delay (DLPF_CFG 5, 6), tau = the delay and no
    pure delay (docs/model.md §5.2)."""
    abw, adl, gbw, gdl, _ = DLPF_TABLE[int(dlpf_cfg) & 7]
    T = 1e-3
    out = []
    for bw, delay in ((abw, adl), (gbw, gdl)):
        if delay <= 0.0:
            out += [1.0, 0.0]
            continue
        tau = 1.0 / (2.0 * math.pi * bw)
        pure = delay - tau
        if pure < 0.0:
            tau, pure = delay, 0.0
        out += [T / (tau + T), pure / T]
    return tuple(out)


# ----------------------------------------------------------------- the world
class World:
    """N vehicles of one profile (see the module docstring).

    ``seeds``: N ints; ``vals``: :func:`resolve`'s arrays; ``faults``: one
    sequence of :class:`Fault` per vehicle (added to those of the ``fault.*``
    numbers); ``board``: one :class:`BoardConfig` per vehicle; ``state0``:
    (9, N) start states. ``plant_rate_hz`` / ``plant_lag``: the integrator
    (default: the profile's, :data:`PLANT_INTEGRATOR`).
    """

    def __init__(self, profile: str, seeds: Sequence[int], vals: Mapping[str, np.ndarray],
                 board: Sequence[BoardConfig], state0: np.ndarray,
                 faults: Optional[Sequence[Sequence[Fault]]] = None,
                 plant_rate_hz: Optional[float] = None, plant_lag: Optional[str] = None,
                 start_tick: int = 0) -> None:
        n = len(seeds)
        if not (isinstance(start_tick, (int, np.integer)) and 0 <= int(start_tick) < 2 ** 32):
            raise WorldError(f"start_tick must be an integer 0 .. 2^32 - 1, got {start_tick!r}")
        #: the board's tick counter at the rig's tick 0 (the firmware's counter starts there)
        self.start_tick = int(start_tick)
        if n < 1 or len(board) != n:
            raise WorldError("a world needs one seed and one board configuration per vehicle")
        rate = board[0].rate_hz
        if any(b.rate_hz != rate for b in board):
            raise WorldError("SYS_RATE_HZ must be the same for every vehicle of a batch")
        prate, plag = PLANT_INTEGRATOR[profile]
        prate = prate if plant_rate_hz is None else plant_rate_hz
        plag = plag if plant_lag is None else plant_lag
        if not (isinstance(prate, (int, float)) and math.isfinite(prate) and prate > 0):
            raise WorldError(f"plant_rate_hz must be a positive number, got {prate!r}")
        if plag not in PLANT_LAGS:
            raise WorldError(f"unknown plant_lag {plag!r}; choose from {list(PLANT_LAGS)}")
        self.profile = profile
        self.n = n
        self.seeds = np.asarray(seeds, dtype=np.int64)
        self.vals = dict(vals)
        self.board = tuple(board)
        self.rate_hz = float(rate)
        self.dt_s = 1.0 / self.rate_hz
        self.substeps = max(1, round(prate / self.rate_hz))
        self.h_s = self.dt_s / self.substeps
        self.plant_lag = plag
        self.plant_rate_hz = self.rate_hz * self.substeps
        self.plants = [plant_params(vals, i) for i in range(n)]
        #: per vehicle: "paper" or "full" (the plant's equations, ``plant.model``)
        self.plant_models = [plant_model(vals, i) for i in range(n)]
        fl = [list(faults[i]) if faults is not None else [] for i in range(n)]
        self.faults = [FaultSchedule(tuple(fl[i] + faults_from_params(vals, i))) for i in range(n)]
        self.veh = ffi.new("twip_sim_vehicle_t[]", n)
        self.view = np.frombuffer(ffi.buffer(self.veh), dtype=VEHICLE_DTYPE)
        state0 = np.asarray(state0, dtype=float)
        # 9 rows (the wheels' spin rates follow from rolling) or all 11
        state0 = state0.reshape(-1, n)
        if state0.shape[0] not in (9, 11):
            raise WorldError(f"state0 must have 9 or 11 rows, got {state0.shape[0]}")
        for i in range(n):
            self._configure(i, state0[:, i])
        self._in_ptr = None

    def _configure(self, i: int, s0) -> None:
        v, b, V = self.veh[i], self.board[i], {k: float(a[i]) for k, a in self.vals.items()}
        real = self.profile == "realistic"
        pp = self.plants[i]
        v.consts[0:13] = plant_consts(pp, self.plant_models[i])
        cp = contact_params(self.vals, i)
        v.cconsts[0:8] = contact_consts(pp, cp.mu, cp.radius_scale_l, cp.radius_scale_r)
        s0 = [float(x) for x in s0]
        if len(s0) == 9:
            full = self.plant_models[i] == "full"
            rl = pp.r * cp.radius_scale_l if full else pp.r
            rr = pp.r * cp.radius_scale_r if full else pp.r
            s0 += [(s0[3] - pp.D * s0[4]) / rl, (s0[3] + pp.D * s0[4]) / rr]
        v.state[0:11] = s0
        # actuators
        v.tau_max_nm = V["act.tau_max_nm"] or b.tau_max_nm
        v.lag_s = V["act.lag_s"]
        v.delay_ticks = int(V["act.delay_ticks"])
        # gearmotors, H-bridges, battery (twip_motor.c)
        v.motor_model = int(V["motor.model"])
        mc = motor_constants(self.vals, i)
        for k, side in enumerate("lr"):
            v.mot_kt[k] = mc["kt_nm_per_a"] * V["motor.kt_scale_" + side]
            v.mot_ke[k] = mc["ke_vs_per_rad"] * V["motor.kt_scale_" + side]
            v.mot_r[k] = mc["r_ohm"] * V["motor.r_scale_" + side]
        v.mot_eta, v.mot_tc_nm, v.mot_b_nms = mc["eta"], mc["tc_nm"], mc["b_nms_per_rad"]
        v.mot_w_stick_radps = V["motor.w_stick_radps"]
        v.mot_backlash_rad = math.radians(V["motor.backlash_deg"])
        v.mot_jm_kgm2 = V["motor.jm_kgm2"]
        v.mot_rotor_in_plant = int(V["motor.rotor_in_plant"])
        v.hb_f_pwm_hz, v.hb_t_dead_s = V["hbridge.f_pwm_hz"], V["hbridge.t_dead_s"]
        v.hb_duty_min, v.hb_i_max_a = V["hbridge.duty_min"], V["hbridge.i_max_a"]
        v.batt_cells, v.batt_capacity_ah = V["batt.cells"], V["batt.capacity_ah"]
        v.batt_r_int_ohm, v.batt_soc0 = V["batt.r_int_ohm"], V["batt.soc"]
        v.batt_i_aux_a = V["batt.i_aux_a"]
        v.adc_vref_v, v.adc_vdiv = b.adc_vref_v, b.batt_vdiv
        # the motor current-sense channels (twip_motor.c)
        v.is_gain_v_per_a, v.is_zero_v = V["isense.gain_v_per_a"], V["isense.zero_v"]
        v.is_gain_err_max, v.is_offset_max_v = V["isense.gain_err_max"], V["isense.offset_max_v"]
        v.is_noise_lsb = V["isense.noise_lsb"]
        # IMU
        v.imu_real = int(real)
        v.h_imu_m = b.h_imu_m
        ak = ACCEL_LSB_PER_G[b.accel_fs_sel & 3] / G0_MPS2
        gk = GYRO_LSB_PER_DPS[b.gyro_fs_sel & 3] * (180.0 / math.pi)
        v.lsb_per_unit[0:6] = [ak, ak, ak, gk, gk, gk]
        v.temp_raw = to_int16((V["imu.temp_c"] - MPU6050_TEMP_OFFSET_C) * MPU6050_TEMP_LSB_PER_C)
        v.gyro_bias_sigma_dps = V["imu.gyro_bias_sigma_dps"]
        s = V["imu.accel_offset_sigma_mg"]
        v.accel_offset_sigma_mg[0:3] = [s, s, 1.5 * s]
        v.scale_sigma = V["imu.scale_sigma"]
        v.cross_sigma = V["imu.cross_axis_sigma"]
        if V["imu.dlpf_filter"]:
            aa, ad, ga, gd = dlpf_filter(b.dlpf_cfg)
            if max(ad, gd) > int(lib.TWIP_SIM_IMU_HIST) - 2:
                raise WorldError(f"DLPF_CFG {b.dlpf_cfg}: delay longer than the model's history")
        else:
            aa, ad, ga, gd = 1.0, 0.0, 1.0, 0.0
        v.filt_alpha[0:6] = [aa, aa, aa, ga, ga, ga]
        v.filt_delay_smp[0:6] = [ad, ad, ad, gd, gd, gd]
        abw, _, gbw, _, _ = DLPF_TABLE[b.dlpf_cfg & 7]
        sa = V["imu.accel_noise_ug_rthz"] * 1e-6 * G0_MPS2 * math.sqrt(math.pi / 2 * abw)
        sg = V["imu.gyro_noise_dps_rthz"] * (math.pi / 180.0) * math.sqrt(math.pi / 2 * gbw)
        na = math.exp(-self.dt_s * 2.0 * math.pi * abw)
        ng = math.exp(-self.dt_s * 2.0 * math.pi * gbw)
        v.noise_sigma[0:6] = [sa, sa, sa, sg, sg, sg]
        v.noise_a[0:6] = [na, na, na, ng, ng, ng]
        v.smplrt_div = int(b.smplrt_div)
        # §5.12: gyro bias random walk (a step every 0.1 s), vibration, misalignment, jitter
        rw_every = max(1, int(round(0.1 * self.rate_hz)))
        v.rw_every = rw_every
        v.gyro_rw_step = (V["imu.gyro_rw_dps_rts"] * (math.pi / 180.0)
                          * math.sqrt(rw_every * self.dt_s))
        v.vib_accel_k = V["imu.vib_accel_mg_per_radps"] * 1e-3 * G0_MPS2
        v.vib_gyro_k = V["imu.vib_gyro_dps_per_radps"] * (math.pi / 180.0)
        v.vib_h2 = V["imu.vib_h2"]
        v.misalign_sigma_rad = math.radians(V["imu.misalign_sigma_deg"])
        v.jitter_max_s = V["imu.jitter_max_s"]
        # encoders
        v.cpr = V["enc.cpr"] or b.cpr
        v.glitch_counts = V["enc.glitch_counts"]
        # UWB
        for j in range(N_ANCHORS):
            v.anchor_m[j][0:3] = [float(c) for c in b.anchors_m[j]]
        v.h_tag_m = b.h_tag_m
        v.uwb_real = int(real)
        for f in ("sigma_m", "bias_max_m", "sig_bias_m", "sig_ref_m", "nlos_p", "nlos_len",
                  "nlos_mean_m", "outlier_p", "outlier_m", "dropout_p"):
            setattr(v, f, V["uwb." + f])
        pt = uwb_period_ticks(V["uwb.rate_hz"], self.rate_hz)
        v.period_ticks = pt
        # §5.12: Gauss-Markov bias stepped once per ranging period, latency, survey, body
        v.gm_sigma_m = V["uwb.gm_sigma_m"]
        v.gm_a = math.exp(-pt * self.dt_s / V["uwb.gm_tau_s"])
        lat = V["uwb.latency_s"] * self.rate_hz
        if lat > int(lib.TWIP_SIM_TAG_HIST) - 2:
            raise WorldError(f"uwb.latency_s {V['uwb.latency_s']:g}: longer than the model's "
                             f"history at {self.rate_hz:g} Hz "
                             f"({(int(lib.TWIP_SIM_TAG_HIST) - 2) / self.rate_hz:g} s)")
        v.latency_ticks = lat
        v.survey_sigma_m = V["uwb.survey_sigma_m"]
        rho, top, back = V["uwb.body_radius_m"], V["uwb.body_top_m"], V["uwb.body_back_m"]
        if rho > 0 and back < rho and 0.0 <= b.h_tag_m <= top:
            raise WorldError(f"the UWB tag (EST_TAG_H {b.h_tag_m:g} m on the body's axis) is "
                             f"inside the body's shadow cylinder (uwb.body_back_m {back:g} < "
                             f"uwb.body_radius_m {rho:g}, below uwb.body_top_m {top:g})")
        v.body_radius_m, v.body_top_m, v.body_back_m = rho, top, back
        v.shadow_mean_m = V["uwb.shadow_mean_m"]
        v.shadow_drop_p = V["uwb.shadow_drop_p"]
        v.phase_ticks[0:N_ANCHORS] = [(j * pt) // N_ANCHORS if V["uwb.stagger"] else 0
                                      for j in range(N_ANCHORS)]
        # floor, faults
        v.bump_rate_hz = V["bump.rate_hz"]
        v.bump_sigma_ns = V["bump.impulse_ns"]
        fs = [f for f in self.faults[i].faults if f.kind in _FAULT_KIND]
        if len(fs) > MAX_FAULTS:
            raise WorldError(f"at most {MAX_FAULTS} sensor/plant faults per vehicle")
        v.n_faults = len(fs)
        for j, f in enumerate(fs):
            q = v.fault[j]
            q.kind = _FAULT_KIND[f.kind]
            q.t0_s, q.t1_s = f.t_s, f.t_s + f.duration_s
            q.arg = f.anchor if f.kind == "uwb-nlos" else _WHEEL.get(f.wheel, 1)
            q.value = {"uwb-nlos": f.bias_m, "push": f.impulse_ns,
                       "tick-jump": float(f.ticks)}.get(f.kind, 0.0)
        v.tick0 = self.start_tick
        lib.twip_sim_vehicle_init(ffi.addressof(self.veh, i), int(self.seeds[i]) & (2 ** 64 - 1))

    # -- per tick ---------------------------------------------------------------
    def sense(self, tick: int, t_run_s: float, inputs) -> None:
        """The sensors of every vehicle now into ``inputs`` (twip_inputs_t[N]);
        ``t_run_s`` NaN before release."""
        lib.twip_sim_world_sense(self.veh, self.n, tick, t_run_s, self.dt_s, inputs)

    def act(self, outputs, released: bool, t_run_s: float) -> int:
        """The firmware's torques (twip_outputs_t[N]) through the actuators and
        the plant over one tick (nothing moves while the rig holds the vehicles);
        returns how many vehicles lie past |theta| > FELL_RAD after it."""
        return lib.twip_sim_world_act(self.veh, self.n, outputs, int(released), t_run_s,
                                      self.dt_s, self.substeps, self.h_s,
                                      int(self.plant_lag == "exact"), FELL_RAD)

    # -- views and summaries ----------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """(N, 9) live view of the plant states."""
        return self.view["state"]

    def summary(self, i: int = 0) -> dict:
        """Vehicle i's world for the run summary: parameters, counters, faults."""
        v = self.view[i]
        b = self.board[i]
        V = {k: float(a[i]) for k, a in self.vals.items()}
        pushes = []
        fs = [f for f in self.faults[i].faults if f.kind in _FAULT_KIND]
        for j, f in enumerate(fs):
            q = v["fault"][j]
            if f.kind == "push" and q["fired"]:
                pushes.append({"spec": f.spec, "t_s": float(q["t_fired_s"]),
                               "dv_mps": float(q["dv_mps"]),
                               "dtheta_rate_radps": float(q["dthd_radps"]),
                               "dp_s_ns": float(q["dps_ns"])})
        real = self.profile == "realistic"
        return {
            "profile": self.profile,
            "seed": int(self.seeds[i]),
            "imu_model": "mpu6050-signal-model" if real else "exact",
            "plant": self.plants[i].as_dict(),
            "integrator": {"plant_rate_hz": self.plant_rate_hz, "plant_lag": self.plant_lag},
            "plant_model": self.plant_models[i],
            "config": {name: V[name] for name in sensor_names()},
            "board": dataclasses.asdict(b),
            "uwb": {"ranges": int(v["st_ranges"]), "dropped": int(v["st_dropped"]),
                    "fault_dropped": int(v["st_fault_dropped"]), "nlos": int(v["st_nlos"]),
                    "outliers": int(v["st_outliers"]), "fault_biased": int(v["st_fault_biased"]),
                    "shadowed": int(v["st_shadowed"]),
                    "shadow_dropped": int(v["st_shadow_dropped"])},
            "uwb_anchor_bias_m": [float(x) for x in v["bias_m"]],
            "uwb_anchor_survey_error_m": [[float(c) for c in a] for a in v["survey_m"]],
            "imu_misalign_rad": [float(x) for x in v["misalign_rad"]],
            "imu_unit": {"accel_offset_mps2": [float(x) for x in v["offset"][:3]],
                         "gyro_bias_radps": [float(x) for x in v["offset"][3:]],
                         "accel_matrix": [float(x) for x in v["matrix"][0]],
                         "gyro_matrix": [float(x) for x in v["matrix"][1]]},
            "encoder_glitches": int(v["n_glitches"]),
            "contact": self.contact_summary(i),
            "bumps": int(v["n_bumps"]),
            "actuators": {"tau_max_nm": float(v["tau_max_nm"]), "lag_s": float(v["lag_s"]),
                          "delay_ticks": int(v["delay_ticks"]),
                          "max_abs_applied_nm": float(v["max_applied_nm"]),
                          "saturated_ticks": int(v["n_saturated"])},
            "faults": self.faults[i].as_list(),
            "pushes": pushes,
            "motor": self.motor_summary(i),
        }

    def contact_summary(self, i: int = 0) -> dict:
        """Vehicle i's wheel-floor contact over the run (docs/model.md §1.7):
        slip and lift-off events and ticks, the largest slip velocity, the
        smallest normal load, the friction work."""
        v = self.view[i]
        V = {k: float(a[i]) for k, a in self.vals.items()}
        on = self.plant_models[i] == "full"
        return {"model": "mu-N stick/slip, lift-off" if on else "none (rolling, the paper's)",
                "mu": V["floor.mu"] if on else None,
                "radius_scale": [V["wheel.radius_scale_l"], V["wheel.radius_scale_r"]],
                "slip_events": int(v["n_slip_events"]),
                "slip_ticks": [int(x) for x in v["slip_ticks"]],
                "liftoff_events": int(v["n_lift_events"]),
                "liftoff_ticks": [int(x) for x in v["lift_ticks"]],
                "max_slip_mps": float(v["max_slip_mps"]),
                "min_load_n": float(v["min_load_n"]) if np.isfinite(v["min_load_n"]) else None,
                "friction_work_j": float(v["fric_work_j"])}


    def motor_summary(self, i: int = 0) -> Optional[dict]:
        """Vehicle i's gearmotors and battery over the run (None in the ideal
        torque world): peak armature current, lowest terminal voltage, peak
        |wheel speed relative to the body| against the free-run speed at the
        rated voltage, charge drawn, the driver's current-limit substeps, the
        backlash gap closures and the largest |duty| commanded."""
        v = self.view[i]
        if not int(v["motor_model"]):
            return None
        free = float(self.vals["motor.free_speed_radps"][i])
        peak_w = float(v["max_wheel_radps"])
        mc = motor_constants(self.vals, i)
        return {"peak_current_a": float(v["max_i_a"]), "min_batt_v": float(v["min_batt_v"]),
                "batt_v_end": float(v["batt_v"]), "soc_start": float(v["batt_soc0"]),
                "soc_end": float(v["batt_soc"]), "charge_used_mah": float(v["charge_used_as"]) / 3.6,
                "peak_wheel_speed_radps": peak_w, "free_speed_radps": free,
                "peak_wheel_speed_frac_free": peak_w / free,
                "current_limited_substeps": int(v["n_i_limited"]),
                "backlash_closures": int(v["n_engage"]), "max_abs_duty": float(v["max_abs_duty"]),
                "constants": {k: float(x) for k, x in mc.items()}}

    @property
    def uwb_corrupted(self) -> np.ndarray:
        """Per vehicle: ranges the world corrupted (NLOS, outliers, fault bias, body shadow)."""
        v = self.view
        return v["st_nlos"] + v["st_outliers"] + v["st_fault_biased"] + v["st_shadowed"]
