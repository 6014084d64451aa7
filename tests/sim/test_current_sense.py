"""The world's motor current-sense channels (hil_sim/csrc/twip_motor.c,
docs/model.md §5.13 "Current sensing") against their specification: a
0.2 V/A shunt amplifier about 1.65 V read by the 12-bit 3.3 V ADC, each
channel's gain error and offset drawn per vehicle within their registry
bounds, white noise of isense.noise_lsb, rounding to the LSB and the rails;
the sample is the last substep's current. Then the firmware's drive 2 in the
loop: the flag and the fallback of an invalid reading, and, in the realistic
world, the identified back-EMF constant of a motor 10 % off nominal."""
import math

import numpy as np
import pytest

from hil_sim.world import PAPER_VALUES, PARAMS, resolve
from pytwip.firmware import Firmware, ffi, lib

from twiptest import feed, make_world

QUIET = {"isense.noise_lsb": 0.0}
VREF, FS = 3.3, 4095.0


def vehicle(sensor=None, n=1, seeds=None):
    w = make_world("realistic", n=n, seeds=seeds, sensor={"motor.model": 1, **(sensor or {})})
    return w, ffi.addressof(w.veh, 0)


def raw(v, i_a, wheel=0, z=0.0):
    return lib.twip_sim_adc_isense(v, wheel, i_a, z)


def test_registry_defaults_are_the_documented_board():
    assert PARAMS["isense.gain_v_per_a"].default == 0.2      # 10 mOhm x 20 V/V
    assert PARAMS["isense.zero_v"].default == 1.65           # mid-rail of 3.3 V
    assert PARAMS["isense.gain_err_max"].default == 0.02
    assert PARAMS["isense.offset_max_v"].default == 0.02
    assert PARAMS["isense.noise_lsb"].default == 2.0
    # the paper world has no sensor errors (and its drive does not read them)
    for k in ("isense.gain_err_max", "isense.offset_max_v", "isense.noise_lsb"):
        assert PAPER_VALUES[k] == 0.0


def test_gain_and_offset_are_the_drawn_ones_within_one_lsb():
    world, v = vehicle(QUIET)
    for k in (0, 1):
        g, off = v.is_gain_err[k], v.is_offset_v[k]
        # offset: the zero-current reading is the mid-rail plus the drawn offset
        assert raw(v, 0.0, k) == pytest.approx((1.65 + off) / VREF * FS, abs=0.5)
        # gain: counts per ampere between -4 and +4 A, within the rounding of the ends
        slope = (raw(v, 4.0, k) - raw(v, -4.0, k)) / 8.0
        assert slope == pytest.approx(0.2 * (1.0 + g) / VREF * FS, abs=1.0 / 8.0)
    # the two channels are drawn apart
    assert v.is_gain_err[0] != v.is_gain_err[1]
    assert v.is_offset_v[0] != v.is_offset_v[1]


def test_draws_fill_their_bounds_and_are_per_seed():
    n = 300
    world = make_world("realistic", n=n, sensor={"motor.model": 1})
    g = np.concatenate([world.view["is_gain_err"][:, 0], world.view["is_gain_err"][:, 1]])
    o = np.concatenate([world.view["is_offset_v"][:, 0], world.view["is_offset_v"][:, 1]])
    assert np.all(np.abs(g) <= 0.02) and np.all(np.abs(o) <= 0.02)
    # uniform over +-max: standard deviation max / sqrt(3), within 15 %
    assert g.std() == pytest.approx(0.02 / math.sqrt(3), rel=0.15)
    assert o.std() == pytest.approx(0.02 / math.sqrt(3), rel=0.15)
    # the same seed draws the same channel; a max of 0 draws none
    again = make_world("realistic", n=2, sensor={"motor.model": 1})
    assert list(again.view["is_gain_err"][1]) == list(world.view["is_gain_err"][1])
    exact = make_world("realistic", n=2, sensor={"motor.model": 1, "isense.gain_err_max": 0.0,
                                                   "isense.offset_max_v": 0.0})
    assert not exact.view["is_gain_err"].any() and not exact.view["is_offset_v"].any()


