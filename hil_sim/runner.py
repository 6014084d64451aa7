"""The lockstep SIL runner: the simulation owns time.

Per control tick k (period dt = 1/SYS_RATE_HZ):
  1. the bytes the mocked command link delivered to the vehicle by t_k go into
     the firmware's UART RX queue (``fw.link_rx``);
  2. the sensor models sample the plant's state at t_k in the raw formats the
     board delivers (MPU-6050 burst, 16-bit encoder counters, UWB ranges with
     "new" flags) — the accelerometer sees the accelerations produced by the
     torque held since the previous tick;
  3. the firmware's twip_step() runs on those inputs (parsing at most its RX
     budget of link bytes) and returns wheel torques;
  4. what the firmware queued for transmission (``fw.link_tx``) goes into the
     link at t_k, and the ground station polls its end of the link;
  5. the actuators apply the torques and the plant integrates [t_k, t_k + dt)
     with RK4 at the plant rate (substeps per tick), torques held.

Start-up: the rig holds the vehicle still (zero accelerations) on the
trajectory's start pose at the paper's initial tilt (theta0 = 0.2 rad) while
the firmware boots in IDLE and a ground station configures it over the link
(the scripted one: TRAJ_TYPE, CTRL_INNER, CTRL_OUTER, any overrides,
EST_YAW0; then ``hold_s`` of settling, ARM, DO_SET_MODE TRACK). The first tick
the firmware reports itself armed in TRACK (an external client: BALANCE or
TRACK) releases the vehicle; that tick is t = 0 of every metric and of the
trajectory clock. ``link="none"`` keeps the direct-API path: the rig arms the
firmware and sets TRACK itself after ``hold_s``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from pytwip.firmware import MODES, TRAJ_PATH, Firmware, TRAJECTORIES, ffi as fw_ffi, lib, parse_ctrl
# a run's default length after release: the firmware's (twip_traj_run_time, docs/model.md §3.6)
from pytwip.firmware import default_duration_s
from pytwip.limits import MAX_DURATION_S, MAX_RUN_TICKS
from pytwip.metrics import LOG_COLUMNS, kanayama_errors, summarize
from pytwip.paths import PathSpec, resolve_traj

from .btlink import make_link
from .faults import FaultSchedule
from .gcs import GroundStation, default_script, load_dialect
from .plant import Accelerations, Plant, PlantCore, PlantParams, core_available
from .sensors import body_angular_velocity, specific_force_body
from .world import make_world

THETA0_RAD = 0.2
PLANT_RATE_HZ = 1000.0
HOLD_S = 1.0
FELL_RAD = math.pi / 2
AFTER_FALL_S = 0.5
#: extra hold beyond the firmware's CAL_TIME_S (gyro calibration while still)
CAL_MARGIN_S = 0.5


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


@dataclasses.dataclass
class SilResult:
    log: Dict[str, np.ndarray]
    summary: dict
    params: Dict[str, float]
    anchors_m: list
    gcs: object = None      # the ground-station client (link runs)
    link: object = None     # the link mock (link runs)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


LINK_KINDS = ("spp", "ble", "ideal", "none")
#: sim seconds the scripted ground station has to get the vehicle into TRACK
RELEASE_TIMEOUT_S = 20.0


class SilError(RuntimeError):
    """The run could not start: e.g. the ground station never got the vehicle to TRACK."""


def make_command_link(kind: str, seed: int = 0, options: Optional[dict] = None):
    """The mocked command link (``hil_sim.btlink``): ``spp``, ``ble`` or ``ideal``;
    ``options``: ``preset=`` and config overrides (SppConfig / BleConfig fields)."""
    if kind not in ("spp", "ble", "ideal"):
        raise ValueError(f"unknown link {kind!r}; choose from {list(LINK_KINDS)}")
    return make_link(kind, seed=seed, **(options or {}))


#: columns the world adds to pytwip.metrics.LOG_COLUMNS: the torques the motors
#: applied (end of the tick), the UWB ranges delivered this tick (bit mask),
#: those carrying an NLOS / outlier / fault error, the firmware's cumulative
#: UWB counters (ranges accepted / rejected by the uwb module, fixes accepted /
#: gated by the estimator) and the active faults (bit i: fault i of the summary)
#: When the estimator counts ranges per anchor (the EKF: n_range_accepted /
#: n_range_gated, anchor[i].n_gated), ``fw_range_accepted`` / ``fw_range_gated``
#: are its totals and ``fw_gated_mask`` has bit i set on a tick anchor i's range
#: was gated; columns the firmware cannot fill stay NaN.
WORLD_COLUMNS = ("tau_l_applied_nm", "tau_r_applied_nm", "uwb_new_mask", "uwb_corrupt_mask",
                 "fw_uwb_accepted", "fw_uwb_rejected",
                 "fw_range_accepted", "fw_range_gated", "fw_gated_mask", "fault_mask")


class _Log:
    """Column arrays that grow (the hold before release has no fixed length)."""

    def __init__(self, n: int):
        self.n = max(16, n)
        self.cols = {k: np.full(self.n, np.nan) for k in LOG_COLUMNS + WORLD_COLUMNS}

    def ensure(self, k: int) -> Dict[str, np.ndarray]:
        if k >= self.n:
            grow = self.n
            for name, col in self.cols.items():
                self.cols[name] = np.concatenate([col, np.full(grow, np.nan)])
            self.n += grow
        return self.cols


class _StructLog:
    """Per-tick copies of C structs (``ffi.memmove`` into preallocated numpy
    byte rows: one copy per struct and tick, no per-field Python work);
    ``field(name, k_end)`` -> float64 column of a float/int field."""

    _NP = {"float": np.float32, "double": np.float64, "uint8_t": np.uint8, "uint16_t": np.uint16,
           "uint32_t": np.uint32, "int32_t": np.int32, "_Bool": np.uint8}

    def __init__(self, ffi, src, n: int):
        self.ffi = ffi
        self.ctype = ffi.typeof(src).item
        self.src = src
        self.size = ffi.sizeof(self.ctype)
        self.n = max(16, n)
        self.rows = np.zeros((self.n, self.size), np.uint8)
        self._point()

    def _point(self) -> None:
        """``dst``: the rows as bytes; ``typed``: as an array of the struct
        (``typed + k`` is row k, for a C getter that fills it)."""
        buf = self.ffi.from_buffer(self.rows)
        self.dst = self.ffi.cast("uint8_t *", buf)
        self.typed = self.ffi.cast(self.ffi.getctype(self.ctype, "*"), buf)

    def ensure(self, k: int) -> None:
        if k >= self.n:
            self.rows = np.concatenate([self.rows, np.zeros_like(self.rows)])
            self.n = len(self.rows)
            self._point()

    def field(self, *path, k_end: int = None) -> np.ndarray:
        """A scalar field (``field("x_m", k_end=n)``; nested:
        ``field("anchor", 2, "n_gated", k_end=n)``) as float64 per tick."""
        if k_end is None:                # field(name, k_end) positional form
            *path, k_end = path
        t = self.ctype
        for p in path:
            t = t.item if isinstance(p, int) else dict(t.fields)[p].type
        off = self.ffi.offsetof(self.ctype, *path)
        dt = np.dtype(self._NP[t.cname])
        raw = np.ascontiguousarray(self.rows[:k_end, off:off + dt.itemsize])
        return raw.view(dt)[:, 0].astype(np.float64)


_ZERO2 = (0.0, 0.0)
#: per-component tick timing (``tick_timing()``): None = off
_TICK_TIMING: Optional[Dict[str, int]] = None
TIMING_PARTS = ("firmware", "plant", "sensors", "link", "logging")


class tick_timing:
    """``with tick_timing() as t: run_sil(...)``: ``t`` gets the wall
    nanoseconds the tick loop spent per component (``TIMING_PARTS``: firmware =
    inputs + ``twip_step``; plant = actuators + plant integration; sensors =
    ``world.sample`` + the IMU device model; link = the link mock both ways +
    the ground station; logging = the per-tick records), from
    ``time.perf_counter_ns`` accumulators that exist only in this mode."""

    def __enter__(self) -> Dict[str, int]:
        global _TICK_TIMING
        self.t = {k: 0 for k in TIMING_PARTS}
        _TICK_TIMING = self.t
        return self.t

    def __exit__(self, *exc) -> None:
        global _TICK_TIMING
        _TICK_TIMING = None


def _config_dict(cfg):
    if cfg is None:
        return None
    if dataclasses.is_dataclass(cfg):
        return dataclasses.asdict(cfg)
    return dict(cfg) if isinstance(cfg, dict) else str(cfg)


def run_sil(traj: str = "hexagon", ctrl: str = "2S-B", duration_s: Optional[float] = None,
            seed: int = 0, profile: str = "paper", params: Optional[Dict[str, float]] = None,
            hold_s: float = HOLD_S, plant_rate_hz: float = PLANT_RATE_HZ,
            theta0_rad: float = THETA0_RAD, plant_params: Optional[PlantParams] = None,
            link: str = "spp", link_options: Optional[dict] = None,
            ground: Optional[Callable] = None, release_modes: Optional[Sequence[str]] = None,
            release_timeout_s: Optional[float] = None, wait_wall_s: Optional[float] = None,
            realtime: bool = False, gcs_rate_hz: Optional[float] = None,
            firmware_factory: Optional[Callable] = None,
            faults: Sequence = (), plant_overrides: Optional[Dict[str, float]] = None,
            sensor_overrides: Optional[Dict[str, float]] = None,
            signing_key: Optional[bytes] = None, intruder: Optional[Callable] = None) -> SilResult:
    """Run one closed-loop simulation; returns the log and the summary.

    ``link="none"``: the rig arms the firmware and switches it to TRACK through
    the C API after ``hold_s`` (the pre-link path, kept for comparison).
    Otherwise the firmware boots with its defaults in IDLE and is commanded
    over MAVLink through the mocked link (``spp``, ``ble`` or ``ideal``;
    ``link_options`` override the mock's defaults). ``ground``: a factory
    ``ground(endpoint) -> client`` (client: ``poll(t_s)``, ``stats()``,
    optional ``closed``/``failed``/``failures``); default the scripted
    :class:`hil_sim.gcs.GroundStation` (configure, settle ``hold_s``, arm,
    TRACK). An external client finds the vehicle booted with the rig's
    parameters (``traj``/``ctrl``/``params``/start heading) already stored. The rig holds the vehicle until the firmware reports itself armed
    in one of ``release_modes`` (default TRACK for the scripted station,
    BALANCE or TRACK for an external client); that tick is t = 0. The scripted
    station must get there within ``release_timeout_s`` sim seconds
    (:class:`SilError` otherwise); an external client within ``wait_wall_s``
    wall-clock seconds (else the run ends unreleased). ``realtime`` paces the
    simulation to wall-clock time.

    ``profile``: the world (``hil_sim.world``: ``paper`` exact sensors and
    actuators, ``realistic`` noisy ones with motor lag and a tick of delay);
    ``faults``: ``--fault`` specs (``hil_sim.faults``; times on the run clock,
    t = 0 at release); ``plant_overrides`` (e.g. ``{"m": 2.4}``) change the
    simulated vehicle only (the firmware keeps its nominal model);
    ``sensor_overrides`` (e.g. ``{"uwb.sigma_m": 0.2}``) the world's sensors
    and actuators. Every run is reproducible from ``seed``.

    ``signing_key`` (32 bytes, docs/security.md): the firmware is provisioned
    with it over the wired path (``twip_link_set_key``) before it boots, and
    the scripted ground station signs with it; an external client must sign
    with it too. ``intruder``: a factory ``intruder(endpoint, sniffed) ->
    obj`` with ``poll(t_s)``, polled with the ground station: a second
    transmitter on the ground side of the same link (``endpoint.write(data,
    t_s)``); ``sniffed`` is the list of byte chunks the ground station sent so
    far (what an eavesdropper in radio range captures, for replays).
    """
    traj_label, traj = resolve_traj(traj)     # a built-in name, a .csv file or a PathSpec
    path = traj if isinstance(traj, PathSpec) else None
    if link not in LINK_KINDS:
        raise ValueError(f"unknown link {link!r}; choose from {list(LINK_KINDS)}")
    inner, outer = parse_ctrl(ctrl)
    if duration_s is None:
        duration_s = default_duration_s(traj, params)
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError("duration must be positive")
    use_link = link != "none"
    if not use_link and ground is not None:
        raise ValueError("an external ground station needs a link (link='none' has none)")
    overrides = {name.upper(): float(v) for name, v in (params or {}).items()}
    base = {"TRAJ_TYPE": TRAJ_PATH if path is not None else TRAJECTORIES[traj],
            "CTRL_INNER": inner, "CTRL_OUTER": outer}
    # the rig is built to the configuration the vehicle will have: a scratch
    # firmware validates the overrides (clear error before anything runs)
    rig = Firmware(base, path=path)
    for name, value in overrides.items():
        rig.set_param(name, value)
    x0, y0, d0 = rig.start_pose()
    rig.set_param("EST_YAW0", d0)      # the stand places the vehicle at a known heading
    # ... at a surveyed position, where the firmware measures the UWB anchors'
    # range offsets while it is held (UWB_CAL_*, docs/firmware.md)
    stand = {"UWB_CAL_X": x0, "UWB_CAL_Y": y0, "UWB_CAL_EN": 1.0}
    rate_hz = rig.get_param("SYS_RATE_HZ")
    check_run_length(duration_s, rate_hz)
    dt = 1.0 / rate_hz
    substeps = max(1, round(plant_rate_hz / rate_hz))
    anchors = [[rig.get_param(f"UWB_A{i}_{a}") for a in "XYZ"] for i in range(4)]
    # the world is built to the firmware's configuration (same ranges, CPR, mount,
    # anchors, torque limit); the plant may differ from the firmware's model
    world = make_world(profile, seed=seed, plant_overrides=plant_overrides,
                       sensor_overrides=sensor_overrides,
                       faults=FaultSchedule.from_specs(faults, len(anchors)),
                       plant_params=plant_params, tick_hz=rate_hz,
                       h_imu_m=rig.get_param("ATT_MOUNT_H"),
                       accel_fs_sel=int(rig.get_param("IMU_ACC_FS")),
                       gyro_fs_sel=int(rig.get_param("IMU_GYRO_FS")),
                       cpr=int(rig.get_param("ODO_CPR")), anchors_m=anchors,
                       h_tag_m=rig.get_param("EST_TAG_H"),
                       tau_max_nm=rig.get_param("CTRL_TAU_MAX"),
                       paper_device=bool(rig.params().get("IMU_BOOT_REQ", 0.0)))
    pp = world.plant_params
    rig_params = rig.params()
    if "CAL_TIME_S" in rig_params:      # the firmware calibrates the gyro while held still
        hold_s = max(hold_s, rig_params["CAL_TIME_S"] + CAL_MARGIN_S)

    make_fw = firmware_factory or Firmware
    cmd_link = client = intr = None
    if use_link:
        fw = make_fw()                  # boots with its defaults, configured over the link
        if not hasattr(fw, "link_rx"):
            raise SilError("this firmware build has no command link; run with link='none'")
        if path is not None:            # the user's path, as if stored in the vehicle's flash
            _load_path(fw, path)
        cmd_link = make_command_link(link, seed, link_options)
        if signing_key is not None:
            fw.set_signing_key(bytes(signing_key))     # the wired/USB provisioning path
        ground_ep = cmd_link.ground
        if intruder is not None:
            ground_ep = _Sniffed(cmd_link.ground)
        if ground is None:
            script_params = dict(base)
            script_params.update(stand)
            script_params.update(overrides)
            script_params.pop("EST_YAW0", None)
            script_params["EST_YAW0"] = d0    # last: its write re-initialises the estimator
            dialect = load_dialect()
            client = GroundStation(ground_ep, dialect=dialect, script=default_script(
                dialect, script_params, mode="TRACK", settle_s=hold_s), signing_key=signing_key)
            release = tuple(release_modes or ("TRACK",))
            if release_timeout_s is None:
                release_timeout_s = RELEASE_TIMEOUT_S
        else:
            # an external ground station finds the vehicle configured for the rig
            # (--traj/--ctrl/--set and the stand's heading, as if stored in its
            # flash); it may change anything over the link before arming
            for name, value in {**base, **stand, **overrides, "EST_YAW0": d0}.items():
                fw.set_param(name, value)
            client = ground(ground_ep)
            release = tuple(release_modes or ("BALANCE", "TRACK"))
        release_codes = {MODES[m.upper()] for m in release}
        intr = intruder(cmd_link.ground, ground_ep.sent) if intruder is not None else None
    else:
        if path is None:
            fw = make_fw(dict(base))
        else:                           # the path first: TRAJ_TYPE = 3 needs it loaded
            fw = make_fw()
            _load_path(fw, path)
            for name, value in base.items():
                fw.set_param(name, value)
        for name, value in {**stand, **overrides}.items():
            fw.set_param(name, value)
        fw.set_param("EST_YAW0", d0)
        release_codes = set()

    if world.imu_device is not None:
        if hasattr(fw, "boot_imu"):
            fw.boot_imu(world.imu_device)      # the firmware's own start-up over I2C
        else:                                  # this firmware has no I2C start-up: the rig's
            world.configure_device(int(rig.get_param("IMU_ACC_FS")),
                                   int(rig.get_param("IMU_GYRO_FS")))
    actuators = world.actuators
    per_substep = world.imu_device is not None or actuators.lag_s > 0.0
    plant = Plant(pp, {"x": x0, "y": y0, "delta": d0, "theta": theta0_rad},
                  substeps=1 if per_substep else substeps)
    h_sub = dt / substeps
    # the compiled core (hil_sim/csrc/simcore.c: the same arithmetic, bit for bit)
    # advances plant + actuators + the IMU's inputs per tick. An imu-stuck fault
    # keeps this path (a fault that has not started must change nothing): the
    # device's stuck flag is set per substep (imu_update_block below), and a tick in
    # which the flag changes feeds the device its substeps one at a time.
    imu_dev = world.imu_device
    core = None
    if core_available() and substeps <= PlantCore.MAX_SUB:
        core = PlantCore(plant, actuators if per_substep else None,
                         h_imu_m=world.imu_paper.h_imu_m)
    dev_block = (core is not None and imu_dev is not None and hasattr(imu_dev, "update_block"))
    faults = world.faults
    has_stuck = any(f.kind == "imu-stuck" for f in faults.faults)

    def imu_update_block(t_base_s, x, t_run_s):
        """The device's inputs of one tick (``substeps`` samples of 6 in ``x``);
        with imu-stuck faults, the stuck flag of every substep (run clock
        ``t_run_s + (j + 1) h_sub``, as ``world.advance_imu``)."""
        if has_stuck:
            flags = [t_run_s is not None
                     and faults.any_active("imu-stuck", t_run_s + (j + 1) * h_sub)
                     for j in range(substeps)]
            if any(fl != flags[0] for fl in flags):     # the flag changes within this tick
                for j, fl in enumerate(flags):
                    imu_dev.set_fault(stuck=fl)
                    imu_dev.update_block(t_base_s + j * h_sub, h_sub, 1, x[6 * j:6 * j + 6])
                return
            imu_dev.set_fault(stuck=flags[0])
        imu_dev.update_block(t_base_s, h_sub, substeps, x)
    if dev_block:
        _h_imu, _g = world.imu_paper.h_imu_m, world.plant_params.g

        def held_imu(state):
            return (specific_force_body(state, held, _h_imu, _g) + body_angular_velocity(state))
    faults_sched = world.faults
    n_faults = len(faults_sched)
    fw_uwb, fw_est = fwp_uwb_est(fw)
    est_ranges = _has(fw_est, "n_range_accepted") and _has(fw_est, "anchor")
    n_est_anchors = len(fw_est.anchor) if est_ranges else 0
    gated_prev = [fw_est.anchor[i].n_gated for i in range(n_est_anchors)]

    # the IMU is powered and sampling one tick before the firmware's first read
    # (the board configures it during boot): the first burst is a real sample,
    # not the zeros of a part that has not converted yet
    dev_t0 = dt
    if world.imu_device is not None:
        for j in range(substeps):
            world.advance_imu((j + 1) * h_sub, plant.state, Accelerations(0.0, 0.0, 0.0))

    n_hold = int(round(hold_s * rate_hz))
    n_run = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    logbuf = _Log(n_hold * 2 + n_run if use_link else n_hold + n_run)
    inp, fwp = fw.inputs, fw.raw
    ranges = inp.uwb_range_m
    held = Accelerations(0.0, 0.0, 0.0)   # the rig holds the body still: no acceleration
    acc = held
    released = False
    k_rel = None                          # the release tick (t = 0)
    k_end = None
    fell_at = None
    ended_by = "duration"
    max_hold_ticks = (int(math.ceil(release_timeout_s * rate_hz)) if release_timeout_s is not None
                      else None)
    gcs_period = None if gcs_rate_hz is None else 1.0 / gcs_rate_hz
    next_poll = 0.0
    armed_bit = lib.TWIP_FLAG_ARMED
    POS_INIT = lib.TWIP_FLAG_POS_INIT     # the estimate exists (confirmed or not)
    track_code = MODES["TRACK"]
    # logging: preallocated, grown (doubled) only if the hold runs long
    memmove = fw_ffi.memmove
    n_log = logbuf.n
    states = [None] * n_log
    ref_on = np.zeros(n_log, np.uint8)
    # the firmware's log record (twip_log_t: estimate, reference, controller,
    # UWB and estimator counters, by name) filled by twip_get_log into row k
    fwlog = _StructLog(fw_ffi, fw_ffi.new("twip_log_t *"), n_log)
    slogs = {"fw": fwlog, "out": _StructLog(fw_ffi, fw.outputs, n_log)}

    def _grow_logs(k):
        nonlocal states, ref_on, fw_rows, out_dst, applied
        logbuf.ensure(k)
        states += [None] * (logbuf.n - len(states))
        applied += [_ZERO2] * (logbuf.n - len(applied))
        ref_on = np.concatenate([ref_on, np.zeros(logbuf.n - len(ref_on), np.uint8)])
        for sl in slogs.values():
            sl.ensure(k)
        fw_rows, out_dst = slogs["fw"].typed, slogs["out"].dst
        return logbuf.n

    fw_rows, get_log = fwlog.typed, lib.twip_get_log
    out_dst, out_src, out_size = slogs["out"].dst, slogs["out"].src, slogs["out"].size
    applied = [_ZERO2] * n_log
    # hoisted look-ups for the tick loop
    world_sample, fw_step = world.sample, fw.step
    # Firmware.step is lib.twip_step on fw.inputs/fw.outputs: called directly
    # unless a subclass replaced it
    direct_step = type(fw).step is Firmware.step
    twip_step, out = lib.twip_step, fw.outputs
    imu_buf = fw_ffi.cast("uint8_t *", fw_ffi.addressof(inp[0], "imu_burst"))
    fast_tx = use_link and type(fw).link_tx is Firmware.link_tx
    twip_link_tx = lib.twip_link_tx
    tx_buf = fw_ffi.new("uint8_t[]", 4096)
    if use_link:
        veh_read, veh_write, client_poll = cmd_link.vehicle.read, cmd_link.vehicle.write, client.poll
    timing = _TICK_TIMING
    clock_ns = time.perf_counter_ns
    tn0 = tn1 = 0
    t_wall0 = time.perf_counter()
    k = 0
    while True:
        t_boot = k * dt
        if realtime:
            ahead = t_boot - (time.perf_counter() - t_wall0)
            if ahead > 0.0005:
                time.sleep(ahead)
        if k >= n_log:
            n_log = _grow_logs(k)
        cols = logbuf.cols
        if not use_link and k == n_hold:
            fw.arm()
            fw.set_mode("TRACK")
            released, k_rel = True, k
        t_run = (k - k_rel) * dt if k_rel is not None else None
        link_down = n_faults and world.link_down(t_run)
        if timing is not None:
            tn0 = clock_ns()
        if use_link:
            rx = veh_read(t_boot)
            if rx and not link_down:          # link-loss: what arrives is lost
                fw.link_rx(rx)
        if timing is not None:
            tn1 = clock_ns()
            timing["link"] += tn1 - tn0
        s = plant.state
        frame = world_sample(k, s, acc, t_run)
        if timing is not None:
            tn0 = clock_ns()
            timing["sensors"] += tn0 - tn1
        inp.tick = k
        inp.imu_ok = frame.imu_ok
        memmove(imu_buf, frame.imu_raw, 14)   # the world's burst is always 14 bytes
        inp.enc_left = frame.enc_left
        inp.enc_right = frame.enc_right
        inp.uwb_new_mask = frame.uwb_new_mask
        if frame.uwb_new_mask:
            ur = frame.uwb_ranges_m
            ranges[0:len(ur)] = ur
        if direct_step:
            twip_step(fwp, inp, out)
        else:
            out = fw_step()
        tau_l, tau_r = out.tau_left_nm, out.tau_right_nm
        mode = out.mode
        if timing is not None:
            tn1 = clock_ns()
            timing["firmware"] += tn1 - tn0
        if use_link:
            while True:
                if fast_tx:
                    n_tx = twip_link_tx(fwp, tx_buf, 4096)
                    if not n_tx:
                        break
                    tx = fw_ffi.buffer(tx_buf, n_tx)[:]
                else:
                    tx = fw.link_tx(4096)
                    if not tx:
                        break
                if not link_down:
                    veh_write(tx, t_boot)
            if gcs_period is None or t_boot >= next_poll - 1e-12:
                client_poll(t_boot)
                if intr is not None:
                    intr.poll(t_boot)
                if gcs_period is not None:
                    while next_poll <= t_boot + 1e-12:
                        next_poll += gcs_period
            if not released and mode in release_codes and (out.flags & armed_bit):
                released, k_rel = True, k
        if timing is not None:
            tn0 = clock_ns()
            timing["link"] += tn0 - tn1

        # the log: the plant's state tuple by reference, the firmware's log record
        # (twip_get_log: estimate, reference, controller, UWB and estimator
        # counters) and its outputs into preallocated rows (columns after the loop)
        states[k] = s
        get_log(fwp, fw_rows + k)
        memmove(out_dst + k * out_size, out_src, out_size)
        if released and mode == track_code:
            ref_on[k] = 1
        if frame.uwb_new_mask:
            cols["uwb_new_mask"][k] = frame.uwb_new_mask
            cols["uwb_corrupt_mask"][k] = frame.uwb_corrupt_mask
        if n_faults:
            fm = 0
            for i, f in enumerate(faults_sched.faults):
                if t_run is not None and (f.active(t_run) or (f.duration_s == 0.0 and
                                                               f.t_s <= t_run < f.t_s + dt)):
                    fm |= 1 << i
            cols["fault_mask"][k] = fm
        if timing is not None:
            tn1 = clock_ns()
            timing["logging"] += tn1 - tn0

        if released:
            actuators.command(tau_l, tau_r)
            if n_faults:
                world.apply_instant_faults(plant, t_run)
            if core is not None:
                if per_substep:          # motor lag and the IMU's 1 kHz inputs per substep
                    tl, tr = core.advance(0.0, 0.0, h_sub, substeps, imu=dev_block)
                    if dev_block:
                        if timing is not None:     # the IMU device model counts as sensors
                            tn0 = clock_ns()
                            imu_update_block(dev_t0 + t_boot, core.imu, t_run)
                            tn2 = clock_ns()
                            timing["sensors"] += tn2 - tn0
                            tn1 += tn2 - tn0
                        else:
                            imu_update_block(dev_t0 + t_boot, core.imu, t_run)
                else:
                    tl, tr = actuators.substep(dt)
                    core.advance(tl, tr, h_sub, substeps, imu=False, dt_total=dt)
                acc = core.acc           # (v_dot, w_dot, theta_ddot)
            elif per_substep:
                for j in range(substeps):
                    tl, tr = actuators.substep(h_sub)
                    plant.step(tl, tr, h_sub)
                    acc = plant.accelerations()
                    world.advance_imu(dev_t0 + t_boot + (j + 1) * h_sub, plant.state, acc,
                                      None if t_run is None else t_run + (j + 1) * h_sub)
            else:
                tl, tr = actuators.substep(dt)
                plant.step(tl, tr, dt)
                acc = plant.accelerations()
            applied[k] = (tl, tr)
            if timing is not None:
                timing["plant"] += clock_ns() - tn1
            if fell_at is None and abs(plant.state[5]) > FELL_RAD:
                fell_at = k
            if fell_at is not None and k - fell_at > AFTER_FALL_S * rate_hz:
                k_end, ended_by = k + 1, "fell"
                break
            if k - k_rel + 1 >= n_run:
                k_end = k + 1
                break
        else:
            if dev_block:                      # held still: the IMU sees gravity only
                imu_update_block(dev_t0 + t_boot, held_imu(plant.state) * substeps, t_run)
                if timing is not None:         # the IMU device model counts as sensors
                    tn0 = clock_ns()
                    timing["sensors"] += tn0 - tn1
                    tn1 = tn0
            elif world.imu_device is not None:
                for j in range(substeps):
                    world.advance_imu(dev_t0 + t_boot + (j + 1) * h_sub, plant.state, held)
            applied[k] = _ZERO2
            if timing is not None:
                timing["plant"] += clock_ns() - tn1
        if not released and use_link:
            if getattr(client, "failed", False) and ground is None:
                raise SilError("the scripted ground station failed before release: "
                               + "; ".join(client.failures))
            if max_hold_ticks is not None and k >= max_hold_ticks:
                if ground is None:
                    raise SilError(
                        f"the scripted ground station did not get the vehicle armed into "
                        f"{'/'.join(release)} within {release_timeout_s:g} s of simulated time "
                        f"(vehicle mode {fw.mode}, armed {fw.armed}; GCS at step "
                        f"{client.step_index}/{len(client.script)}: "
                        f"{getattr(client.script[min(client.step_index, len(client.script) - 1)], 'name', '?')}"
                        f"{'; ' + '; '.join(client.failures) if client.failures else ''})")
                k_end, ended_by = k + 1, "release_timeout"
                break
            if wait_wall_s is not None and time.perf_counter() - t_wall0 > wait_wall_s:
                k_end, ended_by = k + 1, "wait_timeout"
                break
        if use_link and getattr(client, "closed", False):
            k_end, ended_by = k + 1, "client_closed"
            break
        k += 1
    wall_s = time.perf_counter() - t_wall0

    cols = logbuf.cols
    _fill_columns(cols, k_end, states, slogs, ref_on, POS_INIT)
    ap = np.array(applied[:k_end], dtype=np.float64).reshape(k_end, 2)
    cols["tau_l_applied_nm"][:k_end], cols["tau_r_applied_nm"][:k_end] = ap[:, 0], ap[:, 1]
    new_mask = cols["uwb_new_mask"][:k_end]
    new_mask[np.isnan(new_mask)] = 0.0
    corrupt = cols["uwb_corrupt_mask"][:k_end]
    corrupt[np.isnan(corrupt)] = 0.0
    fmask = cols["fault_mask"][:k_end]       # no fault active (or none given): 0
    fmask[np.isnan(fmask)] = 0.0
    if fw_uwb is not None:
        n_anch = len(fw_uwb.n_accepted)
        cols["fw_uwb_accepted"][:k_end] = sum(fwlog.field("uwb_accepted", i, k_end=k_end)
                                              for i in range(n_anch))
        cols["fw_uwb_rejected"][:k_end] = sum(fwlog.field("uwb_rejected", i, k_end=k_end)
                                              for i in range(n_anch))
    if est_ranges:
        cols["fw_range_accepted"][:k_end] = fwlog.field("est_range_accepted", k_end=k_end)
        cols["fw_range_gated"][:k_end] = fwlog.field("est_range_gated", k_end=k_end)
        gm = np.zeros(k_end, np.int64)
        for i in range(n_est_anchors):
            g = fwlog.field("est_anchor_gated", i, k_end=k_end)
            prev = np.concatenate([[gated_prev[i]], g[:-1]])
            gm |= (g != prev).astype(np.int64) << i
        cols["fw_gated_mask"][:k_end] = gm
    k_zero = k_rel if k_rel is not None else k_end
    cols["t_s"][:k_end] = (np.arange(k_end) - k_zero) * dt
    log = {name: col[:k_end] for name, col in cols.items()}
    run = log["t_s"] >= 0
    ex, ey, ed = kanayama_errors(log["x_m"], log["y_m"], log["delta_rad"],
                                 log["ref_x_m"], log["ref_y_m"], log["ref_delta_rad"])
    for name, e in (("e_x_m", ex), ("e_y_m", ey), ("e_delta_rad", ed)):
        log[name] = np.where(run, e, np.nan)
    if released:
        summary = summarize(log, traj=traj_label, ctrl=ctrl, profile=profile,
                            duration_s=duration_s, wall_s=wall_s)
    else:
        summary = {"traj": traj_label, "ctrl": ctrl, "profile": profile, "duration_s": duration_s,
                   "t_end_s": None, "n_samples": 0, "diverged": False, "wall_s": wall_s,
                   "simulated_s": k_end * dt, "realtime_factor": k_end * dt / max(wall_s, 1e-9)}
    if path is not None:
        summary["path"] = path.summary()
    summary["released"] = released
    summary["ended_by"] = ended_by
    summary["seed"] = seed
    summary["rate_hz"] = rate_hz
    summary["plant_rate_hz"] = rate_hz * substeps
    summary["hold_s"] = (k_rel if k_rel is not None else k_end) * dt
    summary["link_kind"] = link
    summary["world"] = world.summary()
    summary["faults"] = faults_sched.as_list()
    summary["fault_spans"] = faults_sched.spans()
    summary["uwb_rejections"] = uwb_rejections(fw_uwb, fw_est, world)
    if use_link:
        summary["link"] = link_summary(link, cmd_link, fw, client, t_release_boot_s=(
            k_rel * dt if k_rel is not None else None))
    return SilResult(log=log, summary=summary, params=fw.params(), anchors_m=anchors,
                     gcs=client, link=cmd_link)


def _load_path(fw, path: PathSpec) -> None:
    if not hasattr(fw, "load_path"):
        raise SilError("this firmware build cannot load a user's path (no load_path)")
    fw.load_path(path)


def _fill_columns(cols, k_end: int, states, slogs, ref_on, pos_init_bit: int) -> None:
    """The logged columns from the per-tick records (the same values, bit for
    bit, as filling each column per tick: float32 fields widened exactly)."""
    st = np.array(states[:k_end], dtype=np.float64).reshape(k_end, -1)
    for i, name in enumerate(("x_m", "y_m", None, "v_mps", "w_radps", "theta_rad",
                              "theta_rate_radps")):
        if name is not None:
            cols[name][:k_end] = st[:, i]
    cols["delta_rad"][:k_end] = [_wrap(d) for d in st[:, 2].tolist()]
    fwl, out = slogs["fw"], slogs["out"]

    def f(*path):
        return fwl.field(*path, k_end=k_end)

    # no position estimate before the first UWB fix (TWIP_FLAG_POS_INIT; it is
    # provisional until TWIP_FLAG_POS_VALID, and the link reports it all the same)
    pos_ok = (out.field("flags", k_end).astype(np.int64) & pos_init_bit) != 0
    for name in ("x_m", "y_m"):
        cols["est_" + name][:k_end] = np.where(pos_ok, f("state", name), np.nan)
    for name in ("delta_rad", "v_mps", "w_radps", "theta_rad", "theta_rate_radps"):
        cols["est_" + name][:k_end] = f("state", name)
    on = ref_on[:k_end] != 0
    for name in ("x_m", "y_m", "delta_rad", "v_mps", "w_radps"):
        cols["ref_" + name][:k_end] = np.where(on, f("ref", name), np.nan)
    tl, tr = out.field("tau_left_nm", k_end), out.field("tau_right_nm", k_end)
    cols["tau_l_nm"][:k_end], cols["tau_r_nm"][:k_end] = tl, tr
    cols["tau_v_nm"][:k_end], cols["tau_w_nm"][:k_end] = tl + tr, tr - tl
    cols["s1"][:k_end], cols["s2"][:k_end] = f("ctrl", "s1_radps"), f("ctrl", "s2_radps")
    cols["v_d_mps"][:k_end] = f("ctrl", "v_d_mps")
    cols["w_d_radps"][:k_end] = f("ctrl", "w_d_radps")
    cols["mode"][:k_end] = out.field("mode", k_end)


def _has(cdata, name: str) -> bool:
    if cdata is None:
        return False
    try:
        getattr(cdata, name)
    except AttributeError:
        return False
    return True


def fwp_uwb_est(fw):
    """The firmware's uwb module and estimator structs (for their counters), or None."""
    raw = getattr(fw, "raw", None)
    return getattr(raw, "uwb", None), getattr(raw, "est", None)


def uwb_rejections(fw_uwb, fw_est, world) -> dict:
    """What the firmware did with the world's ranges: per-anchor accepted /
    rejected counts of its uwb module, the estimator's accepted / gated ranges,
    its LS-fix snaps, re-acquisitions, start-up re-snaps and fix-check losses,
    and how many ranges the world corrupted (NLOS, outliers, fault bias)."""
    out = {}
    n = len(world.uwb.anchors_m)
    if fw_uwb is not None:
        out["uwb_accepted"] = [int(fw_uwb.n_accepted[i]) for i in range(n)]
        out["uwb_rejected"] = [int(fw_uwb.n_rejected[i]) for i in range(n)]
    if fw_est is not None:
        out["est_range_accepted"] = [int(fw_est.anchor[i].n_accepted) for i in range(n)]
        out["est_range_gated"] = [int(fw_est.anchor[i].n_gated) for i in range(n)]
        out["est_fix_snaps"] = int(fw_est.n_fix_snaps)
        out["est_reacquired"] = int(fw_est.n_reacquired)
        out["est_init_restarts"] = int(fw_est.n_init_restarts)   # start-up re-snaps (estimator.h)
        out["est_lost_by_fix"] = int(fw_est.n_lost_by_fix)       # fix check: lost, re-acquired
    st = world.uwb.stats
    out["world_corrupted"] = int(st.get("nlos", 0) + st.get("outliers", 0) + st.get("fault_biased", 0))
    return out


class _Sniffed:
    """The ground side of the link, recording what the ground station sends."""

    def __init__(self, endpoint):
        self._ep = endpoint
        self.sent: List[bytes] = []

    def write(self, data, t_s):
        self.sent.append(bytes(data))
        return self._ep.write(data, t_s)

    def read(self, t_s):
        return self._ep.read(t_s)

    def __getattr__(self, name):
        return getattr(self._ep, name)


def link_summary(kind: str, cmd_link, fw, client, t_release_boot_s=None) -> dict:
    """The link block of the summary: the firmware's counters, the mock's and the
    ground side's (bytes and frames each way, drops by reason, command
    latencies, telemetry counts and rates)."""
    ground = client.stats() if hasattr(client, "stats") else {}
    fw_stats = fw.link_stats()
    mock = cmd_link.stats()
    return {
        "kind": kind,
        "config": _config_dict(getattr(cmd_link, "config", None)),
        "release_at_boot_s": t_release_boot_s,
        "firmware": fw_stats,
        "mock": mock,
        "ground": ground,
    }
