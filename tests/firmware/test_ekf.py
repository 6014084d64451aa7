"""The position/heading EKF (firmware/src/estimator.c): convergence, noise
rejection, per-anchor gating of NLOS ranges and outliers, dead reckoning
through dropouts, re-acquisition, refusals, numerical safety; the firmware-level
integration and its diagnostics getter.

Truth is generated here in double precision: a vehicle driving a circle of
radius 1 m (v = 0.5 m/s, w = 0.5 rad/s) centred at (1, 0.5) inside the default
anchor square, with a constant forward lean, tag 0.15 m above the axle,
axle at 0.04 m. Ranges are |tag - A_i| (3-D), optionally with noise.
"""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg, outer_lag_scale

ANCHORS = np.array([(6.0, 6.0, 2.0), (-6.0, 6.0, 2.5), (-6.0, -6.0, 2.0), (6.0, -6.0, 2.5)])
H_TAG, R_AXLE, DT = 0.15, 0.04, 0.005
V, W, THETA = 0.5, 0.5, 0.05
UWB_EVERY = 20  # 10 Hz at 200 Hz


#: the filter before its scale states (kv0_sigma = kw0_sigma = 0) with that filter's
#: tuning: higher process noise (it had to follow the odometry's scale errors
#: with it), the range noise the world's white noise and the 99.9 % chi^2 gate
POSE_ONLY = {"kv0_sigma": 0.0, "kw0_sigma": 0.0, "q_v_mps": 0.05, "q_w_radps": 0.02,
             "q_p_m": 0.02, "uwb_sigma_m": 0.1, "gate_nis": 10.83, "quarantine_nis": 2.7}


def make(**over):
    return make_module("estimator", **over)


def truth(n, d0=0.0):
    """Pose at ticks 0..n-1 on the circle (exact solution of the unicycle)."""
    t = np.arange(n) * DT
    d = d0 + W * t
    rad = V / W
    x0, y0 = 1.0, 0.0                       # start point; the centre is to the left
    ccx, ccy = x0 - rad * math.sin(d0), y0 + rad * math.cos(d0)
    x = ccx + rad * np.sin(d)
    y = ccy - rad * np.cos(d)
    return t, x, y, d


def tag(x, y, d, theta=THETA):
    a = H_TAG * math.sin(theta)
    return np.array([x + a * math.cos(d), y + a * math.sin(d), R_AXLE + H_TAG * math.cos(theta)])


def ranges_at(x, y, d, theta=THETA):
    return np.linalg.norm(ANCHORS - tag(x, y, d, theta), axis=1)


def run(n, *, d0=0.0, yaw_prior=None, init_off=(0.0, 0.0), rng=None, sig_r=0.0, v_scale=1.0,
        sig_v=0.0, w_bias=0.0, sig_w=0.0, range_fn=None, est=None, w_scale=1.0, **over):
    """Simulate n ticks; returns (est, log) with log rows
    (t, x, y, d, ex, ey, ed, trace_pos, accepted_total, gated_total)."""
    rng = rng or np.random.default_rng(0)
    t, x, y, d = truth(n, d0)
    if est is None:
        est = make(**over)
        lib.twip_estimator_set_heading(est, d0 if yaw_prior is None else yaw_prior)
        lib.twip_estimator_predict(est, THETA, 0.0, 0.0, 0.0)
        tg = tag(x[0], y[0], d[0])
        assert lib.twip_estimator_uwb_fix(est, tg[0] + init_off[0], tg[1] + init_off[1]) == lib.TWIP_OK
    log = np.zeros((n, 10))
    cov = ffi.new("float[5][5]")
    for k in range(1, n):
        v_meas = V * v_scale + sig_v * rng.standard_normal()
        w_meas = W * w_scale + w_bias + sig_w * rng.standard_normal()
        assert lib.twip_estimator_predict(est, THETA, 0.0, v_meas, w_meas) == lib.TWIP_OK
        if k % UWB_EVERY == 0:
            r = ranges_at(x[k], y[k], d[k]) + sig_r * rng.standard_normal(4)
            if range_fn is not None:
                r = range_fn(k, r)
            for i in range(4):
                if r[i] is not None and np.isfinite(r[i]):
                    rc = lib.twip_estimator_uwb_range(est, i, float(r[i]))
                    assert rc in (0, 1)
        ed = math.remainder(est.s.delta_rad - d[k], 2 * math.pi)
        assert lib.twip_estimator_get_cov(est, cov) == lib.TWIP_OK   # P as of this tick
        log[k] = (t[k], x[k], y[k], d[k], est.s.x_m - x[k], est.s.y_m - y[k], ed,
                  cov[0][0] + cov[1][1], est.n_range_accepted, est.n_range_gated)
    log[0, :4] = (t[0], x[0], y[0], d[0])
    return est, log


def pos_err(log):
    return np.hypot(log[:, 4], log[:, 5])


def single_fix_rms(rng, n_fix, sig_r):
    """RMS error of independent least-squares fixes (uwb.c) with the same noise."""
    ctx = ffi.new("twip_uwb_t *")
    ucfg = module_cfg("uwb")
    ucfg.tag_height_m = R_AXLE + H_TAG * math.cos(THETA)
    assert lib.twip_uwb_init(ctx, ucfg) == lib.TWIP_OK
    fix = ffi.new("twip_uwb_fix_t *")
    rr = ffi.new("float[4]")
    t, x, y, d = truth(n_fix * UWB_EVERY)
    errs = []
    for k in range(0, n_fix * UWB_EVERY, UWB_EVERY):
        r = ranges_at(x[k], y[k], d[k]) + sig_r * rng.standard_normal(4)
        for i in range(4):
            rr[i] = r[i]
        lib.twip_uwb_solve(ctx, rr, 0xF, fix)
        tg = tag(x[k], y[k], d[k])
        errs.append(math.hypot(fix.pos_m[0] - tg[0], fix.pos_m[1] - tg[1]))
    return float(np.sqrt(np.mean(np.square(errs))))


