"""The sensors: the board's data formats (hil_sim.sensors) and the world's sensor
models (hil_sim.world, in C): the MPU-6050 signal model, the wheel encoders and
the UWB ranging, driven through :class:`hil_sim.world.World` directly.

Statistical bounds say in a comment how they follow from the model; the
samples are many enough (a batch of vehicles is one call per tick) that a
correct model passes with a wide margin while a wrong formula fails."""
import math

import numpy as np
import pytest

from hil_sim.sensors import (ACCEL_LSB_PER_G, G0_MPS2, GYRO_LSB_PER_DPS, body_angular_velocity,
                             decode_mpu6050, encode_mpu6050, specific_force_body, to_int16)
from hil_sim.world import DLPF_TABLE
from twiptest import default_board, drive, make_world

DT = 0.005                      # the default firmware's tick (SYS_RATE_HZ 200)
G = 9.8                         # the plant's gravity (Table 1)
#: the unit's errors off (offsets, scale, cross-axis) and the IMU's noise off
#: the unit's errors off (offsets, scale, cross-axis, mount misalignment: docs/model.md
#: §5.2, §5.12) and the IMU's noise off (white noise; §5.12's gyro bias random walk,
#: vibration and read-time jitter); tests/sim/test_sensor_errors.py tests §5.12's
NO_UNIT = {"imu.gyro_bias_sigma_dps": 0, "imu.accel_offset_sigma_mg": 0, "imu.scale_sigma": 0,
           "imu.cross_axis_sigma": 0, "imu.misalign_sigma_deg": 0}
NO_NOISE = {"imu.gyro_noise_dps_rthz": 0, "imu.accel_noise_ug_rthz": 0, "imu.gyro_rw_dps_rts": 0,
            "imu.vib_accel_mg_per_radps": 0, "imu.vib_gyro_dps_per_radps": 0,
            "imu.jitter_max_s": 0}
#: every UWB error off (each test switches on the one it measures)
UWB_CLEAN = {"uwb.sigma_m": 0.0, "uwb.bias_max_m": 0.0, "uwb.sig_bias_m": 0.0, "uwb.nlos_p": 0.0,
             "uwb.outlier_p": 0.0, "uwb.dropout_p": 0.0, "uwb.gm_sigma_m": 0.0,
             "uwb.latency_s": 0.0, "uwb.survey_sigma_m": 0.0, "uwb.body_radius_m": 0.0}


def _hex(b):
    return bytes(b).hex(" ")


def lsb(board):
    """LSB per unit: accel per m/s^2, gyro per rad/s (the board's full-scale ranges)."""
    return (ACCEL_LSB_PER_G[board.accel_fs_sel] / G0_MPS2,
            GYRO_LSB_PER_DPS[board.gyro_fs_sel] * 180.0 / math.pi)


def physical(imu, board):
    """(..., 7) register values -> accel m/s^2 (..., 3), gyro rad/s (..., 3)."""
    ka, kg = lsb(board)
    return imu[..., 0:3] / ka, imu[..., 4:7] / kg


# ------------------------------------------------------------------ MPU-6050 format
def test_encode_by_hand_and_rounding():
    # az = 9.8 / 9.80665 * 8192 = 8186.44 -> 8186 = 0x1FFA; temp (25 - 36.53) * 340 = -3920.2
    assert _hex(encode_mpu6050((0, 0, 9.8), (0, 0, 0))) == "00 00 00 00 1f fa f0 b0 00 00 00 00 00 00"
    # w = 1 rad/s: 57.2958 deg/s * 65.5 = 3752.87 -> 0x0EA9; -2 rad/s -> -7505.75 -> -7506 = 0xE2AE
    assert _hex(encode_mpu6050((0, 0, 9.8), (0, -2.0, 1.0))) == \
        "00 00 00 00 1f fa f0 b0 00 00 e2 ae 0e a9"
    # +-2 g: 9.8/9.80665*16384 = 16372.89 -> 0x3FF5; +-250 deg/s: 1 rad/s -> 7505.75 -> 0x1D52
    assert _hex(encode_mpu6050((0, 0, 9.8), (0, 0, 1.0), accel_fs_sel=0, gyro_fs_sel=0)) == \
        "00 00 00 00 3f f5 f0 b0 00 00 00 00 1d 52"
    k = 8192.0 / 9.80665
    # exactly 2.5 LSB and -2.5 LSB round away from zero; 2.49 -> 2
    assert _hex(encode_mpu6050((2.5 / k, -2.5 / k, 2.49 / k), (0, 0, 0))[:6]) == "00 03 ff fd 00 02"
    # saturation at +32767 / -32768
    assert _hex(encode_mpu6050((50.0, -50.0, 0), (10.0, -10.0, 0))) == \
        "7f ff 80 00 00 00 f0 b0 7f ff 80 00 00 00"
    assert [to_int16(x) for x in (0.5, -0.5, 1.49, -1.5, 4e4, -4e4)] == [1, -1, 1, -2, 32767, -32768]
    with pytest.raises(ValueError):
        to_int16(float("nan"))


