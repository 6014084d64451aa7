"""The MAVLink 2 command link, with pymavlink as the oracle: every frame the
firmware sends must decode in pymavlink (with our generated dialect) with the
right fields; frames encoded by pymavlink must be accepted and acted on;
refusals change nothing; malformed or foreign frames are dropped and counted;
the parser honours its per-tick byte budget; the GCS-heartbeat failsafe and
the MANUAL joystick mode are exercised in closed loop with the hil_sim plant."""
import math
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

from pymavlink.generator.mavcrc import x25crc

from pytwip import mavlink_dialect as md
from pytwip._twip import lib
from pytwip.firmware import TwipError

# hand-made bursts like a board that configured the MPU-6050 itself (no I2C start-up)
from twiptest import BareFirmware as Firmware
from twiptest import (ALLOWED_UNDEFINED, ROOT, Gcs, acks, feed, hold_upright, rx_pending, split_frames,
                      tick, tilted)

RATE = 200  # default SYS_RATE_HZ


# ---- helpers (the ground station Gcs, tick, acks, split_frames: tests/twiptest.py) ------
def ready_fw(params=None):
    fw = Firmware(params)
    hold_upright(fw, 300)          # attitude initialised, UWB position acquired
    fw.link_tx(1 << 16)           # discard boot telemetry
    return fw, Gcs(fw)


def frame(msgid, payload, incompat=0, seq=0, sysid=255, compid=190, crc_extra=None):
    """A hand-made MAVLink 2 frame with a correct CRC."""
    hdr = bytes([len(payload), incompat, 0, seq, sysid, compid,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    crc = x25crc(hdr + payload)
    if crc_extra is None:
        crc_extra = md.mavlink_map[msgid].crc_extra
    crc.accumulate(bytes([crc_extra]))
    return b"\xfd" + hdr + payload + struct.pack("<H", crc.crc)


def recrc(data: bytes, incompat=None) -> bytes:
    """Re-sign a v2 frame's CRC after editing its header (keeps CRC_EXTRA right)."""
    b = bytearray(data)
    if incompat is not None:
        b[2] = incompat
    msgid = b[7] | (b[8] << 8) | (b[9] << 16)
    n = b[1]
    crc = x25crc(bytes(b[1:10 + n]))
    crc.accumulate(bytes([md.mavlink_map[msgid].crc_extra]))
    b[10 + n:12 + n] = struct.pack("<H", crc.crc)
    return bytes(b)


# ---- the dialect and constants -----------------------------------------------------
def test_dialect_matches_firmware_constants():
    assert md.MAVLINK_MSG_ID_TWIP_TRACKING == lib.TWIP_LINK_MSG_ID_TRACKING == 59900
    for name in ("IDLE", "BALANCE", "TRACK", "MANUAL"):
        assert getattr(md, f"TWIP_CUSTOM_MODE_{name}") == getattr(lib, f"TWIP_MODE_{name}")
    for name in ("ATTITUDE_NOT_READY", "TILT_TOO_LARGE", "IMU_FAILING", "NOT_ARMED",
                 "GCS_LINK_LOST", "BAD_PARAM", "INTERNAL", "NO_POSITION", "IMU_NOT_BOOTED",
                 "IMU_BOOT_FAILED", "NOT_CALIBRATED", "CAL_FAILED"):
        assert getattr(md, f"TWIP_CMD_REASON_{name}") == getattr(lib, f"TWIP_REASON_{name}")
    assert md.TWIP_FAILSAFE_HOLD == lib.TWIP_FS_HOLD and md.TWIP_FAILSAFE_STOP == lib.TWIP_FS_STOP
    # the tracking message id is clear of every dialect pymavlink ships
    from pymavlink.dialects.v20 import all as all_dialects
    assert lib.TWIP_LINK_MSG_ID_TRACKING not in all_dialects.mavlink_map
    # everything else is plain common.xml: same CRC_EXTRA as pymavlink's common
    from pymavlink.dialects.v20 import common
    for mid in (0, 1, 20, 21, 22, 23, 30, 32, 69, 75, 76, 77, 148, 253):
        assert md.mavlink_map[mid].crc_extra == common.mavlink_map[mid].crc_extra


# ---- what the vehicle sends ------------------------------------------------------------
def test_every_frame_is_v2_decodes_and_is_sequenced():
    fw = Firmware()
    gcs = Gcs(fw)
    tick(fw, gcs, 3 * RATE)
    assert len(gcs.msgs) > 50
    seqs = [m.get_seq() for m in gcs.msgs]
    assert seqs[0] == 0
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), "gap in the TX sequence"
    st = fw.link_stats()
    assert st["enabled"] == 1
    assert st["tx_frames"] == len(gcs.msgs) and st["tx_overflow_frames"] == 0
    assert st["tx_bytes"] == sum(len(m.get_msgbuf()) for m in gcs.msgs)


def test_heartbeat_fields_follow_mode_and_arming():
    fw, gcs = ready_fw()
    hb = gcs.of("HEARTBEAT", tick(fw, gcs, RATE + 1))[-1]
    assert hb.type == md.MAV_TYPE_GROUND_ROVER and hb.autopilot == md.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & md.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == 0 and hb.system_status == md.MAV_STATE_STANDBY
    assert hb.mavlink_version == 3
    fw.arm()
    fw.set_mode("BALANCE")
    hb = gcs.of("HEARTBEAT", tick(fw, gcs, RATE + 1))[-1]
    assert hb.base_mode & md.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == lib.TWIP_MODE_BALANCE and hb.system_status == md.MAV_STATE_ACTIVE
    fw.set_mode("TRACK")
    hb = gcs.of("HEARTBEAT", tick(fw, gcs, RATE + 1))[-1]
    assert hb.custom_mode == lib.TWIP_MODE_TRACK


def test_telemetry_rates_follow_parameters():
    fw = Firmware()
    gcs = Gcs(fw)
    tick(fw, gcs, 10 * RATE)
    counts = {k: len(gcs.of(k)) for k in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED",
                                          "SYS_STATUS", "TWIP_TRACKING")}
    # defaults: 1, 10, 5, 1, 5 Hz over 10 s (a stream's first frame may fall on tick 0)
    for kind, hz in (("HEARTBEAT", 1), ("ATTITUDE", 10), ("LOCAL_POSITION_NED", 5),
                     ("SYS_STATUS", 1), ("TWIP_TRACKING", 5)):
        assert abs(counts[kind] - 10 * hz) <= 1, (kind, counts)
    fw.set_param("TEL_ATT_HZ", 50)
    fw.set_param("TEL_POS_HZ", 0)
    gcs.msgs.clear()
    tick(fw, gcs, 4 * RATE)
    assert abs(len(gcs.of("ATTITUDE")) - 200) <= 1
    assert gcs.of("LOCAL_POSITION_NED") == []
    # evenly spaced: 50 Hz at 200 Hz is one ATTITUDE every 4 ticks
    t = [m.time_boot_ms for m in gcs.of("ATTITUDE")]
    assert {b - a for a, b in zip(t, t[1:])} == {20}


