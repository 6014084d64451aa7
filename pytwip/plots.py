"""Plots of twip run logs (PNG, headless).

Uses matplotlib's object-oriented API with the Agg canvas only: no pyplot, no
global backend switch, never ``show()``.  Safe in CI and in threads.

* :func:`plot_run` - one run at a glance: XY path (truth, estimate,
  reference, start markers, optional UWB anchors), tilt with its settling band,
  tracking errors, torques; the title carries traj/ctrl/profile and the key
  figures.  Optional shaded time spans (faults) and overlay runs.
* :func:`plot_compare` - several runs over each other, one colour each.

Samples before the release (t < 0, rig holding) are drawn on a grey
background; the metrics ignore them.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import metrics as _m

__all__ = ["plot_run", "plot_compare"]

_DEG = 180.0 / math.pi
_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange",
           "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")

#: Colours for overlay runs in plot_run (distinct from the main run's blue/red/purple).
_OVERLAY_COLORS = ("tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")

Span = Union[Tuple[float, float], Tuple[float, float, str]]
LogLike = Mapping[str, Any]

#: Runs are drawn up to this long after they diverge.
AFTER_DIVERGENCE_S = 0.5
#: The tilt axis never extends beyond this (a body past 90 deg is on the floor).
TILT_YLIM_DEG = 100.0


def _c(log: LogLike, name: str) -> Optional[np.ndarray]:
    if name not in log:
        return None
    return np.asarray(log[name], dtype=float).ravel()


def _errors(log: LogLike):
    """e_x, e_y, e_delta from the log, or computed from truth and reference."""
    ex, ey, ed = _c(log, "e_x_m"), _c(log, "e_y_m"), _c(log, "e_delta_rad")
    if ex is None or ey is None or ed is None:
        need = [_c(log, k) for k in ("x_m", "y_m", "delta_rad", "ref_x_m", "ref_y_m",
                                     "ref_delta_rad")]
        if all(v is not None for v in need):
            kx, ky, kd = _m.kanayama_errors(*need)
            ex = kx if ex is None else ex
            ey = ky if ey is None else ey
            ed = kd if ed is None else ed
    return ex, ey, ed


def _divergence_time(log: LogLike, summary=None) -> Optional[float]:
    if summary and "diverged" in summary:
        return summary.get("diverged_at_s") if summary.get("diverged") else None
    need = [_c(log, k) for k in ("t_s", "theta_rad", "x_m", "y_m", "ref_x_m", "ref_y_m")]
    if any(v is None for v in need):
        return None
    t, th, x, y, xr, yr = need
    dv, when, _ = _m.divergence(t, th, np.hypot(x - xr, y - yr))
    return when if dv else None


def _cut(log: LogLike, summary=None, after_s: float = AFTER_DIVERGENCE_S):
    """The log up to ``after_s`` past its divergence (the rest is meaningless and
    would wreck the axis limits); returns (log, t_div)."""
    t_div = _divergence_time(log, summary)
    t = _c(log, "t_s")
    if t_div is None or t is None:
        return log, None
    keep = t <= t_div + after_s
    return {k: np.asarray(v, dtype=float).ravel()[keep] for k, v in log.items()}, t_div


def _mark_divergence(axes, t_div, color):
    if t_div is None:
        return
    for ax in axes:
        ax.axvline(t_div, color=color, lw=1.2, ls="-.", alpha=0.9)
    axes[0].annotate("diverged", xy=(t_div, 0.0), xycoords=("data", "axes fraction"),
                     xytext=(3, 3), textcoords="offset points", fontsize=7, color=color)


def _clip_tilt(ax):
    lo, hi = ax.get_ylim()
    ax.set_ylim(max(lo, -TILT_YLIM_DEG), min(hi, TILT_YLIM_DEG))


def _norm_overlays(overlays) -> list:
    if overlays is None:
        return []
    if isinstance(overlays, Mapping):
        return list(overlays.items())
    return [tuple(o) for o in overlays]


def _fmt(v, fmt="{:.2f}", none="-"):
    return none if v is None else fmt.format(v)


def _key_figures(summary: Optional[Mapping[str, Any]]) -> str:
    if not summary:
        return ""
    s = summary

    def st(key):
        v = s.get(key)
        return "not settled" if v is None else f"{v:.2f} s"
    tilt = (f"tilt settling: release {st('tilt_settling_release_s')}, whole run "
            f"{st('tilt_settling_s')}" if s.get("n_reference_jumps")
            else f"tilt settling {st('tilt_settling_s')}")
    parts = [
        tilt,
        f"e_x {st('ex_settling_s')}, e_y {st('ey_settling_s')}, e_delta {st('edelta_settling_s')}",
        f"CFI {_fmt(s.get('cfi'), '{:.3f}')}",
        f"RMS x/y (t >= {_fmt(s.get('steady_from_s'), '{:g}')} s) "
        f"{_fmt(s.get('steady_rms_x_m'), '{:.3f}')}/{_fmt(s.get('steady_rms_y_m'), '{:.3f}')} m",
        f"peak |tau_v|/|tau_w| {_fmt(s.get('peak_tau_v_nm'))}/{_fmt(s.get('peak_tau_w_nm'))} N*m",
    ]
    if s.get("diverged"):
        parts.append(f"DIVERGED ({s.get('diverged_reason')} at {_fmt(s.get('diverged_at_s'))} s)")
    return "  |  ".join(parts)


def _shade(axes, t_min: float, spans: Sequence[Span]):
    """Grey background before the release, orange spans (labelled on the top axis)."""
    for ax in axes:
        top = ax is axes[0]
        if t_min < 0.0:
            ax.axvspan(t_min, 0.0, color="0.88", zorder=0, lw=0,
                       label="held (t < 0)" if top else None)
        for sp in spans:
            t0, t1 = float(sp[0]), float(sp[1])
            label = str(sp[2]) if len(sp) > 2 and sp[2] else "fault"
            ax.axvspan(t0, t1, color="tab:orange", alpha=0.2, zorder=0, lw=0)
            if top:
                ax.annotate(label, xy=(t0, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(2, -10), textcoords="offset points", fontsize=7,
                            color="tab:orange")


def _uwb_event_times(log):
    """(rejected, corrupted) tick times: the firmware rejected or gated a UWB range
    (``fw_gated_mask``, else increments of ``fw_range_gated`` / ``fw_fix_rejected`` /
    ``fw_uwb_rejected``) and the world delivered a corrupted one (``uwb_corrupt_mask``)."""
    t = _c(log, "t_s")
    if t is None:
        return None, None
    rej = None
    gm = _c(log, "fw_gated_mask")
    if gm is not None and np.isfinite(gm).any():
        rej = t[np.nan_to_num(gm) > 0]
    else:
        hits = np.zeros(t.shape, dtype=bool)
        found = False
        for name in ("fw_range_gated", "fw_fix_rejected", "fw_uwb_rejected"):
            c = _c(log, name)
            if c is not None and np.isfinite(c).any():
                found = True
                d = np.diff(np.nan_to_num(c), prepend=np.nan_to_num(c[:1]))
                hits |= d > 0
        if found:
            rej = t[hits]
    cm = _c(log, "uwb_corrupt_mask")
    cor = t[np.nan_to_num(cm) > 0] if cm is not None and np.isfinite(cm).any() else None
    return rej, cor


def _rug(ax, times, y_frac, color, label):
    if times is None or not len(times):
        return
    ax.plot(times, np.full(len(times), y_frac), ls="none", marker="|", ms=6, color=color,
            transform=ax.get_xaxis_transform(), label=f"{label} ({len(times)})")


def _draw_xy(ax, log, color, label, *, primary: bool, show_estimate: bool):
    x, y = _c(log, "x_m"), _c(log, "y_m")
    if x is None or y is None:
        return
    ax.plot(x, y, color=color, lw=1.6 if primary else 1.1, label=f"{label} truth")
    if show_estimate:
        ex, ey = _c(log, "est_x_m"), _c(log, "est_y_m")
        if ex is not None and ey is not None:
            ax.plot(ex, ey, color=color, lw=0.7, ls=":", alpha=0.9, label=f"{label} estimate")
    ax.plot(x[0], y[0], marker="o", color=color, ms=7, mec="k", ls="none")
    ax.plot(x[-1], y[-1], marker="s", color=color, ms=5, mec="k", ls="none")


def _draw_ref(ax, log):
    xr, yr = _c(log, "ref_x_m"), _c(log, "ref_y_m")
    if xr is None or yr is None:
        return
    t = _c(log, "t_s")
    keep = t >= 0.0 if t is not None else slice(None)
    ax.plot(xr[keep], yr[keep], color="k", lw=1.0, ls="--", label="reference", zorder=1)
    if np.any(keep):
        i0 = int(np.argmax(keep)) if t is not None else 0
        ax.plot(xr[i0], yr[i0], marker="x", color="k", ms=8, mew=2, ls="none",
                label="reference at t=0")


def _draw_anchors(ax, anchors):
    if not anchors:
        return
    a = np.asarray([tuple(p)[:2] for p in anchors], dtype=float)
    ax.plot(a[:, 0], a[:, 1], marker="^", color="tab:green", ms=9, mec="k", ls="none",
            label="UWB anchors")
    for i, (ax_, ay_) in enumerate(a):
        ax.annotate(f"A{i}", (ax_, ay_), xytext=(4, 4), textcoords="offset points",
                    fontsize=8)


def _legend(ax, **kw):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _finish_xy(ax):
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    _legend(ax, loc="best", fontsize=7, framealpha=0.8)
    ax.set_title("path (o start, s end)", fontsize=9)


def _layout(nright: int, figsize):
    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(nright, 2, width_ratios=(1.0, 1.25), hspace=0.12, wspace=0.18,
                          left=0.06, right=0.98, bottom=0.06, top=0.90)
    ax_xy = fig.add_subplot(gs[:, 0])
    right = [fig.add_subplot(gs[0, 1])]
    for i in range(1, nright):
        right.append(fig.add_subplot(gs[i, 1], sharex=right[0]))
    for ax in right[:-1]:
        ax.tick_params(labelbottom=False)
    right[-1].set_xlabel("t [s]")
    for ax in right:
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="0.5", lw=0.6)
    return fig, ax_xy, right


def plot_run(log: LogLike, summary: Optional[Mapping[str, Any]] = None,
             path: Union[str, Path] = "run.png", *,
             spans: Optional[Iterable[Span]] = None,
             overlays: Optional[Union[Mapping[str, LogLike], Sequence[Tuple[str, LogLike]]]] = None,
             anchors: Optional[Sequence[Sequence[float]]] = None,
             show_estimate: bool = True, title: Optional[str] = None,
             dpi: int = 110) -> Path:
    """Write a one-page PNG of a run and return its path.

    Panels: left, XY path - truth (solid) and firmware estimate (dotted) over
    the reference (dashed; x at the reference's t = 0 point), start (o) and end
    (s) markers, optional UWB ``anchors`` [(x, y[, z]), ...].  Right, against
    t: tilt theta [deg] with the settling band +/-max(2 %|theta0|, 0.01 rad)
    and the settling time; e_x, e_y [m]; e_delta [deg]; tau_v, tau_w [N*m].

    ``summary``: a :func:`pytwip.metrics.summarize` dict (computed if None)
    whose key figures go into the title.  ``spans``: time spans
    ``(t0, t1[, label])`` shaded orange (faults).  ``overlays``: other runs
    ``{label: log}`` or ``[(label, log), ...]`` drawn thinner in other colours
    on every panel.  Pre-release samples (t < 0) are on a grey background.
    A diverged run is drawn only up to ``AFTER_DIVERGENCE_S`` past its
    divergence (marked by a dash-dot line); the tilt axis is limited to
    +/-``TILT_YLIM_DEG``.
    """
    path = Path(path)
    if summary is None:
        summary = _m.summarize(log)
    spans = list(spans or [])
    log, t_div = _cut(log, summary)
    extra = [(lab, _cut(lg)[0]) for lab, lg in _norm_overlays(overlays)]

    fig, ax_xy, (ax_th, ax_e, ax_d, ax_tau) = _layout(4, (15.0, 9.5))
    t = _c(log, "t_s")

    _draw_ref(ax_xy, log)
    _draw_xy(ax_xy, log, _COLORS[0], "run", primary=True, show_estimate=show_estimate)
    for k, (lab, lg) in enumerate(extra):
        _draw_xy(ax_xy, lg, _OVERLAY_COLORS[k % len(_OVERLAY_COLORS)], str(lab), primary=False,
                 show_estimate=False)
    _draw_anchors(ax_xy, anchors)
    _finish_xy(ax_xy)

    # tilt
    th = _c(log, "theta_rad")
    ax_th.plot(t, th * _DEG, color=_COLORS[0], lw=1.2, label="theta")
    eth = _c(log, "est_theta_rad")
    if show_estimate and eth is not None:
        ax_th.plot(t, eth * _DEG, color=_COLORS[0], lw=0.7, ls=":", label="theta estimate")
    band = summary.get("tilt_band_rad")
    if band is not None:
        ax_th.axhspan(-band * _DEG, band * _DEG, color="tab:green", alpha=0.15, lw=0,
                      label=f"settling band +/-{band * _DEG:.2f} deg")
    ts = summary.get("tilt_settling_s")
    if ts is not None:
        ax_th.axvline(ts, color="tab:green", lw=1.0, ls="--", label=f"settled {ts:.2f} s")
    ax_th.set_ylabel("theta [deg]")

    # errors
    ex, ey, ed = _errors(log)
    if ex is not None:
        ax_e.plot(t, ex, color="tab:blue", lw=1.1, label="e_x")
        ax_e.plot(t, ey, color="tab:red", lw=1.1, label="e_y")
        ax_d.plot(t, ed * _DEG, color="tab:purple", lw=1.1, label="e_delta")
    for key, col in (("ex_settling_s", "tab:blue"), ("ey_settling_s", "tab:red")):
        if summary.get(key) is not None:
            ax_e.axvline(summary[key], color=col, lw=0.8, ls="--")
    if summary.get("edelta_settling_s") is not None:
        ax_d.axvline(summary["edelta_settling_s"], color="tab:purple", lw=0.8, ls="--")
    rej, cor = _uwb_event_times(log)
    _rug(ax_e, cor, 0.10, "tab:olive", "UWB ranges corrupted by the world")
    _rug(ax_e, rej, 0.04, "k", "UWB rejected by the firmware")
    ax_e.set_ylabel("Kanayama e_x, e_y [m]")
    ax_d.set_ylabel("e_delta [deg]")

    # torques
    for col, lab, colr in (("tau_v_nm", "tau_v", "tab:blue"), ("tau_w_nm", "tau_w", "tab:red")):
        v = _c(log, col)
        if v is not None:
            ax_tau.plot(t, v, color=colr, lw=1.0, label=lab)
    ax_tau.set_ylabel("torque [N*m]")

    for k, (lab, lg) in enumerate(extra):
        colr = _OVERLAY_COLORS[k % len(_OVERLAY_COLORS)]
        tt = _c(lg, "t_s")
        if tt is None:
            continue
        if _c(lg, "theta_rad") is not None:
            ax_th.plot(tt, _c(lg, "theta_rad") * _DEG, color=colr, lw=0.8, alpha=0.8,
                       label=f"{lab} theta")
        oex, oey, oed = _errors(lg)
        if oex is not None:
            ax_e.plot(tt, oex, color=colr, lw=0.7, alpha=0.8, label=f"{lab} e_x")
            ax_e.plot(tt, oey, color=colr, lw=0.7, alpha=0.8, ls="--", label=f"{lab} e_y")
            ax_d.plot(tt, oed * _DEG, color=colr, lw=0.7, alpha=0.8, label=f"{lab} e_delta")
        for cname, ls in (("tau_v_nm", "-"), ("tau_w_nm", "--")):
            v = _c(lg, cname)
            if v is not None:
                ax_tau.plot(tt, v, color=colr, lw=0.7, ls=ls, alpha=0.8,
                            label=f"{lab} {cname[:5]}")

    t_min = float(np.nanmin(t)) if t is not None and t.size else 0.0
    _shade([ax_th, ax_e, ax_d, ax_tau], t_min, spans)
    _mark_divergence([ax_th, ax_e, ax_d, ax_tau], t_div, "k")
    _clip_tilt(ax_th)
    for ax in (ax_th, ax_e, ax_d, ax_tau):
        _legend(ax, loc="upper right", fontsize=7, ncol=3, framealpha=0.8)

    head = title or " / ".join(str(summary.get(k) or "?") for k in ("traj", "ctrl", "profile"))
    fig.suptitle(f"{head}\n{_key_figures(summary)}", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def plot_compare(logs: Mapping[str, LogLike], path: Union[str, Path] = "compare.png", *,
                 summaries: Optional[Mapping[str, Mapping[str, Any]]] = None,
                 spans: Optional[Iterable[Span]] = None,
                 anchors: Optional[Sequence[Sequence[float]]] = None,
                 title: Optional[str] = None, dpi: int = 110,
                 errors: str = "distance",
                 colors: Optional[Mapping[str, str]] = None) -> Path:
    """Overlay several runs ``{label: log}`` in one PNG and return its path.

    Left: XY paths over the reference of the first run.  Right, against t:
    theta [deg], the tracking error, e_delta [deg], tau_v [N*m], tau_w [N*m].
    ``errors="distance"`` draws the error as the distance to the reference
    sqrt(e_x^2 + e_y^2) [m]; ``errors="components"`` draws e_x and e_y [m]
    on two panels (the paper's Figures 10-12).  ``colors``: ``{label:
    colour}`` (so one combination keeps its colour across figures); labels
    not in it take the default cycle.  The legend carries each run's
    tilt settling time and CFI (from ``summaries`` or computed).  Diverged
    runs are cut ``AFTER_DIVERGENCE_S`` after divergence, as in plot_run.
    """
    if errors not in ("distance", "components"):
        raise ValueError(f"errors must be 'distance' or 'components', not {errors!r}")
    if not logs:
        raise ValueError("plot_compare needs at least one log")
    path = Path(path)
    items = list(logs.items())
    if summaries is None:
        summaries = {}
        for lab, lg in items:
            try:
                summaries[lab] = _m.summarize(lg)
            except (KeyError, ValueError):
                summaries[lab] = {}
    split = errors == "components"
    if split:
        fig, ax_xy, (ax_th, ax_dist, ax_ey, ax_d, ax_tv, ax_tw) = _layout(6, (15.0, 12.5))
    else:
        fig, ax_xy, (ax_th, ax_dist, ax_d, ax_tv, ax_tw) = _layout(5, (15.0, 11.0))
        ax_ey = None
    _draw_ref(ax_xy, items[0][1])
    t_min = 0.0
    colors = dict(colors or {})

    def colour_of(k, lab):
        return colors.get(lab) or _COLORS[k % len(_COLORS)]
    for k, (lab, lg) in enumerate(items):
        colr = colour_of(k, lab)
        s = summaries.get(lab) or {}
        # on a path with heading jumps (the hexagon) the release transient's settling
        tkey, tname = (("tilt_settling_release_s", "tilt (release)")
                       if s.get("n_reference_jumps") and "tilt_settling_release_s" in s
                       else ("tilt_settling_s", "tilt"))
        tag = (f"{lab} ({tname} {_fmt(s.get(tkey), none='n.s.')} s, "
               f"CFI {_fmt(s.get('cfi'), '{:.3f}')}"
               + (", DIVERGED" if s.get("diverged") else "") + ")")
        lg, t_div = _cut(lg, s or None)
        _draw_xy(ax_xy, lg, colr, str(lab), primary=(k == 0), show_estimate=False)
        t = _c(lg, "t_s")
        if t is None:
            continue
        if t.size:
            t_min = min(t_min, float(np.nanmin(t)))
        th = _c(lg, "theta_rad")
        if th is not None:
            ax_th.plot(t, th * _DEG, color=colr, lw=1.0, label=tag)
        ex, ey, ed = _errors(lg)
        if ex is not None:
            if split:
                ax_dist.plot(t, ex, color=colr, lw=1.0, label=str(lab))
                ax_ey.plot(t, ey, color=colr, lw=1.0, label=str(lab))
            else:
                ax_dist.plot(t, np.hypot(ex, ey), color=colr, lw=1.0, label=str(lab))
            ax_d.plot(t, ed * _DEG, color=colr, lw=1.0, label=str(lab))
        for ax, cname in ((ax_tv, "tau_v_nm"), (ax_tw, "tau_w_nm")):
            v = _c(lg, cname)
            if v is not None:
                ax.plot(t, v, color=colr, lw=0.9, label=str(lab))
    _draw_anchors(ax_xy, anchors)
    _finish_xy(ax_xy)
    ax_th.set_ylabel("theta [deg]")
    ax_dist.set_ylabel("e_x [m]" if split else "|e| [m]")
    ax_d.set_ylabel("e_delta [deg]")
    ax_tv.set_ylabel("tau_v [N*m]")
    ax_tw.set_ylabel("tau_w [N*m]")
    right = [ax_th, ax_dist, ax_d, ax_tv, ax_tw]
    if split:
        ax_ey.set_ylabel("e_y [m]")
        right.insert(2, ax_ey)
    for k, (lab, lg) in enumerate(items):
        _mark_divergence(right, _divergence_time(lg, summaries.get(lab) or None),
                         colour_of(k, lab))
    _clip_tilt(ax_th)
    _shade(right, t_min, list(spans or []))
    _legend(ax_th, loc="upper right", fontsize=7, framealpha=0.8)
    fig.suptitle(title or f"comparison of {len(items)} runs  -  {_m.CFI_DEFINITION}",
                 fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
