"""Closed-loop tuning of 2S-B through the full SIL (the firmware's own sensing
and estimation in the loop) — how the system tuning in twip_cfg_defaults()
was chosen.

    python tools/tuning/tune_sil.py            # evaluate the current defaults
    python tools/tuning/tune_sil.py --search   # random search (2 processes, ~1 min)

Objective: max(circle tilt settling / 1.55 s, hexagon release-transient tilt
settling / 2.3 s), plus a penalty when the circle's e_x/e_y settle later than
6 s; runs that diverge or do not settle are discarded.
"""
import argparse
import random
from multiprocessing import Pool

from hil_sim.runner import run_sil


def evaluate(params):
    try:
        c = run_sil("circle", duration_s=15, params=params).summary
        h = run_sil("hexagon", duration_s=3.95, params=params).summary   # before the first vertex
    except Exception as e:  # a parameter the firmware refuses (e.g. unstable surfaces)
        return (99.0, params, str(e))
    if c["diverged"] or h["diverged"] or c["tilt_settling_s"] is None or h["tilt_settling_s"] is None:
        return (50.0, params, "diverged or not settled")
    ex, ey = c["ex_settling_s"] or 99.0, c["ey_settling_s"] or 99.0
    score = max(c["tilt_settling_s"] / 1.55, h["tilt_settling_s"] / 2.3) + 0.05 * max(0.0, max(ex, ey) - 6.0)
    return (score, params, dict(circle_tilt=c["tilt_settling_s"], hexagon_release_tilt=h["tilt_settling_s"],
                                circle_ex=ex, circle_ey=ey))


def candidates(n, seed):
    rng = random.Random(seed)
    yield {}
    for _ in range(n):
        yield {"CTRL_L2": round(rng.uniform(0.3, 1.2), 3), "CTRL_L3": round(rng.uniform(3, 25), 2),
               "CTRL_L4": round(rng.uniform(3, 20), 2), "CTRL_VFILT_HZ": round(rng.uniform(1.5, 10), 2),
               "CTRL_C2": round(rng.uniform(1, 5), 2), "CTRL_C3": round(rng.uniform(5, 14), 2),
               "CTRL_C4": round(rng.uniform(-12, -3), 2)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--search", action="store_true")
    ap.add_argument("-n", type=int, default=110)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if not args.search:
        print(evaluate({}))
        return
    with Pool(2) as pool:
        res = sorted(pool.map(evaluate, candidates(args.n, args.seed)), key=lambda r: r[0])
    for r in res[:8]:
        print(r)


if __name__ == "__main__":
    main()
