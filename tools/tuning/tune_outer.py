"""Tuning of the two outer loops, each for its own law (docs/model.md §2.2, §2.3).

D (direct Lyapunov law) has the gains λ2, λ3, λ4 (`CTRL_D_L2..L4`); B
(backstepping) has λ1..λ4 and the weight of the derived ω·e_y term
(`CTRL_L1..L4`, `CTRL_B_WEY`). Both are tuned by the same procedure and the same
objective, each over its own gains:

* closed loop: the full SIL (``hil_sim.runner.run_sil``: the firmware's own
  sensing and estimation), `paper` profile, no command link, inner loop 2S (the
  default), released from the paper's θ0 = 0.2 rad, the default durations
  (circle 30 s, trifolium 62.8 s, hexagon 48 s);
* objective (smaller is better), the paper's claim for its best controller --
  "best CFI and shortest tilt settling" -- turned into a cost:

      J = mean CFI over the three paths
          + 0.05 /s * [max(0, ts_circle - 1.55 s) + max(0, ts_hex_release - 2.3 s)]

  i.e. tracking (CFI) with the paper's 2S-B tilt-settling figures (circle 1.55 s,
  hexagon release transient 2.3 s) as soft limits; a run that diverges costs 1e3,
  a tilt that never settles counts as settling at the end of the run;
* constraint, time-scale separation of the cascade: the speed command v_d is what
  the inner loop turns into a lean, so the outer loop's e_x rate λ2 (ė_x = -λ2 e_x
  when v follows v_d) is kept at most a fifth of the slowest pole of the inner
  loop's speed-tilt sliding dynamics (docs/model.md §2.5, twip_control_sliding_charpoly
  at the firmware's c2, c3, c4: -1.87 1/s, so λ2 <= 0.375 1/s). The yaw gains are
  not constrained (yaw does not tilt the body at linear order). The constraint was
  added after a first grid without it chose λ2 = 2 1/s for both laws (and λ1 = 0.3,
  B_WEY = 1 for B): better CFI in the paper world, but with the realistic world's
  motor lag and computation delay that B fell at every hexagon release (100 of 100
  seeds) and that D at 1 of 100 hexagon vertices; the constraint itself is the
  model's, not a realistic-world fit. For B it bounds B's whole e_x feedback gain
  λ2 + λ1 ω_r tanh(ω_r) (the backstepping term λ1 tanh(ω_r) ω_r e_x adds to λ2), at the
  paper paths' largest ω_r tanh(ω_r) = 0.231 rad/s (circle, ω_r = 0.5 rad/s): a first
  grid without it chose λ1 = 2 (e_x gain 0.82 1/s), whose realistic populations fell
  (1 of 200 default and 4 of 200 stress vehicles on the hexagon) and tilted
  7.7-16.5° (p95 after 3.5 s);
* constraint, B is backstepping and not D: the coupling of its virtual error
  z = e_x - λ1 tanh(ω_r) e_y is active, λ1 >= L1_MIN = 0.2 / tanh(0.5) = 0.433 (on the
  paper's circle a lateral error moves v_d by at least a fifth of what the same
  along-track error does; below that B's tuning ended at λ1 = 0, the D law, and every
  -D run equalled the -B run);
* search: the full grid GRID_D (D) or GRID_B (B) below; the grid point with the
  smallest J is the default (a tie to 1e-6 keeps the shipped point: D's 0.357, 40, 30
  and 0.357, 23.09, 19.49 both cost J = 0.0801226).

    PYTHONPATH=. python tools/tuning/tune_outer.py            # both laws, full grids
    PYTHONPATH=. python tools/tuning/tune_outer.py --law D    # one law
    PYTHONPATH=. python tools/tuning/tune_outer.py --check    # J at the shipped defaults
    PYTHONPATH=. python tools/tuning/tune_outer.py --separation 3   # a looser constraint
    PYTHONPATH=. python tools/tuning/tune_outer.py --separation 0   # no constraint

The last lines printed are the chosen values as firmware parameters.
"""
from __future__ import annotations

