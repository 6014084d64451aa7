"""Which pushes can any controller catch? A capture analysis of the pushed vehicle.

    PYTHONPATH=. python tools/analysis/push_capture.py [-n 200] [--push 3] [--seed0 0]
                                                       [--population default] [--no-sim]

The world (realistic profile, the gearmotor with its rotors in the plant,
docs/model.md §1.8, §5.6, §5.13) and the push exactly as ``pytwip mc --push J``
draws them (``pytwip.mc.push_plan``: forward component J cos ψ at the CoM). Two
results, per vehicle of the population and as a function of the push:

1. **A necessary condition (no controller can do better).** Adding the forward
   and the pitch equations of §1.3 (with the rotors of §1.8: their terms cancel)
   as r·(forward) + (pitch) eliminates the motor torque:

       d/dt [ (Q r + m l cosθ) v + (P + m l r cosθ) θ' ] = m g l sinθ + m l r sinθ θ'²

   the vehicle's angular momentum about the wheel's floor contact, which no
   motor torque (internal) and no floor friction (acting at the contact) can
   change. A push J at the CoM adds J (r + l cosθ) to it. To catch a body
   falling forward the wheels must get under it; at the first instant its pitch
   rate is zero again, with the body still leaning forward (θ ≥ 0, so the right
   side has only added to the momentum), the vehicle rolls at

       v* ≥ v0 + J (r + l) / (Q r + m l)            (θ0 = θ'0 = 0 before the push)

   and the motors must still give forward torque at the motor speed v*/r (the
   pitch rate being zero, the shaft turns with the wheel) to bring the body
   back. The gearmotor gives none at or above its no-torque speed
   w0 = (η K_t d V / R − T_c) / (η K_t K_e / R + b) (§5.13's torque line at the
   largest effective duty d = 0.98, the battery's open-circuit voltage at the
   vehicle's state of charge: the best case). So a push is **not catchable by
   any controller** if v0 + J cosψ (r + l)/(Q r + m l) ≥ r w0, whatever the
   firmware does. v0 is the vehicle's speed along its heading at the push, the
   circle's 0.5 m/s (the feasible reference's cruise speed from 2 s on; the
   push comes at t ≥ 3 s).

2. **What a controller can do (a sufficient condition, by simulation).** The
   planar model (v, θ, θ') of §1.3 with the rotors of §1.8 (both gear trains
   engaged), each motor on its own torque line with the driver's 6.5 A current
   limit (`hbridge.i_max_a`) and the battery's sag (§5.13), integrated at 1 ms.
   Candidate controls: full forward torque for t1 (0 to 0.5 s in 5 ms steps),
   then a saturated LQR on (v, θ, θ') (designed on this vehicle's own linearised
   model: an upper figure, the firmware knows only the nominal one). A push is
   caught if one candidate has the body upright and still at 3 s (|θ| < 0.05 rad,
   |θ'| < 0.3 rad/s) without ever passing 80° and without asking the floor for
   more than μ N of traction. This is a lower bound on what is catchable (a
   better control may exist), and the real firmware also has its 5 ms tick, one
   tick of computation delay, the backlash and estimated states.

Output: the speed a push leaves (v* above) against r w0, for the nominal vehicle
and the population's corners, and for the N vehicles of ``pytwip mc -n N --push J``:
how many of the N pushes are catchable at all by (1), and caught by (2).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.linalg import solve_continuous_are

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hil_sim.world import motor_constants, resolve  # noqa: E402
from pytwip.mc import push_plan  # noqa: E402

#: the circle's cruise speed along the heading at the push [m/s]
V0_CIRCLE_MPS = 0.5
#: run length of the circle (the push is drawn in [3 s, T - 3 s]) [s]
T_CIRCLE_S = 30.0
#: the H-bridge's largest effective duty (1 less the dead time's 2 %)
D_EFF_MAX = 0.98
#: simulation: step, horizon, candidate full-torque times, tilt limit, end box
H_S = 1e-3
T_END_S = 3.0
T1_GRID_S = np.arange(0.0, 0.5 + 1e-9, 0.005)
TILT_LIMIT_RAD = math.radians(80.0)
END_TILT_RAD, END_RATE_RADPS = 0.05, 0.3
#: OCV per cell against SOC 0, 0.1 .. 1 (hil_sim/csrc/twip_motor.c)
OCV_CELL_V = (3.27, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.92, 3.97, 4.05, 4.20)


def ocv(soc: float, cells: float) -> float:
    return cells * float(np.interp(soc, np.linspace(0, 1, 11), OCV_CELL_V))


def vehicle(vals, i: int) -> dict:
    """Vehicle i's planar constants, motors and battery from the world's registry."""
    g = lambda k: float(vals[k][i])  # noqa: E731
    m, l, r, jt = g("plant.m"), g("plant.l"), g("plant.r"), g("plant.J_theta")
    mw, jw, grav = g("plant.M_w"), g("plant.J_w"), g("plant.g")
    mc = motor_constants(vals, i)
    jm = g("motor.jm_kgm2") if g("motor.model") and g("motor.rotor_in_plant") else 0.0
    mot = []
    for side in ("l", "r"):
        ks, rs = g(f"motor.kt_scale_{side}"), g(f"motor.r_scale_{side}")
        mot.append({"kt": mc["kt_nm_per_a"] * ks, "ke": mc["ke_vs_per_rad"] * ks,
                    "R": mc["r_ohm"] * rs, "eta": mc["eta"], "tc": mc["tc_nm"],
                    "b": mc["b_nms_per_rad"]})
    return {"m": m, "l": l, "r": r, "P": m * l * l + jt, "Q": m + 2 * mw + 2 * jw / r ** 2,
            "g": grav, "jm": jm, "mot": mot, "mu": g("floor.mu"), "mt": m + 2 * mw,
            "E": ocv(g("batt.soc"), g("batt.cells")), "Rb": g("batt.r_int_ohm"),
            "iaux": g("batt.i_aux_a"), "imax": g("hbridge.i_max_a")}


def no_torque_speed(veh: dict) -> float:
    """The motor speed [rad/s] at which the weaker motor's best torque reaches
    zero (full duty, open-circuit battery voltage)."""
    out = []
    for mt in veh["mot"]:
        k = mt["eta"] * mt["kt"]
        out.append((k * D_EFF_MAX * veh["E"] / mt["R"] - mt["tc"]) / (k * mt["ke"] / mt["R"]
                                                                          + mt["b"]))
    return min(out)


def speed_after(veh: dict, j_fwd: float, v0: float) -> float:
    """The necessary condition's v* = v0 + J (r + l) / (Q r + m l) [m/s]."""
    return v0 + j_fwd * (veh["r"] + veh["l"]) / (veh["Q"] * veh["r"] + veh["m"] * veh["l"])


