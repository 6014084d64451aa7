"""The lockstep SIL runner: the simulation owns time.

Per control tick k (period dt = 1/SYS_RATE_HZ; the loop is
:class:`hil_sim.rig.Loop`, the same for a batch):
  1. the bytes the mocked command link delivered to the vehicle by t_k go into
     the firmware's UART RX queue (``fw.link_rx``);
  2. the world's sensors (:class:`hil_sim.world.World`) sample the plant's
     state at t_k in the raw formats the board delivers (MPU-6050 burst,
     16-bit encoder counters, UWB ranges with "new" flags) — the
     accelerometer sees the accelerations produced by the torque held since
     the previous tick;
  3. the firmware's twip_step() runs on those inputs (parsing at most its RX
     budget of link bytes) and returns wheel torques;
  4. what the firmware queued for transmission (``fw.link_tx``) goes into the
     link at t_k, and the ground station polls its end of the link;
  5. the world's actuators apply the torques and its plant integrates
     [t_k, t_k + dt) (the profile's integrator).

Start-up (the stand, :mod:`hil_sim.rig`): the rig holds the vehicle still
(zero accelerations) on the trajectory's start pose at the paper's initial
tilt (theta0 = 0.2 rad) while the firmware boots in IDLE (its IMU start-up
over I2C) and a ground station configures it over the link (the scripted
one: TRAJ_TYPE, CTRL_INNER, CTRL_OUTER, the stand, any overrides, EST_YAW0;
then ``hold_s`` of settling, ARM, DO_SET_MODE TRACK). The first tick the
firmware reports itself armed in TRACK (an external client: BALANCE or
TRACK) releases the vehicle; that tick is t = 0 of every metric and of the
trajectory clock. ``link="none"`` keeps the direct-API path: the rig arms the
firmware and sets TRACK itself after ``hold_s``, exactly as for a batch.
"""
from __future__ import annotations

import dataclasses
import math
import random
import time
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from pytwip.firmware import MODES, Firmware, lib
# a run's default length after release: the firmware's (twip_traj_run_time, docs/model.md §3.6)
from pytwip.firmware import default_duration_s
from pytwip.metrics import summarize
from pytwip.paths import PathSpec, resolve_traj

from .btlink import make_link
from .faults import FaultSchedule
from .gcs import GroundStation, default_script, load_dialect
from .plant import PlantParams
from .rig import (AFTER_FALL_S, CAL_MARGIN_S, FELL_RAD, HOLD_S, THETA0_RAD, TIMING_PARTS,
                  WORLD_COLUMNS, Loop, RunLog, board_config, boot_imu, check_run_length,
                  board_params, configure, level_calibrate, make_stand, needs_boot, RigError)
from .world import (N_ANCHORS, PROFILE_POPULATION, World, WorldError, overridden, resolve,
                    vehicle_summary)

__all__ = ["run_sil", "SilResult", "SilError", "LINK_KINDS", "RELEASE_TIMEOUT_S",
           "make_command_link", "link_summary", "uwb_rejections", "check_run_length",
           "default_duration_s", "THETA0_RAD", "HOLD_S", "FELL_RAD", "AFTER_FALL_S",
           "CAL_MARGIN_S", "WORLD_COLUMNS", "TIMING_PARTS"]


@dataclasses.dataclass
class SilResult:
    log: Dict[str, np.ndarray]
    summary: dict
    params: Dict[str, float]
    anchors_m: list
    gcs: object = None      # the ground-station client (link runs)
    link: object = None     # the link mock (link runs)
    world: object = None    # the hil_sim.world.World of the run


LINK_KINDS = ("spp", "ble", "ideal", "none")
#: sim seconds the scripted ground station has to get the vehicle into TRACK,
#: beyond the stand's hold (the realistic stand's UWB calibration alone holds it 20 s)
RELEASE_TIMEOUT_S = 20.0


class SilError(RuntimeError):
    """The run could not start: e.g. the ground station never got the vehicle to TRACK."""


def make_command_link(kind: str, seed: int = 0, options: Optional[dict] = None):
    """The mocked command link (``hil_sim.btlink``): ``spp``, ``ble`` or ``ideal``;
    ``options``: ``preset=`` and config overrides (SppConfig / BleConfig fields)."""
    if kind not in ("spp", "ble", "ideal"):
        raise ValueError(f"unknown link {kind!r}; choose from {list(LINK_KINDS)}")
    return make_link(kind, seed=seed, **(options or {}))


