"""The top-level firmware object: step function, mode machine, safety cut-offs,
determinism and instance independence — driven with hand-made raw inputs."""
import math

import pytest

from pytwip._twip import ffi, lib
from pytwip.firmware import TwipError

# hand-made bursts like a board that configured the MPU-6050 itself (no I2C start-up)
from twiptest import BareFirmware as Firmware
from twiptest import ANCHORS, feed, hold_upright, tilted


def test_idle_outputs_zero_torque_and_flags():
    fw = Firmware()
    out = hold_upright(fw, 100)
    assert out.mode == lib.TWIP_MODE_IDLE
    assert out.tau_left_nm == 0.0 and out.tau_right_nm == 0.0
    assert out.flags & lib.TWIP_FLAG_ATT_VALID
    assert out.flags & lib.TWIP_FLAG_POS_VALID
    assert not out.flags & lib.TWIP_FLAG_ARMED
    st = fw.state()
    assert abs(st["theta_rad"]) < 1e-4
    assert st["x_m"] == pytest.approx(0.0, abs=1e-3) and st["y_m"] == pytest.approx(0.0, abs=1e-3)


def test_arming_rules():
    fw = Firmware()
    with pytest.raises(TwipError) as e:          # no attitude yet
        fw.arm()
    assert e.value.status == lib.TWIP_ERR_STATE
    with pytest.raises(TwipError):
        fw.set_mode("BALANCE")                   # not armed
    feed(fw, tilted(0.6), 200)                   # beyond ARM_MAX_TILT
    with pytest.raises(TwipError):
        fw.arm()
    hold_upright(fw, 400)
    fw.arm()
    assert fw.armed and fw.mode == "IDLE"
    fw.set_mode("MANUAL")                        # the link's joystick mode (needs armed)
    assert fw.mode == "MANUAL"
    with pytest.raises(TwipError):
        fw.set_mode(7)
    fw.set_mode("BALANCE")
    assert fw.mode == "BALANCE"
    fw.disarm()
    assert fw.mode == "IDLE" and not fw.armed


def test_balance_pushes_back_against_tilt():
    fw = Firmware()
    hold_upright(fw, 100)
    feed(fw, tilted(0.1), 300)
    fw.arm()
    fw.set_mode("BALANCE")
    out = feed(fw, tilted(0.1), 1)
    # leaning forward: the wheels must drive forward (positive torque on both wheels
    # pushes the body back by reaction, docs/model.md §1.3: the body feels -tau_v)
    assert out.tau_left_nm > 0 and out.tau_right_nm > 0
    assert out.flags & lib.TWIP_FLAG_ARMED


def test_tip_over_latches_idle():
    fw = Firmware()
    hold_upright(fw, 200)
    fw.arm()
    fw.set_mode("BALANCE")
    tip = fw.get_param("SAFE_TIP_RAD")
    out = feed(fw, tilted(tip + 0.3), 400)
    assert out.mode == lib.TWIP_MODE_IDLE
    assert out.tau_left_nm == 0.0 and out.tau_right_nm == 0.0
    assert out.flags & lib.TWIP_FLAG_TIP_LATCHED
    assert not fw.armed
    with pytest.raises(TwipError):
        fw.set_mode("BALANCE")
    hold_upright(fw, 600)                     # still latched while upright again
    assert fw.outputs.flags & lib.TWIP_FLAG_TIP_LATCHED
    fw.arm()                                  # a deliberate re-arm clears it
    assert not (feed(fw, tilted(0.0), 1).flags & lib.TWIP_FLAG_TIP_LATCHED)


def test_imu_failure_disarms():
    fw = Firmware()
    hold_upright(fw, 200)
    fw.arm()
    fw.set_mode("BALANCE")
    n = int(fw.get_param("SAFE_IMU_FAULT_N"))
    out = feed(fw, tilted(0.0), n, imu_ok=0)
    assert out.flags & lib.TWIP_FLAG_IMU_FAULT
    assert fw.armed                           # tolerated up to n failures
    out = feed(fw, tilted(0.0), 1, imu_ok=0)
    assert not fw.armed and out.mode == lib.TWIP_MODE_IDLE
    assert out.flags & lib.TWIP_FLAG_IMU_FAILSAFE


def test_null_and_backwards_tick():
    """A counter set back is a tick fault (tick.h), not a refused step: the old
    refusal (TWIP_ERR_INVALID, zero torque) left an armed vehicle uncontrolled
    until the counter caught up (issue 16). The firmware's clock goes on."""
    fw = Firmware()
    hold_upright(fw, 10)
    assert lib.twip_step(ffi.NULL, fw.inputs, fw.outputs) == lib.TWIP_ERR_NULL
    assert lib.twip_step(fw.raw, ffi.NULL, fw.outputs) == lib.TWIP_ERR_NULL
    now = fw.raw.tick
    fw.inputs.tick = 3                        # went backwards
    assert lib.twip_step(fw.raw, fw.inputs, fw.outputs) == lib.TWIP_OK
    assert fw.outputs.flags & lib.TWIP_FLAG_TICK_FAULT
    assert not fw.outputs.flags & lib.TWIP_FLAG_INPUT_ERROR
    assert fw.raw.tick == now + 1 and fw.raw.clk.n_back == 1