# --------------------------------------------------------------- accuracy
def test_exact_ranges_pull_a_wrong_start_to_the_truth_within_mm():
    # 0.2 m initial position error, exact odometry: the ranges remove it. The pose
    # filter alone (no scale states) within 1 mm after 10 s; with the scale states
    # the start's correction leaks into k_v and k_w for a while (their correlation
    # with the pose), which costs a few mm at 10 s and is gone by 20 s
    for scales, t1, tol in ((False, 10.0, 1e-3), (True, 10.0, 5e-3), (True, 19.0, 3e-3)):
        over = {} if scales else {k: POSE_ONLY[k] for k in ("kv0_sigma", "kw0_sigma",
                                                             "uwb_sigma_m", "gate_nis")}
        est, log = run(4000, init_off=(0.2, -0.15), q_v_mps=0.01, q_p_m=0.005, q_w_radps=0.005,
                       **over)
        e = pos_err(log)
        assert e[1] > 0.2                       # it really started off
        assert np.max(e[log[:, 0] > t1]) < tol
        assert np.max(np.abs(log[log[:, 0] > t1, 6])) < tol
        assert est.n_range_gated == 0
        assert (est.kv, est.kw) == (0.0, 0.0) if not scales else max(abs(est.kv), abs(est.kw)) < 1e-3


def test_exact_ranges_remove_odometry_scale_error_and_gyro_bias():
    # 5 % speed scale error and 0.02 rad/s gyro bias, far outside what the scale
    # states' priors expect: dead reckoning alone is metres off after 20 s; with the
    # ranges the pose filter tuned for such errors (the pre-scale-state process noise)
    # stays at the cm level, and so, more slowly, do the defaults, whose low process
    # noise trusts the dead reckoning: their k_v and k_w move towards the errors
    # (k_v -> 1/1.05 - 1 = -0.048; the bias looks like a yaw-rate scale of -0.038)
    est, log = run(4000, v_scale=1.05, w_bias=0.02, **POSE_ONLY)
    e = pos_err(log)
    assert np.max(e[log[:, 0] > 3.0]) < 0.03
    est, log = run(4000, v_scale=1.05, w_bias=0.02)
    e = pos_err(log)
    assert np.max(e[log[:, 0] > 3.0]) < 0.06 and np.max(e[log[:, 0] > 18.0]) < 0.04
    assert est.kv < -0.015 and est.kw < -0.025
    dr_est, dr_log = run(4000, v_scale=1.05, w_bias=0.02, range_fn=lambda k, r: [None] * 4)
    assert np.max(pos_err(dr_log)) > 0.3   # so the ranges are what does it


def test_scale_states_learn_the_wheel_radius_and_the_gyro_sensitivity():
    """Odometry reading 1 % fast (a larger wheel) and a gyro 2 % too sensitive, with
    10 cm range noise: k_w converges on the truth and knows it; k_v is weakly
    observable on a circle (with the gyro fixing the angular progress, a speed
    scale only changes the radius, by 1 cm here) and stays consistent with its
    variance; the position is better than the pose filter's with the same process
    noise, which has to explain the drift with its heading."""
    kv_true, kw_true = 1 / 1.01 - 1, 1 / 1.02 - 1
    est, log = run(6000, rng=np.random.default_rng(3), sig_r=0.1, v_scale=1.01, w_scale=1.02)
    sd = ffi.new("float[5][5]")
    lib.twip_estimator_get_cov(est, sd)
    assert abs(est.kw - kw_true) < 0.002 and math.sqrt(sd[4][4]) < 0.005
    assert abs(est.kv - kv_true) < 3 * math.sqrt(sd[3][3]) and est.kv < 0.0
    late = log[:, 0] > 10.0
    rms = math.sqrt(np.mean(pos_err(log)[late] ** 2))
    _, log0 = run(6000, rng=np.random.default_rng(3), sig_r=0.1, v_scale=1.01, w_scale=1.02,
                  kv0_sigma=0.0, kw0_sigma=0.0)
    rms0 = math.sqrt(np.mean(pos_err(log0)[late] ** 2))
    assert rms < 0.6 * rms0, (rms, rms0)
    kv, kw = ffi.new("float *"), ffi.new("float *")
    assert lib.twip_estimator_get_scales(est, kv, kw) == lib.TWIP_OK
    assert (kv[0], kw[0]) == (est.kv, est.kw)
    # the state moves at (1 + k_v) v and turns at (1 + k_w) w: what the controllers get
    assert est.s.v_mps == pytest.approx(0.5 * 1.01 * (1 + est.kv), rel=1e-6)
    assert est.s.w_radps == pytest.approx(0.5 * 1.02 * (1 + est.kw), rel=1e-6)


