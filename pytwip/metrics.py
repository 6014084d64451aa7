"""Figures of merit for a twip run (docs/model.md §4).

A *run log* is a mapping of column name -> 1-D numpy float array, all of equal
length, written by the SIL runner (and to ``log.csv`` with the names as the
header).  Time ``t_s = 0`` is the release of the vehicle; samples with
``t_s < 0`` (the rig still holding the body) are **ignored by every metric**
here.  The columns are::

    t_s
    x_m y_m delta_rad v_mps w_radps theta_rad theta_rate_radps          truth
    est_x_m est_y_m est_delta_rad est_v_mps est_w_radps
    est_theta_rad est_theta_rate_radps                                  estimate
    ref_x_m ref_y_m ref_delta_rad ref_v_mps ref_w_radps                 reference
    e_x_m e_y_m e_delta_rad          Kanayama errors from truth (kanayama_errors)
    tau_l_nm tau_r_nm tau_v_nm tau_w_nm                                 commanded
    s1 s2 v_d_mps w_d_radps mode     (mode 0 IDLE, 1 BALANCE, 2 TRACK)

Conventions of the low-level functions (they return plain Python floats):

* ``settling_time`` returns ``math.inf`` when the signal is still outside its
  band at the last sample ("did not settle within the run").
* ``cfi`` and ``rms`` return ``math.nan`` when they are undefined (no samples,
  zero duration, or a constant distance for the CFI normalisation).

``summarize`` turns every non-finite number into ``None`` so that the summary
is strict JSON (``json.dumps(summary, allow_nan=False)`` works).  In a summary,
a ``null`` settling time therefore means "did not settle before the end of the
run" (``summary["settled"][key]`` is false and ``summary["not_settled_why"]``
says why: outside the band at the end, or a final stay inside it shorter than
``SETTLE_MIN_DWELL_S`` or no longer than an earlier stay that ended outside
it; see ``settling_status``) and a ``null`` figure that depends on
it (RMS after settling, max tilt after settling) means "undefined because the
signal never settled". The ``steady_*`` figures use a fixed window instead
(t >= ``STEADY_FROM_S`` after release) and exist for every run long enough.
"""
from __future__ import annotations

import csv
import math
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from . import paper as _paper

__all__ = [
    "CFI_DEFINITION",
    "SETTLING_DEFINITION",
    "STEADY_DEFINITION",
    "SETTLE_MIN_DWELL_S",
    "STEADY_FROM_S",
    "settling_status",
    "OVERSHOOT_DEFINITION",
    "DEFAULT_FLOOR_RAD",
    "DEFAULT_FLOOR_M",
    "DEFAULT_DIVERGE_POS_ERR_M",
    "LOG_COLUMNS",
    "wrap_pi",
    "kanayama_errors",
    "settling_band",
    "settling_time",
    "reference_jumps",
    "segment_settling",
    "overshoot_pct",
    "cfi",
    "rms",
    "peak_abs",
    "divergence",
    "wheel_rates",
    "back_within",
    "summarize",
    "format_summary",
    "fmt_num",
    "json_safe",
    "read_log_csv",
    "write_log_csv",
]

#: Absolute floor of the settling band for angles (docs/model.md §4).
DEFAULT_FLOOR_RAD = 0.01
#: Absolute floor of the settling band for positions (docs/model.md §4).
DEFAULT_FLOOR_M = 0.01
#: Position error (inertial distance to the reference) that counts as divergence.
DEFAULT_DIVERGE_POS_ERR_M = 2.0
#: Radius used for the "fraction of points within" figure of the experiment.
WITHIN_RADIUS_M = 0.1
#: A settling time counts only if the signal then stays inside its band for at
#: least this long before the end of the run (or of its segment), and longer
#: than any earlier stay in the band that ended with it leaving again: a
#: final stay shorter than that cannot be told from a signal passing through.
SETTLE_MIN_DWELL_S = 1.0
#: Start of the steady-state window (s after release) of the ``steady_*``
#: figures. docs/firmware.md (Results): the slowest release transient of the
#: position errors of a run that does not diverge (paper profile, 2 % band)
#: ends by 9.7 s (trifolium e_x), and from 8 s on the realistic circle's RMS
#: errors no longer change; 10 s leaves two thirds of the shortest default run.
STEADY_FROM_S = 10.0

SETTLING_DEFINITION = (
    "settling time = last time the signal is outside the band "
    "+/-max(2 % of |s(0)|, floor) (floor 0.01 rad or 0.01 m), "
    "linearly interpolated to the band crossing; t = 0 is the release; "
    f"not settled if it is outside the band at the end, or if its final stay inside "
    f"lasts less than {SETTLE_MIN_DWELL_S:g} s or no longer than an earlier stay that "
    f"ended outside the band"
)
STEADY_DEFINITION = (
    f"steady state = t >= {STEADY_FROM_S:g} s after release (the release transient is over): "
    "time-weighted RMS of x - x_r, y - y_r and of the distance to the reference, max |theta|"
)
OVERSHOOT_DEFINITION = (
    "overshoot = largest excursion past zero opposite to the sign of s(0), "
    "in % of |s(0)|"
)
CFI_DEFINITION = (
    "CFI = (1/T) * integral of d*(t) dt over the run (t >= 0), "
    "d = sqrt(e_x^2 + e_y^2), d* = (d - min d) / (max d - min d); "
    "0 = coincides at once, smaller is better"
)

LOG_COLUMNS = (
    "t_s",
    "x_m", "y_m", "delta_rad", "v_mps", "w_radps", "theta_rad", "theta_rate_radps",
    "est_x_m", "est_y_m", "est_delta_rad", "est_v_mps", "est_w_radps",
    "est_theta_rad", "est_theta_rate_radps",
    "ref_x_m", "ref_y_m", "ref_delta_rad", "ref_v_mps", "ref_w_radps",
    "e_x_m", "e_y_m", "e_delta_rad",
    "tau_l_nm", "tau_r_nm", "tau_v_nm", "tau_w_nm",
    "s1", "s2", "v_d_mps", "w_d_radps", "mode",
)