def test_bad_uwb_range_refused_but_step_runs():
    fw = Firmware()
    hold_upright(fw, 50)
    fw.inputs.tick = fw._k
    fw.inputs.uwb_range_m[2] = float("nan")
    fw.inputs.uwb_new_mask = 0xF
    out = fw.step()
    assert out.flags & lib.TWIP_FLAG_INPUT_ERROR
    assert fw.state()["x_m"] == pytest.approx(0.0, abs=1e-3)


def test_deterministic_and_independent_instances():
    def run(fw, theta):
        hold_upright(fw, 100)
        fw.arm()
        fw.set_mode("BALANCE")
        return [tuple((o.tau_left_nm, o.tau_right_nm)) for o in
                (feed(fw, tilted(theta), 1) for _ in range(50))]
    a, b, c = Firmware(), Firmware(), Firmware()
    # interleave a and c so shared hidden state would show
    ra = run(a, 0.05)
    rc = run(c, -0.05)
    rb = run(b, 0.05)
    assert ra == rb
    assert ra != rc


def test_track_needs_a_position_fix():
    """TRACK is refused until UWB has initialised the position (EST_INIT_FIXES = 3
    agreeing fixes: one fix is not enough, see estimator.h); BALANCE is not."""
    fw2 = Firmware()
    inp = fw2.inputs
    for k in range(50):                               # never any UWB range
        inp.tick = k
        inp.imu_ok = 1
        fw2.set_imu_burst(tilted(0.0))
        inp.uwb_new_mask = 0
        fw2.step()
    fw2._k = 50
    assert not fw2.outputs.flags & lib.TWIP_FLAG_POS_VALID
    fw2.arm()
    assert lib.twip_mode_check(fw2.raw, lib.TWIP_MODE_TRACK) == lib.TWIP_REASON_NO_POSITION
    with pytest.raises(TwipError):
        fw2.set_mode("TRACK")
    fw2.set_mode("BALANCE")                           # balancing in place needs no position
    assert fw2.get_param("EST_INIT_FIXES") == 3
    for _ in range(2):                                # one, then two fixes: not confirmed yet
        feed(fw2, tilted(0.0), 1, uwb_every=1)
        assert not fw2.outputs.flags & lib.TWIP_FLAG_POS_VALID
        assert lib.twip_mode_check(fw2.raw, lib.TWIP_MODE_TRACK) == lib.TWIP_REASON_NO_POSITION
    feed(fw2, tilted(0.0), 1, uwb_every=1)            # the third agreeing fix
    assert fw2.outputs.flags & lib.TWIP_FLAG_POS_VALID
    fw2.set_mode("TRACK")
    assert fw2.mode == "TRACK"


def test_uwb_range_offsets_measured_at_the_stand():
    """Disarmed at the surveyed stand, the firmware averages each anchor's
    (range - expected range) inside UWB_CAL_GATE, subtracts it from every later
    range, stops measuring once armed, and starts again when the stand moves."""
    fw = Firmware({"IMU_BOOT_REQ": 0, "UWB_CAL_X": 1.0, "UWB_CAL_Y": -2.0, "UWB_CAL_EN": 1})
    biases = [0.08, -0.05, 0.0, 0.03]
    stand = (1.0, -2.0, 0.04 + 0.15)          # upright: tag at r + h above the stand
    inp = fw.inputs
    for k in range(200):
        inp.tick = k
        inp.imu_ok = 1
        fw.set_imu_burst(tilted(0.0))
        inp.uwb_new_mask = 0xF if k % 20 == 0 else 0
        for i, a in enumerate(ANCHORS):
            inp.uwb_range_m[i] = math.dist(stand, a) + biases[i] + (3.0 if (k == 100 and i == 2) else 0.0)
        fw.step()
    fw._k = 200
    got = list(fw.raw.uwb_bias_m)
    assert got == pytest.approx(biases, abs=1e-4)            # the 3 m outlier was gated out
    assert list(fw.raw.uwb_cal_n) == [10, 10, 9, 10]
    st = fw.state()
    assert (st["x_m"], st["y_m"]) == pytest.approx((1.0, -2.0), abs=2e-3)   # corrected ranges
    fw.arm()
    n_before = list(fw.raw.uwb_cal_n)
    feed(fw, tilted(0.0), 40, pos=stand)                      # armed: no more averaging
    assert list(fw.raw.uwb_cal_n) == n_before
    fw.disarm()
    fw.set_param("UWB_CAL_X", 2.0)                            # stand moved: measure again
    assert list(fw.raw.uwb_cal_n) == [0, 0, 0, 0] and list(fw.raw.uwb_bias_m) == [0.0] * 4
    with pytest.raises(TwipError):
        fw.set_param("UWB_CAL_GATE", float("nan"))


