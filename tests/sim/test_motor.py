"""The world's gearmotor, H-bridge and battery (hil_sim/csrc/twip_motor.c,
docs/model.md "Gearmotor, H-bridge and battery") against their specification:
the Pololu 37D 30:1 datasheet figures at 12 V, the torque-speed line, the
backlash dead zone, the battery's sag and charge, the driver's current limit and
the H-bridge's dead time; and the firmware's motor drive (firmware/src/motor.c)
as the inverse of the world's motor with the nominal constants."""
import math

import numpy as np
import pytest

from hil_sim.world import PAPER_VALUES, motor_constants, resolve
from pytwip.firmware import Firmware, ffi, lib

from twiptest import make_world

GEAR = {"motor.model": 1}
STALL_NM, STALL_A, FREE_RADPS = 1.37, 5.5, 34.6      # Pololu 37D 30:1 at 12 V


def vehicle(sensor=None, **kw):
    """A gearmotor world and a pointer to its vehicle 0: keep the world (the first
    value) alive as long as the pointer is used, it owns the memory."""
    w = make_world("realistic", sensor={**GEAR, **(sensor or {})}, **kw)
    return w, ffi.addressof(w.veh, 0)


def torque(v, duty_eff, v_bus, w, wheel=0):
    i = ffi.new("double *")
    t = lib.twip_sim_motor_torque(v, wheel, duty_eff, v_bus, w, i)
    return t, i[0]


def free_speed(v, duty_eff=1.0, v_bus=12.0):
    """The speed where the shaft torque is 0 (bisection on the world's motor)."""
    lo, hi = 1.0, 200.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if torque(v, duty_eff, v_bus, mid)[0] > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_datasheet_stall_torque_current_and_free_run_within_2_percent():
    world, v = vehicle()
    t, i = torque(v, 1.0, 12.0, 0.0)
    assert t == pytest.approx(STALL_NM, rel=0.02)
    assert i == pytest.approx(STALL_A, rel=0.02)
    assert free_speed(v) == pytest.approx(FREE_RADPS, rel=0.02)
    # and the free-run current: the friction the derivation put there
    _, i0 = torque(v, 1.0, 12.0, free_speed(v))
    assert i0 == pytest.approx(0.2, rel=0.02)


def test_constants_derivation_is_the_documented_one():
    c = motor_constants(resolve("realistic", 1, sensor=GEAR), 0)
    R = 12.0 / 5.5
    ke = (12.0 - 0.2 * R) / 34.6
    assert c["r_ohm"] == pytest.approx(R)
    assert c["ke_vs_per_rad"] == pytest.approx(ke) == c["kt_nm_per_a"]
    assert c["eta"] == pytest.approx(1.37 / (ke * (5.5 - 0.5 * 0.2)))
    assert c["tc_nm"] + c["b_nms_per_rad"] * 34.6 == pytest.approx(c["eta"] * ke * 0.2)
    # the firmware's nominal constants are the same numbers (float32)
    fw = Firmware()
    for name, key in (("MOT_KT", "kt_nm_per_a"), ("MOT_KE", "ke_vs_per_rad"), ("MOT_R", "r_ohm"),
                      ("MOT_ETA", "eta"), ("MOT_TC", "tc_nm"), ("MOT_B", "b_nms_per_rad")):
        assert fw.get_param(name) == pytest.approx(c[key], rel=1e-6), name


