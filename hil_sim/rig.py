"""The test stand: one rig for single runs and batches (docs/model.md §5.1).

The rig does, once for every kind of run (``run_sil``, ``run_batch`` and so
``pytwip compare`` and ``pytwip sweep``):

* :func:`make_stand` — the vehicle's configuration: trajectory, controller
  and the user's parameter overrides, validated by a scratch firmware before
  anything runs; the start pose the firmware defines for the trajectory; the
  stand's surveyed position (the firmware's UWB range-offset calibration,
  ``UWB_CAL_*``) and heading (``EST_YAW0``, written last); the hold (at
  least the firmware's ``CAL_TIME_S`` + :data:`CAL_MARGIN_S` of gyro
  calibration) and the run length.
* :func:`configure` — those parameters into one firmware instance.
* :func:`board_config` / :func:`boot_imu` — the world is built to the
  firmware's configuration (ranges, CPR, mount heights, anchors, torque
  limit); when the firmware boots its IMU itself (``IMU_BOOT_REQ``), it does
  so over I2C on the MPU-6050 register model, and the world's IMU takes the
  DLPF, sample-rate divider and full-scale ranges the firmware wrote.
* :class:`Loop` — the tick loop: sensors, firmware, (link), log, actuators
  and plant, in that order, for N vehicles; the release (t = 0) and the end.
* :class:`RunLog` — what a run records per logged tick and the log columns
  made from it (the same columns for a single run and a batch).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from pytwip.firmware import TRAJ_PATH, TRAJECTORIES, Firmware, boot_imu as fw_boot_imu, ffi, lib
# a run's default length after release is the firmware's (twip_traj_run_time, docs/model.md §3.6)
from pytwip.firmware import parse_ctrl, run_duration_s
from pytwip.limits import MAX_DURATION_S, MAX_RUN_TICKS
from pytwip.metrics import LOG_COLUMNS, kanayama_errors
from pytwip.paths import PathSpec

from .mpu6050 import REG_ACCEL_CONFIG, REG_CONFIG, REG_GYRO_CONFIG, REG_SMPLRT_DIV, Mpu6050Device
from .world import (FELL_RAD, N_ANCHORS, PARAMS, BoardConfig, World, WorldError,
                    cstruct_dtype, resolve)

THETA0_RAD = 0.2
#: the reference each world's vehicle drives (REF_MODE, docs/model.md §3.7): the
#: realistic world's vehicle the feasible reference; the paper's ideal world keeps
#: the firmware's default, the paper's raw references (REF_MODE = 0; not written,
#: so its runs' parameter traffic, and with it every figure, stay as they were)
REF_MODE_BY_PROFILE = {"realistic": 1.0}
#: the controller's model of the realistic world's vehicle includes its
#: gearmotors' rotors (MDL_JM, docs/model.md §1.8): the nominal 37D 30:1's,
#: the registry's default of ``motor.jm_kgm2`` (not the vehicle's own value: the
#: firmware keeps its nominal model), when the world has them (``motor.model`` 1
#: and ``motor.rotor_in_plant`` 1). The paper's world and model have none
#: (MDL_JM = 0, the firmware's default: not written), nor has the ideal actuator.
MDL_JM_BY_PROFILE = {"realistic": 0.5 * PARAMS["motor.jm_kgm2"].default}


def world_has_rotors(profile: Optional[str], sensor: Optional[Mapping[str, float]]) -> bool:
    """Does the ``profile`` world with the ``sensor`` overrides carry the
    gearmotors' rotors in its plant (docs/model.md §1.8)? (Bad overrides: the
    profile's default; resolving them later says what is wrong.)"""
    if profile not in MDL_JM_BY_PROFILE:
        return False
    try:
        vals = resolve(profile, 1, sensor=sensor)
    except WorldError:
        vals = resolve(profile, 1)
    return bool(vals["motor.model"][0] == 1.0 and vals["motor.rotor_in_plant"][0] == 1.0)
def uwb_rate_hz(profile: Optional[str], sensor: Optional[Mapping[str, float]]) -> float:
    """The ranging rate per anchor of the ``profile`` world with the ``sensor``
    overrides (the slowest vehicle's; bad overrides: the profile's default)."""
    try:
        vals = resolve(profile, 1, sensor=sensor)
    except WorldError:
        vals = resolve(profile, 1)
    return float(np.min(vals["uwb.rate_hz"]))


