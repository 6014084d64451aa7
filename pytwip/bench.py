"""``pytwip bench``: how fast the SIL runs, measured (figures printed, nothing asserted).

Per trajectory: the real-time factor of the run ``pytwip sil`` does (realistic
profile, mocked SPP link and scripted ground station, default duration):
simulated seconds / wall seconds of the whole ``run_sil`` call (set-up and log
post-processing included), best and median of ``--repeat`` runs, and the same
figure on CPU time (``time.process_time``: what the process itself used, less
sensitive to other load on the machine). For the first trajectory also:

* the end-to-end wall time of ``pytwip sil --traj T --no-plot`` in a fresh
  interpreter (start-up, imports, the run, writing summary.json and log.csv),
  and its CPU time (user + system of the child);
* the cost per control tick split into sensors / firmware / link / logging /
  plant (``run_sil(timing=...)``: the rig wraps each part of the tick with a
  timer before the loop starts; "other" is the rest of the loop);
* ``batch_rtf``: the batch runner's aggregate real-time factor, from
  ``hil_sim.batch`` when that module provides ``batch_rtf()`` (a number or a
  dict with ``batch_rtf``/``rtf``); null with a note otherwise.
"""
from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from hil_sim import batch as batch_runner
from hil_sim.runner import TIMING_PARTS, run_sil
from pytwip.cliutil import progress as _progress

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _tick(bar, label: str) -> None:
    if bar is not None:
        bar.set_postfix_str(label, refresh=False)
        bar.update(1)


def sil_rtf(traj: str, repeat: int, bar=None) -> dict:
    """RTF of run_sil(traj, profile="realistic", link="spp") over ``repeat`` runs."""
    walls, cpus, sim = [], [], None
    for _ in range(repeat):
        r, w, c = _timed(lambda: run_sil(traj, profile="realistic", link="spp"))
        sim = r.summary["simulated_s"]
        walls.append(w)
        cpus.append(c)
        _tick(bar, f"sil {traj}")
    return {"simulated_s": sim, "wall_s": walls, "cpu_s": cpus,
            "rtf_best": sim / min(walls), "rtf_median": sim / statistics.median(walls),
            "rtf_cpu_best": sim / min(cpus)}


def tick_split(traj: str) -> dict:
    """Microseconds per control tick per component (one instrumented run)."""
    t: Dict[str, float] = {}
    r = run_sil(traj, profile="realistic", link="spp", timing=t)
    n = int(round(r.summary["simulated_s"] * r.summary["rate_hz"]))
    loop_us = r.summary["wall_s"] * 1e6
    out = {k: t.get(k, 0.0) * 1e6 / n for k in TIMING_PARTS}
    out["other"] = max(0.0, loop_us / n - sum(out.values()))
    out["total"] = loop_us / n
    out["ticks"] = n
    return out


def end_to_end(traj: str, repeat: int, bar=None) -> dict:
    """Wall time of ``pytwip sil --traj T --no-plot`` as a subprocess."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as d:
        for i in range(repeat):
            cmd = [sys.executable, "-m", "pytwip.cli", "sil", "--traj", traj, "--no-plot",
                   "--out", str(Path(d) / f"run{i}")]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            w0 = time.perf_counter()
            p = subprocess.run(cmd, env=env, cwd=str(ROOT), capture_output=True, text=True)
            walls.append(time.perf_counter() - w0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
            if p.returncode != 0:
                raise RuntimeError(f"pytwip sil failed ({p.returncode}): {p.stderr.strip()[-400:]}")
            _tick(bar, "end to end")
    return {"wall_s": walls, "best_s": min(walls), "median_s": statistics.median(walls),
            "cpu_best_s": min(cpus)}


def batch_figure() -> dict:
    """The batch runner's aggregate RTF, if hil_sim.batch offers batch_rtf()."""
    fn = getattr(batch_runner, "batch_rtf", None)
    if not callable(fn):
        return {"batch_rtf": None, "note": "hil_sim.batch has no batch_rtf()"}
    v = fn()
    if isinstance(v, dict):
        v = v.get("batch_rtf", v.get("rtf"))
    return {"batch_rtf": None if v is None else float(v), "note": "hil_sim.batch.batch_rtf()"}


def run_bench(trajs: Sequence[str], repeat: int = 3, progress: bool = False) -> dict:
    """Every figure of ``pytwip bench``; ``progress``: a tqdm bar on stderr (on a
    terminal only), one step per measured run."""
    first = trajs[0]
    steps = len(trajs) * repeat + 1 + repeat
    with _progress(steps, "bench", enabled=progress) as bar:
        per = {t: sil_rtf(t, repeat, bar) for t in trajs}
        split = tick_split(first)
        _tick(bar, "tick split")
        e2e = end_to_end(first, repeat, bar)
    batch = batch_figure()
    out = {
        "rtf_hexagon": per["hexagon"]["rtf_best"] if "hexagon" in per else None,
        "batch_rtf": batch["batch_rtf"],
        "rtf": {t: v["rtf_best"] for t, v in per.items()},
        "rtf_median": {t: v["rtf_median"] for t, v in per.items()},
        "rtf_cpu": {t: v["rtf_cpu_best"] for t, v in per.items()},
        "end_to_end_traj": first,
        "end_to_end_s": e2e["best_s"],
        "end_to_end_median_s": e2e["median_s"],
        "end_to_end_cpu_s": e2e["cpu_best_s"],
        "tick_us": split,
        "batch_note": batch["note"],
        "repeat": repeat,
        "load_avg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    return out


def format_bench(b: dict) -> str:
    lines = [f"pytwip bench (realistic profile, SPP link + scripted ground station; best of "
             f"{b['repeat']}; load average {b['load_avg']:.2f} on {os.cpu_count()} cores)"]
    for t, v in b["rtf"].items():
        lines.append(f"  {t:<10} real-time factor {v:7.1f}x  (median {b['rtf_median'][t]:.1f}x; "
                     f"on CPU time {b['rtf_cpu'][t]:.1f}x)")
    lines.append(f"  end to end: pytwip sil --traj {b['end_to_end_traj']} --no-plot "
                 f"{b['end_to_end_s']:.2f} s (median {b['end_to_end_median_s']:.2f} s; CPU time "
                 f"{b['end_to_end_cpu_s']:.2f} s)")
    s = b["tick_us"]
    lines.append(f"  per control tick ({s['ticks']} ticks, {s['total']:.1f} us): " + ", ".join(
        f"{k} {s[k]:.1f}" for k in ("firmware", "plant", "sensors", "link", "logging", "other"))
        + " us")
    br = b["batch_rtf"]
    lines.append(f"  batch: {'%.0fx' % br if br is not None else 'n/a'} ({b['batch_note']})")
    return "\n".join(lines)


def main_bench(trajs: Optional[List[str]], as_json: bool, repeat: int) -> int:
    trajs = list(dict.fromkeys(trajs or ["hexagon", "circle", "trifolium"]))
    b = run_bench(trajs, repeat, progress=not as_json)
    if as_json:
        print(json.dumps(b, indent=2))
    else:
        print(format_bench(b))
    return 0