def _config_dict(cfg):
    if cfg is None:
        return None
    if dataclasses.is_dataclass(cfg):
        return dataclasses.asdict(cfg)
    return dict(cfg) if isinstance(cfg, dict) else str(cfg)


class _Garbage:
    """The ``link-garbage`` faults: a second transmitter on the ground side of
    the link sending random bytes at the fault's rate during its span, written
    each tick before the ground station's poll (between its frames, never
    inside one), so they share the link's capacity with the station's traffic.
    The bytes of fault i come from their own stream of the run's seed:
    deterministic, and the same whatever else the run does."""

    def __init__(self, faults: FaultSchedule, ground, seed: int) -> None:
        self.faults = [f for f in faults.faults if f.kind == "link-garbage"]
        self.ground = ground
        self.rngs = [random.Random(f"twip-link-garbage:{seed}:{i}") for i in range(len(self.faults))]
        self.offered = [0] * len(self.faults)
        self.accepted = [0] * len(self.faults)

    def send(self, t_boot: float, t_run: Optional[float]) -> None:
        if t_run is None or not t_run >= 0.0:    # before the release (None or NaN)
            return
        for i, f in enumerate(self.faults):
            if t_run < f.t_s:
                continue
            due = int(math.floor((min(t_run, f.t_end_s) - f.t_s) * f.rate_Bps))
            n = due - self.offered[i]
            if n <= 0:
                continue
            self.offered[i] = due
            got = self.ground.write(self.rngs[i].randbytes(n), t_boot)
            self.accepted[i] += int(got) if got is not None else n

    def summary(self) -> List[dict]:
        return [{"spec": f.spec, "bytes_per_s": f.rate_Bps, "bytes_offered": self.offered[i],
                 "bytes_accepted": self.accepted[i]} for i, f in enumerate(self.faults)]


class _LinkSide:
    """The command link's two steps of a tick (rig.Loop's ``link``): the bytes
    that reached the vehicle into its RX queue, its TX bytes into the link and
    the ground station's poll; ``tx`` is True on the release tick."""

    def __init__(self, fw, cmd_link, client, intr, faults: FaultSchedule, release_codes,
                 gcs_rate_hz: Optional[float], seed: int = 0) -> None:
        self.fw, self.client, self.intr, self.faults = fw, client, intr, faults
        self.garbage = _Garbage(faults, cmd_link.ground, seed)
        self.release_codes = release_codes
        self.read, self.write = cmd_link.vehicle.read, cmd_link.vehicle.write
        self.period = None if gcs_rate_hz is None else 1.0 / gcs_rate_hz
        self.next_poll = 0.0
        self.has_loss = any(f.kind == "link-loss" for f in faults.faults)
        self.released = False

    def rx(self, k, t_boot, t_run) -> None:
        data = self.read(t_boot)
        if data and not (self.has_loss and self.faults.any_active("link-loss", t_run)):
            self.fw.link_rx(data)     # link-loss: what arrives is lost

    def tx(self, k, t_boot, t_run) -> bool:
        fw = self.fw
        down = self.has_loss and self.faults.any_active("link-loss", t_run)
        while True:
            tx = fw.link_tx(4096)
            if not tx:
                break
            if not down:
                self.write(tx, t_boot)
        if self.garbage.faults:
            self.garbage.send(t_boot, t_run)
        if self.period is None or t_boot >= self.next_poll - 1e-12:
            self.client.poll(t_boot)
            if self.intr is not None:
                self.intr.poll(t_boot)
            if self.period is not None:
                while self.next_poll <= t_boot + 1e-12:
                    self.next_poll += self.period
        out = fw.outputs
        if not self.released and out.mode in self.release_codes and (out.flags & lib.TWIP_FLAG_ARMED):
            self.released = True
            return True
        return False