@pytest.mark.parametrize("duty", [0.25, 0.5, 0.75, 1.0])
def test_torque_speed_line_is_linear_between_stall_and_free_run(duty):
    world, v = vehicle()
    c = motor_constants(resolve("realistic", 1, sensor=GEAR), 0)
    slope = c["eta"] * c["kt_nm_per_a"] * c["ke_vs_per_rad"] / c["r_ohm"] + c["b_nms_per_rad"]
    # the stall end: the duty's share of the stall torque (less the Coulomb friction)
    t0 = torque(v, duty, 12.0, 0.0)[0]
    assert t0 == pytest.approx(duty * (STALL_NM + c["tc_nm"]) - c["tc_nm"], rel=1e-6)
    # the free-run end: where that line, less Tc, reaches 0
    wf = free_speed(v, duty)
    assert wf == pytest.approx((duty * (STALL_NM + c["tc_nm"]) - c["tc_nm"]) / slope, rel=1e-6)
    ws = np.linspace(1.0, wf, 12)          # outside the stick band, up to free run
    ts = np.array([torque(v, duty, 12.0, w)[0] for w in ws])
    a, b = np.polyfit(ws, ts, 1)
    assert np.max(np.abs(ts - (a * ws + b))) < 1e-9          # a straight line
    # its slope: the back-EMF's and the viscous friction's, the same at every duty
    assert -a == pytest.approx(slope, rel=1e-9)


def test_per_wheel_kt_and_r_scales():
    world, v = vehicle({"motor.kt_scale_r": 1.1, "motor.r_scale_r": 0.9})
    tl, il = torque(v, 1.0, 12.0, 0.0, wheel=0)
    tr, ir = torque(v, 1.0, 12.0, 0.0, wheel=1)
    assert ir == pytest.approx(il / 0.9)
    assert tr + 0.0 == pytest.approx((tl + v.mot_tc_nm) * 1.1 / 0.9 - v.mot_tc_nm)


def test_current_limit_clips_the_current_and_so_the_torque():
    world, v = vehicle({"hbridge.i_max_a": 3.0})
    t, i = torque(v, 1.0, 12.0, 0.0)
    assert i == 3.0
    assert t == pytest.approx(v.mot_eta * v.mot_kt[0] * 3.0 - v.mot_tc_nm)
    t, i = torque(v, -1.0, 12.0, 0.0)
    assert i == -3.0
    # in the world's step too (counted)
    w, v = vehicle({"hbridge.i_max_a": 3.0, "motor.backlash_deg": 0.0})
    v.duty_eff[0] = v.duty_eff[1] = 1.0
    tau = ffi.new("double[2]")
    lib.twip_sim_motor_step(v, 0.005, tau)
    assert v.mot_i_a[0] == 3.0 and v.n_i_limited == 2


def test_hbridge_dead_time_and_minimum_duty():
    world, v = vehicle({"hbridge.f_pwm_hz": 20000.0, "hbridge.t_dead_s": 1e-6,
                    "hbridge.duty_min": 0.01})
    assert lib.twip_sim_hbridge(v, 0.5) == pytest.approx(0.5 - 0.02)
    assert lib.twip_sim_hbridge(v, -0.5) == pytest.approx(-0.48)
    assert lib.twip_sim_hbridge(v, 1.7) == pytest.approx(0.98)        # |duty| <= 1
    assert lib.twip_sim_hbridge(v, 0.009) == 0.0                      # below the minimum
    assert lib.twip_sim_hbridge(v, 0.015) == 0.0                      # eaten by the dead time
    assert lib.twip_sim_hbridge(v, float("nan")) == 0.0
    world, v = vehicle({"hbridge.t_dead_s": 0.0, "hbridge.duty_min": 0.0})
    assert lib.twip_sim_hbridge(v, 0.5) == 0.5


