"""The paper's reference numbers as data (docs/model.md §7).

Xia, Yao, Cheng, "Indoor Autonomous Control of a Two-Wheeled Inverted Pendulum
Vehicle Using Ultra Wide Band Technology", Sensors 2017, 17(6), 1401.

Table 7 of the paper is not available; what survives is quoted in its prose
(section 5 for the simulations, section 6 for the real-robot experiment).
Every figure here carries the relation the paper used (``"≈"`` for "about",
``"="`` for a plain value, ``"<"`` / ``">"`` for bounds, ``"diverges"``) and a
note with the paper's wording, so a comparison never claims more precision
than the paper gives.

Keys of a figure match the keys of :func:`pytwip.metrics.summarize`, so
``format_summary`` can print the paper's figure beside ours.

Caveats:

* The paper's "tracking error of x / y" in its figures may be the inertial
  error x - x_r rather than the Kanayama body-frame e_x; we compare it with
  our Kanayama ``ex_settling_s`` (docs/model.md §4 defines settling on e_x, e_y).
* The paper's settling-time band is not stated; ours is docs/model.md §4's
  (2 % of the initial magnitude, floor 0.01 rad / 0.01 m).
* Like is set beside like: the paper's hexagon tilt settling (Fig. 12c) is
  that of the release transient (``tilt_settling_release_s``; our whole-run
  ``tilt_settling_s`` there is set by the last vertex), and the experiment's
  RMS errors and tilt bound are set beside our steady-state figures
  (``steady_*``: t >= ``pytwip.metrics.STEADY_FROM_S`` after release).
* The simulation figures belong to the paper's world (our ``paper``
  profile); the experiment's to a real robot (compare with ``realistic``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, Optional, Tuple, Union

__all__ = ["PaperFigure", "PaperClaim", "TRAJECTORIES", "CONTROLLERS", "SIMULATION",
           "EXPERIMENT", "TRAJECTORY_NOTES", "CLAIMS", "claims_for", "canonical_ctrl",
           "canonical_traj", "numbers_for", "as_json"]

TRAJECTORIES = ("circle", "trifolium", "hexagon")
#: Inner-outer combinations; the paper's choice is 2S-B.
CONTROLLERS = ("P-D", "P-B", "S-D", "S-B", "2S-D", "2S-B")


@dataclass(frozen=True)
class PaperFigure:
    """One number quoted by the paper.

    value:    the number in SI units of the summary key (s, m, N*m, rad, or a
              fraction), or ``True`` for ``diverged``.
    relation: how it was quoted: ``"≈"``, ``"="``, ``"<"``, ``">"``, ``"diverges"``.
    note:     the paper's wording / context.
    source:   where in the paper.
    """
    value: Union[float, bool]
    relation: str
    note: str = ""
    source: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


def _f(value, relation, note="", source=""):
    return PaperFigure(value, relation, note, source)


_DIVERGES_TRIF = _f(True, "diverges", "states diverge: e_v converges more slowly than "
                    "v_r accelerates", "sec. 5, trifolium")
_DIVERGES_HEX = _f(True, "diverges", "states diverge", "sec. 5, hexagon")

#: Simulation figures per (trajectory, controller), keyed by summary key.
SIMULATION: Dict[Tuple[str, str], Dict[str, PaperFigure]] = {
    ("circle", "2S-B"): {
        "tilt_settling_s": _f(1.55, "≈", "about 1.55 s, shortest of the six", "sec. 5, Fig. 10a"),
        "ex_settling_s": _f(0.95, "=", "x error decreases to zero after t = 0.95 s",
                            "sec. 5, Fig. 10d"),
    },
    ("circle", "P-D"): {
        "tilt_settling_s": _f(7.06, "≈", "about 7.06 s, worst of the six", "sec. 5, Fig. 10a"),
        "ex_settling_s": _f(4.44, "=", "longest x error settling, 4.44 s", "sec. 5, Fig. 10d"),
    },
    ("trifolium", "P-D"): {"diverged": _DIVERGES_TRIF},
    ("trifolium", "P-B"): {"diverged": _DIVERGES_TRIF},
    ("trifolium", "S-D"): {
        "tilt_settling_s": _f(2.3, "≈", "about 2.3 s, shortest of the four", "sec. 5, Fig. 11a"),
        "peak_tau_w_nm": _f(20.0, "≈", "tau_w up to around 20 N*m", "sec. 5, Fig. 11e"),
    },
    ("trifolium", "2S-D"): {
        "peak_tau_w_nm": _f(20.0, "≈", "tau_w up to around 20 N*m", "sec. 5, Fig. 11e"),
    },
    ("trifolium", "S-B"): {
        "tilt_settling_s": _f(4.37, "≈", "about 4.37 s, longest of the four", "sec. 5, Fig. 11a"),
        "peak_tau_w_nm": _f(2.0, "<", "tau_w smaller than 2 N*m", "sec. 5, Fig. 11e"),
    },
    ("hexagon", "P-D"): {"diverged": _DIVERGES_HEX},
    ("hexagon", "P-B"): {"diverged": _DIVERGES_HEX},
    # the hexagon's tilt figures describe the release transient (Fig. 12c: the
    # tilt settles from theta0 before the first vertex), not the whole run
    ("hexagon", "2S-B"): {
        "tilt_settling_release_s": _f(2.3, "≈", "about 2.3 s, shortest of the four",
                                      "sec. 5, Fig. 12c"),
    },
    ("hexagon", "S-D"): {
        "tilt_settling_release_s": _f(3.3, "≈", "about 3.3 s, longest of the four",
                                      "sec. 5, Fig. 12c"),
        "ex_settling_s": _f(7.0, "≈", "x, y errors settle in up to about 7 s", "sec. 5, Fig. 12d"),
        "ey_settling_s": _f(7.0, "≈", "x, y errors settle in up to about 7 s", "sec. 5, Fig. 12d"),
    },
    ("hexagon", "2S-D"): {
        "ex_settling_s": _f(7.0, "≈", "x, y errors settle in up to about 7 s", "sec. 5, Fig. 12d"),
        "ey_settling_s": _f(7.0, "≈", "x, y errors settle in up to about 7 s", "sec. 5, Fig. 12d"),
    },
}

#: Real-robot experiment (2S-B, circle R = 1 m, about 30 s, UWB positioning).
EXPERIMENT: Dict[Tuple[str, str], Dict[str, PaperFigure]] = {
    ("circle", "2S-B"): {
        # the experiment is judged by its tracking once the release transient
        # is over: set beside our steady-state window (metrics.STEADY_FROM_S)
        "steady_rms_x_m": _f(0.1036, "=", "RMS position error, x-direction", "sec. 6, Fig. 15g"),
        "steady_rms_y_m": _f(0.0841, "=", "RMS position error, y-direction", "sec. 6, Fig. 15h"),
        "max_abs_x_err_m": _f(0.27, "≈", "max error about +/-0.27 m in x", "sec. 6, Fig. 15g"),
        "max_abs_y_err_m": _f(0.23, "≈", "max error about +/-0.23 m in y", "sec. 6, Fig. 15h"),
        "frac_within_0p1m": _f(0.80, ">", "more than 80 % of points within 0.1 m",
                               "sec. 6"),
        "tilt_settling_1p5deg_s": _f(3.5, "≈", "tilt settling about 3.5 s", "sec. 6, Fig. 15a"),
        "steady_max_abs_tilt_rad": _f(math.radians(1.5), "≈",
                                      "then within +/-1.5 deg", "sec. 6, Fig. 15a"),
    },
}

#: Qualitative claims per trajectory (printed as notes).
TRAJECTORY_NOTES: Dict[str, Tuple[str, ...]] = {
    "circle": (
        "2S-B has the smallest overshoot of theta and of the x/y errors of the six.",
        "D (DMLF) outer loops respond better in e_delta, worse in e_x, e_y than B.",
    ),
    "trifolium": (
        "P-D and P-B diverge.",
        "e_x, e_y much smaller with S-B and 2S-B than with S-D and 2S-D.",
        "2S-B has the smallest overshoots of the four.",
    ),
    "hexagon": (
        "P-D and P-B diverge; x/y errors decrease most quickly with 2S-B.",
        "Torques are poor at the corners (abrupt v_r, w_r changes).",
    ),
    "*": (
        "Paper claims 2S-B has the best CFI and shortest tilt settling on all three "
        "trajectories (its trifolium paragraph gives S-D the shortest tilt settling).",
    ),
}

#: The four combinations that do not diverge on the trifolium and the hexagon.
_NOT_P = ("S-D", "S-B", "2S-D", "2S-B")


@dataclass(frozen=True)
class PaperClaim:
    """A comparative statement of the paper, in a form the numbers can check.

    kind ``"min"`` / ``"max"``: ``ctrl`` has the smallest / largest value of
    every one of ``metrics`` among ``among`` (on ``traj``).  kind ``"less"``:
    for every ``(a, b)`` of ``pairs`` and every metric, value(a) <
    ``factor`` * value(b) (``factor`` < 1 for "much smaller").  Metric keys
    are summary keys.
    """
    traj: str
    text: str
    kind: str
    metrics: Tuple[str, ...]
    ctrl: str = ""
    among: Tuple[str, ...] = ()
    pairs: Tuple[Tuple[str, str], ...] = ()
    factor: float = 1.0
    source: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


_OVERSHOOTS = ("tilt_overshoot_pct", "ex_overshoot_pct", "ey_overshoot_pct")

#: Every comparative claim of the paper's section 5 (docs/model.md §7 and TRAJECTORY_NOTES).
CLAIMS: Tuple[PaperClaim, ...] = (
    PaperClaim("circle", "2S-B has the shortest tilt settling of the six (about 1.55 s)", "min",
               ("tilt_settling_s",), "2S-B", CONTROLLERS, source="sec. 5, Fig. 10a"),
    PaperClaim("circle", "P-D has the longest tilt settling of the six (about 7.06 s)", "max",
               ("tilt_settling_s",), "P-D", CONTROLLERS, source="sec. 5, Fig. 10a"),
    PaperClaim("circle", "P-D has the longest e_x settling of the six (4.44 s)", "max",
               ("ex_settling_s",), "P-D", CONTROLLERS, source="sec. 5, Fig. 10d"),
    PaperClaim("circle", "2S-B has the smallest overshoot of theta, e_x and e_y of the six", "min",
               _OVERSHOOTS, "2S-B", CONTROLLERS, source="sec. 5, Fig. 10"),
    PaperClaim("circle", "D outer loops settle e_delta sooner than B (same inner loop)", "less",
               ("edelta_settling_s",), pairs=(("P-D", "P-B"), ("S-D", "S-B"), ("2S-D", "2S-B")),
               source="sec. 5, Fig. 10f"),
    PaperClaim("circle", "B outer loops settle e_x and e_y sooner than D (same inner loop)", "less",
               ("ex_settling_s", "ey_settling_s"),
               pairs=(("P-B", "P-D"), ("S-B", "S-D"), ("2S-B", "2S-D")), source="sec. 5, Fig. 10d-e"),
    PaperClaim("circle", "2S-B has the smallest CFI of the six", "min", ("cfi",), "2S-B",
               CONTROLLERS, source="sec. 5"),
    PaperClaim("trifolium", "S-D has the shortest tilt settling of the four (about 2.3 s)", "min",
               ("tilt_settling_s",), "S-D", _NOT_P, source="sec. 5, Fig. 11a"),
    PaperClaim("trifolium", "S-B has the longest tilt settling of the four (about 4.37 s)", "max",
               ("tilt_settling_s",), "S-B", _NOT_P, source="sec. 5, Fig. 11a"),
    PaperClaim("trifolium", "e_x, e_y much smaller (here: under half, whole-run RMS) with "
               "S-B, 2S-B than with S-D, 2S-D", "less", ("rms_x_full_m", "rms_y_full_m"),
               pairs=(("S-B", "S-D"), ("2S-B", "2S-D")), factor=0.5, source="sec. 5, Fig. 11d-e"),
    PaperClaim("trifolium", "2S-B has the smallest overshoots of the four", "min", _OVERSHOOTS,
               "2S-B", _NOT_P, source="sec. 5, Fig. 11"),
    PaperClaim("trifolium", "2S-B has the smallest CFI of the four", "min", ("cfi",), "2S-B",
               _NOT_P, source="sec. 5"),
    PaperClaim("hexagon", "2S-B has the shortest tilt settling of the four (about 2.3 s)", "min",
               ("tilt_settling_release_s",), "2S-B", _NOT_P, source="sec. 5, Fig. 12c"),
    PaperClaim("hexagon", "S-D has the longest tilt settling of the four (about 3.3 s)", "max",
               ("tilt_settling_release_s",), "S-D", _NOT_P, source="sec. 5, Fig. 12c"),
    PaperClaim("hexagon", "x/y errors settle most quickly with 2S-B", "min",
               ("ex_settling_s", "ey_settling_s"), "2S-B", _NOT_P, source="sec. 5, Fig. 12d"),
    PaperClaim("hexagon", "2S-B has the smallest CFI of the four", "min", ("cfi",), "2S-B",
               _NOT_P, source="sec. 5"),
)


def claims_for(traj: Optional[str]) -> Tuple[PaperClaim, ...]:
    """The paper's comparative claims about one trajectory (empty for others)."""
    tr = canonical_traj(traj)
    return tuple(c for c in CLAIMS if c.traj == tr)


