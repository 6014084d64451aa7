"""Wheel odometry (firmware/src/odometry.c)."""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg, snapshot

CPR = 1560
Q = 2 * math.pi / CPR
R = 0.04
D = 0.17
DT = 0.005


def make_odo(**kw):
    return make_module("odometry", **kw)


def counter(phi_rel, offset=0, sign=1):
    """16-bit hardware counter of a wheel at relative angle phi_rel."""
    return (int(math.floor(sign * phi_rel / Q)) + offset) & 0xFFFF


def step(ctx, cl, cr, theta=0.0, theta_rate=0.0):
    assert lib.twip_odometry_update(ctx, cl, cr, theta, theta_rate) == lib.TWIP_OK


def drive(ctx, phi_l, phi_r, n, theta=lambda t: 0.0, theta_rate=lambda t: 0.0,
          off=(0, 0), sign=(1, 1), t0=0.0):
    """Run n ticks; phi_l/phi_r/theta are functions of time (absolute angles)."""
    vs, ws = [], []
    for k in range(n):
        t = t0 + k * DT
        th = theta(t)
        step(ctx, counter(phi_l(t) - th, off[0], sign[0]), counter(phi_r(t) - th, off[1], sign[1]),
             th, theta_rate(t))
        vs.append(ctx.v_mps)
        ws.append(ctx.w_radps)
    return np.array(vs), np.array(ws)


def pose(ctx):
    x, y, d = ffi.new("float *"), ffi.new("float *"), ffi.new("float *")
    assert lib.twip_odometry_get_pose(ctx, x, y, d) == lib.TWIP_OK
    return x[0], y[0], d[0]


def counts(ctx):
    l, r = ffi.new("int32_t *"), ffi.new("int32_t *")
    assert lib.twip_odometry_get_counts(ctx, l, r) == lib.TWIP_OK
    return l[0], r[0]


def test_defaults():
    d = lib.twip_odometry_cfg_default
    assert d.counts_per_rev == 1560 and d.wheel_radius_m == pytest.approx(R)
    assert d.half_track_m == pytest.approx(D) and d.dt_s == pytest.approx(DT)
    assert d.sign_left == 1 and d.sign_right == 1


def test_first_call_only_latches():
    ctx = make_odo()
    step(ctx, 12345, 54321, 0.1, 0.5)
    assert counts(ctx) == (0, 0)
    assert pose(ctx) == (0.0, 0.0, 0.0)
    assert ctx.v_mps == 0.0 and ctx.latched


def test_counter_wrap_both_directions():
    ctx = make_odo()
    step(ctx, 65530, 4)
    step(ctx, 4, 65530)
    assert counts(ctx) == (10, -10)
    step(ctx, 65534, 2)  # -6 / +8
    assert counts(ctx) == (4, -2)
    step(ctx, 0, 0)      # +2 / -2
    assert counts(ctx) == (6, -4)


@pytest.mark.parametrize("rate", [30.0, -30.0])
def test_long_run_many_wraps(rate):
    ctx = make_odo()
    n = 12000  # 60 s
    off = (40000, 123)
    drive(ctx, lambda t: rate * t, lambda t: rate * t, n + 1, off=off)
    t_end = n * DT
    expect = math.floor(rate * t_end / Q)  # floor(0) == 0 at the latch
    assert abs(expect) > 5 * 65536  # more than five wraps
    assert counts(ctx) == (expect, expect)
    x, y, d = pose(ctx)
    assert x == pytest.approx(R * expect * Q, abs=1e-3)  # float32 over 72 m: < 1 mm
    assert abs(y) < 1e-4 and d == 0.0
    assert ctx.v_mps == pytest.approx(R * rate, abs=0.01)
    left, right = ffi.new("float *"), ffi.new("float *")
    lib.twip_odometry_get_wheel_angles(ctx, left, right)
    assert left[0] == pytest.approx(expect * Q, rel=1e-6)


def test_straight_line():
    ctx = make_odo()
    w = 12.5  # rad/s -> 0.5 m/s
    v, om = drive(ctx, lambda t: w * t, lambda t: w * t, 801)
    x, y, d = pose(ctx)
    assert x == pytest.approx(R * w * 4.0, abs=R * Q + 1e-5)  # 2.0 m, within a count
    assert y == 0.0 and d == 0.0
    tail = v[-200:]
    assert abs(np.mean(tail) - 0.5) < 5e-4
    assert np.max(np.abs(tail - 0.5)) < 0.005
    assert np.max(np.abs(om)) < 1e-6


