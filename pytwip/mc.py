"""``pytwip mc``: a population benchmark, N vehicles of a population on one path.

    pytwip mc --population default --path circle -n 500 [--seed0 0] [--profile realistic]
              [--controller 2S-B] [--push 3] [--out DIR] [-j N | --dask [--scheduler ADDR]]

Vehicle k (k = 0 .. N-1) is the single run ``pytwip sil --traj PATH --seed SEED0+k
--population POP --link none`` (its vehicle drawn from its seed, docs/model.md §5.11):
the N vehicles run through the batch runner (``hil_sim.batch.run_batch``) in
batches of :data:`BATCH_SIZE`, on the cores of this machine or on a Dask cluster.
Every per-vehicle figure is computed with ``pytwip.metrics`` on the vehicle's own
200 Hz log (:func:`vehicle_figures`); the population figures are nearest-rank
percentiles (p50, p95, p99, max) over all N vehicles, a fallen vehicle included
with the figures its log gives (a figure that does not exist, e.g. "not back after
the push", counts as +inf). The issue's targets for the chosen population and
path (:data:`TARGETS`) are checked against those percentiles, PASS or FAIL each.

``--push J``: each vehicle is shoved once by a horizontal impulse of J N s at its
CoM, at a time drawn uniformly in [3 s, T - 3 s] after release (T the run's
length) and in a direction drawn uniformly in [0, 2 pi) relative to the vehicle's
heading, both from the vehicle's seed (a stream of its own, :data:`PUSH_STREAM`).
The plant rolls without slipping (docs/model.md §1.6): the wheels' contact takes
the lateral part of the impulse, so the world's ``push`` fault carries its forward
component J cos(direction). "Back within 0.15 m": :func:`pytwip.metrics.back_within`,
the time from the push until the distance to the reference is below 0.15 m for
good (every later sample, to the end of the run); a vehicle is back if that time
is at most :data:`PUSH_BACK_S` (2 s, so at least 1 s of the stay is seen).

Peak wheel speed: the motor shafts' speed at the wheel (``pytwip.metrics.wheel_rates``,
each wheel's rolling rate less the body's pitch rate) as a fraction of the
gearmotor's free run (:data:`MOTOR_FREE_RUN_RADPS`, a Pololu 37D 30:1 at 12 V).
Columns or batch metrics whose names contain one of :data:`EXTRA_PATTERNS` (the
slip, lift-off, current ... of the motor and contact models, when the world logs
them) are picked up as ``peak_<name>`` figures of their own.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence

import numpy as np

from hil_sim.batch import run_batch
from hil_sim.rig import ALL_COLUMNS, BATCH_COLUMNS, RigError, make_stand
from hil_sim.world import (FELL_RAD, POPULATIONS, PROFILE_POPULATION, WorldError, drawn_names,
                           overridden)
from pytwip import engines
from pytwip.firmware import TRAJECTORIES, parse_ctrl
from pytwip.metrics import (back_within, json_safe, peak_abs, rms, tilt_estimate_error,
                            wheel_rates)

#: the gearmotor's free-run speed at the wheel [rad/s]: Pololu 37D 30:1 at 12 V
MOTOR_FREE_RUN_RADPS = 34.6
#: the issue's windows (s after release): RMS per axis after 5 s; max |theta|
#: after 3.5 s (the paper's experiment) and after 2 s (the release transient over)
RMS_FROM_S = 5.0
TILT_FROM_S = (3.5, 2.0)
#: the tilt estimate's error est_theta - theta is measured after the release
#: transient, from this time on [s]
TILT_EST_FROM_S = 2.0
#: the push: drawn from the vehicle's seed on its own stream; at least this far
#: from the release and from the end of the run [s]
PUSH_STREAM = 0x505553           # "PUS"
PUSH_MARGIN_S = 3.0
PUSH_BAND_M = 0.15
PUSH_BACK_S = 2.0
#: vehicles per batch (one task of an engine; a batch keeps its logs in memory,
#: about 0.9 MB per vehicle for a 48 s hexagon)
BATCH_SIZE = 50
#: a log column or batch metric whose name holds one of these is a figure too
EXTRA_PATTERNS = ("slip", "lift", "current", "spin", "duty", "wheel_speed", "batt")
ENGINES = engines.ENGINES


class McError(ValueError):
    """A bad mc request (population, path, controller, N, push ...)."""


def extra_columns() -> tuple:
    """The world's log columns that match :data:`EXTRA_PATTERNS` (none before the
    motor and contact models log theirs)."""
    return tuple(c for c in ALL_COLUMNS
                 if c not in BATCH_COLUMNS and any(p in c for p in EXTRA_PATTERNS))


MC_COLUMNS = BATCH_COLUMNS + ("v_mps", "w_radps", "theta_rate_radps")


# ----------------------------------------------------------------- per vehicle
def push_plan(seed: int, duration_s: float, impulse_ns: float):
    """(time [s], direction [rad], forward impulse [N s]) of the vehicle's push."""
    if duration_s <= 2 * PUSH_MARGIN_S:
        raise McError(f"--push needs a run longer than {2 * PUSH_MARGIN_S:g} s")
    s = int(seed)
    rng = np.random.default_rng(np.random.SeedSequence(
        [s & 0xFFFFFFFF, (s >> 32) & 0xFFFFFFFF, PUSH_STREAM]))
    t = float(PUSH_MARGIN_S + (duration_s - 2 * PUSH_MARGIN_S) * rng.random())
    psi = float(2.0 * math.pi * rng.random())
    return t, psi, float(impulse_ns * math.cos(psi))