# --------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------


#: The paper experiment's tilt criterion (docs/model.md §7): within +/-1.5 deg after settling.
EXPERIMENT_TILT_BAND_RAD = math.radians(1.5)

def wrap_pi(a):
    """Wrap angle(s) to the half-open interval (-pi, pi].

    ``wrap_pi(pi) == pi`` and ``wrap_pi(-pi) == pi``.  Works element-wise on
    arrays; returns a float for scalar input.
    """
    arr = np.asarray(a, dtype=float)
    out = np.pi - np.mod(np.pi - arr, 2.0 * np.pi)
    return float(out) if out.ndim == 0 else out


def kanayama_errors(x, y, delta, xr, yr, deltar):
    """Kanayama body-frame tracking errors (docs/model.md §2.1), vectorised.

    ::

        e_x     =  (x_r - x) cos(delta) + (y_r - y) sin(delta)
        e_y     = -(x_r - x) sin(delta) + (y_r - y) cos(delta)
        e_delta =  wrap(delta_r - delta)   in (-pi, pi]

    e_x > 0 means the reference is ahead of the vehicle, e_y > 0 that it is to
    its left.  Inputs broadcast against each other; returns ``(e_x, e_y,
    e_delta)`` as arrays (or floats if every input is a scalar).
    """
    x, y, delta, xr, yr, deltar = (np.asarray(v, dtype=float)
                                   for v in (x, y, delta, xr, yr, deltar))
    dx = xr - x
    dy = yr - y
    c = np.cos(delta)
    s = np.sin(delta)
    ex = dx * c + dy * s
    ey = -dx * s + dy * c
    ed = np.asarray(wrap_pi(deltar - delta), dtype=float)
    if ex.ndim == 0 and ey.ndim == 0 and ed.ndim == 0:
        return float(ex), float(ey), float(ed)
    ex, ey, ed = np.broadcast_arrays(ex, ey, ed)
    return np.array(ex), np.array(ey), np.array(ed)


# --------------------------------------------------------------------------
# Helpers on (t, s)
# --------------------------------------------------------------------------

def _released(t, *signals):
    """Return t and signals restricted to t >= 0 (the release), as float arrays."""
    t = np.asarray(t, dtype=float).ravel()
    sig = [np.asarray(s, dtype=float).ravel() for s in signals]
    for s in sig:
        if s.shape != t.shape:
            raise ValueError(f"signal length {s.shape[0]} != time length {t.shape[0]}")
    keep = t >= 0.0
    if keep.all():                      # nothing before the release: the arrays as given
        return (t, *sig)
    return (t[keep], *[s[keep] for s in sig])


def _trapz(y, x):
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def settling_band(s0: float, floor: float) -> float:
    """Half-width of the settling band: ``max(0.02 * |s0|, floor)``."""
    return max(0.02 * abs(float(s0)), float(floor))


def _settling_raw(t, s, floor: float):
    """``(crossing time, end time, longest earlier stay)`` of settling_time
    without the dwell rule; the last is the longest stretch of time the
    signal spent inside the band before leaving it again (0 if none)."""
    t, s = _released(t, s)
    if t.size == 0:
        return math.nan, math.nan, 0.0
    t_end = float(t[-1])
    band = settling_band(s[0], floor) if np.isfinite(s[0]) else float(floor)
    outside = ~(np.abs(s) <= band)          # NaN counts as outside
    if not outside.any():
        return 0.0, t_end, 0.0
    i = int(np.nonzero(outside)[0][-1])
    # earlier stays inside the band that ended with the signal leaving it:
    # from the first inside sample after an outside one (or t = 0) to the
    # next outside sample
    flips = np.flatnonzero(np.diff(outside.astype(np.int8)))   # k: outside[k] != outside[k+1]
    enters = t[flips[outside[flips]] + 1]          # outside at k, inside from k + 1
    leaves = t[flips[~outside[flips]] + 1]         # inside at k, outside from k + 1
    if not outside[0]:
        enters = np.concatenate(([t[0]], enters))
    # enters and leaves alternate, starting with an enter: the k-th leave ends the
    # k-th stay (a last enter without a leave is the final stay, not counted here)
    stays = leaves - enters[:leaves.size]
    stay = float(stays.max()) if stays.size else 0.0
    if i == t.size - 1:
        return math.inf, t_end, stay
    si, sj = s[i], s[i + 1]
    if not np.isfinite(si):
        return float(t[i + 1]), t_end, stay
    target = math.copysign(band, si)
    lam = (si - target) / (si - sj)         # si outside, sj inside => 0 < lam <= 1
    return float(t[i] + lam * (t[i + 1] - t[i])), t_end, stay


def settling_time(t, s, floor: float = DEFAULT_FLOOR_RAD, min_dwell_s: float = 0.0) -> float:
    """Settling time of ``s`` (docs/model.md §4.1), in the units of ``t``.

    Only samples with ``t >= 0`` are used; ``s(0)`` is the first of them.  The
    band is ``+/- max(0.02 * |s(0)|, floor)`` (floor 0.01 rad for angles,
    0.01 m for positions).  The settling time is the last time the signal is
    outside the band: the crossing into the band after the last outside
    sample, linearly interpolated between that sample and the next one (a
    non-finite sample counts as outside; if it is the last outside one the
    next sample's time is used).

    Returns ``0.0`` if the signal is never outside the band, ``math.inf`` if
    it is still outside at the last sample (not settled within the run), and
    ``math.nan`` if there is no sample at ``t >= 0``.  With ``min_dwell_s`` >
    0 the dwell rule of :func:`settling_status` applies too (``inf`` when the
    final stay in the band is too short to count); ``summarize`` uses it with
    ``SETTLE_MIN_DWELL_S``.
    """
    if min_dwell_s > 0.0:
        return settling_status(t, s, floor, min_dwell_s)[0]
    return _settling_raw(t, s, floor)[0]