def test_deferred_covariance_equals_the_per_tick_ekf():
    """P = Phi P Phi^T + sum Q, formed once per range (estimator.h), against the
    per-tick EKF propagation P = F P F^T + Q in double precision over the same
    ticks: the same up to the process noise's ordering (second order) and float32."""
    est = make(q_p_m=0.0, q_w_radps=0.0, q_v_mps=0.0, q_kv_rts=0.0, q_kw_rts=0.0, cov_ticks=200)
    lib.twip_estimator_set_heading(est, 0.3)
    lib.twip_estimator_predict(est, 0.0, 0.0, 0.0, 0.0)
    assert lib.twip_estimator_uwb_fix(est, 1.0, 0.5) == lib.TWIP_OK
    est.kv, est.kw = 0.01, -0.02
    P = np.diag([0.01, 0.02, 0.003, 1e-4, 4e-4])
    P[0, 2] = P[2, 0] = 0.002
    P[3, 4] = P[4, 3] = 5e-5
    for i in range(5):
        for j in range(5):
            est.P[i][j] = P[i, j]
    d, dt = 0.3, 0.005
    rng = np.random.default_rng(1)
    for k in range(150):
        v, w = 0.5 + 0.2 * rng.standard_normal(), 0.8 + 0.5 * rng.standard_normal()
        vc, wc = (1 + est.kv) * v, (1 + est.kw) * w
        dm = d + 0.5 * wc * dt
        F = np.eye(5)
        F[0, 2], F[1, 2] = -vc * math.sin(dm) * dt, vc * math.cos(dm) * dt
        F[0, 3], F[1, 3] = v * math.cos(dm) * dt, v * math.sin(dm) * dt
        F[0, 4], F[1, 4] = F[0, 2] * 0.5 * w * dt, F[1, 2] * 0.5 * w * dt
        F[2, 4] = w * dt
        P = F @ P @ F.T
        d += wc * dt
        assert lib.twip_estimator_predict(est, 0.0, 0.0, v, w) == lib.TWIP_OK
    got = ffi.new("float[5][5]")
    lib.twip_estimator_get_cov(est, got)
    G = np.array([[got[i][j] for j in range(5)] for i in range(5)])
    assert np.allclose(G, P, rtol=2e-4, atol=1e-8), np.abs(G - P).max()
    assert est.P[0][0] == pytest.approx(0.01)   # not yet propagated (150 < cov_ticks)
    # the first range forms it, before its update
    r = float(np.linalg.norm(ANCHORS[0] - np.array([est.s.x_m, est.s.y_m, R_AXLE + H_TAG])))
    assert lib.twip_estimator_uwb_range(est, 0, r) == 1
    assert est.n_pending == 0


@pytest.mark.slow
@pytest.mark.parametrize("yaw_err,t_conv,tol", [(0.5, 15.0, 0.005), (-0.8, 15.0, 0.005), (1.5, 28.0, 0.01)])
def test_heading_converges_from_a_wrong_prior_while_moving(yaw_err, t_conv, tol):
    """EST_YAW0 wrong by yaw_err (prior sigma 1 rad): the heading is observed
    through the ranges as the vehicle moves. Measured: 0.5 rad -> 0.015 rad
    after 10 s, 0.0014 after 15 s; 1.5 rad -> 0.13 after 20 s, 0.011 after 25 s, 0.001 after 30 s."""
    est, log = run(6000, yaw_prior=yaw_err, yaw0_sigma_rad=1.0)
    assert abs(log[1, 6]) == pytest.approx(abs(yaw_err), abs=0.01)
    late = log[:, 0] > t_conv
    assert np.max(np.abs(log[late, 6])) < tol
    assert np.max(pos_err(log)[late]) < tol
    if abs(yaw_err) < 1.0:
        assert est.n_range_gated == 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_noisy_ranges_rms_well_below_single_fix_error(seed):
    rng = np.random.default_rng(seed)
    sig = 0.1
    est, log = run(6000, rng=rng, sig_r=sig, v_scale=1.02, sig_v=0.02, w_bias=0.005, sig_w=0.01)
    late = log[:, 0] > 5.0
    rms = float(np.sqrt(np.mean(pos_err(log)[late] ** 2)))
    fix_rms = single_fix_rms(np.random.default_rng(seed + 100), 300, sig)
    assert 0.07 < fix_rms < 0.2            # the single fix really is that noisy
    assert rms < 0.4 * fix_rms, (rms, fix_rms)
    assert np.sqrt(np.mean(log[late, 6] ** 2)) < 0.05
    # Gaussian ranges are almost never gated at the 99.9 % threshold
    assert est.n_range_gated <= 0.01 * est.n_range_accepted + 2


# --------------------------------------------------------------- gating
def test_nlos_biased_anchor_is_gated_and_the_estimate_stays_close():
    rng = np.random.default_rng(7)
    bias_from, bias_to = 1000, 5000      # 20 s of +0.5 m on anchor 2

    def nlos(k, r):
        if bias_from <= k < bias_to:
            r = r.copy()
            r[2] += 0.5
        return r

    est, log = run(6000, rng=rng, sig_r=0.1, sig_v=0.02, sig_w=0.01, range_fn=nlos)
    n_biased = (bias_to - bias_from) // UWB_EVERY
    a2 = est.anchor[2]
    assert a2.n_gated >= 0.9 * n_biased, a2.n_gated
    for i in (0, 1, 3):
        assert est.anchor[i].n_gated <= 3
        assert est.anchor[i].n_accepted >= 290
    assert np.max(pos_err(log)[log[:, 0] > 3.0]) < 0.15
    # the last biased range was flagged with its innovation
    assert a2.last_result in (lib.TWIP_EST_RANGE_GATED, lib.TWIP_EST_RANGE_ACCEPTED)
    # a bias the gate did not see would pull the estimate: the same run without
    # gating (huge threshold) is much worse
    est2, log2 = run(6000, rng=np.random.default_rng(7), sig_r=0.1, sig_v=0.02, sig_w=0.01,
                     range_fn=nlos, gate_nis=1000.0)
    mid = (log[:, 0] > 8.0) & (log[:, 0] < 25.0)
    assert np.sqrt(np.mean(pos_err(log2)[mid] ** 2)) > 1.5 * np.sqrt(np.mean(pos_err(log)[mid] ** 2))


