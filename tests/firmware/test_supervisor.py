"""The supervisor (firmware/src/supervisor.c, docs/firmware.md "The supervisor") seen
from the link: every refusal reason has its STATUSTEXT, the new parameters, and a
battery failsafe carried out end to end (brake to a standstill, disarm, report).

The per-row behaviour of the transition table is tested in C (tests/c/test_supervisor.c);
here the supervisor is driven through the firmware and the MAVLink link only, except
that the battery voltage is handed to the supervisor directly (twip_step feeds NaN,
"unknown", until the motor-drive module supplies it)."""
import math

from pytwip import mavlink_dialect as md
from pytwip._twip import ffi, lib
from pytwip.firmware import REASONS, Firmware as FullFirmware

from twiptest import BareFirmware as Firmware
from twiptest import Gcs, acks, hold_upright, tick


def texts(gcs, msgs):
    return [m.text for m in gcs.of("STATUSTEXT", msgs)]


def test_every_refusal_reason_has_its_words_in_the_statustext():
    # reason 9 (IMU_NOT_BOOTED): before, the text stopped at "Arm/disarm refused"
    fw = FullFirmware()                       # IMU_BOOT_REQ = 1, no start-up run
    gcs = Gcs(fw)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    msgs = tick(fw, gcs)
    a = acks(msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)[0]
    assert a.result_param2 == md.TWIP_CMD_REASON_IMU_NOT_BOOTED
    assert texts(gcs, msgs) == ["Arm/disarm refused: IMU not booted"]
    # reason 8 (NO_POSITION): TRACK while no UWB fix has placed the vehicle
    fw = Firmware()
    gcs = Gcs(fw)
    tick(fw, None, 300)                       # attitude ready; feed() gives ranges...
    fw.arm()
    fw.raw.est.pos_valid = False              # ... so forget the position
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)
    msgs = tick(fw, gcs)
    a = acks(msgs, md.MAV_CMD_DO_SET_MODE)[0]
    assert a.result_param2 == md.TWIP_CMD_REASON_NO_POSITION
    assert "Mode change refused: no position" in texts(gcs, msgs)


def test_an_unfinished_uwb_stand_calibration_refuses_arming_with_its_words():
    # reason 16 (UWB_NOT_CALIBRATED): UWB_CAL_EN = 1 with fewer than UWB_CAL_N ranges
    fw = Firmware({"UWB_CAL_EN": 1, "UWB_CAL_N": 1000})
    gcs = Gcs(fw)
    tick(fw, None, 300)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    msgs = tick(fw, gcs)
    a = acks(msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)[0]
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_UWB_NOT_CALIBRATED == 16
    assert texts(gcs, msgs) == ["Arm/disarm refused: UWB not calibrated"]
    assert fw.arm_reason() == "UWB_NOT_CALIBRATED"


def test_the_new_reasons_are_the_dialects_and_pytwips():
    for name in ("BATTERY_LOW", "BATTERY_CRITICAL", "MOTOR_OVERCURRENT", "UWB_NOT_CALIBRATED"):
        code = getattr(lib, "TWIP_REASON_" + name)
        assert getattr(md, "TWIP_CMD_REASON_" + name) == code
        assert REASONS[code] == name


def test_supervisor_parameters_and_their_combination_rule():
    fw = Firmware()
    p = fw.params()
    assert p["BATT_LOW_VOLT"] == 10.5 and math.isclose(p["BATT_CRT_VOLT"], 9.9, rel_tol=1e-6)
    assert p["BATT_LOW_TIMER"] == 10.0 and p["BATT_FS_LOW_ACT"] == 0 and p["BATT_FS_CRT_ACT"] == 2
    assert p["SAFE_OC_A"] == 5.0 and p["SAFE_OC_TIME"] == 1.0
    units = {d["name"]: d["unit"] for d in fw.param_table()}
    assert units["BATT_LOW_VOLT"] == "V" and units["SAFE_OC_A"] == "A" and units["SAFE_BRAKE_TMO"] == "s"
    try:
        fw.set_param("BATT_CRT_VOLT", 11.0)   # critical above low: refused, nothing changed
        raise AssertionError("accepted")
    except Exception as e:                    # TwipError
        assert "RANGE" in str(e) or getattr(e, "status", None) == lib.TWIP_ERR_RANGE
    assert math.isclose(fw.params()["BATT_CRT_VOLT"], 9.9, rel_tol=1e-6)