def settling_status(t, s, floor: float, min_dwell_s: float = SETTLE_MIN_DWELL_S):
    """``(settling time, why)`` with the dwell rule: the signal has settled
    only if its final stay in the band, from the settling time to the end of
    the samples, lasts at least ``min_dwell_s`` *and* longer than every
    earlier stay in the band that ended with the signal leaving it again (a
    noisy signal that wanders in and out of its band has not settled because
    the run ended during one of its stays).

    ``why`` is ``None`` when it settled, else ``"outside the band at the
    end"``, ``"inside the band only for the last X s, D s needed"``,
    ``"inside the band only for the last X s, after an earlier stay of Y s
    that ended outside it"`` or ``"no samples"``; the time is then ``inf``
    (``nan`` without samples)."""
    ts, t_end, stay = _settling_raw(t, s, floor)
    if math.isnan(ts):
        return math.nan, "no samples"
    if math.isinf(ts):
        return math.inf, "outside the band at the end"
    final = t_end - ts
    if final < min_dwell_s:
        return math.inf, (f"inside the band only for the last {final:.2f} s, "
                          f"{min_dwell_s:g} s needed")
    if stay > 0.0 and final <= stay:
        return math.inf, (f"inside the band only for the last {final:.2f} s, after an "
                          f"earlier stay of {stay:.2f} s that ended outside it")
    return ts, None


def overshoot_pct(t, s) -> float:
    """Overshoot of ``s`` in percent of ``|s(0)|`` (docs/model.md §4).

    The largest excursion past zero on the side opposite to the sign of
    ``s(0)`` (first sample with ``t >= 0``), as ``100 * max(-sign(s0) * s) /
    |s0|`` over samples with ``t >= 0``.  Returns ``0.0`` if the signal never
    crosses to the other side, and ``0.0`` if ``s(0) == 0`` (no initial sign
    to overshoot; a signal that starts at zero has no overshoot by this
    definition).  Non-finite samples are skipped; ``nan`` without samples.
    """
    t, s = _released(t, s)
    if t.size == 0 or not np.isfinite(s[0]):
        return math.nan
    s0 = float(s[0])
    if s0 == 0.0:
        return 0.0
    opp = -math.copysign(1.0, s0) * s
    opp = opp[np.isfinite(opp)]
    peak = float(np.max(opp)) if opp.size else 0.0
    return max(peak, 0.0) / abs(s0) * 100.0


def cfi(t, ex, ey) -> float:
    """Coincidence factor indicator (docs/model.md §4; paper section 5).

    ``d = sqrt(e_x^2 + e_y^2)``, ``d* = (d - min d) / (max d - min d)``,
    ``CFI = (1/T) * integral d* dt`` with the trapezoid rule on the (possibly
    non-uniform) samples with ``t >= 0``; ``T`` is the time they span.  For
    uniform sampling this is about the mean of ``d*``.  ``CFI`` lies in
    [0, 1]; smaller means the path coincides with the reference sooner and
    for longer.  Returns ``nan`` if undefined (fewer than two samples, zero
    duration, a non-finite sample, or ``max d == min d``).  See
    ``CFI_DEFINITION``.
    """
    t, ex, ey = _released(t, ex, ey)
    if t.size < 2:
        return math.nan
    d = np.hypot(ex, ey)
    if not np.all(np.isfinite(d)):
        return math.nan
    T = float(t[-1] - t[0])
    lo, hi = float(np.min(d)), float(np.max(d))
    if T <= 0.0 or hi <= lo:
        return math.nan
    dn = (d - lo) / (hi - lo)
    return _trapz(dn, t) / T


def rms(t, s, t_from: float = 0.0) -> float:
    """Time-weighted RMS of ``s`` over samples with ``t >= max(t_from, 0)``.

    ``sqrt((1/T) * integral s^2 dt)`` with the trapezoid rule, so a
    non-uniformly sampled log is weighted by time, not by sample count (for
    uniform sampling it equals the sample RMS up to the half-weight of the two
    end samples).  One sample -> ``|s|``; none, or ``t_from`` not finite ->
    ``nan``.
    """
    if t_from is None or not math.isfinite(t_from):
        return math.nan
    t, s = _released(t, s)
    keep = t >= t_from
    t, s = t[keep], s[keep]
    if t.size == 0:
        return math.nan
    if t.size == 1 or t[-1] <= t[0]:
        return float(np.sqrt(np.mean(s * s)))
    return math.sqrt(_trapz(s * s, t) / float(t[-1] - t[0]))


def peak_abs(t, s, t_from: float = 0.0) -> float:
    """``max |s|`` over samples with ``t >= max(t_from, 0)`` (``nan`` if none).

    A non-finite sample makes the peak ``inf`` (it is reported, not hidden).
    """
    if t_from is None or not math.isfinite(t_from):
        return math.nan
    t, s = _released(t, s)
    s = s[t >= t_from]
    if s.size == 0:
        return math.nan
    a = np.abs(s)
    if not np.all(np.isfinite(a)):
        return math.inf
    return float(np.max(a))


def tilt_estimate_error(t, est_theta, theta, t_from: float = 2.0):
    """``(RMS, max |.|)`` of the firmware's tilt estimate less the true tilt,
    ``est_theta - theta`` [rad], over samples with ``t >= max(t_from, 0)``
    (:func:`rms`, :func:`peak_abs`; ``nan`` if none). The default 2 s leaves out
    the release transient."""
    e = np.asarray(est_theta, dtype=float) - np.asarray(theta, dtype=float)
    return rms(t, e, t_from), peak_abs(t, e, t_from)