@pytest.mark.parametrize("quarantine_n", [0, 10])
def test_gross_outliers_are_gated_and_counted_per_anchor(quarantine_n):
    """10 % of the ranges off by 1..5 m. Without quarantine exactly the outliers
    are gated (+ a few Gaussian tails); with it, a healthy range right after an
    outlier may also be held back by the tighter gate."""
    rng = np.random.default_rng(11)
    orng = np.random.default_rng(12)
    hits = np.zeros(4, int)

    def outliers(k, r):
        r = r.copy()
        for i in range(4):
            if orng.random() < 0.1:
                r[i] += orng.uniform(1.0, 5.0) * orng.choice([-1, 1])
                hits[i] += 1
        return r

    est, log = run(6000, rng=rng, sig_r=0.1, sig_v=0.02, sig_w=0.01, range_fn=outliers,
                   quarantine_n=quarantine_n)
    for i in range(4):
        a = est.anchor[i]
        assert hits[i] > 10
        assert hits[i] <= a.n_gated, (i, hits[i], a.n_gated)
        if quarantine_n == 0:
            assert a.n_gated <= hits[i] + 3, (i, hits[i], a.n_gated)
        else:
            assert a.n_gated <= 2 * hits[i] + 3, (i, hits[i], a.n_gated)
        assert a.n_accepted + a.n_gated == 299
    assert np.max(pos_err(log)[log[:, 0] > 3.0]) < 0.15
    assert est.n_reacquired == 0


def test_nlos_quarantine_keeps_a_biased_anchor_out():
    """Anchor 2 biased +0.5 m for 20 s: with the quarantine almost none of its
    ranges get through (the pull spiral of the ones that slip under the gate is
    cut); without it, several percent do."""
    def nlos(k, r):
        if 1000 <= k < 5000:
            r = r.copy()
            r[2] += 0.5
        return r

    res = {}
    for qn in (0, 10):
        est, log = run(6000, rng=np.random.default_rng(21), sig_r=0.1, sig_v=0.02, sig_w=0.01,
                       range_fn=nlos, quarantine_n=qn)
        mid = (log[:, 0] > 6.0) & (log[:, 0] < 25.0)
        res[qn] = (est.anchor[2].n_gated, float(np.sqrt(np.mean(pos_err(log)[mid] ** 2))))
        assert est.anchor[2].quarantine_left == 0 or qn == 10
    assert res[10][0] >= 195                  # of 200 biased ranges
    assert res[10][1] < res[0][1]
    assert res[10][1] < 0.05


# --------------------------------------------------------------- dropout, re-acquisition
@pytest.mark.parametrize("tuning", ["pose_only", "default"])
def test_dropout_dead_reckons_covariance_grows_and_recovers(tuning):
    rng = np.random.default_rng(5)
    k0, k1 = 2000, 2400                  # 2 s without ranges from t = 10 s

    def drop(k, r):
        return [None] * 4 if k0 <= k < k1 else r

    over = POSE_ONLY if tuning == "pose_only" else {}
    est, log = run(4000, rng=rng, sig_r=0.1, v_scale=1.03, sig_v=0.02, w_bias=0.01, sig_w=0.01,
                   range_fn=drop, **over)
    tr = log[:, 7]
    assert np.all(np.diff(tr[k0:k1]) > 0)          # covariance grows every tick
    # (the defaults' lower process noise trusts the dead reckoning more)
    assert tr[k1 - 1] > (3 if tuning == "pose_only" else 1.5) * tr[k0 - 1]
    e = pos_err(log)
    assert np.max(e[k0:k1]) < 0.3
    assert e[k1 - 1] > e[k0 - 1]                   # it really drifted
    assert np.max(e[k1 + 400:]) < 0.12             # recovered 2 s after the return
    n_gated = int(log[-1, 9])
    assert n_gated <= 3                            # the returning ranges are accepted


def test_wrong_state_reacquires_from_the_least_squares_fix():
    est, log = run(1000, uwb_reacquire_n=8)
    assert est.n_range_gated == 0
    # teleport the estimate 3 m away with an overconfident covariance
    est.s.x_m += 3.0
    for i in range(3):
        for j in range(3):
            est.P[i][j] = 0.0
    est.P[0][0] = est.P[1][1] = 1e-4
    est.P[2][2] = 1e-4
    t, x, y, d = truth(1200)
    k = 1000
    for _ in range(2):                  # 8 ranges: all gated
        for i, r in enumerate(ranges_at(x[k], y[k], d[k])):
            assert lib.twip_estimator_uwb_range(est, i, float(r)) == 0
    assert est.reacquire_pending
    tg = tag(x[k], y[k], d[k])
    assert lib.twip_estimator_uwb_fix(est, tg[0], tg[1]) == lib.TWIP_OK
    assert est.n_reacquired == 1 and not est.reacquire_pending
    assert math.hypot(est.s.x_m - x[k], est.s.y_m - y[k]) < 1e-3
    assert est.P[2][2] >= lib.twip_estimator_cfg_default.yaw0_sigma_rad ** 2 * 0.999
    for i, r in enumerate(ranges_at(x[k], y[k], d[k])):
        assert lib.twip_estimator_uwb_range(est, i, float(r)) == 1