_CTRL_ALIASES = {c.replace("-", "").upper(): c for c in CONTROLLERS}


def canonical_ctrl(ctrl: Optional[str]) -> Optional[str]:
    """``"2s-b"``, ``"2SB"``, ``"2s_b"`` -> ``"2S-B"``; unknown names pass through."""
    if ctrl is None:
        return None
    key = str(ctrl).strip().upper().replace("-", "").replace("_", "").replace(" ", "")
    return _CTRL_ALIASES.get(key, str(ctrl))


def canonical_traj(traj: Optional[str]) -> Optional[str]:
    return None if traj is None else str(traj).strip().lower()


def numbers_for(traj: Optional[str], ctrl: Optional[str]) -> dict:
    """The paper's figures for one case.

    Returns ``{"simulation": {key: PaperFigure}, "experiment": {key:
    PaperFigure}, "notes": [str]}`` (empty dicts where the paper quotes
    nothing for that case).
    """
    tr, ct = canonical_traj(traj), canonical_ctrl(ctrl)
    notes = list(TRAJECTORY_NOTES.get(tr, ())) if tr in TRAJECTORIES else []
    if tr in TRAJECTORIES:
        notes += list(TRAJECTORY_NOTES["*"])
    return {
        "simulation": dict(SIMULATION.get((tr, ct), {})),
        "experiment": dict(EXPERIMENT.get((tr, ct), {})),
        "notes": notes,
    }


def as_json() -> dict:
    """The whole table as plain JSON-able data."""
    def table(t):
        return [{"traj": k[0], "ctrl": k[1],
                 "figures": {m: f.as_dict() for m, f in v.items()}} for k, v in t.items()]
    return {"simulation": table(SIMULATION), "experiment": table(EXPERIMENT),
            "notes": {k: list(v) for k, v in TRAJECTORY_NOTES.items()},
            "claims": [c.as_dict() for c in CLAIMS]}