def test_attitude_and_ned_position_match_the_state():
    fw = Firmware({"EST_YAW0": 0.7})
    gcs = Gcs(fw)
    inp = fw.inputs
    states = {}
    enc = 0
    for k in range(3 * RATE):
        enc = (enc + 7) & 0xFFFF            # both wheels turning forward
        inp.enc_left = inp.enc_right = enc
        feed(fw, tilted(0.05), 1, pos=(1.0, 2.0, 0.19))
        states[k * 5] = fw.state()          # time_boot_ms = tick * 5 ms
        gcs.poll()
    att, pos = gcs.of("ATTITUDE"), gcs.of("LOCAL_POSITION_NED")
    assert len(att) > 20 and len(pos) > 10
    f32 = lambda v: struct.unpack("<f", struct.pack("<f", v))[0]
    for m in att:
        s = states[m.time_boot_ms]
        assert m.pitch == f32(s["theta_rad"]) and m.pitchspeed == f32(s["theta_rate_radps"])
        assert m.yaw == f32(-s["delta_rad"]) and m.yawspeed == f32(-s["w_radps"])
        assert m.roll == 0.0
    assert abs(att[-1].pitch - 0.05) < 0.01
    for m in pos:
        s = states[m.time_boot_ms]
        assert m.x == f32(s["x_m"]) and m.y == f32(-s["y_m"]) and m.z == 0.0
        assert m.vx == pytest.approx(s["v_mps"] * math.cos(s["delta_rad"]), rel=1e-5, abs=1e-7)
        assert m.vy == pytest.approx(-s["v_mps"] * math.sin(s["delta_rad"]), rel=1e-5, abs=1e-7)
        assert m.vz == 0.0
    last = states[pos[-1].time_boot_ms]
    assert last["v_mps"] > 0.05 and abs(last["delta_rad"] - 0.7) < 0.01   # the test is not vacuous
    assert last["y_m"] > 0.5 and pos[-1].y < -0.5


def test_tracking_message_carries_the_controller_state():
    fw, gcs = ready_fw({"TRAJ_TYPE": 1})
    fw.arm()
    fw.set_mode("TRACK")
    rows = {}
    for _ in range(2 * RATE):
        feed(fw, tilted(0.0), 1)
        rows[fw.raw.tick * 5] = (fw.control(), float(fw.raw.traj_t_s), int(fw.outputs.flags))
        gcs.poll()
    trk = gcs.of("TWIP_TRACKING")
    assert len(trk) >= 9
    for m in trk:
        co, traj_t, flags = rows[m.time_boot_ms]
        assert m.mode == lib.TWIP_MODE_TRACK and m.traj_type == 1
        assert m.ctrl_inner == fw.get_param("CTRL_INNER") and m.ctrl_outer == fw.get_param("CTRL_OUTER")
        assert m.traj_t == pytest.approx(traj_t, rel=1e-6)
        for field, key in (("e_x", "e_x_m"), ("e_y", "e_y_m"), ("e_delta", "e_delta_rad"),
                           ("s1", "s1_radps"), ("s2", "s2_radps"), ("tau_l", "tau_l_nm"),
                           ("tau_r", "tau_r_nm"), ("v_d", "v_d_mps"), ("w_d", "w_d_radps")):
            assert getattr(m, field) == pytest.approx(co[key], rel=1e-6, abs=1e-12), field
        assert m.flags == flags and m.failsafe == 0
    assert any(abs(m.e_x) + abs(m.e_y) > 1e-3 for m in trk)


# ---- commands --------------------------------------------------------------------------
def test_arm_and_mode_commands_from_pymavlink_are_acted_on():
    fw, gcs = ready_fw()
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_TRACK)
    msgs = tick(fw, gcs)
    a, m = acks(msgs, md.MAV_CMD_COMPONENT_ARM_DISARM), acks(msgs, md.MAV_CMD_DO_SET_MODE)
    assert len(a) == 1 and a[0].result == md.MAV_RESULT_ACCEPTED
    assert a[0].target_system == 255 and a[0].target_component == 190
    assert len(m) == 1 and m[0].result == md.MAV_RESULT_ACCEPTED
    assert fw.armed and fw.mode == "TRACK"
    assert fw.raw.traj_t_s == 0.0          # the trajectory clock starts on the tick it arrived
    tick(fw, gcs, 10)
    assert fw.raw.traj_t_s == pytest.approx(10 / RATE)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert acks(tick(fw, gcs), md.MAV_CMD_COMPONENT_ARM_DISARM)[0].result == md.MAV_RESULT_ACCEPTED
    assert not fw.armed and fw.mode == "IDLE"
    st = fw.link_stats()
    assert st["cmd_accepted"] == 3 and st["rx_frames"] == 3 and st["rx_handled"] == 3