# --------------------------------------------------------------- refusals, safety
BAD = [("q_v_mps", float("nan"), lib.TWIP_ERR_NAN), ("q_w_radps", -0.1, lib.TWIP_ERR_RANGE),
       ("q_p_m", 11.0, lib.TWIP_ERR_RANGE), ("uwb_sigma_m", 0.0, lib.TWIP_ERR_RANGE),
       ("gate_nis", 0.0, lib.TWIP_ERR_RANGE), ("gate_nis", float("inf"), lib.TWIP_ERR_NAN),
       ("uwb_reacquire_n", 0, lib.TWIP_ERR_RANGE), ("yaw0_sigma_rad", 0.0, lib.TWIP_ERR_RANGE),
       ("pos0_sigma_m", 20.0, lib.TWIP_ERR_RANGE), ("axle_height_m", -0.1, lib.TWIP_ERR_RANGE),
       ("tag_height_m", 3.0, lib.TWIP_ERR_RANGE)]


@pytest.mark.parametrize("field,val,code", BAD)
def test_init_refuses_bad_config_ctx_unchanged(field, val, code):
    est, _ = run(100)
    before = bytes(ffi.buffer(est))
    cfg = module_cfg("estimator", **{field: val})
    assert lib.twip_estimator_init(est, cfg) == code
    assert bytes(ffi.buffer(est)) == before


def test_init_refuses_bad_anchor_and_range_calls_change_nothing():
    est, _ = run(100)
    cfg = module_cfg("estimator")
    cfg.anchor_m[1][2] = float("nan")
    before = bytes(ffi.buffer(est))
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_NAN
    cfg.anchor_m[1][2] = 2000.0
    assert lib.twip_estimator_init(est, cfg) == lib.TWIP_ERR_RANGE
    assert lib.twip_estimator_uwb_range(est, 4, 5.0) == lib.TWIP_ERR_INVALID
    assert lib.twip_estimator_uwb_range(est, 0, float("nan")) == lib.TWIP_ERR_NAN
    assert lib.twip_estimator_uwb_range(est, 0, -1.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_estimator_uwb_range(ffi.NULL, 0, 5.0) == lib.TWIP_ERR_NULL
    assert lib.twip_estimator_predict(est, 0.0, 0.0, float("inf"), 0.0) == lib.TWIP_ERR_NAN
    assert bytes(ffi.buffer(est)) == before
    d = ffi.new("twip_est_anchor_diag_t *")
    assert lib.twip_estimator_get_anchor(est, 4, d) == lib.TWIP_ERR_INVALID
    assert lib.twip_estimator_get_anchor(est, 0, d) == lib.TWIP_OK
    assert d.n_accepted == est.anchor[0].n_accepted > 0


def test_tag_under_an_anchor_is_degenerate_not_nan():
    est = make(axle_height_m=0.04)
    lib.twip_estimator_set_heading(est, 0.0)
    assert lib.twip_estimator_uwb_fix(est, 6.0, 6.0) == lib.TWIP_OK   # right below A0
    before = bytes(ffi.buffer(est))
    assert lib.twip_estimator_uwb_range(est, 0, 1.8) == lib.TWIP_ERR_DEGENERATE
    assert bytes(ffi.buffer(est)) == before


@pytest.mark.slow
def test_covariance_stays_finite_symmetric_psd_under_abuse():
    rng = np.random.default_rng(3)
    est = make()
    lib.twip_estimator_uwb_fix(est, 0.0, 0.0)
    for k in range(20000):
        v = float(rng.uniform(-3, 3))
        w = float(rng.uniform(-10, 10))
        assert lib.twip_estimator_predict(est, float(rng.uniform(-0.5, 0.5)), 0.0, v, w) == 0
        if k % 7 == 0:
            i = int(rng.integers(4))
            r = float(rng.choice([rng.uniform(0, 30), 1e-6, 999.0]))
            assert lib.twip_estimator_uwb_range(est, i, r) in (0, 1, lib.TWIP_ERR_DEGENERATE)
            if est.reacquire_pending:
                lib.twip_estimator_uwb_fix(est, float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)))
    P = np.array([[est.P[i][j] for j in range(3)] for i in range(3)])
    assert np.all(np.isfinite(P)) and np.allclose(P, P.T)
    assert np.min(np.linalg.eigvalsh(P)) > -1e-6
    assert P[0, 0] <= 1e4 and P[2, 2] <= 10.0
    assert all(math.isfinite(v) for v in (est.s.x_m, est.s.y_m, est.s.delta_rad))


def test_long_dropout_hits_the_covariance_ceiling_not_inf():
    est, _ = run(10)
    for _ in range(200000):             # 1000 s of dead reckoning at speed
        lib.twip_estimator_predict(est, 0.0, 0.0, 2.0, 1.0)
    assert est.P[0][0] <= 1e4 and math.isfinite(est.P[0][1]) and est.P[2][2] <= 10.0


# --------------------------------------------------------------- firmware in the loop
# The SIL in the realistic world with every error switched off but the UWB
# range noise (hil_sim.world.PAPER_VALUES are the paper profile's "off" values:
# no IMU noise, offsets or DLPF lag, no motor lag or delay, no UWB bias, NLOS
# bursts, outliers or dropouts, anchors on one tick), so the firmware's EKF is
# exercised in closed loop on noisy ranges alone; the faults are the world's
# (--fault specs, run clock: t = 0 at release) and its outlier model.
import hil_sim.runner as runner  # noqa: E402
from hil_sim.world import PAPER_VALUES  # noqa: E402
from pytwip.firmware import Firmware  # noqa: E402


def uwb_only(sig, **extra):
    """Sensor overrides: the realistic world with only UWB range noise ``sig``."""
    return {**PAPER_VALUES, "uwb.sigma_m": sig, **extra}


