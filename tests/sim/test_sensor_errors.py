"""The world's time-correlated and geometric sensor errors (docs/model.md §5.12),
each against its own specification, driving the world's C sensors directly
(hil_sim.world.World through twiptest.drive, no firmware):

* UWB: the per-anchor Gauss-Markov range bias (stationary sigma, autocorrelation
  exp(-tau/T)), the ranging latency (a moving tag's range is the geometry of
  t - L), body shadowing (the body's cylinder between tag and anchor: extra path
  and dropouts), the anchor survey error (per-vehicle draw; the world ranges to
  the true anchor, the firmware is told the surveyed one);
* IMU: the gyro bias random walk (variance K^2 t), the vibration lines at the
  wheel's rotation frequency and twice it (amplitude proportional to the wheel
  speed), the mount misalignment (a rotation of the sensor frame by the drawn
  angles), the read-time jitter (the sample of the signal at t + j).

Statistical bounds say in a comment how they follow from the model; the samples
are many enough that a correct model passes with a wide margin while a wrong
formula (a factor, a sign, a missing term) fails."""
import math

import numpy as np
import pytest

from hil_sim.world import PAPER_VALUES, PARAMS, WorldError, resolve
from twiptest import default_board, drive, make_world

DT = 0.005                      # the default firmware's tick (SYS_RATE_HZ 200)
G = 9.8
R_WHEEL = 0.04
#: the IMU's other errors off: the unit's (offsets, scale, cross-axis, misalignment),
#: the white noise and §5.12's time-varying ones (each test switches on its own)
IMU_CLEAN = {"imu.gyro_bias_sigma_dps": 0, "imu.accel_offset_sigma_mg": 0, "imu.scale_sigma": 0,
             "imu.cross_axis_sigma": 0, "imu.misalign_sigma_deg": 0,
             "imu.gyro_noise_dps_rthz": 0, "imu.accel_noise_ug_rthz": 0,
             "imu.gyro_rw_dps_rts": 0, "imu.vib_accel_mg_per_radps": 0,
             "imu.vib_gyro_dps_per_radps": 0, "imu.jitter_max_s": 0}
#: every UWB error off, every anchor every tick (200 Hz), unstaggered
UWB_CLEAN = {"uwb.sigma_m": 0.0, "uwb.bias_max_m": 0.0, "uwb.sig_bias_m": 0.0, "uwb.nlos_p": 0.0,
             "uwb.outlier_p": 0.0, "uwb.dropout_p": 0.0, "uwb.gm_sigma_m": 0.0,
             "uwb.latency_s": 0.0, "uwb.survey_sigma_m": 0.0, "uwb.body_radius_m": 0.0,
             "uwb.rate_hz": 200.0, "uwb.stagger": 0}
#: the tag on the body's front face: the body's cylinder 6 cm behind the tag's axis,
#: radius 5 cm, up to 20 cm (the tag at EST_TAG_H = 15 cm)
FRONT = {"uwb.body_radius_m": 0.05, "uwb.body_back_m": 0.06, "uwb.body_top_m": 0.20}
#: §5.12's models whose default is 0 (none since the realistic world's defaults became the
#: hard ones: the GM bias, the misalignment and the vibration were 0 until then)
OFF_BY_DEFAULT = ()
NEW = ("uwb.gm_sigma_m", "uwb.gm_tau_s", "uwb.latency_s", "uwb.survey_sigma_m",
       "uwb.body_radius_m", "uwb.body_top_m", "uwb.body_back_m", "uwb.shadow_mean_m",
       "uwb.shadow_drop_p", "imu.gyro_rw_dps_rts", "imu.vib_accel_mg_per_radps",
       "imu.vib_gyro_dps_per_radps", "imu.vib_h2", "imu.misalign_sigma_deg", "imu.jitter_max_s")


def _board():
    return default_board()


def _tag(st, h):
    """The tag: h along body z above the axle centre (x, y, r) (docs/model.md §5.4)."""
    st = np.asarray(st, dtype=float)
    hs = h * np.sin(st[..., 5])
    return np.stack([st[..., 0] + hs * np.cos(st[..., 2]), st[..., 1] + hs * np.sin(st[..., 2]),
                     R_WHEEL + h * np.cos(st[..., 5])], axis=-1)