import argparse
import itertools
from multiprocessing import Pool

import numpy as np

from hil_sim.runner import run_sil

TRAJS = ("circle", "trifolium", "hexagon")
TS_LIMIT = {"circle": 1.55, "hexagon": 2.3}     # the paper's 2S-B tilt settling (s)
TS_WEIGHT = 0.05                                # cost per second beyond the limit
INNER = "2S"

#: the gains of each law and their grids (the B system tuning of tools/tuning/tune_sil.py,
#: 0.357 / 23.09 / 19.49, is one of the points)
L2_ALL = (0.1, 0.15, 0.2, 0.25, 0.3, 0.357, 0.5, 0.7, 1.0, 1.4, 2.0)
SEPARATION = 5.0                                # inner slowest pole / outer lambda2


def slowest_sliding_pole() -> float:
    """|Re| of the slowest pole of the s2 sliding dynamics at the firmware's defaults."""
    from pytwip._twip import ffi, lib
    from pytwip.firmware import Firmware
    fw = Firmware()
    c2, c3, c4 = (fw.get_param(k) for k in ("CTRL_C2", "CTRL_C3", "CTRL_C4"))
    a = [ffi.new("float *") for _ in range(3)]
    cfg = lib.twip_control_cfg_default
    assert lib.twip_control_sliding_charpoly(ffi.addressof(cfg, "plant"), c2, c3, c4,
                                             *a) == lib.TWIP_OK
    return float(min(-np.roots([1.0, a[0][0], a[1][0], a[2][0]]).real))


L2_MAX = slowest_sliding_pole() / SEPARATION
L2 = tuple(v for v in L2_ALL if v <= L2_MAX)
L3 = (5.0, 10.0, 23.09, 40.0)
L4 = (5.0, 10.0, 19.49, 30.0)
GRID_D = {"CTRL_D_L2": L2, "CTRL_D_L3": L3, "CTRL_D_L4": L4}
#: B's backstepping coupling must be active: lambda1 >= L1_MIN (docs/model.md §2.3).
#: z = e_x - lambda1 tanh(w_r) e_y; on the paper's circle (w_r = v_r / R = 0.5 rad/s) a
#: lateral error must move B's speed command by at least a fifth of what the same
#: along-track error does: lambda1 tanh(0.5) lambda2 >= lambda2 / 5, lambda1 >= 0.433.
L1_COUPLING_MIN = 0.2
L1_MIN = L1_COUPLING_MIN / float(np.tanh(0.5))
L1 = tuple(v for v in (0.0, 0.1, 0.3, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5, 2.0) if v >= L1_MIN)
#: B's speed law feeds e_x back with lambda2 + lambda1 w_r tanh(w_r) (the term
#: lambda1 tanh(w_r) w_r e_x, from e_y' = -w e_x + ...): the cascade constraint holds for
#: that whole gain, at the largest w_r tanh(w_r) of the three paper paths (circle and
#: trifolium peak: w_r = 0.5 rad/s, 0.231 rad/s; hexagon: w_r = 0)
W_TANH_MAX = 0.5 * float(np.tanh(0.5))
GRID_B = {"CTRL_L1": L1, "CTRL_B_WEY": (0.0, 1.0),
          "CTRL_L2": L2, "CTRL_L3": L3, "CTRL_L4": L4}


def b_ex_gain(p: dict) -> float:
    """B's e_x feedback gain at the paper paths' largest w_r tanh(w_r)."""
    return p["CTRL_L2"] + p["CTRL_L1"] * W_TANH_MAX
GRIDS = {"D": GRID_D, "B": GRID_B}