def vehicle_figures(log: Mapping[str, np.ndarray], *, r_l_m: float, r_r_m: float, d_m: float,
                    push_t_s: Optional[float] = None) -> Dict[str, float]:
    """The figures of one vehicle's log (t >= 0 is the run; pytwip.metrics)."""
    t = np.asarray(log["t_s"], dtype=float)
    dx = log["x_m"] - log["ref_x_m"]
    dy = log["y_m"] - log["ref_y_m"]
    th = log["theta_rad"]
    out = {"rms_x_5s_m": rms(t, dx, RMS_FROM_S), "rms_y_5s_m": rms(t, dy, RMS_FROM_S)}
    with np.errstate(invalid="ignore"):
        down = (t >= 0) & ~(np.abs(th) <= FELL_RAD)          # past pi/2, or not a number
    out["fell_at_s"] = float(t[np.argmax(down)]) if down.any() else math.nan
    for t0 in TILT_FROM_S:
        out[f"max_tilt_{t0:g}s_rad".replace(".", "p")] = peak_abs(t, th, t0)
    if "est_theta_rad" in log:
        out["tilt_est_rms_rad"], out["tilt_est_max_rad"] = tilt_estimate_error(
            t, log["est_theta_rad"], th, TILT_EST_FROM_S)
    wl, wr = wheel_rates(log["v_mps"], log["w_radps"], log["theta_rate_radps"], r_l_m, r_r_m,
                         d_m)
    out["peak_wheel_frac"] = max(peak_abs(t, wl), peak_abs(t, wr)) / MOTOR_FREE_RUN_RADPS
    if push_t_s is not None:
        out["push_back_s"] = back_within(t, np.hypot(dx, dy), push_t_s, PUSH_BAND_M)
    for c in extra_columns():
        if c in log:
            out["peak_" + c] = peak_abs(t, log[c])
    return out


