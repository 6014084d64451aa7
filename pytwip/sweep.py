"""``pytwip sweep STUDY.toml``: Monte Carlo studies on the batch runner.

A study file (TOML, read with :mod:`tomllib`; ``tomli`` on Python 3.10) says which
controllers and trajectories to run, how many runs, which parameters vary and how::

    [study]
    name = "mass"                 # optional; the output directory's default name
    profile = "realistic"         # paper | realistic (hil_sim.batch)
    controllers = ["2S-B"]
    trajectories = ["circle", "hexagon"]
    runs = 100                    # runs per controller x trajectory (x grid point)
    seed = 1                      # master seed: run seeds and parameter draws
    duration_s = 30.0             # optional, default: the trajectory's (run_sil's)
    batch_size = 250              # optional: vehicles per batch (one task of the engine)
    log_every = 1                 # optional: log decimation of the metrics (ticks; 1: every
                                  # tick, so that `pytwip sil` reproduces a row's figures)
    plant_rate_hz = 200.0         # optional: the plant's RK4 rate (default: the profile's,
                                  # hil_sim.world.PLANT_INTEGRATOR; docs/performance.md)
    plant_lag = "exact"           # optional: motor lag exact at the RK4 stages, or "step"
    population = "default"        # optional: the vehicles drawn per seed (hil_sim.world.
                                  # POPULATIONS; default the profile's, docs/model.md §5.11);
                                  # a varied or fixed name is not drawn

    [fixed]                       # optional constant overrides
    "act.lag_s" = 0.015

    [vary.m]                      # plant parameter (hil_sim.plant.PlantParams)
    dist = "uniform"
    low = 0.7
    high = 1.3
    relative = true               # x the nominal value (m = 2.0 kg)

    [vary."uwb.sigma_m"]          # world parameter (hil_sim.world.PARAMS, docs/model.md §5)
    dist = "normal"
    mean = 0.1
    sd = 0.02
    min = 0.0                     # optional clip (normal only)

    [vary.CTRL_TAU_MAX]           # firmware parameter (its range-checked table)
    dist = "choice"
    values = [0.6, 0.8]

    [vary."bump.impulse_ns"]
    dist = "grid"                 # every value, each with `runs` runs
    values = [0.0, 0.05, 0.1]

Names: a :class:`~hil_sim.plant.PlantParams` field is a plant parameter, a
dotted ``uwb.* / act.* / imu.* / bump.* / fault.*`` name a world parameter,
an upper-case name a firmware parameter. Every drawn firmware value is
checked against the firmware's parameter table (type, min, max) before
anything runs; the batch then writes it through ``twip_param_write``.

Engines: ``local`` (default) runs the batches in worker processes on every
core of this machine (``concurrent.futures``); ``dask`` submits them to a
Dask distributed cluster: a ``LocalCluster`` started for the study, or an
existing scheduler (``--address tcp://host:8786``; its workers need this
package installed, the same version). Results do not depend on the engine
or the batch size: run k is seeded by the study, and a vehicle in a batch
is the same run as a batch of one.

Outputs in ``--out DIR``: ``results.parquet`` (pyarrow installed) or
``results.csv`` with one row per run (inputs and metrics), ``study.json``
(the study, timing, success rates) and plots (``success.png``,
``errors.png``, ``sensitivity.png``).
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np

from hil_sim.batch import run_batch
from hil_sim.world import (PAPER_OK, PARAMS, PLANT_LAGS, POPULATIONS, PROFILE_POPULATION,
                           WorldError, canonical, sensor_names,
                           uwb_period_ticks)
from hil_sim.plant import PlantParams
from pytwip import engines
from pytwip.cliutil import progress as _progress
from pytwip.firmware import TRAJECTORIES, Firmware, parse_ctrl
from pytwip.limits import MAX_DURATION_S, MAX_STUDY_FILE_BYTES, read_capped
from pytwip.metrics import STEADY_FROM_S, json_safe

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, from PyPI (a dependency on < 3.11)
    import tomli as tomllib

DISTS = ("uniform", "normal", "choice", "grid")
ENGINES = engines.ENGINES
STUDY_KEYS = {"name", "profile", "controllers", "trajectories", "runs", "seed", "duration_s",
              "batch_size", "log_every", "plant_rate_hz", "plant_lag", "population"}
#: metric columns of the result file (hil_sim.batch.batch_metrics)
METRIC_COLUMNS = ("success", "diverged", "diverged_at_s", "arm_failed", "tilt_settling_s",
                  "tilt_settling_1p5deg_s", "ex_settling_s", "ey_settling_s", "rms_x_m", "rms_y_m",
                  "rms_pos_m", "rms_x_full_m", "rms_y_full_m", "rms_pos_full_m", "steady_rms_x_m",
                  "steady_rms_y_m", "steady_rms_pos_m", "steady_max_abs_tilt_rad", "max_pos_err_m",
                  "max_abs_tilt_rad", "peak_tau_l_nm", "peak_tau_r_nm", "fw_error_ticks")
INPUT_COLUMNS = ("run", "controller", "trajectory", "profile", "seed", "duration_s")


class StudyError(ValueError):
    """A malformed study file or a value the firmware/world would refuse."""


@dataclass
class Vary:
    name: str
    kind: str                     # plant | sensor | param
    dist: str
    spec: dict


@dataclass
class Study:
    name: str
    profile: str
    controllers: List[str]
    trajectories: List[str]
    runs: int
    seed: int
    duration_s: Optional[float]
    batch_size: int
    log_every: int
    plant_rate_hz: Optional[float] = None
    plant_lag: Optional[str] = None
    fixed: Dict[str, float] = field(default_factory=dict)
    vary: List[Vary] = field(default_factory=list)
    source: Optional[str] = None
    population: Optional[str] = None


# ----------------------------------------------------------------- parsing
def _kind(name: str) -> str:
    if name in PlantParams.field_names():
        return "plant"
    if "." in name:
        try:
            canonical(name)
        except WorldError:
            raise StudyError(f"unknown world parameter {name!r}; valid: "
                             f"{', '.join(sensor_names())}") from None
        return "sensor"
    if name.upper() == name:
        if name not in _param_table():
            raise StudyError(f"unknown firmware parameter {name!r} (see `pytwip params`)")
        return "param"
    raise StudyError(f"unknown parameter {name!r}: not a plant parameter "
                     f"({', '.join(PlantParams.field_names())}), a dotted world parameter "
                     f"(uwb.sigma_m, ...) or an upper-case firmware parameter (CTRL_TAU_MAX, ...)")


_TABLE = None


def _param_table() -> dict:
    global _TABLE
    if _TABLE is None:
        _TABLE = {r["name"]: r for r in Firmware.param_table()}
    return _TABLE


def _num(where: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise StudyError(f"{where} must be a finite number, got {v!r}")
    return float(v)


def _check_vary(name: str, spec) -> Vary:
    where = f"[vary.{name}]"
    if not isinstance(spec, dict):
        raise StudyError(f"{where} must be a table (dist = ..., ...)")
    dist = spec.get("dist")
    if dist not in DISTS:
        raise StudyError(f"{where}: dist must be one of {', '.join(DISTS)}, got {dist!r}")
    allowed = {"uniform": {"dist", "low", "high", "relative"},
               "normal": {"dist", "mean", "sd", "relative", "min", "max"},
               "choice": {"dist", "values", "relative"},
               "grid": {"dist", "values", "relative"}}[dist]
    extra = set(spec) - allowed
    if extra:
        raise StudyError(f"{where}: unknown key(s) {sorted(extra)} for dist {dist!r} "
                         f"(allowed: {sorted(allowed)})")
    clean = {"relative": bool(spec.get("relative", False))}
    if "relative" in spec and not isinstance(spec["relative"], bool):
        raise StudyError(f"{where}: relative must be true or false")
    if dist == "uniform":
        for k in ("low", "high"):
            if k not in spec:
                raise StudyError(f"{where}: uniform needs low and high")
            clean[k] = _num(f"{where} {k}", spec[k])
        if clean["low"] > clean["high"]:
            raise StudyError(f"{where}: low ({clean['low']}) > high ({clean['high']})")
    elif dist == "normal":
        for k in ("mean", "sd"):
            if k not in spec:
                raise StudyError(f"{where}: normal needs mean and sd")
            clean[k] = _num(f"{where} {k}", spec[k])
        if clean["sd"] < 0:
            raise StudyError(f"{where}: sd must be >= 0")
        for k in ("min", "max"):
            if k in spec:
                clean[k] = _num(f"{where} {k}", spec[k])
    else:
        vals = spec.get("values")
        if not isinstance(vals, list) or not vals:
            raise StudyError(f"{where}: {dist} needs a non-empty list `values`")
        clean["values"] = [_num(f"{where} values[{i}]", v) for i, v in enumerate(vals)]
    return Vary(name=name, kind=_kind(name), dist=dist, spec=clean)


def parse_study(text: str, source: Optional[str] = None) -> Study:
    """Parse and validate a study (TOML text); :class:`StudyError` on anything wrong."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"{source or 'study'}: not valid TOML: {e}") from None
    extra = set(doc) - {"study", "vary", "fixed"}
    if extra:
        raise StudyError(f"unknown top-level table(s) {sorted(extra)}; expected [study], "
                         f"[vary.NAME] and [fixed]")
    st = doc.get("study")
    if not isinstance(st, dict):
        raise StudyError("the study file needs a [study] table")
    bad = set(st) - STUDY_KEYS
    if bad:
        raise StudyError(f"[study]: unknown key(s) {sorted(bad)}; allowed: {sorted(STUDY_KEYS)}")
    profile = st.get("profile", "paper")
    if profile not in ("paper", "realistic"):
        raise StudyError(f"[study] profile must be 'paper' or 'realistic', got {profile!r}")
    ctrls = st.get("controllers", ["2S-B"])
    trajs = st.get("trajectories", ["circle"])
    for key, vals in (("controllers", ctrls), ("trajectories", trajs)):
        if not isinstance(vals, list) or not vals or not all(isinstance(v, str) for v in vals):
            raise StudyError(f"[study] {key} must be a non-empty list of strings")
    for c in ctrls:
        try:
            parse_ctrl(c)
        except ValueError as e:
            raise StudyError(f"[study] controllers: {e}") from None
    for t in trajs:
        if t not in TRAJECTORIES:
            raise StudyError(f"[study] trajectories: unknown {t!r}; choose from {sorted(TRAJECTORIES)}")

    def posint(key, default):
        v = st.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise StudyError(f"[study] {key} must be a positive integer, got {v!r}")
        return v

    if "runs" not in st:
        raise StudyError("[study] needs runs (runs per controller x trajectory)")
    runs = posint("runs", 1)
    seed = st.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"[study] seed must be an integer >= 0, got {seed!r}")
    dur = st.get("duration_s")
    if dur is not None:
        dur = _num("[study] duration_s", dur)
        if dur <= 0:
            raise StudyError("[study] duration_s must be > 0")
        if dur > MAX_DURATION_S:
            raise StudyError(f"[study] duration_s {dur:g} s is longer than the "
                             f"{MAX_DURATION_S:g} s a run may last")
    prate = st.get("plant_rate_hz")
    if prate is not None:
        prate = _num("[study] plant_rate_hz", prate)
        if not 100.0 <= prate <= 10000.0:
            raise StudyError("[study] plant_rate_hz must be within 100..10000 Hz")
    pop = st.get("population")
    if pop is not None and pop not in POPULATIONS:
        raise StudyError(f"[study] population must be one of {list(POPULATIONS)}, got {pop!r}")
    plag = st.get("plant_lag")
    if plag is not None and plag not in PLANT_LAGS:
        raise StudyError(f"[study] plant_lag must be \"exact\" or \"step\", got {plag!r}")
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise StudyError("[fixed] must be a table NAME = value")
    fixed_clean = {}
    for k, v in fixed.items():
        _kind(k)
        fixed_clean[k] = _num(f"[fixed] {k}", v)
    vary_doc = doc.get("vary", {})
    if not isinstance(vary_doc, dict):
        raise StudyError("[vary] must hold tables [vary.NAME]")
    vary = [_check_vary(k, v) for k, v in vary_doc.items()]
    dup = set(fixed_clean) & set(vary_doc)
    if dup:
        raise StudyError(f"parameter(s) {sorted(dup)} both fixed and varied")
    if profile == "paper":
        for name in list(fixed_clean) + [v.name for v in vary]:
            if "." in name and canonical(name) not in PAPER_OK:
                raise StudyError(f"{name}: the paper profile's sensors are exact; use "
                                 f"profile = \"realistic\" (paper accepts {', '.join(PAPER_OK)})")
    study = Study(name=str(st.get("name", Path(source).stem if source else "study")),
                  profile=profile, controllers=list(ctrls), trajectories=list(trajs), runs=runs,
                  seed=seed, duration_s=dur, batch_size=posint("batch_size", 250),
                  log_every=posint("log_every", 1), plant_rate_hz=prate, plant_lag=plag,
                  fixed=fixed_clean,
                  vary=vary, source=source, population=pop)
    expand(study)          # draws every value and checks it before anything runs
    return study