def figures(law: str, params: dict) -> dict:
    """CFI and tilt settling of the 2S-<law> runs with these outer gains."""
    out = {}
    for traj in TRAJS:
        r = run_sil(traj, ctrl=f"{INNER}-{law}", profile="paper", link="none",
                    params=params)
        s = r.summary
        if s["diverged"]:
            out[traj] = None
            continue
        key = "tilt_settling_release_s" if traj == "hexagon" else "tilt_settling_s"
        ts = s.get(key)
        t = np.asarray(r.log["t_s"])
        th = np.abs(np.asarray(r.log["theta_rad"]))[t >= 0.0]
        out[traj] = {"cfi": s["cfi"], "ts": s["duration_s"] if ts is None else ts,
                     "th": float(np.nanmax(th))}
    return out


def cost(fig: dict) -> float:
    if any(v is None for v in fig.values()):
        return 1e3
    j = sum(fig[t]["cfi"] for t in TRAJS) / len(TRAJS)
    for traj, lim in TS_LIMIT.items():
        j += TS_WEIGHT * max(0.0, fig[traj]["ts"] - lim)
    return j


def evaluate(args):
    law, params = args
    try:
        fig = figures(law, params)
    except Exception as e:  # noqa: BLE001  (a gain the firmware refuses)
        return 1e3, params, {"error": str(e)}
    return cost(fig), params, fig


def set_separation(factor: float):
    """The constraint lambda2 <= slowest sliding pole / factor (0: none)."""
    global L2_MAX, L2, SEPARATION
    SEPARATION = factor
    L2_MAX = slowest_sliding_pole() / factor if factor > 0 else float("inf")
    L2 = tuple(v for v in L2_ALL if v <= L2_MAX)
    GRID_D["CTRL_D_L2"] = L2
    GRID_B["CTRL_L2"] = L2


def points(law: str):
    grid = GRIDS[law]
    pts = [dict(zip(grid, v)) for v in itertools.product(*grid.values())]
    if law == "B":
        pts = [p for p in pts if b_ex_gain(p) <= L2_MAX]
    return pts


def defaults(law: str) -> dict:
    from pytwip.firmware import Firmware
    fw = Firmware()
    return {k: fw.get_param(k) for k in GRIDS[law]}


def fmt(j, params, fig):
    g = " ".join(f"{k}={v:g}" for k, v in params.items())
    if "error" in fig:
        return f"J {j:8.4f} | {g} | {fig['error']}"
    f = " ".join(f"{t} " + ("DIVERGED" if fig[t] is None else
                            f"CFI {fig[t]['cfi']:.4f} ts {fig[t]['ts']:.2f} "
                            f"th {fig[t]['th']:.3f}") for t in TRAJS)
    return f"J {j:8.4f} | {g} | {f}"


def tune(law: str, jobs: int = 2, top: int = 8):
    pts = points(law)
    with Pool(jobs) as pool:
        res = pool.map(evaluate, [(law, p) for p in pts])
    # a tie (J equal to 1e-6: within the figures' own rounding) keeps the shipped point
    shipped = defaults(law)
    res.sort(key=lambda r: (round(r[0], 6), any(abs(r[1][k] - shipped[k]) > 1e-4 * abs(shipped[k])
                                                for k in r[1])))
    print(f"outer {law}: {len(pts)} grid points, inner {INNER}, lambda2 <= {L2_MAX:.4f} 1/s "
          f"(slowest sliding pole / {SEPARATION:g}; 0: none), best {top}:")
    for r in res[:top]:
        print("  " + fmt(*r))
    return res[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--law", choices=("D", "B"), action="append")
    ap.add_argument("--check", action="store_true", help="J at the shipped defaults only")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--separation", type=float, default=SEPARATION,
                    help="inner slowest pole / lambda2 at least this (0: no constraint)")
    a = ap.parse_args(argv)
    set_separation(a.separation)
    laws = a.law or ["D", "B"]
    chosen = {}
    for law in laws:
        if a.check:
            p = defaults(law)
            r = evaluate((law, p))
            print(f"outer {law} at the shipped defaults:\n  " + fmt(*r))
        else:
            r = tune(law, a.jobs)
        chosen.update(r[1])
    print("as parameters:")
    for k, v in chosen.items():
        print(f"  {k} = {v:g}")
    return chosen


if __name__ == "__main__":
    main()