#: the attitude filter's online pitch-rate bias estimate (ATT_BIAS_TAU, s;
#: docs/firmware.md, "The tilt estimate in the realistic world"): on in the
#: realistic world, whose gyro drifts, is misaligned and cross-axis sensitive; the
#: paper's ideal IMU keeps the firmware's default (off, not written)
ATT_BIAS_TAU_BY_PROFILE = {"realistic": 5.0}
#: push recovery (RCV_ENABLE, firmware/include/twip/recovery.h; docs/firmware.md,
#: "Push recovery"): on in the realistic world; the paper's controller has none
#: (the firmware's default, off, not written there)
RCV_ENABLE_BY_PROFILE = {"realistic": 1.0}
#: the worlds whose vehicles were level-calibrated (docs/model.md §5.1,
#: :func:`level_calibrate`): before its run, each vehicle stands level and still
#: while its firmware's gyro calibration with ATT_TRIM_CAL = 1 measures the
#: accelerometer's level trim; the run gets that ATT_TRIM_Y as a stored parameter.
#: The paper's ideal IMU needs no trim (not written there, so its runs stay as they were).
LEVEL_CAL_PROFILES = ("realistic",)
#: ranges per anchor the stand's UWB range-offset calibration averages before
#: TRACK (UWB_CAL_N; docs/firmware.md "UWB range calibration at the stand"): the
#: realistic world's ranges carry white noise and a time-correlated bias, which a
#: short average leaves in the offsets for the whole run; the paper's exact
#: ranges need one (the firmware's default, no minimum: not written)
UWB_CAL_N_BY_PROFILE = {"realistic": 150}
#: the hold covers UWB_CAL_N ranges at the world's ranging rate with this factor
#: to spare (dropped, shadowed or gated ranges: an unlucky anchor keeps 90 % of
#: them, docs/firmware.md), plus CAL_MARGIN_S
UWB_CAL_SPARE = 1.3
HOLD_S = 1.0
AFTER_FALL_S = 0.5
#: extra hold beyond the firmware's CAL_TIME_S (gyro calibration while still)
CAL_MARGIN_S = 0.5
#: the parts of a tick, for the bench's per-part timing (Loop(timing=...))
TIMING_PARTS = ("sensors", "firmware", "link", "logging", "plant")


class RigError(ValueError):
    """The stand could not be set up (a parameter the firmware refuses, ...)."""


def check_run_length(duration_s: float, rate_hz: float) -> None:
    """Refuse a run longer than the documented limits (``pytwip.limits``):
    ``MAX_DURATION_S`` and ``MAX_RUN_TICKS`` control ticks after release (the
    log holds about 2 kB per tick); ValueError, before anything is allocated."""
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError("duration must be positive")
    if duration_s > MAX_DURATION_S:
        raise ValueError(f"duration {duration_s:g} s is longer than the {MAX_DURATION_S:g} s "
                         f"a run may last")
    ticks = duration_s * rate_hz
    if ticks > MAX_RUN_TICKS:
        raise ValueError(f"duration {duration_s:g} s at {rate_hz:g} Hz is {ticks:.0f} control "
                         f"ticks, more than the {MAX_RUN_TICKS} a run may log "
                         f"(at most {MAX_RUN_TICKS / rate_hz:g} s at this rate)")


# ----------------------------------------------------------------- the stand
@dataclass
class Stand:
    """The configuration every vehicle of a run gets (see :func:`make_stand`)."""

    traj: object                 #: a built-in name or a PathSpec
    path: Optional[PathSpec]
    ctrl: str
    base: Dict[str, float]       #: TRAJ_TYPE, CTRL_INNER, CTRL_OUTER
    overrides: Dict[str, np.ndarray]   #: the user's parameters, one value per vehicle
    pose: tuple                  #: start pose (x, y, delta) the firmware defines
    stand: Dict[str, float]      #: the stand's surveyed position (UWB_CAL_*)
    rate_hz: float
    duration_s: float
    hold_s: float
    theta0_rad: float
    scratch: Firmware = field(repr=False)   #: vehicle 0's configuration
    default_duration: bool = False          #: duration_s is the firmware's default

    def check_vehicle(self, fw) -> None:
        """A configured vehicle (``twip_fw_t *``) fits the stand: with the
        default duration, its firmware's default run length is the stand's."""
        if self.default_duration and run_duration_s(fw) != self.duration_s:
            raise RigError("the vehicles' default run lengths differ (their trajectory "
                           "parameters differ): give duration_s")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_hold(self) -> int:
        return int(round(self.hold_s * self.rate_hz))

    @property
    def n_run(self) -> int:
        return int(math.floor(self.duration_s * self.rate_hz + 1e-9)) + 1

    def params(self, i: int = 0) -> Dict[str, float]:
        """Vehicle i's parameters in the order they are written (EST_YAW0 last:
        its write re-initialises the estimator)."""
        out = dict(self.base)
        out.update(self.stand)
        out.update({k: float(v[i]) for k, v in self.overrides.items()})
        out.pop("EST_YAW0", None)
        out["EST_YAW0"] = self.pose[2]
        return out

    def state0(self, n: int) -> np.ndarray:
        """(9, n): every vehicle on the start pose at the initial tilt, still."""
        s = np.zeros((9, n))
        s[0], s[1], s[2], s[5] = self.pose[0], self.pose[1], self.pose[2], self.theta0_rad
        return s