def load_study(path) -> Study:
    """Read and parse a study file; :class:`StudyError` for a missing, oversized
    (``pytwip.limits.MAX_STUDY_FILE_BYTES``), binary or malformed file."""
    p = Path(path)
    if p.is_dir():
        raise StudyError(f"study file {p} is a folder")
    try:
        data = read_capped(p, MAX_STUDY_FILE_BYTES)
    except OverflowError:
        raise StudyError(f"study file {p} is larger than {MAX_STUDY_FILE_BYTES // 1024} KiB: "
                         f"not a study") from None
    except OSError as e:
        raise StudyError(f"cannot read study file {p}: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise StudyError(f"study file {p} is not UTF-8 text (byte {e.start}): not a TOML "
                         f"study") from None
    if "\x00" in text:
        raise StudyError(f"study file {p} holds NUL bytes: not a TOML study")
    return parse_study(text, source=str(p))


# ----------------------------------------------------------------- expansion
def _nominal(v: Vary) -> float:
    if v.kind == "plant":
        return getattr(PlantParams(), v.name)
    if v.kind == "sensor":
        return float(PARAMS[canonical(v.name)].default)
    return float(_param_table()[v.name]["default"])


def _check_param_values(name: str, vals: np.ndarray) -> None:
    row = _param_table()[name]
    lo, hi = row["min"], row["max"]
    bad = vals[(vals < lo) | (vals > hi) | ~np.isfinite(vals)]
    if bad.size:
        raise StudyError(f"firmware parameter {name}: value {bad[0]:g} outside its range "
                         f"[{lo:g}, {hi:g}] {row['unit']} ({bad.size} of {vals.size} draws)")
    if row["type"] != 9 and np.any(vals != np.round(vals)):   # 9: F32; the others are integers
        raise StudyError(f"firmware parameter {name} is an integer; got {vals[vals != np.round(vals)][0]:g}")