def test_decode_roundtrip_and_errors():
    r = decode_mpu6050(encode_mpu6050((1.0, -2.0, 9.0), (0.1, -0.2, 0.3), temp_c=30.0))
    assert r.accel_mps2 == pytest.approx((1.0, -2.0, 9.0), abs=0.5 * 9.80665 / 8192)
    assert r.gyro_radps == pytest.approx((0.1, -0.2, 0.3), abs=0.5 * math.radians(1) / 65.5)
    assert r.temp_c == pytest.approx(30.0, abs=0.5 / 340)
    with pytest.raises(ValueError):
        encode_mpu6050((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        encode_mpu6050((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), gyro_fs_sel=4)
    with pytest.raises(ValueError):
        decode_mpu6050(b"\x00" * 13)


def test_specific_force_by_hand():
    # at rest tilted: gravity only, (-g sin theta, 0, g cos theta)
    for th in (-0.7, -0.2, 0.0, 0.3, 1.2):
        s = (0, 0, 0, 0, 0, th, 0, 0, 0)
        f = specific_force_body(s, (0, 0, 0), 0.1, 9.8)
        assert f == pytest.approx((-9.8 * math.sin(th), 0.0, 9.8 * math.cos(th)), abs=1e-15)
    # spinning in place tilted: the point circles the vertical at radius h sin(theta),
    # centripetal h sin(theta) w^2 toward the axis
    th, w, h, g = 0.3, 2.0, 0.1, 9.8
    f = specific_force_body((0, 0, 0, 0, w, th, 0, 0, 0), (0, 0, 0), h, g)
    a_c = h * math.sin(th) * w * w
    assert f[0] == pytest.approx(-a_c * math.cos(th) - g * math.sin(th), rel=1e-14)
    assert f[1] == pytest.approx(0.0, abs=1e-15)
    assert f[2] == pytest.approx(-a_c * math.sin(th) + g * math.cos(th), rel=1e-14)
    assert body_angular_velocity((0, 0, 0, 0, w, th, -0.5, 0, 0)) == \
        pytest.approx((-w * math.sin(th), -0.5, w * math.cos(th)))


# ------------------------------------------------------------------ the IMU model
def rot(delta, theta):
    """R = Rz(delta) Ry(theta): body -> inertial (theta > 0 leans forward)."""
    cd, sd, c, s = math.cos(delta), math.sin(delta), math.cos(theta), math.sin(theta)
    return np.array([[cd, -sd, 0], [sd, cd, 0], [0, 0, 1.0]]) @ np.array(
        [[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def mount_point(st, h, r):
    """The IMU's position: the axle centre (x, y, r) plus h along body z."""
    return np.array([st[0], st[1], r]) + rot(st[2], st[5]) @ np.array([0, 0, h])


def test_imu_reads_the_plants_motion_finite_difference():
    """The exact (paper) IMU on a tilted, moving, turning, falling vehicle: the
    accelerometer reads R^T (p'' - g) of the mount point and the gyro the body
    rate skew(R^T R'), both from central differences of the plant's own
    trajectory (a 1 kHz board so the differences' O(dt^2) error, ~1e-5, is well
    below the 3-LSB tolerance), while the motion's terms are ~100x that (a
    missing or wrong term fails)."""
    b = default_board(rate_hz=1000.0)
    DT = 1e-3
    ka, kg = lsb(b)
    w = make_world("paper", board=b, state0=[0.4, -0.3, 0.7, 0.8, 1.5, 0.3, 1.0, 0, 0])
    assert w.dt_s == DT
    d = drive(w, 20, release_tick=0, tau=lambda k: [0.04, 0.09])
    st = d["state"][:, 0]                  # st[k]: after tick k = what tick k + 1 senses
    acc, gyro = physical(d["imu"][:, 0], b)
    h, r = b.h_imu_m, 0.04
    for j in range(2, 19):
        pm, p0, pp = (mount_point(st[j - 2 + i], h, r) for i in range(3))
        a_world = (pp - 2 * p0 + pm) / DT ** 2
        R0 = rot(st[j - 1][2], st[j - 1][5])
        f_fd = R0.T @ (a_world + np.array([0, 0, G]))
        assert np.abs(acc[j] - f_fd).max() < 3 / ka, j
        S = R0.T @ (rot(st[j][2], st[j][5]) - rot(st[j - 2][2], st[j - 2][5])) / (2 * DT)
        assert np.abs(gyro[j] - [S[2, 1], S[0, 2], S[1, 0]]).max() < 3 / kg, j
        static = np.array([-G * math.sin(st[j - 1][5]), 0, G * math.cos(st[j - 1][5])])
        assert np.abs(f_fd - static).min() > 100 / ka
    assert np.abs(gyro[2:]).min() > 0.1


@pytest.mark.parametrize("theta", [-0.7, 0.2, 1.2])
def test_imu_at_rest_tilted_reads_gravity_within_the_unit_errors(theta):
    """Noise off, the unit's errors at their defaults: at rest the registers hold
    M f + o (the seed's scale/cross-axis matrix M and offsets o, World.summary),
    f = (-g sin theta, 0, g cos theta), gyro o only; so |reading - f| is within
    the clips: offset (50, 50, 80 mg; 20 deg/s) + 3 % of |f_i| + 2 % of the
    other axes, plus one LSB."""
    n = 400
    b = default_board()
    # the mount misalignment (§5.12) off: its rotation is outside these clips (its own
    # test is tests/sim/test_sensor_errors.py's)
    w = make_world("realistic", n=n, sensor=dict(NO_NOISE, **{"imu.misalign_sigma_deg": 0}),
                   state0=[0, 0, 1.1, 0, 0, theta, 0, 0, 0])
    d = drive(w, 3)
    ka, kg = lsb(b)
    acc, gyro = physical(d["imu"][-1], b)
    f = np.array([-G * math.sin(theta), 0.0, G * math.cos(theta)])
    for i in range(n):
        u = w.summary(i)["imu_unit"]
        want = np.array(u["accel_matrix"]).reshape(3, 3) @ f + u["accel_offset_mps2"]
        assert np.abs(acc[i] - want).max() <= 0.5 / ka + 1e-9, i
        assert np.abs(gyro[i] - u["gyro_bias_radps"]).max() <= 0.5 / kg + 1e-12, i
    clip = np.array([50, 50, 80]) * 1e-3 * G0_MPS2 + 0.03 * np.abs(f) + 0.02 * (
        np.abs(f).sum() - np.abs(f)) + 1 / ka
    err = np.abs(acc - f)
    assert np.all(err <= clip)
    assert np.all(err.max(axis=0) > 0.3 * clip)          # the errors are there
    assert np.all(np.abs(gyro) <= math.radians(20) + 1 / kg)
    # the decoder of the tests reads the same burst
    r = decode_mpu6050(bytes(d["bursts"][-1, 0]))
    assert r.accel_mps2 == pytest.approx(tuple(acc[0]), abs=1e-12)
    assert r.temp_c == pytest.approx(25.0, abs=0.5 / 340)


@pytest.mark.parametrize("dlpf", [1, 4, 6])
def test_imu_noise_sigma_and_autocorrelation(dlpf):
    """Band-limited noise: stationary std = density x sqrt(pi/2 BW) (BW the DLPF
    table's, per axis), an AR(1) over the tick with coefficient
    a = exp(-2 pi BW dt), stationary from the first tick. Measured over 1000
    vehicles x 120 ticks (gyro density x10 and the +-2 g / +-250 deg/s ranges so
    the quantisation, LSB^2/12 added to the variance, stays small): the std's
    relative error is ~0.5 % (effective sample size N (1 - a^2)/(1 + a^2)),
    the autocorrelation's ~0.004; bounds 3 % and 0.02."""
    n, ticks = 1000, 120
    b = default_board(dlpf_cfg=dlpf, accel_fs_sel=0, gyro_fs_sel=0)
    gd = 0.05
    w = make_world("realistic", n=n, board=b, sensor=dict(NO_UNIT, **{"imu.gyro_noise_dps_rthz": gd}))
    d = drive(w, ticks)
    acc, gyro = physical(d["imu"].astype(float), b)          # (ticks, n, 3)
    ka, kg = lsb(b)
    abw, _, gbw, _, _ = DLPF_TABLE[dlpf]
    for x, density, bw, k in ((acc, 400e-6 * G0_MPS2, abw, ka), (gyro, math.radians(gd), gbw, kg)):
        sigma = density * math.sqrt(math.pi / 2 * bw)
        want_std = math.sqrt(sigma ** 2 + 1 / (12 * k * k))
        a = math.exp(-2 * math.pi * bw * DT)
        for ax in range(3):
            e = x[:, :, ax] - x[:, :, ax].mean()
            assert e.std() == pytest.approx(want_std, rel=0.03), (ax, bw)
            assert e[0].std() == pytest.approx(want_std, rel=0.1)       # stationary at once
            rho = (e[1:] * e[:-1]).sum() / (e * e).sum()
            assert rho == pytest.approx(a * sigma ** 2 / want_std ** 2, abs=0.02), (ax, bw)
            assert abs(e.mean(axis=0).mean()) < 0.1 * sigma


@pytest.mark.parametrize("dlpf", range(7))
def test_imu_dlpf_group_delay_on_a_ramp(dlpf):
    """A ramp input comes out late by the DLPF table's delay (accel and gyro):
    pure delay + first-order stage at 1 kHz, the input interpolated over the
    tick. Measured on accel x (v_dot ramp), gyro y (theta_rate) and gyro z (w)
    over the second half of 100 ticks (the stage has settled: tau <= 19 ms);
    rounding to 1 LSB (~25 us of ramp) averages out over 50 ticks: the bound
    is 0.03 ms, 3 % of a 1 kHz sample."""
    b = default_board(dlpf_cfg=dlpf)
    _, adl, _, gdl, _ = DLPF_TABLE[dlpf]
    for filt in (1, 0):
        w = make_world("realistic", board=b,
                       sensor=dict(NO_UNIT, **NO_NOISE, **{"imu.dlpf_filter": filt}))
        ra, rg = 50.0, 8.0                         # m/s^2 per s, rad/s per s

        def ramp(k):
            w.view["acc"][0, 0] = ra * k * DT
            w.view["state"][0, 6] = rg * k * DT
            w.view["state"][0, 4] = -rg * k * DT

        d = drive(w, 100, before=ramp)
        acc, gyro = physical(d["imu"][:, 0].astype(float), b)
        t = DT * np.arange(100)
        late = slice(50, 100)
        for got, true, table in ((acc[:, 0], ra * t, adl), (gyro[:, 1], rg * t, gdl),
                                 (gyro[:, 2], -rg * t, gdl)):
            slope = (true[1] - true[0]) / DT
            delay = np.mean((true[late] - got[late]) / slope)
            want = table if filt else 0.0
            assert delay == pytest.approx(want, abs=3e-5), (dlpf, filt, table)


@pytest.mark.parametrize("profile", ["paper", "realistic"])
@pytest.mark.parametrize("afs, gfs", [(0, 0), (1, 1), (2, 3), (3, 2)])
def test_imu_full_scale_ranges_and_saturation(profile, afs, gfs):
    """The registers hold round(value x LSB/unit) of the board's AFS_SEL / FS_SEL
    (noise and unit errors off: M = I, o = 0, so exactly), saturated at
    +32767 / -32768 beyond the range."""
    b = default_board(accel_fs_sel=afs, gyro_fs_sel=gfs)
    ka, kg = lsb(b)
    sensor = dict(NO_UNIT, **NO_NOISE) if profile == "realistic" else None
    st = [0, 0, 0.4, 0.3, 0.5, 0.3, 0.2, 0, 0]
    a = (1.0, 0.5, 2.0)
    w = make_world(profile, board=b, sensor=sensor, state0=st)

    def motion(k):
        w.view["acc"][0] = a

    d = drive(w, 2, before=motion)
    f = specific_force_body(st, a, b.h_imu_m, G)
    om = body_angular_velocity(st)
    want = [to_int16(x * ka) for x in f] + [to_int16(x * kg) for x in om]
    got = list(d["imu"][-1, 0, [0, 1, 2, 4, 5, 6]])
    assert got == want
    # beyond the range: 1.5 x full scale on accel x and gyro y, both signs
    fs_a = 2.0 * 2 ** afs * G0_MPS2
    fs_g = math.radians(250.0 * 2 ** gfs)
    for sign, sat in ((1, 32767), (-1, -32768)):
        w = make_world(profile, board=b, sensor=sensor,
                       state0=[0, 0, 0, 0, 0, 0, sign * 1.5 * fs_g, 0, 0])

        def push(k):
            w.view["acc"][0, 0] = sign * 1.5 * fs_a

        d = drive(w, 2, before=push)
        assert d["imu"][-1, 0, 0] == sat and d["imu"][-1, 0, 5] == sat
        w = make_world(profile, board=b, sensor=sensor,
                       state0=[0, 0, 0, 0, 0, 0, sign * 0.9 * fs_g, 0, 0])
        d = drive(w, 2)                            # inside the range: not saturated
        assert d["imu"][-1, 0, 5] == to_int16(sign * 0.9 * fs_g * kg) != sat


@pytest.mark.parametrize("temp", [-40.0, 25.0, 40.0, 85.0])
def test_imu_temp_out(temp):
    """TEMP_OUT = (T - 36.53) x 340, from imu.temp_c (25 degC in the paper world)."""
    w = make_world("realistic", sensor={"imu.temp_c": temp})
    d = drive(w, 2)
    assert d["imu"][-1, 0, 3] == to_int16((temp - 36.53) * 340.0)
    assert decode_mpu6050(bytes(d["bursts"][-1, 0])).temp_c == pytest.approx(temp, abs=0.5 / 340)
    assert drive(make_world("paper"), 1)["imu"][0, 0, 3] == to_int16((25.0 - 36.53) * 340.0)


def _clipped_std(sigma, clip):
    """The std of a normal N(0, sigma) clipped to +-clip:
    E[min(Z^2, c^2)] = (2 Phi(c) - 1) - 2 c phi(c) + 2 c^2 (1 - Phi(c))."""
    c = clip / sigma
    Phi = 0.5 * (1 + math.erf(c / math.sqrt(2)))
    phi = math.exp(-c * c / 2) / math.sqrt(2 * math.pi)
    return sigma * math.sqrt((2 * Phi - 1) - 2 * c * phi + 2 * c * c * (1 - Phi))


def test_imu_unit_errors_within_clips_distributed_and_seeded():
    """Per unit, from the seed: gyro offset N(0, 2 deg/s) clipped at 20; accel
    offset N(0, 20 / 20 / 30 mg) clipped at 50 / 50 / 80; scale N(0, 1 %) clipped
    at 3 %; cross-axis N(0, 0.5 %) clipped at 2 %. Over 2000 units each std is
    within ~1 % of the clipped normal's (1 / sqrt(2 N), N = 2000 x 3 axes); bound 5 %.
    With the sigmas at their maximum the clip is hit (about 2 (1 - Phi(c)) of
    the units), and never exceeded."""
    n = 2000
    # the matrices without the mount misalignment composed in (§5.12; its own test)
    nomis = {"imu.misalign_sigma_deg": 0}
    w = make_world("realistic", n=n, sensor=nomis)
    v = w.view
    mg = 1e-3 * G0_MPS2
    gyro = v["offset"][:, 3:]
    acc = v["offset"][:, :3]
    M = v["matrix"].reshape(n, 2, 3, 3)
    diag = np.stack([M[:, :, i, i] for i in range(3)], axis=-1) - 1.0
    off = M[:, :, ~np.eye(3, dtype=bool)]
    checks = [(gyro, math.radians(2.0), math.radians(20.0)),
              (acc[:, :2], 20 * mg, 50 * mg), (acc[:, 2], 30 * mg, 80 * mg),
              (diag, 0.01, 0.03), (off, 0.005, 0.02)]
    for x, sigma, clip in checks:
        assert np.abs(x).max() <= clip * (1 + 1e-12)
        assert x.std() == pytest.approx(_clipped_std(sigma, clip), rel=0.05)
        assert abs(x.mean()) < 5 * sigma / math.sqrt(x.size)
    # at the largest sigmas the clip acts: gyro c = 1 sigma, accel x/y 0.625 sigma,
    # scale 1 sigma, cross-axis 1 sigma
    big = make_world("realistic", n=n, sensor={"imu.gyro_bias_sigma_dps": 20.0,
                                             "imu.accel_offset_sigma_mg": 80.0,
                                             "imu.scale_sigma": 0.03, "imu.cross_axis_sigma": 0.02,
                                             **nomis})
    bv = big.view
    Mb = bv["matrix"].reshape(n, 2, 3, 3)
    for x, clip, c in ((bv["offset"][:, 3:], math.radians(20.0), 1.0),
                       (bv["offset"][:, :2], 50 * mg, 50 / 80),
                       (Mb[:, :, 0, 0] - 1.0, 0.03, 1.0), (Mb[:, :, 0, 1], 0.02, 1.0)):
        assert np.abs(x).max() <= clip * (1 + 1e-12)
        at = np.isclose(np.abs(x), clip, rtol=1e-12, atol=0).mean()
        p = 1 - math.erf(c / math.sqrt(2))               # 2 (1 - Phi(c))
        assert at == pytest.approx(p, abs=5 * math.sqrt(p * (1 - p) / x.size))
    # the same seed draws the same unit, another seed another
    again = make_world("realistic", n=3, seeds=list(w.seeds[:3]), sensor=nomis).view
    assert np.array_equal(again["offset"], v["offset"][:3])
    assert np.array_equal(again["matrix"], v["matrix"][:3])
    assert len(np.unique(gyro[:, 0])) == n


# ------------------------------------------------------------------ encoders
def _counts(states, profile="paper", **kw):
    """The encoder registers for each state (one vehicle per state, held still)."""
    states = np.asarray(states, dtype=float)
    w = make_world(profile, n=len(states), state0=states.T, **kw)
    return drive(w, 1)["enc"][0]


def test_encoder_counts_by_hand():
    """floor((phi - theta) CPR / 2 pi) & 0xFFFF, CPR = the firmware's ODO_CPR (1560)."""
    tp = 2 * math.pi
    phi = tp * (100 + 0.5 / 1560)
    c = _counts([[0] * 9,
                 [0, 0, 0, 0, 0, 0.2, 0, 0, 0],          # -49.66 -> -50 -> 65486
                 [0, 0, 0, 0, 0, 0, 0, phi, -phi],        # 156000 -> 24928; -156001 wraps
                 [0, 0, 0, 0, 0, 0.3, 0, 0.3, 0.3 + tp],  # the pitch is taken out
                 [0, 0, 0, 0, 0, 0, 0, 1.0, -1.0]])       # 248.28 -> 248; -249 -> 65287
    assert c.tolist() == [[0, 0], [65486, 65486], [24928, 65536 * 3 - 156001], [0, 1560],
                          [248, 65287]]
    # enc.cpr overrides the firmware's CPR
    c = _counts([[0, 0, 0, 0, 0, 0, 0, tp, 2 * tp]], profile="realistic", sensor={"enc.cpr": 2048})
    assert c.tolist() == [[2048, 4096]]


def test_encoders_wrap_and_direction_decode_with_int16_differences():
    """Wheels turning forward and backward at different speeds for many wraps
    of the 16-bit counters: the firmware's wrap-safe difference (int16 of the
    change) summed over the ticks is the exact unwrapped change."""
    n, ticks = 4, 400
    # rad per tick: up to ~3000 counts per tick (< 32768: the difference is unambiguous)
    rates = np.array([[12.0, 9.0], [-11.0, 3.0], [0.05, -13.0], [12.5, -12.5]])
    w = make_world("paper", n=n)

    def roll(k):
        w.view["state"][:, 7:9] = rates * k
        w.view["state"][:, 5] = 0.1 * math.sin(0.05 * k)

    d = drive(w, ticks, before=roll)
    c = d["enc"]
    dd = (np.diff(c, axis=0) + 32768) % 65536 - 32768
    k = np.arange(ticks)
    th = 0.1 * np.sin(0.05 * k)
    true = np.floor((rates[None] * k[:, None, None] - th[:, None, None]) * 1560 / (2 * math.pi))
    assert np.array_equal(dd.sum(axis=0), true[-1] - true[0])
    assert np.array_equal(c, true.astype(np.int64) & 0xFFFF)
    assert np.all(np.sign(dd.sum(axis=0)) == np.sign(rates))      # direction
    wraps = (np.abs(true[-1] - true[0]) // 65536)
    assert wraps.max() >= 4


# ------------------------------------------------------------------ UWB
ANCHORS = np.array(default_board().anchors_m)
H_TAG = default_board().h_tag_m


def tag_position(st, r=0.04, h=H_TAG):
    """The tag: h along body z above the axle centre (x, y, r)."""
    st = np.asarray(st, dtype=float)
    hs = h * np.sin(st[..., 5])
    return np.stack([st[..., 0] + hs * np.cos(st[..., 2]), st[..., 1] + hs * np.sin(st[..., 2]),
                     r + h * np.cos(st[..., 5])], axis=-1)


def true_ranges(st, r=0.04):
    """(..., 4) tag-anchor distances."""
    return np.linalg.norm(tag_position(st, r)[..., None, :] - ANCHORS, axis=-1)


def _due(d):
    return (d["new"][..., None] >> np.arange(4)) & 1


@pytest.mark.parametrize("profile, sensor, period, phases", [
    # (no random dropout, none of a body-shadowed range either: §5.12)
    ("realistic", {"uwb.dropout_p": 0.0, "uwb.shadow_drop_p": 0.0}, 20, (0, 5, 10, 15)),
    ("realistic", {"uwb.dropout_p": 0.0, "uwb.shadow_drop_p": 0.0, "uwb.rate": 20.0}, 10,
     (0, 2, 5, 7)),
    ("realistic", {"uwb.dropout_p": 0.0, "uwb.shadow_drop_p": 0.0, "uwb.stagger": 0}, 20,
     (0, 0, 0, 0)),
    ("paper", None, 20, (0, 0, 0, 0)),                                # all at once, 10 Hz
])
def test_uwb_period_and_stagger_phases(profile, sensor, period, phases):
    """Anchor j reports on ticks phase_j + m period (phase_j = j period // 4 when staggered)."""
    w = make_world(profile, sensor=sensor, state0=[0.3, -0.4, 0.7, 0, 0, 0, 0, 0, 0])
    d = drive(w, 200)
    due = _due(d)[:, 0]
    for j in range(4):
        assert np.flatnonzero(due[:, j]).tolist() == list(range(phases[j], 200, period)), j
    assert w.view["period_ticks"][0] == period
    assert tuple(w.view["phase_ticks"][0]) == phases
    # between reports the inputs hold the last ranges
    r = d["ranges"][:, 0]
    for k in range(1, 200):
        for j in range(4):
            if not due[k, j]:
                assert r[k, j] == r[k - 1, j]


def test_uwb_paper_ranges_are_exact_distances_from_the_tag():
    """The paper world's ranges: |tag - anchor| with the tag h_tag (EST_TAG_H)
    along body z above the axle centre at the wheel radius (float32 in the inputs)."""
    rng = np.random.default_rng(1)
    n = 50
    st = np.zeros((n, 9))
    st[:, 0:2] = rng.uniform(-5, 5, size=(n, 2))
    st[:, 2] = rng.uniform(-4, 4, n)
    st[:, 5] = rng.uniform(-0.8, 0.8, n)
    for r in (0.04, 0.06):
        w = make_world("paper", n=n, state0=st.T, plant={"r": r})
        d = drive(w, 1)
        assert np.all(d["new"][0] == 0xF)
        want = true_ranges(st, r)
        assert np.allclose(d["ranges"][0], want, rtol=1.2e-7, atol=0)
    # the tag height and the wheel radius both show (not just the axle's position)
    assert np.abs(true_ranges(st, 0.06) - true_ranges(st, 0.04)).max() > 0.005


def _still(n, seed=3):
    """n vehicles held at random poses, and their true ranges."""
    rng = np.random.default_rng(seed)
    st = np.zeros((n, 9))
    st[:, 0:2] = rng.uniform(-5, 5, size=(n, 2))
    st[:, 2] = rng.uniform(-3, 3, n)
    st[:, 5] = rng.uniform(-0.2, 0.2, n)
    return st, true_ranges(st)


def _uwb_run(n, ticks, sensor, seed=3, **kw):
    """Every anchor every tick (uwb.rate 200 Hz, unstaggered), the vehicles held."""
    st, true = _still(n, seed)
    s = dict(UWB_CLEAN, **{"uwb.rate_hz": 200.0, "uwb.stagger": 0}, **sensor)
    w = make_world("realistic", n=n, sensor=s, state0=st.T, **kw)
    d = drive(w, ticks)
    due = _due(d).astype(bool)
    err = np.where(due, d["ranges"] - true[None].astype(np.float32), np.nan)
    return w, d, due, err, true


def test_uwb_noise_sigma_and_gaussian():
    """r = d + N(0, sigma): over 400,000 ranges the std is within 0.2 % of sigma
    (bound 2 %), the mean within 4 sigma / sqrt(N), and 68.27 % fall within 1 sigma
    (a uniform noise of the same std gives 57.7 %)."""
    w, d, due, err, _ = _uwb_run(500, 200, {"uwb.sigma_m": 0.1})
    assert due.all()
    e = err.ravel()
    assert e.std() == pytest.approx(0.1, rel=0.02)
    assert abs(e.mean()) < 4 * 0.1 / math.sqrt(e.size)
    assert np.mean(np.abs(e) < 0.1) == pytest.approx(0.6827, abs=0.005)
    for i in range(0, 500, 97):
        assert w.summary(i)["uwb"]["ranges"] == 800 and w.summary(i)["uwb"]["dropped"] == 0


def test_uwb_per_anchor_bias_uniform_within_bias_max():
    """Per anchor a constant bias U(-b, b) drawn with the unit: every range of an
    anchor is off by its bias; over 8000 anchors the std is b / sqrt(3)
    within 0.5 % (bound 4 %), all within +-b."""
    b = 0.1
    w, d, due, err, _ = _uwb_run(2000, 3, {"uwb.bias_max_m": b})
    bias = w.view["bias_m"]
    assert np.allclose(err, bias[None], rtol=0, atol=2e-6)
    assert np.abs(bias).max() <= b and np.abs(bias).max() > 0.99 * b
    assert bias.std() == pytest.approx(b / math.sqrt(3), rel=0.04)
    assert abs(bias.mean()) < 5 * b / math.sqrt(3 * bias.size)
    assert [w.summary(i)["uwb_anchor_bias_m"] for i in range(3)] == bias[:3].tolist()


def test_uwb_signal_level_bias_is_log_of_the_range():
    """sig_bias_m log10(d / sig_ref_m): 0 at the reference range, negative nearer."""
    w, d, due, err, true = _uwb_run(300, 2, {"uwb.sig_bias_m": 0.05, "uwb.sig_ref_m": 8.0})
    assert np.allclose(err[-1], 0.05 * np.log10(true / 8.0), rtol=0, atol=2e-6)
    assert (true < 8.0).any() and (true > 8.0).any()


def test_uwb_dropout_rate_and_count():
    """A range is missing with probability dropout_p: over 400,000 due ranges the
    rate is within 5 binomial std; the summary counts each."""
    p = 0.02
    w, d, due, err, _ = _uwb_run(500, 200, {"uwb.dropout_p": p})
    miss = ~due
    n = miss.size
    assert abs(miss.mean() - p) < 5 * math.sqrt(p * (1 - p) / n)
    assert sum(w.summary(i)["uwb"]["dropped"] for i in range(500)) == miss.sum()
    assert w.view["st_dropped"].sum() == miss.sum()
    assert w.view["st_ranges"].sum() == due.sum()
    assert np.all(d["corrupt"] == 0)


def test_uwb_outliers_rate_spread_sign_and_mask():
    """A gross outlier U(-outlier_m, +outlier_m) with probability outlier_p: rate
    within 5 binomial std; |error| <= outlier_m; std outlier_m / sqrt(3)
    within 5 % (~4000 outliers: ~0.7 %); half of them each sign; each marked in
    the corrupt mask and counted."""
    p, m = 0.01, 3.0
    w, d, due, err, _ = _uwb_run(500, 200, {"uwb.outlier_p": p, "uwb.outlier_m": m})
    out = ((d["corrupt"][..., None] >> np.arange(4)) & 1).astype(bool)   # the model's mark
    assert np.abs(err[~out]).max() < 2e-6
    assert np.mean(np.abs(err[out]) > 1e-4) > 0.99
    assert abs(out.mean() - p) < 5 * math.sqrt(p * (1 - p) / out.size)
    e = err[out]
    assert np.abs(e).max() <= m + 1e-5
    assert e.std() == pytest.approx(m / math.sqrt(3), rel=0.05)
    assert np.mean(e > 0) == pytest.approx(0.5, abs=5 * 0.5 / math.sqrt(e.size))
    assert w.view["st_outliers"].sum() == out.sum()
    assert w.uwb_corrupted.sum() == out.sum()


def test_uwb_nlos_bursts_positive_exponential_markov():
    """NLOS: per range an anchor enters a burst with probability nlos_p and leaves
    it with 1 / nlos_len (two-state Markov chain): the stationary share
    p / (p + 1 / L), bursts of mean length L, each range in a burst longer by
    Exp(nlos_mean_m) (never shorter). ~20,000 NLOS ranges in ~2000 bursts: the
    share and L within ~3 % (bound 12 %), the mean excess within 0.7 % (bound 5 %).
    The first 100 ticks (~10 L) let the chain forget its start (all clear)."""
    p, L, mean = 0.005, 10.0, 0.3
    w, d, due, err, _ = _uwb_run(500, 600, {"uwb.nlos_p": p, "uwb.nlos_len": L,
                                            "uwb.nlos_mean_m": mean})
    corrupt = ((d["corrupt"][..., None] >> np.arange(4)) & 1).astype(bool)   # in a burst
    assert np.abs(err[~corrupt]).max() < 2e-6
    # only longer (>= 0: an Exp draw below float32's resolution at ~8 m reads 0)
    assert np.all(err[corrupt] >= 0.0) and np.mean(err[corrupt] > 1e-4) > 0.99
    e, nl = err[100:], corrupt[100:]
    assert nl.mean() == pytest.approx(p / (p + 1 / L), rel=0.12)
    starts = (nl[1:] & ~nl[:-1]).sum()
    assert nl[1:].sum() / starts == pytest.approx(L, rel=0.12)
    assert e[nl].mean() == pytest.approx(mean, rel=0.05)
    assert np.median(e[nl]) == pytest.approx(mean * math.log(2), rel=0.08)   # exponential
    assert w.view["st_nlos"].sum() == corrupt.sum()


def test_uwb_ranges_never_negative():
    """Under anchor 0 (d = 2 - r - h_tag = 1.81 m) with an outlier on every range
    U(-3, 3): a share (3 - 1.81) / 6 = 0.198 would be negative; they read 0."""
    n, ticks = 500, 200
    st = np.zeros((n, 9))
    st[:, 0:2] = ANCHORS[0, :2]
    s = dict(UWB_CLEAN, **{"uwb.rate_hz": 200.0, "uwb.stagger": 0, "uwb.outlier_p": 1.0,
                           "uwb.outlier_m": 3.0})
    d = drive(make_world("realistic", n=n, sensor=s, state0=st.T), ticks)
    r0 = d["ranges"][:, :, 0]
    d0 = ANCHORS[0, 2] - 0.04 - H_TAG
    assert r0.min() == 0.0 and np.all(d["ranges"] >= 0.0)
    zero = (r0 == 0.0).mean()
    pz = (3.0 - d0) / 6.0
    assert zero == pytest.approx(pz, abs=5 * math.sqrt(pz * (1 - pz) / r0.size))


def test_uwb_counters_in_the_summary():
    """Every due range is delivered, dropped at random, dropped by a fault or
    dropped while body-shadowed (§5.12); the corrupted ones (NLOS, outlier,
    fault bias, body shadow: a range can be several) are the corrupt-mask bits;
    World.summary and World.uwb_corrupted report them."""
    n, ticks = 60, 300
    st, _ = _still(n)
    s = {"uwb.rate_hz": 200.0, "uwb.nlos_p": 0.02, "uwb.outlier_p": 0.05, "uwb.dropout_p": 0.05}
    w = make_world("realistic", n=n, sensor=s, state0=st.T,
                   faults=["uwb-dropout@0.25+0.125", "uwb-nlos@0.5+0.5:0.5:3"])
    d = drive(w, ticks, release_tick=20)
    bits = lambda m: ((m[..., None] >> np.arange(4)) & 1).sum(axis=(0, -1))   # noqa: E731
    new, corrupt = bits(d["new"]), bits(d["corrupt"])
    for i in range(n):
        u = w.summary(i)["uwb"]
        assert u["ranges"] == new[i]
        assert u["ranges"] + u["dropped"] + u["fault_dropped"] + u["shadow_dropped"] == 4 * ticks
        assert u["fault_dropped"] == 4 * 25                       # 0.125 s, every tick
        assert u["fault_biased"] > 0 and u["nlos"] > 0 and u["outliers"] > 0 and u["dropped"] > 0
        kinds = (u["nlos"], u["outliers"], u["fault_biased"], u["shadowed"])
        assert max(kinds) <= corrupt[i] <= sum(kinds)
    assert (w.view["st_shadowed"] > 0).any() and (w.view["st_shadow_dropped"] > 0).any()
    assert np.array_equal(w.uwb_corrupted, w.view["st_nlos"] + w.view["st_outliers"]
                          + w.view["st_fault_biased"] + w.view["st_shadowed"])


def test_imu_registers_hold_between_samples_below_the_tick_rate():
    """SMPLRT_DIV 9: the part delivers 100 Hz, the board reads it at 200 Hz, so
    every other read returns the same bytes (noise and all: a register holds its
    sample), and the bytes change on the ticks with a new sample."""
    s0 = np.zeros(9)
    s0[5] = 0.2                                     # held still, tilted
    w = make_world("realistic", board=default_board(smplrt_div=9), state0=s0)
    d = drive(w, 200)
    b = d["bursts"]
    same = np.array([b[k] == b[k - 1] for k in range(1, len(b))])
    assert same[1::2].all() or same[0::2].all()
    assert (~same[0::2]).sum() + (~same[1::2]).sum() >= 90      # new samples do differ (noise)