def run_task(task: dict) -> dict:
    """One batch (in a worker): per-vehicle figures, the drawn vehicle, timing."""
    t0 = time.perf_counter()
    seeds = list(task["seeds"])
    faults = None
    pushes = None
    if task["push_ns"]:
        pushes = [push_plan(s, task["duration_s"], task["push_ns"]) for s in seeds]
        faults = [[f"push@{p[0]!r}:{p[2]!r}"] for p in pushes]
    res = run_batch(task["traj"], task["ctrl"], seeds=seeds, duration_s=task["duration_s"],
                    profile=task["profile"], population=task["population"],
                    plant=task["plant"], sensor=task["sensor"], params=task["params"],
                    faults=faults, columns=MC_COLUMNS + extra_columns())
    vals = res.world.vals
    n = res.n
    rows = []
    for i in range(n):
        log = {k: v[i] for k, v in res.log.items()}
        r = float(vals["plant.r"][i])
        rl = r * float(vals["wheel.radius_scale_l"][i]) if "wheel.radius_scale_l" in vals else r
        rr = r * float(vals["wheel.radius_scale_r"][i]) if "wheel.radius_scale_r" in vals else r
        rows.append(vehicle_figures(log, r_l_m=rl, r_r_m=rr, d_m=float(vals["plant.D"][i]),
                                    push_t_s=pushes[i][0] if pushes else None))
    out: Dict[str, np.ndarray] = {k: np.array([row[k] for row in rows], dtype=float)
                                  for k in rows[0]}
    m = res.metrics
    out["seed"] = np.asarray(seeds, dtype=np.int64)
    out["fell"] = np.isfinite(out["fell_at_s"])
    out["diverged"] = np.asarray(m["diverged"], dtype=bool)
    out["arm_failed"] = np.asarray(m["arm_failed"], dtype=bool)
    for k, v in m.items():
        numeric = np.asarray(v).dtype.kind in "fiub"
        if k not in out and numeric and any(p in k for p in EXTRA_PATTERNS):
            out[k if k.startswith("peak_") else "peak_" + k] = np.asarray(v, dtype=float)
    if pushes:
        out["push_t_s"] = np.array([p[0] for p in pushes])
        out["push_dir_rad"] = np.array([p[1] for p in pushes])
        out["push_fwd_ns"] = np.array([p[2] for p in pushes])
    for name in task["drawn"]:
        out["vehicle." + name] = np.asarray(vals[name], dtype=float).copy()
    out["_sim_s"] = res.simulated_s * n
    out["_run_s"] = res.run_s
    out["_wall_s"] = time.perf_counter() - t0
    return out


# ----------------------------------------------------------------- engines
def _local(tasks, jobs, progress):
    for r in engines.run_local(run_task, tasks, jobs):
        progress(len(r["seed"]))
        yield r


def _dask(tasks, jobs, address, progress):
    for r in engines.run_dask(run_task, tasks, jobs, address, McError, "--dask"):
        progress(len(r["seed"]))
        yield r


def check_engine(engine: str) -> None:
    """Refuse --dask when dask's scheduler is not installed (before anything runs)."""
    if engine not in ENGINES:
        raise McError(f"unknown engine {engine!r}")
    if engine == "dask":
        engines.require_dask(McError, "--dask")


# ----------------------------------------------------------------- the population
@dataclass
class McResult:
    population: str
    traj: str
    ctrl: str
    profile: str
    n: int
    seed0: int
    push_ns: float
    duration_s: float
    figures: Dict[str, np.ndarray]      #: per vehicle, sorted by seed
    drawn: List[str]
    wall_s: float
    sim_s: float
    engine: str = "local"
    jobs: int = 1
    overrides: dict = field(default_factory=dict)


def run_duration_s(traj: str, ctrl: str, params=None) -> float:
    """The run's length (s after release) the firmware gives the path (the batch's default)."""
    try:
        return float(make_stand(traj, ctrl, 1, params, None).duration_s)
    except (RigError, ValueError) as e:
        raise McError(f"{traj} / {ctrl}: {e}") from None