def expand(study: Study) -> Dict[str, np.ndarray]:
    """Every run of the study as columns: run, controller, trajectory, seed and
    one column per varied parameter. Deterministic from the study's seed."""
    grid = [v for v in study.vary if v.dist == "grid"]
    rand = [v for v in study.vary if v.dist != "grid"]
    grid_pts = list(itertools.product(*[v.spec["values"] for v in grid])) or [()]
    cells = [(c, t, g) for c in study.controllers for t in study.trajectories for g in grid_pts]
    n = len(cells) * study.runs
    if n > 10_000_000:
        raise StudyError(f"the study has {n} runs; more than 10 million is surely a mistake")
    ss = np.random.SeedSequence(study.seed)
    seed_ss, *draw_ss = ss.spawn(1 + len(rand))
    cols: Dict[str, np.ndarray] = {
        "run": np.arange(n),
        "controller": np.array([c for c, _, _ in cells for _ in range(study.runs)], dtype=object),
        "trajectory": np.array([t for _, t, _ in cells for _ in range(study.runs)], dtype=object),
        "seed": np.random.default_rng(seed_ss).integers(0, 2**31 - 1, n),
    }
    for j, v in enumerate(grid):
        cols[v.name] = np.array([g[j] for _, _, g in cells for _ in range(study.runs)], dtype=float)
    for v, s in zip(rand, draw_ss):
        rng = np.random.default_rng(s)
        sp = v.spec
        if v.dist == "uniform":
            x = rng.uniform(sp["low"], sp["high"], n)
        elif v.dist == "normal":
            x = rng.normal(sp["mean"], sp["sd"], n)
            x = np.clip(x, sp.get("min", -np.inf), sp.get("max", np.inf))
        else:
            x = np.asarray(sp["values"], dtype=float)[rng.integers(0, len(sp["values"]), n)]
        cols[v.name] = x
    for v in study.vary:
        if v.spec.get("relative"):
            cols[v.name] = cols[v.name] * _nominal(v)
    # check every value before anything runs
    for name, vals in [(v.name, cols[v.name]) for v in study.vary] + [
            (k, np.array([x])) for k, x in study.fixed.items()]:
        kind = _kind(name)
        if kind == "param":
            _check_param_values(name, vals)
        elif kind == "plant" and np.any(vals <= 0):
            raise StudyError(f"plant parameter {name} must be positive (a draw gave {vals.min():g})")
        elif kind == "sensor":
            try:
                PARAMS[canonical(name)].check(np.asarray(vals, dtype=float), name)
                if canonical(name) == "uwb.rate_hz":     # it must divide the tick rate
                    tick = study.fixed.get("SYS_RATE_HZ", _param_table()["SYS_RATE_HZ"]["default"])
                    ticks = cols.get("SYS_RATE_HZ", np.full(np.size(vals), tick))
                    for r, t in zip(np.ravel(vals), np.broadcast_to(ticks, np.shape(np.ravel(vals)))):
                        uwb_period_ticks(float(r), float(t))
            except WorldError as e:
                raise StudyError(f"{name}: {e}") from None
    return cols


