"""Complementary tilt filter (firmware/src/attitude.c)."""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg, snapshot

G = 9.80665
DT = 0.005
TAU = 0.4


def make_att(**kw):
    return make_module("attitude", **kw)


def sample(accel, gyro=(0.0, 0.0, 0.0)):
    s = ffi.new("twip_imu_sample_t *")
    s.accel_mps2 = list(accel)
    s.gyro_radps = list(gyro)
    s.temp_degc = 25.0
    return s


def static_accel(theta, a_fwd=0.0, g=G):
    """Specific force in body axes of a body tilted by theta whose axle
    accelerates forward at a_fwd (IMU on the axle)."""
    return (a_fwd * math.cos(theta) - g * math.sin(theta), 0.0,
            a_fwd * math.sin(theta) + g * math.cos(theta))


def update(ctx, accel, gyro=(0.0, 0.0, 0.0), a_fwd=0.0):
    st = lib.twip_attitude_update(ctx, sample(accel, gyro), a_fwd)
    assert st == lib.TWIP_OK
    return ctx.theta_rad


def test_defaults():
    d = lib.twip_attitude_cfg_default
    assert d.dt_s == pytest.approx(DT) and d.tau_s == pytest.approx(TAU)
    assert d.accel_gate == pytest.approx(0.15) and d.mount_height_m == pytest.approx(0.1)
    ctx = make_att()
    assert ctx.k == pytest.approx(TAU / (TAU + DT), rel=1e-6)


def test_first_update_initialises_from_accel():
    ctx = make_att(mount_height_m=0.0)
    th = update(ctx, static_accel(0.3))
    assert th == pytest.approx(0.3, abs=1e-6)
    assert ctx.initialised and ctx.n_updates == 1
    # with a known forward acceleration the init removes it too
    ctx = make_att(mount_height_m=0.0)
    th = update(ctx, static_accel(0.1, a_fwd=2.0), a_fwd=2.0)
    assert th == pytest.approx(0.1, abs=1e-4)


@pytest.mark.parametrize("theta", [-0.6, -0.05, 0.0, 0.2, 1.0])
def test_static_tilt_converges(theta):
    ctx = make_att()
    update(ctx, static_accel(0.0))  # starts level
    for _ in range(1200):  # 6 s = 15 tau
        th = update(ctx, static_accel(theta))
    assert abs(th - theta) < 1e-4
    assert ctx.n_gated == 0


def test_step_response_time_constant():
    ctx = make_att()
    update(ctx, static_accel(0.0))
    step = 0.1
    k = TAU / (TAU + DT)
    n_tau = round(TAU / DT)
    out = [update(ctx, static_accel(step)) for _ in range(3 * n_tau)]
    # exact discrete response 1 - K^n
    for n in (1, 10, n_tau, 2 * n_tau, 3 * n_tau):
        assert out[n - 1] == pytest.approx(step * (1 - k ** n), rel=2e-4)
    # 63 % after tau, 86 % after 2 tau, 95 % after 3 tau
    assert out[n_tau - 1] / step == pytest.approx(1 - math.exp(-1), abs=0.005)
    assert out[2 * n_tau - 1] / step == pytest.approx(1 - math.exp(-2), abs=0.005)
    assert out[3 * n_tau - 1] / step == pytest.approx(1 - math.exp(-3), abs=0.005)


def test_gyro_integration_while_accel_gated():
    ctx = make_att()
    update(ctx, static_accel(0.0))
    # accelerometer at 2 g magnitude -> gated; gyro y = 0.5 rad/s for 1 s
    for _ in range(200):
        th = update(ctx, (0.0, 0.0, 2 * G), gyro=(0.0, 0.5, 0.0))
    # trapezoid rule: the first interval averages the init sample's 0 rad/s with 0.5
    assert th == pytest.approx(0.5 * DT * (199 + 0.5), abs=1e-5)
    assert ctx.n_gated == 200 and lib.twip_attitude_n_gated(ctx) == 200
    assert not ctx.accel_used
    assert ctx.theta_rate_radps == pytest.approx(0.5)