def make_stand(traj, ctrl: str, n: int = 1, params: Optional[Mapping[str, object]] = None,
               duration_s: Optional[float] = None, hold_s: float = HOLD_S,
               theta0_rad: float = THETA0_RAD, path: Optional[PathSpec] = None,
               profile: Optional[str] = None,
               sensor: Optional[Mapping[str, float]] = None) -> Stand:
    """The stand for n vehicles: ``params`` name -> a value or n values (the
    firmware's parameter table; validated by a scratch firmware with vehicle
    0's values, each vehicle's when written). ``profile``: the world's
    reference mode (:data:`REF_MODE_BY_PROFILE`) and bias estimate (:data:`ATT_BIAS_TAU_BY_PROFILE`) join the base parameters
    (a ``REF_MODE`` in ``params`` still wins); None or ``paper`` leave the
    firmware's (the raw references). So does the model's rotor inertia
    (:data:`MDL_JM_BY_PROFILE`) when that world, with the ``sensor`` overrides,
    has the gearmotors' rotors (:func:`world_has_rotors`)."""
    inner, outer = parse_ctrl(ctrl)
    base = {"TRAJ_TYPE": float(TRAJ_PATH if path is not None else TRAJECTORIES[traj]),
            "CTRL_INNER": float(inner), "CTRL_OUTER": float(outer)}
    if profile in REF_MODE_BY_PROFILE:
        base["REF_MODE"] = REF_MODE_BY_PROFILE[profile]
    if world_has_rotors(profile, sensor):
        base["MDL_JM"] = MDL_JM_BY_PROFILE[profile]
    if profile in ATT_BIAS_TAU_BY_PROFILE:
        base["ATT_BIAS_TAU"] = ATT_BIAS_TAU_BY_PROFILE[profile]
    if profile in RCV_ENABLE_BY_PROFILE:
        base["RCV_ENABLE"] = RCV_ENABLE_BY_PROFILE[profile]
    overrides = {}
    for name, v in (params or {}).items():
        a = np.asarray(v, dtype=float)
        a = np.full(n, float(a)) if a.ndim == 0 else a.ravel()
        if a.shape != (n,):
            raise RigError(f"parameter {name}: expected a scalar or {n} values")
        if not np.all(np.isfinite(a)):
            raise RigError(f"parameter {name}: values must be finite")
        overrides[name.upper()] = a
    scratch = Firmware(base, path=path)
    for name, a in overrides.items():
        if lib.twip_param_index(name.encode()) < 0:
            raise RigError(f"unknown firmware parameter {name!r}")
        scratch.set_param(name, float(a[0]))
    pose = scratch.start_pose()
    rate_hz = scratch.get_param("SYS_RATE_HZ")
    default = duration_s is None
    if default:                     # the firmware's default for the configured trajectory
        duration_s = scratch.run_duration_s()
    check_run_length(duration_s, rate_hz)
    cal = scratch.params().get("CAL_TIME_S")
    if "CAL_TIME_S" in overrides:
        cal = float(np.max(overrides["CAL_TIME_S"]))
    if cal is not None:                 # the firmware calibrates the gyro while held still
        hold_s = max(hold_s, cal + CAL_MARGIN_S)
    stand = {"UWB_CAL_X": pose[0], "UWB_CAL_Y": pose[1], "UWB_CAL_EN": 1.0}
    if profile in UWB_CAL_N_BY_PROFILE:  # ... and its ranges' offsets at the stand
        n_cal = float(np.max(overrides["UWB_CAL_N"])) if "UWB_CAL_N" in overrides \
            else float(UWB_CAL_N_BY_PROFILE[profile])
        if "UWB_CAL_N" not in overrides:
            stand["UWB_CAL_N"] = n_cal
        hold_s = max(hold_s, UWB_CAL_SPARE * n_cal / uwb_rate_hz(profile, sensor) + CAL_MARGIN_S)
    return Stand(traj=traj, path=path, ctrl=ctrl, base=base, overrides=overrides, pose=pose,
                 stand=stand, rate_hz=rate_hz, duration_s=float(duration_s), hold_s=hold_s,
                 theta0_rad=theta0_rad, scratch=scratch, default_duration=default)


