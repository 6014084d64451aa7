"""Ziegler-Nichols tuning of the P inner loop (docs/model.md §2.4), as the paper did.

The loop is closed the way every SIL run closes it (``hil_sim.runner.run_sil``:
the C firmware through ``pytwip.Firmware`` at 200 Hz, its own attitude filter,
odometry and estimator, on the ``hil_sim.plant`` plant at 1 kHz, paper
profile, no command link), controller P-B, released from a small tilt.

1. Tilt loop only: speed PI off (CTRL_P_VKP = CTRL_P_VKI = 0), no tilt
   integral (CTRL_P_KI = 0), yaw PID off. Pure P (step 1a): with tau_v = Kp theta the
   linearised tilt dynamics are theta'' = (a - |g3| Kp) theta (a ~ 496 1/s^2,
   |g3| ~ 856), an undamped oscillator for every Kp > a/|g3| ~ 0.58 N m/rad.
   In the SIL the firmware's attitude estimate adds a little phase lead, so
   pure P decays for Kp ~ 1.2-2.24, but beyond that the loop does not
   oscillate with a growing amplitude, it falls: pure P gives no Ku/Tu. So
   the variant used (step 1b) is the usual one for an open-loop-unstable
   plant: a small fixed damping KD0 = 0.01 N m s/rad (zeta ~ 0.08 at the
   limit) and the *upper* stability limit in Kp, where the phase lag of the
   sample-and-hold and the estimator eats KD0's phase lead: a clean sustained
   oscillation. That Kp is the ultimate gain Ku, its period Tu.
2. Ku by bisection on the growth rate of the tilt oscillation (log of the
   peak amplitudes against time, least squares): decaying below Ku, growing
   above. Tu from the zero crossings at the last growing gain.
3. Classic ZN PID: Kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8 -> Ki = Kp/Ti,
   Kd = Kp Td.
4. Speed PI (lean command theta_ref = VKP e_v + VKI int e_v), chosen on
   the linearised cascade with the ZN tilt PID: the firmware's model terms
   at upright (v' = A2 theta + g2 tau_v, theta'' = A3 theta + g3 tau_v, from
   twip_control_model_terms), sampled with a zero-order hold at the control
   period, states (v, theta, theta', int e_theta, int e_v). Rule: the (VKP,
   VKI) of a log grid that makes the slowest closed-loop mode decay fastest.
   (A first rule, "critically damped speed loop a decade below the tilt
   loop, v' = K_acc theta_ref", gave VKP = 0.83, VKI = 1.18 and a linearised
   loop with a pole at +126 1/s: the speed term reaches the wheels directly,
   tau_v = Kp (theta - theta_ref), and the ZN tilt loop's dominant pair
   (-0.35 +- 40.2j 1/s sampled) is too lightly damped to absorb it.)
5. Yaw-rate PID: the channel is an integrator, w' = g1 tau_w (g1 from the
   model terms). Rule: crossover w_c = w_u/4 (the same lag that limits the
   tilt loop then costs about a quarter of its phase), WKP = w_c/g1, the
   integral zero a factor 5 below the crossover (WKI = WKP w_c/5), WKD = 0:
   on an integrator plant the derivative of the measured rate is the torque
   itself (tau_w (1 + g1 WKD) = ...), which only rescales the loop gain.
6. I_MAX: the I terms may hold at most a quarter of the tilt channel's torque
   range (0.25 x 2 CTRL_TAU_MAX).

    PYTHONPATH=. python tools/tuning/ziegler_nichols.py

prints every figure and the gains. They were the firmware's P defaults until the
LQR gains of ``tools/tuning/lqr_p.py`` replaced them (with these, P-D and P-B fall
from the paper's 0.2 rad release: docs/results.md); ``ZN_PARAMS`` records them,
to be set through the parameters (``--set CTRL_P_KP=...``).
"""
from __future__ import annotations

import math

import numpy as np

from hil_sim.runner import run_sil
from pytwip._twip import ffi, lib

