"""The figures of ``pytwip bench`` for two source trees, side by side in one run.

    python tools/bench/ab_bench.py --base /path/to/old-checkout [--new .] [--build]
                                   [--runs 3] [--batch-runs 2] [--json]

Measures, for an older tree ("old", ``--base``) and a newer one ("new",
``--new``, default this checkout), the two figures the issue's targets are
stated in:

* **single hexagon real-time factor**: what ``pytwip bench`` prints as
  ``rtf_hexagon`` (JSON) -- simulated s / wall s of the whole ``run_sil`` call
  of the hexagon, realistic profile, mocked SPP link and scripted ground
  station, default duration. Measured by the tree's own
  ``pytwip.bench.sil_rtf("hexagon", ...)`` (the bench's code path; if a tree has
  no such function: ``run_sil("hexagon", profile="realistic", link="spp")``
  timed the same way). The bench takes the best of ``--repeat`` runs in one
  process, so its figure is never the process's first (cold) run: each
  measurement here is a fresh interpreter that does ``--warmup`` uncounted
  runs (default 1) and then one counted one. Target: >= 100x.
* **batch aggregate real-time factor**: what ``pytwip bench`` prints as
  ``batch_rtf`` -- the tree's ``pytwip.bench.batch_figure()`` (which calls
  ``hil_sim.batch.batch_rtf()``: realistic profile, N = 1000 vehicles of the
  circle, 2S-B, 30 s, one batch per core, pool started beforehand). With
  ``--batch-n`` / ``--batch-duration`` the tree's
  ``hil_sim.batch.batch_rtf(n=..., profile="realistic", duration_s=...)`` is
  called instead (to keep a run short; it is then not the bench's setting and
  the table says so). Target: >= 5,000x.

The measurements alternate between the trees (old, new, then new, old in the
next round, ...), so a change of the machine's load hits both alike; ``--runs``
rounds for the single run (default 3), ``--batch-runs`` for the batch (default
2; about 10 s per tree and round at N = 1000 on free cores: with one worker per
core, a neighbour's process on either core slows the whole batch, so one round
alone can be far off). The table gives per figure
and tree the best and the median, the ratios new/old of both, and the target
with pass/fail of each tree's best (the bench reports the best, too). ``--json``
prints everything as JSON instead, raw per-run figures included.

The two trees may differ in any internals. This script never imports pytwip or
hil_sim itself; every measurement is a subprocess ``python -c DRIVER`` with
``cwd`` = the tree and ``PYTHONPATH`` = the tree, so each tree's code is what
runs. Each tree must therefore be built in place first:

    (cd TREE && python setup.py build_ext --inplace)

or pass ``--build``, which does that for both trees before measuring (with
this interpreter, which needs the build requirements: ``pip install '.[test]'``).
An old tree: ``git worktree add /tmp/old-tree COMMIT`` (or ``git archive``).
The noise level: ``--base`` and ``--new`` the same tree (docs/performance.md).

``--single-duration S`` (run_sil's ``duration_s``) and ``--warmup 0`` exist for
a quick check of the tool itself (tests/apps/test_ab_bench.py); with them the
single figure is not the bench's either, and the table says so.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional

#: the issue's targets (issue 14, "Done when"; docs/performance.md)
TARGETS = {"rtf_hexagon": 100.0, "batch_rtf": 5000.0}
LABELS = {"rtf_hexagon": "single hexagon RTF", "batch_rtf": "batch RTF"}
TREES = ("old", "new")

#: run in each tree's interpreter (cwd and PYTHONPATH = the tree); argv[1] is a
#: JSON job; prints one JSON line. Only entry points that both old and new trees
#: keep: pytwip.bench.sil_rtf / batch_figure, else run_sil / hil_sim.batch.batch_rtf.
DRIVER = r'''
import json, os, sys, time
job = json.loads(sys.argv[1])
out = {"kind": job["kind"], "load_before": os.getloadavg()[0]}
import pytwip
out["pytwip_file"] = pytwip.__file__
if job["kind"] == "single":
    traj, warm, dur = job["traj"], job["warmup"], job["duration_s"]
    from pytwip import bench
    r = None
    if dur is None and callable(getattr(bench, "sil_rtf", None)):
        r = bench.sil_rtf(traj, warm + 1)
        if not (isinstance(r, dict) and {"wall_s", "cpu_s", "simulated_s"} <= set(r)):
            out["note"] = "pytwip.bench.sil_rtf returned no wall_s/cpu_s/simulated_s"
            r = None
    if r is not None:
        walls, cpus, sim = r["wall_s"][warm:], r["cpu_s"][warm:], r["simulated_s"]
        out["via"] = "pytwip.bench.sil_rtf"
    else:
        from hil_sim.runner import run_sil
        kw = {} if dur is None else {"duration_s": dur}
        walls, cpus = [], []
        for _ in range(warm + 1):
            c0, w0 = time.process_time(), time.perf_counter()
            res = run_sil(traj, profile="realistic", link="spp", **kw)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
            sim = res.summary["simulated_s"]
        walls, cpus = walls[warm:], cpus[warm:]
        out["via"] = "hil_sim.runner.run_sil" + ("" if dur is None else f"(duration_s={dur})")
    out.update(value=sim / walls[0], cpu_value=sim / cpus[0], simulated_s=sim, wall_s=walls[0])
else:
    n, dur = job["n"], job["duration_s"]
    from pytwip import bench
    if n is None and dur is None and callable(getattr(bench, "batch_figure", None)):
        # the bench's own call; hil_sim.batch.batch_rtf wrapped (if it exists) only
        # to keep the row it returns (CPU-time figure, N), the value is the bench's
        from hil_sim import batch
        rows = []
        fn = getattr(batch, "batch_rtf", None)
        if callable(fn):
            def keep(*a, **k):
                v = fn(*a, **k)
                rows.append(v)
                return v
            batch.batch_rtf = keep
        b = bench.batch_figure()
        out["via"] = "pytwip.bench.batch_figure"
        out["note"] = b.get("note")
        v = b.get("batch_rtf")
        out["value"] = None if v is None else float(v)
        row = rows[-1] if rows and isinstance(rows[-1], dict) else {}
        for k in ("n", "wall_s", "simulated_vehicle_s", "batches", "diverged"):
            if k in row:
                out[k] = row[k]
        if row.get("batch_rtf_cpu") is not None:
            out["cpu_value"] = float(row["batch_rtf_cpu"])
    else:
        from hil_sim import batch  # the shortened settings need batch_rtf's keywords
        kw = {"profile": "realistic"}
        if n is not None:
            kw["n"] = n
        if dur is not None:
            kw["duration_s"] = dur
        got = batch.batch_rtf(**kw)
        out["via"] = "hil_sim.batch.batch_rtf(" + ", ".join(f"{k}={x!r}" for k, x in kw.items()) + ")"
        row = got if isinstance(got, dict) else {"batch_rtf": got}
        val = row.get("batch_rtf", row.get("rtf"))
        out["value"] = None if val is None else float(val)
        for k in ("n", "wall_s", "simulated_vehicle_s", "batches", "diverged"):
            if k in row:
                out[k] = row[k]
        if row.get("batch_rtf_cpu") is not None:
            out["cpu_value"] = float(row["batch_rtf_cpu"])
out["load_after"] = os.getloadavg()[0]
print(json.dumps(out))
'''


class AbError(RuntimeError):
    """A tree that cannot be measured (not built, a failing run)."""


def tree_env(root: Path) -> dict:
    """The environment of a measurement in ``root``: that tree alone on PYTHONPATH."""
    env = dict(os.environ, PYTHONPATH=str(root), MPLBACKEND="Agg")
    env.pop("PYTHONHOME", None)
    return env


def tree_commit(root: Path) -> Optional[str]:
    """``git describe`` of the tree (with -dirty), or None if it is not a checkout."""
    try:
        p = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"],
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return p.stdout.strip() or None if p.returncode == 0 else None


def build(root: Path) -> None:
    """``python setup.py build_ext --inplace`` in ``root``."""
    p = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=root,
                       env=tree_env(root), capture_output=True, text=True)
    if p.returncode != 0:
        raise AbError(f"build of {root} failed ({p.returncode}):\n{p.stderr.strip()[-2000:]}")


def measure(root: Path, job: dict, timeout: Optional[float] = None) -> dict:
    """One measurement in a fresh interpreter in ``root``; the driver's JSON line."""
    p = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(job)], cwd=root,
                       env=tree_env(root), capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise AbError(f"{job['kind']} measurement in {root} failed ({p.returncode}); is the tree "
                      f"built in place (python setup.py build_ext --inplace, or --build)?\n"
                      f"{p.stderr.strip()[-2000:]}")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    # the tree's own build, not some other pytwip: the driver imported it from root
    if not Path(out["pytwip_file"]).resolve().is_relative_to(root):
        raise AbError(f"{root}: the measurement imported pytwip from {out['pytwip_file']}")
    return out