def configure(set_param: Callable[[str, float], None], stand: Stand, i: int = 0) -> None:
    """Vehicle i's parameters into a firmware (``set_param(name, value)``)."""
    for name, value in stand.params(i).items():
        set_param(name, value)


def board_params(vals: Mapping[str, np.ndarray], i: int = 0,
                 params: Optional[Mapping[str, object]] = None) -> Dict[str, float]:
    """The firmware parameters vehicle i's board fixes, as if stored in its flash
    before it boots (written through the C API, never over the command link):
    the motor driver. A world with the ideal torque actuator (``motor.model`` 0,
    the paper profile) has a torque-controlled driver: ``MOT_DRIVE`` = 0 (the
    firmware's limits stay +-CTRL_TAU_MAX, motor.h); the gearmotor world keeps
    the firmware's default PWM H-bridge drive. A ``MOT_DRIVE`` in ``params``
    (the user's) wins."""
    if any(str(k).upper() == "MOT_DRIVE" for k in (params or {})):
        return {}
    return {} if int(vals["motor.model"][i]) else {"MOT_DRIVE": 0.0}


def board_config(get_param: Callable[[str], float]) -> BoardConfig:
    """What the world takes from a configured firmware."""
    return BoardConfig(
        rate_hz=get_param("SYS_RATE_HZ"), h_imu_m=get_param("ATT_MOUNT_H"),
        h_tag_m=get_param("EST_TAG_H"), cpr=get_param("ODO_CPR"),
        tau_max_nm=get_param("CTRL_TAU_MAX"), accel_fs_sel=int(get_param("IMU_ACC_FS")),
        gyro_fs_sel=int(get_param("IMU_GYRO_FS")), dlpf_cfg=int(get_param("IMU_DLPF")),
        smplrt_div=int(get_param("IMU_SMPLRT_DIV")),
        adc_vref_v=get_param("ADC_VREF"), batt_vdiv=get_param("BATT_VDIV"),
        anchors_m=tuple(tuple(get_param(f"UWB_A{j}_{a}") for a in "XYZ")
                        for j in range(N_ANCHORS)))


def boot_imu(fw, board: BoardConfig) -> BoardConfig:
    """The firmware's own IMU start-up over I2C on the MPU-6050 register model
    (``fw``: a Firmware or a bare ``twip_fw_t *``); returns the board with the
    DLPF, divider and ranges the firmware wrote into the part."""
    dev = Mpu6050Device()
    if isinstance(fw, Firmware):
        fw.boot_imu(dev)
    else:
        fw_boot_imu(fw, dev)
    r = dev.registers
    return replace(board, dlpf_cfg=r[REG_CONFIG] & 7, smplrt_div=r[REG_SMPLRT_DIV],
                   gyro_fs_sel=(r[REG_GYRO_CONFIG] >> 3) & 3,
                   accel_fs_sel=(r[REG_ACCEL_CONFIG] >> 3) & 3)