def test_uwb_stand_calibration_off_by_default():
    fw = Firmware({"IMU_BOOT_REQ": 0})
    feed(fw, tilted(0.0), 100)
    assert list(fw.raw.uwb_cal_n) == [0, 0, 0, 0]


def test_arming_waits_for_uwb_cal_n_ranges_of_every_anchor():
    """UWB_CAL_N: arming is refused (TWIP_REASON_UWB_NOT_CALIBRATED; the calibration
    runs only while disarmed at the stand) until the stand's calibration has that
    many ranges of every anchor; with the calibration off, or UWB_CAL_N = 0, arming
    does not wait."""
    assert lib.TWIP_REASON_UWB_NOT_CALIBRATED == 16
    fw = Firmware({"IMU_BOOT_REQ": 0, "UWB_CAL_X": 1.0, "UWB_CAL_Y": -2.0, "UWB_CAL_EN": 1,
                   "UWB_CAL_N": 12})
    stand = (1.0, -2.0, 0.04 + 0.15)
    inp = fw.inputs

    def ranges(k0, k1, mask_of=lambda k: 0xF):
        for k in range(k0, k1):
            inp.tick = k
            inp.imu_ok = 1
            fw.set_imu_burst(tilted(0.0))
            inp.uwb_new_mask = mask_of(k) if k % 20 == 0 else 0
            for i, a in enumerate(ANCHORS):
                inp.uwb_range_m[i] = math.dist(stand, a)
            fw.step()
        fw._k = k1

    # anchor 3 reports every other period: 12 ranges on A0..A2, 6 on A3 at k = 220
    ranges(0, 221, lambda k: 0x7 | (0x8 if k % 40 == 0 else 0))
    assert list(fw.raw.uwb_cal_n) == [12, 12, 12, 6]
    assert fw.outputs.flags & lib.TWIP_FLAG_POS_VALID
    assert lib.twip_arm_check(fw.raw) == lib.TWIP_REASON_UWB_NOT_CALIBRATED
    with pytest.raises(TwipError):
        fw.arm()
    ranges(221, 221 + 20 * 6)                             # all four, six periods more
    assert min(fw.raw.uwb_cal_n) == 12
    assert lib.twip_arm_check(fw.raw) == lib.TWIP_REASON_NONE
    fw.arm()
    fw.set_mode("TRACK")
    assert fw.mode == "TRACK"
    # no minimum, or no calibration: arming needs nothing of the ranges
    for extra in ({"UWB_CAL_N": 0}, {"UWB_CAL_EN": 0}):
        f2 = Firmware({"IMU_BOOT_REQ": 0, "UWB_CAL_X": 1.0, "UWB_CAL_Y": -2.0, "UWB_CAL_EN": 1,
                       "UWB_CAL_N": 12, **extra})
        feed(f2, tilted(0.0), 21)
        assert lib.twip_arm_check(f2.raw) == lib.TWIP_REASON_NONE, extra
    with pytest.raises(TwipError):
        fw.set_param("UWB_CAL_N", 10001)


def test_the_realistic_rig_holds_the_vehicle_for_its_uwb_calibration():
    """The realistic stand asks for UWB_CAL_N = 150 and holds long enough for them at
    the world's ranging rate (hil_sim.rig); the paper's stand asks for none and keeps
    the 1 s hold; a run's firmware has them all when it is armed and released."""
    from hil_sim import rig
    from hil_sim.runner import run_sil
    s = rig.make_stand("circle", "2S-B", profile="realistic")
    assert s.params()["UWB_CAL_N"] == 150
    assert s.hold_s == pytest.approx(rig.UWB_CAL_SPARE * 150 / 10.0 + rig.CAL_MARGIN_S)
    s5 = rig.make_stand("circle", "2S-B", profile="realistic", sensor={"uwb.rate_hz": 20.0})
    assert s5.hold_s == pytest.approx(rig.UWB_CAL_SPARE * 150 / 20.0 + rig.CAL_MARGIN_S)
    s0 = rig.make_stand("circle", "2S-B", profile="realistic", params={"UWB_CAL_N": 0})
    assert s0.hold_s == rig.HOLD_S and s0.params()["UWB_CAL_N"] == 0
    p = rig.make_stand("circle", "2S-B", profile="paper")
    assert "UWB_CAL_N" not in p.params() and p.hold_s == rig.HOLD_S
    fws = []

    def factory(*a, **k):
        fws.append(Firmware(*a, **k))
        return fws[-1]

    r = run_sil("circle", profile="realistic", link="none", duration_s=2.0,
                firmware_factory=factory)
    assert r.summary["hold_s"] == pytest.approx(s.hold_s, abs=0.01)
    assert min(fws[-1].raw.uwb_cal_n) >= 150 and fws[-1].mode == "TRACK"