# ----------------------------------------------------------------- tasks
def make_tasks(study: Study, cols: Dict[str, np.ndarray]) -> List[dict]:
    """Batches of at most batch_size runs sharing controller and trajectory."""
    tasks = []
    keys = [v.name for v in study.vary]
    for c in study.controllers:
        for t in study.trajectories:
            idx = np.nonzero((cols["controller"] == c) & (cols["trajectory"] == t))[0]
            for a in range(0, idx.size, study.batch_size):
                sel = idx[a:a + study.batch_size]
                plant, sensor, params = {}, {}, {}
                for name in list(study.fixed) + keys:
                    val = (np.full(sel.size, study.fixed[name]) if name in study.fixed
                           else cols[name][sel])
                    {"plant": plant, "sensor": sensor, "param": params}[_kind(name)][name] = val
                tasks.append({"ctrl": c, "traj": t, "profile": study.profile,
                              "duration_s": study.duration_s, "log_every": study.log_every,
                              "plant_rate_hz": study.plant_rate_hz,
                              "plant_lag": study.plant_lag,
                              "population": study.population,
                              "runs": sel, "seeds": cols["seed"][sel], "plant": plant,
                              "sensor": sensor, "params": params})
    return tasks


def run_task(task: dict) -> dict:
    """One batch (runs in a worker): per-run metric columns plus timing."""
    t0 = time.perf_counter()
    res = run_batch(task["traj"], task["ctrl"], seeds=task["seeds"], duration_s=task["duration_s"],
                    profile=task["profile"], plant=task["plant"], sensor=task["sensor"],
                    params=task["params"], log_every=task["log_every"],
                    plant_rate_hz=task.get("plant_rate_hz"),
                    plant_lag=task.get("plant_lag"), population=task.get("population"))
    m = res.metrics
    out = {k: np.asarray(m[k]) for k in METRIC_COLUMNS if k in m}
    out["success"] = ~(np.asarray(m["diverged"]) | np.asarray(m["arm_failed"]))
    out["run"] = np.asarray(task["runs"])
    out["_sim_s"] = res.simulated_s * res.n
    out["_wall_s"] = time.perf_counter() - t0
    out["_timing"] = res.timing
    out["_duration_s"] = res.run_s
    return out


