"""The scripted ground station (hil_sim.gcs) and the SIL run through the command link.

Part 1 drives the GroundStation against a stub vehicle written with pymavlink
alone (so the script's protocol logic — retransmission, refusals, rejected
commands — is checked against an independent MAVLink implementation).
Part 2 runs the whole loop: firmware ↔ mocked Bluetooth link ↔ GroundStation.
"""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavcommon

from hil_sim.btlink import make_link
from hil_sim.gcs import Command, GroundStation, WaitHeartbeat, default_script, f32, load_dialect

m = mavcommon


class _Sink:
    def __init__(self):
        self.buf = bytearray()

    def write(self, b):
        self.buf += b


class StubVehicle:
    """A pymavlink-only vehicle on the vehicle side of a link: answers PARAM_SET
    with PARAM_VALUE and COMMAND_LONG with COMMAND_ACK, sends HEARTBEAT at 1 Hz.
    Knobs: drop the first n requests, refuse a parameter, reject arming n times."""

    def __init__(self, endpoint, *, drop_first=0, refuse=(), reject_arm=0):
        self.ep = endpoint
        self.sink = _Sink()
        self.mav = m.MAVLink(self.sink, 1, 1)
        self.mav.robust_parsing = True
        self.params = {"TRAJ_TYPE": 0.0, "CTRL_INNER": 2.0, "EST_YAW0": 0.0}
        self.drop_first, self.refuse, self.reject_arm = drop_first, set(refuse), reject_arm
        self.armed, self.mode = False, 0
        self.rx = []
        self.next_hb = 0.0

    def tick(self, t):
        for msg in self.mav.parse_buffer(self.ep.read(t)) or ():
            self.rx.append((t, msg))
            name = msg.get_type()
            if name in ("PARAM_SET", "COMMAND_LONG") and self.drop_first > 0:
                self.drop_first -= 1
                continue
            if name == "PARAM_SET":
                if msg.param_id not in self.refuse:
                    self.params[msg.param_id] = msg.param_value
                self.mav.send(m.MAVLink_param_value_message(
                    msg.param_id.encode(), self.params.get(msg.param_id, 0.0), m.MAV_PARAM_TYPE_REAL32,
                    len(self.params), 0))
            elif name == "COMMAND_LONG":
                if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
                    if self.reject_arm > 0:
                        self.reject_arm -= 1
                        res = m.MAV_RESULT_TEMPORARILY_REJECTED
                    else:
                        self.armed, res = True, m.MAV_RESULT_ACCEPTED
                elif msg.command == m.MAV_CMD_DO_SET_MODE:
                    res = m.MAV_RESULT_ACCEPTED if self.armed else m.MAV_RESULT_DENIED
                    if self.armed:
                        self.mode = int(msg.param2)
                else:
                    res = m.MAV_RESULT_UNSUPPORTED
                self.mav.send(m.MAVLink_command_ack_message(msg.command, res, 0, 0, 255, 190))
        if t >= self.next_hb:
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            self.mav.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GROUND_ROVER, m.MAV_AUTOPILOT_GENERIC,
                                                      base, self.mode, m.MAV_STATE_STANDBY, 3))
            self.next_hb += 1.0
        if self.sink.buf:
            self.ep.write(bytes(self.sink.buf), t)
            self.sink.buf.clear()


def run_stub(gcs, veh, t_end, dt=0.005):
    t = 0.0
    while t <= t_end and not gcs.done and not gcs.failed:
        veh.tick(t)
        gcs.poll(t)
        t = round(t + dt, 9)
    return t


def make(script_params=None, settle_s=0.1, **stub):
    link = make_link("ideal")
    gcs = GroundStation(link.ground, dialect=m,
                        script=default_script(m, script_params or {"TRAJ_TYPE": 2, "EST_YAW0": 0.5},
                                              settle_s=settle_s))
    return link, gcs, StubVehicle(link.vehicle, **stub)