def test_battery_ocv_sag_under_load_and_charge():
    assert lib.twip_sim_batt_ocv_cell(1.0) == pytest.approx(4.20)
    assert lib.twip_sim_batt_ocv_cell(0.2) == pytest.approx(3.73)
    assert lib.twip_sim_batt_ocv_cell(0.25) == pytest.approx(0.5 * (3.73 + 3.77))
    socs = np.linspace(0, 1, 41)
    assert np.all(np.diff([lib.twip_sim_batt_ocv_cell(s) for s in socs]) > 0)   # monotonic
    w, v = vehicle({"motor.backlash_deg": 0.0, "batt.soc": 0.5, "batt.r_int_ohm": 0.05,
                    "batt.i_aux_a": 0.0})
    e = 3 * lib.twip_sim_batt_ocv_cell(0.5)
    assert v.batt_v == pytest.approx(e)                               # at rest: the OCV
    v.duty_eff[0] = v.duty_eff[1] = 1.0                               # both at stall
    tau = ffi.new("double[2]")
    lib.twip_sim_motor_step(v, 0.005, tau)
    i_total = v.mot_i_a[0] + v.mot_i_a[1]
    assert v.batt_v == pytest.approx(e - 0.05 * i_total, rel=1e-12)   # sag R_int I
    assert v.mot_i_a[0] == pytest.approx(v.batt_v / v.mot_r[0], rel=1e-12)   # at the sagged V
    assert v.batt_i_a == pytest.approx(i_total)
    assert v.min_batt_v == pytest.approx(v.batt_v)
    # the charge drawn: soc falls by I h / capacity
    soc0 = v.batt_soc
    for _ in range(199):
        lib.twip_sim_motor_step(v, 0.005, tau)
    # (the current falls a little with the charge: within 1e-3)
    assert v.charge_used_as == pytest.approx(200 * 0.005 * i_total, rel=1e-3)
    assert soc0 - v.batt_soc == pytest.approx(199 * 0.005 * i_total / (3600 * 2.2), rel=1e-3)
    assert v.charge_used_as / 3600 / 2.2 == pytest.approx(0.5 - v.batt_soc, rel=1e-9)
    # a lower charge: a lower open-circuit and terminal voltage, a lower stall torque
    _, v20 = vehicle({"batt.soc": 0.2})
    assert v20.batt_v == pytest.approx(3 * 3.73)


def test_backlash_is_a_dead_zone_on_a_reversal():
    """Wheel held still (the state stays 0): a forward drive passes at once (the
    gap starts closed on the forward flank); on reversal the torque is 0 until the
    motor side has crossed the whole gap, then the reverse torque passes."""
    w, v = vehicle({"motor.backlash_deg": 2.0})
    tau = ffi.new("double[2]")
    h = 0.001
    v.duty_eff[0] = v.duty_eff[1] = 0.3
    lib.twip_sim_motor_step(v, h, tau)
    assert tau[0] > 0.3 and v.mot_engaged[0] == 1
    v.duty_eff[0] = v.duty_eff[1] = -0.3
    out, gap = [], []
    for _ in range(400):
        lib.twip_sim_motor_step(v, h, tau)
        out.append(tau[0])
        gap.append(v.mot_gap_rad[0])
    out = np.array(out)
    first = int(np.argmax(out != 0.0))
    assert first > 5 and np.all(out[:first] == 0.0)       # a dead zone of several steps
    assert np.all(out[first:] < -0.3)                     # then the reverse torque, engaged
    half = math.radians(2.0) / 2
    assert gap[first - 1] == pytest.approx(-half)         # closed on the other flank
    assert np.all(np.diff(gap[:first]) <= 0)              # crossed monotonically
    assert v.n_engage == 2                                # one closure per wheel
    # the crossing time: the motor side's inertia accelerated by the stall torque
    # (less its back-EMF): at least the frictionless, EMF-free bound
    t_min = math.sqrt(2 * 2 * half * v.mot_jm_kgm2 / abs(torque(v, -0.3, v.batt_v, 0.0)[0]))
    assert first * h >= t_min * 0.95
    # with the rotor in the plant (the default) the closing impact's momentum, the
    # motor side's relative to the (held) wheel, J_m w1, is kept to pass to the
    # wheel over the next substep (twip_sim_motor_impact), all of it
    w, v = vehicle({"motor.backlash_deg": 2.0})
    v.duty_eff[0] = v.duty_eff[1] = -0.3
    out2, wm = [], []
    for _ in range(first + 5):
        wm.append(v.mot_wm_radps[0])
        lib.twip_sim_motor_step(v, h, tau)
        out2.append(tau[0])
        if v.mot_imp_nms[0] != 0.0:
            break
    k = len(out2) - 1
    assert np.array_equal(out2, out[:k + 1])              # the same shaft torques
    assert k == first - 1 and v.mot_engaged[0] == 1       # closed at the same substep
    jm, dw = v.mot_jm_kgm2, wm[k] - wm[k - 1]
    p = v.mot_imp_nms[0]                                  # J_m w1, w1 within a substep's gain
    assert jm * (wm[k] + 2.0 * dw) <= p <= jm * wm[k] < 0.0
    p_r = v.mot_imp_nms[1]                                # (the right wheel closed too)
    imp = ffi.new("double[2]")
    lib.twip_sim_motor_impact(v, h, imp)
    assert imp[0] * h == pytest.approx(p, rel=1e-12)      # momentum is conserved
    assert imp[1] * h == pytest.approx(p_r, rel=1e-12)
    assert v.mot_imp_nms[0] == 0.0 and v.mot_imp_nm[0] == imp[0]
    lib.twip_sim_motor_impact(v, h, imp)
    assert imp[0] == 0.0 and imp[1] == 0.0                # passed once
    # without the rotor in the plant the impact passes nothing on
    w, v = vehicle({"motor.backlash_deg": 2.0, "motor.rotor_in_plant": 0})
    v.duty_eff[0] = v.duty_eff[1] = -0.3
    for _ in range(first + 5):
        lib.twip_sim_motor_step(v, h, tau)
    assert v.n_engage == 2 and v.mot_imp_nms[0] == 0.0
    # no backlash: no dead zone
    w, v = vehicle({"motor.backlash_deg": 0.0})
    v.duty_eff[0] = v.duty_eff[1] = -0.3
    lib.twip_sim_motor_step(v, h, tau)
    assert tau[0] < -0.3