def _poses(n, seed=3):
    rng = np.random.default_rng(seed)
    st = np.zeros((n, 9))
    st[:, 0:2] = rng.uniform(-5, 5, size=(n, 2))
    st[:, 2] = rng.uniform(-3, 3, n)
    st[:, 5] = rng.uniform(-0.2, 0.2, n)
    return st


def _clipped_std(sigma, clip):
    """The std of N(0, sigma) clipped to +-clip."""
    c = clip / sigma
    Phi = 0.5 * (1 + math.erf(c / math.sqrt(2)))
    phi = math.exp(-c * c / 2) / math.sqrt(2 * math.pi)
    return sigma * math.sqrt((2 * Phi - 1) - 2 * c * phi + 2 * c * c * (1 - Phi))


# ------------------------------------------------------------------ the registry
def test_new_parameters_have_units_and_are_off_in_the_paper_profile():
    for name in NEW:
        p = PARAMS[name]
        assert p.unit.strip() and p.doc.strip() and not p.paper, name
    # the switches: every §5.12 error is 0 in the paper profile, and it refuses them
    for name in ("uwb.gm_sigma_m", "uwb.latency_s", "uwb.survey_sigma_m", "uwb.body_radius_m",
                 "imu.gyro_rw_dps_rts", "imu.vib_accel_mg_per_radps",
                 "imu.vib_gyro_dps_per_radps", "imu.misalign_sigma_deg", "imu.jitter_max_s"):
        assert PAPER_VALUES[name] == 0.0, name
        assert resolve("paper", 1)[name][0] == 0.0
        # on by default in the realistic profile (§5.12)
        assert (resolve("realistic", 1)[name][0] > 0.0) == (name not in OFF_BY_DEFAULT), name
        with pytest.raises(WorldError, match="needs profile realistic"):
            resolve("paper", 1, sensor={name: 0.01})


def test_latency_longer_than_the_history_and_a_tag_inside_the_body_are_refused():
    with pytest.raises(WorldError, match="longer than the model's history"):
        make_world(board=default_board(rate_hz=1000.0), sensor={"uwb.latency_s": 0.05})
    make_world(board=default_board(rate_hz=1000.0), sensor={"uwb.latency_s": 0.025})
    with pytest.raises(WorldError, match="inside the body's shadow cylinder"):
        make_world(sensor={"uwb.body_back_m": 0.03, "uwb.body_radius_m": 0.05,
                           "uwb.body_top_m": 0.2})
    make_world(sensor={"uwb.body_back_m": 0.03, "uwb.body_radius_m": 0.05,
                       "uwb.body_top_m": 0.1})                    # the tag above the top


def test_new_streams_leave_the_old_draws_alone():
    """§5.12's draws are on streams 4 and 5: switching its models on changes none of
    the unit's draws (offsets, matrices, anchor biases) nor the old noise."""
    n = 20
    st = _poses(n)
    off = {k: 0 for k in ("uwb.gm_sigma_m", "uwb.latency_s", "uwb.survey_sigma_m",
                          "uwb.body_radius_m", "imu.gyro_rw_dps_rts",
                          "imu.vib_accel_mg_per_radps", "imu.vib_gyro_dps_per_radps",
                          "imu.misalign_sigma_deg", "imu.jitter_max_s")}
    a = make_world(n=n, sensor=dict(off), state0=st.T)
    # the others at default but the misalignment, which rotates the unit's matrices by design
    # (M R^T, §5.12: on by default since the hard defaults; it draws on its own stream)
    b = make_world(n=n, sensor={"uwb.gm_sigma_m": 0.03, "imu.misalign_sigma_deg": 0},
                   state0=st.T)
    for f in ("offset", "matrix", "bias_m", "noise_sigma"):
        assert np.array_equal(a.view[f], b.view[f]), f
    da, db = drive(a, 60), drive(b, 60)
    # the gyro z reads the same white noise (the bias walk is the difference: 1e-3
    # deg/s/rts over 0.3 s is below 1 LSB of 0.015 deg/s)
    assert np.abs(da["imu"][..., 6].astype(int) - db["imu"][..., 6]).max() <= 1
    assert np.array_equal(a.view["rng_uwb"]["s"], b.view["rng_uwb"]["s"])
    assert np.array_equal(a.view["rng_imu"]["s"], b.view["rng_imu"]["s"])


