"""Tests of the sensor synthesis (hil_sim/sensors.py) and actuators."""
import math

import numpy as np
import pytest

from hil_sim.actuators import IdealActuators, make_actuators
from hil_sim.plant import ITHETA, Plant, PlantParams
from hil_sim.sensors import (UWB_ANCHORS_DEFAULT, PaperEncoders, PaperImu, PaperUwb,
                             SensorFrame, body_angular_velocity, body_point_position,
                             body_rotation, decode_mpu6050, encode_mpu6050, make_sensors,
                             specific_force_body)

P0 = PlantParams()
ZERO9 = (0.0,) * 9
ZERO_ACC = (0.0, 0.0, 0.0)


def _state(**kw):
    names = ("x", "y", "delta", "v", "w", "theta", "theta_rate", "phi_l", "phi_r")
    return tuple(float(kw.get(n, 0.0)) for n in names)


def _hex(b):
    return b.hex(" ")


# ------------------------------------------------------------------ MPU-6050 bytes
def test_imu_bytes_upright_at_rest():
    # az = 9.8 / 9.80665 * 8192 = 8186.44 -> 8186 = 0x1FFA
    # temp (25 - 36.53) * 340 = -3920.2 -> -3920 = 0xF0B0
    raw = PaperImu(P0).sample(0, ZERO9, ZERO_ACC)
    assert _hex(raw) == "00 00 00 00 1f fa f0 b0 00 00 00 00 00 00"


def test_imu_bytes_tilted_static():
    # theta = 0.2, held static: f = (-9.8 sin 0.2, 0, 9.8 cos 0.2)
    # ax = -1626.40 -> -1626 = 0xF9A6 ; az = 8023.26 -> 8023 = 0x1F57
    raw = PaperImu(P0).sample(0, _state(theta=0.2), ZERO_ACC)
    assert _hex(raw) == "f9 a6 00 00 1f 57 f0 b0 00 00 00 00 00 00"


def test_imu_bytes_gyro_and_fs_sel():
    # w = 1 rad/s upright: gyro z = 57.2958 deg/s * 65.5 = 3752.87 -> 3753 = 0x0EA9
    # theta_rate = -2 rad/s: gyro y = -7505.75 -> -7506 = 0xE2AE
    raw = PaperImu(P0, h_imu_m=0.0).sample(0, _state(w=1.0, theta_rate=-2.0), ZERO_ACC)
    # h = 0: no centripetal term on the axle point, so accel is gravity only
    assert _hex(raw) == "00 00 00 00 1f fa f0 b0 00 00 e2 ae 0e a9"
    # +-2 g: az = 9.8/9.80665*16384 = 16372.89 -> 16373 = 0x3FF5 ; +-250 dps: z = 7505.75 -> 7506
    raw = PaperImu(P0, h_imu_m=0.0, accel_fs_sel=0, gyro_fs_sel=0).sample(
        0, _state(w=1.0), ZERO_ACC)
    assert _hex(raw) == "00 00 00 00 3f f5 f0 b0 00 00 00 00 1d 52"


def test_imu_bytes_saturation():
    # theta_rate = +-10 rad/s = 573 deg/s > 500 -> +32767 / -32768 ;
    # v_dot = 50 m/s^2 (5.1 g > 4 g) -> ax = +32767
    imu = PaperImu(P0, h_imu_m=0.0)
    raw = imu.sample(0, _state(theta_rate=10.0), (50.0, 0.0, 0.0))
    assert _hex(raw) == "7f ff 00 00 1f fa f0 b0 00 00 7f ff 00 00"
    raw = imu.sample(0, _state(theta_rate=-10.0), (-50.0, 0.0, 0.0))
    assert _hex(raw) == "80 00 00 00 1f fa f0 b0 00 00 80 00 00 00"


def test_encode_rounding_and_decode_roundtrip():
    k = 8192.0 / 9.80665
    # exactly 2.5 LSB and -2.5 LSB round away from zero; 2.49 -> 2
    raw = encode_mpu6050((2.5 / k, -2.5 / k, 2.49 / k), (0.0, 0.0, 0.0))
    assert _hex(raw[:6]) == "00 03 ff fd 00 02"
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


