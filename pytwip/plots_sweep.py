"""Summary plots of a ``pytwip sweep`` study (PNG, Agg canvas, no pyplot).

* ``success.png``: success rate (not diverged, armed) per controller x trajectory.
* ``errors.png``: distributions of the RMS position error (after settling, or
  over the whole run when most runs never settle within the 1 cm band) and of
  the peak tilt, per controller x trajectory (successful runs).
* ``sensitivity.png``: per varied parameter, the runs' RMS error against the
  parameter (scatter; failures marked) and the success rate in bins of it.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pytwip.metrics import STEADY_FROM_S

_DEG = 180.0 / math.pi


def _cells(table):
    out = []
    for c in dict.fromkeys(table["controller"].tolist()):
        for t in dict.fromkeys(table["trajectory"].tolist()):
            sel = (table["controller"] == c) & (table["trajectory"] == t)
            if sel.any():
                out.append((f"{c} {t}", sel))
    return out


def _err_metric(table):
    """RMS position error in the steady state [mm] (pytwip.metrics.STEADY_FROM_S)
    if most runs last that long, else over the whole run (short studies):
    (values, label)."""
    r = np.asarray(table["steady_rms_pos_m"], dtype=float)
    ok = table["success"].astype(bool)
    if ok.any() and np.isfinite(r[ok]).mean() >= 0.5:
        return r * 1000, f"RMS position error, steady state (t >= {STEADY_FROM_S:g} s) [mm]"
    full = np.asarray(table["rms_pos_full_m"], dtype=float)
    return full * 1000, "RMS position error, whole run [mm] (most runs never settle in 1 cm)"


def _save(fig, path):
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=100)
    return path.name


def plot_sweep(table: Dict[str, np.ndarray], varied: Sequence[str], out_dir) -> list:
    out = Path(out_dir)
    ok = table["success"].astype(bool)
    cells = _cells(table)
    names = []

    fig = Figure(figsize=(max(4.0, 1.2 * len(cells) + 2), 3.5), layout="constrained")
    ax = fig.add_subplot()
    rates = [ok[sel].mean() * 100 for _, sel in cells]
    ax.bar(range(len(cells)), rates, color="tab:blue")
    for i, (lab, sel) in enumerate(cells):
        ax.text(i, rates[i] + 1, f"{ok[sel].sum()}/{sel.sum()}", ha="center", fontsize=8)
    ax.set_xticks(range(len(cells)), [lab for lab, _ in cells], rotation=20)
    ax.set_ylim(0, 110)
    ax.set_ylabel("success rate [%]")
    ax.set_title("runs that stayed up and on the path")
    names.append(_save(fig, out / "success.png"))

    fig = Figure(figsize=(9, 3.5), layout="constrained")
    a1, a2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    err, err_label = _err_metric(table)
    for lab, sel in cells:
        r = err[sel & ok]
        r = r[np.isfinite(r)]
        if r.size:
            a1.hist(r, bins=30, histtype="step", label=lab)
        th = table["max_abs_tilt_rad"][sel & ok]
        th = th[np.isfinite(th)] * _DEG
        if th.size:
            a2.hist(th, bins=30, histtype="step", label=lab)
    a1.set_xlabel(err_label)
    a2.set_xlabel("max |tilt| [deg]")
    for a in (a1, a2):
        a.set_ylabel("runs")
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    names.append(_save(fig, out / "errors.png"))

    if varied:
        fig = Figure(figsize=(9, 3.0 * len(varied)), layout="constrained")
        for i, name in enumerate(varied):
            x = np.asarray(table[name], dtype=float)
            a1 = fig.add_subplot(len(varied), 2, 2 * i + 1)
            a2 = fig.add_subplot(len(varied), 2, 2 * i + 2)
            r = err
            good = ok & np.isfinite(r)
            a1.scatter(x[good], r[good], s=6, alpha=0.5, label="success")
            if (~ok).any():
                top = np.nanmax(r[good]) if good.any() else 1.0
                a1.scatter(x[~ok], np.full((~ok).sum(), top * 1.1), s=12, marker="x",
                           color="tab:red", label="failed")
            a1.set_xlabel(name)
            a1.set_ylabel(err_label.replace("RMS position error", "RMS pos. err.").replace(" (most runs never settle in 1 cm)", ""))
            a1.legend(fontsize=7)
            uniq = np.unique(x[np.isfinite(x)])
            edges = np.unique(np.quantile(x, np.linspace(0, 1, 9)))
            if 1 <= uniq.size <= 10:          # a choice / grid: one point per value
                rate = [ok[x == u].mean() * 100 for u in uniq]
                a2.plot(uniq, rate, "o-")
            elif edges.size >= 2:
                b = np.clip(np.digitize(x, edges[1:-1]), 0, edges.size - 2)
                mids = 0.5 * (edges[:-1] + edges[1:])
                rate = [ok[b == j].mean() * 100 if (b == j).any() else np.nan
                        for j in range(edges.size - 1)]
                a2.plot(mids, rate, "o-")
            a2.set_ylim(-5, 105)
            a2.set_xlabel(name)
            a2.set_ylabel("success rate [%] (binned)")
        names.append(_save(fig, out / "sensitivity.png"))
    return names