# ------------------------------------------------------------------ UWB: Gauss-Markov bias
@pytest.mark.parametrize("rate_hz, tau_s", [(200.0, 0.1), (10.0, 0.5)])
def test_uwb_gauss_markov_bias_variance_and_autocorrelation(rate_hz, tau_s):
    """Per anchor b_k = a b_(k-1) + sigma sqrt(1 - a^2) w_k at each range
    (a = exp(-P dt / T)), started stationary: var = sigma^2 at every range and the
    autocorrelation at lag tau is exp(-tau / T). Measured as the difference of the
    ranges with and without it (the white noise, on in both, cancels: its stream is
    not touched). 500 vehicles x 4 anchors, 600 ranges at 200 Hz (100 at 10 Hz):
    about 2000 x 600 / (2 T / P dt) = 1.2e5 (4e4) effectively independent samples:
    the variance is within ~0.5 % (~0.8 %); bound 4 %; the correlation at lags
    T and 2 T within ~0.01, bound 0.04 (exp(-1) = 0.37, exp(-2) = 0.14; an AR
    coefficient off by a factor 2 in the exponent is off by 0.23)."""
    n = 500
    st = _poses(n)
    period = int(round(200.0 / rate_hz))
    ticks = 600 * period if rate_hz == 200.0 else 100 * period
    sigma = 0.05
    base = dict(UWB_CLEAN, **{"uwb.sigma_m": 0.1, "uwb.rate_hz": rate_hz})
    on = make_world(n=n, sensor=dict(base, **{"uwb.gm_sigma_m": sigma, "uwb.gm_tau_s": tau_s}),
                    state0=st.T)
    off = make_world(n=n, sensor=base, state0=st.T)
    e = (drive(on, ticks)["ranges"].astype(float) - drive(off, ticks)["ranges"])[::period]
    e = e.reshape(e.shape[0], -1)                     # (ranges, vehicles x anchors)
    assert e.var(axis=1).mean() == pytest.approx(sigma ** 2, rel=0.04)
    assert e[0].std() == pytest.approx(sigma, rel=0.06)          # stationary from the start
    for lag_t in (tau_s, 2 * tau_s):
        lag = int(round(lag_t * rate_hz))
        rho = np.mean(e[lag:] * e[:-lag]) / np.mean(e * e)
        assert rho == pytest.approx(math.exp(-lag * period * DT / tau_s), abs=0.04), lag_t
    # and off it is nothing
    assert np.abs(drive(make_world(n=3, sensor=base, state0=st[:3].T), 40)["ranges"]
                  - drive(make_world(n=3, sensor=base, state0=st[:3].T), 40)["ranges"]).max() == 0


# ------------------------------------------------------------------ UWB: latency
@pytest.mark.parametrize("latency_s", [0.0, 0.01, 0.0125, 0.02, 0.03])
def test_uwb_range_of_a_moving_tag_lags_by_the_latency(latency_s):
    """The tag moves (x, y, heading and tilt ramps): the range reported on tick k
    is the distance from the tag's position at t_k - L (linear between ticks; exact
    for ramps), not at t_k; float32 in the inputs."""
    b = _board()
    h = b.h_tag_m
    anchors = np.array(b.anchors_m)
    n = 1
    w = make_world(n=n, sensor=dict(UWB_CLEAN, **{"uwb.latency_s": latency_s}))
    ticks, k0 = 80, 10
    vx, vy, wd, thd = 0.8, -0.5, 0.6, 0.4

    def pose(t):
        t = np.maximum(t, 0.0)                 # still until k0, then ramps
        s = np.zeros(t.shape + (9,))
        s[..., 0], s[..., 1] = 0.5 + vx * t, -0.3 + vy * t
        s[..., 2], s[..., 5] = 0.2 + wd * t, 0.05 + thd * t
        return s

    def move(k):
        w.view["state"][0][:9] = pose(np.array((k - k0) * DT))

    d = drive(w, ticks, before=move)
    t = (np.arange(ticks) - k0) * DT
    got = d["ranges"][:, 0].astype(float)
    for lag, tol in ((latency_s, 1e-6), ):
        want = np.linalg.norm(_tag(pose(t - lag), h)[:, None, :] - anchors, axis=-1)
        assert np.abs(got - want).max() <= tol * 10, lag
    if latency_s > 0:                           # and it is not the geometry now
        now = np.linalg.norm(_tag(pose(t), h)[:, None, :] - anchors, axis=-1)
        assert np.abs(got - now)[k0 + 10:].max() > 50 * latency_s * 1e-3