def test_paper_profile_keeps_the_ideal_actuator_and_refuses_motor_names():
    from hil_sim.world import WorldError
    assert PAPER_VALUES["motor.model"] == 0.0
    assert resolve("paper", 1)["motor.model"][0] == 0.0
    with pytest.raises(WorldError):
        resolve("paper", 1, sensor={"motor.model": 1})
    with pytest.raises(WorldError):
        resolve("paper", 1, sensor={"batt.soc": 0.5})


def test_population_names_exist_with_their_defaults():
    vals = resolve("realistic", 3, sensor={"batt.soc": [1.0, 0.6, 0.2],
                                           "motor.kt_scale_l": [0.9, 1.0, 1.1]})
    for name in ("motor.kt_scale_l", "motor.kt_scale_r", "motor.r_scale_l", "motor.r_scale_r",
                 "batt.soc"):
        assert name in vals
    assert list(vals["batt.soc"]) == [1.0, 0.6, 0.2]
    w = make_world("realistic", n=3, sensor={**GEAR, "batt.soc": [1.0, 0.6, 0.2]})
    assert list(w.view["batt_soc0"]) == [1.0, 0.6, 0.2]
    assert w.view["batt_v"][0] == pytest.approx(12.6)


# ------------------------------------------------------------- the firmware's drive
def fw_drive(fw, tau, w_rel, vbat_raw):
    """The firmware's motor module (its nominal constants, the firmware's own
    state) asked for torque tau at relative speed w_rel: the duty."""
    m = ffi.addressof(fw.raw, "mot")
    assert lib.twip_motor_init(m, ffi.addressof(fw.raw.cfg, "mot")) == lib.TWIP_OK
    assert lib.twip_motor_battery(m, vbat_raw, 1) == lib.TWIP_OK
    assert lib.twip_motor_limits(m, w_rel, w_rel, 10.0) == lib.TWIP_OK
    dl, dr = ffi.new("float *"), ffi.new("float *")
    assert lib.twip_motor_drive(m, tau, tau, dl, dr) == lib.TWIP_OK
    return dl[0], m