def test_gate_threshold():
    ctx = make_att(accel_gate=0.15)
    update(ctx, static_accel(0.0))
    # |f|/g - 1 = +0.10 and -0.10: used (the tilt is still pulled towards 0.2)
    for scale in (1.10, 0.90):
        a = [scale * c for c in static_accel(0.2)]
        before = ctx.theta_rad
        update(ctx, a)
        assert ctx.accel_used and ctx.theta_rad > before
    assert ctx.n_gated == 0
    # +0.20 and -0.20: gated, tilt unchanged with zero gyro
    for scale in (1.20, 0.80):
        a = [scale * c for c in static_accel(0.2)]
        before = ctx.theta_rad
        update(ctx, a)
        assert not ctx.accel_used and ctx.theta_rad == before
    assert ctx.n_gated == 2
    # a tighter gate rejects the 10 % case
    ctx = make_att(accel_gate=0.05)
    update(ctx, static_accel(0.0))
    update(ctx, [1.10 * c for c in static_accel(0.2)])
    assert ctx.n_gated == 1


@pytest.mark.parametrize("a", [1.0, -1.5])
def test_forward_acceleration_compensation(a):
    theta = 0.05
    acc = static_accel(theta, a_fwd=a)
    # with the odometry's forward acceleration the tilt is right
    ctx = make_att()
    for _ in range(1200):
        th = update(ctx, acc, a_fwd=a)
    assert abs(th - theta) < 1e-4
    # without it the tilt shifts by atan(a/g)
    ctx = make_att()
    update(ctx, static_accel(theta))
    for _ in range(1200):
        th = update(ctx, acc, a_fwd=0.0)
    assert th - theta == pytest.approx(-math.atan(a / G), abs=1e-4)
    assert abs(th - theta) > 0.09


def test_mount_height_compensation():
    """IMU at h above the axle of a pitching body (axle fixed): the
    accelerometer sees h*theta_ddot on x and -h*theta_dot^2 on z."""
    h = 0.1
    amp, f = 0.1, 2.0
    om = 2 * math.pi * f

    def run(cfg_h):
        ctx = make_att(mount_height_m=cfg_h)
        errs = []
        for n in range(800):
            t = n * DT
            th = amp * math.sin(om * t)
            thd = amp * om * math.cos(om * t)
            thdd = -amp * om * om * math.sin(om * t)
            acc = (-G * math.sin(th) + h * thdd, 0.0, G * math.cos(th) - h * thd * thd)
            est = update(ctx, acc, gyro=(0.0, thd, 0.0))
            if n > 200:
                errs.append(est - th)
        return max(abs(e) for e in errs)

    with_comp = run(h)
    without = run(0.0)
    k = TAU / (TAU + DT)
    # accel-path error -> tilt error gain of the filter at this frequency
    gain = (1 - k) / abs(1 - k * complex(math.cos(om * DT), -math.sin(om * DT)))
    # uncompensated: the tangential term h*theta_ddot (1.6 m/s^2 peak) leaks in
    expect_without = gain * h * amp * om ** 2 / G
    # compensated: only the dt/2 lag of the differenced gyro remains,
    # h * theta_dddot * dt/2
    expect_with = gain * h * amp * om ** 3 * DT / 2 / G
    assert without == pytest.approx(expect_without, rel=0.1)
    assert with_comp == pytest.approx(expect_with, rel=0.15)
    assert without > 25 * with_comp


def test_yaw_rate_formula():
    ctx = make_att()
    theta = 0.3
    gx, gy, gz = 0.1, 0.0, 0.5
    update(ctx, static_accel(theta), gyro=(gx, gy, gz))
    assert ctx.yaw_rate_radps == pytest.approx(gz * math.cos(theta) - gx * math.sin(theta), rel=1e-5)
    # a body tilted by theta yawing at w about the vertical has body rates
    # (-w sin theta, 0, w cos theta): the formula returns w
    for theta, w in [(0.3, 1.2), (-0.4, -0.7), (0.0, 2.0)]:
        ctx = make_att()
        body = (-w * math.sin(theta), 0.0, w * math.cos(theta))
        update(ctx, static_accel(theta), gyro=body)
        assert lib.twip_attitude_yaw_rate_radps(ctx) == pytest.approx(w, rel=1e-5)


