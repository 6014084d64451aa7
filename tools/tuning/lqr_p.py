"""The P inner loop's gains (docs/model.md §2.4) by LQR on the linearised model.

The default method for P (the Ziegler-Nichols experiment of
``tools/tuning/ziegler_nichols.py`` stays available as the documented
alternative; its gains fall from the paper's 0.2 rad release, docs/results.md).

1. Model: the firmware's own f/g terms (``twip_control_model_terms``, the
   controller's nominal plant, docs/model.md §1.3) linearised at upright and at
   rest: v' = A2 θ + g2 τ_v, θ'' = A3 θ + g3 τ_v (A2, A3 by a central difference
   of f2, f3 in θ), ω' = g1 τ_ω.
2. Speed-tilt channel, state s = (x, v, θ, θ'), x the travelled distance;
   sampled with a zero-order hold at the control period dt (200 Hz); discrete
   LQR, u = τ_v = -K s, with Bryson's rule for the weights:
   Q = diag(1/x_m², 1/v_m², 1/θ_m², 1/θ'_m²), R = 1/τ_m², the largest
   acceptable excursions X_M, V_M, TH_M, THD_M below and τ_m = 2 CTRL_TAU_MAX
   (both wheels at their limit).
3. The mapping onto the P cascade (control.h, inner P). With v_d = 0 the
   speed PI's error is e_v = -v and its integral e_s = ∫e_v dt = -x, so
       θ_ref = VKP e_v + VKI e_s = -VKP v - VKI x
       τ_v  = Kp (θ - θ_ref) + Ki ∫(θ - θ_ref) + Kd θ'
            = Kp VKI x + Kp VKP v + Kp θ + Kd θ'      (Ki = 0)
   and matching τ_v = -K s term by term:
       Kp = -K_θ,  Kd = -K_θ',  VKP = K_v / K_θ,  VKI = K_x / K_θ,  Ki = 0.
   The full-state LQR law is exactly a P cascade without the tilt integral: the
   speed PI's integral of e_v (the position) is the loop's integral action, so
   Ki = 0 is part of the mapping, not a choice.
4. Yaw channel, state (ψ, ω) with ψ = ∫ω dt: the same (ZOH, discrete LQR,
   Bryson: PSI_M, W_M, τ_m); with ω_d = 0, e_ω = -ω and e_ψ = -ψ, so
   τ_ω = WKP e_ω + WKI e_ψ gives WKP = K_ω, WKI = K_ψ; WKD = 0 (on an integrator
   plant the measured-rate derivative only rescales the loop gain).
5. I_MAX as before: a quarter of the tilt channel's torque range.

    PYTHONPATH=. python tools/tuning/lqr_p.py

prints the linearised model, the closed-loop poles (continuous equivalents,
1/s) and the gains as firmware parameters (the defaults in
``twip_control_cfg_default``, ``firmware/src/control.c``).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from pytwip._twip import ffi, lib

#: Bryson's rule: the largest acceptable excursion of each state / input
X_M = 0.5       # m: position
V_M = 0.5       # m/s: speed (a third of the trajectories' 1.5 m/s v_d clamp)
TH_M = 0.05     # rad: tilt (about 3 deg)
THD_M = 1.0     # rad/s: tilt rate (an eighth of the gyro's 8.7 rad/s range)
PSI_M = 0.1     # rad: yaw-angle error
W_M = 0.5       # rad/s: yaw-rate error


def model():
    cfg = lib.twip_control_cfg_default
    pl = ffi.addressof(cfg, "plant")
    h = 1e-4
    op, om, o0 = (ffi.new("twip_model_terms_t *") for _ in range(3))
    for th, o in ((h, op), (-h, om), (0.0, o0)):
        assert lib.twip_control_model_terms(pl, th, 0.0, 0.0, o) == lib.TWIP_OK
    a2 = (op.f2_mps2 - om.f2_mps2) / (2 * h)
    a3 = (op.f3_radps2 - om.f3_radps2) / (2 * h)
    return dict(A2=a2, A3=a3, g1=o0.g1_radps2_per_nm, g2=o0.g2_mps2_per_nm,
                g3=o0.g3_radps2_per_nm, dt=cfg.dt_s, tau_m=2.0 * cfg.tau_wheel_max_nm)


def zoh(a, b, dt):
    n, m = b.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n], blk[:n, n:] = a, b
    e = expm(blk * dt)
    return e[:n, :n], e[:n, n:]


def dlqr(a, b, q, r):
    p = solve_discrete_are(a, b, q, r)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    poles = np.log(np.linalg.eigvals(a - b @ k).astype(complex)) / 1.0
    return k, poles


def gains(verbose: bool = True) -> dict:
    m = model()
    dt = m["dt"]
    a = np.array([[0, 1, 0, 0], [0, 0, m["A2"], 0], [0, 0, 0, 1], [0, 0, m["A3"], 0]], float)
    b = np.array([[0], [m["g2"]], [0], [m["g3"]]], float)
    ad, bd = zoh(a, b, dt)
    q = np.diag([1 / X_M ** 2, 1 / V_M ** 2, 1 / TH_M ** 2, 1 / THD_M ** 2])
    r = np.array([[1 / m["tau_m"] ** 2]])
    k, zp = dlqr(ad, bd, q, r)
    kx, kv, kth, kthd = k[0]
    aw = np.array([[0, 1], [0, 0]], float)
    bw = np.array([[0], [m["g1"]]], float)
    awd, bwd = zoh(aw, bw, dt)
    kw, zw = dlqr(awd, bwd, np.diag([1 / PSI_M ** 2, 1 / W_M ** 2]),
                  np.array([[1 / m["tau_m"] ** 2]]))
    kp = -kth
    g = {"CTRL_P_KP": kp, "CTRL_P_KI": 0.0, "CTRL_P_KD": -kthd,
         "CTRL_P_VKP": kv / kth, "CTRL_P_VKI": kx / kth,
         "CTRL_P_WKP": kw[0, 1], "CTRL_P_WKI": kw[0, 0], "CTRL_P_WKD": 0.0,
         "CTRL_P_I_MAX": 0.25 * m["tau_m"]}
    if verbose:
        print(f"model: v' = {m['A2']:.4f} theta + {m['g2']:.3f} tau_v, "
              f"theta'' = {m['A3']:.2f} theta + ({m['g3']:.2f}) tau_v, "
              f"w' = {m['g1']:.2f} tau_w; dt = {dt} s, tau_m = {m['tau_m']} N m")
        print(f"Bryson: x {X_M} m, v {V_M} m/s, theta {TH_M} rad, theta' {THD_M} rad/s, "
              f"psi {PSI_M} rad, w {W_M} rad/s")
        print("speed-tilt K (x, v, theta, theta'):", " ".join(f"{x:.6g}" for x in k[0]))
        print("  closed-loop poles (1/s):",
              ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in sorted(zp / dt, key=lambda z: z.real)))
        print("yaw K (psi, w):", " ".join(f"{x:.6g}" for x in kw[0]))
        print("  closed-loop poles (1/s):",
              ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in sorted(zw / dt, key=lambda z: z.real)))
        print("as parameters:")
        for n, v in g.items():
            print(f"  {n} = {v:.6g}")
    return g


if __name__ == "__main__":
    gains()
