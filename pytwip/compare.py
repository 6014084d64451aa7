"""``pytwip compare``: the paper's six-controller comparison (its Table 7, Figures 10-12).

Runs every inner-outer combination (P-D, P-B, S-D, S-B, 2S-D, 2S-B) on every
trajectory (circle, trifolium, hexagon), or the subsets asked for, each
through :func:`hil_sim.runner.run_sil`, in parallel over the machine's cores
(:class:`concurrent.futures.ProcessPoolExecutor`).  A run that cannot start
(a controller the firmware does not have, a refused parameter, a ground
station that never got the vehicle into TRACK) becomes an *error row*, not a
crash.

Outputs (in ``--out``):

* ``table.md``, ``table.csv``: one row per trajectory x combination with
  overshoot and settling time of theta, e_x, e_y, e_delta, the CFI, RMS
  position errors, peak torques, the diverged flag, and the numbers the
  paper quotes for the same cell (:mod:`pytwip.paper`);
* ``summaries.json``: the per-run summaries (the keys of ``summary.json``
  plus ``traj``, ``ctrl``, ``error``), also printed by ``--json``;
* ``compare_<traj>.png``: all combinations overlaid (XY paths over the
  reference; theta, e_x, e_y, e_delta, tau_v, tau_w against t).

``--results-md FILE`` writes the results document (:func:`results_markdown`):
the command line that produced it, the table, the figures (copied to a
folder named after the document, next to it), the definitions, a discussion
generated from the numbers (best CFI, shortest tilt settling, divergence,
"agrees" / "differs" for every paper figure and claim) and a hand-written
part included verbatim from ``<stem>_discussion.md`` next to the document.
The document is deterministic: same code and command line, byte-identical
markdown (no timestamps, no wall-clock figures; those are printed only).
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import io
import json
import math
import os
import shlex
import shutil
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from hil_sim import runner as _runner   # run_sil through the module: tests replace it

from . import metrics as _m
from . import paper as _paper
from . import paths as _paths
from .cliutil import progress as _progress

__all__ = [
    "DEFAULT_TRAJS", "DEFAULT_CTRLS", "TABLE_COLUMNS", "FIG_COLUMNS", "REL_TOL",
    "CompareConfig", "RunResult", "CompareResult", "resolve_traj", "run_one",
    "run_compare", "table_rows", "table_markdown", "table_csv", "paper_cell",
    "figure_verdict", "claim_verdict", "results_markdown", "write_outputs",
    "plot_trajectory", "decimate_log",
]

DEFAULT_TRAJS = ("circle", "trifolium", "hexagon")
DEFAULT_CTRLS = _paper.CONTROLLERS
#: Log columns a worker sends back for the figures (the rest stays in the worker).
FIG_COLUMNS = ("t_s", "x_m", "y_m", "delta_rad", "ref_x_m", "ref_y_m", "ref_delta_rad",
               "theta_rad", "e_x_m", "e_y_m", "e_delta_rad", "tau_v_nm", "tau_w_nm")
#: One colour per combination, the same in every figure.
CTRL_COLORS = {"P-D": "tab:orange", "P-B": "tab:brown", "S-D": "tab:green", "S-B": "tab:purple",
               "2S-D": "tab:red", "2S-B": "tab:blue"}
#: At most this many samples per run go back to the parent for the figures.
FIG_MAX_POINTS = 4000
#: A paper figure quoted as "about" (≈) or as a plain value (=) agrees with
#: ours when they differ by at most this fraction of the paper's value.
REL_TOL = 0.25

#: (summary key, markdown header, CSV header, format); settling times that are
#: None did not settle ("n.s."), other None values are undefined ("-").
TABLE_COLUMNS: Tuple[Tuple[str, str, str, str], ...] = (
    ("tilt_overshoot_pct", "θ OS %", "theta_overshoot_pct", "{:.1f}"),
    ("tilt_settling_s", "θ ts all s", "theta_settling_s", "{:.2f}"),
    ("tilt_settling_release_s", "θ ts rel s", "theta_settling_release_s", "{:.2f}"),
    ("ex_overshoot_pct", "e_x OS %", "ex_overshoot_pct", "{:.1f}"),
    ("ex_settling_s", "e_x ts s", "ex_settling_s", "{:.2f}"),
    ("ey_overshoot_pct", "e_y OS %", "ey_overshoot_pct", "{:.1f}"),
    ("ey_settling_s", "e_y ts s", "ey_settling_s", "{:.2f}"),
    ("edelta_overshoot_pct", "e_δ OS %", "edelta_overshoot_pct", "{:.1f}"),
    ("edelta_settling_s", "e_δ ts s", "edelta_settling_s", "{:.2f}"),
    ("cfi", "CFI", "cfi", "{:.3f}"),
    ("steady_rms_x_m", "RMS x ss m", "steady_rms_x_m", "{:.4f}"),
    ("steady_rms_y_m", "RMS y ss m", "steady_rms_y_m", "{:.4f}"),
    ("steady_rms_pos_m", "RMS pos ss m", "steady_rms_pos_m", "{:.4f}"),
    ("steady_max_abs_tilt_rad", "max abs θ ss °", "steady_max_abs_tilt_deg", "{:.2f}"),
    ("rms_x_full_m", "RMS x all m", "rms_x_full_m", "{:.3f}"),
    ("rms_y_full_m", "RMS y all m", "rms_y_full_m", "{:.3f}"),
    ("peak_tau_v_nm", "max abs τ_v N·m", "peak_tau_v_nm", "{:.2f}"),
    ("peak_tau_w_nm", "max abs τ_ω N·m", "peak_tau_w_nm", "{:.2f}"),
)
#: table cells shown in another unit than the summary's (key -> factor)
_CELL_SCALE = {"steady_max_abs_tilt_rad": 180.0 / math.pi}
_SETTLING_KEYS = {"tilt_settling_s", "tilt_settling_release_s", "ex_settling_s",
                  "ey_settling_s", "edelta_settling_s", "tilt_settling_1p5deg_s"}

#: Short names of the summary keys the paper quotes (paper column, verdicts).
_FIG_LABELS = {
    "tilt_settling_s": ("θ ts", "s", "{:.2f}", 1.0),
    "ex_settling_s": ("e_x ts", "s", "{:.2f}", 1.0),
    "ey_settling_s": ("e_y ts", "s", "{:.2f}", 1.0),
    "peak_tau_w_nm": ("max abs τ_ω", "N·m", "{:.1f}", 1.0),
    "rms_x_m": ("RMS x", "m", "{:.4f}", 1.0),
    "rms_y_m": ("RMS y", "m", "{:.4f}", 1.0),
    "steady_rms_x_m": ("RMS x ss", "m", "{:.4f}", 1.0),
    "steady_rms_y_m": ("RMS y ss", "m", "{:.4f}", 1.0),
    "steady_rms_pos_m": ("RMS pos ss", "m", "{:.4f}", 1.0),
    "steady_max_abs_tilt_rad": ("max abs θ ss", "°", "{:.2f}", 180.0 / math.pi),
    "max_abs_x_err_m": ("max abs x err", "m", "{:.2f}", 1.0),
    "max_abs_y_err_m": ("max abs y err", "m", "{:.2f}", 1.0),
    "frac_within_0p1m": ("within 0.1 m", "%", "{:.0f}", 100.0),
    "tilt_settling_1p5deg_s": ("θ ts ±1.5°", "s", "{:.2f}", 1.0),
    "tilt_settling_release_s": ("θ ts rel", "s", "{:.2f}", 1.0),
    "edelta_settling_s": ("e_δ ts", "s", "{:.2f}", 1.0),
    "tilt_overshoot_pct": ("θ OS", "%", "{:.1f}", 1.0),
    "ex_overshoot_pct": ("e_x OS", "%", "{:.1f}", 1.0),
    "ey_overshoot_pct": ("e_y OS", "%", "{:.1f}", 1.0),
    "cfi": ("CFI", "", "{:.3f}", 1.0),
    "rms_x_full_m": ("RMS x all", "m", "{:.3f}", 1.0),
    "rms_y_full_m": ("RMS y all", "m", "{:.3f}", 1.0),
    "max_abs_tilt_after_settling_rad": ("max abs θ after settling", "°", "{:.2f}",
                                        180.0 / math.pi),
}


# --------------------------------------------------------------------------
# Configuration and running
# --------------------------------------------------------------------------

@dataclasses.dataclass
class CompareConfig:
    """What ``pytwip compare`` runs (the parsed command line)."""
    trajs: Tuple[str, ...] = DEFAULT_TRAJS
    ctrls: Tuple[str, ...] = DEFAULT_CTRLS
    profile: str = "paper"
    seed: int = 0
    jobs: Optional[int] = None
    link: str = "spp"
    params: Dict[str, float] = dataclasses.field(default_factory=dict)
    duration_s: Optional[float] = None

    def specs(self) -> List[dict]:
        """One picklable run spec per trajectory x combination, in table order."""
        out = []
        for traj_arg in self.trajs:
            label, _ = resolve_traj(traj_arg)
            for ctrl in self.ctrls:
                out.append(dict(traj=label, traj_arg=traj_arg, ctrl=ctrl, profile=self.profile,
                                seed=self.seed, link=self.link, params=dict(self.params),
                                duration_s=self.duration_s))
        return out


@dataclasses.dataclass
class RunResult:
    """One cell of the comparison: the summary (``error`` set if the run could
    not start), the decimated log for the figures (None on error) and the wall
    time the worker took (printed, never written into the document)."""
    traj: str
    ctrl: str
    summary: dict
    log: Optional[Dict[str, np.ndarray]]
    wall_s: float

    @property
    def error(self) -> Optional[str]:
        return self.summary.get("error")


@dataclasses.dataclass
class CompareResult:
    config: CompareConfig
    runs: List[RunResult]
    wall_s: float
    jobs: int

    def summaries(self) -> List[dict]:
        return [r.summary for r in self.runs]

    def by_traj(self) -> Dict[str, List[RunResult]]:
        out: Dict[str, List[RunResult]] = {}
        for r in self.runs:
            out.setdefault(r.traj, []).append(r)
        return out


def resolve_traj(arg):
    """``--traj`` item -> ``(label, traj)`` for :func:`run_sil`.

    A built-in name (any case) passes through; anything else is
    ``pytwip.paths.resolve_traj``'s (a ``.csv`` user path, or its errors).
    """
    name = _paper.canonical_traj(arg) if isinstance(arg, str) else None
    if name in DEFAULT_TRAJS:
        return name, name
    return _paths.resolve_traj(arg)


def decimate_log(log: Mapping[str, Any], columns: Sequence[str] = FIG_COLUMNS,
                 max_points: int = FIG_MAX_POINTS) -> Dict[str, np.ndarray]:
    """The released part (t >= 0) of ``columns`` of a run log, every k-th
    sample so that at most ``max_points`` remain (the last sample is kept)."""
    t = np.asarray(log["t_s"], dtype=float)
    idx = np.nonzero(t >= 0.0)[0]
    if idx.size > max_points:
        step = int(math.ceil(idx.size / max_points))
        keep = idx[::step]
        if keep[-1] != idx[-1]:
            keep = np.append(keep, idx[-1])
        idx = keep
    return {c: np.asarray(log[c], dtype=float)[idx].copy() for c in columns if c in log}


def _error_summary(spec: Mapping[str, Any], err: BaseException) -> dict:
    msg = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return {"traj": spec["traj"], "ctrl": spec["ctrl"], "profile": spec["profile"],
            "seed": spec["seed"], "link_kind": spec["link"], "duration_s": spec["duration_s"],
            "diverged": None, "error": f"{type(err).__name__}: {msg}"}


def run_one(spec: Mapping[str, Any]) -> RunResult:
    """Run one cell (in a worker process): ``run_sil`` and the decimated log,
    or an error row if the run could not start or failed."""
    t0 = time.perf_counter()
    try:
        _, traj = resolve_traj(spec["traj_arg"])
        res = _runner.run_sil(traj=traj, ctrl=spec["ctrl"], duration_s=spec["duration_s"],
                      seed=spec["seed"], profile=spec["profile"], params=spec["params"] or None,
                      link=spec["link"])
    except Exception as e:                 # reported as an error row, never a crash
        return RunResult(spec["traj"], spec["ctrl"], _error_summary(spec, e), None,
                         time.perf_counter() - t0)
    summary = _m.json_safe(res.summary)
    summary["traj"], summary["ctrl"], summary["error"] = spec["traj"], spec["ctrl"], None
    if not summary.get("released", True):
        summary["error"] = f"not released ({summary.get('ended_by')})"
        return RunResult(spec["traj"], spec["ctrl"], summary, None, time.perf_counter() - t0)
    return RunResult(spec["traj"], spec["ctrl"], summary, decimate_log(res.log),
                     time.perf_counter() - t0)


def run_compare(cfg: CompareConfig, progress: bool = False) -> CompareResult:
    """Run every cell of ``cfg`` (``cfg.jobs`` processes; 1 = in this process)
    and return the results in table order (trajectory, then combination).
    ``progress``: a tqdm bar on stderr, drawn only when stderr is a terminal."""
    specs = cfg.specs()
    jobs = max(1, int(cfg.jobs or os.cpu_count() or 1))
    bar = _progress(len(specs), "compare", enabled=progress)
    t0 = time.perf_counter()
    results: List[Optional[RunResult]] = [None] * len(specs)
    try:
        if jobs == 1 or len(specs) == 1:
            for i, spec in enumerate(specs):
                results[i] = run_one(spec)
                bar.set_postfix_str(f"{spec['traj']} {spec['ctrl']}", refresh=False)
                bar.update(1)
        else:
            with cf.ProcessPoolExecutor(max_workers=min(jobs, len(specs))) as pool:
                futs = {pool.submit(run_one, spec): i for i, spec in enumerate(specs)}
                for fut in cf.as_completed(futs):
                    i = futs[fut]
                    try:
                        results[i] = fut.result()
                    except Exception as e:     # a worker died (e.g. killed): an error row
                        results[i] = RunResult(specs[i]["traj"], specs[i]["ctrl"],
                                               _error_summary(specs[i], e), None, 0.0)
                    bar.set_postfix_str(f"{specs[i]['traj']} {specs[i]['ctrl']}", refresh=False)
                    bar.update(1)
    finally:
        bar.close()
    return CompareResult(cfg, [r for r in results if r is not None], time.perf_counter() - t0,
                         jobs)


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------

def _fmt_cell(key: str, value, fmt: str) -> str:
    if value is None:
        return "n.s." if key in _SETTLING_KEYS else "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return fmt.format(value * _CELL_SCALE.get(key, 1.0))


def _diverged_cell(s: Mapping[str, Any]) -> str:
    if s.get("error"):
        return "ERROR"
    if s.get("diverged"):
        at = s.get("diverged_at_s")
        return f"yes ({s.get('diverged_reason')}, {at:.2f} s)" if at is not None else "yes"
    return "no"


def _fmt_paper_fig(key: str, fig: "_paper.PaperFigure") -> str:
    if fig.relation == "diverges":
        return "diverges"
    label, unit, fmt, scale = _FIG_LABELS.get(key, (key, "", "{:g}", 1.0))
    rel = "" if fig.relation in ("", "=") else fig.relation + " "
    return f"{label} {rel}{fmt.format(float(fig.value) * scale)} {unit}".strip()


def paper_cell(traj: str, ctrl: str) -> str:
    """Every number the paper quotes for one cell ("" where it quotes none):
    its simulation figures, then (marked ``exp.``) its real-robot experiment's."""
    nums = _paper.numbers_for(traj, ctrl)
    parts = [_fmt_paper_fig(k, f) for k, f in nums["simulation"].items()]
    parts += ["exp. " + _fmt_paper_fig(k, f) for k, f in nums["experiment"].items()]
    return "; ".join(parts)