def bemf_damping_nm(fw, comp, w_rel):
    """The torque the drive leaves uncompensated at speed w_rel with a share comp
    of the back-EMF compensated: eta Kt (1 - comp) Ke w / R (nominal constants)."""
    p = fw.get_param
    return p("MOT_ETA") * p("MOT_KT") * (1.0 - comp) * p("MOT_KE") * w_rel / p("MOT_R")


@pytest.mark.parametrize("comp", [1.0, 0.85])
@pytest.mark.parametrize("soc", [1.0, 0.2])
def test_firmware_drive_delivers_the_requested_torque_in_the_world(soc, comp):
    """Closed loop: the firmware's duty for (tau, w) through the world's H-bridge and
    motor at the world's battery voltage (read through the ADC) gives tau, within
    0.01 N m (the ADC's 12-bit step and float32) wherever tau is achievable;
    outside the stick band (|w| >= 0.5 rad/s, where the world's Coulomb friction
    depends on the drive). With MOT_BEMF_COMP = comp < 1 (the default is 1) it gives
    tau less the uncompensated back-EMF, eta Kt (1 - comp) Ke w / R: the damping the
    drive leaves the motor on purpose (docs/model.md §5.13)."""
    world, v = vehicle({"batt.soc": soc, "batt.i_aux_a": 0.0, "motor.backlash_deg": 0.0})
    raw = lib.twip_sim_adc_vbat(v)
    fw = Firmware({"MOT_BEMF_COMP": comp})
    worst = 0.0
    for w_rel in (-25.0, -8.0, -1.0, 1.0, 6.0, 15.0, 25.0):
        for tau in (-0.6, -0.3, -0.1, 0.05, 0.2, 0.5):
            duty, m = fw_drive(fw, tau, w_rel, raw)
            if not (m.tau_lo_nm[0] <= tau <= m.tau_hi_nm[0]):
                continue
            got, _ = torque(v, lib.twip_sim_hbridge(v, duty), v.batt_v, w_rel)
            worst = max(worst, abs(got - (tau - bemf_damping_nm(fw, comp, w_rel))))
    assert worst < 0.01


@pytest.mark.parametrize("drive", [1, 2])
def test_firmware_limits_match_the_worlds_reachable_torque(drive):
    """The achievable range the firmware reports (its anti-windup's limit) is what
    the world's motor gives at full duty, within 0.01 N m, where the voltage line
    binds (the drive's own current limit, 5 A, is below the driver's 6.5 A).
    MOT_DRIVE 1 states it in request terms (full duty is asked for at hi and gives
    hi less the uncompensated back-EMF); MOT_DRIVE 2 (the current loop) with the
    physical back-EMF, whatever share the feed-forward compensates: hi is what
    full duty gives."""
    world, v = vehicle({"batt.i_aux_a": 0.0, "motor.backlash_deg": 0.0})
    raw = lib.twip_sim_adc_vbat(v)
    for comp in (1.0, 0.85):
        fw = Firmware({"MOT_BEMF_COMP": comp, "MOT_DRIVE": drive})
        for w_rel in (5.0, 15.0, 25.0, 32.0):
            _, m = fw_drive(fw, 0.0, w_rel, raw)
            hi = m.tau_hi_nm[0]
            full, _ = torque(v, lib.twip_sim_hbridge(v, fw.get_param("MOT_DUTY_MAX")), v.batt_v,
                             w_rel)
            # above 3.6 rad/s the voltage line, not the firmware's 5 A, binds
            unc = bemf_damping_nm(fw, comp, w_rel) if drive == 1 else 0.0
            assert hi - unc == pytest.approx(full, abs=0.01)


