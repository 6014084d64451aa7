"""The files of one ``pytwip sil`` run (an application, above the simulator):
``summary.json``, ``params.json``, ``log.csv`` and ``plot.png`` from the
:class:`hil_sim.runner.SilResult` that ``run_sil`` returns (the runner returns
data; it writes and draws nothing)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pytwip.metrics import json_safe, write_log_csv


def anchors_worth_drawing(log, anchors_m):
    """The UWB anchors, unless drawing them would shrink the path to a speck
    (the path's extent is under a third of the anchors')."""
    xs = np.concatenate([log["x_m"], log["ref_x_m"]])
    ys = np.concatenate([log["y_m"], log["ref_y_m"]])
    ax = np.array([a[0] for a in anchors_m])
    ay = np.array([a[1] for a in anchors_m])
    path = max(np.nanmax(xs) - np.nanmin(xs), np.nanmax(ys) - np.nanmin(ys))
    span = max(ax.max() - ax.min(), ay.max() - ay.min())
    return [a[:2] for a in anchors_m] if path * 3 >= span else None


def write_outputs(result, out_dir, plot: bool = True) -> Path:
    """summary.json, log.csv, params.json and (optionally) plot.png of a
    :class:`hil_sim.runner.SilResult` into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(json_safe(result.summary), indent=2) + "\n")
    (out / "params.json").write_text(json.dumps(json_safe(result.params), indent=2) + "\n")
    write_log_csv(result.log, out / "log.csv")
    if plot:
        # matplotlib (pytwip.plots) is loaded only when a plot is drawn: --no-plot
        # runs start without it
        from pytwip.plots import plot_run

        plot_run(result.log, result.summary, out / "plot.png",
                 anchors=anchors_worth_drawing(result.log, result.anchors_m),
                 spans=[tuple(sp) for sp in result.summary.get("fault_spans") or ()] or None)
    return out