def run_mc(population: Optional[str] = None, traj: str = "circle", n: int = 500, seed0: int = 0,
           profile: str = "realistic", ctrl: str = "2S-B", push_ns: float = 0.0,
           duration_s: Optional[float] = None, jobs: Optional[int] = None,
           engine: str = "local", address: Optional[str] = None,
           plant: Optional[Mapping[str, float]] = None,
           sensor: Optional[Mapping[str, float]] = None,
           params: Optional[Mapping[str, float]] = None, progress=None,
           batch_size: int = BATCH_SIZE) -> McResult:
    """N vehicles (seeds seed0 .. seed0+N-1) of ``population`` (default the
    profile's) on ``traj``; returns their figures (see the module docstring)."""
    t0 = time.perf_counter()
    pop = population or PROFILE_POPULATION.get(profile, "")
    if pop not in POPULATIONS:
        raise McError(f"unknown population {pop!r}; choose from {list(POPULATIONS)}")
    if traj not in TRAJECTORIES:
        raise McError(f"unknown path {traj!r}; choose from {sorted(TRAJECTORIES)}")
    try:
        parse_ctrl(ctrl)
    except ValueError as e:
        raise McError(str(e)) from None
    if n < 1:
        raise McError("-n must be >= 1")
    if push_ns < 0 or not math.isfinite(push_ns):
        raise McError("--push must be a finite impulse >= 0 [N s]")
    try:
        skip = overridden(sensor, plant)
    except WorldError as e:
        raise McError(str(e)) from None
    drawn = drawn_names(pop, skip)
    if duration_s is None:
        duration_s = run_duration_s(traj, ctrl, params)
    if push_ns:
        push_plan(seed0, duration_s, push_ns)          # refuses a run too short for a push
    seeds = np.arange(seed0, seed0 + n, dtype=np.int64)
    tasks = [{"traj": traj, "ctrl": ctrl, "profile": profile, "population": pop,
              "seeds": seeds[a:a + batch_size].tolist(), "duration_s": duration_s,
              "push_ns": push_ns, "plant": plant, "sensor": sensor, "params": params,
              "drawn": drawn} for a in range(0, n, batch_size)]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    check_engine(engine)
    report = progress or (lambda k: None)
    parts = list(_local(tasks, jobs, report) if engine == "local"
                 else _dask(tasks, jobs, address, report))
    parts.sort(key=lambda p: int(p["seed"][0]))
    keys = [k for k in parts[0] if not k.startswith("_")]
    figs = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in keys}
    return McResult(population=pop, traj=traj, ctrl=ctrl, profile=profile, n=n, seed0=seed0,
                    push_ns=push_ns, duration_s=float(duration_s), figures=figs, drawn=drawn,
                    wall_s=time.perf_counter() - t0, sim_s=float(sum(p["_sim_s"] for p in parts)),
                    engine=engine, jobs=jobs,
                    overrides={"plant": dict(plant or {}), "sensor": dict(sensor or {}),
                               "params": dict(params or {})})


# ----------------------------------------------------------------- percentiles and targets
PERCENTILES = (50, 95, 99, 100)
_DEG = 180.0 / math.pi
#: the percentile table's rows: (figure, label, unit, display scale)
ROWS = (
    ("rms_x_5s_m", f"RMS x - x_r after {RMS_FROM_S:g} s", "m", 1.0),
    ("rms_y_5s_m", f"RMS y - y_r after {RMS_FROM_S:g} s", "m", 1.0),
    ("max_tilt_3p5s_rad", f"max |theta| after {TILT_FROM_S[0]:g} s", "deg", _DEG),
    ("max_tilt_2s_rad", f"max |theta| after {TILT_FROM_S[1]:g} s", "deg", _DEG),
    ("tilt_est_rms_rad", f"RMS tilt-estimate error after {TILT_EST_FROM_S:g} s", "deg", _DEG),
    ("tilt_est_max_rad", f"max |tilt-estimate error| after {TILT_EST_FROM_S:g} s", "deg", _DEG),
    ("peak_wheel_frac", f"peak wheel speed / free run ({MOTOR_FREE_RUN_RADPS:g} rad/s)", "1", 1.0),
    ("push_back_s", f"back within {PUSH_BAND_M:g} m after the push", "s", 1.0),
)