# ----------------------------------------------------------------- engines
def _run_local(tasks, workers, progress):
    for r in engines.run_local(run_task, tasks, workers):
        progress.update(r["run"].size)
        yield r


def _run_dask(tasks, workers, address, progress):
    for r in engines.run_dask(run_task, tasks, workers, address, StudyError, "--engine dask"):
        progress.update(r["run"].size)
        yield r


# ----------------------------------------------------------------- results
FORMATS = ("auto", "parquet", "csv")


def check_format(fmt: str) -> None:
    """Refuse a result format this installation cannot write (before the study runs)."""
    if fmt not in FORMATS:
        raise StudyError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    if fmt == "parquet":
        try:   # pyarrow is an optional dependency (pip install 'pytwip[parquet]')
            import pyarrow  # noqa: F401
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            raise StudyError("--format parquet needs pyarrow (pip install 'pytwip[parquet]'); "
                             "--format csv or auto writes results.csv") from None


def check_engine(engine: str, address: Optional[str]) -> None:
    """Refuse an engine this installation cannot run (before the study runs)."""
    if engine not in ENGINES:
        raise StudyError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}")
    if address and engine != "dask":
        raise StudyError("--address is for --engine dask")
    if engine == "dask":
        engines.require_dask(StudyError, "--engine dask")