def catchable_bound(veh: dict, j_fwd: float, v0: float) -> bool:
    """Necessary condition (1): False = no controller catches this push."""
    return abs(speed_after(veh, j_fwd, v0)) < veh["r"] * no_torque_speed(veh)


def mass(veh: dict, th):
    """Rolling mass matrix entries with both rotors engaged (§1.8)."""
    jm, r = veh["jm"], veh["r"]
    q = veh["Q"] + 2 * jm / r ** 2
    p = veh["P"] + 2 * jm
    c = veh["m"] * veh["l"] * np.cos(th) - 2 * jm / r
    return q, p, c


def push_state(veh: dict, j_fwd: float, v0: float):
    """(v, θ') just after the push (§5.6 with the rotors, the world's push())."""
    q, p, c = mass(veh, 0.0)
    det = q * p - c * c
    b1, b2 = j_fwd, j_fwd * veh["l"]
    return v0 + (p * b1 - c * b2) / det, (-c * b1 + q * b2) / det


def lqr_gain(veh: dict) -> np.ndarray:
    """Continuous LQR on (v, θ, θ') linearised at upright, u = total torque."""
    q, p, c = mass(veh, 0.0)
    det = q * p - c * c
    r = veh["r"]
    mgl = veh["m"] * veh["g"] * veh["l"]
    # [q c; c p] [v'; θ''] = [u / r; -u + mgl θ]
    a = np.array([[0.0, -c * mgl / det, 0.0], [0.0, 0.0, 1.0], [0.0, q * mgl / det, 0.0]])
    b = np.array([[(p / r + c) / det], [0.0], [(-c / r - q) / det]])
    qm = np.diag([1 / 0.5 ** 2, 1 / 0.05 ** 2, 1 / 1.0 ** 2])
    rm = np.array([[1 / 2.0 ** 2]])
    s = solve_continuous_are(a, b, qm, rm)
    return (np.linalg.solve(rm, b.T @ s)).ravel()