def percentile(a, q: float) -> float:
    """Nearest-rank percentile q (0 < q <= 100) of ``a``; NaN counts as +inf (a
    figure that does not exist is a failure, not left out)."""
    a = np.sort(np.where(np.isnan(np.asarray(a, dtype=float)), np.inf, a))
    if a.size == 0:
        return math.nan
    k = max(1, int(math.ceil(q / 100.0 * a.size)))
    return float(a[k - 1])


def table_rows(figs: Mapping[str, np.ndarray]) -> List[dict]:
    """The percentile table: one dict per figure present (ROWS, then any
    ``peak_*`` extra figure)."""
    rows = [r for r in ROWS if r[0] in figs]
    known = {r[0] for r in ROWS}
    rows += [(k, "peak |" + k[5:] + "|", "", 1.0) for k in figs
             if k.startswith("peak_") and k not in known]
    out = []
    for key, label, unit, scale in rows:
        out.append({"key": key, "label": label, "unit": unit, "scale": scale,
                    **{f"p{q}" if q < 100 else "max": _strict(percentile(figs[key], q))
                       for q in PERCENTILES}})
    return out


@dataclass(frozen=True)
class Target:
    """One of the issue's targets: ``stat`` of figure ``key`` <= ``bound``.
    stat: ``count`` (vehicles where the boolean figure is true), ``p95``,
    ``p99``, ``max``; ``n_ref``: the population size the issue asks for;
    ``match``: the figure is the first whose name holds this text (a model's
    column that may not exist yet: NOT MEASURED until it does)."""

    what: str
    key: str
    stat: str
    bound: float
    unit: str = ""
    scale: float = 1.0
    n_ref: int = 500
    match: str = ""


def _falls(n_ref=500):
    return Target(f"falls (0 of {n_ref})", "fell", "count", 0, "vehicles", n_ref=n_ref)


def _rms(axis, bound):
    return Target(f"p95 RMS {axis} - {axis}_r after {RMS_FROM_S:g} s <= {bound:g} m",
                  f"rms_{axis}_5s_m", "p95", bound, "m")


#: the issue's targets (2S-B, realistic): (population, path, pushed) -> targets
TARGETS: Dict[tuple, tuple] = {
    ("default", "circle", False): (
        _falls(), _rms("x", 0.05), _rms("y", 0.05),
        Target("p95 max |theta| after 3.5 s <= 1.5 deg", "max_tilt_3p5s_rad", "p95",
               math.radians(1.5), "deg", _DEG)),
    ("default", "hexagon", False): (
        _falls(),
        Target("p99 max |theta| after 2 s <= 15 deg", "max_tilt_2s_rad", "p99",
               math.radians(15.0), "deg", _DEG),
        Target("no lift-off", "", "count", 0, "vehicles", match="lift"),
        Target("peak wheel speed <= 90 % of free run (every vehicle)", "peak_wheel_frac",
               "max", 0.9, "1"),
        _rms("x", 0.08), _rms("y", 0.08)),
    ("default", "trifolium", False): (_falls(), _rms("x", 0.08), _rms("y", 0.08)),
    ("stress", "circle", False): (_falls(),),
    ("stress", "hexagon", False): (_falls(),),
    ("default", "circle", True): (
        _falls(200),
        Target(f"every vehicle back within {PUSH_BAND_M:g} m within {PUSH_BACK_S:g} s of the "
               f"push", "push_back_s", "max", PUSH_BACK_S, "s", n_ref=200)),
}