def order(round_index: int) -> tuple:
    """old, new in even rounds, new, old in odd ones (ABBA: a drift of the load
    over the session does not favour the tree that always goes first)."""
    return TREES if round_index % 2 == 0 else TREES[::-1]


def _stats(values: List[float]) -> dict:
    return {"best": max(values), "median": statistics.median(values), "n": len(values)}


def _ratio(new: Optional[float], old: Optional[float]) -> Optional[float]:
    if new is None or old is None or old <= 0 or not math.isfinite(old):
        return None
    return new / old


def summarise(raw: Dict[str, Dict[str, List[dict]]], targets_apply: bool = True) -> Dict[str, dict]:
    """Per figure: each tree's best/median (of the runs' ``value``; higher is
    faster), the ratios new/old, the target and whether each tree's best meets it
    (``pass``; None when ``targets_apply`` is false: shortened settings)."""
    out = {}
    for fig, per_tree in raw.items():
        row: dict = {"target": TARGETS[fig], "targets_apply": targets_apply}
        for t in TREES:
            vals = [r["value"] for r in per_tree[t] if r.get("value") is not None]
            cpu = [r["cpu_value"] for r in per_tree[t] if r.get("cpu_value") is not None]
            s = _stats(vals) if vals else {"best": None, "median": None, "n": 0}
            s["cpu_best"] = max(cpu) if cpu else None
            s["pass"] = (None if s["best"] is None or not targets_apply
                         else s["best"] >= TARGETS[fig])
            s["via"] = sorted({r.get("via", "?") for r in per_tree[t]})
            row[t] = s
        row["ratio_best"] = _ratio(row["new"]["best"], row["old"]["best"])
        row["ratio_median"] = _ratio(row["new"]["median"], row["old"]["median"])
        out[fig] = row
    return out