# ------------------------------------------------------------------ UWB: body shadowing
def _blocked_by_sampling(st, anchor, h, rho, top, back, m=20001):
    """An independent check: sample the tag-anchor segment densely and ask whether any
    point lies inside the body's cylinder (radius rho about the line parallel to the
    body's axis, back behind the axle, from the axle's plane to top)."""
    th, dl = st[5], st[2]
    xb = np.array([math.cos(th) * math.cos(dl), math.cos(th) * math.sin(dl), -math.sin(th)])
    yb = np.array([-math.sin(dl), math.cos(dl), 0.0])
    zb = np.array([math.sin(th) * math.cos(dl), math.sin(th) * math.sin(dl), math.cos(th)])
    axle = np.array([st[0], st[1], R_WHEEL])
    p = _tag(st, h)
    s = np.linspace(0.0, 1.0, m)[:, None]
    pts = p + s * (np.asarray(anchor) - p) - axle
    bx, by, bz = pts @ xb + back, pts @ yb, pts @ zb
    return bool(np.any((bx * bx + by * by < rho * rho) & (bz > 0) & (bz < top)))


def test_uwb_anchor_behind_the_body_is_shadowed_one_in_front_is_not():
    """The tag on the body's front face (a cylinder of radius 5 cm, 6 cm behind
    the tag's axis, up to 20 cm; FRONT): facing +x, the anchors at
    x = -6 m are behind the body, those at x = +6 m in front; turned round, the
    other way; an anchor behind but high above and close is seen over the top."""
    b = _board()
    anchors = ((6, 6, 2.0), (-6, 6, 2.5), (-6, -6, 2.0), (6, -6, 2.5))
    for heading, want in ((0.0, [0, 1, 1, 0]), (math.pi, [1, 0, 0, 1]),
                          (math.pi / 2, [0, 0, 1, 1])):
        w = make_world(sensor=dict(UWB_CLEAN, **FRONT),
                       board=default_board(anchors_m=anchors),
                       state0=[0, 0, heading, 0, 0, 0, 0, 0, 0])
        drive(w, 2)
        assert list(w.view["shadow_on"][0]) == want, heading
    over = ((-0.3, 0.0, 3.0), (0.3, 0.0, 3.0), (-3.0, 0.0, 0.04), (3.0, 0.0, 0.04))
    w = make_world(sensor=dict(UWB_CLEAN, **FRONT),
                   board=default_board(anchors_m=over))
    drive(w, 2)
    # high and close behind: the line clears the 20 cm top; low behind: blocked
    assert list(w.view["shadow_on"][0]) == [0, 0, 1, 0]


def test_uwb_default_body_shadows_only_a_strong_lean_toward_the_anchor():
    """The default build: the tag on the body's axis 1 cm above its top (a cylinder of
    radius 6 cm up to 14 cm). Upright it sees every anchor; leaning 40 deg toward
    anchor 0 (heading 45 deg) the body hides anchor 2 behind it (about 12 deg above
    the horizon, so 28 deg below the tilted top's plane, more than the 9.5 deg the
    top's 6 cm radius covers from 1 cm above), not the others; leaning back, anchor
    0; leaning 15 deg (anchor 2 3 deg below the top's plane) none."""
    for lean, want in ((0.0, [0, 0, 0, 0]), (math.radians(15), [0, 0, 0, 0]),
                       (math.radians(40), [0, 0, 1, 0]), (-math.radians(40), [1, 0, 0, 0])):
        w = make_world(sensor=UWB_CLEAN | {"uwb.body_radius_m": PARAMS["uwb.body_radius_m"].default},
                       state0=[0, 0, math.pi / 4, 0, 0, lean, 0, 0, 0])
        drive(w, 2)
        assert list(w.view["shadow_on"][0]) == want, lean
    assert PARAMS["uwb.body_top_m"].default < w.board[0].h_tag_m