def test_pymavlink_set_mode_message_is_accepted():
    fw, gcs = ready_fw()
    fw.arm()
    gcs.send(gcs.tx.set_mode_encode(1, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_BALANCE))
    a = acks(tick(fw, gcs), md.MAV_CMD_DO_SET_MODE)
    assert a[0].result == md.MAV_RESULT_ACCEPTED and fw.mode == "BALANCE"


def snapshot(fw):
    return fw.params(), fw.mode, fw.armed


def test_refused_commands_change_nothing_and_say_why():
    fw = Firmware()
    gcs = Gcs(fw)
    tick(fw, gcs, 1)
    gcs.msgs.clear()
    # arming before the attitude filter has a tilt: not ready (retry later works)
    fw2 = Firmware()
    g2 = Gcs(fw2)
    g2.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    a = acks(tick(fw2, g2), md.MAV_CMD_COMPONENT_ARM_DISARM)[0]
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_ATTITUDE_NOT_READY and not fw2.armed

    fw, gcs = ready_fw()
    cases = [
        # (command params, expected result, reason)
        ((md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2),
         md.MAV_RESULT_TEMPORARILY_REJECTED, md.TWIP_CMD_REASON_NOT_ARMED),
        ((md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3),
         md.MAV_RESULT_TEMPORARILY_REJECTED, md.TWIP_CMD_REASON_NOT_ARMED),
        ((md.MAV_CMD_DO_SET_MODE, 0, 1), md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 7),
         md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1.5),
         md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float("nan")),
         md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_COMPONENT_ARM_DISARM, 2), md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_COMPONENT_ARM_DISARM, float("nan")), md.MAV_RESULT_DENIED,
         md.TWIP_CMD_REASON_BAD_PARAM),
        ((md.MAV_CMD_NAV_TAKEOFF,), md.MAV_RESULT_UNSUPPORTED, 0),
        ((md.MAV_CMD_REQUEST_MESSAGE, 9999), md.MAV_RESULT_DENIED, md.TWIP_CMD_REASON_BAD_PARAM),
    ]
    for params, result, reason in cases:
        before = snapshot(fw)
        gcs.command(*params)
        msgs = tick(fw, gcs)
        a = acks(msgs, params[0])
        assert len(a) == 1, params
        assert a[0].result == result and a[0].result_param2 == reason, (params, a[0])
        assert snapshot(fw) == before, params
        if result != md.MAV_RESULT_UNSUPPORTED:
            assert gcs.of("STATUSTEXT", msgs), params       # a human-readable reason too
    # arming refused by the firmware's rules: tilted beyond SAFE_ARM_TILT
    tick(fw, None, 300, imu=tilted(0.6))
    before = snapshot(fw)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    a = acks(tick(fw, gcs, imu=tilted(0.6)), md.MAV_CMD_COMPONENT_ARM_DISARM)[0]
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_TILT_TOO_LARGE
    assert snapshot(fw) == before
    gcs.send(gcs.tx.command_int_encode(1, 1, 0, md.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    a = acks(tick(fw, gcs), md.MAV_CMD_DO_REPOSITION)[0]
    assert a.result == md.MAV_RESULT_UNSUPPORTED
    st = fw.link_stats()
    assert st["cmd_denied"] == 7 and st["cmd_rejected"] == 3 and st["cmd_unsupported"] == 2


def test_request_message_and_message_interval():
    fw, gcs = ready_fw()
    gcs.command(md.MAV_CMD_REQUEST_MESSAGE, md.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    msgs = tick(fw, gcs)
    assert acks(msgs, md.MAV_CMD_REQUEST_MESSAGE)[0].result == md.MAV_RESULT_ACCEPTED
    v = gcs.of("AUTOPILOT_VERSION", msgs)
    assert len(v) == 1
    assert v[0].capabilities & md.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v[0].capabilities & md.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    gcs.command(md.MAV_CMD_REQUEST_MESSAGE, md.MAVLINK_MSG_ID_TWIP_TRACKING)
    assert len(gcs.of("TWIP_TRACKING", tick(fw, gcs))) == 1
    # 40 ms interval: TEL_ATT_HZ becomes 25, also while armed (a telemetry rate)
    fw.arm()
    fw.set_mode("BALANCE")
    gcs.command(md.MAV_CMD_SET_MESSAGE_INTERVAL, md.MAVLINK_MSG_ID_ATTITUDE, 40000)
    assert acks(tick(fw, gcs), md.MAV_CMD_SET_MESSAGE_INTERVAL)[0].result == md.MAV_RESULT_ACCEPTED
    assert fw.get_param("TEL_ATT_HZ") == pytest.approx(25.0)
    gcs.msgs.clear()
    tick(fw, gcs, 2 * RATE)
    assert abs(len(gcs.of("ATTITUDE")) - 50) <= 1
    gcs.command(md.MAV_CMD_SET_MESSAGE_INTERVAL, md.MAVLINK_MSG_ID_ATTITUDE, -1)   # off
    tick(fw, gcs)
    assert fw.get_param("TEL_ATT_HZ") == 0.0
    gcs.command(md.MAV_CMD_SET_MESSAGE_INTERVAL, md.MAVLINK_MSG_ID_ATTITUDE, 0)    # default
    tick(fw, gcs)
    assert fw.get_param("TEL_ATT_HZ") == 10.0
    gcs.command(md.MAV_CMD_SET_MESSAGE_INTERVAL, md.MAVLINK_MSG_ID_ATTITUDE, 1000)  # 1 kHz: too fast
    assert acks(tick(fw, gcs), md.MAV_CMD_SET_MESSAGE_INTERVAL)[0].result == md.MAV_RESULT_DENIED
    assert fw.get_param("TEL_ATT_HZ") == 10.0


# ---- parameters --------------------------------------------------------------------------
def test_param_round_trip_list_read_set_read_back():
    fw, gcs = ready_fw()
    table = Firmware.param_table()
    values = fw.params()
    n = len(table)
    gcs.send(gcs.tx.param_request_list_encode(1, 1))
    got = []
    ticks = 0
    while len(got) < n and ticks < 20 * RATE:
        got.extend(gcs.of("PARAM_VALUE", tick(fw, gcs)))
        ticks += 1
    assert gcs.of("PARAM_VALUE", tick(fw, gcs, RATE)) == []      # the stream has ended
    assert sorted(m.param_index for m in got) == list(range(n)), "every index exactly once"
    # streamed at LINK_PARAM_HZ (20 Hz): n values take n/20 s
    assert ticks == pytest.approx((n - 1) * RATE / 20 + 1, abs=2)
    f32 = lambda v: struct.unpack("<f", struct.pack("<f", v))[0]
    for m in got:
        row = table[m.param_index]
        assert m.param_count == n
        assert m.param_id == row["name"] and m.param_type == row["type"]
        assert m.param_value == f32(values[row["name"]])
    # read by name and by index
    gcs.send(gcs.tx.param_request_read_encode(1, 1, b"TRAJ_TYPE", -1))
    i_ctrl = [r["name"] for r in table].index("CTRL_OUTER")
    gcs.send(gcs.tx.param_request_read_encode(1, 1, b"", i_ctrl))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert [(m.param_id, m.param_index) for m in pv] == [
        ("TRAJ_TYPE", [r["name"] for r in table].index("TRAJ_TYPE")), ("CTRL_OUTER", i_ctrl)]
    # set (with the entry's own type, and with pymavlink's default REAL32), read back
    t_traj = table[pv[0].param_index]["type"]
    gcs.send(gcs.tx.param_set_encode(1, 1, b"TRAJ_TYPE", 2.0, t_traj))
    gcs.send(gcs.tx.param_set_encode(1, 1, b"CTRL_L2", 0.5, md.MAV_PARAM_TYPE_REAL32))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert [(m.param_id, m.param_value) for m in pv] == [("TRAJ_TYPE", 2.0), ("CTRL_L2", 0.5)]
    assert fw.get_param("TRAJ_TYPE") == 2.0 and fw.get_param("CTRL_L2") == 0.5
    assert fw.raw.traj.cfg.type == 2               # the module was re-initialised
    gcs.send(gcs.tx.param_request_read_encode(1, 1, b"TRAJ_TYPE", -1))
    assert gcs.of("PARAM_VALUE", tick(fw, gcs))[0].param_value == 2.0
    # a 16-character name (no NUL on the wire)
    gcs.send(gcs.tx.param_set_encode(1, 1, b"SAFE_IMU_FAULT_N", 12, md.MAV_PARAM_TYPE_REAL32))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert pv[0].param_id == "SAFE_IMU_FAULT_N" and pv[0].param_value == 12.0
    st = fw.link_stats()
    assert st["param_sets_accepted"] == 3 and st["param_sets_refused"] == 0


def test_param_refusals_change_nothing_and_reply_the_unchanged_value():
    fw, gcs = ready_fw()
    t = {r["name"]: r["type"] for r in Firmware.param_table()}
    cases = [
        (b"TRAJ_TYPE", 3.0, t["TRAJ_TYPE"]),                  # out of range
        (b"TRAJ_TYPE", 1.5, md.MAV_PARAM_TYPE_REAL32),         # not integral
        (b"TRAJ_TYPE", 1.0, md.MAV_PARAM_TYPE_INT16),          # wrong type
        (b"CTRL_L1", float("nan"), md.MAV_PARAM_TYPE_REAL32),  # NaN
        (b"CTRL_C4", 0.5, md.MAV_PARAM_TYPE_REAL32),           # table range: c4 must be < 0
        (b"SAFE_ARM_TILT", 0.9, md.MAV_PARAM_TYPE_REAL32),     # above SAFE_TIP_RAD (derived check)
        (b"FS_GCS_HOLD_S", 20.0, md.MAV_PARAM_TYPE_REAL32),    # not below FS_GCS_STOP_S
        (b"SYS_RATE_HZ", float("inf"), md.MAV_PARAM_TYPE_REAL32),
    ]
    for name, value, ptype in cases:
        before = snapshot(fw)
        gcs.send(gcs.tx.param_set_encode(1, 1, name, value, ptype))
        msgs = tick(fw, gcs)
        pv = gcs.of("PARAM_VALUE", msgs)
        assert len(pv) == 1 and pv[0].param_id == name.decode(), name
        assert pv[0].param_value == pytest.approx(before[0][name.decode()]), name
        assert gcs.of("STATUSTEXT", msgs) and snapshot(fw) == before, name
    # unknown name: nothing to report a value of, but counted and explained
    before = snapshot(fw)
    gcs.send(gcs.tx.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, md.MAV_PARAM_TYPE_REAL32))
    gcs.send(gcs.tx.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    gcs.send(gcs.tx.param_request_read_encode(1, 1, b"", 5000))
    msgs = tick(fw, gcs)
    assert gcs.of("PARAM_VALUE", msgs) == [] and "NO_SUCH_PARAM" in gcs.of("STATUSTEXT", msgs)[0].text
    assert snapshot(fw) == before
    # while armed: control parameters refused, link rates/failsafe timeouts allowed
    fw.arm()
    fw.set_mode("BALANCE")
    before = snapshot(fw)
    gcs.send(gcs.tx.param_set_encode(1, 1, b"CTRL_L2", 0.5, md.MAV_PARAM_TYPE_REAL32))
    gcs.send(gcs.tx.param_set_encode(1, 1, b"MAN_V_MAX", 1.0, md.MAV_PARAM_TYPE_REAL32))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert [(m.param_id, m.param_value) for m in pv] == [
        ("CTRL_L2", pytest.approx(before[0]["CTRL_L2"])), ("MAN_V_MAX", 0.5)]
    assert snapshot(fw) == before
    gcs.send(gcs.tx.param_set_encode(1, 1, b"TEL_SYS_HZ", 2.0, md.MAV_PARAM_TYPE_REAL32))
    gcs.send(gcs.tx.param_set_encode(1, 1, b"FS_GCS_STOP_S", 20.0, md.MAV_PARAM_TYPE_REAL32))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert [(m.param_id, m.param_value) for m in pv] == [("TEL_SYS_HZ", 2.0), ("FS_GCS_STOP_S", 20.0)]
    armed_ok = sorted(r["name"] for r in Firmware.param_table() if r["armed_ok"])
    assert armed_ok == ["FS_GCS_HOLD_S", "FS_GCS_STOP_S", "LINK_PARAM_HZ", "TEL_ATT_HZ",
                        "TEL_POS_HZ", "TEL_SYS_HZ", "TEL_TRK_HZ"]
    st = fw.link_stats()
    assert st["param_sets_refused"] == len(cases) + 2 and st["param_unknown"] == 3
    assert st["param_sets_accepted"] == 2


# ---- what is dropped -----------------------------------------------------------------------
def test_malformed_and_foreign_frames_are_dropped_and_counted():
    fw, gcs = ready_fw()
    arm = gcs.tx.command_long_encode(1, 1, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    good = arm.pack(gcs.tx)
    hb = gcs.tx.heartbeat_encode(md.MAV_TYPE_GCS, md.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    v1 = hb.pack(gcs.tx, force_mavlink1=True)
    assert v1[0] == 0xFE
    bad_crc = good[:-1] + bytes([good[-1] ^ 0x55])
    incompat = recrc(good, incompat=0x02)        # valid CRC, unknown incompat bit
    signer = md.MAVLink(None, srcSystem=255, srcComponent=190)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.link_id = 1
    signer.signing.timestamp = 1
    signer.signing.sign_outgoing = True
    signed = arm.pack(signer)
    assert signed[2] == 0x01 and len(signed) == len(good) + 13
    other = gcs.tx.command_long_encode(2, 1, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                       0).pack(gcs.tx)
    other_comp = gcs.tx.command_long_encode(1, 5, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                            0, 0).pack(gcs.tx)
    unknown = frame(60000, b"\x01\x02\x03", crc_extra=0)
    long_hb = frame(0, bytes([0, 0, 0, 0, 6, 8, 0, 0, 3]) + b"\x07" * 11)
    stream = v1 + bad_crc + incompat + signed + other + other_comp + unknown + long_hb
    fw.link_rx(stream)
    msgs = tick(fw, gcs, 2)
    st = fw.link_stats()
    assert (st["drop_v1"], st["drop_bad_crc"], st["drop_incompat"], st["drop_signed"],
            st["drop_not_for_us"], st["drop_unknown_msgid"], st["drop_bad_length"]) == (1, 1, 1, 1, 2, 1, 1)
    assert st["rx_frames"] == 2 and st["rx_handled"] == 0       # the two foreign-target frames
    assert not fw.armed and st["gcs_seen"] == 0 and acks(msgs, md.MAV_CMD_COMPONENT_ARM_DISARM) == []
    # after all that garbage the parser is in sync: a good frame is acted on
    gcs.send(arm)
    assert acks(tick(fw, gcs), md.MAV_CMD_COMPONENT_ARM_DISARM)[0].result == md.MAV_RESULT_ACCEPTED
    assert fw.armed
    # broadcast targets (0) are ours too
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 0, target=(0, 0))
    tick(fw, gcs)
    assert not fw.armed


def test_resync_when_a_bad_frame_ends_in_stx():
    """pymavlink issue 387: a bad frame whose last CRC byte is 0xFD must not
    swallow the next frame."""
    fw, gcs = ready_fw()
    good = gcs.tx.command_long_encode(1, 1, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                      0).pack(gcs.tx)
    hb = gcs.tx.heartbeat_encode(md.MAV_TYPE_GCS, md.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs.tx)
    bad = hb[:-1] + b"\xfd"
    if bad == hb:
        bad = hb[:-2] + b"\x00\xfd"
    fw.link_rx(b"\x00\x13" + bad + good)
    tick(fw, gcs)
    assert fw.link_stats()["drop_bad_crc"] == 1
    assert fw.armed


def test_rx_budget_bounds_each_tick_and_overflow_is_counted():
    fw, gcs = ready_fw({"LINK_RX_BUDGET": 64, "LINK_RX_FRAMES": 32})   # the byte budget binds
    hb = gcs.tx.heartbeat_encode(md.MAV_TYPE_GCS, md.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs.tx)
    flood = hb * 300                                  # 6300 bytes at once
    accepted = fw.link_rx(flood)
    assert accepted == lib.TWIP_LINK_RX_CAPACITY
    st = fw.link_stats()
    assert st["rx_overflow_bytes"] == len(flood) - accepted
    per_tick = []
    while fw.link_stats()["rx_parsed_bytes"] < accepted:
        tick(fw, gcs, drain=False)
        per_tick.append(fw.link_stats()["last_tick_parsed_bytes"])
    assert max(per_tick) == 64 and len(per_tick) == math.ceil(accepted / 64)
    assert all(n == 64 for n in per_tick[:-1])
    st = fw.link_stats()
    assert st["max_tick_parsed_bytes"] == 64
    assert st["gcs_heartbeats"] == accepted // len(hb)      # whole frames in the accepted part
    # the loop kept running: a tick with a full ring still produced outputs
    fw.link_rx(flood)
    out = feed(fw, tilted(0.0), 1)
    assert out.status == lib.TWIP_OK and fw.link_stats()["last_tick_parsed_bytes"] == 64


def test_tx_queue_keeps_whole_frames_when_nobody_drains_it():
    fw = Firmware({"TEL_ATT_HZ": 50, "TEL_TRK_HZ": 50})
    feed(fw, tilted(0.0), 5 * RATE)
    st = fw.link_stats()
    assert st["tx_overflow_frames"] > 0
    assert st["tx_pending_bytes"] <= lib.TWIP_LINK_TX_CAPACITY
    data = fw.link_tx(1 << 16)
    assert len(data) == st["tx_pending_bytes"]
    frames = split_frames(data)
    rx = md.MAVLink(None)
    rx.robust_parsing = True
    msgs = rx.parse_buffer(data)
    assert len(msgs) == len(frames) and all(m.get_type() != "BAD_DATA" for m in msgs)
    assert fw.link_tx() == b""


def test_two_instances_interleaved_keep_their_own_parser_and_sequence():
    a, ga = ready_fw()
    b, gb = ready_fw()
    cmd = ga.tx.command_long_encode(1, 1, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                    0).pack(ga.tx)
    pset = gb.tx.param_set_encode(1, 1, b"TRAJ_TYPE", 2.0, md.MAV_PARAM_TYPE_REAL32).pack(gb.tx)
    # byte by byte, alternately, a few bytes per tick: each parser sees only its own stream
    for i in range(max(len(cmd), len(pset))):
        if i < len(cmd):
            a.link_rx(cmd[i:i + 1])
        if i < len(pset):
            b.link_rx(pset[i:i + 1])
        if i % 7 == 6:
            tick(a, ga)
            tick(b, gb)
    tick(a, ga)
    tick(b, gb)
    assert a.armed and not b.armed
    assert a.get_param("TRAJ_TYPE") != 2.0 and b.get_param("TRAJ_TYPE") == 2.0
    assert acks(ga.msgs, md.MAV_CMD_COMPONENT_ARM_DISARM) and not acks(gb.msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)
    assert gb.of("PARAM_VALUE") and not ga.of("PARAM_VALUE")
    for g in (ga, gb):
        seqs = [m.get_seq() for m in g.msgs]
        assert all((y - x) % 256 == 1 for x, y in zip(seqs, seqs[1:]))


def test_no_failsafe_before_any_gcs_heartbeat():
    fw, gcs = ready_fw()
    fw.arm()
    fw.set_mode("TRACK")
    tick(fw, gcs, 15 * RATE)
    assert fw.mode == "TRACK" and fw.link_stats()["failsafe"] == 0
    assert fw.link_stats()["gcs_hb_age_s"] == -1.0


# ---- closed loop with the simulated vehicle ---------------------------------------------
class Rig:
    """Firmware + the simulated world (hil_sim.world.World, paper profile: exact
    sensors, torques as commanded) in lockstep, and a pymavlink GCS on an ideal
    link (bytes delivered the same tick). The rig holds the vehicle upright
    until released."""

    def __init__(self, params=None, theta0=0.0):
        from hil_sim.rig import board_config, boot_imu, needs_boot
        from hil_sim.world import World, resolve

        self.fw = fw = Firmware(params)
        self.rate = fw.get_param("SYS_RATE_HZ")
        x0, y0, d0 = fw.start_pose()
        fw.set_param("EST_YAW0", d0)
        board = board_config(fw.get_param)
        if needs_boot(fw.get_param):            # the firmware's IMU start-up over I2C
            board = boot_imu(fw, board)
        s0 = np.zeros((9, 1))
        s0[0], s0[1], s0[2], s0[5] = x0, y0, d0, theta0
        self.world = World("paper", [0], resolve("paper", 1), [board], s0)
        self.held = True
        self.k = 0
        self.k_rel = None
        self.gcs = Gcs(fw)
        self.hb_on = True
        self.log = []

    def run(self, seconds, every=None):
        for _ in range(int(round(seconds * self.rate))):
            if self.hb_on and self.k % int(self.rate) == 0:
                self.gcs.heartbeat()
            if every is not None:
                every(self)
            fw, world = self.fw, self.world
            t_run = math.nan if self.k_rel is None else (self.k - self.k_rel) / self.rate
            world.sense(self.k, t_run, fw.inputs)
            out = fw.step()
            self.gcs.poll()
            s = world.state[0]
            self.log.append((self.k, out.mode, s[3], s[4], s[5], self.fw.link_stats()["failsafe"],
                             fw.raw.ctrl_out.v_d_mps))
            # the rig lets go once the firmware reports armed and balancing
            if self.held and fw.armed and fw.mode in ("BALANCE", "TRACK", "MANUAL"):
                self.held = False
                self.k_rel = self.k
                t_run = 0.0
            world.act(fw.outputs, not self.held, t_run)
            self.k += 1
        return self


@pytest.mark.slow
def test_failsafe_hold_then_controlled_stop_stays_upright_and_recovers_only_on_command():
    rig = Rig({"TRAJ_TYPE": 0})
    gcs, fw = rig.gcs, rig.fw
    rig.run(1.0)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_TRACK)
    rig.run(3.0)
    assert fw.mode == "TRACK" and not rig.held
    last_hb = max(k for k in range(rig.k) if k % 200 == 0)
    rig.hb_on = False
    rig.run(12.5)
    log = {row[0]: row for row in rig.log}
    hold, stop = last_hb + 400, last_hb + 2000       # FS_GCS_HOLD_S = 2 s, FS_GCS_STOP_S = 10 s
    assert log[hold - 1][1] == lib.TWIP_MODE_TRACK and log[hold - 1][5] == 0
    assert log[hold][1] == lib.TWIP_MODE_BALANCE and log[hold][5] == lib.TWIP_FS_HOLD
    assert log[stop - 1][5] == lib.TWIP_FS_HOLD and log[stop][5] == lib.TWIP_FS_STOP
    assert all(row[1] == lib.TWIP_MODE_BALANCE for k, row in log.items() if k >= hold)
    # the stop brakes along a ramp: v_d falls by SAFE_STOP_DECEL * dt per tick from the
    # command in force, so the lean stays small; then it stands, upright and still armed
    v_d = [log[k][6] for k in range(hold, hold + 400)]
    assert v_d[0] > 0.4
    steps = [a - b for a, b in zip(v_d, v_d[1:]) if b > 0.0]
    assert len(steps) > 150 and all(d == pytest.approx(0.5 / 200, rel=1e-3) for d in steps)
    assert v_d[-1] == 0.0
    assert max(abs(row[4]) for k, row in log.items() if k >= hold) < 0.12
    assert max(abs(row[2]) for k, row in log.items() if k >= hold + 400) < 0.05
    end = [row for k, row in log.items() if k > stop]
    assert max(abs(r[2]) for r in end) < 0.05 and max(abs(r[4]) for r in end) < 0.03
    assert fw.armed
    hb = gcs.of("HEARTBEAT")[-1]
    assert hb.system_status == md.MAV_STATE_CRITICAL and hb.custom_mode == lib.TWIP_MODE_BALANCE
    st = fw.link_stats()
    assert st["failsafe_holds"] == 1 and st["failsafe_stops"] == 1 and st["gcs_hb_age_s"] > 10
    # motion refused while the link is lost
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_TRACK)
    n0 = len(gcs.msgs)
    rig.run(0.05)
    a = acks(gcs.msgs[n0:], md.MAV_CMD_DO_SET_MODE)[0]
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_GCS_LINK_LOST and fw.mode == "BALANCE"
    # heartbeats return: nothing resumes by itself, the stop stays latched
    rig.hb_on = True
    rig.run(2.0)
    assert fw.mode == "BALANCE" and fw.link_stats()["failsafe"] == lib.TWIP_FS_STOP
    assert gcs.of("HEARTBEAT")[-1].system_status == md.MAV_STATE_CRITICAL
    # a command with the link back recovers
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_BALANCE)
    rig.run(1.1)
    assert fw.link_stats()["failsafe"] == 0
    assert gcs.of("HEARTBEAT")[-1].system_status == md.MAV_STATE_ACTIVE
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_TRACK)
    rig.run(0.05)
    assert fw.mode == "TRACK"


