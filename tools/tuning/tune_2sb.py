"""Reproduces the tuning of twip_control_cfg_default (2S-B).

History (see the report / control.h): a random search (search.py) showed the
structure needed -- fast sliding poles (c4 ~ -6), a modest lambda2, a
command prefilter, the 3p form of the B speed law (b_w_ey_gain = 0) and a
lean limit; this script runs the final grid that picked the defaults and then
prints the metrics of the defaults on the three trajectories.

Closed loop: hil_sim.plant RK4 at 1 kHz, firmware controller at 200 Hz fed
the true state, start pose of docs/model.md §3, theta0 = 0.2 rad, zero rates.
Settling: last time outside +-max(2 % of |initial|, 0.01 rad / 0.01 m).

    PYTHONPATH=. python tools/tuning/tune_2sb.py [--grid]
"""
import itertools
import sys
from multiprocessing import Pool

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from closed_loop import TRAJ, make_cfg, metrics, run  # noqa: E402

FIXED = dict(c2=3.0, c3=8.0, c4=-6.0, lambda1=0.0, w_filter_hz=8.0, w_d_max_radps=5.0,
             theta_cmd_max_rad=0.25)
GRID = dict(v_filter_hz=[5.0, 8.0], lambda2=[0.4, 0.5, 0.6], lambda3=[10.0, 20.0],
            b_w_ey_gain=[0.0, 1.0], lambda4=[10.0, 20.0])


def evaluate(over):
    d = dict(FIXED)
    d.update(over)
    r = {}
    for k in TRAJ:
        log, div = run(k, cfg=make_cfg(**d))
        r[k] = metrics(log, div)
        r[k]["max_abs_theta"] = float(abs(log[:, 3]).max())
    return over, r


def line(over, r):
    c, h, t = r["circle"], r["hexagon"], r["trifolium"]
    ok = not (c["diverged"] or h["diverged"] or t["diverged"])
    return (f"{over} | circle th {c['ts_theta']:.2f} ex {c['ts_ex']:.2f} ey {c['ts_ey']:.2f} "
            f"ed {c['ts_ed']:.2f} | hex th(<4s) {h['ts_theta_first4s']:.2f} vertex-peak "
            f"{h['max_theta_after5']:.3f} | tri e {t['ts_ex']:.1f}/{t['ts_ey']:.1f} "
            f"{'ok' if ok else 'DIVERGED'}")


if __name__ == "__main__":
    if "--grid" in sys.argv:
        keys = list(GRID)
        pts = [dict(zip(keys, v)) for v in itertools.product(*GRID.values())]
        with Pool(2) as pool:
            res = pool.map(evaluate, pts)
        # rank: circle tilt settling first (target 1.55 s), then e-settling, then vertex peak
        res.sort(key=lambda x: (x[1]["circle"]["ts_theta"] > 1.55,
                                x[1]["hexagon"]["max_theta_after5"] + 0.02 *
                                (x[1]["circle"]["ts_ex"] + x[1]["circle"]["ts_ey"])))
        for over, r in res:
            print(line(over, r))
    print("defaults (twip_control_cfg_default):")
    for k in TRAJ:
        log, div = run(k)
        m = metrics(log, div)
        m["max_abs_theta"] = float(abs(log[:, 3]).max())
        print(" ", k, {a: (round(b, 3) if isinstance(b, float) else b) for a, b in m.items()})
    print("same with the derived B law (b_w_ey_gain = 1):")
    for k in TRAJ:
        log, div = run(k, cfg=make_cfg(b_w_ey_gain=1.0))
        m = metrics(log, div)
        print(" ", k, {a: round(b, 3) for a, b in m.items()
                       if a in ("ts_theta", "ts_theta_first4s", "ts_ex", "ts_ey", "ts_ed",
                                "max_theta_after5")}, "DIVERGED" if div else "")