def test_gyro_bias_hook():
    bias = [0.01, 0.02, -0.03]
    # uncorrected: a gyro-y bias b leaves a steady tilt offset of b*K*dt/(1-K) = b*tau
    ctx = make_att()
    update(ctx, static_accel(0.0), gyro=bias)
    for _ in range(2000):
        th = update(ctx, static_accel(0.0), gyro=bias)
    assert th == pytest.approx(bias[1] * TAU, rel=1e-3)
    # corrected
    ctx = make_att()
    b = ffi.new("float[3]", bias)
    assert lib.twip_attitude_set_gyro_bias(ctx, b) == lib.TWIP_OK
    for _ in range(2000):
        th = update(ctx, static_accel(0.0), gyro=bias)
    assert abs(th) < 1e-6
    assert ctx.theta_rate_radps == pytest.approx(0.0, abs=1e-7)
    assert ctx.yaw_rate_radps == pytest.approx(0.0, abs=1e-7)
    # rates are bias-corrected
    truth = (0.0, 0.3, 0.4)
    update(ctx, static_accel(0.0), gyro=[t + bb for t, bb in zip(truth, bias)])
    assert lib.twip_attitude_theta_rate_radps(ctx) == pytest.approx(0.3, rel=1e-5)
    # refused biases leave the state alone
    before = snapshot(ctx)
    assert lib.twip_attitude_set_gyro_bias(ctx, ffi.new("float[3]", [0.0, math.nan, 0.0])) == lib.TWIP_ERR_NAN
    assert lib.twip_attitude_set_gyro_bias(ctx, ffi.new("float[3]", [0.0, 0.0, 1.5])) == lib.TWIP_ERR_RANGE
    assert lib.twip_attitude_set_gyro_bias(ctx, ffi.NULL) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before


def test_static_noise_matches_theory():
    """Accel noise sigma_a per axis, gyro noise sigma_g: the filter's tilt RMS
    error is sigma_a/g * sqrt((1-K)/(1+K)) plus a small gyro term."""
    rng = np.random.default_rng(7)
    sa = 0.003 * G  # 3 mg
    sg = 0.04 * math.pi / 180
    k = TAU / (TAU + DT)
    theta = 0.1
    ctx = make_att(mount_height_m=0.0)
    base = static_accel(theta)
    errs = []
    n = 12000
    na = rng.normal(0, sa, (n, 3))
    ng = rng.normal(0, sg, (n, 3))
    for i in range(n):
        acc = [base[j] + na[i, j] for j in range(3)]
        th = update(ctx, acc, gyro=list(ng[i]))
        if i > 400:
            errs.append(th - theta)
    rms = float(np.sqrt(np.mean(np.square(errs))))
    var_acc = (sa / G) ** 2 * (1 - k) / (1 + k)
    var_gyro = (sg * DT) ** 2 * k * k / (1 - k * k)
    expect = math.sqrt(var_acc + var_gyro)
    assert rms == pytest.approx(expect, rel=0.2)
    assert rms < 0.05 * math.pi / 180  # well under 0.05 deg


def test_reset_reinitialises():
    ctx = make_att()
    b = ffi.new("float[3]", [0.0, 0.01, 0.0])
    lib.twip_attitude_set_gyro_bias(ctx, b)
    for _ in range(10):
        update(ctx, (0.0, 0.0, 3 * G))  # gated
    assert ctx.n_gated == 9
    assert lib.twip_attitude_reset(ctx) == lib.TWIP_OK
    assert not ctx.initialised and ctx.n_gated == 0 and ctx.n_updates == 0
    assert ctx.gyro_bias_radps[1] == pytest.approx(0.01)  # kept
    th = update(ctx, static_accel(-0.4))
    assert th == pytest.approx(-0.4, abs=1e-6)
    assert lib.twip_attitude_reset(ffi.NULL) == lib.TWIP_ERR_NULL


def test_nan_sample_refused_state_unchanged():
    ctx = make_att()
    update(ctx, static_accel(0.1))
    update(ctx, static_accel(0.1), gyro=(0.0, 0.2, 0.0))
    before = snapshot(ctx)
    for acc, gyr in [((math.nan, 0, G), (0, 0, 0)), ((0, 0, math.inf), (0, 0, 0)),
                     ((0, 0, G), (0, math.nan, 0)), ((0, 0, G), (-math.inf, 0, 0))]:
        assert lib.twip_attitude_update(ctx, sample(acc, gyr), 0.0) == lib.TWIP_ERR_NAN
    assert lib.twip_attitude_update(ctx, sample((0, 0, G)), math.nan) == lib.TWIP_ERR_NAN
    assert lib.twip_attitude_update(ctx, sample((0, 0, G)), 1e3) == lib.TWIP_ERR_RANGE
    assert lib.twip_attitude_update(ctx, ffi.NULL, 0.0) == lib.TWIP_ERR_NULL
    assert lib.twip_attitude_update(ffi.NULL, sample((0, 0, G)), 0.0) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before
    fresh = ffi.new("twip_attitude_t *")
    assert lib.twip_attitude_update(fresh, sample((0, 0, G)), 0.0) == lib.TWIP_ERR_STATE


