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
import json
import math
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from pytwip.firmware import MODES, Firmware, TRAJECTORIES, lib, parse_ctrl
from pytwip.metrics import LOG_COLUMNS, kanayama_errors, summarize, write_log_csv

from .faults import FaultSchedule
from .plant import Accelerations, Plant, PlantParams
from .world import make_world

THETA0_RAD = 0.2
PLANT_RATE_HZ = 1000.0
HOLD_S = 1.0
FELL_RAD = math.pi / 2
AFTER_FALL_S = 0.5
#: extra hold beyond the firmware's CAL_TIME_S (gyro calibration while still)
CAL_MARGIN_S = 0.5


def default_duration_s(traj: str) -> float:
    """Durations that show the whole path: circle 30 s, trifolium one period
    (pi/c), hexagon two laps (2 x 6 sides x side/speed)."""
    if traj == "circle":
        return 30.0
    if traj == "trifolium":
        return math.pi / 0.05
    if traj == "hexagon":
        return 2 * 6 * 2.0 / 0.5
    raise ValueError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")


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
    from .btlink import make_link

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
    if traj not in TRAJECTORIES:
        raise ValueError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")
    if link not in LINK_KINDS:
        raise ValueError(f"unknown link {link!r}; choose from {list(LINK_KINDS)}")
    inner, outer = parse_ctrl(ctrl)
    if duration_s is None:
        duration_s = default_duration_s(traj)
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError("duration must be positive")
    use_link = link != "none"
    if not use_link and ground is not None:
        raise ValueError("an external ground station needs a link (link='none' has none)")
    overrides = {name.upper(): float(v) for name, v in (params or {}).items()}
    base = {"TRAJ_TYPE": TRAJECTORIES[traj], "CTRL_INNER": inner, "CTRL_OUTER": outer}
    # the rig is built to the configuration the vehicle will have: a scratch
    # firmware validates the overrides (clear error before anything runs)
    rig = Firmware(base)
    for name, value in overrides.items():
        rig.set_param(name, value)
    x0, y0, d0 = rig.start_pose()
    rig.set_param("EST_YAW0", d0)      # the stand places the vehicle at a known heading
    # ... at a surveyed position, where the firmware measures the UWB anchors'
    # range offsets while it is held (UWB_CAL_*, docs/firmware.md)
    stand = {"UWB_CAL_X": x0, "UWB_CAL_Y": y0, "UWB_CAL_EN": 1.0}
    rate_hz = rig.get_param("SYS_RATE_HZ")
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
        cmd_link = make_command_link(link, seed, link_options)
        if signing_key is not None:
            fw.set_signing_key(bytes(signing_key))     # the wired/USB provisioning path
        ground_ep = cmd_link.ground
        if intruder is not None:
            ground_ep = _Sniffed(cmd_link.ground)
        if ground is None:
            from .gcs import GroundStation, default_script, load_dialect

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
        fw = make_fw(dict(base))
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
    POS_VALID = lib.TWIP_FLAG_POS_VALID
    track_code = MODES["TRACK"]
    t_wall0 = time.perf_counter()
    k = 0
    while True:
        t_boot = k * dt
        if realtime:
            ahead = t_boot - (time.perf_counter() - t_wall0)
            if ahead > 0.0005:
                time.sleep(ahead)
        cols = logbuf.ensure(k)
        if not use_link and k == n_hold:
            fw.arm()
            fw.set_mode("TRACK")
            released, k_rel = True, k
        t_run = (k - k_rel) * dt if k_rel is not None else None
        link_down = world.link_down(t_run)
        if use_link:
            rx = cmd_link.vehicle.read(t_boot)
            if rx and not link_down:          # link-loss: what arrives is lost
                fw.link_rx(rx)
        s = plant.state
        frame = world.sample(k, s, acc, t_run)
        inp.tick = k
        inp.imu_ok = frame.imu_ok
        fw.set_imu_burst(frame.imu_raw)
        inp.enc_left = frame.enc_left
        inp.enc_right = frame.enc_right
        inp.uwb_new_mask = frame.uwb_new_mask
        if frame.uwb_new_mask:
            for i, r in enumerate(frame.uwb_ranges_m):
                ranges[i] = r
        out = fw.step()
        tau_l, tau_r = out.tau_left_nm, out.tau_right_nm
        mode = out.mode
        if use_link:
            while True:
                tx = fw.link_tx(4096)
                if not tx:
                    break
                if not link_down:
                    cmd_link.vehicle.write(tx, t_boot)
            if gcs_period is None or t_boot >= next_poll - 1e-12:
                client.poll(t_boot)
                if intr is not None:
                    intr.poll(t_boot)
                if gcs_period is not None:
                    while next_poll <= t_boot + 1e-12:
                        next_poll += gcs_period
            if not released and mode in release_codes and (out.flags & armed_bit):
                released, k_rel = True, k

        est, ref, co = fwp.state, fwp.ref, fwp.ctrl_out
        cols["x_m"][k], cols["y_m"][k] = s[0], s[1]
        cols["delta_rad"][k] = _wrap(s[2])
        cols["v_mps"][k], cols["w_radps"][k] = s[3], s[4]
        cols["theta_rad"][k], cols["theta_rate_radps"][k] = s[5], s[6]
        if out.flags & POS_VALID:           # no position estimate before the first UWB fix
            cols["est_x_m"][k], cols["est_y_m"][k] = est.x_m, est.y_m
        cols["est_delta_rad"][k] = est.delta_rad
        cols["est_v_mps"][k], cols["est_w_radps"][k] = est.v_mps, est.w_radps
        cols["est_theta_rad"][k], cols["est_theta_rate_radps"][k] = est.theta_rad, est.theta_rate_radps
        if released and mode == track_code:
            cols["ref_x_m"][k], cols["ref_y_m"][k] = ref.x_m, ref.y_m
            cols["ref_delta_rad"][k] = ref.delta_rad
            cols["ref_v_mps"][k], cols["ref_w_radps"][k] = ref.v_mps, ref.w_radps
        cols["tau_l_nm"][k], cols["tau_r_nm"][k] = tau_l, tau_r
        cols["tau_v_nm"][k], cols["tau_w_nm"][k] = tau_l + tau_r, tau_r - tau_l
        cols["s1"][k], cols["s2"][k] = co.s1_radps, co.s2_radps
        cols["v_d_mps"][k], cols["w_d_radps"][k] = co.v_d_mps, co.w_d_radps
        cols["mode"][k] = mode
        cols["uwb_new_mask"][k] = frame.uwb_new_mask
        cols["uwb_corrupt_mask"][k] = frame.uwb_corrupt_mask
        if fw_uwb is not None:
            cols["fw_uwb_accepted"][k] = sum(fw_uwb.n_accepted)
            cols["fw_uwb_rejected"][k] = sum(fw_uwb.n_rejected)
        if est_ranges:
            cols["fw_range_accepted"][k] = fw_est.n_range_accepted
            cols["fw_range_gated"][k] = fw_est.n_range_gated
            gm = 0
            for i in range(n_est_anchors):
                g = fw_est.anchor[i].n_gated
                if g != gated_prev[i]:
                    gm |= 1 << i
                    gated_prev[i] = g
            cols["fw_gated_mask"][k] = gm
        if n_faults:
            fm = 0
            for i, f in enumerate(faults_sched.faults):
                if t_run is not None and (f.active(t_run) or (f.duration_s == 0.0 and
                                                               f.t_s <= t_run < f.t_s + dt)):
                    fm |= 1 << i
            cols["fault_mask"][k] = fm

        if released:
            actuators.command(tau_l, tau_r)
            world.apply_instant_faults(plant, t_run)
            if per_substep:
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
            cols["tau_l_applied_nm"][k], cols["tau_r_applied_nm"][k] = tl, tr
            if fell_at is None and abs(plant.state[5]) > FELL_RAD:
                fell_at = k
            if fell_at is not None and k - fell_at > AFTER_FALL_S * rate_hz:
                k_end, ended_by = k + 1, "fell"
                break
            if k - k_rel + 1 >= n_run:
                k_end = k + 1
                break
        else:
            if world.imu_device is not None:   # held still: the IMU sees gravity only
                for j in range(substeps):
                    world.advance_imu(dev_t0 + t_boot + (j + 1) * h_sub, plant.state, held)
            cols["tau_l_applied_nm"][k] = cols["tau_r_applied_nm"][k] = 0.0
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
    k_zero = k_rel if k_rel is not None else k_end
    cols["t_s"][:k_end] = (np.arange(k_end) - k_zero) * dt
    log = {name: col[:k_end] for name, col in cols.items()}
    run = log["t_s"] >= 0
    ex, ey, ed = kanayama_errors(log["x_m"], log["y_m"], log["delta_rad"],
                                 log["ref_x_m"], log["ref_y_m"], log["ref_delta_rad"])
    for name, e in (("e_x_m", ex), ("e_y_m", ey), ("e_delta_rad", ed)):
        log[name] = np.where(run, e, np.nan)
    if released:
        summary = summarize(log, traj=traj, ctrl=ctrl, profile=profile, duration_s=duration_s,
                            wall_s=wall_s)
    else:
        summary = {"traj": traj, "ctrl": ctrl, "profile": profile, "duration_s": duration_s,
                   "t_end_s": None, "n_samples": 0, "diverged": False, "wall_s": wall_s,
                   "simulated_s": k_end * dt, "realtime_factor": k_end * dt / max(wall_s, 1e-9)}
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
    rejected counts of its uwb module, the estimator's accepted / gated fixes,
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