def torque_range(veh: dict, wm):
    """Total achievable torque [lo, hi] at motor speed wm (both motors, full
    duty either way, the battery's sag, the driver's current limit)."""
    lo = np.zeros_like(wm)
    hi = np.zeros_like(wm)
    for sgn, out in ((1.0, hi), (-1.0, lo)):
        d = sgn * D_EFF_MAX
        # V = E - Rb (sum d i + Iaux), i = (d V - Ke w)/R: linear in V
        num = veh["E"] - veh["Rb"] * veh["iaux"]
        den = 1.0
        for mt in veh["mot"]:
            num = num + veh["Rb"] * d * mt["ke"] * wm / mt["R"]
            den = den + veh["Rb"] * d * d / mt["R"]
        vb = num / den
        for mt in veh["mot"]:
            i = np.clip((d * vb - mt["ke"] * wm) / mt["R"], -veh["imax"], veh["imax"])
            out += mt["eta"] * mt["kt"] * i - mt["b"] * wm - mt["tc"] * np.tanh(wm / 0.05)
    return lo, hi


def simulate(veh: dict, j_fwd: float, v0: float, t1_grid=T1_GRID_S):
    """Candidate controls (full forward torque for t1, then the saturated LQR):
    which t1 catch the push (bool per t1), and the best end state."""
    n = len(t1_grid)
    v0p, thd0 = push_state(veh, j_fwd, v0)
    v = np.full(n, v0p)
    th = np.zeros(n)
    thd = np.full(n, thd0)
    ok = np.ones(n, dtype=bool)
    k = lqr_gain(veh)
    r, m, l, grav, mt = veh["r"], veh["m"], veh["l"], veh["g"], veh["mt"]
    sgn = 1.0 if thd0 >= 0 else -1.0          # the push's side: full torque towards it
    steps = int(round(T_END_S / H_S))
    for s in range(steps):
        t = s * H_S
        wm = v / r - thd
        lo, hi = torque_range(veh, wm)
        u_lqr = -(k[0] * (v - v0) + k[1] * th + k[2] * thd)
        u = np.where(t < t1_grid, np.where(sgn > 0, hi, lo), np.clip(u_lqr, lo, hi))
        q, p, c = mass(veh, th)
        det = q * p - c * c
        f1 = u / r + m * l * np.sin(th) * thd ** 2
        f2 = -u + m * grav * l * np.sin(th)
        vd = (p * f1 - c * f2) / det
        thdd = (-c * f1 + q * f2) / det
        # floor: horizontal force and normal load of the whole vehicle
        fx = mt * vd + m * l * (np.cos(th) * thdd - np.sin(th) * thd ** 2)
        fn = mt * grav - m * l * (np.sin(th) * thdd + np.cos(th) * thd ** 2)
        ok &= (np.abs(fx) <= veh["mu"] * np.maximum(fn, 0.0)) & (np.abs(th) < TILT_LIMIT_RAD)
        v = v + H_S * vd
        thd = thd + H_S * thdd
        th = th + H_S * thd
    caught = ok & (np.abs(th) < END_TILT_RAD) & (np.abs(thd) < END_RATE_RADPS)
    return caught


def threshold(veh: dict, v0: float, sim: bool, sign: float = 1.0) -> float:
    """The largest push [N s] (forward for sign 1, backward for -1) that is
    catchable: by the necessary condition (sim False) or caught in simulation."""
    test = (lambda j: bool(simulate(veh, sign * j, v0).any())) if sim else \
        (lambda j: catchable_bound(veh, sign * j, v0))
    lo, hi = 0.0, 8.0
    if test(hi):
        return hi
    for _ in range(12 if sim else 40):
        mid = 0.5 * (lo + hi)
        if test(mid):
            lo = mid
        else:
            hi = mid
    return lo