def run_sil(traj: str = "hexagon", ctrl: str = "2S-B", duration_s: Optional[float] = None,
            seed: int = 0, profile: str = "paper", params: Optional[Dict[str, float]] = None,
            hold_s: float = HOLD_S, plant_rate_hz: Optional[float] = None,
            theta0_rad: float = THETA0_RAD, plant_params: Optional[PlantParams] = None,
            link: str = "spp", link_options: Optional[dict] = None,
            ground: Optional[Callable] = None, release_modes: Optional[Sequence[str]] = None,
            release_timeout_s: Optional[float] = None, wait_wall_s: Optional[float] = None,
            realtime: bool = False, gcs_rate_hz: Optional[float] = None,
            firmware_factory: Optional[Callable] = None,
            faults: Sequence = (), plant_overrides: Optional[Dict[str, float]] = None,
            sensor_overrides: Optional[Dict[str, float]] = None,
            signing_key: Optional[bytes] = None, intruder: Optional[Callable] = None,
            plant_lag: Optional[str] = None, timing: Optional[dict] = None,
            population: Optional[str] = None, start_tick: int = 0) -> SilResult:
    """Run one closed-loop simulation; returns the log and the summary.

    ``link="none"``: the rig arms the firmware and switches it to TRACK through
    the C API after ``hold_s`` (as a batch does: ``run_batch`` with this seed
    gives the same log). Otherwise the firmware boots with its defaults in IDLE
    and is commanded over MAVLink through the mocked link (``spp``, ``ble`` or
    ``ideal``; ``link_options`` override the mock's defaults). ``ground``: a
    factory ``ground(endpoint) -> client`` (client: ``poll(t_s)``, ``stats()``,
    optional ``closed``/``failed``/``failures``); default the scripted
    :class:`hil_sim.gcs.GroundStation` (configure, settle ``hold_s``, arm,
    TRACK). An external client finds the vehicle booted with the rig's
    parameters (``traj``/``ctrl``/``params``/start heading) already stored. The
    rig holds the vehicle until the firmware reports itself armed in one of
    ``release_modes`` (default TRACK for the scripted station, BALANCE or
    TRACK for an external client); that tick is t = 0. The scripted station
    must get there within ``release_timeout_s`` sim seconds (:class:`SilError`
    otherwise); an external client within ``wait_wall_s`` wall-clock seconds
    (else the run ends unreleased). ``realtime`` paces the simulation to
    wall-clock time.

    ``profile``: the world (``hil_sim.world``: ``paper`` exact sensors and
    actuators, ``realistic`` noisy ones with motor lag and a tick of delay);
    ``faults``: ``--fault`` specs (``hil_sim.faults``; times on the run clock,
    t = 0 at release); ``plant_overrides`` (e.g. ``{"m": 2.4}``) or
    ``plant_params`` change the simulated vehicle only (the firmware keeps its
    nominal model); ``population`` (``hil_sim.world.POPULATIONS``; default the
    profile's: ``default`` in realistic, ``nominal`` in paper) draws the vehicle
    from ``seed`` (the overridden names are not drawn); ``sensor_overrides`` (e.g. ``{"uwb.sigma_m": 0.2}``) the
    world's sensors and actuators (``hil_sim.world.PARAMS``). ``plant_rate_hz``
    / ``plant_lag``: the plant integrator (default: the profile's). Every run
    is reproducible from ``seed``. ``timing``: a dict that gets the CPU
    seconds per part of the tick (``TIMING_PARTS``, for ``pytwip bench``).
    ``start_tick``: the board's tick counter at the run's first tick (0 ..
    2^32 - 1; e.g. 2^32 - 2000 crosses the counter's wrap 10 s into the run at
    200 Hz); the firmware's clock starts there (docs/firmware.md, "Time: the
    tick policy").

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
    use_link = link != "none"
    if not use_link and ground is not None:
        raise ValueError("an external ground station needs a link (link='none' has none)")
    if duration_s is not None and not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError("duration must be positive")
    stand = make_stand(traj if path is None else None, ctrl, 1, params, duration_s, hold_s,
                       theta0_rad, path=path, profile=profile, sensor=sensor_overrides)
    duration_s = stand.duration_s
    sch = FaultSchedule.from_specs(faults, N_ANCHORS)
    if not use_link and any(f.kind == "link-garbage" for f in sch.faults):
        raise ValueError("a link-garbage fault needs a link (link='none' has none)")
    if plant_params is not None:
        plant_overrides = {**dataclasses.asdict(plant_params), **(plant_overrides or {})}
    try:
        vals = resolve(profile, 1, sensor=sensor_overrides, plant=plant_overrides, seeds=[seed],
                       population=population)
        vehicle = vehicle_summary(vals, 0, population or PROFILE_POPULATION.get(profile, ""),
                                  overridden(sensor_overrides, plant_overrides))
        level_calibrate(stand, profile, [seed], vals, params)
    except (WorldError, RigError) as e:
        raise ValueError(str(e)) from None

    if use_link:
        fw, cmd_link, client, intr, release, release_codes, release_timeout_s = _link_vehicle(
            stand, path, firmware_factory or Firmware, link, seed, link_options, signing_key,
            ground, intruder, release_modes, release_timeout_s, board_params(vals, 0, params))
    else:
        fw, cmd_link, client = _api_vehicle(stand, path, firmware_factory or Firmware,
                                            board_params(vals, 0, params)), None, None

    # the world is built to the firmware's configuration the vehicle will have
    # (the stand's: same ranges, CPR, mount, anchors, torque limit); the
    # firmware's own IMU start-up configures the part it reads
    board = board_config(stand.scratch.get_param)
    if needs_boot(stand.scratch.get_param) and hasattr(fw, "boot_imu"):
        board = boot_imu(fw, board)
    try:
        world = World(profile, [seed], vals, [board], stand.state0(1), faults=[sch.faults],
                      plant_rate_hz=plant_rate_hz, plant_lag=plant_lag, start_tick=start_tick)
    except WorldError as e:
        raise ValueError(str(e)) from None
    fw_uwb, fw_est = fwp_uwb_est(fw)
    raw, inp, out = fw.raw, fw.inputs, fw.outputs
    step = None if type(fw).step is Firmware.step else fw.step
    log = RunLog(world, raw, out, 1, capacity=stand.n_hold + stand.n_run)
    link_side = None
    check = None
    if use_link:
        link_side = _LinkSide(fw, cmd_link, client, intr, world.faults[0], release_codes,
                              gcs_rate_hz, seed=seed)
        max_hold = (int(math.ceil(release_timeout_s * stand.rate_hz))
                    if release_timeout_s is not None else None)
        wall0 = time.perf_counter()

        def check(k, released):
            if not released:
                if getattr(client, "failed", False) and ground is None:
                    raise SilError("the scripted ground station failed before release: "
                                   + "; ".join(client.failures))
                if max_hold is not None and k >= max_hold:
                    if ground is None:
                        raise SilError(_timeout_message(client, fw, release, release_timeout_s))
                    return "release_timeout"
                if wait_wall_s is not None and time.perf_counter() - wall0 > wait_wall_s:
                    return "wait_timeout"
            if getattr(client, "closed", False):
                return "client_closed"
            return None
    loop = Loop(world, raw, inp, out, 1, log, step=step, link=link_side, timing=timing,
                realtime=realtime)
    loop.run(None if use_link else stand.n_hold, stand.n_run, stop_after_fall=True, check=check)
    res = _result(stand, world, loop, log, fw, fw_uwb, fw_est, sch, traj_label, path, ctrl,
                  profile, seed, link, cmd_link, client, board)
    res.summary["vehicle"] = vehicle
    if link_side is not None and link_side.garbage.faults:
        res.summary["link"]["garbage"] = link_side.garbage.summary()
    return res


def _link_vehicle(stand, path, make_fw, link, seed, link_options, signing_key, ground,
                  intruder, release_modes, release_timeout_s, board=None):
    """A vehicle commanded over the mocked link: the firmware boots with its
    defaults (the user's path as if in its flash, the signing key provisioned
    over the wired path) and a ground station on the link's other end, the
    scripted one (configure, settle, arm, TRACK) or an external client."""
    fw = make_fw()
    if not hasattr(fw, "link_rx"):
        raise SilError("this firmware build has no command link; run with link='none'")
    for name, value in (board or {}).items():     # the board's, as if in its flash
        fw.set_param(name, value)
    if path is not None:
        _load_path(fw, path)
    cmd_link = make_command_link(link, seed, link_options)
    if signing_key is not None:
        fw.set_signing_key(bytes(signing_key))
    ground_ep = cmd_link.ground
    if intruder is not None:
        ground_ep = _Sniffed(cmd_link.ground)
    if ground is None:
        dialect = load_dialect()
        client = GroundStation(ground_ep, dialect=dialect, script=default_script(
            dialect, stand.params(0), mode="TRACK", settle_s=stand.hold_s),
            signing_key=signing_key)
        release = tuple(release_modes or ("TRACK",))
        if release_timeout_s is None:
            release_timeout_s = stand.hold_s + RELEASE_TIMEOUT_S
    else:
        # an external ground station finds the vehicle configured for the rig
        # (--traj/--ctrl/--set and the stand's heading, as if stored in its
        # flash); it may change anything over the link before arming
        configure(fw.set_param, stand)
        client = ground(ground_ep)
        release = tuple(release_modes or ("BALANCE", "TRACK"))
    release_codes = {MODES[m.upper()] for m in release}
    intr = intruder(cmd_link.ground, ground_ep.sent) if intruder is not None else None
    return fw, cmd_link, client, intr, release, release_codes, release_timeout_s


def _api_vehicle(stand, path, make_fw, board=None):
    """A vehicle configured through the C API (no link), as a batch's vehicles."""
    if path is None:
        fw = make_fw(dict(stand.base))
    else:                           # the path first: TRAJ_TYPE = 3 needs it loaded
        fw = make_fw()
        _load_path(fw, path)
    for name, value in (board or {}).items():     # the board's (rig.board_params)
        fw.set_param(name, value)
    configure(fw.set_param, stand)
    return fw