def test_spin_in_place():
    ctx = make_odo()
    w = 5.0
    v, om = drive(ctx, lambda t: -w * t, lambda t: w * t, 401)
    x, y, d = pose(ctx)
    omega = R * 2 * w / (2 * D)  # 1.176 rad/s
    # floor(-a) = -floor(a) - 1 off the grid: the wheels differ by up to one count
    assert abs(x) <= R * Q / 2 and abs(y) <= R * Q / 2
    exact = (math.floor(w * 2.0 / Q) - math.floor(-w * 2.0 / Q)) * Q * R / (2 * D)
    assert d == pytest.approx(exact, abs=1e-5)
    assert d == pytest.approx(omega * 2.0, abs=R * Q / D)
    # only the one-count asymmetry of the start shows in v
    assert np.max(np.abs(v)) < 0.003 and abs(np.mean(v[-100:])) < 1e-4
    assert abs(np.mean(om[-100:]) - omega) < 1e-3


def test_arc():
    ctx = make_odo()
    wl, wr = 10.0, 15.0
    v, om = drive(ctx, lambda t: wl * t, lambda t: wr * t, 1001)
    vv = R * (wl + wr) / 2          # 0.5 m/s
    ww = R * (wr - wl) / (2 * D)    # 0.588 rad/s
    rad = vv / ww                   # 0.85 m
    T = 5.0
    x, y, d = pose(ctx)
    assert d == pytest.approx(math.remainder(ww * T, 2 * math.pi), abs=2e-3)
    assert x == pytest.approx(rad * math.sin(ww * T), abs=1.5e-3)
    assert y == pytest.approx(rad * (1 - math.cos(ww * T)), abs=1.5e-3)
    assert np.mean(v[-200:]) == pytest.approx(vv, abs=5e-4)
    assert np.mean(om[-200:]) == pytest.approx(ww, abs=2e-3)


