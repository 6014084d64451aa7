"""The speed-tilt STA's linear gain k2 (STV_K2) for a population of vehicles
(docs/model.md §2.6.1): the bound from the model mismatch, the bound from the
loop delay, and the population check.

The firmware keeps its nominal model (Table 1); the vehicle in front of it is
drawn from a population (docs/model.md §5.11). The inner 2S loop's equivalent
control cancels the NOMINAL drift of s2 (phi) and divides by the NOMINAL input
gain (b), so on a vehicle (f, g) the sliding variable moves as

    s2' = Delta + (b / b_hat) w,        Delta = phi - (b / b_hat) phi_hat,

w = -k1 |s|^1/2 sgn s - k2 s + z the STA's output. Near upright Delta = kappa theta
(the gravity terms f2, f3 of a heavier or taller body differ from the nominal
ones). With s2 = c3 theta + theta' (the speed part left out: it is slower) and
the STA's linear term only:

    theta' = s2 - c3 theta,     s2' = kappa theta - k2 (b/b_hat) s2,

which is stable if and only if  c3 k2 (b/b_hat) > kappa,  i.e.

    k2 > k2_low = max over the population of kappa / (c3 b/b_hat)        (1)

(a necessary condition of this reduced loop; the square-root term and z only add
gain near s = 0). The loop also has a delay: one control tick (the computation
delay), the motor's current/torque lag and the DLPF's group delay, T_loop. A
first-order loop of gain k (here k2 b/b_hat) keeps phase margin pi/2 - k T_loop > 0
only while k < pi / (2 T_loop):

    k2 < k2_high = min over the population of pi / (2 T_loop b/b_hat)       (2)

The shipped STV_K2 lies inside [k2_low, k2_high] with margin on both sides, and
the population (``--sweep``) confirms it: falls and tilt percentiles per k2,
through the batch runner.

    PYTHONPATH=. python tools/tuning/robust_2s.py            # the bounds (1), (2)
    PYTHONPATH=. python tools/tuning/robust_2s.py --sweep 200 --paths circle hexagon
"""
from __future__ import annotations

import argparse
import itertools
import math
import sys

import numpy as np

from hil_sim.plant import Plant, PlantParams

#: the firmware's s2 surface (control.c defaults CTRL_C3, CTRL_C4)
C3, C4 = 8.0, -6.0
#: the loop delay [s]: one 200 Hz tick + the 10 ms motor lag + the DLPF_CFG 3
#: group delay (4.8 ms gyro) -- the realistic world's figures (docs/model.md §5)
T_LOOP_S = 0.005 + 0.010 + 0.0048


def terms(pp: PlantParams, th: float):
    """(f2, f3, g2, g3) of the paper's equations (the firmware's model) at tilt th,
    at rest: v' = f2 + g2 tau_v, theta'' = f3 + g3 tau_v."""
    p = Plant(pp, model="paper")
    f = p._acc(0.0, 0.0, th, 0.0, 0.0, 0.0)
    h = p._acc(0.0, 0.0, th, 0.0, 1.0, 0.0)
    return f[0], f[2], h[0] - f[0], h[2] - f[2]


def mismatch(pp: PlantParams, nominal: PlantParams, th: float = 0.05):
    """(kappa [1/s^2 per rad], b/b_hat) of a vehicle against the nominal model."""
    f2, f3, g2, g3 = terms(pp, th)
    F2, F3, G2, G3 = terms(nominal, th)
    phi, b = -C4 * f2 + f3, g3 - C4 * g2
    phih, bh = -C4 * F2 + F3, G3 - C4 * G2
    return (phi - (b / bh) * phih) / th, b / bh


def corners(span_m: float, span_l: float, nominal: PlantParams):
    for fm, fl in itertools.product((1 - span_m, 1.0, 1 + span_m), (1 - span_l, 1.0, 1 + span_l)):
        yield fm, fl, PlantParams(**{**nominal.as_dict(), "m": nominal.m * fm, "l": nominal.l * fl})


def bounds(span_m: float, span_l: float, out=sys.stdout):
    nominal = PlantParams()
    lo, hi = 0.0, math.inf
    print(f"population corners m x(1 +- {span_m:g}), l x(1 +- {span_l:g}); c3 = {C3:g}, "
          f"T_loop = {T_LOOP_S * 1e3:.1f} ms", file=out)
    print("   m      l     kappa [1/s^2/rad]  b/b_hat   k2 > (1)   k2 < (2)", file=out)
    for fm, fl, pp in corners(span_m, span_l, nominal):
        kappa, ratio = mismatch(pp, nominal)
        need = max(kappa, 0.0) / (C3 * ratio)
        cap = math.pi / (2.0 * T_LOOP_S * ratio)
        lo, hi = max(lo, need), min(hi, cap)
        print(f"  x{fm:<5.2f} x{fl:<5.2f} {kappa:+10.1f}        {ratio:6.3f}   {need:8.1f}   {cap:8.1f}",
              file=out)
    print(f"k2 must lie in ({lo:.1f}, {hi:.1f}); geometric centre {math.sqrt(lo * hi):.1f}", file=out)
    return lo, hi


def sweep(n: int, paths, k2s, populations):
    from hil_sim.batch import run_batch

    def pct(a, q):
        a = np.asarray(a, float)
        return float(np.percentile(np.where(np.isfinite(a), a, np.inf), q))

    for pop in populations:
        for path in paths:
            for k2 in k2s:
                r = run_batch(path, "2S-B", seeds=range(n), profile="realistic", population=pop,
                              params={"STV_K2": float(k2)})
                m = r.metrics
                falls = int(np.sum(np.asarray(m["diverged"], bool)))
                print(f"{pop:8s} {path:9s} STV_K2 {k2:5.1f}: diverged {falls:3d} of {n}, "
                      f"steady RMS pos p95 {pct(m['steady_rms_pos_m'], 95):.3f} m, "
                      f"steady max|theta| p95 "
                      f"{math.degrees(pct(m['steady_max_abs_tilt_rad'], 95)):.1f} deg", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--span-m", type=float, default=0.30, help="relative mass span (stress: 0.3)")
    ap.add_argument("--span-l", type=float, default=0.30, help="relative CoM-height span")
    ap.add_argument("--sweep", type=int, default=0, metavar="N", help="also run N vehicles per case")
    ap.add_argument("--paths", nargs="+", default=["circle", "hexagon"])
    ap.add_argument("--k2", nargs="+", type=float, default=[10, 20, 30, 45, 70])
    ap.add_argument("--populations", nargs="+", default=["default", "stress"])
    a = ap.parse_args(argv)
    bounds(a.span_m, a.span_l)
    if a.sweep:
        sweep(a.sweep, a.paths, a.k2, a.populations)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