def test_quantisation_is_one_lsb_and_the_rails_clip():
    world, v = vehicle({**QUIET, "isense.gain_err_max": 0.0, "isense.offset_max_v": 0.0})
    lsb_a = VREF / FS / 0.2                          # 4.03 mA per count
    i = np.linspace(-3.0, 3.0, 2001)
    r = np.array([raw(v, x) for x in i])
    exact = (1.65 + 0.2 * i) / VREF * FS
    assert np.max(np.abs(r - exact)) <= 0.5          # rounding to the nearest count
    assert set(np.diff(r)) <= {0, 1}                 # a monotone staircase ...
    assert (r[-1] - r[0]) == pytest.approx(6.0 / lsb_a, abs=1.0)   # ... of 1 LSB steps
    assert raw(v, 20.0) == 4095 and raw(v, -20.0) == 0   # +-8.25 A is the range


def test_noise_is_white_with_its_rms_and_the_sample_is_the_last_substep():
    world, v = vehicle({"isense.gain_err_max": 0.0, "isense.offset_max_v": 0.0})
    inputs = ffi.new("twip_inputs_t[1]")
    n = 4000
    got = np.empty((n, 2))
    for k in range(n):
        v.mot_i_a[0], v.mot_i_a[1] = 1.0, -0.5        # the last substep's currents
        world.sense(k, math.nan, inputs)
        assert inputs[0].adc_cur_valid == 1
        got[k] = inputs[0].adc_cur_raw[0], inputs[0].adc_cur_raw[1]
    mean0 = (1.65 + 0.2 * 1.0) / VREF * FS
    mean1 = (1.65 - 0.2 * 0.5) / VREF * FS
    assert got[:, 0].mean() == pytest.approx(mean0, abs=0.15)
    assert got[:, 1].mean() == pytest.approx(mean1, abs=0.15)
    # 2 LSB rms of noise, plus the rounding's 1/12 LSB^2
    for c in (0, 1):
        assert got[:, c].std() == pytest.approx(math.sqrt(4.0 + 1.0 / 12.0), rel=0.06)
    # white: no correlation from one tick to the next
    x = got[:, 0] - got[:, 0].mean()
    assert abs(np.dot(x[1:], x[:-1]) / np.dot(x, x)) < 0.05


def test_paper_world_delivers_no_conversion():
    world = make_world("paper")
    inputs = ffi.new("twip_inputs_t[1]")
    world.sense(0, math.nan, inputs)
    assert inputs[0].adc_cur_valid == 0


# ------------------------------------------------------------- the firmware's drive 2
def test_firmware_flags_the_fallback_and_counts_invalid_readings():
    fw = Firmware({"IMU_BOOT_REQ": 0})
    assert fw.get_param("MOT_DRIVE") == 2
    out = feed(fw, ticks=3)                       # the board delivers no conversion
    assert out.flags & lib.TWIP_FLAG_CUR_FALLBACK
    assert out.status == lib.TWIP_OK              # not an input error: the fallback is used
    assert fw.raw.mot.n_cur_invalid == 6          # two wheels x three ticks
    assert fw.raw.mot.cur_status[0] == lib.TWIP_ERR_UNAVAILABLE
    # valid zero-current conversions: calibrated after MOT_CUR_CAL_S, then no flag
    fw.inputs.adc_cur_valid = 1
    r0 = round(1.65 / VREF * FS) + 6              # 6 counts (29 mA) above the nominal zero
    fw.inputs.adc_cur_raw[0] = fw.inputs.adc_cur_raw[1] = r0
    ticks = round(fw.get_param("MOT_CUR_CAL_S") * fw.get_param("SYS_RATE_HZ")) + 4
    out = feed(fw, ticks=ticks)
    assert fw.raw.mot.cur_cal == lib.TWIP_MOTOR_CAL_OK
    assert not out.flags & lib.TWIP_FLAG_CUR_FALLBACK
    assert fw.raw.mot.cur_offset_v[0] == pytest.approx(r0 * VREF / FS - 1.65, abs=1e-5)
    # a railed reading: invalid, flagged again
    fw.inputs.adc_cur_raw[0] = 4095
    out = feed(fw, ticks=1)
    assert out.flags & lib.TWIP_FLAG_CUR_FALLBACK
    assert fw.raw.mot.cur_status[0] == lib.TWIP_ERR_INVALID
    # the torque-controlled driver does not look at the channel
    fw0 = Firmware({"IMU_BOOT_REQ": 0, "MOT_DRIVE": 0})
    assert not feed(fw0, ticks=2).flags & lib.TWIP_FLAG_CUR_FALLBACK


KE_NOM = 0.3342091