def check_targets(targets: Sequence[Target], figs: Mapping[str, np.ndarray], n: int) -> List[dict]:
    """PASS / FAIL (or NOT MEASURED) of each target on the figures."""
    out = []
    for tg in targets:
        key = tg.key
        if tg.match:
            key = next((k for k in figs if tg.match in k), "")
        row = {"target": tg.what, "figure": key or None, "stat": tg.stat, "bound": tg.bound,
               "unit": tg.unit, "n": n, "n_ref": tg.n_ref}
        if not key or key not in figs:
            row.update(measured=None, verdict="NOT MEASURED",
                       note=f"no figure matching {tg.match or tg.key!r} in this world")
            out.append(row)
            continue
        a = np.asarray(figs[key], dtype=float)
        if tg.stat == "count":
            with np.errstate(invalid="ignore"):
                measured = float(np.sum(~(a <= 0)))       # true / positive / NaN counts
        elif tg.stat == "max":
            measured = percentile(a, 100)
        else:
            measured = percentile(a, float(tg.stat[1:]))
        ok = measured <= tg.bound
        row.update(measured=_strict(measured), verdict="PASS" if ok else "FAIL",
                   note="" if n >= tg.n_ref else f"N = {n} < the {tg.n_ref} the target asks for")
        out.append(row)
    return out


def targets_for(res: McResult) -> Sequence[Target]:
    if res.profile != "realistic" or res.ctrl != "2S-B":
        return ()
    return TARGETS.get((res.population, res.traj, bool(res.push_ns)), ())


