"""The figures of a ``pytwip mc`` population (PNG, Agg canvas, no pyplot).

* ``hist.png``: a histogram per figure of the percentile table (every vehicle;
  a non-finite figure is left out of the histogram and counted in its title).
* ``cdf.png``: the empirical CDF of each, with the p95 and p99 marked.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _grid(k: int):
    cols = min(3, max(1, k))
    return int(math.ceil(k / cols)), cols


def plot_mc(figs: Mapping[str, np.ndarray], rows: Sequence[dict], out_dir, title: str = "") -> list:
    """Draw hist.png and cdf.png of the table's figures into ``out_dir``; returns
    the file names."""
    out = Path(out_dir)
    names = []
    k = max(1, len(rows))
    nr, nc = _grid(k)
    for kind in ("hist", "cdf"):
        fig = Figure(figsize=(4.2 * nc, 3.0 * nr + 0.6), layout="constrained")
        if title:
            fig.suptitle(title, fontsize=9)
        for j, r in enumerate(rows):
            ax = fig.add_subplot(nr, nc, j + 1)
            a = np.asarray(figs[r["key"]], dtype=float) * r["scale"]
            fin = a[np.isfinite(a)]
            bad = a.size - fin.size
            unit = f" [{r['unit']}]" if r["unit"] else ""
            ax.set_xlabel(r["label"] + unit, fontsize=8)
            if kind == "hist":
                if fin.size:
                    ax.hist(fin, bins=min(50, max(5, int(math.sqrt(fin.size)) * 2)),
                            color="C0")
                ax.set_ylabel("vehicles", fontsize=8)
                ax.set_title(f"{fin.size} finite" + (f", {bad} not finite" if bad else ""),
                             fontsize=8)
            else:
                if fin.size:
                    x = np.sort(fin)
                    ax.step(x, np.arange(1, x.size + 1) / a.size, where="post", color="C0")
                marked = False
                for q, c in (("p95", "C1"), ("p99", "C3")):
                    v = r.get(q)
                    if isinstance(v, (int, float)) and math.isfinite(v):
                        ax.axvline(v * r["scale"], color=c, lw=0.8, ls="--", label=q)
                        marked = True
                ax.set_ylabel("fraction of vehicles", fontsize=8)
                ax.set_ylim(0, 1.02)
                if marked:
                    ax.legend(fontsize=7, loc="lower right")
            ax.tick_params(labelsize=7)
        FigureCanvasAgg(fig)
        name = f"{kind}.png"
        fig.savefig(out / name, dpi=90)
        names.append(name)
    return names