def test_set_pose_and_heading_frame():
    ctx = make_odo()
    assert lib.twip_odometry_set_pose(ctx, 1.0, 2.0, math.pi / 2) == lib.TWIP_OK
    drive(ctx, lambda t: 10 * t, lambda t: 10 * t, 201)
    x, y, d = pose(ctx)
    dist = math.floor(10 * 1.0 / Q) * Q * R
    assert x == pytest.approx(1.0, abs=1e-5)
    assert y == pytest.approx(2.0 + dist, abs=1e-5)
    assert d == pytest.approx(math.pi / 2, abs=1e-6)
    assert lib.twip_odometry_set_pose(ctx, 0.0, 0.0, 3 * math.pi) == lib.TWIP_OK
    assert pose(ctx)[2] == pytest.approx(math.pi, abs=1e-5)
    before = snapshot(ctx)
    assert lib.twip_odometry_set_pose(ctx, math.nan, 0.0, 0.0) == lib.TWIP_ERR_NAN
    assert lib.twip_odometry_set_pose(ctx, 0.0, 0.0, math.inf) == lib.TWIP_ERR_NAN
    assert lib.twip_odometry_set_pose(ctx, 2e5, 0.0, 0.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_odometry_set_pose(ffi.NULL, 0.0, 0.0, 0.0) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before


@pytest.mark.parametrize("amp,f", [(0.2, 1.0), (0.05, 3.0)])
def test_pitch_correction_wheels_fixed(amp, f):
    """Body pitches while the wheels stand still on the ground: the counters
    move (phi_rel = -theta) but the vehicle does not."""

    def th(t):
        return amp * math.sin(2 * math.pi * f * t)

    def thd(t):
        return amp * 2 * math.pi * f * math.cos(2 * math.pi * f * t)

    ctx = make_odo()
    v, om = drive(ctx, lambda t: 0.0, lambda t: 0.0, 600, theta=th, theta_rate=thd)
    # the counters really moved
    assert abs(math.floor(-th(0.25 / f) / Q)) >= 12
    # v stays at quantisation level (< 3 mm/s). Uncorrected it would be
    # r*theta_dot (>= 31 mm/s peak); adding theta_rate after a lagging
    # relative-rate loop would leave r*lag*theta_ddot (7 and 16 mm/s here).
    assert np.max(np.abs(v[100:])) < 0.003
    assert R * amp * 2 * math.pi * f > 0.03
    assert R * amp * (2 * math.pi * f) ** 2 * 0.0232 > 0.007
    x, y, d = pose(ctx)
    assert abs(x) < R * Q and y == 0.0 and d == 0.0
    left, right = ffi.new("float *"), ffi.new("float *")
    lib.twip_odometry_get_wheel_angles(ctx, left, right)
    assert abs(left[0]) <= Q and abs(right[0]) <= Q
    # the same motion without the tilt given: the relative motion looks like driving
    ctx2 = make_odo()
    v2, _ = drive(ctx2, lambda t: -th(t), lambda t: -th(t), 600)
    assert np.max(np.abs(v2[100:])) > 0.9 * R * amp * 2 * math.pi * f


def test_pitch_while_driving():
    w = 12.5
    ctx = make_odo()

    def th(t):
        return 0.1 * math.sin(2 * math.pi * 0.5 * t)

    def thd(t):
        return 0.1 * math.pi * math.cos(2 * math.pi * 0.5 * t)

    v, _ = drive(ctx, lambda t: w * t, lambda t: w * t, 801, theta=th, theta_rate=thd)
    assert np.max(np.abs(v[200:] - R * w)) < 0.006
    x, _, _ = pose(ctx)
    assert x == pytest.approx(R * w * 4.0, abs=2 * R * Q)


def test_reversed_wiring_signs():
    a = make_odo()
    b = make_odo(sign_left=-1, sign_right=-1)
    va, _ = drive(a, lambda t: 8 * t, lambda t: 4 * t, 300)
    vb, _ = drive(b, lambda t: 8 * t, lambda t: 4 * t, 300, sign=(-1, -1))
    # floor(-x) = -floor(x) - 1 off the grid: the counts differ by at most one
    la, ra = counts(a)
    lb, rb = counts(b)
    assert abs(la - lb) <= 1 and abs(ra - rb) <= 1 and la > 0 and ra > 0
    assert np.max(np.abs(va[50:] - vb[50:])) < 0.01
    assert pose(b)[2] < 0  # right wheel slower: turning right


def reference_loop(alpha, beta, z_counts, theta_rate, dt):
    """Alpha-beta tracking loop exactly as documented in odometry.h (counts)."""
    phi, rate = z_counts[0], 0.0
    out = []
    for k in range(1, len(z_counts)):
        z = z_counts[k]
        tr = 0.5 * (theta_rate[k] + theta_rate[k - 1]) / Q
        pred = phi + (rate - tr) * dt
        res = z - pred
        phi = pred + alpha * res
        rate += beta / dt * res
        out.append(rate)
    return np.array(out)


def loop_gains(fn, zeta, dt):
    wnt = 2 * math.pi * fn * dt
    a = zeta * wnt
    if zeta < 1:
        c = math.exp(-a) * math.cos(wnt * math.sqrt(1 - zeta * zeta))
    else:
        c = math.exp(-a) * math.cosh(wnt * math.sqrt(zeta * zeta - 1))
    alpha = 1 - math.exp(-2 * a)
    return alpha, 2 - alpha - 2 * c


@pytest.mark.parametrize("fn,zeta", [(10.0, 0.8), (5.0, 1.5), (20.0, 0.5)])
def test_velocity_loop_matches_documented_design(fn, zeta):
    ctx = make_odo(vel_bandwidth_hz=fn, vel_damping=zeta)
    alpha, beta = loop_gains(fn, zeta, DT)
    assert ctx.loop_alpha == pytest.approx(alpha, rel=1e-5)
    assert ctx.loop_beta == pytest.approx(beta, rel=1e-4)
    # poles of z^2 - (2 - a - b) z + (1 - a) are exp(s T)
    poles = np.roots([1, -(2 - alpha - beta), 1 - alpha])
    s = np.log(poles.astype(complex)) / DT
    wn = 2 * math.pi * fn
    assert np.allclose(sorted(abs(s)), [wn, wn], rtol=1e-6) if zeta < 1 else True
    assert np.allclose(np.real(s).sum(), -2 * zeta * wn, rtol=1e-6)
    rng = np.random.default_rng(3)
    phi = np.cumsum(rng.uniform(-0.2, 0.6, 400))  # arbitrary motion, rad
    z = np.floor(phi / Q)
    trate = rng.uniform(-3.0, 3.0, 400)  # arbitrary gyro tilt rates
    ctx = make_odo(vel_bandwidth_hz=fn, vel_damping=zeta, max_wheel_speed_radps=200.0)
    rates = []
    for zz, tr in zip(z, trate):
        c = int(zz) & 0xFFFF
        step(ctx, c, c, 0.0, float(tr))
        rates.append(ctx.wheel_rate_cps[0])
    ref = reference_loop(alpha, beta, z, trate, DT)
    assert np.allclose(rates[1:], ref, atol=0.05 + 1e-4 * np.max(np.abs(ref)))


def test_constant_acceleration_lag():
    """Type-2 loop: at constant acceleration A the rate lags by A*T*(alpha/beta - 1/2)
    (alpha-beta steady state), i.e. ~2 zeta/wn - T/2 = 23 ms for the defaults."""
    ctx = make_odo()
    alpha, beta = ctx.loop_alpha, ctx.loop_beta
    lag_s = DT * (alpha / beta - 0.5)
    assert lag_s == pytest.approx(2 * 0.8 / (2 * math.pi * 10) - DT / 2, rel=0.02)
    assert lag_s == pytest.approx(0.0232, abs=5e-4)  # the value documented in odometry.h
    acc = 20.0  # wheel rad/s^2
    v, _ = drive(ctx, lambda t: 0.5 * acc * t * t + 0.01, lambda t: 0.5 * acc * t * t + 0.01, 401)
    t = np.arange(401) * DT
    lag_meas = np.mean((R * acc * t - v)[200:]) / (R * acc)
    assert lag_meas == pytest.approx(lag_s, rel=0.02)
    assert lib.twip_odometry_dv_mps2(ctx) == ctx.dv_mps2


def test_forward_acceleration_estimate():
    acc = 20.0
    ctx = make_odo()
    dv = []
    for k in range(600):
        t = k * DT
        c = counter(0.5 * acc * t * t + 0.002)
        step(ctx, c, c)
        dv.append(lib.twip_odometry_dv_mps2(ctx))
    tail = np.array(dv[300:])
    assert np.mean(tail) == pytest.approx(R * acc, rel=0.01)
    assert np.sqrt(np.mean((tail - R * acc) ** 2)) < 0.03  # ~0.017 m/s^2 measured
    # at constant speed it is ~0
    ctx = make_odo()
    dv = []
    for k in range(600):
        c = counter(17.3 * k * DT + 0.001)
        step(ctx, c, c)
        dv.append(ctx.dv_mps2)
    assert abs(np.mean(dv[300:])) < 0.005 and np.max(np.abs(dv[300:])) < 0.08


def test_quantisation_noise_vs_raw_differencing():
    rng = np.random.default_rng(11)
    errs, raw, dvs = [], [], []
    for _ in range(25):
        vv = rng.uniform(0.2, 1.0)
        w = vv / R
        ph0 = rng.uniform(0, Q)
        ctx = make_odo()
        v, _ = drive(ctx, lambda t: w * t + ph0, lambda t: w * t + ph0, 600)
        errs.append(v[200:] - vv)
        c = np.floor((w * np.arange(600) * DT + ph0) / Q)
        raw.append(np.diff(c)[200:] * Q / DT * R - vv)
        dvs.append(ctx.dv_mps2)
    rms = float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))
    rms_raw = float(np.sqrt(np.mean(np.concatenate(raw) ** 2)))
    # one count per tick is 32 mm/s; raw differencing is ~q/sqrt(6) = 13 mm/s RMS
    assert Q / DT * R == pytest.approx(0.0323, abs=1e-4)
    assert rms_raw > 0.008
    assert rms < 0.0015  # the documented ~1.1 mm/s
    assert rms < rms_raw / 8
    assert np.max(np.abs(dvs)) < 0.3