def test_specific_force_at_rest_tilted_reads_gravity():
    for th in (-0.7, -0.2, 0.0, 0.3, 1.2):
        f = specific_force_body(_state(theta=th), ZERO_ACC, 0.1, 9.8)
        assert f == pytest.approx((-9.8 * math.sin(th), 0.0, 9.8 * math.cos(th)), abs=1e-15)


def test_spinning_in_place_tilted_centripetal_by_hand():
    # v = 0, constant w, constant tilt: the point circles the vertical axis at
    # radius h sin(theta); centripetal h sin(th) w^2 toward the axis.
    th, w, h, g = 0.3, 2.0, 0.1, 9.8
    f = specific_force_body(_state(theta=th, w=w), ZERO_ACC, h, g)
    a_c = h * math.sin(th) * w * w
    # body x = (cos th, 0, -sin th) in the heading frame, body z = (sin th, 0, cos th)
    assert f[0] == pytest.approx(-a_c * math.cos(th) - g * math.sin(th), rel=1e-14)
    assert f[1] == pytest.approx(0.0, abs=1e-15)
    assert f[2] == pytest.approx(-a_c * math.sin(th) + g * math.cos(th), rel=1e-14)


def _fd_case():
    """Simulate a tilted, moving, turning, accelerating plant; return the
    trajectory of the mount point and rotation around a centre sample."""
    s0 = {"x": 0.4, "y": -0.3, "delta": 0.7, "v": 0.8, "w": 1.5, "theta": 0.3,
          "theta_rate": 1.0}
    tau_l, tau_r = 0.04, 0.09
    plant = Plant(P0, s0, substeps=10)
    dt, n_half, h_imu = 1e-4, 10, 0.1
    states = [plant.state]
    for _ in range(2 * n_half):
        states.append(plant.step(tau_l, tau_r, dt))
    return plant, states, n_half, n_half * dt, tau_l, tau_r, h_imu


def test_mount_point_specific_force_vs_finite_difference():
    plant, states, c, h, tl, tr, h_imu = _fd_case()
    pm = np.array(body_point_position(states[0], h_imu, P0.r))
    p0 = np.array(body_point_position(states[c], h_imu, P0.r))
    pp = np.array(body_point_position(states[2 * c], h_imu, P0.r))
    a_world = (pp - 2 * p0 + pm) / h ** 2
    R = np.array(body_rotation(states[c][2], states[c][ITHETA]))
    f_fd = R.T @ (a_world - np.array([0.0, 0.0, -P0.g]))
    acc = plant.accelerations(states[c], tl, tr)
    f = np.array(specific_force_body(states[c], acc, h_imu, P0.g))
    assert np.max(np.abs(f - f_fd)) < 2e-4, (f, f_fd)
    # the dynamic part is far bigger than the tolerance, in every axis, so a
    # missing or wrong term (e.g. the 2 w thd cos term, ~0.26 m/s^2) fails
    f_static = np.array(specific_force_body(states[c][:3] + (0.0, 0.0) + states[c][5:6]
                                            + (0.0,) + states[c][7:], ZERO_ACC, h_imu, P0.g))
    assert np.min(np.abs(f - f_static)) > 0.1
    assert 2 * 1.5 * 1.0 * math.cos(0.3) * h_imu > 100 * 2e-4


def test_gyro_is_body_angular_velocity_vs_finite_difference():
    plant, states, c, _, *_ = _fd_case()
    h = 1e-4                             # one sim step either side
    Rm = np.array(body_rotation(states[c - 1][2], states[c - 1][ITHETA]))
    R0 = np.array(body_rotation(states[c][2], states[c][ITHETA]))
    Rp = np.array(body_rotation(states[c + 1][2], states[c + 1][ITHETA]))
    S = R0.T @ (Rp - Rm) / (2 * h)       # skew(Omega_body)
    omega_fd = np.array([S[2, 1], S[0, 2], S[1, 0]])
    omega = np.array(body_angular_velocity(states[c]))
    assert np.max(np.abs(omega - omega_fd)) < 2e-6
    assert np.max(np.abs(S + S.T)) < 2e-6
    # gyro bytes: Omega * 180/pi * 65.5, rounded
    raw = PaperImu(P0).sample(0, states[c], plant.accelerations(states[c], 0.0, 0.0))
    r = decode_mpu6050(raw)
    assert r.raw[4:7] == tuple(int(round(x * 180 / math.pi * 65.5)) for x in omega)