# ------------------------------------------------------------- the firmware in the loop
def test_firmware_flags_an_invalid_battery_reading_only_with_the_pwm_drive():
    from twiptest import feed
    fw = Firmware({"IMU_BOOT_REQ": 0})
    out = feed(fw, ticks=3)                       # the board delivers no ADC conversion
    assert out.flags & lib.TWIP_FLAG_VBAT_INVALID
    assert out.status == lib.TWIP_OK              # not an input error: the fallback is used
    assert fw.raw.mot.n_adc_invalid == 3
    assert fw.raw.mot.vbat_used_v == pytest.approx(fw.get_param("BATT_V_NOM"))
    fw.inputs.adc_vbat_valid = 1
    fw.inputs.adc_vbat_raw = 3000                 # 12.09 V through 5:1 at 3.3 V
    out = feed(fw, ticks=1)
    assert not out.flags & lib.TWIP_FLAG_VBAT_INVALID
    assert fw.raw.mot.vbat_used_v == pytest.approx(3000 / 4095 * 3.3 * 5, rel=1e-6)
    # disarmed: no torque, no duty (the bridge is not driven)
    assert out.duty_left == 0.0 and out.duty_right == 0.0
    fw2 = Firmware({"IMU_BOOT_REQ": 0, "MOT_DRIVE": 0})
    assert not feed(fw2, ticks=2).flags & lib.TWIP_FLAG_VBAT_INVALID


def test_rig_tells_the_firmware_its_driver():
    from hil_sim.runner import run_sil
    kw = dict(traj="circle", link="none", duration_s=0.2)
    assert run_sil(profile="paper", **kw).params["MOT_DRIVE"] == 0
    # the realistic default is the gearmotor (motor.model 1; it was the ideal actuator)
    # and the firmware's default drive, the PWM drive with its current loop
    assert run_sil(profile="realistic", **kw).params["MOT_DRIVE"] == 2
    assert run_sil(profile="realistic", sensor_overrides={"motor.model": 0},
                   **kw).params["MOT_DRIVE"] == 0                         # ideal actuator
    r = run_sil(profile="realistic", sensor_overrides=GEAR, **kw)
    assert r.params["MOT_DRIVE"] == 2
    assert run_sil(profile="realistic", params={"MOT_DRIVE": 0}, sensor_overrides=GEAR,
                   **kw).params["MOT_DRIVE"] == 0                         # the user's wins


def test_gearmotor_world_logs_and_summarises_currents_voltage_and_duty():
    from hil_sim.runner import run_sil
    r = run_sil(traj="circle", profile="realistic", link="none", duration_s=1.0,
                sensor_overrides={**GEAR, "batt.soc": 0.5})
    L, t = r.log, r.log["t_s"]
    run = t >= 0
    for c in ("duty_l", "duty_r", "i_l_a", "i_r_a", "vbatt_v"):
        assert np.all(np.isfinite(L[c][run])), c
    assert np.all(np.abs(L["duty_l"]) <= 1.0)
    assert np.any(L["duty_l"][run] != 0.0)
    # the terminal voltage: the half-charged pack's OCV less the sag R_int I (or plus,
    # while a wheel regenerates); |I| <= |i_l| + |i_r| + aux (|duty| <= 1)
    e = 3 * lib.twip_sim_batt_ocv_cell(0.5)
    bound = 0.05 * (np.abs(L["i_l_a"]) + np.abs(L["i_r_a"]) + 0.15)
    assert np.all(np.abs(L["vbatt_v"][run] - e) <= bound[run] + 1e-3)
    assert np.any(L["vbatt_v"][run] < e - 0.01)
    m = r.summary["world"]["motor"]
    assert m["peak_current_a"] == pytest.approx(np.max(np.abs([L["i_l_a"][run], L["i_r_a"][run]])),
                                                rel=0.2)
    assert m["min_batt_v"] <= np.min(L["vbatt_v"][run]) + 1e-9
    assert m["free_speed_radps"] == 34.6
    assert m["peak_wheel_speed_frac_free"] == pytest.approx(m["peak_wheel_speed_radps"] / 34.6)
    assert m["soc_end"] < m["soc_start"] == 0.5
    # the ideal actuator: no motor block, NaN currents
    r0 = run_sil(traj="circle", profile="realistic", link="none", duration_s=0.3,
                 sensor_overrides={"motor.model": 0})      # no longer the realistic default
    assert r0.summary["world"]["motor"] is None
    assert np.all(np.isnan(r0.log["i_l_a"]))