def test_speed_step_settles():
    ctx = make_odo()
    w = 20.0
    v, _ = drive(ctx, lambda t: max(0.0, t - 0.1) * w, lambda t: max(0.0, t - 0.1) * w, 200)
    target = R * w
    late = np.nonzero(np.abs(v - target) > 0.02 * target)[0]
    settle = (late.max() + 1) * DT - 0.1
    assert settle < 0.1


def test_single_spike_glitch():
    ctx = make_odo()
    c = 5  # counts per tick (6.3 rad/s)
    true = [k * c for k in range(200)]
    v_before = None
    for k, n in enumerate(true):
        left = n & 0xFFFF
        if k == 100:
            left = (n + 20000) & 0xFFFF  # bad read
            v_before = ctx.v_mps
        step(ctx, left, n & 0xFFFF)
        if k == 100:
            assert ctx.glitch_count == 1
            assert ctx.v_mps == pytest.approx(v_before, abs=1e-3)  # held
            assert counts(ctx)[0] == true[99]  # not corrupted
    assert counts(ctx) == (true[-1], true[-1])  # spike cost nothing
    assert lib.twip_odometry_glitch_count(ctx) == 1
    x, y, d = pose(ctx)
    assert x == pytest.approx(R * true[-1] * Q, abs=1e-5) and abs(d) < 1e-6