def sil(seed, faults=(), sig=0.1, kind="circle", **extra):
    fws = []

    def factory(*a, **k):
        fws.append(Firmware(*a, **k))
        return fws[-1]

    # the EKF alone: no stand calibration of range offsets (this world has none),
    # on the nominal vehicle (the estimator's checks, not a population's) and on the
    # paper's raw circle (REF_MODE = 0), where these targets' windows (after
    # 3.5 s, 10 s) were measured: the feasible reference (docs/model.md §3.7) waits
    # 1.5 s (REF_START_S) and ramps up to 3.03 s, moving the transient into that window
    r = runner.run_sil(kind, seed=seed, profile="realistic", firmware_factory=factory,
                       population="nominal",
                       params={"UWB_CAL_EN": 0, "REF_MODE": 0}, faults=faults,
                       sensor_overrides=uwb_only(sig, **extra))
    L = r.log
    t = L["t_s"]
    ok = np.isfinite(L["ref_x_m"])
    a = ok & (t >= 10.0)
    b = ok & (t >= 3.5)
    est_e = np.hypot(L["est_x_m"] - L["x_m"], L["est_y_m"] - L["y_m"])
    m = dict(rms_x=float(np.sqrt(np.mean((L["x_m"][a] - L["ref_x_m"][a]) ** 2))),
             rms_y=float(np.sqrt(np.mean((L["y_m"][a] - L["ref_y_m"][a]) ** 2))),
             max_th_deg=float(np.degrees(np.max(np.abs(L["theta_rad"][b])))),
             est_max=float(np.max(est_e[ok])), t=t, est_e=est_e,
             track_e=np.hypot(L["x_m"] - L["ref_x_m"], L["y_m"] - L["ref_y_m"]),
             max_tau=float(np.max(np.abs(np.r_[L["tau_l_nm"], L["tau_r_nm"]]))),
             t_end=float(t[-1]), diag=fws[-1].estimator_diag(), summary=r.summary)
    return m


#: 20 s of +0.5 m on anchor 2 from 6.3 s (the old test's 8..28 s of sensor time,
#: which counted the ~1.7 s hold)
NLOS = ("uwb-nlos@6.3+20:0.5:2",)
#: 2 s without any range from 10.3 s
DROPOUT_T_S, DROPOUT_S = 10.3, 2.0
DROPOUT = (f"uwb-dropout@{DROPOUT_T_S:g}+{DROPOUT_S:g}",)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_loop_circle_with_noisy_uwb_meets_the_targets(seed):
    """sigma 0.1 m ranges. Measured (seeds 0/1/2; issue 14's world): RMS x
    0.017/0.013/0.014 m, y 0.020/0.014/0.015 m, max |theta| after 3.5 s
    1.22/1.37/1.04 deg (the old world's paper UWB + test noise: 0.014/0.016/0.014,
    0.018/0.009/0.010 m, 1.12/1.04/1.34 deg)."""
    m = sil(seed)
    assert m["t_end"] >= 29.9 and not m["summary"]["diverged"]
    assert m["rms_x"] <= 0.05 and m["rms_y"] <= 0.05
    assert m["max_th_deg"] <= 1.5
    assert m["max_tau"] <= 0.8 + 1e-6
    d = m["diag"]
    assert d["pos_valid"] and d["n_reacquired"] == 0
    assert d["n_range_accepted"] > 1100
    assert d["n_range_gated"] <= 0.02 * d["n_range_accepted"]
    assert len(d["anchors"]) == 4 and all(a["n_accepted"] > 250 for a in d["anchors"])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_nlos_anchor_is_gated_and_tracking_holds(seed):
    """20 s of +0.5 m on anchor 2. Measured est error max 0.075/0.080 m (before
    issue 14: 0.10/0.08 m); anchor 2 gated 203/209 times, the others 0."""
    m = sil(seed, NLOS)
    a2 = m["diag"]["anchors"][2]
    assert a2["n_gated"] >= 180                       # of ~200 biased ranges
    assert max(m["diag"]["anchors"][i]["n_gated"] for i in (0, 1, 3)) <= 10
    assert m["est_max"] < 0.3 and np.max(m["track_e"][m["t"] > 10.0]) < 0.3
    assert m["rms_x"] <= 0.05 and m["rms_y"] <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_dropout_dead_reckons_and_recovers(seed):
    m = sil(seed, DROPOUT)
    t, e = m["t"], m["est_e"]
    assert m["est_max"] < 0.3
    after = t > DROPOUT_T_S + DROPOUT_S + 3.0     # 3 s after the ranges return
    assert np.max(e[after]) < 0.12
    assert m["diag"]["n_reacquired"] == 0
    assert m["rms_x"] <= 0.05 and m["rms_y"] <= 0.05


@pytest.mark.slow
def test_closed_loop_gross_outliers_are_gated():
    # 5 % gross outliers U(-5, 5) m (the world's outlier model; the test had
    # its own +U(1, 5) m before issue 14)
    m = sil(3, **{"uwb.outlier_p": 0.05, "uwb.outlier_m": 5.0})
    d = m["diag"]
    assert d["n_range_gated"] >= 0.04 * (d["n_range_accepted"] + d["n_range_gated"])
    assert m["est_max"] < 0.3
    assert m["rms_x"] <= 0.05 and m["rms_y"] <= 0.05


