"""Random search over the 2S-B gains (throwaway tuning aid).

Objective: tilt settling on the circle (target 1.55 s) and hexagon (2.3 s),
plus e_x/e_y/e_delta settling on the circle, with divergence penalised.
    PYTHONPATH=. python tools/tuning/search.py N_RANDOM SEED [center.json SCALE]
"""
import json
import math
import sys
from multiprocessing import Pool

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from closed_loop import make_cfg, metrics, run  # noqa: E402
from pytwip._twip import ffi, lib  # noqa: E402

SPACE = [  # name, lo, hi, log?
    ("c2", 0.3, 6.0, True), ("c3", 3.0, 25.0, True), ("c4", -6.5, -1.0, False),
    ("lambda1", 0.0, 0.3, False), ("lambda2", 0.3, 4.0, True), ("lambda3", 1.0, 40.0, True),
    ("lambda4", 3.0, 40.0, True), ("b_w_ey_gain", 0.0, 1.0, False),
    ("v_filter_hz", 0.3, 8.0, True), ("w_filter_hz", 2.0, 15.0, True),
    ("sta_v.k2", 0.5, 30.0, True), ("sta_v.k1_init", 0.5, 8.0, True),
    ("sta_w.k2", 0.5, 30.0, True), ("w_d_max_radps", 2.0, 6.0, True),
]


def decode(u):
    d = {}
    for (n, lo, hi, lg), x in zip(SPACE, u):
        x = min(max(x, 0.0), 1.0)
        d[n] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) if lg
                     else lo + x * (hi - lo))
    d["sta_v.k1_min"] = min(d["sta_v.k1_init"], 1.0)
    return d


def encode(d):
    u = []
    for n, lo, hi, lg in SPACE:
        x = d[n]
        u.append((math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo)) if lg
                 else (x - lo) / (hi - lo))
    return np.array(u)


def objective(d, kinds=("circle", "hexagon")):
    try:
        cfg = make_cfg(**d)
        ctl = ffi.new("twip_control_t *")
        if lib.twip_control_init(ctl, cfg) != lib.TWIP_OK:
            return 1e3, {}
        res = {}
        for k in kinds:
            log, div = run(k, cfg=cfg)
            m = metrics(log, div)
            res[k] = m
            if div:
                return 100.0 + 10.0 / (1.0 + log[-1, 0]), res
        c, h = res["circle"], res["hexagon"]
        J = max(c["ts_theta"] / 1.5, h["ts_theta_first4s"] / 2.2, 1.0)
        J += 0.05 * (c["ts_ex"] + c["ts_ey"] + c["ts_ed"]) / 3.0
        J += 10.0 * h.get("max_theta_after5", 0.0)
        return J, res
    except Exception as e:  # noqa: BLE001
        return 1e3, {"err": str(e)}


def eval_u(u):
    d = decode(u)
    J, res = objective(d)
    return J, d, res


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 64
    rng = np.random.default_rng(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    if len(sys.argv) > 3:
        c = encode(json.load(open(sys.argv[3]))[0][1])
        U = np.clip(c + float(sys.argv[4]) * rng.standard_normal((n, len(SPACE))), 0, 1)
        U[0] = c
    else:
        U = rng.random((n, len(SPACE)))
    with Pool(2) as pool:
        out = pool.map(eval_u, list(U))
    out.sort(key=lambda r: r[0])
    for J, d, res in out[:5]:
        print(round(J, 3), {k: round(v, 3) for k, v in d.items()})
        for k, m in res.items():
            print("    ", k, {a: round(b, 3) for a, b in m.items() if isinstance(b, float)})
    json.dump([(J, d) for J, d, _ in out[:20]], open("/tmp/search_top.json", "w"))