def test_rotation_convention():
    # theta > 0 leans forward: body z tips toward +X (heading 0) / toward +Y (heading pi/2)
    R = np.array(body_rotation(0.0, 0.2))
    assert R @ np.array([0, 0, 1.0]) == pytest.approx([math.sin(0.2), 0, math.cos(0.2)])
    R = np.array(body_rotation(math.pi / 2, 0.2))
    assert R @ np.array([0, 0, 1.0]) == pytest.approx([0, math.sin(0.2), math.cos(0.2)])
    assert R @ np.array([0, 1.0, 0]) == pytest.approx([-1, 0, 0])


# ------------------------------------------------------------------ encoders
def test_encoder_counts_by_hand():
    enc = PaperEncoders()
    assert enc.sample(0, ZERO9) == (0, 0)
    # phi_rel = -theta = -0.2: floor(-0.2*1560/2pi) = floor(-49.66) = -50 -> 65486
    assert enc.sample(0, _state(theta=0.2)) == (65486, 65486)
    # half a count past 100 revolutions: 156000 -> 156000 - 2*65536 = 24928
    phi = 2 * math.pi * (100 + 0.5 / 1560)
    assert enc.sample(0, _state(phi_l=phi, phi_r=-phi)) == (24928, 65536 * 3 - 156001)
    # the body pitch is taken out: phi = theta leaves the count at zero
    assert enc.sample(0, _state(theta=0.3, phi_l=0.3, phi_r=0.3 + 2 * math.pi)) == (0, 1560)
    with pytest.raises(ValueError):
        PaperEncoders(cpr=0)


def test_encoder_wrap_over_many_revolutions_decodes_with_int16_difference():
    """Roll forward for many wheel revolutions; firmware-style wrap-safe
    differencing of the 16-bit counters recovers the exact unwrapped count."""
    # kinematic roll (v = 2 m/s, w = 0.5 rad/s, upright): advance the wheel angles
    state = list(ZERO9)
    enc = PaperEncoders()
    last = enc.sample(0, state)
    start = enc.counts(state)
    acc_counts = [0, 0]
    wraps = 0
    for tick in range(1, 30001):
        state[7] = (2.0 - 0.17 * 0.5) / 0.04 * (tick * 1e-3)
        state[8] = (2.0 + 0.17 * 0.5) / 0.04 * (tick * 1e-3)
        cur = enc.sample(tick, state)
        for i in range(2):
            d = (cur[i] - last[i]) & 0xFFFF
            d = d - 65536 if d >= 32768 else d
            acc_counts[i] += d
            wraps += cur[i] < last[i]
        last = cur
    end = enc.counts(state)
    assert acc_counts == [end[0] - start[0], end[1] - start[1]]
    # by hand: 30 s at (2 -+ 0.085)/0.04 rad/s = 1436.25 / 1563.75 rad
    # = 356594 / 388250 counts, 5 wraps of the 16-bit counter each
    assert end == (356594, 388250)
    assert wraps == 10


# ------------------------------------------------------------------ UWB
def test_uwb_ranges_are_euclidean_distances():
    uwb = PaperUwb(P0)
    s = _state(x=1.2, y=-0.7, delta=2.0, theta=0.25)
    h = 0.15
    tag = (1.2 + h * math.sin(0.25) * math.cos(2.0), -0.7 + h * math.sin(0.25) * math.sin(2.0),
           0.04 + h * math.cos(0.25))
    assert uwb.tag_position(s) == pytest.approx(tag, abs=1e-15)
    out = uwb.sample(0, s)
    assert out.new_mask == 0b1111
    for a, rng in zip(((6, 6, 2.0), (-6, 6, 2.5), (-6, -6, 2.0), (6, -6, 2.5)), out.ranges_m):
        assert rng == pytest.approx(math.dist(a, tag), rel=1e-15)
    assert UWB_ANCHORS_DEFAULT == ((6.0, 6.0, 2.0), (-6.0, 6.0, 2.5), (-6.0, -6.0, 2.0),
                                   (6.0, -6.0, 2.5))


