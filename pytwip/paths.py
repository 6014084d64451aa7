"""Users' own paths: ``--traj path.csv`` and ``--traj waypoints.csv``.

Two CSV formats, told apart by the header row (blank lines and lines starting
with ``#`` are skipped everywhere):

* ``t,x,y`` — a timed path: times in s (strictly increasing, at least 4 rows;
  shifted so that the first is t = 0, the release), positions in m.
* ``x,y,speed`` — waypoints: the vehicle drives the polyline through them, the
  leg starting at a row at that row's speed (m/s, > 0). An empty speed keeps
  the previous leg's speed (so one value in the first row sets them all); the
  last row's speed is not used (no leg starts there). Times come from the arc
  length of each leg divided by its speed.

If the last point equals the first (within 1 mm) the path is closed: it is
fitted periodically (end point and velocity equal the start's) and the
firmware repeats it. Otherwise the firmware holds the final point at the end.

The smooth fit: a least-squares cubic spline (C2, uniform knots, numpy only)
with as many segments as needed (the fewest whose samples all lie within
``tol_m`` of the fitted path, at most 64 and none shorter than
``MIN_SEG_S``), converted to per-segment polynomial coefficients in local
time for the firmware's ``twip_path_t``. The firmware evaluates the path
itself (positions, heading, v_r, omega_r and their derivatives from the
cubics); nothing here is used by the control loop. Waypoint corners are
rounded by the fit (the fit residual says by how much).

Errors are :class:`PathError` (a ValueError) naming the file and the line.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from pytwip.limits import MAX_PATH_FILE_BYTES, MAX_PATH_ROWS, read_capped

#: the firmware's limits (firmware/include/twip/trajectory.h)
MAX_SEG = 64
FW_SEG_MIN_S = 0.05
FW_SEG_MAX_S = 10.0
FW_POS_MAX_M = 1000.0
FW_SPEED_MIN_MPS = 0.02
FW_SPEED_MAX_MPS = 10.0
#: the fit never makes a segment shorter than this (a finer spline follows noise)
MIN_SEG_S = 0.25
#: a fitted speed below this anywhere is refused (the firmware's floor is 0.02 m/s)
MIN_FIT_SPEED_MPS = 0.03
#: default fit tolerance: the largest distance of a sample from the fitted path
DEFAULT_TOL_M = 0.002
#: two points closer than this are the same point (closing a loop, zero legs)
SAME_POINT_M = 1e-3
#: waypoint polylines are sampled at this time step for the fit
WAYPOINT_DT_S = 0.05

BUILTIN_TRAJECTORIES = ("circle", "trifolium", "hexagon")

_ALIASES = {"t": "t", "t_s": "t", "time": "t", "x": "x", "x_m": "x", "y": "y", "y_m": "y",
            "speed": "speed", "speed_mps": "speed", "v": "speed", "v_mps": "speed"}

# uniform cubic B-spline: p(u) = [1 u u^2 u^3] M [P_k .. P_k+3]
_M = np.array([[1.0, 4.0, 1.0, 0.0],
               [-3.0, 0.0, 3.0, 0.0],
               [3.0, -6.0, 3.0, 0.0],
               [-1.0, 3.0, -3.0, 1.0]]) / 6.0


class PathError(ValueError):
    """A malformed path file, or a path the firmware could not follow."""


@dataclasses.dataclass
class PathSpec:
    """A fitted path, ready for ``Firmware.load_path``.

    ``coeffs[k, 0, i]`` / ``coeffs[k, 1, i]``: the tau^i coefficient of x / y
    on segment k (tau in [0, seg_s)), float32 values as the firmware stores them.
    """
    source: str                 # the file's name (the run's ``traj`` label)
    kind: str                   # "t,x,y" or "waypoints"
    seg_s: float
    closed: bool
    coeffs: np.ndarray          # (n_seg, 2, 4)
    t_s: np.ndarray             # the samples the spline was fitted to (t = 0 at release)
    x_m: np.ndarray
    y_m: np.ndarray
    lines: np.ndarray           # the file line of each sample (waypoints: of the leg's start)
    fit_max_m: float = math.nan   # largest distance of a sample from the fitted path
    fit_rms_m: float = math.nan   # RMS of those distances
    fit_time_max_m: float = math.nan  # largest |p(t_i) - sample_i| (same time)
    min_speed_mps: float = math.nan
    max_speed_mps: float = math.nan
    tol_m: float = DEFAULT_TOL_M

    @property
    def n_seg(self) -> int:
        return int(self.coeffs.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_seg * self.seg_s

    def eval(self, t, order: int = 0) -> Tuple[np.ndarray, np.ndarray]:
        """The fitted x, y (or their ``order``-th derivative) at times t, in float64
        from the stored coefficients (for the fit's residual and for tests; the
        firmware evaluates the path itself). Closed paths wrap, open ones clamp."""
        t = np.asarray(t, dtype=float)
        x, y = _eval_coeffs(self.coeffs.astype(float), self.seg_s, self.closed,
                            np.atleast_1d(t), order)
        if t.ndim == 0:
            return float(x[0]), float(y[0])
        return x.reshape(t.shape), y.reshape(t.shape)

    def summary(self) -> dict:
        return {"source": self.source, "kind": self.kind, "n_seg": self.n_seg,
                "seg_s": self.seg_s, "duration_s": self.duration_s, "closed": self.closed,
                "n_samples": int(len(self.t_s)), "fit_tol_m": self.tol_m,
                "fit_max_m": self.fit_max_m, "fit_rms_m": self.fit_rms_m,
                "fit_time_max_m": self.fit_time_max_m,
                "min_speed_mps": self.min_speed_mps, "max_speed_mps": self.max_speed_mps}

    def describe(self) -> str:
        return (f"path {self.source}: {self.kind}, {len(self.t_s)} samples, "
                f"{'closed' if self.closed else 'open'}, {self.duration_s:.2f} s in "
                f"{self.n_seg} cubic segments of {self.seg_s:.3f} s; fit residual max "
                f"{self.fit_max_m * 1e3:.1f} mm, RMS {self.fit_rms_m * 1e3:.1f} mm; speed "
                f"{self.min_speed_mps:.3f} .. {self.max_speed_mps:.3f} m/s")


# ---------------------------------------------------------------- evaluation

def _eval_coeffs(c: np.ndarray, h: float, closed: bool, t: np.ndarray, order: int = 0):
    n = c.shape[0]
    T = n * h
    tt = np.mod(t, T) if closed else np.clip(t, 0.0, T)
    k = np.clip(np.floor(tt / h).astype(int), 0, n - 1)
    tau = tt - k * h
    cx, cy = c[k, 0, :], c[k, 1, :]
    out = []
    for cc in (cx, cy):
        if order == 0:
            v = cc[:, 0] + tau * (cc[:, 1] + tau * (cc[:, 2] + tau * cc[:, 3]))
        elif order == 1:
            v = cc[:, 1] + tau * (2 * cc[:, 2] + 3 * tau * cc[:, 3])
        elif order == 2:
            v = 2 * cc[:, 2] + 6 * tau * cc[:, 3]
        elif order == 3:
            v = 6 * cc[:, 3] + 0 * tau
        else:
            raise ValueError("order is 0..3")
        out.append(v)
    return out[0], out[1]


# ---------------------------------------------------------------- the fit

def _basis(t: np.ndarray, h: float, n: int, closed: bool) -> np.ndarray:
    """Rows of the B-spline design matrix at times t (n + 3 columns when open,
    n when closed)."""
    n_ctrl = n if closed else n + 3
    T = n * h
    tt = np.mod(t, T) if closed else np.clip(t, 0.0, T)
    k = np.clip(np.floor(tt / h).astype(int), 0, n - 1)
    u = tt / h - k
    U = np.stack([np.ones_like(u), u, u * u, u ** 3], axis=1) @ _M   # (N, 4)
    A = np.zeros((len(t), n_ctrl))
    for j in range(4):
        cols = (k + j) % n if closed else k + j
        np.add.at(A, (np.arange(len(t)), cols), U[:, j])
    return A


def _smoothing(n_ctrl: int, closed: bool, weight: float) -> np.ndarray:
    """Rows penalising second differences of the control points: a tiny weight
    that only decides what the samples leave undetermined."""
    rows = []
    for j in range(n_ctrl if closed else n_ctrl - 2):
        r = np.zeros(n_ctrl)
        r[j % n_ctrl] += 1.0
        r[(j + 1) % n_ctrl] -= 2.0
        r[(j + 2) % n_ctrl] += 1.0
        rows.append(r)
    return weight * np.array(rows) if rows else np.zeros((0, n_ctrl))


def _fit_spline(t, x, y, n: int, T: float, closed: bool) -> np.ndarray:
    h = T / n
    A = _basis(t, h, n, closed)
    S = _smoothing(A.shape[1], closed, 1e-4)
    # normal equations (small: n_ctrl <= 67; B-spline Gram matrices are well
    # conditioned and the smoothing rows make them definite)
    G = A.T @ A + S.T @ S
    P = np.linalg.solve(G, A.T @ np.stack([x, y], axis=1))   # (n_ctrl, 2)
    coeffs = np.zeros((n, 2, 4))
    scale = np.array([1.0, 1.0 / h, 1.0 / h ** 2, 1.0 / h ** 3])
    for k in range(n):
        idx = [(k + j) % n for j in range(4)] if closed else [k + j for j in range(4)]
        a = _M @ P[idx, :]                                    # (4, 2): powers of u
        coeffs[k, 0, :] = a[:, 0] * scale
        coeffs[k, 1, :] = a[:, 1] * scale
    return coeffs


_DENSE = 24   # evaluation points per segment for distances and speeds


def _residuals(coeffs, h, closed, t, x, y):
    """Geometric distance of each sample from the fitted path (the nearest point
    of the path within two segments of the sample's time), and the same-time
    distance |p(t_i) - sample_i| (never smaller)."""
    n = coeffs.shape[0]
    T = n * h
    nd = n * _DENSE
    td = np.linspace(0.0, T, nd + 1)
    px, py = _eval_coeffs(coeffs, h, closed, td)
    fx, fy = _eval_coeffs(coeffs, h, closed, t)
    same_time = np.hypot(fx - x, fy - y)
    W = 2 * _DENSE + 1
    centre = np.round(t / T * nd).astype(int)
    idx = centre[:, None] + np.arange(-W, W + 1)[None, :]          # dense segment starts
    if closed:
        idx = np.mod(idx, nd)
    else:
        idx = np.clip(idx, 0, nd - 1)
    ax, ay = px[idx], py[idx]
    ex, ey = px[idx + 1] - ax, py[idx + 1] - ay
    L2 = ex * ex + ey * ey
    sx, sy = x[:, None] - ax, y[:, None] - ay
    u = np.clip((sx * ex + sy * ey) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    d = np.hypot(sx - u * ex, sy - u * ey).min(axis=1)
    return np.minimum(d, same_time), same_time


def _speeds(coeffs, h, closed):
    n = coeffs.shape[0]
    td = np.linspace(0.0, n * h, n * _DENSE + 1)
    if not closed:
        td[-1] = n * h * (1 - 1e-12)
    vx, vy = _eval_coeffs(coeffs, h, closed, td, 1)
    return td, np.hypot(vx, vy)


def fit_path(t, x, y, lines, *, closed: bool, source: str, kind: str,
             tol_m: float = DEFAULT_TOL_M, max_seg: int = MAX_SEG) -> PathSpec:
    """Fit the samples (t from 0, strictly increasing) with the fewest uniform
    segments whose samples all lie within tol_m of the path (at most max_seg,
    none shorter than MIN_SEG_S); refuse a path the firmware could not follow."""
    t, x, y = (np.asarray(a, dtype=float) for a in (t, x, y))
    lines = np.asarray(lines, dtype=int)
    T = float(t[-1])
    max_seg = int(min(max_seg, MAX_SEG))
    if T / max_seg > FW_SEG_MAX_S:
        raise PathError(f"{source}: the path lasts {T:g} s, too long for {max_seg} segments of at "
                        f"most {FW_SEG_MAX_S:g} s ({max_seg * FW_SEG_MAX_S:g} s at most)")
    if T < FW_SEG_MIN_S:
        raise PathError(f"{source}: the path lasts {T:g} s, shorter than one segment "
                        f"({FW_SEG_MIN_S:g} s)")
    n_min = max(1, math.ceil(T / FW_SEG_MAX_S - 1e-9))
    n_max = max(n_min, min(max_seg, int(math.floor(T / MIN_SEG_S + 1e-9))))
    def attempt(n):
        c = _fit_spline(t, x, y, n, T, closed)
        dist, same = _residuals(c, T / n, closed, t, x, y)
        return c, dist, same, n

    # the finest allowed spline first: when even it misses tol_m (corners of a
    # polyline, noisy samples) it is the answer; else the fewest segments that meet tol_m
    best = attempt(n_max)
    if best[1].max() <= tol_m:
        for n in range(n_min, n_max):
            trial = attempt(n)
            if trial[1].max() <= tol_m:
                best = trial
                break
    c, dist, same, n = best
    h = T / n
    c32 = c.astype(np.float32)
    spec = PathSpec(source=source, kind=kind, seg_s=float(np.float32(h)), closed=closed,
                    coeffs=c32, t_s=t, x_m=x, y_m=y, lines=lines,
                    fit_max_m=float(dist.max()), fit_rms_m=float(np.sqrt(np.mean(dist ** 2))),
                    fit_time_max_m=float(same.max()), tol_m=tol_m)
    td, sp = _speeds(c32.astype(float), spec.seg_s, closed)
    spec.min_speed_mps, spec.max_speed_mps = float(sp.min()), float(sp.max())
    if spec.min_speed_mps < MIN_FIT_SPEED_MPS:
        i = int(np.argmin(sp))
        line = int(lines[int(np.argmin(np.abs(t - td[i])))])
        raise PathError(f"{source}:{line}: the fitted path's speed vanishes "
                        f"({spec.min_speed_mps:.4f} m/s < {MIN_FIT_SPEED_MPS:g} m/s near t = "
                        f"{td[i]:.2f} s): the heading is undefined where the vehicle stops")
    if spec.max_speed_mps > FW_SPEED_MAX_MPS:
        i = int(np.argmax(sp))
        line = int(lines[int(np.argmin(np.abs(t - td[i])))])
        raise PathError(f"{source}:{line}: the fitted path's speed reaches "
                        f"{spec.max_speed_mps:.2f} m/s near t = {td[i]:.2f} s "
                        f"(the firmware's limit is {FW_SPEED_MAX_MPS:g} m/s)")
    lim = (FW_POS_MAX_M, 10.0, 100.0, 1000.0)
    for i, L in enumerate(lim):
        bad = np.nonzero(np.abs(c32[:, :, i]).max(axis=1) > L)[0]
        if bad.size:
            k = int(bad[0])
            line = int(lines[int(np.argmin(np.abs(t - k * h)))])
            raise PathError(f"{source}:{line}: the fit's tau^{i} coefficient on segment {k} "
                            f"exceeds the firmware's bound {L:g} (the path is too sharp)")
    return spec


# ---------------------------------------------------------------- CSV

def _rows(text: str, name: str):
    """(line number, fields) of the non-blank, non-comment lines (at most
    ``MAX_PATH_ROWS`` + the header: PathError beyond, while reading)."""
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if len(out) > MAX_PATH_ROWS:
            raise PathError(f"{name}:{lineno}: more than {MAX_PATH_ROWS} data rows (the fit has at "
                            f"most {MAX_SEG} cubic segments: resample the path)")
        out.append((lineno, [f.strip() for f in s.split(",")]))
    return out


def _read_text(file) -> str:
    """The file's text: at most ``MAX_PATH_FILE_BYTES`` (checked before and while
    reading), UTF-8 with or without a byte-order mark."""
    if Path(file).is_dir():
        raise PathError(f"{file}: is a folder, not a .csv file")
    try:
        data = read_capped(file, MAX_PATH_FILE_BYTES)
    except FileNotFoundError:
        raise PathError(f"{file}: no such file") from None
    except OverflowError:
        raise PathError(f"{file}: larger than {MAX_PATH_FILE_BYTES // (1024 * 1024)} MiB (the fit "
                        f"has at most {MAX_SEG} cubic segments: resample the path)") from None
    except OSError as e:
        raise PathError(f"{file}: cannot read: {e.strerror or e}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise PathError(f"{file}: cannot read: not UTF-8 text (byte {e.start})") from None


def _number(name: str, lineno: int, col: str, text: str, *, allow_empty: bool = False):
    if text == "" and allow_empty:
        return None
    try:
        v = float(text)
    except ValueError:
        raise PathError(f"{name}:{lineno}: {col} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise PathError(f"{name}:{lineno}: {col} {text!r} is not finite")
    if col in ("x", "y") and abs(v) > FW_POS_MAX_M:
        raise PathError(f"{name}:{lineno}: {col} {v:g} m is beyond the firmware's "
                        f"{FW_POS_MAX_M:g} m")
    return v


def _same(a, b) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= SAME_POINT_M


def load_path_csv(file, *, tol_m: float = DEFAULT_TOL_M, closed: Optional[bool] = None,
                  max_seg: int = MAX_SEG) -> PathSpec:
    """Read a ``t,x,y`` or ``x,y,speed`` file (a path or a file object) and fit it.
    ``closed``: None (default) closes the loop when the last point equals the first;
    False never does; True requires it."""
    if hasattr(file, "read"):
        name = Path(getattr(file, "name", "<path>")).name
        text = file.read()
        if isinstance(text, bytes):
            text = text.decode("utf-8-sig")
        text = text.lstrip("\ufeff")
    else:
        name = Path(file).name
        text = _read_text(file)
    rows = _rows(text, name)
    if not rows:
        raise PathError(f"{name}: empty file: expected a header 't,x,y' or 'x,y,speed'")
    hline, header = rows[0]
    cols = [_ALIASES.get(h.lower()) for h in header]
    if all(_looks_numeric(h) for h in header):
        raise PathError(f"{name}:{hline}: missing header: the first row must be 't,x,y' "
                        f"(a timed path) or 'x,y,speed' (waypoints)")
    if cols == ["t", "x", "y"]:
        kind = "t,x,y"
    elif cols == ["x", "y", "speed"]:
        kind = "waypoints"
    else:
        raise PathError(f"{name}:{hline}: unknown header {','.join(header)!r}: expected 't,x,y' "
                        f"(a timed path) or 'x,y,speed' (waypoints)")
    body = rows[1:]
    for lineno, f in body:
        if len(f) != 3:
            raise PathError(f"{name}:{lineno}: {len(f)} columns, expected 3 ({kind})")
    if kind == "t,x,y":
        return _load_txy(name, body, tol_m, closed, max_seg)
    return _load_waypoints(name, body, tol_m, closed, max_seg)


def _looks_numeric(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _decide_closed(name, pts, closed, lineno):
    loop = len(pts) >= 3 and _same(pts[0], pts[-1])
    if closed is True and not loop:
        raise PathError(f"{name}:{lineno}: a closed path must end where it starts "
                        f"(last point {pts[-1]} vs first {pts[0]})")
    return loop if closed is None else (loop and bool(closed))


def _load_txy(name, body, tol_m, closed, max_seg) -> PathSpec:
    if len(body) < 4:
        line = body[-1][0] if body else "1"
        raise PathError(f"{name}:{line}: too few rows: {len(body)}, a t,x,y path needs at least 4")
    t, x, y, lines = [], [], [], []
    for lineno, f in body:
        tv = _number(name, lineno, "t", f[0])
        xv = _number(name, lineno, "x", f[1])
        yv = _number(name, lineno, "y", f[2])
        if t and not tv > t[-1]:
            raise PathError(f"{name}:{lineno}: t = {tv:g} s does not increase "
                            f"(previous row t = {t[-1]:g} s)")
        t.append(tv)
        x.append(xv)
        y.append(yv)
        lines.append(lineno)
    t = np.array(t) - t[0]
    is_closed = _decide_closed(name, list(zip(x, y)), closed, lines[-1])
    return fit_path(t, x, y, lines, closed=is_closed, source=name, kind="t,x,y",
                    tol_m=tol_m, max_seg=max_seg)


def _load_waypoints(name, body, tol_m, closed, max_seg) -> PathSpec:
    if len(body) < 2:
        line = body[-1][0] if body else "1"
        raise PathError(f"{name}:{line}: too few rows: {len(body)}, waypoints need at least 2")
    pts, speeds, lines = [], [], []
    speed = None
    for i, (lineno, f) in enumerate(body):
        xv = _number(name, lineno, "x", f[0])
        yv = _number(name, lineno, "y", f[1])
        sv = _number(name, lineno, "speed", f[2], allow_empty=True)
        if sv is None:
            if speed is None and i < len(body) - 1:
                raise PathError(f"{name}:{lineno}: speed missing (the first leg needs one)")
        else:
            if not sv > 0:
                raise PathError(f"{name}:{lineno}: speed {sv:g} m/s must be > 0")
            if not FW_SPEED_MIN_MPS <= sv <= FW_SPEED_MAX_MPS:
                raise PathError(f"{name}:{lineno}: speed {sv:g} m/s is outside the firmware's "
                                f"{FW_SPEED_MIN_MPS:g} .. {FW_SPEED_MAX_MPS:g} m/s")
            speed = sv
        if pts and _same(pts[-1], (xv, yv)):
            raise PathError(f"{name}:{lineno}: zero-length leg: ({xv:g}, {yv:g}) repeats the "
                            f"previous waypoint")
        pts.append((xv, yv))
        speeds.append(speed)
        lines.append(lineno)
    is_closed = _decide_closed(name, pts, closed, lines[-1])
    # the path's length in time, before it is sampled: at most MAX_SEG segments
    # of FW_SEG_MAX_S
    t_total = 0.0
    for i in range(len(pts) - 1):
        t_total += math.hypot(pts[i + 1][0] - pts[i][0], pts[i + 1][1] - pts[i][1]) / speeds[i]
        if t_total > MAX_SEG * FW_SEG_MAX_S:
            raise PathError(f"{name}:{lines[i]}: the path lasts more than "
                            f"{MAX_SEG * FW_SEG_MAX_S:g} s by this leg (at most {MAX_SEG} "
                            f"segments of {FW_SEG_MAX_S:g} s): raise the speeds or shorten it")
    # time-parametrise the polyline by arc length at the legs' speeds
    ts, xs, ys, ls = [0.0], [pts[0][0]], [pts[0][1]], [lines[0]]
    t0 = 0.0
    for i in range(len(pts) - 1):
        (ax, ay), (bx, by) = pts[i], pts[i + 1]
        L = math.hypot(bx - ax, by - ay)
        dur = L / speeds[i]
        m = max(1, int(math.ceil(dur / WAYPOINT_DT_S)))
        for j in range(1, m + 1):
            s = j / m
            ts.append(t0 + s * dur)
            xs.append(ax + s * (bx - ax))
            ys.append(ay + s * (by - ay))
            ls.append(lines[i])
        t0 += dur
    return fit_path(np.array(ts), xs, ys, ls, closed=is_closed, source=name, kind="waypoints",
                    tol_m=tol_m, max_seg=max_seg)


# ---------------------------------------------------------------- for the CLI / runner

def is_path_arg(arg) -> bool:
    return isinstance(arg, PathSpec) or (isinstance(arg, (str, Path)) and
                                        str(arg).lower().endswith(".csv"))


def resolve_traj(arg) -> Tuple[str, Union[str, PathSpec]]:
    """``--traj`` value → (label for the summary, what ``run_sil(traj=...)`` takes).
    A built-in name stays a name; a ``.csv`` file is loaded and fitted
    (:class:`PathError` on a bad file); a PathSpec passes through."""
    if isinstance(arg, PathSpec):
        return arg.source, arg
    if isinstance(arg, str) and arg in BUILTIN_TRAJECTORIES:
        return arg, arg
    if is_path_arg(arg):
        spec = load_path_csv(arg)
        return spec.source, spec
    if isinstance(arg, str) and Path(arg).is_dir():
        raise PathError(f"{arg}: is a folder, not a .csv file")
    raise ValueError(f"unknown trajectory {arg!r}; choose from {list(BUILTIN_TRAJECTORIES)} "
                     f"or a .csv file (t,x,y or x,y,speed)")


def path_to_struct(spec: PathSpec, ffi, cdata=None):
    """Fill a ``twip_path_t`` (allocated if cdata is None) from spec."""
    if spec.n_seg < 1 or spec.n_seg > MAX_SEG:
        raise PathError(f"{spec.source}: {spec.n_seg} segments (1..{MAX_SEG})")
    p = cdata if cdata is not None else ffi.new("twip_path_t *")
    ffi.memmove(p, b"\0" * ffi.sizeof("twip_path_t"), ffi.sizeof("twip_path_t"))
    p.n_seg = spec.n_seg
    p.seg_s = spec.seg_s
    p.closed = 1 if spec.closed else 0
    c = np.asarray(spec.coeffs, dtype=float)
    for k in range(spec.n_seg):
        for i in range(4):
            p.seg[k].x[i] = float(c[k, 0, i])
            p.seg[k].y[i] = float(c[k, 1, i])
    return p