def divergence(t, theta, pos_err, *, max_pos_err_m: float = DEFAULT_DIVERGE_POS_ERR_M):
    """Detect divergence over samples with ``t >= 0``.

    Diverged if ``|theta| > pi/2`` (the body has fallen), if the position
    error ``pos_err`` (inertial distance to the reference) exceeds
    ``max_pos_err_m`` (default 2 m), or if the tilt is non-finite, at any
    sample. A non-finite position error means there is no reference at that
    sample (the firmware left TRACK, e.g. a failsafe to BALANCE or a tip-over
    cut to IDLE) and is not by itself a divergence.  Returns ``(diverged, t_first, reason)`` with ``t_first`` the time
    of the first offending sample (``None`` if not diverged) and ``reason``
    one of ``"fell"``, ``"position_error"``, ``"non_finite"`` or ``None``.
    """
    t, theta, pos_err = _released(t, theta, pos_err)
    fell = np.abs(theta) > (math.pi / 2.0)
    with np.errstate(invalid="ignore"):
        lost = np.abs(pos_err) > max_pos_err_m       # NaN (no reference) compares False
    bad = ~np.isfinite(theta)
    any_bad = fell | lost | bad
    if not any_bad.any():
        return False, None, None
    i = int(np.nonzero(any_bad)[0][0])
    reason = "non_finite" if bad[i] else ("fell" if fell[i] else "position_error")
    return True, float(t[i]), reason


def wheel_rates(v, w, theta_rate, r_l_m: float, r_r_m: float, d_m: float):
    """The two motor shafts' speeds at the wheel [rad/s] (left, right): each
    wheel's rolling rate (v -/+ D w) / r less the body's pitch rate (the motor
    turns the wheel against the body, as its encoder sees it; docs/model.md
    §1.1, §5.3), from the plant's v, w and theta rate on the no-slip kinematics."""
    v, w, q = (np.asarray(a, dtype=float) for a in (v, w, theta_rate))
    return (v - d_m * w) / r_l_m - q, (v + d_m * w) / r_r_m - q


def back_within(t, err, t_push_s: float, band: float) -> float:
    """How long after ``t_push_s`` the signal ``err`` (e.g. the distance to the
    reference) took to come back within ``band`` for good: the time from the
    push to the first sample from which every later sample is below ``band``
    (0 if it never left the band after the push); ``nan`` if the last sample
    is not below ``band`` (not back by the end) or there is no sample after
    the push."""
    t, e = _released(t, err)
    keep = t >= t_push_s
    t, e = t[keep], e[keep]
    if t.size == 0:
        return math.nan
    with np.errstate(invalid="ignore"):
        out = ~(np.abs(e) < band)          # NaN counts as out of the band
    if out[-1]:
        return math.nan
    if not out.any():
        return 0.0
    i = int(np.nonzero(out)[0][-1]) + 1
    return float(t[i] - t_push_s)


# --------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------