@pytest.mark.parametrize("field,value,expect", [
    ("dt_s", 0.02, "TWIP_ERR_RANGE"), ("dt_s", 5e-4, "TWIP_ERR_RANGE"),
    ("dt_s", math.nan, "TWIP_ERR_NAN"), ("tau_s", 0.0, "TWIP_ERR_RANGE"),
    ("tau_s", math.inf, "TWIP_ERR_NAN"), ("accel_gate", 0.0, "TWIP_ERR_RANGE"),
    ("accel_gate", 1.5, "TWIP_ERR_RANGE"), ("mount_height_m", 2.0, "TWIP_ERR_RANGE"),
    ("g_mps2", 0.0, "TWIP_ERR_RANGE"),
])
def test_bad_config_refused(field, value, expect):
    ctx = make_att(tau_s=0.3)
    update(ctx, static_accel(0.2))
    before = snapshot(ctx)
    cfg = module_cfg("attitude", **{field: value})
    assert lib.twip_attitude_init(ctx, cfg) == getattr(lib, expect)
    assert snapshot(ctx) == before
    assert lib.twip_attitude_init(ctx, ffi.NULL) == lib.TWIP_ERR_NULL


def test_gate_compares_with_the_units_own_one_g():
    """A unit whose accelerometer reads 1 g as 1.04 g (a +40 mg z offset) at a 3 %
    gate: against the nominal g every sample is gated out and the tilt is the gyro's
    alone; with twip_attitude_set_accel_ref(1.04 g) (the calibration's mean |f|) the
    accelerometer is used. A reference within 0.5 % of g keeps g (local gravity);
    reset keeps the reference, init restores g; NaN, NULL and values outside
    0.5 .. 1.5 g are refused and change nothing."""
    high = 1.04
    ctx = make_att(accel_gate=0.03)
    assert ctx.accel_ref_mps2 == pytest.approx(G)
    update(ctx, [high * c for c in static_accel(0.1)])
    for _ in range(20):
        update(ctx, [high * c for c in static_accel(0.1)])
    assert not ctx.accel_used and ctx.n_gated == 20
    assert lib.twip_attitude_set_accel_ref(ctx, high * G) == lib.TWIP_OK
    assert ctx.accel_ref_mps2 == pytest.approx(high * G)
    before = ctx.theta_rad
    update(ctx, [high * c for c in static_accel(0.3)])
    assert ctx.accel_used and ctx.theta_rad > before and ctx.n_gated == 20
    # the gate is relative to the reference: 1.04 g x (1 +- 4 %) is gated again
    update(ctx, [1.04 * high * c for c in static_accel(0.3)])
    assert not ctx.accel_used
    # within 0.5 % of g: g itself
    assert lib.twip_attitude_set_accel_ref(ctx, 1.004 * G) == lib.TWIP_OK
    assert ctx.accel_ref_mps2 == pytest.approx(G)
    assert lib.twip_attitude_set_accel_ref(ctx, 0.99 * G) == lib.TWIP_OK
    assert ctx.accel_ref_mps2 == pytest.approx(0.99 * G)
    assert lib.twip_attitude_reset(ctx) == lib.TWIP_OK
    assert ctx.accel_ref_mps2 == pytest.approx(0.99 * G)
    snap = snapshot(ctx)
    for bad, st in ((float("nan"), lib.TWIP_ERR_NAN), (0.49 * G, lib.TWIP_ERR_RANGE),
                    (1.51 * G, lib.TWIP_ERR_RANGE)):
        assert lib.twip_attitude_set_accel_ref(ctx, bad) == st
        assert snapshot(ctx) == snap
    assert lib.twip_attitude_set_accel_ref(ffi.NULL, G) == lib.TWIP_ERR_NULL
    assert lib.twip_attitude_init(ctx, module_cfg("attitude")) == lib.TWIP_OK
    assert ctx.accel_ref_mps2 == pytest.approx(G)