#: the gains this script prints (Ku = 4.278 N m/rad, Tu = 111.1 ms), as parameters
ZN_PARAMS = {"CTRL_P_KP": 2.56678, "CTRL_P_KI": 46.2121, "CTRL_P_KD": 0.035642,
             "CTRL_P_VKP": 0.001, "CTRL_P_VKI": 2.51189, "CTRL_P_WKP": 0.0143285,
             "CTRL_P_WKI": 0.0405217, "CTRL_P_WKD": 0.0, "CTRL_P_I_MAX": 0.4}

THETA0_RAD = 0.02      # small release tilt: the experiment stays linear (no torque clamp)
T_EXP_S = 3.0          # experiment length after release
KD0 = 0.01             # N m s/rad: fixed damping of the tilt-only experiment


def experiment(kp: float, kd: float = None, duration_s: float = T_EXP_S):
    """Tilt-only P(+KD0) loop: returns (t, theta) after release."""
    kd = KD0 if kd is None else kd
    # every P gain set here: the experiment does not depend on the defaults it
    # produces (yaw PID off: tau_w = 0, the vehicle does not steer)
    params = {"CTRL_P_KP": kp, "CTRL_P_KD": kd, "CTRL_P_KI": 0.0, "CTRL_P_VKP": 0.0,
              "CTRL_P_VKI": 0.0, "CTRL_P_WKP": 0.0, "CTRL_P_WKI": 0.0, "CTRL_P_WKD": 0.0,
              "CTRL_P_I_MAX": 0.4}
    r = run_sil("circle", ctrl="P-B", profile="paper", link="none", duration_s=duration_s,
                theta0_rad=THETA0_RAD, params=params)
    t = np.asarray(r.log["t_s"])
    th = np.asarray(r.log["theta_rad"])
    k = np.isfinite(t) & np.isfinite(th) & (t >= 0.0)
    return t[k], th[k]