def test_uwb_shadow_geometry_matches_dense_sampling():
    """Random poses (tilt to +-0.6 rad), random anchors and body sizes: the world's
    segment-cylinder test agrees with sampling the segment at 20,001 points (a miss
    by the sampling needs a chord under 1/20000 of the segment: allow 1 %)."""
    rng = np.random.default_rng(7)
    n = 300
    st = _poses(n)
    st[:, 5] = rng.uniform(-0.6, 0.6, n)
    anchors = rng.uniform([-3, -3, 0.0], [3, 3, 1.0], size=(n, 4, 3))
    rho = rng.uniform(0.03, 0.12, n)
    top = rng.uniform(0.1, 0.4, n)
    back = rho + rng.uniform(0.005, 0.05, n)
    agree = total = 0
    blocked = 0
    for i in range(n):
        w = make_world(sensor=dict(UWB_CLEAN, **{"uwb.body_radius_m": rho[i],
                                                 "uwb.body_top_m": top[i],
                                                 "uwb.body_back_m": back[i]}),
                       board=default_board(anchors_m=tuple(map(tuple, anchors[i]))),
                       state0=st[i])
        drive(w, 1)
        h = w.board[0].h_tag_m
        for j in range(4):
            want = _blocked_by_sampling(st[i], anchors[i, j], h, rho[i], top[i], back[i])
            agree += int(w.view["shadow_on"][0][j]) == want
            blocked += want
            total += 1
    assert agree >= 0.99 * total
    assert 0.2 * total < blocked < 0.8 * total          # both cases well represented


def test_uwb_shadowed_range_is_long_by_an_exponential_or_missing():
    """Facing +x with the tag on the body's front face: anchors 1 and 2 (x = -6 m) are shadowed,
    0 and 3 not. A shadowed range is dropped with probability shadow_drop_p, else
    long by Exp(mean shadow_mean_m) and marked corrupt; the others are exact.
    200 vehicles x 2 shadowed anchors x 300 ranges: the dropout fraction within
    ~0.3 % of 0.1 (binomial), bound 1.5 %; the mean extra path within ~0.5 % of
    0.2 m (Exp: std = mean), bound 3 %; its std ~ its mean."""
    n, ticks = 200, 300
    st = np.zeros((n, 9))
    st[:, 0] = np.linspace(-1, 1, n)
    s = dict(UWB_CLEAN, **FRONT, **{"uwb.shadow_mean_m": 0.2, "uwb.shadow_drop_p": 0.1})
    w = make_world(n=n, sensor=s, state0=st.T)
    d = drive(w, ticks)
    clean = drive(make_world(n=n, sensor=UWB_CLEAN, state0=st.T), ticks)["ranges"].astype(float)
    bits = (d["new"][..., None] >> np.arange(4)) & 1
    cbits = (d["corrupt"][..., None] >> np.arange(4)) & 1
    assert np.all(bits[..., [0, 3]] == 1) and np.all(cbits[..., [0, 3]] == 0)
    assert np.array_equal(d["ranges"][..., [0, 3]], clean[..., [0, 3]].astype(np.float32))
    sh = bits[..., [1, 2]]
    assert 1 - sh.mean() == pytest.approx(0.1, abs=0.015)
    assert np.array_equal(cbits[..., [1, 2]], sh)
    extra = (d["ranges"][..., [1, 2]].astype(float) - clean[..., [1, 2]])[sh == 1]
    assert extra.min() > 0
    assert extra.mean() == pytest.approx(0.2, rel=0.03)
    assert extra.std() == pytest.approx(0.2, rel=0.05)
    u = w.summary(0)["uwb"]
    assert u["shadowed"] + u["shadow_dropped"] == 2 * ticks
    assert u["ranges"] == 4 * ticks - u["shadow_dropped"]