def _x(v: Optional[float], digits: int = 1) -> str:
    return "n/a" if v is None else f"{v:,.{digits}f}x"


def _r(v: Optional[float]) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _pf(v: Optional[bool]) -> str:
    return "n/a" if v is None else ("pass" if v else "FAIL")


def format_table(result: dict) -> str:
    """The side-by-side table of :func:`summarise`'s figures."""
    s = result["settings"]
    lines = [f"pytwip bench figures, old vs new, alternating in one run "
             f"(load average {result['load_avg_start']:.2f} at the start, "
             f"{result['load_avg_end']:.2f} at the end; {result['cpu_count']} cores)",
             f"  old: {result['trees']['old']['path']} ({result['trees']['old']['commit']})",
             f"  new: {result['trees']['new']['path']} ({result['trees']['new']['commit']})"]
    head = ("figure", "old best", "old median", "new best", "new median", "new/old best",
            "new/old median", "target", "old", "new")
    rows = []
    for fig, f in result["figures"].items():
        d = 0 if fig == "batch_rtf" else 1
        rows.append((LABELS[fig], _x(f["old"]["best"], d), _x(f["old"]["median"], d),
                     _x(f["new"]["best"], d), _x(f["new"]["median"], d), _r(f["ratio_best"]),
                     _r(f["ratio_median"]), f">= {f['target']:,.0f}x", _pf(f["old"]["pass"]),
                     _pf(f["new"]["pass"])))
    w = [max(len(str(r[i])) for r in (head, *rows)) for i in range(len(head))]
    fmt = lambda r: "  " + "  ".join(str(c).ljust(w[i]) if i == 0 else str(c).rjust(w[i])  # noqa: E731
                                     for i, c in enumerate(r))
    lines += [fmt(head), fmt(tuple("-" * x for x in w))] + [fmt(r) for r in rows]
    for fig, f in result["figures"].items():
        cpu = ", ".join(f"{t} {_x(f[t]['cpu_best'], 0 if fig == 'batch_rtf' else 1)}" for t in TREES)
        lines.append(f"  {LABELS[fig]}: {f['old']['n']}/{f['new']['n']} runs (old/new); "
                     f"on CPU time, best: {cpu}")
    for fig, f in result["figures"].items():
        via = {t: ", ".join(f[t]["via"]) or "-" for t in TREES}
        lines.append(f"  {LABELS[fig]} measured by: " + (via["old"] if via["old"] == via["new"] else
                                                        f"old {via['old']}; new {via['new']}"))
    lines.append(f"  single: {s['single_setting']}")
    lines.append(f"  batch:  {s['batch_setting']}")
    if not s["bench_settings"]:
        lines.append("  NOTE: shortened settings (--single-duration/--warmup 0/--batch-n/"
                     "--batch-duration): not the bench's figures, so no pass/fail")
    return "\n".join(lines)