def json_safe(obj):
    """Recursively convert numpy scalars/arrays to Python types and every
    non-finite float to ``None`` (strict JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _col(log: Mapping[str, Any], name: str) -> Optional[np.ndarray]:
    if name not in log:
        return None
    return np.asarray(log[name], dtype=float).ravel()



def reference_jumps(t, ref_delta, jump_rad: float = 0.3) -> np.ndarray:
    """Times (t > 0) at which the reference heading jumps by more than
    ``jump_rad`` between two samples (e.g. the hexagon's vertices)."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(ref_delta, dtype=float)
    ok = (t >= 0) & np.isfinite(d)
    t, d = t[ok], d[ok]
    if t.size < 2:
        return np.zeros(0)
    step = np.abs(wrap_pi(np.diff(d)))
    return t[1:][step > jump_rad]


def segment_settling(t, s, breaks, floor: float, min_dwell_s: float = 0.0, status: bool = False):
    """Settling time of ``s`` within each segment between reference jumps,
    measured from the segment's start (same band rule as ``settling_time``,
    ``min_dwell_s`` before the segment's end).
    Returns one value per segment: the release transient first, then one
    per jump; ``inf`` where the signal is still outside at the segment's end;
    ``nan`` for a segment without samples or (``min_dwell_s`` > 0) shorter
    than ``min_dwell_s`` (cut by the end of the run). ``status``: ``(time, why)`` pairs of ``settling_status`` instead."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float)
    edges = [0.0] + [float(b) for b in breaks] + [np.inf]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        w = (t >= a) & (t < b)
        if not w.any() or (min_dwell_s > 0.0 and float(t[w][-1]) - a < min_dwell_s):
            # no samples, or cut by the end of the run before it could be judged
            # (e.g. a heading jump on the last tick): no figure for the segment
            out.append((float("nan"), "no samples") if status else float("nan"))
        elif status:
            out.append(settling_status(t[w] - a, s[w], floor, min_dwell_s))
        else:
            out.append(settling_time(t[w] - a, s[w], floor, min_dwell_s))
    return out


def _segment_tilt_metrics(log, t, theta, floor_rad):
    """Tilt figures for paths with abrupt heading changes: the release
    transient's settling (before the first jump), the worst re-settling after
    a jump and the largest tilt a jump causes. Without jumps the release
    figure equals the whole-run settling time."""
    if "ref_delta_rad" not in log:
        return {}, {}
    jumps = reference_jumps(t, np.asarray(log["ref_delta_rad"], dtype=float))
    seg = segment_settling(t, theta, jumps, floor_rad, SETTLE_MIN_DWELL_S, status=True)
    out = {"tilt_settling_release_s": seg[0][0], "n_reference_jumps": int(jumps.size)}
    why = {"tilt_settling_release_s": seg[0][1]}
    if jumps.size:
        after = [v for v in seg[1:] if not math.isnan(v[0])]
        worst = max(after, key=lambda v: v[0]) if after else (None, "no samples")
        out["tilt_settling_after_jump_max_s"] = worst[0]
        why["tilt_settling_after_jump_max_s"] = worst[1]
        out["tilt_peak_after_jumps_rad"] = peak_abs(t, theta, float(jumps[0]))
    return out, why


def summarize(log: Mapping[str, Any], *, traj: Optional[str] = None,
              ctrl: Optional[str] = None, profile: Optional[str] = None,
              duration_s: Optional[float] = None, wall_s: Optional[float] = None,
              rms_from_s: Optional[float] = None,
              floor_rad: float = DEFAULT_FLOOR_RAD, floor_m: float = DEFAULT_FLOOR_M,
              max_pos_err_m: float = DEFAULT_DIVERGE_POS_ERR_M,
              figures: Optional[Sequence[str]] = None) -> dict:
    """Compute every figure of merit of a run; returns a strict-JSON dict.

    ``figures``: compute only the groups of figures these keys belong to (the
    same code and values; a batch's per-vehicle metrics use it, see
    hil_sim.batch.BATCH_SUMMARY_KEYS); the other keys may then be missing.

    Required columns: ``t_s, x_m, y_m, theta_rad, ref_x_m, ref_y_m``; if the
    Kanayama errors ``e_x_m, e_y_m, e_delta_rad`` are missing they are
    computed with ``kanayama_errors`` from truth (needs ``delta_rad,
    ref_delta_rad``).  Other columns are optional (their figures are
    ``None``).  Only ``t >= 0`` is used.

    Keys (``None`` = undefined / did not settle, see module docstring):

    * ``traj, ctrl, profile, duration_s`` (requested duration; defaults to the
      logged span), ``t_end_s`` (last logged time), ``n_samples`` (t >= 0).
    * ``diverged`` (bool), ``diverged_at_s``, ``diverged_reason``
      (``fell`` = |theta| > pi/2, ``position_error`` = distance to reference >
      ``max_pos_err_m``, ``non_finite``), ``diverge_pos_err_m``.
    * ``tilt_settling_s, ex_settling_s, ey_settling_s, edelta_settling_s`` and
      their bands ``tilt_band_rad, ex_band_m, ey_band_m, edelta_band_rad``
      (``SETTLING_DEFINITION``, whole run); ``tilt_settling_1p5deg_s`` (the
      experiment's +/-1.5 deg band); ``tilt_settling_release_s`` (the release
      transient: up to the first jump of the reference heading, the whole run
      on paths without jumps), ``n_reference_jumps`` and, with jumps,
      ``tilt_settling_after_jump_max_s``, ``tilt_peak_after_jumps_rad``.
      A settling time is ``None`` when the signal did not settle: outside its
      band at the end, or inside it for less than ``settling_min_dwell_s``
      (``SETTLE_MIN_DWELL_S``) before the end; ``settled`` maps every
      settling key to a bool and ``not_settled_why`` gives the reason of each
      that did not settle.
    * ``tilt_overshoot_pct, ex_overshoot_pct, ey_overshoot_pct,
      edelta_overshoot_pct`` (``OVERSHOOT_DEFINITION``).
    * ``cfi`` (``CFI_DEFINITION``), ``cfi_definition``.
    * ``rms_x_m, rms_y_m``: time-weighted RMS of the **inertial** position
      errors x - x_r and y - y_r over t >= ``rms_from_s``.  ``rms_from_s``
      is the argument if given, else the later of ``ex_settling_s`` and
      ``ey_settling_s``; if those never settle, the RMS values are ``None``
      (``rms_window`` says which window was used).  ``rms_x_full_m,
      rms_y_full_m``: the same over the whole run (t >= 0).
    * ``max_abs_x_err_m, max_abs_y_err_m, max_pos_err_m`` (whole run),
      ``frac_within_0p1m`` (fraction of the samples, whole run, whose
      distance to the reference is < 0.1 m) - the experiment's figures.
    * ``max_abs_tilt_rad`` (whole run), ``max_abs_tilt_after_settling_rad``
      (t >= tilt settling; ``None`` if the tilt never settles).
    * The steady state (``STEADY_DEFINITION``): ``steady_from_s``
      (``STEADY_FROM_S``), ``steady_window`` (text), ``steady_n_samples``,
      ``steady_rms_x_m, steady_rms_y_m`` (RMS of x - x_r, y - y_r),
      ``steady_rms_pos_m`` (RMS of the distance to the reference, the norm of
      the two) and ``steady_max_abs_tilt_rad`` over t >= ``steady_from_s``
      (``None`` if the run ends before).
    * ``peak_tau_v_nm, peak_tau_w_nm, peak_tau_l_nm, peak_tau_r_nm``
      (commanded, whole run).
    * ``est_rms_pos_err_m, est_rms_theta_err_rad, est_rms_delta_err_rad``:
      estimate minus truth over the whole run (if estimate columns exist).
    * ``wall_s``, ``simulated_s`` (logged span incl. any pre-release hold),
      ``realtime_factor`` = simulated seconds per wall-clock second
      (``simulated_s / wall_s``; > 1 is faster than real time; uses the
      logged span, so a run stopped early at divergence is not flattered).
    """
    for name in ("t_s", "x_m", "y_m", "theta_rad", "ref_x_m", "ref_y_m"):
        if name not in log:
            raise KeyError(f"run log lacks required column {name!r}")
    t_all = _col(log, "t_s")
    n = t_all.size
    for k, v in log.items():
        if np.asarray(v).size != n:
            raise ValueError(f"column {k!r} has {np.asarray(v).size} samples, t_s has {n}")
    # every figure is of t >= 0: the samples before the release are dropped once
    # here (the same samples, in the same order, as each figure would keep)
    sim_span = float(t_all[-1] - t_all[0]) if n else 0.0
    keep = t_all >= 0.0
    if not keep.all():
        log = {k: _col(log, k)[keep] for k in log}
        t_all = log["t_s"]

    x, y = _col(log, "x_m"), _col(log, "y_m")
    xr, yr = _col(log, "ref_x_m"), _col(log, "ref_y_m")
    theta = _col(log, "theta_rad")
    ex, ey, ed = _col(log, "e_x_m"), _col(log, "e_y_m"), _col(log, "e_delta_rad")
    if ex is None or ey is None or ed is None:
        delta, dr = _col(log, "delta_rad"), _col(log, "ref_delta_rad")
        if delta is None or dr is None:
            raise KeyError("need e_x_m/e_y_m/e_delta_rad or delta_rad and ref_delta_rad")
        kx, ky, kd = kanayama_errors(x, y, delta, xr, yr, dr)
        ex = ex if ex is not None else kx
        ey = ey if ey is not None else ky
        ed = ed if ed is not None else kd

    t_rel = t_all[t_all >= 0.0]
    if t_rel.size == 0:
        raise ValueError("run log has no samples at t >= 0")
    dx, dy = x - xr, y - yr
    dpos = np.hypot(dx, dy)

    def first(s):
        return float(s[t_all >= 0.0][0])

    out: dict = {
        "traj": traj, "ctrl": ctrl, "profile": profile,
        "duration_s": float(duration_s) if duration_s is not None else float(t_rel[-1]),
        "t_end_s": float(t_rel[-1]),
        "n_samples": int(t_rel.size),
    }
    dv, dv_t, dv_why = divergence(t_all, theta, dpos, max_pos_err_m=max_pos_err_m)
    out.update(diverged=bool(dv), diverged_at_s=dv_t, diverged_reason=dv_why,
               diverge_pos_err_m=float(max_pos_err_m))

    why = {}
    full = figures is None
    want = set(figures or ())

    def settle(key, sig, floor):
        out[key], why[key] = settling_status(t_all, sig, floor, SETTLE_MIN_DWELL_S)

    settle("tilt_settling_s", theta, floor_rad)
    # the paper's experiment: tilt settled once it stays within +/-1.5 deg
    settle("tilt_settling_1p5deg_s", theta, EXPERIMENT_TILT_BAND_RAD)
    if full:
        seg, seg_why = _segment_tilt_metrics(log, t_all, theta, floor_rad)
        out.update(seg)
        why.update(seg_why)
    settle("ex_settling_s", ex, floor_m)
    settle("ey_settling_s", ey, floor_m)
    if full:
        settle("edelta_settling_s", ed, floor_rad)
        out["settling_min_dwell_s"] = SETTLE_MIN_DWELL_S
        out["settled"] = {k: v is None for k, v in why.items()}
        out["not_settled_why"] = {k: v for k, v in why.items() if v is not None}
        out["tilt_band_rad"] = settling_band(first(theta), floor_rad)
        out["ex_band_m"] = settling_band(first(ex), floor_m)
        out["ey_band_m"] = settling_band(first(ey), floor_m)
        out["edelta_band_rad"] = settling_band(first(ed), floor_rad)

        out["tilt_overshoot_pct"] = overshoot_pct(t_all, theta)
        out["ex_overshoot_pct"] = overshoot_pct(t_all, ex)
        out["ey_overshoot_pct"] = overshoot_pct(t_all, ey)
        out["edelta_overshoot_pct"] = overshoot_pct(t_all, ed)

        out["cfi"] = cfi(t_all, ex, ey)
        out["cfi_definition"] = CFI_DEFINITION

    if rms_from_s is not None:
        t_from = float(rms_from_s)
        window = f"t >= {t_from:g} s (given)"
    else:
        t_from = max(out["ex_settling_s"], out["ey_settling_s"])
        window = ("after e_x/e_y settling" if math.isfinite(t_from)
                  else "none (e_x/e_y did not settle)")
    out["rms_from_s"] = t_from
    out["rms_window"] = window
    out["rms_x_m"] = rms(t_all, dx, t_from)
    out["rms_y_m"] = rms(t_all, dy, t_from)
    out["rms_x_full_m"] = rms(t_all, dx, 0.0)
    out["rms_y_full_m"] = rms(t_all, dy, 0.0)
    out["max_pos_err_m"] = peak_abs(t_all, dpos)
    out["max_abs_tilt_rad"] = peak_abs(t_all, theta)
    if full:
        out["max_abs_x_err_m"] = peak_abs(t_all, dx)
        out["max_abs_y_err_m"] = peak_abs(t_all, dy)
        _, dw = _released(t_all, dpos)
        out["frac_within_0p1m"] = float(np.mean(dw < WITHIN_RADIUS_M))
        out["max_abs_tilt_after_settling_rad"] = peak_abs(t_all, theta, out["tilt_settling_s"])
    # the steady state: a fixed window after the release transient, the same
    # for every run (both profiles), so that runs compare like with like
    t_ss = STEADY_FROM_S
    n_ss = int(np.sum(t_rel >= t_ss))
    out["steady_from_s"] = t_ss
    out["steady_window"] = (f"t >= {t_ss:g} s after release" + (
        f" ({n_ss} samples)" if n_ss else f": no samples (the run ends at {float(t_rel[-1]):.2f} s)"))
    out["steady_n_samples"] = n_ss
    out["steady_rms_x_m"] = rms(t_all, dx, t_ss)
    out["steady_rms_y_m"] = rms(t_all, dy, t_ss)
    out["steady_rms_pos_m"] = rms(t_all, dpos, t_ss)
    out["steady_max_abs_tilt_rad"] = peak_abs(t_all, theta, t_ss)

    for key, col in (("peak_tau_v_nm", "tau_v_nm"), ("peak_tau_w_nm", "tau_w_nm"),
                     ("peak_tau_l_nm", "tau_l_nm"), ("peak_tau_r_nm", "tau_r_nm")):
        if full or key in want:
            c = _col(log, col)
            out[key] = peak_abs(t_all, c) if c is not None else None
    if not full:
        return json_safe({k: out.get(k) for k in ("diverged",) + tuple(want)})

    ex_, ey_ = _col(log, "est_x_m"), _col(log, "est_y_m")
    out["est_rms_pos_err_m"] = (rms(t_all, np.hypot(ex_ - x, ey_ - y))
                                if ex_ is not None and ey_ is not None else None)
    et = _col(log, "est_theta_rad")
    out["est_rms_theta_err_rad"] = rms(t_all, et - theta) if et is not None else None
    edl, dl = _col(log, "est_delta_rad"), _col(log, "delta_rad")
    out["est_rms_delta_err_rad"] = (rms(t_all, wrap_pi(edl - dl))
                                    if edl is not None and dl is not None else None)

    out["wall_s"] = float(wall_s) if wall_s is not None else None
    out["simulated_s"] = sim_span
    out["realtime_factor"] = (sim_span / float(wall_s)
                              if wall_s is not None and wall_s > 0 else None)
    return json_safe(out)


# --------------------------------------------------------------------------
# Text
# --------------------------------------------------------------------------

# (summary key, label, unit, format, scale for display)
_ROWS = (
    ("tilt_settling_s", "tilt settling", "s", "{:.2f}", 1.0),
    ("tilt_settling_1p5deg_s", "tilt settling into +/-1.5 deg (experiment)", "s", "{:.2f}", 1.0),
    ("tilt_settling_release_s", "tilt settling of the release transient", "s", "{:.2f}", 1.0),
    ("tilt_settling_after_jump_max_s", "tilt re-settling after a heading jump (worst)", "s", "{:.2f}", 1.0),
    ("tilt_peak_after_jumps_rad", "max |theta| caused by heading jumps", "deg", "{:.2f}", 180.0 / math.pi),
    ("tilt_overshoot_pct", "tilt overshoot", "%", "{:.1f}", 1.0),
    ("ex_settling_s", "e_x settling", "s", "{:.2f}", 1.0),
    ("ey_settling_s", "e_y settling", "s", "{:.2f}", 1.0),
    ("edelta_settling_s", "e_delta settling", "s", "{:.2f}", 1.0),
    ("ex_overshoot_pct", "e_x overshoot", "%", "{:.1f}", 1.0),
    ("ey_overshoot_pct", "e_y overshoot", "%", "{:.1f}", 1.0),
    ("edelta_overshoot_pct", "e_delta overshoot", "%", "{:.1f}", 1.0),
    ("cfi", "CFI", "", "{:.4f}", 1.0),
    ("steady_rms_x_m", "RMS x - x_r (steady state)", "m", "{:.4f}", 1.0),
    ("steady_rms_y_m", "RMS y - y_r (steady state)", "m", "{:.4f}", 1.0),
    ("steady_rms_pos_m", "RMS position error (steady state)", "m", "{:.4f}", 1.0),
    ("steady_max_abs_tilt_rad", "max |theta| (steady state)", "deg", "{:.3f}", 180.0 / math.pi),
    ("rms_x_m", "RMS x - x_r (after e_x/e_y settling)", "m", "{:.4f}", 1.0),
    ("rms_y_m", "RMS y - y_r (after e_x/e_y settling)", "m", "{:.4f}", 1.0),
    ("rms_x_full_m", "RMS x - x_r (whole run)", "m", "{:.4f}", 1.0),
    ("rms_y_full_m", "RMS y - y_r (whole run)", "m", "{:.4f}", 1.0),
    ("max_abs_x_err_m", "max |x - x_r|", "m", "{:.3f}", 1.0),
    ("max_abs_y_err_m", "max |y - y_r|", "m", "{:.3f}", 1.0),
    ("frac_within_0p1m", "samples within 0.1 m of ref", "%", "{:.1f}", 100.0),
    ("max_abs_tilt_rad", "max |theta| (whole run)", "deg", "{:.2f}", 180.0 / math.pi),
    ("max_abs_tilt_after_settling_rad", "max |theta| after tilt settling", "deg", "{:.3f}",
     180.0 / math.pi),
    ("peak_tau_v_nm", "peak |tau_v|", "N*m", "{:.3f}", 1.0),
    ("peak_tau_w_nm", "peak |tau_w|", "N*m", "{:.3f}", 1.0),
    ("peak_tau_l_nm", "peak |tau_l|", "N*m", "{:.3f}", 1.0),
    ("peak_tau_r_nm", "peak |tau_r|", "N*m", "{:.3f}", 1.0),
    ("est_rms_pos_err_m", "estimator RMS position error", "m", "{:.4f}", 1.0),
    ("est_rms_theta_err_rad", "estimator RMS tilt error", "deg", "{:.3f}", 180.0 / math.pi),
    ("est_rms_delta_err_rad", "estimator RMS heading error", "deg", "{:.3f}", 180.0 / math.pi),
)

_NOT_SETTLED_KEYS = {"tilt_settling_s", "tilt_settling_1p5deg_s", "tilt_settling_release_s", "tilt_settling_after_jump_max_s", "ex_settling_s", "ey_settling_s", "edelta_settling_s"}
_STEADY_KEYS = {"steady_rms_x_m", "steady_rms_y_m", "steady_rms_pos_m", "steady_max_abs_tilt_rad"}


def _fmt_value(key, value, fmt, scale, summary=None):
    if value is None:
        if key in _NOT_SETTLED_KEYS:
            why = ((summary or {}).get("not_settled_why") or {}).get(key)
            return f"not settled ({why})" if why else "not settled"
        if key in ("rms_x_m", "rms_y_m", "max_abs_tilt_after_settling_rad"):
            return "n/a (not settled)"
        if key in _STEADY_KEYS:
            return "n/a (run ends before the window)"
        return "n/a"
    return fmt.format(value * scale)


def fmt_num(value, digits: int = 3) -> str:
    """A float for people: ``0.20500000000000002`` -> ``0.205`` (``digits``
    decimals, trailing zeros kept off); ``None`` / non-finite -> ``n/a``."""
    if value is None or isinstance(value, bool):
        return "n/a" if value is None else str(value)
    v = float(value)
    if not math.isfinite(v):
        return "n/a"
    txt = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if txt in ("-0", "") else txt


def _fmt_paper(fig, unit, fmt, scale) -> str:
    """Render one paper figure (a pytwip.paper.PaperFigure or a dict)."""
    get = (lambda k: fig.get(k)) if isinstance(fig, Mapping) else (lambda k: getattr(fig, k, None))
    rel, value, note = get("relation"), get("value"), get("note")
    if rel == "diverges":
        txt = "diverges"
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        prefix = "" if rel in (None, "", "=") else f"{rel} "
        txt = f"{prefix}{fmt.format(value * scale)} {unit}".strip()
    else:
        txt = str(value)
    return txt + (f"  ({note})" if note else "")


def format_summary(summary: Mapping[str, Any], paper_numbers: Any = None) -> str:
    """Readable multi-line report of a summary, with the paper's figures.

    ``paper_numbers``: ``None`` -> looked up with
    ``pytwip.paper.numbers_for(summary['traj'], summary['ctrl'])``; or a
    mapping as returned by ``numbers_for`` (keys ``simulation``,
    ``experiment``, ``notes``); or ``False``/``{}`` for none.  Wherever the
    paper quotes a figure for the same trajectory x controller it is printed
    beside ours ("paper sim" = the paper's simulation, "paper exp" = its
    real-robot experiment).  The CFI definition is always printed.
    """
    if paper_numbers is None:
        paper_numbers = _paper.numbers_for(summary.get("traj"), summary.get("ctrl"))
    paper_numbers = paper_numbers or {}
    sim = dict(paper_numbers.get("simulation") or {})
    exp = dict(paper_numbers.get("experiment") or {})
    notes = list(paper_numbers.get("notes") or [])

    head = " / ".join(str(summary.get(k) or "?") for k in ("traj", "ctrl", "profile"))
    lines = [f"twip run: {head}"]
    dur = summary.get("duration_s")
    t_end = summary.get("t_end_s")
    ended = f", ended by {summary['ended_by']}" if summary.get("ended_by") else ""
    lines.append(f"  duration {fmt_num(dur)} s (logged to {fmt_num(t_end)} s{ended}), "
                 f"{summary.get('n_samples')} samples")
    if summary.get("wall_s") is not None:
        rtf = summary.get("realtime_factor")
        rtf_txt = f", realtime factor {rtf:.1f}x" if rtf is not None else ""
        lines.append(f"  wall clock {summary['wall_s']:.2f} s{rtf_txt}")
    if summary.get("diverged"):
        lines.append(f"  DIVERGED at t = {fmt_num(summary.get('diverged_at_s'))} s "
                     f"({summary.get('diverged_reason')})")
    else:
        lines.append("  diverged: no")
    if "diverged" in sim:
        lines.append("      paper sim: " + _fmt_paper(sim["diverged"], "", "{}", 1.0))

    width = max(len(r[1]) + len(r[2]) for r in _ROWS) + 4
    jumps = bool(summary.get("n_reference_jumps"))
    for key, label, unit, fmt, scale in _ROWS:
        if key not in summary:
            continue
        if key == "tilt_settling_s" and jumps:
            label = "tilt settling over the whole run"
        val = _fmt_value(key, summary.get(key), fmt, scale, summary)
        name = f"{label} [{unit}]" if unit else label
        row = f"  {name:<{width}} {val:>12}"
        extra = []
        if key in sim:
            extra.append("paper sim " + _fmt_paper(sim[key], unit, fmt, scale))
        if key in exp:
            extra.append("paper exp " + _fmt_paper(exp[key], unit, fmt, scale))
        if extra:
            row += "   | " + "; ".join(extra)
        lines.append(row)
    if "steady_window" in summary:
        lines.append(f"  steady-state window: {summary['steady_window']}")
    if "rms_window" in summary:
        lines.append(f"  RMS after settling: {summary['rms_window']}")
    lines.append("  " + SETTLING_DEFINITION)
    if "steady_window" in summary:
        lines.append("  " + STEADY_DEFINITION)
    lines.append("  " + OVERSHOOT_DEFINITION)
    lines.append("  " + CFI_DEFINITION)
    for k in set(sim) | set(exp):
        if k != "diverged" and k not in summary and k not in {r[0] for r in _ROWS}:
            lines.append(f"  paper: {k}: " + _fmt_paper((sim.get(k) or exp.get(k)), "", "{}", 1.0))
    for note in notes:
        lines.append("  paper note: " + note)
    return "\n".join(lines)


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------

def write_log_csv(log: Mapping[str, Any], path) -> None:
    """Write a run log as CSV, the column names as the header (``repr`` floats)."""
    names = list(log.keys())
    # Python floats (tolist), one repr per value, rows joined directly: the
    # same bytes as csv.writer rows of repr(float(v)) (a float's repr never
    # needs quoting; csv's line terminator is \r\n), in about half the time
    cols = [np.asarray(log[k], dtype=float).ravel().tolist() for k in names]
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerow(names)
        if cols and cols[0]:
            fh.write("\r\n".join([",".join(map(repr, row)) for row in zip(*cols)]))
            fh.write("\r\n")


def read_log_csv(path) -> dict:
    """Read a ``log.csv`` back into a dict of float arrays (header = names)."""
    with open(path, newline="") as fh:
        r = csv.reader(fh)
        names = next(r)
        rows = [[float(v) for v in row] for row in r if row]
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return {n: data[:, i].copy() for i, n in enumerate(names)}