# ------------------------------------------------------------------ UWB: survey error
def test_uwb_anchor_survey_error_drawn_and_ranged_to_the_true_anchor():
    """Per vehicle each anchor's true position = the surveyed one (the firmware's
    UWB_Aj_*) + N(0, s) per axis: over 2000 vehicles x 12 coordinates the std is
    within ~0.5 % of s (1/sqrt(2 N)), bound 3 %; mean ~ 0. The world ranges to the
    true position (exactly, float32), not the surveyed one; the same seed draws
    the same survey."""
    n = 2000
    s = 0.02
    w = make_world(n=n, sensor=dict(UWB_CLEAN, **{"uwb.survey_sigma_m": s}))
    sv = w.view["survey_m"]
    assert sv.shape == (n, 4, 3)
    assert sv.std() == pytest.approx(s, rel=0.03)
    assert abs(sv.mean()) < 5 * s / math.sqrt(sv.size)
    again = make_world(n=3, seeds=list(w.seeds[:3]), sensor=dict(UWB_CLEAN,
                                                                  **{"uwb.survey_sigma_m": s}))
    assert np.array_equal(again.view["survey_m"], sv[:3])
    m = 50
    st = _poses(m)
    w = make_world(n=m, sensor=dict(UWB_CLEAN, **{"uwb.survey_sigma_m": s}), state0=st.T)
    got = drive(w, 1)["ranges"][0].astype(float)
    surveyed = np.array(w.board[0].anchors_m)
    tag = _tag(st, w.board[0].h_tag_m)
    true = np.linalg.norm(tag[:, None, :] - (surveyed + w.view["survey_m"]), axis=-1)
    told = np.linalg.norm(tag[:, None, :] - surveyed, axis=-1)
    assert np.abs(got - true).max() < 1e-5
    assert np.abs(got - told).max() > 0.02