def table_rows(runs: Sequence[RunResult]) -> List[Dict[str, str]]:
    """The table as rows of formatted cells (CSV headers as keys)."""
    rows = []
    for r in runs:
        s = r.summary
        row = {"traj": r.traj, "ctrl": r.ctrl, "diverged": _diverged_cell(s)}
        for key, _, head, fmt in TABLE_COLUMNS:
            row[head] = "" if s.get("error") else _fmt_cell(key, s.get(key), fmt)
        row["paper"] = paper_cell(r.traj, r.ctrl)
        row["error"] = s.get("error") or ""
        rows.append(row)
    return rows


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def table_markdown(runs: Sequence[RunResult]) -> str:
    heads = (["path", "ctrl", "diverged"] + [c[1] for c in TABLE_COLUMNS]
             + ["paper (quoted)", "note"])
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for row in table_rows(runs):
        cells = [row["traj"], row["ctrl"], row["diverged"]]
        cells += [row[c[2]] for c in TABLE_COLUMNS]
        cells += [row["paper"], f"run failed: {row['error']}" if row["error"] else ""]
        lines.append("| " + " | ".join(_md_escape(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def table_csv(runs: Sequence[RunResult]) -> str:
    buf = io.StringIO()
    heads = ["traj", "ctrl", "diverged"] + [c[2] for c in TABLE_COLUMNS] + ["paper", "error"]
    w = csv.DictWriter(buf, fieldnames=heads, lineterminator="\n")
    w.writeheader()
    for row in table_rows(runs):
        w.writerow(row)
    return buf.getvalue()


# --------------------------------------------------------------------------
# Agreement with the paper
# --------------------------------------------------------------------------

def _release_key(summary: Mapping[str, Any]) -> str:
    """The tilt settling that describes the release transient: on a path with
    abrupt heading changes (the hexagon) ``tilt_settling_release_s`` (up to
    the first vertex), elsewhere the whole run's ``tilt_settling_s`` (the
    two are the same there)."""
    if (summary.get("n_reference_jumps") or 0) > 0 and "tilt_settling_release_s" in summary:
        return "tilt_settling_release_s"
    return "tilt_settling_s"


def figure_verdict(summary: Optional[Mapping[str, Any]], key: str,
                   fig: "_paper.PaperFigure") -> Tuple[str, str]:
    """``(verdict, ours)``: verdict ``"agrees"``, ``"differs"`` or ``"not run"``.

    ``diverges``: agrees iff our run diverged.  ``≈`` / ``=``: agrees iff our
    value is within ``REL_TOL`` (25 %) of the paper's.  ``<`` / ``>``: agrees
    iff ours is below / above.  A settling time that never settled differs.
    """
    if summary is None or summary.get("error"):
        return "not run", ""
    if fig.relation == "diverges":
        dv = bool(summary.get("diverged"))
        return ("agrees" if dv else "differs"), ("diverged" if dv else "did not diverge")
    v = summary.get(key)
    label, unit, fmt, scale = _FIG_LABELS.get(key, (key, "", "{:g}", 1.0))
    if v is None:
        return "differs", ("not settled" if key in _SETTLING_KEYS else "undefined")
    ours = f"{fmt.format(v * scale)} {unit}".strip()
    p = float(fig.value)
    if fig.relation in ("≈", "="):
        ok = abs(v - p) <= REL_TOL * abs(p)
    elif fig.relation == "<":
        ok = v < p
    elif fig.relation == ">":
        ok = v > p
    else:
        raise ValueError(f"unknown relation {fig.relation!r}")
    return ("agrees" if ok else "differs"), ours


def _rank_value(summary: Mapping[str, Any], key: str) -> float:
    """A comparable value: a diverged run, a settling that never settled or an
    undefined figure ranks last (inf)."""
    if summary.get("diverged"):
        return math.inf
    v = summary.get(key)
    return math.inf if v is None else float(v)


def claim_verdict(claim: "_paper.PaperClaim",
                  by_ctrl: Mapping[str, Mapping[str, Any]]) -> Tuple[str, str]:
    """``(verdict, detail)`` of one paper claim against the runs of its
    trajectory ``{ctrl: summary}``: ``"agrees"``, ``"differs"`` or ``"not
    evaluable"`` (a combination it needs was not run or could not start)."""
    need = set(claim.among) | {claim.ctrl} - {""}
    for a, b in claim.pairs:
        need |= {a, b}
    missing = [c for c in _paper.CONTROLLERS if c in need and
               (c not in by_ctrl or by_ctrl[c].get("error"))]
    if missing:
        return "not evaluable", "no run of " + ", ".join(missing)
    details, ok = [], True
    for key in claim.metrics:
        label = _FIG_LABELS.get(key, (key,))[0]
        if claim.kind in ("min", "max"):
            vals = {c: _rank_value(by_ctrl[c], key) for c in claim.among}
            mine = vals[claim.ctrl]
            others = [v for c, v in vals.items() if c != claim.ctrl]
            sign = 1.0 if claim.kind == "min" else -1.0
            best = min(claim.among, key=lambda c: (sign * vals[c], claim.among.index(c)))
            if claim.kind == "min":
                good = math.isfinite(mine) and all(mine < v for v in others)
            else:
                good = all(mine > v for v in others)
            details.append(f"{label}: {claim.ctrl} {_num(mine)}, "
                           + ("strictly best" if good else
                              "none settled or all diverged" if not any(
                                  math.isfinite(v) for v in vals.values()) else
                              f"{'smallest' if sign > 0 else 'largest'} {best} {_num(vals[best])}"))
            ok = ok and good
        elif claim.kind == "less":
            for a, b in claim.pairs:
                va, vb = _rank_value(by_ctrl[a], key), _rank_value(by_ctrl[b], key)
                good = math.isfinite(va) and (va < claim.factor * vb)
                details.append(f"{label}: {a} {_num(va)} vs {b} {_num(vb)}")
                ok = ok and good
        else:
            raise ValueError(f"unknown claim kind {claim.kind!r}")
    return ("agrees" if ok else "differs"), "; ".join(details)


def _num(v: float) -> str:
    return "n.s./diverged" if not math.isfinite(v) else f"{v:.3g}"


# --------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------

def plot_trajectory(runs: Sequence[RunResult], path, traj: str, profile: str) -> Optional[Path]:
    """``compare_<traj>.png``: every run of one trajectory overlaid (the
    paper's Figures 10-12); error rows are listed in the title."""
    # matplotlib (pytwip.plots) is loaded only when a figure is drawn (--no-plot: never)
    from .plots import plot_compare

    ok = [r for r in runs if r.log is not None]
    failed = [r.ctrl for r in runs if r.log is None]
    if not ok:
        return None
    title = (f"{traj}, {profile} profile: " + ", ".join(r.ctrl for r in ok)
             + (f"   (not run: {', '.join(failed)})" if failed else "")
             + f"\n{_m.CFI_DEFINITION}")
    return plot_compare({r.ctrl: r.log for r in ok}, path,
                        summaries={r.ctrl: r.summary for r in ok}, title=title,
                        errors="components", colors=CTRL_COLORS)


# --------------------------------------------------------------------------
# The results document
# --------------------------------------------------------------------------

def _definitions() -> str:
    return "\n".join([
        f"- Settling time: {_m.SETTLING_DEFINITION}. \"n.s.\": not settled by that rule (the "
        "reason of each is `not_settled_why` in the run's summary). "
        "\"θ ts all\": over the whole run (on the hexagon set by its last vertex); "
        "\"θ ts rel\": the same rule on the release transient only (up to the first jump of the "
        "reference heading, the dwell before that jump; the whole run on paths without jumps).",
        f"- Overshoot: {_m.OVERSHOOT_DEFINITION}.",
        f"- CFI (coincidence factor indicator, rebuilt from the paper's description): "
        f"{_m.CFI_DEFINITION}.",
        f"- Steady state (\"ss\"): {_m.STEADY_DEFINITION}; the same window for every run "
        "(\"-\" if the run ends before it or diverges). RMS x / y: time-weighted RMS of the "
        "inertial errors x - x_r, y - y_r; RMS pos: of the distance to the reference; "
        "\"all\": over the whole run.",
        "- max abs τ_v, τ_ω: the largest commanded torques, whole run.",
        "- Diverged: |θ| > 90° or more than "
        f"{_m.DEFAULT_DIVERGE_POS_ERR_M:g} m from the reference, with the reason and time.",
        f"- Agreement with a paper figure: \"≈\" and plain values agree within ±{REL_TOL:.0%} "
        "of the paper's value, \"<\" / \">\" bounds must hold, \"diverges\" must diverge; "
        "like is set beside like: the paper's hexagon tilt settling (a release transient) beside "
        "our release-transient settling, the experiment's RMS errors and tilt bound beside our "
        "steady-state figures. A ranking claim (\"shortest of the six\") agrees "
        "only if the named combination is strictly best; diverged runs and values that never "
        "settled rank last.",
    ])


def _per_traj_findings(traj: str, runs: Sequence[RunResult]) -> List[str]:
    ran = [r for r in runs if not r.error]
    failed = [r for r in runs if r.error]
    lines = []
    if not ran:
        return [f"- No run of {traj} could start."]
    live = [r for r in ran if not r.summary.get("diverged")]
    dv = [r for r in ran if r.summary.get("diverged")]
    if live:
        def best(key):
            vals = [(_rank_value(r.summary, key), i, r.ctrl) for i, r in enumerate(live)]
            v, _, c = min(vals)
            return c, v
        c, v = best("cfi")
        lines.append(f"- Best CFI: {c} ({_num(v)})" + (
            f" of {len(live)} runs that did not diverge" if len(live) > 1 else
            " (the only run that ran and did not diverge)"))
        key = _release_key(live[0].summary)
        c, v = best(key)
        what = "tilt settling of the release transient" if key != "tilt_settling_s" \
            else "tilt settling"
        lines.append(f"- Shortest {what}: {c} ({_num(v)} s)" if math.isfinite(v) else
                     f"- Shortest {what}: none (no run that did not diverge settled)")
    lines.append("- Diverged: " + (", ".join(
        f"{r.ctrl} ({r.summary.get('diverged_reason')} at {r.summary.get('diverged_at_s'):.2f} s)"
        for r in dv) if dv else "none"))
    if failed:
        lines.append("- Could not run: " + ", ".join(r.ctrl for r in failed)
                     + " (the error of each is in the table's note column)")
    return lines


def _agreement_tables(result: CompareResult) -> List[str]:
    by = result.by_traj()
    out = ["### The paper's figures, cell by cell", "",
           "| path | ctrl | paper | ours | verdict |", "|---|---|---|---|---|"]
    n = {"agrees": 0, "differs": 0, "not run": 0}
    for traj, runs in by.items():
        have = {r.ctrl: r.summary for r in runs}
        for ctrl in _paper.CONTROLLERS:
            if ctrl not in have:
                continue
            nums = _paper.numbers_for(traj, ctrl)
            figs = [(k, f, "") for k, f in nums["simulation"].items()]
            figs += [(k, f, "exp. ") for k, f in nums["experiment"].items()]
            for key, fig, tag in figs:
                verdict, ours = figure_verdict(have[ctrl], key, fig)
                if tag and result.config.profile == "paper" and verdict != "not run":
                    verdict += " (experiment vs paper world)"
                n[verdict.split(" (")[0]] += 1
                out.append(f"| {traj} | {ctrl} | {_md_escape(tag + _fmt_paper_fig(key, fig))} | "
                           f"{_md_escape(ours)} | {verdict} |")
    out.insert(2, f"{n['agrees']} agree, {n['differs']} differ, {n['not run']} not run.")
    out.insert(3, "")
    out += ["", "### The paper's comparative claims", "",
            "| path | claim | verdict | detail |", "|---|---|---|---|"]
    for traj, runs in by.items():
        have = {r.ctrl: r.summary for r in runs}
        for claim in _paper.claims_for(traj):
            verdict, detail = claim_verdict(claim, have)
            out.append(f"| {traj} | {_md_escape(claim.text)} | {verdict} | {_md_escape(detail)} |")
    return out


def results_markdown(result: CompareResult, command: str, figures: Mapping[str, str],
                     discussion: str = "") -> str:
    """The results document (deterministic: no timestamps, no wall-clock figures).

    ``command``: the command line that produced it; ``figures``: ``{traj:
    relative path}`` of the PNGs; ``discussion``: the hand-written part,
    included verbatim.
    """
    cfg = result.config
    lines = [
        "# Results: the six-controller comparison (the paper's Table 7 and Figures 10-12)",
        "",
        "Generated by `pytwip compare`; do not edit by hand (the hand-written discussion lives in "
        "the `_discussion.md` file beside this one and is included verbatim). "
        "`tests/system/test_results_doc.py` re-runs the command below and checks that it gives this "
        "document byte for byte.",
        "",
        "Command line:",
        "",
        "    " + command,
        "",
        f"World: `{cfg.profile}` profile, seed {cfg.seed}, command link `{cfg.link}`, "
        + _durations_text(result)
        + (", parameter overrides: " + ", ".join(f"{k}={v:g}" for k, v in sorted(cfg.params.items()))
           if cfg.params else "") + ".",
        "",
        "## Table",
        "",
        table_markdown(result.runs).rstrip("\n"),
        "",
        "Definitions:",
        "",
        _definitions(),
        "",
        "## Figures",
        "",
    ]
    for traj, rel in figures.items():
        lines += [f"### {traj}", "", f"![{traj}: all combinations overlaid]({rel})", ""]
    lines += ["## Findings (generated from the numbers)", ""]
    for traj, runs in result.by_traj().items():
        lines += [f"**{traj}**", ""] + _per_traj_findings(traj, runs) + [""]
    lines += _agreement_tables(result)
    lines += ["", "## Discussion", ""]
    lines.append(discussion.strip("\n") if discussion.strip() else "(no discussion yet)")
    return "\n".join(lines) + "\n"


def _durations_text(result: CompareResult) -> str:
    """The simulated durations of the document's runs (after release)."""
    cfg = result.config
    if cfg.duration_s is not None:
        return f"duration {cfg.duration_s:g} s after release"
    parts = []
    for traj, runs in result.by_traj().items():
        d = next((r.summary.get("duration_s") for r in runs if not r.error), None)
        if d is None and traj in DEFAULT_TRAJS:
            d = _runner.default_duration_s(traj)
        parts.append(f"{traj} {d:.1f} s" if d is not None else f"{traj} (default)")
    return "durations after release: " + ", ".join(parts)


def discussion_path(results_md: Path) -> Path:
    """The hand-written discussion included in a results document."""
    return results_md.with_name(results_md.stem + "_discussion.md")


def write_outputs(result: CompareResult, out_dir, *, plot: bool = True) -> Dict[str, Path]:
    """table.md, table.csv, summaries.json and (``plot``) compare_<traj>.png
    into ``out_dir``; returns ``{traj: png path}`` of the figures written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table_markdown(result.runs), encoding="utf-8")
    (out / "table.csv").write_text(table_csv(result.runs), encoding="utf-8")
    (out / "summaries.json").write_text(
        json.dumps(_m.json_safe(result.summaries()), indent=2, allow_nan=False) + "\n",
        encoding="utf-8")
    figs: Dict[str, Path] = {}
    if plot:
        for traj, runs in result.by_traj().items():
            p = plot_trajectory(runs, out / f"compare_{_safe_name(traj)}.png", traj,
                                result.config.profile)
            if p is not None:
                figs[traj] = p
    return figs


def _safe_name(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(label))


def write_results_md(result: CompareResult, results_md, figs: Mapping[str, Path],
                     command: str) -> Path:
    """Write the results document and copy its figures to ``<stem>/`` beside it."""
    md = Path(results_md)
    md.parent.mkdir(parents=True, exist_ok=True)
    fig_dir = md.with_name(md.stem)
    fig_dir.mkdir(exist_ok=True)
    rel = {}
    for traj in result.by_traj():
        name = f"compare_{_safe_name(traj)}.png"
        if traj in figs:
            shutil.copyfile(figs[traj], fig_dir / name)
        rel[traj] = f"{fig_dir.name}/{name}"
    disc = discussion_path(md)
    text = disc.read_text(encoding="utf-8") if disc.exists() else ""
    md.write_text(results_markdown(result, command, rel, text), encoding="utf-8")
    return md


def command_line(argv: Sequence[str]) -> str:
    """The command line recorded in the results document."""
    return "pytwip compare" + ("" if not argv else " " + shlex.join(list(argv)))


def timing_text(result: CompareResult) -> str:
    """Wall-clock figures (printed only, never in the document)."""
    ran = [r for r in result.runs if not r.error]
    lines = [f"{len(result.runs)} runs ({len(ran)} ran, {len(result.runs) - len(ran)} could not "
             f"start) in {result.wall_s:.1f} s wall on {result.jobs} worker(s)"]
    for r in ran:
        sim = r.summary.get("simulated_s") or 0.0
        lines.append(f"  {r.traj:<10} {r.ctrl:<5} {r.wall_s:6.2f} s wall, {sim:6.1f} s simulated, "
                     f"{sim / r.wall_s if r.wall_s > 0 else float('nan'):5.1f} x real time")
    return "\n".join(lines)