def _result(stand, world, loop, log, fw, fw_uwb, fw_est, sch, traj_label, path, ctrl, profile,
            seed, link, cmd_link, client, board) -> SilResult:
    """The run's log and summary."""
    k_end, k_rel = loop.k_end, loop.k_rel
    released = k_rel is not None
    dt = stand.dt
    L = log.columns(k_rel if released else k_end, dt)
    log_cols = {name: col[0] for name, col in L.items()}
    wall_s = loop.wall_s
    if released:
        summary = summarize(log_cols, traj=traj_label, ctrl=ctrl, profile=profile,
                            duration_s=stand.duration_s, wall_s=wall_s)
    else:
        summary = {"traj": traj_label, "ctrl": ctrl, "profile": profile,
                   "duration_s": stand.duration_s,
                   "t_end_s": None, "n_samples": 0, "diverged": False, "wall_s": wall_s,
                   "simulated_s": k_end * dt, "realtime_factor": k_end * dt / max(wall_s, 1e-9)}
    if path is not None:
        summary["path"] = path.summary()
    summary["released"] = released
    summary["ended_by"] = loop.ended_by
    summary["seed"] = seed
    summary["rate_hz"] = stand.rate_hz
    summary["plant_rate_hz"] = world.plant_rate_hz
    summary["hold_s"] = (k_rel if released else k_end) * dt
    summary["link_kind"] = link
    summary["world"] = world.summary(0)
    summary["faults"] = sch.as_list()
    summary["fault_spans"] = sch.spans()
    summary["start_tick"] = int(world.start_tick)
    tip = float(fw.params().get("SAFE_TIP_RAD", 0.7))
    summary.update(fell_while_armed(log_cols, tip))
    summary["fault_reactions"] = fault_reactions(log_cols, sch.faults, dt)
    summary["clock"] = firmware_clock(fw)
    summary["uwb_rejections"] = uwb_rejections(fw_uwb, fw_est, world)
    if cmd_link is not None:
        summary["link"] = link_summary(link, cmd_link, fw, client, t_release_boot_s=(
            k_rel * dt if released else None))
    anchors = [list(a) for a in board.anchors_m]
    return SilResult(log=log_cols, summary=summary, params=fw.params(), anchors_m=anchors,
                     gcs=client, link=cmd_link, world=world)