# ------------------------------------------------------------------ IMU: gyro bias walk
def test_gyro_bias_random_walk_variance_grows_linearly():
    """Rate random walk K [deg/s/rts], stepped every 0.1 s (20 ticks) by
    N(0, K^2 0.1 s), from 0 when the world is built: var(b(t)) = K^2 t at the steps.
    1000 vehicles x 3 axes: each variance within ~2.6 % (sqrt(2 / 3000)), bound 10 %;
    the register reads the walk (everything else off) to 1 LSB."""
    n, K = 1000, 0.1
    w = make_world(n=n, sensor=dict(IMU_CLEAN, **{"imu.gyro_rw_dps_rts": K}))
    ticks = 1000
    rw = np.zeros((ticks, n, 3))

    def rec(k):
        if k:
            rw[k - 1] = w.view["gyro_rw"]

    d = drive(w, ticks, before=rec)
    rw[-1] = w.view["gyro_rw"]
    kd = math.radians(K)
    for k in (99, 299, 599, 999):             # after 5, 15, 30, 50 steps
        t = 0.1 * ((k + 1) // 20)
        assert rw[k].var() == pytest.approx(kd * kd * t, rel=0.10), k
    # independent increments: the walk's increments over disjoint spans are uncorrelated
    a, b = rw[499] - rw[199], rw[999] - rw[599]
    assert abs(np.mean(a * b)) < 4 * a.std() * b.std() / math.sqrt(a.size)
    kg = 65.5 * 180.0 / math.pi
    gyro = d["imu"][..., 4:7].astype(float) / kg
    assert np.abs(gyro - rw).max() <= 0.5 / kg + 1e-12
    assert np.abs(gyro[-1]).max() > 10 / kg


# ------------------------------------------------------------------ IMU: vibration
@pytest.mark.parametrize("omega", [2 * math.pi * 3.2, 2 * math.pi * 6.4])
def test_vibration_lines_at_the_wheel_frequency_scale_with_speed(omega):
    """One wheel turning at omega (the other still, the body upright and held):
    accel x and gyro y show a line at omega / 2 pi of amplitude k omega and one at
    twice it of h2 k omega; accel z the same (cosine). 10 s at 200 Hz, the lines
    on FFT bins: amplitude 2 |X| / N within 1 % (quantisation: 1 LSB is 0.4 % of
    the accel line, 2.6 % of the gyro's at the lower speed: bound 3 %)."""
    ka_mg, kg_dps, h2 = 1.5, 0.03, 0.5
    w = make_world(sensor=dict(IMU_CLEAN, **{"imu.vib_accel_mg_per_radps": ka_mg,
                                             "imu.vib_gyro_dps_per_radps": kg_dps,
                                             "imu.vib_h2": h2, "imu.dlpf_filter": 0}))
    ticks = 2002

    def turn(k):
        w.view["state"][0, 7] = omega * k * DT

    d = drive(w, ticks, before=turn)
    b = _board()
    acc = d["imu"][:, 0, 0:3].astype(float) / (8192.0 / 9.80665)
    gyro = d["imu"][:, 0, 4:7].astype(float) / (65.5 * 180.0 / math.pi)
    f = np.fft.rfftfreq(ticks - 2, DT)
    k1 = int(np.argmin(np.abs(f - omega / (2 * math.pi))))
    k2 = int(np.argmin(np.abs(f - 2 * omega / (2 * math.pi))))
    assert abs(f[k1] - omega / (2 * math.pi)) < 1e-9 and abs(f[k2] - omega / math.pi) < 1e-9
    lines = {0: (acc[:, 0], ka_mg * 1e-3 * 9.80665), 2: (acc[:, 2] - 9.8, ka_mg * 1e-3 * 9.80665),
             4: (gyro[:, 1], math.radians(kg_dps))}
    for key, (x, k) in lines.items():
        X = np.abs(np.fft.rfft(x[2:])) * 2 / (ticks - 2)   # from tick 2: the speed is known
        assert X[k1] == pytest.approx(k * omega, rel=0.03), key
        assert X[k2] == pytest.approx(h2 * k * omega, rel=0.03), key
        others = np.delete(X[1:], [k1 - 1, k2 - 1])
        assert others.max() < 0.02 * k * omega, key          # nothing else
    assert b.h_imu_m > 0
    # a still wheel: nothing
    w0 = make_world(sensor=dict(IMU_CLEAN, **{"imu.vib_accel_mg_per_radps": ka_mg}))
    d0 = drive(w0, 50)
    assert np.all(d0["imu"][:, 0, 0] == 0)


# ------------------------------------------------------------------ IMU: misalignment
def _rot(a, b, c):
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), \
        math.sin(c)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_mount_misalignment_drawn_and_a_static_tilt_reads_rotated():
    """Per vehicle roll, pitch, yaw of the sensor frame ~ N(0, s) clipped to 3 s:
    2000 vehicles x 3 angles, std within ~1.3 % of the clipped normal's, bound 5 %.
    Held tilted with body rates, the registers read R^T f and R^T omega_b
    (R = Rz Ry Rx of the drawn angles) to 1 LSB; with pitch alone the tilt read
    from gravity is theta + pitch."""
    n, s = 2000, 1.0
    w = make_world(n=n, sensor=dict(IMU_CLEAN, **{"imu.misalign_sigma_deg": s}))
    ang = w.view["misalign_rad"]
    assert np.abs(ang).max() <= math.radians(3 * s) * (1 + 1e-12)
    assert ang.std() == pytest.approx(_clipped_std(math.radians(s), math.radians(3 * s)), rel=0.05)
    m = 40
    th, thd, wz = 0.3, 0.4, -0.7
    s0 = [0, 0, 0.5, 0, wz, th, thd, 0, 0]
    w = make_world(n=m, sensor=dict(IMU_CLEAN, **{"imu.misalign_sigma_deg": 2.0}), state0=s0)
    d = drive(w, 3)
    ka, kg = 8192.0 / 9.80665, 65.5 * 180.0 / math.pi
    acc = d["imu"][-1, :, 0:3] / ka
    gyro = d["imu"][-1, :, 4:7] / kg
    # the specific force and body rates at the mount of a still body turning
    # (docs/model.md §5.2 with v = v_dot = w_dot = theta_ddot = 0)
    h, sn, cs = w.board[0].h_imu_m, math.sin(th), math.cos(th)
    f = np.array([-h * wz * wz * sn * cs - G * sn, 2 * h * wz * thd * cs,
                  -h * (wz * wz * sn * sn + thd * thd) + G * cs])
    om = np.array([-wz * sn, thd, wz * cs])
    for i in range(m):
        R = _rot(*w.view["misalign_rad"][i])
        assert np.abs(acc[i] - R.T @ f).max() <= 0.5 / ka + 1e-9, i
        assert np.abs(gyro[i] - R.T @ om).max() <= 0.5 / kg + 1e-9, i
        assert np.abs(acc[i] - f).max() > 2 / ka                # it is rotated


