"""The tick policy (firmware/include/twip/tick.h, docs/firmware.md "Time: the tick
policy") seen from the link: each tick fault's flag, STATUSTEXT and reaction (a
controlled stop in BALANCE, armed), the refusal of the motion modes with its reason
while the fault lasts, and the two parameters. The policy's arithmetic is tested in
C (tests/c/test_tick.c)."""
from pytwip import mavlink_dialect as md
from pytwip._twip import lib
from pytwip.firmware import REASONS

from twiptest import BareFirmware as Firmware
from twiptest import Gcs, acks, hold_upright, tick

ARMED, FAULT = lib.TWIP_FLAG_ARMED, lib.TWIP_FLAG_TICK_FAULT


def texts(msgs):
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def manual(fw):
    hold_upright(fw, 200)
    fw.arm()
    fw.set_mode("MANUAL")
    tick(fw)
    assert fw.outputs.mode == lib.TWIP_MODE_MANUAL


def test_the_reason_is_the_dialects():
    assert md.TWIP_CMD_REASON_TICK_FAULT == lib.TWIP_REASON_TICK_FAULT == 17
    assert REASONS[lib.TWIP_REASON_TICK_FAULT] == "TICK_FAULT"


def test_parameters():
    fw = Firmware()
    p = fw.params()
    assert p["SAFE_TICK_GAP"] == 10 and p["SAFE_TICK_STALL"] == 0.25
    for name, bad in (("SAFE_TICK_GAP", 0), ("SAFE_TICK_GAP", 51), ("SAFE_TICK_STALL", 0.0),
                      ("SAFE_TICK_STALL", 5.5)):
        try:
            fw.set_param(name, bad)
        except Exception:
            pass
        else:
            raise AssertionError(f"{name} = {bad} accepted")
    fw.set_param("SAFE_TICK_STALL", 0.5)
    assert fw.raw.clk.cfg.stall_max == 100          # 0.5 s at 200 Hz
    fw.set_param("SAFE_TICK_GAP", 50)
    assert fw.raw.clk.cfg.gap_max == 50


def test_a_gap_within_safe_tick_gap_is_no_fault_beyond_it_is():
    fw = Firmware({"SAFE_TICK_GAP": 30})
    manual(fw)
    fw._k += 29                                   # 30 ticks ahead: missed ticks
    tick(fw)
    assert fw.raw.clk.elapsed == 30 and fw.raw.clk.n_missed == 29
    assert not fw.outputs.flags & FAULT and fw.outputs.mode == lib.TWIP_MODE_MANUAL
    fw._k += 30                                   # 31 ahead: a jump
    tick(fw)
    assert fw.outputs.flags & FAULT and fw.outputs.mode == lib.TWIP_MODE_BALANCE


def test_each_fault_has_its_statustext_and_stops_in_balance():
    for what, shift in (("jumped", 2000), ("went back", -100), ("stalled", None)):
        fw = Firmware()
        gcs = Gcs(fw)
        manual(fw)
        gcs.poll()
        msgs = []
        if shift is None:
            k = fw._k
            for _ in range(60):                   # 0.3 s of the same tick number
                fw._k = k
                msgs += tick(fw, gcs)
        else:
            fw._k += shift
            msgs += tick(fw, gcs, n=3)
        assert f"Clock fault: tick counter {what}, holding" in texts(msgs), what
        out = fw.outputs
        assert out.flags & ARMED and out.flags & FAULT and out.mode == lib.TWIP_MODE_BALANCE
        assert out.status == lib.TWIP_OK
        # the motion modes wait for a healthy counter, with the reason
        gcs.command(md.MAV_CMD_DO_SET_MODE, 1, lib.TWIP_MODE_MANUAL)
        msgs = tick(fw, gcs)
        a = acks(msgs, md.MAV_CMD_DO_SET_MODE)[0]
        assert a.result != md.MAV_RESULT_ACCEPTED
        assert a.result_param2 == md.TWIP_CMD_REASON_TICK_FAULT
        assert "Mode change refused: clock fault" in texts(msgs)
        # 1 s of good ticks clears it; then the mode is accepted
        tick(fw, gcs, n=201)
        assert not fw.outputs.flags & FAULT
        gcs.command(md.MAV_CMD_DO_SET_MODE, 1, lib.TWIP_MODE_MANUAL)
        msgs = tick(fw, gcs)
        assert acks(msgs, md.MAV_CMD_DO_SET_MODE)[0].result == md.MAV_RESULT_ACCEPTED
        assert fw.outputs.mode == lib.TWIP_MODE_MANUAL


def test_arming_waits_for_a_healthy_counter():
    fw = Firmware()
    hold_upright(fw, 200)
    fw._k -= 50                                   # set back, disarmed: no mode to stop
    tick(fw)
    assert fw.outputs.flags & FAULT and not fw.outputs.flags & ARMED
    assert lib.twip_arm_check(fw.raw) == lib.TWIP_REASON_TICK_FAULT
    tick(fw, n=200)
    assert lib.twip_arm_check(fw.raw) == lib.TWIP_REASON_NONE