def test_negative_spike_across_wrap():
    ctx = make_odo()
    base = 65500
    for k in range(100):
        n = (base + 3 * k) & 0xFFFF
        r = n if k != 50 else (n - 30000) & 0xFFFF
        step(ctx, n, r)
    assert counts(ctx) == (297, 297) and ctx.glitch_count == 1


def test_persistent_jump_relatches():
    ctx = make_odo()
    c = 5
    jump_at, jump = 100, 12000
    for k in range(300):
        n = k * c + (jump if k >= jump_at else 0)
        step(ctx, n & 0xFFFF, (k * c) & 0xFFFF)
    n_relatch = lib.TWIP_ODOMETRY_GLITCH_RELATCH
    assert ctx.glitch_count == n_relatch
    # the motion of the glitch ticks is lost, the jump is not added
    assert counts(ctx)[0] == 299 * c - n_relatch * c
    assert counts(ctx)[1] == 299 * c
    assert ctx.v_mps == pytest.approx(R * c * Q / DT, abs=0.003)


def test_nan_and_range_refused():
    ctx = make_odo()
    step(ctx, 0, 0)
    step(ctx, 5, 5, 0.01, 0.1)
    before = snapshot(ctx)
    assert lib.twip_odometry_update(ctx, 10, 10, math.nan, 0.0) == lib.TWIP_ERR_NAN
    assert lib.twip_odometry_update(ctx, 10, 10, 0.0, math.inf) == lib.TWIP_ERR_NAN
    assert lib.twip_odometry_update(ctx, 10, 10, 7.0, 0.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_odometry_update(ctx, 10, 10, 0.0, 500.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_odometry_update(ffi.NULL, 10, 10, 0.0, 0.0) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before
    fresh = ffi.new("twip_odometry_t *")
    assert lib.twip_odometry_update(fresh, 0, 0, 0.0, 0.0) == lib.TWIP_ERR_STATE
    p = ffi.new("float *")
    assert lib.twip_odometry_get_pose(ctx, p, p, ffi.NULL) == lib.TWIP_ERR_NULL
    assert lib.twip_odometry_get_counts(ffi.NULL, ffi.new("int32_t *"), ffi.new("int32_t *")) == lib.TWIP_ERR_NULL


@pytest.mark.parametrize("field,value,expect", [
    ("counts_per_rev", 0, "TWIP_ERR_RANGE"), ("counts_per_rev", 65536, "TWIP_ERR_RANGE"),
    ("wheel_radius_m", 0.0, "TWIP_ERR_RANGE"), ("wheel_radius_m", math.nan, "TWIP_ERR_NAN"),
    ("half_track_m", -0.17, "TWIP_ERR_RANGE"), ("dt_s", 0.0, "TWIP_ERR_RANGE"),
    ("sign_left", 0, "TWIP_ERR_INVALID"), ("sign_right", 2, "TWIP_ERR_INVALID"),
    ("max_wheel_speed_radps", 0.0, "TWIP_ERR_RANGE"),
    ("max_wheel_speed_radps", 1e5, "TWIP_ERR_RANGE"),  # allowance would leave int16
    ("vel_bandwidth_hz", 50.0, "TWIP_ERR_RANGE"), ("vel_damping", 0.1, "TWIP_ERR_RANGE"),
    ("accel_tau_s", -1.0, "TWIP_ERR_RANGE"), ("accel_tau_s", math.inf, "TWIP_ERR_NAN"),
])
def test_bad_config_refused(field, value, expect):
    ctx = make_odo(counts_per_rev=1000)
    step(ctx, 1, 2)
    before = snapshot(ctx)
    cfg = module_cfg("odometry", **{field: value})
    assert lib.twip_odometry_init(ctx, cfg) == getattr(lib, expect)
    assert snapshot(ctx) == before
