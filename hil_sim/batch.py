"""The batch runner: N vehicles of one world stepped together (issue 8, "Batch and Monte Carlo").

A batch is the world of a single run (:class:`hil_sim.world.World`) with N
vehicles, on the same rig (:mod:`hil_sim.rig`: stand, IMU start-up, hold,
release, the tick loop and the log): per tick one C call senses all vehicles
(``twip_sim_world_sense``), one steps the N firmware instances
(``twip_step_batch`` on a ``twip_fw_t[N]`` array), one drives their
actuators and plants (``twip_sim_world_act``). There is no command link in a
batch: the rig arms every vehicle and sets TRACK after the hold, as
``run_sil(..., link="none")`` does, so vehicle k of a batch gives, column for
column and sample for sample, the log of ``pytwip sil --seed SEED_k --link
none`` (tests/system/test_batch_single.py).

Per vehicle (arrays of length N or scalars): plant parameters (``m``, ``l``,
... of :class:`PlantParams`), world parameters (``hil_sim.world.PARAMS``:
``uwb.*``, ``enc.*``, ``act.*``, ``imu.*``, ``bump.*`` and the ``fault.*``
numbers), fault specs (``--fault`` syntax) and firmware parameters (any entry
of the parameter table, range-checked by the firmware) and a seed.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Dict, Mapping, Optional, Sequence

import numpy as np

from pytwip.firmware import TRAJECTORIES, ffi, lib, parse_ctrl
from pytwip.metrics import DEFAULT_DIVERGE_POS_ERR_M, summarize

from .faults import FaultSchedule, FaultSpecError
from .rig import (BATCH_COLUMNS, HOLD_S, OUT_DTYPE, THETA0_RAD, Loop, RigError, RunLog,
                  board_config, board_params, boot_imu, level_calibrate, make_stand,
                  needs_boot)
from .world import N_ANCHORS, PROFILE_POPULATION, World, WorldError, resolve

PROFILES = ("paper", "realistic")


class BatchError(ValueError):
    """A batch could not be set up (bad parameter, firmware refused a value)."""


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
    timing: Dict[str, float]      #: CPU seconds of this process per part (with timing=)
    profile: str
    traj: str
    ctrl: str
    cpu_s: float = 0.0            #: CPU seconds of this process for the whole batch
    world: object = None          #: the hil_sim.world.World
    population: str = ""          #: the population the vehicles were drawn from

    @property
    def rtf(self) -> float:
        """Aggregate real-time factor: simulated vehicle-seconds per wall second."""
        return self.n * self.simulated_s / max(self.wall_s, 1e-12)

    @property
    def rtf_cpu(self) -> float:
        """Simulated vehicle-seconds per CPU second of this process (one core)."""
        return self.n * self.simulated_s / max(self.cpu_s, 1e-12)


def _fault_lists(faults, n: int) -> list:
    """``faults``: None, one list of specs for every vehicle, or n lists."""
    if faults is None:
        return [[] for _ in range(n)]
    faults = list(faults)
    per_vehicle = bool(faults) and all(isinstance(f, (list, tuple)) for f in faults)
    lists = faults if per_vehicle else [faults] * n
    if len(lists) != n:
        raise BatchError(f"faults: expected one list of specs or {n} lists")
    try:
        return [list(FaultSchedule.from_specs(fl, N_ANCHORS).faults) for fl in lists]
    except FaultSpecError as e:
        raise BatchError(str(e)) from None


def run_batch(traj: str = "circle", ctrl: str = "2S-B", n: Optional[int] = None,
              duration_s: Optional[float] = None, profile: str = "paper",
              seeds=None, plant: Optional[Mapping[str, object]] = None,
              sensor: Optional[Mapping[str, object]] = None,
              params: Optional[Mapping[str, object]] = None,
              hold_s: float = HOLD_S, theta0_rad: float = THETA0_RAD,
              plant_rate_hz: Optional[float] = None, plant_lag: Optional[str] = None,
              log_every: int = 1, progress=None, faults=None,
              columns: Optional[Sequence[str]] = BATCH_COLUMNS,
              timing: Optional[dict] = None, population: Optional[str] = None,
              start_tick: int = 0) -> BatchResult:
    """Run N closed-loop vehicles together; returns per-vehicle metrics.

    ``seeds``: N ints (default 0..N-1); ``n`` defaults to len(seeds). ``plant``
    / ``sensor`` / ``params``: name -> scalar or N values (plant parameters of
    :class:`PlantParams`; world parameters of ``hil_sim.world.PARAMS``;
    firmware parameter table names, written through the firmware's
    range-checked table: an out-of-range value raises :class:`BatchError`
    before anything runs). ``population``: the vehicles drawn from their seeds
    (``hil_sim.world.POPULATIONS``; default the profile's, as a single run; the
    names given in ``plant`` / ``sensor`` are not drawn). ``faults``: fault specs for every vehicle, or one
    list per vehicle. ``plant_rate_hz`` / ``plant_lag``: the integrator
    (default: the profile's, as a single run). ``log_every``: log decimation
    in ticks (metrics are computed from the decimated log); ``columns``: the
    log columns kept (default :data:`hil_sim.rig.BATCH_COLUMNS`; None: all of
    a single run's). ``progress``: optional callable(fraction), called every
    200 ticks. ``timing``: a dict that gets CPU seconds per part of the tick.
    ``start_tick``: every board's tick counter at the first tick (as
    ``run_sil``'s; docs/firmware.md, "Time: the tick policy").
    """
    t_wall0 = time.perf_counter()
    t_cpu0 = time.process_time()
    if traj not in TRAJECTORIES:
        raise BatchError(f"unknown trajectory {traj!r}; choose from {sorted(TRAJECTORIES)}")
    if profile not in PROFILES:
        raise BatchError(f"unknown profile {profile!r}; choose from {list(PROFILES)}")
    try:
        parse_ctrl(ctrl)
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
    try:
        vals = resolve(profile, n, sensor=sensor, plant=plant, seeds=seeds,
                       population=population)
        stand = make_stand(traj, ctrl, n, params, duration_s, hold_s, theta0_rad, profile=profile,
                           sensor=sensor)
        level_calibrate(stand, profile, seeds, vals, params)
    except (WorldError, RigError) as e:
        raise BatchError(str(e)) from None
    except Exception as e:           # the scratch firmware refused a parameter
        raise BatchError(f"controller {ctrl} / trajectory {traj}: {e}") from None
    fault_lists = _fault_lists(faults, n)

    # ---- the firmware instances, configured through the parameter table
    fws = ffi.new("twip_fw_t[]", n)
    cfg = ffi.new("twip_cfg_t *")
    lib.twip_cfg_defaults(cfg)
    idx: Dict[str, int] = {}
    val = ffi.new("float *")

    def pidx(name):
        if name not in idx:
            i = lib.twip_param_index(name.encode())
            if i < 0:
                raise BatchError(f"unknown firmware parameter {name!r}")
            idx[name] = i
        return idx[name]

    boards = []
    for i in range(n):
        fw = fws + i
        st = lib.twip_init(fw, cfg)
        if st != lib.TWIP_OK:
            raise BatchError(f"twip_init failed (status {st})")

        def write(name, value, fw=fw, i=i):
            st = lib.twip_param_write(fw, pidx(name), float(value))
            if st != lib.TWIP_OK:
                msg = ffi.string(lib.twip_status_str(st)).decode()
                raise BatchError(f"vehicle {i}: firmware refused {name}={value:g}: {msg} "
                                 f"(status {st})")

        def read(name, fw=fw):
            lib.twip_param_read(fw, pidx(name), val)
            return float(val[0])

        for name, value in board_params(vals, i, params).items():   # the board's, then the run's
            write(name, value)
        for name, value in stand.params(i).items():
            write(name, value)
        try:
            stand.check_vehicle(fw)
        except RigError as e:
            raise BatchError(str(e)) from None
        board = board_config(read)
        if needs_boot(read):       # the firmware's own IMU start-up, on the register model
            try:
                board = boot_imu(fw, board)
            except Exception as e:
                raise BatchError(f"vehicle {i}: IMU start-up failed: {e}") from None
        boards.append(board)
    try:
        world = World(profile, seeds, vals, boards, stand.state0(n), faults=fault_lists,
                      plant_rate_hz=plant_rate_hz, plant_lag=plant_lag, start_tick=start_tick)
    except WorldError as e:
        raise BatchError(str(e)) from None
    inputs = ffi.new("twip_inputs_t[]", n)
    outputs = ffi.new("twip_outputs_t[]", n)
    try:
        log = RunLog(world, fws, outputs, n, log_every=log_every, columns=columns,
                     capacity=(stand.n_hold + stand.n_run - 1) // log_every + 1)
    except ValueError as e:
        raise BatchError(str(e)) from None
    n_hold, n_run = stand.n_hold, stand.n_run
    n_ticks = n_hold + n_run
    check = None
    if progress is not None:
        def check(k, released):
            if k % 200 == 0:
                progress(k / n_ticks)
            return None
    t_setup = time.process_time() - t_cpu0
    loop = Loop(world, fws, inputs, outputs, n, log, timing=timing)
    err_ticks = np.zeros(n, dtype=np.int64)
    status_view = np.frombuffer(ffi.buffer(outputs), dtype=OUT_DTYPE)["status"]
    inner_step = loop.step

    def step_counting():
        if inner_step():
            err_ticks[:] += status_view != lib.TWIP_OK
    loop.step = step_counting
    loop.run(n_hold, n_run, stop_after_fall=False, check=check)
    dt = stand.dt
    t_m = time.process_time()
    L = log.columns(n_hold, dt)
    metrics = batch_metrics(L)
    metrics["seed"] = seeds.copy()
    metrics["arm_failed"] = loop.arm_failed
    metrics["fw_error_ticks"] = err_ticks
    # the wheel-floor contact over the run (docs/model.md §1.7; World.contact_summary)
    v = world.view
    metrics["slip_events"] = v["n_slip_events"].copy()
    metrics["liftoff_events"] = v["n_lift_events"].copy()
    metrics["max_slip_mps"] = v["max_slip_mps"].copy()
    metrics["min_load_n"] = np.where(np.isfinite(v["min_load_n"]), v["min_load_n"], np.nan)
    metrics["friction_work_j"] = v["fric_work_j"].copy()
    tm = dict(timing or {})
    tm["setup"] = t_setup
    tm["metrics"] = time.process_time() - t_m
    wall = time.perf_counter() - t_wall0
    cpu = time.process_time() - t_cpu0
    if progress is not None:
        progress(1.0)
    return BatchResult(metrics=metrics, log=L, n=n, seeds=seeds, simulated_s=n_ticks * dt,
                       run_s=n_run * dt, wall_s=wall, timing=tm, profile=profile, traj=traj,
                       ctrl=ctrl, cpu_s=cpu, world=world,
                       population=population or PROFILE_POPULATION[profile])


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
    rows = [summarize({k: v[i] for k, v in log.items()}, max_pos_err_m=max_pos_err_m,
                      figures=BATCH_SUMMARY_KEYS) for i in range(n)]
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
                  plant_rate_hz=plant_rate_hz, plant_lag=plant_lag, timing={})
    return {"sim_s": r.simulated_s * r.n, "ticks": r.n * int(round(r.simulated_s * 200.0)),
            "timing": r.timing, "cpu_s": r.cpu_s, "diverged": int(r.metrics["diverged"].sum())}


def _bench_warm(_=None) -> int:
    return os.getpid()


def measure_batch_rtf(ns=(1, 10, 100, 1000), profiles=("paper", "realistic"),
                      duration_s: float = 30.0, workers: Optional[int] = None,
                      traj: str = "circle", report=None,
                      plant_rate_hz: Optional[float] = None,
                      plant_lag: Optional[str] = None) -> list:
    """The aggregate real-time factor of the batch runner (tools/bench/batch_rtf.py,
    ``batch_rtf`` of ``pytwip bench --json``): for each profile and N, N vehicles of
    ``traj`` (2S-B) for ``duration_s`` split into one batch per worker process
    (the sweep's local engine), pool started beforehand. Returns one dict per
    (profile, N): wall_s, rtf (simulated vehicle-seconds incl. the hold / wall
    second), rtf_cpu (/ the busiest worker's CPU seconds) and us_per_vehicle_tick
    (CPU time per part, summed over workers). ``report(row)`` is called per row.
    The plant integrator defaults to the profile's (hil_sim.world.PLANT_INTEGRATOR)."""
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