def run_ab(base: Path, new: Path, runs: int = 3, batch_runs: int = 2, warmup: int = 1,
           single_duration: Optional[float] = None, batch_n: Optional[int] = None,
           batch_duration: Optional[float] = None, log=None) -> dict:
    """Every measurement, alternating; returns the result :func:`format_table` prints."""
    trees = {"old": base, "new": new}
    load0 = os.getloadavg()[0]
    raw: Dict[str, Dict[str, List[dict]]] = {f: {t: [] for t in TREES} for f in TARGETS}
    single = {"kind": "single", "traj": "hexagon", "warmup": warmup, "duration_s": single_duration}
    batch = {"kind": "batch", "n": batch_n, "duration_s": batch_duration}
    t0 = time.perf_counter()
    for i in range(runs):
        for t in order(i):
            raw["rtf_hexagon"][t].append(measure(trees[t], single))
            if log:
                log(f"single {i + 1}/{runs} {t}: {raw['rtf_hexagon'][t][-1]['value']:.1f}x")
    for i in range(batch_runs):
        for t in order(i):
            raw["batch_rtf"][t].append(measure(trees[t], batch))
            v = raw["batch_rtf"][t][-1]["value"]
            if log:
                log(f"batch {i + 1}/{batch_runs} {t}: " + ("n/a" if v is None else f"{v:.0f}x"))
    bench = single_duration is None and warmup >= 1 and batch_n is None and batch_duration is None
    return {
        "trees": {t: {"path": str(p), "commit": tree_commit(p)} for t, p in trees.items()},
        "settings": {"runs": runs, "batch_runs": batch_runs, "warmup": warmup,
                     "single_duration_s": single_duration, "batch_n": batch_n,
                     "batch_duration_s": batch_duration, "bench_settings": bench,
                     "single_setting": ("hexagon, realistic, SPP link + scripted ground station, "
                                        + ("default duration" if single_duration is None
                                           else f"duration {single_duration} s")
                                        + f"; {warmup} uncounted warm-up run(s) per interpreter"),
                     "batch_setting": "not measured (--batch-runs 0)" if batch_runs == 0 else
                                      ("pytwip bench's batch_rtf (hil_sim.batch.batch_rtf() "
                                       "defaults: realistic, N = 1000, circle, 30 s, one batch "
                                       "per core)" if batch_n is None and batch_duration is None
                                       else f"realistic, N = {batch_n or 'default'}, duration "
                                            f"{batch_duration or 'default'} s, one batch per core")},
        "figures": summarise(raw, targets_apply=bench),
        "raw": raw,
        "cpu_count": os.cpu_count(),
        "load_avg_start": load0,
        "load_avg_end": os.getloadavg()[0],
        "elapsed_s": time.perf_counter() - t0,
    }


def _positive_int(s: str) -> int:
    v = int(s)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _positive_float(s: str) -> float:
    v = float(s)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {s}")
    return v


def _tree(s: str) -> Path:
    p = Path(s).resolve()
    if not (p / "pytwip").is_dir() or not (p / "hil_sim").is_dir():
        raise argparse.ArgumentTypeError(f"{s}: not a twip source tree (no pytwip/ and hil_sim/)")
    return p


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, type=_tree, help="the old tree (built in place)")
    ap.add_argument("--new", default=str(Path(__file__).resolve().parents[2]), type=_tree,
                    help="the new tree (default: this checkout)")
    ap.add_argument("--build", action="store_true",
                    help="python setup.py build_ext --inplace in both trees first")
    ap.add_argument("--runs", type=_positive_int, default=3,
                    help="rounds of the single hexagon run (default 3)")
    ap.add_argument("--batch-runs", type=int, default=2,
                    help="rounds of the batch (default 2; 0: no batch)")
    ap.add_argument("--warmup", type=int, default=1,
                    help="uncounted single runs per interpreter before the counted one (default 1)")
    ap.add_argument("--single-duration", type=_positive_float, default=None, metavar="S",
                    help="run_sil duration_s of the single run (default: the hexagon's, as bench)")
    ap.add_argument("--batch-n", type=_positive_int, default=None, metavar="N",
                    help="vehicles of the batch (default: bench's, N = 1000)")
    ap.add_argument("--batch-duration", type=_positive_float, default=None, metavar="S",
                    help="simulated seconds of the batch (default: bench's, 30 s)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    a = ap.parse_args(argv)
    if a.batch_runs < 0 or a.warmup < 0:
        ap.error("--batch-runs and --warmup must be >= 0")
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    base, new = a.base, Path(a.new)
    log = (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        if a.build:
            for root in dict.fromkeys((base, new)):
                log(f"building {root} in place")
                build(root)
        result = run_ab(base, new, runs=a.runs, batch_runs=a.batch_runs, warmup=a.warmup,
                        single_duration=a.single_duration, batch_n=a.batch_n,
                        batch_duration=a.batch_duration, log=log)
    except AbError as e:
        print(f"ab_bench: {e}", file=sys.stderr)
        return 1
    print(json.dumps(result, indent=2) if a.json else format_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