def growth(t, th):
    """Growth rate (1/s) of the tilt oscillation's peak amplitudes and its
    period (s). The slow drift of the tilt-only loop (no speed loop; the
    attitude filter's accelerometer term) is removed first by subtracting a
    0.15 s moving average; the first 0.3 s (release transient) are skipped.
    A fall (|theta| beyond 0.5 rad) counts as growing."""
    if np.any(np.abs(th) > 0.5):
        return math.inf, math.nan
    dt = float(np.median(np.diff(t)))
    n = max(3, int(round(0.15 / dt)) | 1)
    pad = np.pad(th, (n // 2, n // 2), mode="edge")
    x = th - np.convolve(pad, np.ones(n) / n, mode="valid")
    keep = (t > 0.3) & (t < t[-1] - 0.1)
    t, x = t[keep], x[keep]
    a = np.abs(x)
    pk = [i for i in range(1, len(a) - 1) if a[i] >= a[i - 1] and a[i] > a[i + 1] and a[i] > 1e-7]
    zc = np.nonzero(np.diff(np.signbit(x)))[0]
    period = float(2.0 * np.mean(np.diff(t[zc]))) if len(zc) > 3 else math.nan
    if len(pk) < 4:
        return -math.inf, period      # no oscillation left: well damped
    return float(np.polyfit(t[pk], np.log(a[pk]), 1)[0]), period


def model_gains():
    """K_acc (m/s^2 per rad of held lean) and g1 from the firmware's model."""
    cfg = lib.twip_control_cfg_default
    o0 = ffi.new("twip_model_terms_t *")
    o1 = ffi.new("twip_model_terms_t *")
    h = 1e-3
    assert lib.twip_control_model_terms(ffi.addressof(cfg, "plant"), 0.0, 0.0, 0.0, o0) == lib.TWIP_OK
    assert lib.twip_control_model_terms(ffi.addressof(cfg, "plant"), h, 0.0, 0.0, o1) == lib.TWIP_OK
    a2 = (o1.f2_mps2 - o0.f2_mps2) / h
    a3 = (o1.f3_radps2 - o0.f3_radps2) / h
    k_acc = a2 + o0.g2_mps2_per_nm * a3 / abs(o0.g3_radps2_per_nm)
    return k_acc, o0.g1_radps2_per_nm, a3, abs(o0.g3_radps2_per_nm)


def _expm(a):
    """Matrix exponential (scaling and squaring, Taylor series): numpy only."""
    n = max(0, int(np.ceil(np.log2(max(np.abs(a).sum(axis=1).max(), 1e-12)))) + 4)
    b = a / (2.0 ** n)
    e = np.eye(len(a))
    term = np.eye(len(a))
    for k in range(1, 20):
        term = term @ b / k
        e = e + term
    for _ in range(n):
        e = e @ e
    return e


def linear_cascade(kp, ki, kd, vkp, vki, dt=None):
    """Closed-loop transition matrix of the linearised P cascade (v_d = 0),
    sampled at the control period: states (v, theta, theta', int e_theta, int e_v)."""
    cfg = lib.twip_control_cfg_default
    dt = cfg.dt_s if dt is None else dt
    o0 = ffi.new("twip_model_terms_t *")
    o1 = ffi.new("twip_model_terms_t *")
    h = 1e-3
    lib.twip_control_model_terms(ffi.addressof(cfg, "plant"), 0.0, 0.0, 0.0, o0)
    lib.twip_control_model_terms(ffi.addressof(cfg, "plant"), h, 0.0, 0.0, o1)
    a2 = (o1.f2_mps2 - o0.f2_mps2) / h
    a3 = (o1.f3_radps2 - o0.f3_radps2) / h
    ac = np.array([[0.0, a2, 0.0, o0.g2_mps2_per_nm], [0.0, 0.0, 1.0, 0.0],
                   [0.0, a3, 0.0, o0.g3_radps2_per_nm], [0.0, 0.0, 0.0, 0.0]])
    m = _expm(ac * dt)
    ad, bd = m[:3, :3], m[:3, 3:]
    # tau_v = Kp (theta - theta_ref) + Ki int e_theta + Kd theta', theta_ref = -VKP v + VKI int e_v
    t = np.array([kp * vkp, kp, kd, ki, -kp * vki])
    a = np.zeros((5, 5))
    a[:3, :3] = ad
    a[:3, :] += bd @ t[None, :]
    a[3] = [vkp * dt, dt, 0.0, 1.0, -vki * dt]
    a[4] = [-dt, 0.0, 0.0, 0.0, 1.0]
    return a, dt


def slowest_decay(kp, ki, kd, vkp, vki):
    """ln(spectral radius)/dt of the linearised cascade: < 0 is stable (1/s)."""
    a, dt = linear_cascade(kp, ki, kd, vkp, vki)
    return float(np.log(np.max(np.abs(np.linalg.eigvals(a)))) / dt)


def speed_pi_by_model(kp, ki, kd):
    best = None
    for vkp in np.r_[0.0, np.logspace(-4, 0.5, 46)]:
        for vki in np.r_[0.0, np.logspace(-4, 1.5, 56)]:
            r = slowest_decay(kp, ki, kd, vkp, vki)
            if best is None or r < best[0]:
                best = (r, float(vkp), float(vki))
    return best


def bisect_ku(lo: float, hi: float, iters: int = 14, verbose: bool = True):
    """Upper stability limit in Kp between a decaying lo and a growing hi."""
    r_lo, _ = growth(*experiment(lo))
    r_hi, p_hi = growth(*experiment(hi))
    if not (r_lo < 0.0 < r_hi):
        raise RuntimeError(f"bracket does not straddle the limit: rate({lo}) = {r_lo}, "
                           f"rate({hi}) = {r_hi}")
    tu = p_hi
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        r, p = growth(*experiment(mid))
        if verbose:
            print(f"  Kp = {mid:8.4f} N m/rad: growth {r:+8.3f} 1/s, period {p * 1e3:6.1f} ms")
        if r > 0.0:
            hi, tu = mid, (p if math.isfinite(p) else tu)
        else:
            lo = mid
    return 0.5 * (lo + hi), tu


def main(kd0: float = KD0, quiet: bool = False):
    global KD0
    KD0 = kd0
    k_acc, g1, a3, g3 = model_gains()
    print(f"model: a = {a3:.1f} 1/s^2, |g3| = {g3:.1f}, static limit Kp > a/|g3| = {a3 / g3:.3f} N m/rad")
    print(f"model: K_acc = {k_acc:.3f} m/s^2 per rad, g1 = {g1:.1f} rad/s^2 per N m")
    print("1a. pure P (Kd = 0), scan:")
    for kp in np.arange(0.6, 4.01, 0.2):
        r, p = growth(*experiment(float(kp), kd=0.0))
        print(f"  Kp = {kp:5.2f}: growth {r:+8.3f} 1/s, period {p * 1e3:6.1f} ms")
    print("  (decaying, then falling: no sustained oscillation, no Ku from pure P)")
    print(f"1b. scan, tilt loop P with the fixed damping Kd = KD0 = {KD0} N m s/rad:")
    lo = hi = None
    for kp in np.arange(0.6, 20.0, 0.2):
        r, p = growth(*experiment(float(kp)))
        print(f"  Kp = {kp:5.2f}: growth {r:+8.3f} 1/s, period {p * 1e3:6.1f} ms")
        if r < 0.0:
            lo = float(kp)
        elif lo is not None:
            hi = float(kp)
            break
    if lo is None or hi is None:
        raise RuntimeError("no stable range of Kp found: add damping (--kd0)")
    print(f"2. bisection on the upper stability limit in [{lo:.2f}, {hi:.2f}]:")
    ku, tu = bisect_ku(lo, hi, verbose=not quiet)
    kp = 0.6 * ku
    ti, td = tu / 2.0, tu / 8.0
    ki, kd = kp / ti, kp * td
    wu = 2.0 * math.pi / tu
    a, dt = linear_cascade(kp, ki, kd, 0.0, 0.0)
    poles = np.log(np.linalg.eigvals(a).astype(complex)) / dt
    print("linearised tilt loop with the ZN PID (speed loop open), poles 1/s:",
          ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in sorted(poles, key=lambda z: z.real)
                    if abs(p) > 1e-6))
    wv = wu / 20.0
    vkp0, vki0 = 2.0 * wv / k_acc, wv * wv / k_acc
    print(f"bandwidth rule (rejected): VKP = {vkp0:.4f}, VKI = {vki0:.4f}, slowest mode "
          f"{slowest_decay(kp, ki, kd, vkp0, vki0):+.2f} 1/s (unstable)")
    rate, vkp, vki = speed_pi_by_model(kp, ki, kd)
    print(f"model rule: slowest mode {rate:+.3f} 1/s")
    wc = wu / 4.0
    wkp = wc / g1
    wki = wkp * wc / 5.0
    tau_max = lib.twip_control_cfg_default.tau_wheel_max_nm
    i_max = 0.25 * 2.0 * tau_max
    print(f"Ku = {ku:.4f} N m/rad, Tu = {tu * 1e3:.2f} ms (w_u = {wu:.2f} rad/s)")
    print(f"ZN PID: Kp = {kp:.4f} N m/rad, Ti = {ti * 1e3:.2f} ms, Td = {td * 1e3:.2f} ms")
    print(f"        Ki = {ki:.4f} N m/(rad s), Kd = {kd:.5f} N m s/rad")
    print(f"speed PI: VKP = {vkp:.4f} rad/(m/s), VKI = {vki:.4f} rad/m")
    print(f"yaw PID (w_c = {wc:.3f} rad/s): WKP = {wkp:.6f} N m s/rad, WKI = {wki:.6f} N m/rad, WKD = 0")
    print(f"I_MAX = {i_max:.3f} N m")
    print("as parameters:")
    for name, v in (("CTRL_P_KP", kp), ("CTRL_P_KI", ki), ("CTRL_P_KD", kd), ("CTRL_P_VKP", vkp),
                    ("CTRL_P_VKI", vki), ("CTRL_P_WKP", wkp), ("CTRL_P_WKI", wki),
                    ("CTRL_P_WKD", 0.0), ("CTRL_P_I_MAX", i_max)):
        print(f"  {name} = {v:.6g}")
    return dict(ku=ku, tu=tu, kp=kp, ki=ki, kd=kd, vkp=vkp, vki=vki, wkp=wkp, wki=wki, i_max=i_max)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kd0", type=float, default=KD0, help="fixed damping of the experiment")
    main(ap.parse_args().kd0)