def test_uwb_configurable_anchors_and_tag_height():
    uwb = PaperUwb(P0, anchors_m=[(0, 0, 3.0), (3, 4, 0.04)], h_tag_m=0.0)
    out = uwb.sample(0, ZERO9)
    assert out.ranges_m == pytest.approx((2.96, 5.0), rel=1e-15)
    assert out.new_mask == 0b11


def test_uwb_rate_and_new_flags():
    uwb = PaperUwb.at_rate(10.0, 1000.0, params=P0)
    assert uwb.period_ticks == 100
    first = uwb.sample(0, ZERO9)
    assert first.new_mask == 0xF
    moved = _state(x=1.0)
    for tick in range(1, 100):
        out = uwb.sample(tick, moved)
        assert out.new_mask == 0 and out.ranges_m == first.ranges_m   # held
    out = uwb.sample(100, moved)
    assert out.new_mask == 0xF and out.ranges_m != first.ranges_m
    assert out.ranges_m == uwb.true_ranges(moved)
    with pytest.raises(ValueError):
        PaperUwb.at_rate(3.0, 1000.0)
    with pytest.raises(ValueError):
        uwb.sample(-1, ZERO9)


def test_uwb_staggered_phases_and_nan_before_first():
    uwb = PaperUwb(P0, period_ticks=100, phase_ticks=(0, 25, 50, 75))
    masks = {t: uwb.sample(t, ZERO9).new_mask for t in range(0, 200)}
    assert {t: m for t, m in masks.items() if m} == {0: 1, 25: 2, 50: 4, 75: 8,
                                                     100: 1, 125: 2, 150: 4, 175: 8}
    uwb = PaperUwb(P0, period_ticks=100, phase_ticks=5)
    out = uwb.sample(3, ZERO9)
    assert out.new_mask == 0 and all(math.isnan(r) for r in out.ranges_m)
    assert uwb.sample(5, ZERO9).new_mask == 0xF
    uwb.reset(1)
    assert all(math.isnan(r) for r in uwb.sample(6, ZERO9).ranges_m)
    with pytest.raises(ValueError):
        PaperUwb(P0, phase_ticks=(0, 1))
    with pytest.raises(ValueError):
        PaperUwb(P0, anchors_m=[(0, 0)])
    with pytest.raises(ValueError):
        PaperUwb(P0, anchors_m=[(0, 0, float("nan"))])


# ------------------------------------------------------------------ suite and actuators
def test_sensor_suite_paper_profile_closed_with_plant():
    suite = make_sensors("paper", P0)
    suite.reset(42)
    plant = Plant(P0, {"theta": 0.05, "v": 0.3, "w": 0.2})
    n_uwb = 0
    for tick in range(250):
        fr = suite.sample(tick, plant.state, plant.accelerations())
        assert isinstance(fr, SensorFrame) and len(fr.imu_raw) == 14
        n_uwb += fr.uwb_new_mask == 0xF
        plant.step(0.0, 0.0, 1e-3)
    assert n_uwb == 3     # ticks 0, 100, 200
    with pytest.raises(NotImplementedError):
        make_sensors("realistic")
    with pytest.raises(ValueError):
        make_sensors("nope")


def test_ideal_actuators():
    act = IdealActuators()
    assert act.apply(0, 0.3, -5.0) == (0.3, -5.0)
    act = make_actuators("paper", tau_max_nm=1.0)
    assert act.apply(0, 0.3, -5.0) == (0.3, -1.0) and act.saturated
    assert act.apply(1, 0.3, 0.9) == (0.3, 0.9) and not act.saturated
    with pytest.raises(ValueError):
        act.apply(2, float("nan"), 0.0)
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError):
            IdealActuators(bad)


def test_fast_imu_path_equals_reference_encoder():
    import random
    rng = random.Random(7)
    for fs in ((0, 0), (1, 1), (2, 3), (3, 2)):
        imu = PaperImu(P0, accel_fs_sel=fs[0], gyro_fs_sel=fs[1], temp_c=31.0)
        for _ in range(300):
            s = tuple(rng.uniform(-3, 3) for _ in range(9))
            acc = tuple(rng.uniform(-30, 30) for _ in range(3))
            f, w = imu.truth(s, acc)
            assert imu.sample(0, s, acc) == encode_mpu6050(f, w, 31.0, *fs)