def test_firmware_flags_gated_ranges_and_counts_them():
    """twip_step sets TWIP_FLAG_UWB_REJECTED on the tick a range is gated, and the
    diagnostics getter sees the same counters as the C struct."""
    fw = Firmware()
    raw = fw.raw
    assert lib.twip_estimator_uwb_fix(ffi.addressof(raw, "est"), 0.0, 0.0) == lib.TWIP_OK
    tg = np.array([0.0, 0.0, 0.04 + 0.15])
    r = np.linalg.norm(ANCHORS - tg, axis=1)
    inp = fw.inputs
    inp.imu_ok = 0
    flags = []
    for k, bias in enumerate([0.0, 0.0, 3.0]):
        inp.tick = k + 1
        inp.uwb_new_mask = 0xF
        for i in range(4):
            inp.uwb_range_m[i] = float(r[i] + (bias if i == 1 else 0.0))
        out = fw.step()
        flags.append(out.flags)
        if k == 1:
            assert fw.raw.est.accepted_mask == 0xF and fw.raw.est.gated_mask == 0
    d = fw.estimator_diag()
    assert d["gated_mask"] == 0b0010 and d["accepted_mask"] == 0b1101
    assert not flags[0] & lib.TWIP_FLAG_UWB_REJECTED and flags[2] & lib.TWIP_FLAG_UWB_REJECTED
    assert d["anchors"][1]["n_gated"] == 1 and d["anchors"][1]["last_result"] == lib.TWIP_EST_RANGE_GATED
    assert d["anchors"][1]["last_innovation_m"] == pytest.approx(3.0, abs=0.05)
    assert d["anchors"][0]["n_accepted"] == raw.est.anchor[0].n_accepted >= 2
    inp.uwb_new_mask = 0
    inp.tick += 1
    fw.step()                                   # no ranges: the masks clear
    assert raw.est.accepted_mask == 0 and raw.est.gated_mask == 0


# --------------------------------------------------------------- anti-windup in closed loop
# hil_sim plant (RK4, 1 kHz) + the C controller at 200 Hz on the true state,
# with a weak actuator (0.1 N m per wheel instead of 0.8) so the torque clamps.
from hil_sim.plant import Plant, PlantParams  # noqa: E402


def _ctl(**over):
    return make_module("control", **over)


def _est_from(plant, est):
    x, y, dl, v, w, th, thd = plant.state[:7]
    est.x_m, est.y_m, est.delta_rad = x, y, math.remainder(dl, 2 * math.pi)
    est.v_mps, est.w_radps, est.theta_rad, est.theta_rate_radps = v, w, th, thd


def push_circle(J, tau_max, aw=1, t_push=10.0, T=25.0):
    """Track the circle; at t_push a forward impulse J (N s) at the body's CoM:
    the generalised impulse (J, J l cos theta) on (x, theta) through the planar
    mass matrix [[Q, m l cos], [m l cos, P]] (docs/model.md §1.3)."""
    ctl = _ctl(outer_aw=aw, tau_wheel_max_nm=tau_max)
    tcfg = module_cfg("traj")
    tcfg.type = lib.TWIP_TRAJ_CIRCLE
    tr = ffi.new("twip_traj_t *")
    assert lib.twip_traj_init(tr, tcfg) == lib.TWIP_OK
    p0 = ffi.new("float[3]")
    lib.twip_traj_start_pose(tr, p0, p0 + 1, p0 + 2)
    pp = PlantParams()
    plant = Plant(pp, {"x": p0[0], "y": p0[1], "delta": p0[2], "theta": 0.2})
    est, ref, out = ffi.new("twip_state_t *"), ffi.new("twip_ref_t *"), ffi.new("twip_control_out_t *")
    rows, pushed = [], False
    for i in range(int(T / 0.005)):
        t = i * 0.005
        if not pushed and t >= t_push:
            s = list(plant.state)
            c = math.cos(s[5])
            mlc = pp.m * pp.l * c
            dq = np.linalg.solve([[pp.Q, mlc], [mlc, pp.P]], [J, J * pp.l * c])
            s[3] += dq[0]
            s[6] += dq[1]
            plant.reset(s)
            pushed = True
        _est_from(plant, est)
        assert lib.twip_traj_eval(tr, t, ref) == lib.TWIP_OK
        assert lib.twip_control_step_track(ctl, est, ref, out) == lib.TWIP_OK
        rows.append((t, plant.state[5], math.hypot(ref.x_m - plant.state[0], ref.y_m - plant.state[1]),
                     float(out.saturated), out.tau_l_nm, out.tau_r_nm, ctl.z_w, ctl.k1_w,
                     float(ctl.sat_w_prev)))
        if abs(plant.state[5]) > 1.2:
            break
        for _ in range(5):
            plant.step(out.tau_l_nm, out.tau_r_nm, 1e-3)
    return np.array(rows), ctl


@pytest.mark.slow
def test_push_with_a_clamping_actuator_stays_upright_and_returns():
    """5 N s push with 0.1 N m wheels: the torque clamps for ~24 ticks; the
    vehicle stays up and is back within 5 cm of the path in 6.8 s (measured)."""
    L, ctl = push_circle(5.0, 0.1)
    assert abs(L[-1, 1]) < 1.2 and L[-1, 0] > 24.9            # ran to the end, upright
    after = L[:, 0] >= 10.0
    sat = after & (L[:, 3] > 0)
    assert sat.sum() >= 20                                     # really saturated
    assert np.max(np.abs(L[:, 4:6])) <= 0.1 + 1e-6             # never beyond the limit
    cfg = lib.twip_control_cfg_default
    assert np.max(np.abs(L[:, 6])) <= cfg.sta_v.z_max
    # k1 does not grow while the actuator cannot deliver
    # (row i logs k1_v after tick i's update: a tick with the speed-tilt
    # channel clamped never raises it)
    k = np.nonzero(after & (L[:, 8] > 0))[0]
    assert len(k) >= 10
    k = k[k > 0]
    assert np.all(L[k, 7] <= L[k - 1, 7] + 1e-6)
    bad = np.nonzero(after & (L[:, 2] > 0.05))[0]
    assert L[bad[-1], 0] - 10.0 < 8.0                          # back on the path
    assert np.max(np.abs(L[L[:, 0] > 20.0, 1])) < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("aw", [1, 0])