def test_pitch_misalignment_adds_to_the_tilt():
    """At rest the accelerometer's tilt atan2(-a_x, a_z) is theta + beta (beta the
    drawn pitch of the mount) to second order in the angles: with s = 0.3 deg
    (clipped at 0.9 deg = 0.016 rad) within 2.5e-4 rad + 2 LSB (2.4e-4 rad), while
    beta itself reaches ~0.01 rad."""
    m, th = 200, 0.3
    sensor = dict(IMU_CLEAN, **{"imu.misalign_sigma_deg": 0.3})
    w = make_world(n=m, sensor=sensor, state0=[0, 0, 0, 0, 0, th, 0, 0, 0])
    ang = w.view["misalign_rad"].copy()
    d = drive(w, 2)
    a = d["imu"][-1, :, 0:3].astype(float)
    # the reading is R^T f; its tilt about y is theta + beta exactly when roll and
    # yaw are 0; with them drawn too the y-tilt is theta + beta to second order
    tilt = np.arctan2(-a[:, 0], a[:, 2])
    assert np.abs(tilt - (th + ang[:, 1])).max() < 5e-4
    assert np.abs(tilt - th).max() > 0.008


# ------------------------------------------------------------------ IMU: read jitter
def test_read_time_jitter_on_a_ramp():
    """The burst samples the signal at t + j, j ~ U(-J, J) per tick: on a ramp of
    slope s the reading moves by s j (the filter's output has the ramp's slope
    once settled). Ramps on accel x (v_dot) and gyro y (theta_rate), against the
    same world without jitter: the difference is s j_k (world.view's jitter_s of
    the tick) within 1 LSB; accel y (a constant input) does not move; j's bound,
    mean and std (J / sqrt 3) over 500 vehicles x 60 ticks: std within ~1.5 %,
    bound 5 %."""
    n, J, s, ra = 500, 0.0005, 20.0, 50.0
    ws = [make_world(n=n, sensor=dict(IMU_CLEAN, **{"imu.jitter_max_s": jj})) for jj in (J, 0.0)]
    ticks = 60
    jit = np.zeros((ticks, n))

    def ramp(w):
        def f(k):
            w.view["state"][:, 6] = s * k * DT
            w.view["acc"][:, 0] = ra * k * DT
        return f

    d1 = drive(ws[0], ticks, before=lambda k: (ramp(ws[0])(k), _rec(jit, ws[0], k)))
    jit[-1] = ws[0].view["jitter_s"]
    d0 = drive(ws[1], ticks, before=ramp(ws[1]))
    kg, ka = 65.5 * 180.0 / math.pi, 8192.0 / 9.80665
    dg = (d1["imu"][..., 4:7].astype(float) - d0["imu"][..., 4:7]) / kg
    da = (d1["imu"][..., 0:3].astype(float) - d0["imu"][..., 0:3]) / ka
    late = slice(20, ticks)
    assert np.abs(dg[late, :, 1] - s * jit[late]).max() <= 1.0 / kg + 1e-9
    assert np.abs(da[late, :, 0] - ra * jit[late]).max() <= 1.0 / ka + 1e-9
    assert np.array_equal(d1["imu"][..., 1], d0["imu"][..., 1])
    assert np.abs(jit).max() <= J
    assert jit.std() == pytest.approx(J / math.sqrt(3), rel=0.05)
    assert abs(jit.mean()) < 5 * J / math.sqrt(3 * jit.size)
    assert np.abs(dg[late, :, 1]).max() > 0.5 * s * J       # it is there
    assert np.abs(da[late, :, 0]).max() > 0.5 * ra * J


def _rec(buf, w, k):
    if k:
        buf[k - 1] = w.view["jitter_s"]