def _anchors_worth_drawing(log, anchors_m):
    """The UWB anchors, unless drawing them would shrink the path to a speck
    (the path's extent is under a third of the anchors')."""
    xs = np.concatenate([log["x_m"], log["ref_x_m"]])
    ys = np.concatenate([log["y_m"], log["ref_y_m"]])
    ax = np.array([a[0] for a in anchors_m])
    ay = np.array([a[1] for a in anchors_m])
    path = max(np.nanmax(xs) - np.nanmin(xs), np.nanmax(ys) - np.nanmin(ys))
    span = max(ax.max() - ax.min(), ay.max() - ay.min())
    return [a[:2] for a in anchors_m] if path * 3 >= span else None


def write_outputs(result: SilResult, out_dir, plot: bool = True) -> Path:
    """summary.json, log.csv, params.json and (optionally) plot.png into out_dir."""
    from pytwip.metrics import json_safe

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(json_safe(result.summary), indent=2) + "\n")
    (out / "params.json").write_text(json.dumps(json_safe(result.params), indent=2) + "\n")
    write_log_csv(result.log, out / "log.csv")
    if plot:
        from pytwip.plots import plot_run

        plot_run(result.log, result.summary, out / "plot.png",
                 anchors=_anchors_worth_drawing(result.log, result.anchors_m),
                 spans=[tuple(sp) for sp in result.summary.get("fault_spans") or ()] or None)
    return out