def level_calibrate(stand: Stand, profile: str, seeds: Sequence[int],
                    vals: Mapping[str, np.ndarray], params=None) -> Optional[np.ndarray]:
    """The level calibration each vehicle of a :data:`LEVEL_CAL_PROFILES` world had
    before its run, as a user runs it once on a built vehicle (docs/firmware.md,
    "Level calibration"): vehicle i (its seed's world, its parameters) stands
    level (theta = 0) and still on the bench while its firmware boots the IMU and
    runs the gyro calibration with ``ATT_TRIM_CAL`` = 1 and ``ATT_CAL_TILT`` = 0;
    the ``ATT_TRIM_Y`` the firmware measured (0 if its calibration failed) joins the
    stand's per-vehicle parameters, as if stored in its flash. Returns the trims,
    or None (another profile, or the user gave ``ATT_TRIM_Y`` / ``ATT_TRIM_CAL``:
    the user's wins). Each vehicle's trim depends on its own seed and values only,
    so a batch's vehicle k gets the single run's trim for seed k."""
    if profile not in LEVEL_CAL_PROFILES or {"ATT_TRIM_Y", "ATT_TRIM_CAL"} & set(stand.overrides):
        return None
    n = len(seeds)
    fws = ffi.new("twip_fw_t[]", n)
    cfg = ffi.new("twip_cfg_t *")
    lib.twip_cfg_defaults(cfg)
    val = ffi.new("float *")
    boards = []
    cal_s = 0.0
    for i in range(n):
        fw = fws + i
        if lib.twip_init(fw, cfg) != lib.TWIP_OK:
            raise RigError("twip_init failed")

        def read(name, fw=fw):
            lib.twip_param_read(fw, lib.twip_param_index(name.encode()), val)
            return float(val[0])

        names = dict(board_params(vals, i, params))
        names.update(stand.params(i))
        if stand.path is not None:
            names.pop("TRAJ_TYPE", None)     # the bench needs no path
        names.update({"ATT_TRIM_CAL": 1.0, "ATT_CAL_TILT": 0.0})
        for name, value in names.items():
            st = lib.twip_param_write(fw, lib.twip_param_index(name.encode()), float(value))
            if st != lib.TWIP_OK:
                raise RigError(f"level calibration, vehicle {i}: firmware refused {name}={value:g}")
        board = board_config(read)
        if needs_boot(read):
            board = boot_imu(fw, board)
        boards.append(board)
        cal_s = max(cal_s, read("CAL_TIME_S"))
    state0 = np.zeros((9, n))
    state0[0], state0[1], state0[2] = stand.pose[0], stand.pose[1], stand.pose[2]
    world = World(profile, list(seeds), vals, boards, state0)
    inputs = ffi.new("twip_inputs_t[]", n)
    outputs = ffi.new("twip_outputs_t[]", n)
    nan = math.nan
    n_cal = int(math.ceil(cal_s * stand.rate_hz))
    running = lib.TWIP_CAL_RUNNING
    for k in range(int(math.ceil((cal_s + CAL_MARGIN_S) * stand.rate_hz))):
        world.sense(k, nan, inputs)
        lib.twip_step_batch(fws, inputs, outputs, n)
        world.act(outputs, False, nan)
        # every window is done after its CAL_TIME_S of still ticks (a restarted one later)
        if k >= n_cal and not any(fws[i].cal.state == running for i in range(n)):
            break
    trims = np.array([0.0] * n)
    for i in range(n):
        lib.twip_param_read(fws + i, lib.twip_param_index(b"ATT_TRIM_Y"), val)
        trims[i] = float(val[0])
    stand.overrides["ATT_TRIM_Y"] = trims
    return trims


def needs_boot(get_param: Callable[[str], float]) -> bool:
    try:
        return bool(get_param("IMU_BOOT_REQ"))
    except Exception:                   # a firmware without the parameter
        return False


# ----------------------------------------------------------------- the log
OUT_DTYPE = cstruct_dtype("twip_outputs_t")
#: the plant-state columns of a log, in the state's order (delta_rad wrapped)
STATE_COLUMNS = ("x_m", "y_m", "delta_rad", "v_mps", "w_radps", "theta_rad", "theta_rate_radps")
#: the world's columns beside pytwip.metrics.LOG_COLUMNS: the torques the motors
#: applied (end of the tick), the UWB ranges delivered this tick (bit mask), those
#: carrying an NLOS / outlier / fault error, the firmware's cumulative UWB
#: counters (ranges accepted / rejected by the uwb module, ranges accepted /
#: gated by the estimator, bit i of fw_gated_mask: anchor i gated since the
#: previous sample) and the active faults (bit i: fault i of the summary)
WORLD_COLUMNS = ("tau_l_applied_nm", "tau_r_applied_nm", "uwb_new_mask", "uwb_corrupt_mask",
                 "fw_uwb_accepted", "fw_uwb_rejected",
                 "fw_range_accepted", "fw_range_gated", "fw_gated_mask", "fault_mask",
                 # wheel-floor contact (docs/model.md §1.7) and traction control
                 "slip_l_mps", "slip_r_mps", "load_l_n", "load_r_n", "contact",
                 "fw_tc_events", "fw_tc_gain_l", "fw_tc_gain_r", "fw_tc_slip_l_mps",
                 "fw_tc_slip_r_mps",
                 "duty_l", "duty_r", "i_l_a", "i_r_a", "vbatt_v",
                 # the firmware's flag word (twip_outputs_t.flags, TWIP_FLAG_*): what it
                 # reported, for the summary's fault reactions and fell_while_armed
                 "fw_flags")
#: ... of which the gearmotor world's (hil_sim/csrc/twip_motor.c): the firmware's
#: H-bridge duties (twip_outputs_t.duty_*), the armature currents and the battery's
#: terminal voltage at the tick's last plant substep (NaN in the ideal-torque world)
MOTOR_COLUMNS = ("duty_l", "duty_r", "i_l_a", "i_r_a", "vbatt_v")