def corners(population: str):
    """The nominal vehicle and the corners of m, l, battery and motor constant."""
    base = resolve("realistic", 1)
    rows = [("nominal", {})]
    m0, l0 = float(base["plant.m"][0]), float(base["plant.l"][0])
    dm = (-0.05, 0.25) if population == "default" else (-0.30, 0.30)
    dl = (-0.10, 0.10) if population == "default" else (-0.30, 0.30)
    for a in dm:
        for b in dl:
            rows.append((f"m {a:+.0%}, l {b:+.0%}", {"m": m0 * (1 + a), "l": l0 * (1 + b)}))
    rows.append(("battery at 20 %", {}))
    rows.append(("motors K_t +10 %", {}))
    out = []
    for name, plant in rows:
        sensor = {}
        if name == "battery at 20 %":
            sensor = {"batt.soc": 0.2}
        if name == "motors K_t +10 %":
            sensor = {"motor.kt_scale_l": 1.1, "motor.kt_scale_r": 1.1}
        vals = resolve("realistic", 1, sensor=sensor, plant=plant)
        out.append((name, vehicle(vals, 0)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--push", type=float, default=3.0)
    ap.add_argument("--population", default="default")
    ap.add_argument("--no-sim", action="store_true", help="the necessary condition only")
    ap.add_argument("--csv", help="write per vehicle: seed, forward impulse, catchable, caught")
    ap.add_argument("--no-corners", action="store_true", help="skip the corner table")
    a = ap.parse_args(argv)
    v0 = V0_CIRCLE_MPS
    print(f"Pushed at v0 = {v0:g} m/s along the heading (the circle's cruise speed)")
    print(f"{'vehicle':24s} {'r w0 [m/s]':>10s} {'v* per N s':>10s} "
          f"{'bound fwd':>9s} {'bound back':>10s} "
          + ("" if a.no_sim else f"{'sim fwd':>8s} {'sim back':>8s}"))
    for name, veh in ([] if a.no_corners else corners(a.population)):
        per = speed_after(veh, 1.0, 0.0)
        row = (f"{name:24s} {veh['r'] * no_torque_speed(veh):10.3f} {per:10.3f} "
               f"{threshold(veh, v0, False):9.2f} {threshold(veh, v0, False, -1.0):10.2f} ")
        if not a.no_sim:
            row += f"{threshold(veh, v0, True):8.2f} {threshold(veh, v0, True, -1.0):8.2f}"
        print(row + "   (largest catchable push, N s)")
    seeds = list(range(a.seed0, a.seed0 + a.n))
    vals = resolve("realistic", a.n, seeds=seeds, population=a.population)
    n_bound = n_sim = 0
    jf_all = []
    rows = []
    for i, s in enumerate(seeds):
        _, _, jf = push_plan(s, T_CIRCLE_S, a.push)
        jf_all.append(jf)
        veh = vehicle(vals, i)
        b = catchable_bound(veh, jf, v0)
        n_bound += b
        c = bool(b and not a.no_sim and simulate(veh, jf, v0).any())
        n_sim += c
        rows.append((s, jf, int(b), int(c)))
    if a.csv:
        with open(a.csv, "w", encoding="utf-8") as f:
            f.write("seed,push_fwd_ns,catchable,caught_sim\n")
            for r in rows:
                f.write(f"{r[0]},{r[1]!r},{r[2]},{r[3]}\n")
    jf_all = np.array(jf_all)
    print(f"\n{a.n} vehicles of population {a.population}, a {a.push:g} N s push each "
          f"(pytwip mc -n {a.n} --push {a.push:g} --path circle):")
    print(f"  forward components J cos(psi): {np.sum(jf_all > 1.5)} above +1.5 N s, "
          f"{np.sum(np.abs(jf_all) <= 1.5)} within +-1.5, {np.sum(jf_all < -1.5)} below -1.5")
    print(f"  catchable at all (necessary condition): {n_bound} of {a.n}; "
          f"not catchable by any controller: {a.n - n_bound}")
    if not a.no_sim:
        print(f"  caught by the best simulated control: {n_sim} of {a.n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