@pytest.mark.slow
def test_manual_control_drives_speed_and_yaw_rate_and_times_out():
    rig = Rig()
    gcs, fw = rig.gcs, rig.fw
    rig.run(1.0)
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_MANUAL)
    msgs = rig.run(0.01).gcs.msgs
    assert acks(msgs, md.MAV_CMD_DO_SET_MODE)[-1].result == md.MAV_RESULT_TEMPORARILY_REJECTED
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(md.MAV_CMD_DO_SET_MODE, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, lib.TWIP_MODE_MANUAL)
    stick = {"x": 600, "r": 0}

    def joystick(r):      # a phone joystick at 20 Hz
        if stick is not None and r.k % 10 == 0:
            r.gcs.send(r.gcs.tx.manual_control_encode(1, stick["x"], 0, 500, stick["r"], 0))

    rig.run(5.0, joystick)
    assert fw.mode == "MANUAL"
    v = [row[2] for row in rig.log[-200:]]
    w = [row[3] for row in rig.log[-200:]]
    assert sum(v) / len(v) == pytest.approx(0.6 * 0.5, abs=0.02)     # x = 600 of MAN_V_MAX 0.5 m/s
    assert max(abs(x) for x in w) < 0.05
    stick.update(x=0, r=-500)                                          # clockwise
    rig.run(3.0, joystick)
    w = [row[3] for row in rig.log[-200:]]
    v = [row[2] for row in rig.log[-200:]]
    assert sum(w) / len(w) == pytest.approx(-0.5 * 1.5, abs=0.05)     # r = -500 of MAN_W_MAX 1.5 rad/s
    assert max(abs(x) for x in v) < 0.05
    stick = None                                                       # phone gone quiet
    rig.run(3.0, joystick)
    end = rig.log[-200:]
    assert max(abs(r[2]) for r in end) < 0.02 and max(abs(r[3]) for r in end) < 0.05
    assert fw.mode == "MANUAL"
    assert max(abs(r[4]) for r in rig.log[200:]) < 0.25
    assert fw.link_stats()["manual_controls"] == 100 + 60     # 20 Hz for 5 s + 3 s