# ----------------------------------------------------------------- the report
def git_revision() -> Optional[str]:
    """The checkout's commit (``+dirty`` with uncommitted changes), or None."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() + ("+dirty" if dirty else "")


def build_report(res: McResult, command: str, revision: Optional[str]) -> dict:
    """The report (report.json): the command, the revision, the table, the falls, the targets."""
    f = res.figures
    falls = [{"seed": int(s), "at_s": float(t)} for s, t, fl in
             zip(f["seed"], f["fell_at_s"], f["fell"]) if fl]
    return json_safe({
        "command": command, "revision": revision,
        "population": res.population, "path": res.traj, "controller": res.ctrl,
        "profile": res.profile, "n": res.n, "seed0": res.seed0, "push_ns": res.push_ns,
        "duration_s": res.duration_s, "drawn": res.drawn, "overrides": res.overrides,
        "population_table": [{"name": d.name, "lo": d.lo, "hi": d.hi, "relative": d.rel,
                              "corner": d.corner, "why": d.why}
                             for d in POPULATIONS[res.population]],
        "percentile_method": "nearest rank over all N vehicles; a missing figure counts as +inf",
        "table": table_rows(f),
        "n_upright": int(np.sum(~f["fell"])),
        "table_upright": table_rows({k: np.asarray(v)[~f["fell"]] for k, v in f.items()}),
        "falls": falls, "n_falls": len(falls), "n_diverged": int(np.sum(f["diverged"])),
        "n_arm_failed": int(np.sum(f["arm_failed"])),
        "targets": check_targets(targets_for(res), f, res.n),
        "wall_s": res.wall_s, "simulated_vehicle_s": res.sim_s,
        "engine": res.engine, "jobs": res.jobs,
    })


def _strict(v):
    """A float for report.json: +-inf as the strings "inf" / "-inf" (strict JSON)."""
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def _fmt(v, scale=1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, str):
        return v
    return f"{v * scale:.4g}"


def _table_lines(rows, markdown: bool) -> List[str]:
    L = ["", "| figure | unit | p50 | p95 | p99 | max |", "|---|---|---|---|---|---|"] \
        if markdown else [f"  {'':<52}" + "".join(f"{c:>10}" for c in ("p50", "p95", "p99", "max"))]
    for r in rows:
        vals = [_fmt(r[k], r["scale"]) for k in ("p50", "p95", "p99", "max")]
        if markdown:
            L.append(f"| {r['label']} | {r['unit']} | " + " | ".join(vals) + " |")
        else:
            L.append(f"  {r['label'] + (' [' + r['unit'] + ']' if r['unit'] else ''):<52}"
                     + "".join(f"{v:>10}" for v in vals))
    return L


def format_report(rep: dict, markdown: bool = False) -> str:
    """The report as text (the terminal) or markdown (report.md)."""
    L = []
    h = "## " if markdown else ""
    title = (f"pytwip mc: {rep['n']} vehicles of population {rep['population']} on "
             f"{rep['path']}, {rep['controller']}, {rep['profile']} profile, seeds "
             f"{rep['seed0']}..{rep['seed0'] + rep['n'] - 1}"
             + (f", a {rep['push_ns']:g} N s push each" if rep["push_ns"] else ""))
    L.append(("# " if markdown else "") + title)
    if markdown:
        L += ["", f"Command: `{rep['command']}`", "", f"Revision: `{rep['revision']}`", ""]
        L.append(f"Drawn per vehicle: {', '.join(rep['drawn']) or 'nothing (nominal)'}; "
                 f"run length {rep['duration_s']:g} s after release.")
        L.append("")
    L.append(f"{h}Percentiles ({rep['percentile_method']})")
    L += _table_lines(rep["table"], markdown)
    if rep["n_falls"] and rep["n_upright"]:
        L.append("")
        L.append(f"{h}The same over the {rep['n_upright']} vehicles that did not fall "
                 f"(information only: the targets count every vehicle)")
        L += _table_lines(rep["table_upright"], markdown)
    L.append("")
    falls = rep["falls"]
    fell = ", ".join(f"seed {x['seed']} at {_fmt(x['at_s'])} s" for x in falls[:50])
    L.append(f"{h}Falls: {len(falls)} of {rep['n']}" + (f": {fell}" if falls else "")
             + (", ..." if len(falls) > 50 else ""))
    L.append(f"  diverged (fell or > 2 m from the path): {rep['n_diverged']}; never armed: "
             f"{rep['n_arm_failed']}")
    L.append("")
    tg = rep["targets"]
    if not tg:
        L.append(f"{h}Targets: none for population {rep['population']} on {rep['path']} "
                 f"with {rep['controller']} in the {rep['profile']} profile"
                 + (" with a push" if rep["push_ns"] else ""))
    else:
        L.append(f"{h}Targets (issue 15)")
        if markdown:
            L += ["", "| target | measured | verdict | note |", "|---|---|---|---|"]
        for t in tg:
            scale = _DEG if t["unit"] == "deg" else 1.0
            m = _fmt(t["measured"], scale) + (f" {t['unit']}" if isinstance(t["measured"], float)
                                              else "")
            if markdown:
                L.append(f"| {t['target']} | {m} | {t['verdict']} | {t['note']} |")
            else:
                L.append(f"  {t['verdict']:<13}{t['target']:<64} measured {m}"
                         + (f"  ({t['note']})" if t["note"] else ""))
    L.append("")
    L.append(f"wall {rep['wall_s']:.1f} s for {rep['simulated_vehicle_s']:.0f} simulated "
             f"vehicle-seconds ({rep['engine']}, {rep['jobs']} worker(s))")
    return "\n".join(L)


def write_vehicles_csv(figs: Mapping[str, np.ndarray], path: Path) -> None:
    keys = ["seed"] + [k for k in figs if k != "seed"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for i in range(len(figs["seed"])):
            w.writerow([repr(float(figs[k][i])) if figs[k].dtype.kind == "f" else
                        int(figs[k][i]) for k in keys])


def write_report(res: McResult, rep: dict, out: Path, plots: bool = True) -> List[str]:
    """report.json, report.md, vehicles.csv and (plots) hist.png, cdf.png in ``out``."""
    out = Path(out)
    (out / "report.json").write_text(json.dumps(rep, indent=2) + "\n")
    (out / "report.md").write_text(format_report(rep, markdown=True) + "\n")
    write_vehicles_csv(res.figures, out / "vehicles.csv")
    names = ["report.json", "report.md", "vehicles.csv"]
    if plots:
        # LAZY: matplotlib loads only when the figures are drawn
        from pytwip.plots_mc import plot_mc
        names += plot_mc(res.figures, rep["table"], out, title=format_report(rep).splitlines()[0])
    return names


def command_line(argv: Optional[Sequence[str]] = None) -> str:
    """The exact command line (``pytwip mc ...``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return "pytwip " + " ".join(shlex.quote(a) for a in args)