@pytest.mark.parametrize("seed", [1, 2])
def test_drive_2_finds_the_back_emf_of_a_motor_10_percent_off(seed):
    """A vehicle whose left motor has Kt = Ke 10 % below nominal, the right one
    nominal (R nominal), on the circle for 10 s, the default sensor errors. The
    drive's back-EMF constant (its feed-forward's Ke) ends within 3 % of each
    motor's true one: the sensor's +-2 % gain error enters through R i, and an
    exact sensor leaves about 1 % (the speed's quantisation and the half tick it
    is extrapolated; measured 0.3 .. 1.7 % over seeds 1-6). MOT_DRIVE 1 keeps
    the nominal constant, 11 % above the left motor's."""
    from hil_sim.runner import run_sil

    got = {}

    class Probe(Firmware):
        def step(self):
            lib.twip_step(self._fw, self.inputs, self.outputs)
            m = self._fw.mot
            got["ke"] = (m.id_ke[0], m.id_ke[1])
            got["cal"] = m.cur_cal
            return self.outputs

    sens = {"motor.kt_scale_l": 0.9, "motor.kt_scale_r": 1.0, "motor.r_scale_l": 1.0,
            "motor.r_scale_r": 1.0}
    true = (0.9 * KE_NOM, KE_NOM)
    for drive in (2, 1):
        run_sil(traj="circle", seed=seed, profile="realistic", duration_s=10, link="none",
                params={"MOT_DRIVE": drive}, sensor_overrides=sens, firmware_factory=Probe)
        err = [abs(got["ke"][k] / true[k] - 1.0) for k in (0, 1)]
        if drive == 2:
            assert got["cal"] == lib.TWIP_MOTOR_CAL_OK
            assert max(err) < 0.03, err
        else:
            assert err[0] == pytest.approx(1.0 / 0.9 - 1.0, rel=1e-4)


@pytest.mark.parametrize("seed", [1, 3])
def test_drive_2_delivers_the_requested_current_whatever_the_motors_back_emf(seed):
    """The delivered current against the request, on a vehicle whose left motor
    has Kt = Ke 10 % below nominal (the nominal population otherwise), on the
    circle, t >= 5 s. With the friction feed-forward off (MOT_FF 0) the request is
    tau / (eta Kt); the world's armature current over tick n is the duty of tick
    n - 1's. Feed-forward with the nominal Ke (MOT_DRIVE 1) leaves a current error
    proportional to the wheel's relative speed, (Ke_nom - Ke) w / R: a slope of
    0.0153 A/(rad/s), the negative damping; MOT_DRIVE 2 must leave less than 3 %
    of Ke_nom / R (0.0046 A/(rad/s)): the sensor's +-2 % gain error plus the 1 %
    its identification keeps with an exact sensor. Measured (seeds 1-3): 0.016-0.017
    against 0.0023-0.0028. The backlash is set to 0: with the rotors in the plant
    (docs/model.md §1.8) the gap crossings, where the motor side turns at its own
    speed and not the wheel's, add about 0.009 A/(rad/s) to both drives' slope
    against the wheel's speed (seeds 1-3, 1 deg: 0.024-0.025 and 0.0072-0.0088);
    without them 0.0157-0.0159 and -0.0013 to -0.0019."""
    from hil_sim.plant import PlantParams
    from hil_sim.runner import run_sil

    p = PlantParams()
    fw = Firmware()
    eta, kt, R = fw.get_param("MOT_ETA"), fw.get_param("MOT_KT"), fw.get_param("MOT_R")
    slope = {}
    for drive in (1, 2):
        r = run_sil(traj="circle", seed=seed, profile="realistic", duration_s=15, link="none",
                    params={"MOT_DRIVE": drive, "MOT_FF": 0}, population="nominal",
                    sensor_overrides={"motor.kt_scale_l": 0.9, "motor.backlash_deg": 0.0})
        L = {k: np.asarray(v) for k, v in r.log.items()}
        w_rel = (L["v_mps"] - p.D * L["w_radps"]) / p.r - L["theta_rate_radps"]
        err = L["i_l_a"][1:] - (L["tau_l_nm"] / (eta * kt))[:-1]
        m = L["t_s"][1:] >= 5.0
        A = np.vstack([w_rel[1:][m], np.ones(m.sum())]).T
        slope[drive] = np.linalg.lstsq(A, err[m], rcond=None)[0][0]
    assert slope[1] > 0.8 * 0.1 * KE_NOM / R          # the feed-forward's damping error
    assert abs(slope[2]) < 0.03 * KE_NOM / R, slope   # the current loop's residual