def _write_table(cols: Dict[str, np.ndarray], out: Path, fmt: str) -> Path:
    names = list(cols)
    if fmt in ("auto", "parquet"):
        try:   # pyarrow is an optional dependency: results.csv without it
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            if fmt == "parquet":
                raise StudyError("--format parquet needs pyarrow (pip install pyarrow)") from None
        else:
            table = pa.table({k: (cols[k].tolist() if cols[k].dtype == object else cols[k])
                              for k in names})
            path = out / "results.parquet"
            pq.write_table(table, path)
            return path
    path = out / "results.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        rows = zip(*[cols[k].tolist() for k in names])
        for row in rows:
            w.writerow(["" if isinstance(v, float) and math.isnan(v) else v for v in row])
    return path


def read_results(path) -> Dict[str, np.ndarray]:
    """Read results.csv / results.parquet back into columns."""
    p = Path(path)
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq   # optional dependency: only a .parquet file needs it

        t = pq.read_table(p)
        return {k: np.asarray(t[k].to_pylist()) for k in t.column_names}
    with open(p, newline="") as f:
        r = csv.reader(f)
        names = next(r)
        rows = list(r)
    out = {}
    for j, k in enumerate(names):
        vals = [row[j] for row in rows]
        try:
            out[k] = np.array([float(v) if v != "" else np.nan for v in vals])
        except ValueError:
            out[k] = np.array([{"True": True, "False": False}.get(v, v) for v in vals],
                              dtype=object)
            if all(isinstance(v, bool) for v in out[k]):
                out[k] = out[k].astype(bool)
    return out


@dataclass
class SweepResult:
    columns: Dict[str, np.ndarray]
    path: Optional[Path]
    summary: dict