#: every column a run can log (pytwip.metrics.LOG_COLUMNS + WORLD_COLUMNS)
ALL_COLUMNS = LOG_COLUMNS + WORLD_COLUMNS
#: a batch's default columns: what its per-vehicle metrics need
BATCH_COLUMNS = ("t_s", "x_m", "y_m", "delta_rad", "theta_rad", "ref_x_m", "ref_y_m",
                 "ref_delta_rad", "est_x_m", "est_y_m", "est_theta_rad", "tau_l_nm", "tau_r_nm")
#: the raw values the world's C logger writes per vehicle and tick (twip_sim.h,
#: TWIP_SIM_LOG_*, in this order)
RAW_FIELDS = ("x_m", "y_m", "delta_raw_rad", "v_mps", "w_radps", "theta_rad",
              "theta_rate_radps", "phi_l_rad", "phi_r_rad", "delta_rad", "tau_l_applied_nm",
              "tau_r_applied_nm", "uwb_new_mask", "uwb_corrupt_mask", "est_x_m", "est_y_m",
              "est_delta_rad", "est_v_mps", "est_w_radps", "est_theta_rad",
              "est_theta_rate_radps", "ref_x_m", "ref_y_m", "ref_delta_rad", "ref_v_mps",
              "ref_w_radps", "s1", "s2", "v_d_mps", "w_d_radps", "tau_l_nm", "tau_r_nm", "mode",
              "flags", "fw_uwb_accepted", "fw_uwb_rejected", "fw_range_accepted",
              "fw_range_gated", "gated0", "gated1", "gated2", "gated3",
              # wheel-floor contact (docs/model.md §1.7)
              "slip_l_mps", "slip_r_mps", "load_l_n", "load_r_n", "contact",
              # the firmware's traction control (firmware/include/twip/traction.h)
              "fw_tc_events", "fw_tc_gain_l", "fw_tc_gain_r", "fw_tc_slip_l_mps",
              "fw_tc_slip_r_mps",
              # the gearmotor world (hil_sim/csrc/twip_motor.c)
              "duty_l", "duty_r", "i_l_a", "i_r_a", "vbatt_v")
if len(RAW_FIELDS) != lib.TWIP_SIM_LOG_NFIELDS or any(
        getattr(lib, "TWIP_SIM_LOG_" + f.upper()) != i for i, f in enumerate(RAW_FIELDS)):
    raise RuntimeError("hil_sim.rig.RAW_FIELDS and twip_sim.h's TWIP_SIM_LOG_* disagree")
#: the raw values each derived column is made of
_NEEDS = {"e_x_m": ("x_m", "y_m", "delta_rad", "ref_x_m", "ref_y_m", "ref_delta_rad"),
          "tau_v_nm": ("tau_l_nm", "tau_r_nm"),
          "fw_gated_mask": ("gated0", "gated1", "gated2", "gated3"),
          "fw_flags": ("flags",)}
_NEEDS["e_y_m"] = _NEEDS["e_delta_rad"] = _NEEDS["e_x_m"]
_NEEDS["tau_w_nm"] = _NEEDS["tau_v_nm"]