def test_outer_anti_windup_holds_the_yaw_command_while_clamped(aw):
    """Hold mode, 0.1 N m wheels, a step to v = 1 m/s, w = 4 rad/s: the yaw
    channel clamps. With CTRL_OUTER_AW the prefiltered yaw command is held
    near the yaw rate (measured max |w_ref - w| 0.44 rad/s); without it the
    command runs away (0.96 rad/s)."""
    ctl = _ctl(outer_aw=aw, tau_wheel_max_nm=0.1)
    plant = Plant(PlantParams(), {"theta": 0.0})
    est, out = ffi.new("twip_state_t *"), ffi.new("twip_control_out_t *")
    gap, nsat = [], 0
    for i in range(int(12.0 / 0.005)):
        _est_from(plant, est)
        on = i * 0.005 >= 2.0
        assert lib.twip_control_step_hold(ctl, est, 1.0 if on else 0.0, 4.0 if on else 0.0, out) == 0
        gap.append(abs(out.w_ref_radps - est.w_radps))
        nsat += bool(out.saturated)
        assert max(abs(out.tau_l_nm), abs(out.tau_r_nm)) <= 0.1 + 1e-6
        for _ in range(5):
            plant.step(out.tau_l_nm, out.tau_r_nm, 1e-3)
    assert abs(plant.state[5]) < 0.3 and nsat >= 1
    if aw:
        assert ctl.n_aw_hold_w >= 1 and max(gap) < 0.6
    else:
        assert ctl.n_aw_hold_w == 0 and max(gap) > 0.8


def test_outer_aw_parameter_is_validated():
    cfg = module_cfg("control")
    cfg.outer_aw = 2
    ctl = ffi.new("twip_control_t *")
    assert lib.twip_control_init(ctl, cfg) == lib.TWIP_ERR_RANGE
    fw = Firmware()
    assert fw.get_param("CTRL_OUTER_AW") == 1.0
    fw.set_param("CTRL_OUTER_AW", 0)
    assert fw.raw.ctrl.cfg.outer_aw == 0


def test_estimator_parameters_are_validated_through_the_table():
    from pytwip.firmware import TwipError
    fw = Firmware()
    before = fw.params()
    for name, bad in (("EST_UWB_SIG", 0.0), ("EST_UWB_GATE", 0.01), ("EST_YAW0_SIG", 5.0),
                      ("EST_Q_V", -1.0), ("EST_QUAR_GATE", 20.0), ("EST_UWB_REACQ", 0),
                      ("EST_QUAR_N", 2000), ("EST_POS0_SIG", float("nan"))):
        with pytest.raises(TwipError):
            fw.set_param(name, bad)      # EST_QUAR_GATE 20 > EST_UWB_GATE: refused by the module
    assert fw.params() == before
    fw.set_param("EST_UWB_SIG", 0.2)
    fw.set_param("EST_QUAR_N", 0)
    assert fw.raw.est.cfg.uwb_sigma_m == pytest.approx(0.2) and fw.raw.est.cfg.quarantine_n == 0
    # the EKF's anchors and axle height follow the UWB anchors and the model's wheel radius
    fw.set_param("UWB_A1_Z", 3.0)
    fw.set_param("MDL_R", 0.05)
    assert fw.raw.est.cfg.anchor_m[1][2] == 3.0
    assert fw.raw.est.cfg.axle_height_m == pytest.approx(0.05)


@pytest.mark.slow
def test_closed_loop_wrong_stand_heading_is_corrected_while_tracking():
    """The vehicle stands 0.3 rad away from EST_YAW0. Measured: heading error
    0.062 rad at 5 s, 0.006 at 10 s (after 10 s: RMS 0.014, max 0.038 with the range noise);
    path error <= 0.043 m after 10 s (then; now 0.094 m with 2S-D, whose outer loop the
    0.1 m bound was set on, and 0.103 m with 2S-B, whose smaller lambda2 lags by
    outer_lag_scale more)."""
    class OffsetYaw(Firmware):
        def set_param(self, name, value):
            return super().set_param(name, value + 0.3 if name == "EST_YAW0" else value)

    r = runner.run_sil("circle", seed=0, link="none", firmware_factory=OffsetYaw,
                       profile="realistic", sensor_overrides=uwb_only(0.1))
    L, t = r.log, r.log["t_s"]
    ok = np.isfinite(L["ref_x_m"])
    ed = np.abs(np.remainder(L["est_delta_rad"] - L["delta_rad"] + np.pi, 2 * np.pi) - np.pi)
    assert ed[ok][0] == pytest.approx(0.3, abs=0.02)
    late = ok & (t >= 10.0)
    assert np.sqrt(np.mean(ed[late] ** 2)) < 0.02
    assert np.max(ed[late]) < 0.06
    te = np.hypot(L["x_m"] - L["ref_x_m"], L["y_m"] - L["ref_y_m"])
    assert np.max(te[ok & (t >= 10.0)]) < 0.1 * outer_lag_scale("2S-B")
    assert not r.summary["diverged"]