def test_power_unknown_raises_nothing_and_sys_status_says_unknown():
    fw = Firmware({"TEL_SYS_HZ": 10})
    gcs = Gcs(fw)
    hold_upright(fw, 300)
    fw.arm()
    fw.set_mode("BALANCE")
    msgs = tick(fw, gcs, 400)
    assert fw.armed and fw.mode == "BALANCE"
    sys_status = gcs.of("SYS_STATUS", msgs)
    assert sys_status and all(m.voltage_battery == 65535 for m in sys_status)
    bad = lib.TWIP_FLAG_BATT_LOW | lib.TWIP_FLAG_BATT_CRITICAL | lib.TWIP_FLAG_OVERCURRENT | lib.TWIP_FLAG_BRAKING
    assert fw.outputs.flags & bad == 0
    # the motor drive (MOT_DRIVE 1, no battery ADC reading in this bare firmware)
    # gives no voltage but its wheel currents: one unknown per tick
    assert fw.raw.sup.n_power_unknown == 700
    fw2 = Firmware({"TEL_SYS_HZ": 10, "MOT_DRIVE": 0})   # a torque-controlled driver:
    hold_upright(fw2, 300)                                # nothing known, three per tick
    fw2.arm()
    fw2.set_mode("BALANCE")
    tick(fw2, Gcs(fw2), 400)
    assert fw2.raw.sup.n_power_unknown == 3 * 700


def test_battery_critical_brakes_disarms_reports_and_refuses_arming():
    fw = Firmware({"BATT_LOW_TIMER": 0.0, "BATT_FILT_TAU": 0.0, "TEL_SYS_HZ": 10})
    gcs = Gcs(fw)
    hold_upright(fw, 300)
    fw.arm()
    fw.set_mode("BALANCE")
    tick(fw, gcs, 10)
    sup = ffi.addressof(fw.raw[0], "sup")
    ctx = ffi.new("twip_sup_ctx_t *", {"now_tick": fw._k, "have_tick": True, "att_ready": True,
                                       "pos_valid": True, "v_mps": 0.5})
    # what the motor-drive module will hand over every tick: 9.0 V, under BATT_CRT_VOLT
    assert lib.twip_supervisor_set_power(sup, 9.0, 0.5, 0.5) == lib.TWIP_OK
    lib.twip_supervisor_tick(sup, ctx)      # (this context: still rolling at 0.5 m/s)
    assert lib.twip_supervisor_state(sup) == lib.TWIP_SUP_BRAKING and fw.mode == "BALANCE"
    assert fw.raw.sup.brake_cause == lib.TWIP_REASON_BATTERY_CRITICAL
    msgs = tick(fw, gcs, 5)   # the firmware's estimate: at standstill with the ramp at zero: disarm
    assert not fw.armed and fw.mode == "IDLE"
    t = texts(gcs, msgs)
    assert "Battery critical" in t and "Failsafe: stopped and disarmed" in t
    assert fw.outputs.flags & lib.TWIP_FLAG_BATT_CRITICAL
    hb = gcs.of("HEARTBEAT", msgs) or gcs.of("HEARTBEAT", tick(fw, gcs, 200))
    assert hb[-1].system_status == md.MAV_STATE_CRITICAL
    assert fw.arm_reason() == "BATTERY_CRITICAL"
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    msgs = tick(fw, gcs)
    a = acks(msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)[0]
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_BATTERY_CRITICAL
    assert "Arm/disarm refused: battery critical" in texts(gcs, msgs)
    assert [m.voltage_battery for m in gcs.of("SYS_STATUS", tick(fw, gcs, 40))][-1] == 9000