class RunLog:
    """Per logged tick, the raw values of the kept ``columns`` (default all:
    :data:`ALL_COLUMNS`) for every vehicle, written by the world's C logger
    (``twip_sim_log_rows``: the plant state at the tick's start, the torques
    applied over it, the firmware's log record ``twip_get_log`` and outputs)
    into one buffer per run (``capacity`` samples, doubled when a run is longer);
    :meth:`columns` makes the log (arrays (N, samples)) from it."""

    CHUNK_ELEMS = 1 << 16              #: the first buffer's samples x vehicles without a capacity

    def __init__(self, world: World, fws, outputs, n: int, log_every: int = 1,
                 columns: Optional[Sequence[str]] = None,
                 capacity: Optional[int] = None) -> None:
        self.world, self.fws, self.outputs, self.n = world, fws, outputs, n
        self.every = log_every
        keep = tuple(ALL_COLUMNS if columns is None else columns)
        unknown = [c for c in keep if c not in ALL_COLUMNS]
        if unknown:
            raise ValueError(f"unknown log column(s) {unknown}; choose from {list(ALL_COLUMNS)}")
        self.keep = keep
        raw = set(c for c in keep if c in RAW_FIELDS)
        for c in keep:
            raw.update(_NEEDS.get(c, ()))
        self.raw = tuple(f for f in RAW_FIELDS if f in raw)
        self._fields = np.array([RAW_FIELDS.index(f) for f in self.raw], dtype=np.int32)
        self._fields_p = ffi.cast("int32_t *", ffi.from_buffer(self._fields))
        self.nf = len(self.raw)
        self._ticks: List[int] = []
        self.released = False
        self._j = 0
        self._alloc(max(1, int(capacity or self.CHUNK_ELEMS // n)))

    def _alloc(self, cap: int) -> None:
        """A buffer for ``cap`` samples per field and vehicle (the samples so far kept)."""
        buf = np.empty((cap, self.nf, self.n))           # per sample, field, vehicle
        if self._j:
            buf[:self._j] = self._buf[:self._j]
        self._buf, self.cap = buf, cap
        self._buf_p = ffi.cast("double *", ffi.from_buffer(buf))

    def record(self, k: int) -> None:
        """Tick k, after the world's act: the state at the tick's start, the
        torques applied over it, the firmware's values of this tick."""
        if k % self.every:
            return
        j = self._j
        if j == self.cap:                    # a longer run than expected: twice the room
            self._alloc(2 * self.cap)
        lib.twip_sim_log_rows(self.world.veh, self.fws, self.outputs, self.n, self.released,
                              self._fields_p, self.nf, self._buf_p, j)
        self._ticks.append(k)
        self._j = j + 1

    def columns(self, k_zero: int, dt: float) -> Dict[str, np.ndarray]:
        """The kept log columns, float64 (N, samples): t_s = (tick - k_zero) dt."""
        buf = self._buf[:self._j]                          # (samples, nf, n)
        n = self.n
        ticks = np.asarray(self._ticks, dtype=np.int64)
        t = (ticks - k_zero) * dt
        raw = {f: _transpose(buf[:, i, :]) for i, f in enumerate(self.raw)}
        L: Dict[str, np.ndarray] = dict(raw)
        L["t_s"] = np.broadcast_to(t, (n, t.size)).copy()
        run = np.broadcast_to(t >= 0, (n, t.size))
        if "e_x_m" in self.keep or "e_y_m" in self.keep or "e_delta_rad" in self.keep:
            ex, ey, ed = kanayama_errors(L["x_m"], L["y_m"], L["delta_rad"], L["ref_x_m"],
                                         L["ref_y_m"], L["ref_delta_rad"])
            for name, e in (("e_x_m", ex), ("e_y_m", ey), ("e_delta_rad", ed)):
                L[name] = np.where(run, e, np.nan)
        if "tau_v_nm" in self.keep or "tau_w_nm" in self.keep:
            L["tau_v_nm"] = L["tau_l_nm"] + L["tau_r_nm"]
            L["tau_w_nm"] = L["tau_r_nm"] - L["tau_l_nm"]
        if "fw_gated_mask" in self.keep:
            g = np.stack([raw[f"gated{j}"] for j in range(4)], axis=-1).astype(np.int64)
            prev = np.concatenate([np.zeros_like(g[:, :1]), g[:, :-1]], axis=1)
            bits = (g != prev).astype(np.int64) << np.arange(g.shape[-1])
            L["fw_gated_mask"] = bits.sum(axis=-1).astype(np.float64)
        if "fw_flags" in self.keep:
            L["fw_flags"] = raw["flags"]
        if "fault_mask" in self.keep:
            fm = np.zeros((n, t.size))
            for i in range(n):
                for b, f in enumerate(self.world.faults[i].faults):
                    act = (t >= f.t_s) & ((t < f.t_s + f.duration_s)
                                          | ((f.duration_s == 0.0) & (t < f.t_s + dt)))
                    fm[i] += np.where(act, float(1 << b), 0.0)
            L["fault_mask"] = fm
        return {name: L[name] for name in self.keep}


def _transpose(a: np.ndarray, block: int = 1024) -> np.ndarray:
    """``a.T`` as a C-contiguous copy, by blocks of samples (a plain copy of a
    large transposed view reads it with a stride of a whole row per element)."""
    out = np.empty((a.shape[1], a.shape[0]), dtype=a.dtype)
    for j in range(0, a.shape[0], block):
        out[:, j:j + block] = a[j:j + block].T
    return out


# ----------------------------------------------------------------- the loop
class Loop:
    """The tick loop for N vehicles (``fws``: ``twip_fw_t *`` to N contiguous
    instances, ``inputs`` / ``outputs`` their arrays). Per tick k:

    1. ``link.rx(k, t_boot)`` (a command link: bytes into the firmware);
    2. the world's sensors at t_k (:meth:`World.sense`);
    3. the firmware's ``twip_step`` for every vehicle (``step`` overrides it
       for a Firmware subclass that wraps its step);
    4. ``link.tx(k, t_boot, outputs)`` -> True on the tick the vehicle is
       released (a link run); without a link, the rig arms every vehicle and
       sets TRACK at tick ``n_hold`` (before its sensors);
    5. the actuators and the plant (:meth:`World.act`); 6. the log record
       (the state at the tick's start, the torques applied over the tick).

    ``timing``: a dict that gets the CPU seconds (``time.process_time``) per
    part (TIMING_PARTS): the parts are wrapped with timers before the loop
    starts; the loop itself has no timing code.
    """

    def __init__(self, world: World, fws, inputs, outputs, n: int, log: RunLog,
                 step: Optional[Callable] = None, link=None, timing: Optional[dict] = None,
                 realtime: bool = False) -> None:
        self.world, self.fws, self.inputs, self.outputs, self.n = world, fws, inputs, outputs, n
        self.log, self.link, self.realtime = log, link, realtime
        self.step = step or (lambda: lib.twip_step_batch(fws, inputs, outputs, n))
        self.sense, self.act, self.record = world.sense, world.act, log.record
        self.link_rx = link.rx if link is not None else None
        self.link_tx = link.tx if link is not None else None
        if timing is not None:
            self._time(timing)
        self.k_rel: Optional[int] = None
        self.k_end = 0
        self.ended_by = "duration"
        self.arm_failed = np.zeros(n, dtype=bool)
        self.fell_at = np.full(n, -1, dtype=np.int64)

    def _time(self, timing: dict) -> None:
        clock = time.process_time

        def timed(part, fn):
            def w(*a):
                t0 = clock()
                r = fn(*a)
                timing[part] += clock() - t0
                return r
            return w
        for part in TIMING_PARTS:
            timing.setdefault(part, 0.0)
        self.sense, self.act = timed("sensors", self.sense), timed("plant", self.act)
        self.step, self.record = timed("firmware", self.step), timed("logging", self.record)
        if self.link_rx is not None:
            self.link_rx, self.link_tx = timed("link", self.link_rx), timed("link", self.link_tx)

    def release_all(self) -> None:
        """The rig's release without a link: arm and TRACK through the C API."""
        track = lib.TWIP_MODE_TRACK
        for i in range(self.n):
            fw = self.fws + i
            if lib.twip_arm(fw, True) != lib.TWIP_OK or lib.twip_set_mode(fw, track) != lib.TWIP_OK:
                self.arm_failed[i] = True

    def run(self, n_hold: Optional[int], n_run: int, stop_after_fall: bool,
            check: Optional[Callable] = None) -> None:
        """Until n_run ticks after the release (``n_hold``: the release tick
        without a link); ``stop_after_fall``: end AFTER_FALL_S after the first
        vehicle falls (single runs). ``check(k, released)`` -> an end reason
        or None, at the end of every tick (a link run's timeouts)."""
        world, dt = self.world, self.world.dt_s
        sense, step, act, record = self.sense, self.step, self.act, self.record
        rx, tx = self.link_rx, self.link_tx
        nan = math.nan
        after_fall = AFTER_FALL_S * world.rate_hz
        theta = world.view["state"][:, 5]
        k_rel = first_fall = None
        wall0 = time.perf_counter()
        k = 0
        while True:
            t_boot = k * dt
            if self.realtime:
                ahead = t_boot - (time.perf_counter() - wall0)
                if ahead > 0.0005:
                    time.sleep(ahead)
            if rx is None and k == n_hold:
                self.release_all()
                k_rel = k
                self.log.released = True
            t_run = (k - k_rel) * dt if k_rel is not None else nan
            if rx is not None:
                rx(k, t_boot, t_run)
            sense(k, t_run, self.inputs)
            step()
            if tx is not None and tx(k, t_boot, t_run) and k_rel is None:
                k_rel = k
                self.log.released = True
            fallen = act(self.outputs, k_rel is not None, t_run)
            record(k)
            if k_rel is not None:
                if fallen:                   # the world counts them; which ones, only then
                    fell = (np.abs(theta) > FELL_RAD) & (self.fell_at < 0)
                    if fell.any():
                        self.fell_at[fell] = k
                        if first_fall is None:
                            first_fall = k
                if stop_after_fall and first_fall is not None and k - first_fall > after_fall:
                    self.k_end, self.ended_by = k + 1, "fell"
                    break
                if k - k_rel + 1 >= n_run:
                    self.k_end = k + 1
                    break
            if check is not None:
                why = check(k, k_rel is not None)
                if why:
                    self.k_end, self.ended_by = k + 1, why
                    break
            k += 1
        self.k_rel = k_rel
        self.wall_s = time.perf_counter() - wall0