def run_sweep(study: Study, engine: str = "local", workers: Optional[int] = None,
              address: Optional[str] = None, out_dir=None, fmt: str = "auto",
              plots: bool = True, progress: bool = True,
              before_write: Optional[Callable[[], None]] = None) -> SweepResult:
    """Run a study; returns the result columns (one row per run) and writes them.
    ``progress``: a tqdm bar on stderr when it is a terminal; ``before_write``:
    called once the runs are done, before the first output is written."""
    check_engine(engine, address)
    if out_dir is not None:
        check_format(fmt)
    cols = expand(study)
    tasks = make_tasks(study, cols)
    workers = workers or os.cpu_count() or 1
    n = cols["run"].size
    prog = _progress(n, f"sweep {study.name}", enabled=progress)
    t0 = time.perf_counter()
    gen = (_run_local(tasks, workers, prog) if engine == "local"
           else _run_dask(tasks, workers, address, prog))
    metrics: Dict[str, np.ndarray] = {}
    sim_s = 0.0
    cpu_s = 0.0
    timing: Dict[str, float] = {}
    duration = {}
    for r in gen:
        idx = r["run"]
        sim_s += r["_sim_s"]
        cpu_s += r["_wall_s"]
        for k, v in r["_timing"].items():
            timing[k] = timing.get(k, 0.0) + v
        for k in METRIC_COLUMNS:
            if k not in r:
                continue
            if k not in metrics:
                metrics[k] = np.full(n, np.nan, dtype=float) if r[k].dtype.kind == "f" else \
                    np.zeros(n, dtype=r[k].dtype)
            metrics[k][idx] = r[k]
        duration.update({int(i): r["_duration_s"] for i in idx})
    prog.close()
    wall = time.perf_counter() - t0
    table = {k: cols[k] for k in ("run", "controller", "trajectory")}
    table["profile"] = np.array([study.profile] * n, dtype=object)
    table["seed"] = cols["seed"]
    table["duration_s"] = np.array([duration.get(i, np.nan) for i in range(n)])
    for v in study.vary:
        table[v.name] = cols[v.name]
    for k, x in study.fixed.items():
        table[k] = np.full(n, x)
    for k in METRIC_COLUMNS:
        if k in metrics:
            table[k] = metrics[k]
    summary = {
        "study": study.name, "source": study.source, "profile": study.profile,
        "population": study.population or PROFILE_POPULATION[study.profile],
        "engine": engine, "address": address, "workers": workers, "runs": n,
        "plant_rate_hz": study.plant_rate_hz,
        "tasks": len(tasks), "wall_s": wall, "simulated_vehicle_s": sim_s,
        "aggregate_rtf": sim_s / max(wall, 1e-9), "worker_s": cpu_s, "timing_s": timing,
        "success_rate": success_table(table),
        "varied": [{"name": v.name, "kind": v.kind, "dist": v.dist, **v.spec} for v in study.vary],
        "fixed": study.fixed,
    }
    path = None
    if out_dir is not None:
        if before_write is not None:
            before_write()
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = _write_table(table, out, fmt)
        summary["results"] = path.name
        if plots:
            # matplotlib (pytwip.plots_sweep) is loaded only when plots are drawn
            from pytwip.plots_sweep import plot_sweep

            summary["plots"] = plot_sweep(table, [v.name for v in study.vary], out)
        (out / "study.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    return SweepResult(columns=table, path=path, summary=summary)


def success_table(table) -> list:
    rows = []
    for c in dict.fromkeys(table["controller"].tolist()):
        for t in dict.fromkeys(table["trajectory"].tolist()):
            sel = (table["controller"] == c) & (table["trajectory"] == t)
            if not sel.any():
                continue
            ok = table["success"][sel].astype(bool)
            rms = table["rms_pos_m"][sel][ok]
            settled = int(np.isfinite(rms).sum())
            rms = rms[np.isfinite(rms)]
            full = table["rms_pos_full_m"][sel][ok]
            full = full[np.isfinite(full)]
            steady = table["steady_rms_pos_m"][sel][ok]
            steady = steady[np.isfinite(steady)]
            rows.append({"controller": c, "trajectory": t, "runs": int(sel.sum()),
                         "success": int(ok.sum()), "success_rate": float(ok.mean()),
                         "steady_rms_pos_median_m": (float(np.median(steady)) if steady.size
                                                     else None),
                         "steady_rms_pos_p95_m": (float(np.percentile(steady, 95)) if steady.size
                                                  else None),
                         "settled": settled,
                         "rms_pos_median_m": float(np.median(rms)) if rms.size else None,
                         "rms_pos_p95_m": float(np.percentile(rms, 95)) if rms.size else None,
                         "rms_pos_full_median_m": float(np.median(full)) if full.size else None})
    return rows


def format_summary(summary: dict) -> str:
    lines = [f"study {summary['study']}: {summary['runs']} runs ({summary['profile']} profile, "
             f"the study file's [study] profile) "
             f"on engine {summary['engine']} in {summary['wall_s']:.1f} s "
             f"(aggregate {summary['aggregate_rtf']:.0f}x real time)"]
    for r in summary["success_rate"]:
        med = r["rms_pos_median_m"]
        full = r["rms_pos_full_median_m"]
        ss_med, ss_p95 = r.get("steady_rms_pos_median_m"), r.get("steady_rms_pos_p95_m")
        lines.append(f"  {r['controller']:>5} {r['trajectory']:<10} success {r['success']}/{r['runs']}"
                     f" ({100 * r['success_rate']:.1f} %)"
                     + (f", RMS position error median {1000 * ss_med:.1f} mm, p95 "
                        f"{1000 * ss_p95:.1f} mm (steady state, t >= {STEADY_FROM_S:g} s)"
                        if ss_med is not None else "")
                     + (f", median {1000 * full:.1f} mm (whole run)"
                        if full is not None else "")
                     + (f", {1000 * med:.1f} mm after settling ({r['settled']} settled)"
                        if med is not None else ""))
    if summary.get("results"):
        lines.append(f"  results: {summary['results']}")
    return "\n".join(lines)