#: fell_while_armed: the body past the firmware's tip angle by more than this while
#: it reports itself armed (the cut-off acts on the estimate, a few ticks behind
#: a falling body: about 0.05 rad at 5 rad/s)
FELL_ARMED_MARGIN_RAD = 0.15

#: flags that describe one tick, not a state (left out of a fault's reaction)
_TICK_FLAGS = ("IMU_FAULT", "IMU_SATURATED", "ATT_VALID", "POS_VALID", "UWB_FIX",
               "UWB_REJECTED", "TORQUE_SAT", "ENC_GLITCH", "INPUT_ERROR", "POS_INIT",
               "WHEEL_SLIP", "VBAT_INVALID", "CUR_FALLBACK")
FLAG_NAMES = {getattr(lib, n): n[len("TWIP_FLAG_"):] for n in dir(lib)
              if n.startswith("TWIP_FLAG_")}
_STATE_MASK = sum(b for b, n in FLAG_NAMES.items() if n not in _TICK_FLAGS)
_MODE_NAMES = {v: k for k, v in MODES.items()}


def _flag_names(bits: int) -> List[str]:
    return [FLAG_NAMES[b] for b in sorted(FLAG_NAMES) if bits & b]


def fell_while_armed(log: Dict[str, np.ndarray], tip_rad: float) -> dict:
    """``fell_while_armed``: the body passed the tip angle (SAFE_TIP_RAD +
    FELL_ARMED_MARGIN_RAD) while the firmware reported itself armed; with the
    first such time (run clock) or None."""
    if "fw_flags" not in log or "theta_rad" not in log:
        return {"fell_while_armed": None, "fell_while_armed_t_s": None}
    flags = np.asarray(log["fw_flags"]).astype(np.int64)
    bad = (np.abs(log["theta_rad"]) > tip_rad + FELL_ARMED_MARGIN_RAD) & (
        (flags & int(lib.TWIP_FLAG_ARMED)) != 0)
    idx = np.flatnonzero(bad)
    return {"fell_while_armed": bool(idx.size),
            "fell_while_armed_t_s": float(log["t_s"][idx[0]]) if idx.size else None}