# ---------------------------------------------------------------- part 1: protocol logic
def test_default_script_configures_arms_and_tracks_a_stub_vehicle():
    link, gcs, veh = make()
    run_stub(gcs, veh, 10)
    assert gcs.done and not gcs.failures
    assert veh.params["TRAJ_TYPE"] == 2.0 and veh.params["EST_YAW0"] == f32(0.5)
    assert veh.armed and veh.mode == 2
    # what the vehicle received, in order, decoded by pymavlink: the GCS's
    # heartbeat (sysid 255, compid 190, MAV_TYPE_GCS), the two sets, arm, mode
    kinds = [msg.get_type() for _, msg in veh.rx if msg.get_type() != "HEARTBEAT"]
    assert kinds == ["PARAM_SET", "PARAM_SET", "COMMAND_LONG", "COMMAND_LONG"]
    hb = [msg for _, msg in veh.rx if msg.get_type() == "HEARTBEAT"][0]
    assert hb.get_srcSystem() == 255 and hb.get_srcComponent() == 190 and hb.type == m.MAV_TYPE_GCS
    cmds = [msg for _, msg in veh.rx if msg.get_type() == "COMMAND_LONG"]
    assert cmds[0].command == m.MAV_CMD_COMPONENT_ARM_DISARM and cmds[0].param1 == 1
    assert cmds[1].command == m.MAV_CMD_DO_SET_MODE
    assert cmds[1].param1 == m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and cmds[1].param2 == 2
    assert all(msg.target_system == 1 and msg.target_component == 1 for msg in cmds)
    # on an ideal link each request is answered on the vehicle's next tick
    assert [c["latency_s"] for c in gcs.command_log] == pytest.approx([0.005, 0.005])


def test_heartbeat_is_sent_at_one_hertz():
    link, gcs, veh = make()
    gcs.script = []
    t = 0.0
    while t <= 10.01:                                   # the GCS sends at 0, 1, ..., 10 s
        veh.tick(t)
        gcs.poll(t)
        t = round(t + 0.005, 9)
    times = [tt for tt, msg in veh.rx if msg.get_type() == "HEARTBEAT"]
    assert len(times) == 11
    assert np.allclose(np.diff(times), 1.0, atol=0.006)


def test_lost_request_is_retransmitted_after_the_timeout():
    link, gcs, veh = make(drop_first=1)
    run_stub(gcs, veh, 10)
    assert gcs.done
    sets = [t for t, msg in veh.rx if msg.get_type() == "PARAM_SET"]
    assert len(sets) == 3                            # TRAJ_TYPE twice, then EST_YAW0
    assert sets[1] - sets[0] == pytest.approx(gcs.timeout_s, abs=0.006)
    assert gcs.param_log[0]["attempt"] == 2


def test_lost_command_is_resent_with_incremented_confirmation():
    link = make_link("ideal")
    gcs = GroundStation(link.ground, dialect=m, script=[
        WaitHeartbeat(), Command(m.MAV_CMD_COMPONENT_ARM_DISARM, [1], name="arm")])
    veh = StubVehicle(link.vehicle, drop_first=2)
    run_stub(gcs, veh, 10)
    assert gcs.done
    conf = [msg.confirmation for _, msg in veh.rx if msg.get_type() == "COMMAND_LONG"]
    assert conf == [0, 1, 2]


def test_refused_parameter_fails_the_script_with_the_reason():
    link, gcs, veh = make(refuse={"TRAJ_TYPE"})
    run_stub(gcs, veh, 10)
    assert gcs.failed and not gcs.done
    assert "refused" in gcs.failures[0] and "TRAJ_TYPE" in gcs.failures[0]
    assert not veh.armed                               # the script stopped there


def test_temporarily_rejected_arm_is_retried():
    link, gcs, veh = make(reject_arm=3)
    run_stub(gcs, veh, 10)
    assert gcs.done and veh.armed
    results = [c["result"] for c in gcs.command_log if c["command"] == "arm"]
    assert results == [m.MAV_RESULT_TEMPORARILY_REJECTED] * 3 + [m.MAV_RESULT_ACCEPTED]


def test_silent_vehicle_is_a_clear_failure():
    link = make_link("ideal")
    gcs = GroundStation(link.ground, dialect=m, script=[WaitHeartbeat(timeout_s=2.0)])
    t = 0.0
    while t < 3.0 and not gcs.failed:
        gcs.poll(t)
        t += 0.01
    assert gcs.failed and "HEARTBEAT" in gcs.failures[0]


def test_default_dialect_is_mavlink2():
    d = load_dialect()
    assert d.PROTOCOL_MARKER_V2 == 0xFD
    gcs = GroundStation(make_link("ideal").ground)
    gcs.send_heartbeat()
    assert gcs._sink.buf[0] == 0xFD                     # v2 framing only