# ---- building without the link ---------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_library_builds_without_the_link(tmp_path):
    fw_dir = ROOT / "firmware"
    subprocess.run(["cmake", "-S", str(fw_dir), "-B", str(tmp_path), "-DTWIP_LINK=OFF",
                    "-DTWIP_TESTS=OFF", "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(tmp_path)], check=True, capture_output=True)
    assert (tmp_path / "libtwip.a").exists()
    assert not (tmp_path / "generated").exists()
    cache = (tmp_path / "CMakeCache.txt").read_text()
    assert "TWIP_LINK:STRING=OFF" in cache
    # the firmware's rules hold without the link too: float libm and mem* only
    if shutil.which("nm"):
        out = subprocess.run(["nm", "--undefined-only", str(tmp_path / "libtwip.a")],
                             capture_output=True, text=True, check=True).stdout
        undefined = {ln.split()[-1] for ln in out.splitlines() if ln.strip().startswith("U ")}
        out = subprocess.run(["nm", "--defined-only", "--extern-only", str(tmp_path / "libtwip.a")],
                             capture_output=True, text=True, check=True).stdout
        defined = {ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3}
        assert undefined - defined <= ALLOWED_UNDEFINED, sorted(undefined - defined - ALLOWED_UNDEFINED)
        assert "twip_link_rx" in defined and "twip_link_set_key" in defined  # the API still links


def _python_without_pymavlink(tmp_path):
    """This interpreter with no site-packages (-I -S): a Python 3 that lacks pymavlink."""
    py = tmp_path / "python3-bare"
    py.write_text(f'#!/bin/sh\nexec "{sys.executable}" -I -S "$@"\n')
    py.chmod(0o755)
    assert subprocess.run([str(py), "-c", "import pymavlink"], capture_output=True).returncode != 0
    return py


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_auto_without_pymavlink_builds_without_the_link_and_says_so(tmp_path):
    """The default TWIP_LINK=AUTO: a C developer without pymavlink gets the
    library without the link and one line saying what is missing; ON refuses."""
    fw_dir = ROOT / "firmware"
    py = _python_without_pymavlink(tmp_path)
    b = tmp_path / "auto"
    r = subprocess.run(["cmake", "-S", str(fw_dir), "-B", str(b), "-DTWIP_TESTS=OFF",
                        f"-DPython3_EXECUTABLE={py}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if "MAVLink command link" in ln]
    assert len(lines) == 1 and "WITHOUT" in lines[0] and "TWIP_LINK=AUTO" in lines[0], r.stdout
    assert "pip install pymavlink" in lines[0] and "-DTWIP_LINK=ON" in lines[0]
    subprocess.run(["cmake", "--build", str(b)], check=True, capture_output=True)
    assert (b / "libtwip.a").exists() and not (b / "generated").exists()
    r = subprocess.run(["cmake", "-S", str(fw_dir), "-B", str(tmp_path / "on"), "-DTWIP_LINK=ON",
                        "-DTWIP_TESTS=OFF", f"-DPython3_EXECUTABLE={py}"], capture_output=True, text=True)
    assert r.returncode != 0
    assert "TWIP_LINK=ON needs pymavlink" in r.stderr and "pip install pymavlink" in r.stderr


# ---- robustness against arbitrary input (structure-aware, docs/security.md) -------------------
from hypothesis import HealthCheck, given, settings, strategies as hst

HANDLED_IDS = (0, 11, 20, 21, 23, 69, 75, 76)


@hst.composite
def hostile_stream(draw):
    """Random bytes mixed with frames that carry a valid CRC but random payloads
    (random bytes alone rarely pass a CRC), of the messages we handle."""
    parts = []
    for _ in range(draw(hst.integers(1, 12))):
        if draw(hst.booleans()):
            parts.append(draw(hst.binary(min_size=0, max_size=60)))
        else:
            mid = draw(hst.sampled_from(HANDLED_IDS))
            n = draw(hst.integers(0, md.mavlink_map[mid].unpacker.size))
            payload = draw(hst.binary(min_size=n, max_size=n))
            parts.append(frame(mid, payload, seq=draw(hst.integers(0, 255)),
                               sysid=draw(hst.integers(0, 255))))
    return b"".join(parts)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hostile_stream())
def test_hostile_input_never_breaks_the_parser_or_the_vehicle(data):
    fw, gcs = ready_fw()
    fw.link_rx(data)
    tick(fw, gcs, 1 + len(data) // 256)
    st = fw.link_stats()
    assert st["rx_parsed_bytes"] == len(data)
    assert st["tx_overflow_frames"] == 0
    # the vehicle may only have been armed by a frame that really said so
    oracle = md.MAVLink(None)
    oracle.robust_parsing = True
    arm_frames = [m for m in (oracle.parse_buffer(data) or [])
                  if m.get_type() == "COMMAND_LONG" and m.command == 400 and m.param1 == 1.0]
    if not arm_frames:
        assert not fw.armed
    # after at most one maximal frame of filler the parser is back in sync
    fw.link_rx(b"\x00" * 300)
    gcs.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    tick(fw, gcs, 3)
    assert acks(gcs.msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not fw.armed


def test_frames_per_tick_are_bounded_and_the_rest_waits():
    """LINK_RX_FRAMES bounds the frames finished (and acted on) per tick, so a
    flood of parameter writes cannot stretch one tick (docs/target.md): the
    rest stays in the RX ring and is handled on the following ticks, in order."""
    fw, gcs = ready_fw({"LINK_RX_FRAMES": 2})
    names = [b"TEL_ATT_HZ", b"TEL_POS_HZ", b"TEL_SYS_HZ", b"TEL_TRK_HZ", b"MAN_V_MAX"]
    values = [7.0, 3.0, 2.0, 4.0, 0.25]
    for n, v in zip(names, values):
        gcs.send(gcs.tx.param_set_encode(1, 1, n, v, md.MAV_PARAM_TYPE_REAL32))
    s0 = fw.link_stats()
    handled = []
    for _ in range(3):
        tick(fw, gcs, drain=False)
        handled.append(fw.link_stats()["rx_handled"] - s0["rx_handled"])
    assert handled == [2, 4, 5]
    assert rx_pending(fw) == 0
    assert [fw.get_param(n.decode()) for n in names] == pytest.approx(values)
    # the bound is a validated parameter
    for bad in (0, 33):
        with pytest.raises(TwipError):
            fw.set_param("LINK_RX_FRAMES", bad)
    assert fw.get_param("LINK_RX_FRAMES") == 2


@pytest.mark.parametrize("rate", [200, 333])
def test_time_boot_ms_is_exact_at_any_tick(rate):
    """time_boot_ms = floor(tick * 1000 / SYS_RATE_HZ) mod 2^32, computed by the
    firmware in 32-bit steps (no 64-bit division on the Cortex-M4F): checked
    against Python's integers near the top of the 32-bit tick range, where
    tick * 1e6 needs 52 bits, and at a rate that does not divide 1000."""
    fw = Firmware({"SYS_RATE_HZ": rate, "TEL_ATT_HZ": 50})
    dec = md.MAVLink(None)
    dec.robust_parsing = True
    seen = 0
    for start in (0, 123_456_789, 2**32 - 2_000):
        fw2 = Firmware({"SYS_RATE_HZ": rate, "TEL_ATT_HZ": 50}) if start else fw
        fw2._k = start
        for _ in range(300):
            feed(fw2, tilted(0.0), 1)
            k = fw2._k - 1
            for m in dec.parse_buffer(fw2.link_tx(1 << 16)) or []:
                if m.get_type() == "ATTITUDE":
                    assert m.time_boot_ms == (k * 1_000_000 // (rate * 1000)) % 2**32, (start, k)
                    seen += 1
    assert seen > 3 * 30