def fault_reactions(log: Dict[str, np.ndarray], faults, dt: float) -> List[dict]:
    """What the firmware did about each fault: the first tick at or after its
    onset where its mode or its state flags (armed, latches, failsafes, tick
    fault, ...; not the per-tick flags) differ from the tick before the onset:
    the reaction's time, how long after the onset, the mode, armed, the flags
    raised and cleared. ``reaction`` "none": nothing changed to the end (it
    kept working)."""
    out = []
    if "fw_flags" not in log or "mode" not in log:
        return out
    t = np.asarray(log["t_s"])
    flags = np.asarray(log["fw_flags"]).astype(np.int64) & _STATE_MASK
    mode = np.asarray(log["mode"]).astype(np.int64)
    for f in faults:
        k0 = int(np.searchsorted(t, f.t_s - 1e-9))
        r = {"spec": f.spec or f.kind, "t_s": f.t_s}
        if k0 >= t.size:
            r.update(reaction="not reached", t_reaction_s=None)
            out.append(r)
            continue
        kb = max(k0 - 1, 0)
        f0, m0 = flags[kb], mode[kb]
        ch = np.flatnonzero((flags[k0:] != f0) | (mode[k0:] != m0))
        if ch.size == 0:
            r.update(reaction="none", t_reaction_s=None, after_s=None,
                     mode=_MODE_NAMES.get(int(m0), str(m0)),
                     armed=bool(f0 & int(lib.TWIP_FLAG_ARMED)))
            out.append(r)
            continue
        k = k0 + int(ch[0])
        fk, mk = int(flags[k]), int(mode[k])
        armed = bool(fk & int(lib.TWIP_FLAG_ARMED))
        raised = _flag_names(fk & ~int(f0))
        cleared = _flag_names(int(f0) & ~fk)
        name = _MODE_NAMES.get(mk, str(mk)) + ("" if armed else ", disarmed")
        extra = [n.lower() for n in raised if n != "ARMED"]
        r.update(reaction=name + (f" ({', '.join(extra)})" if extra else ""),
                 t_reaction_s=float(t[k]), after_s=float(t[k] - f.t_s),
                 mode=_MODE_NAMES.get(mk, str(mk)), armed=armed, raised=raised,
                 cleared=cleared)
        out.append(r)
    return out


def firmware_clock(fw) -> Optional[dict]:
    """The firmware's tick policy counters (tick.h) at the end of the run."""
    raw = getattr(fw, "raw", None)
    c = getattr(raw, "clk", None) if raw is not None else None
    if c is None:
        return None
    return {"now": int(c.now), "board": int(c.board), "missed": int(c.n_missed),
            "repeated": int(c.n_repeated), "stalls": int(c.n_stalls), "jumps": int(c.n_jumps),
            "back": int(c.n_back), "fault_active": bool(c.fault),
            "last_jump": int(c.last_jump)}


def _timeout_message(client, fw, release, release_timeout_s) -> str:
    step = client.script[min(client.step_index, len(client.script) - 1)]
    return (f"the scripted ground station did not get the vehicle armed into "
            f"{'/'.join(release)} within {release_timeout_s:g} s of simulated time "
            f"(vehicle mode {fw.mode}, armed {fw.armed}; GCS at step "
            f"{client.step_index}/{len(client.script)}: {getattr(step, 'name', '?')}"
            f"{'; ' + '; '.join(client.failures) if client.failures else ''})")


def _load_path(fw, path: PathSpec) -> None:
    if not hasattr(fw, "load_path"):
        raise SilError("this firmware build cannot load a user's path (no load_path)")
    fw.load_path(path)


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
    n = N_ANCHORS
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
    out["world_corrupted"] = int(world.uwb_corrupted[0])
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
