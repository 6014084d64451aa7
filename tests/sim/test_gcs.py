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
        self.types = {"TRAJ_TYPE": m.MAV_PARAM_TYPE_UINT32, "CTRL_INNER": m.MAV_PARAM_TYPE_UINT32}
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
            if name == "PARAM_REQUEST_READ":
                self.mav.send(m.MAVLink_param_value_message(
                    msg.param_id.encode(), self.params.get(msg.param_id, 0.0),
                    self.types.get(msg.param_id, m.MAV_PARAM_TYPE_REAL32), len(self.params), 0))
            elif name == "PARAM_SET":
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
    assert kinds == ["PARAM_REQUEST_READ", "PARAM_SET"] * 2 + ["COMMAND_LONG", "COMMAND_LONG"]
    sets = [msg for _, msg in veh.rx if msg.get_type() == "PARAM_SET"]
    assert [(x.param_id, x.param_value, x.param_type) for x in sets] == [
        ("TRAJ_TYPE", 2.0, m.MAV_PARAM_TYPE_UINT32), ("EST_YAW0", f32(0.5), m.MAV_PARAM_TYPE_REAL32)]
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
    set_log = [p for p in gcs.param_log if p["op"] == "set"]
    assert set_log[0]["attempt"] == 2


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
    # a refusal is only concluded from two PARAM_SETs answered with the old value
    assert sum(1 for _, msg in veh.rx if msg.get_type() == "PARAM_SET") == 2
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


# ---------------------------------------------------------------- part 2: the whole loop
from hil_sim.runner import SilError, run_sil  # noqa: E402
from pytwip.firmware import Firmware  # noqa: E402

needs_link = pytest.mark.skipif(not hasattr(Firmware, "link_rx"),
                                reason="firmware built without the command link")
DT = 1.0 / Firmware().get_param("SYS_RATE_HZ")


@pytest.fixture(scope="module")
def spp_run():
    return run_sil("circle", duration_s=10.0, link="spp")


@pytest.mark.slow
@needs_link
def test_scripted_run_arms_and_tracks_over_spp(spp_run):
    r = spp_run
    s, log, g = r.summary, r.log, r.gcs
    assert s["released"] and s["ended_by"] == "duration" and not s["diverged"]
    assert g.done and not g.failures
    assert [e for _, e in g.events] == ["wait heartbeat", "set TRAJ_TYPE = 0", "set CTRL_INNER = 2",
                                        "set CTRL_OUTER = 1", f"set UWB_CAL_X = {f32(1.3):g}",
                                        f"set UWB_CAL_Y = {f32(-0.3):g}", "set UWB_CAL_EN = 1",
                                        f"set EST_YAW0 = {f32(2 * math.pi / 3):g}",
                                        "settle", "arm", "mode TRACK", "heartbeat TRACK"]
    t = log["t_s"]
    assert np.all(log["mode"][t < 0] == 0) and np.all(log["mode"][t >= 0] == 2)
    # the release tick is the trajectory's t = 0: x_r = cos 0, y_r = sin 0, delta_r = pi/2
    k0 = int(np.argmax(t >= 0))
    assert t[k0] == 0.0
    assert (log["ref_x_m"][k0], log["ref_y_m"][k0]) == pytest.approx((1.0, 0.0), abs=1e-6)
    assert log["ref_delta_rad"][k0] == pytest.approx(math.pi / 2, abs=1e-6)
    # release = the tick the firmware acted on DO_SET_MODE: after the command had
    # crossed the link, before its ACK came back across it
    cfg = r.link.config
    mode_cmd = g.command_log[-1]
    assert mode_cmd["command"] == "mode TRACK" and mode_cmd["result"] == 0
    assert mode_cmd["t_send_s"] + cfg.latency_base_s <= s["hold_s"] <= mode_cmd["t_ack_s"] - cfg.latency_base_s
    # ... which came after the 1 s of settling that followed the last parameter echo
    t_settled = [t for t, e in g.events if e == "settle"][0]
    t_last_param = [t for t, e in g.events if e.startswith("set EST_YAW0")][0]
    assert t_settled == pytest.approx(t_last_param + 1.0, abs=DT)
    assert s["hold_s"] > t_settled
    # the firmware was configured over the link
    assert r.params["TRAJ_TYPE"] == 0 and r.params["EST_YAW0"] == pytest.approx(2 * math.pi / 3, abs=1e-6)
    # ... and it tracks as well as ever
    assert s["tilt_settling_s"] <= 1.55
    pos_err = np.hypot(log["x_m"] - log["ref_x_m"], log["y_m"] - log["ref_y_m"])
    assert pos_err[t > 8].max() < 0.01                 # as tests/system/test_sil.py asks of the direct path


@pytest.mark.slow
@needs_link
def test_summary_link_stats_agree_with_each_other(spp_run):
    s = spp_run.summary
    L = s["link"]
    mock, g = L["mock"], L["ground"]
    assert L["kind"] == "spp" and mock["kind"] == "spp"
    v2g, g2v = mock["vehicle_to_ground"], mock["ground_to_vehicle"]
    # the ground station's byte counts are the mock's, and nothing was lost on the paper link
    assert g["bytes_tx"] == g2v["bytes_offered"] == g2v["bytes_delivered"]
    assert g["bytes_rx"] == v2g["bytes_delivered"] > 0
    assert v2g["bytes_dropped"] == 0 and g2v["bytes_dropped"] == 0
    assert g["bad_frames_rx"] == {} and g["v1_frames_rx"] == 0 and g["foreign_frames_rx"] == 0
    assert g["frames_tx_by_type"]["PARAM_SET"] == 7 and g["frames_tx_by_type"]["COMMAND_LONG"] == 2
    assert L["firmware"]  # the firmware's own counters are in the summary
    assert L["release_at_boot_s"] == pytest.approx(s["hold_s"])


@pytest.mark.slow
@needs_link
def test_command_latency_is_the_links_round_trip(spp_run):
    cfg = spp_run.link.config
    g = spp_run.summary["link"]["ground"]
    lat = [c["latency_s"] for c in g["commands"]] + [p["latency_s"] for p in spp_run.gcs.param_log]
    assert len(lat) == 16                                # 7 reads, 7 sets, arm, mode
    # request and reply each take at least the base latency; at most base + the jitter's
    # truncation, plus one tick each for the firmware to parse and the GCS to poll, plus
    # the serialisation of what is queued ahead (a few frames at the link's capacity)
    lo = 2 * cfg.latency_base_s
    hi = 2 * (cfg.latency_base_s + cfg.latency_jitter_max_s) + 2 * DT + 300 / cfg.capacity_Bps
    assert all(lo <= x <= hi for x in lat), (lo, hi, lat)
    # the jitter is drawn per write: the latencies are not all equal
    assert len({round(x, 6) for x in lat}) > 1


@needs_link
def test_ble_run_also_arms_and_tracks():
    r = run_sil("circle", duration_s=6.0, link="ble")
    s, g = r.summary, r.gcs
    assert s["released"] and not s["diverged"] and g.done
    cfg = r.link.config
    lat = [c["latency_s"] for c in g.command_log]
    # each way: wait for the next connection event (<= one interval) + stack time
    assert all(2 * cfg.stack_latency_min_s <= x <= 2 * (cfg.conn_interval_s + cfg.stack_latency_max_s) + 2 * DT
               for x in lat), lat
    assert s["tilt_settling_s"] <= 1.6
    assert s["link"]["mock"]["kind"] == "ble"


@pytest.mark.slow
@needs_link
def test_link_does_not_degrade_the_closed_loop():
    """The same circle through the direct API and through SPP: only the release
    instant differs, so the figures of merit agree closely."""
    a = run_sil("circle", duration_s=15.0, link="none").summary
    b = run_sil("circle", duration_s=15.0, link="spp").summary
    assert b["tilt_settling_s"] == pytest.approx(a["tilt_settling_s"], abs=0.1)
    assert b["rms_x_m"] == pytest.approx(a["rms_x_m"], abs=0.001)
    assert b["rms_y_m"] == pytest.approx(a["rms_y_m"], abs=0.001)
    assert b["cfi"] == pytest.approx(a["cfi"], rel=0.1)


@needs_link
def test_ground_station_that_cannot_finish_is_a_clear_error():
    # the script needs 1 s of settling after its parameter writes: 0.5 s is not enough
    with pytest.raises(SilError, match="did not get the vehicle armed into TRACK within 0.5 s"):
        run_sil("circle", duration_s=2.0, link="spp", release_timeout_s=0.5)


@needs_link
def test_link_runs_are_deterministic():
    a = run_sil("circle", duration_s=2.0, link="spp", seed=3)
    b = run_sil("circle", duration_s=2.0, link="spp", seed=3)
    assert a.summary["hold_s"] == b.summary["hold_s"]
    assert [c["latency_s"] for c in a.gcs.command_log] == [c["latency_s"] for c in b.gcs.command_log]
    assert np.array_equal(a.log["theta_rad"], b.log["theta_rad"], equal_nan=True)


def test_cli_refuses_gcs_without_a_link(capsys):
    from pytwip.cli import main
    assert main(["sil", "--gcs", "tcp:127.0.0.1:5760", "--link", "none"]) == 2
    assert "--gcs needs a link" in capsys.readouterr().err


@pytest.mark.parametrize("spec", ["udp:127.0.0.1:5760", "tcp:127.0.0.1", "tcp:localhost:http", "tcp::5760"])
def test_cli_refuses_a_malformed_gcs_endpoint(spec, capsys):
    from pytwip.cli import main
    assert main(["sil", "--gcs", spec]) == 2
    err = capsys.readouterr().err
    assert "--gcs expects tcp:HOST:PORT" in err or "is not a number" in err


TELEMETRY_RATE_PARAMS = {"ATTITUDE": "TEL_ATT_HZ", "LOCAL_POSITION_NED": "TEL_POS_HZ",
                         "SYS_STATUS": "TEL_SYS_HZ", "TWIP_TRACKING": "TEL_TRK_HZ"}


@pytest.mark.slow
@needs_link
def test_telemetry_arrives_at_its_configured_rates(spp_run):
    g, params = spp_run.gcs, spp_run.params
    t_end = g.t_last_s
    expected = {name: params[p] for name, p in TELEMETRY_RATE_PARAMS.items()}
    expected["HEARTBEAT"] = 1.0
    for name, hz in expected.items():
        assert hz > 0, name
        ts = np.array(g.arrivals.get(name, []))
        # count arrivals over a window starting 1 s after the first one
        t0 = ts[0] + 1.0
        n = int(np.sum(ts >= t0))
        want = hz * (t_end - t0)
        assert abs(n - want) <= 2 + 0.02 * want, (name, n, want)


@pytest.mark.slow
@needs_link
def test_telemetry_content_matches_the_firmware(spp_run):
    """ATTITUDE pitch is theta; LOCAL_POSITION_NED is (X, -Y); times in controller ms."""
    log, g = spp_run.log, spp_run.gcs
    k_rel = int(np.argmax(log["t_s"] >= 0))
    t_boot = (np.arange(log["t_s"].size) - k_rel) * DT + spp_run.summary["hold_s"]
    att = g.series_arrays("ATTITUDE")
    pos = g.series_arrays("LOCAL_POSITION_NED")
    for arr, cols in ((att, [("pitch", "est_theta_rad", 1.0)]),
                      (pos, [("x", "est_x_m", 1.0), ("y", "est_y_m", -1.0)])):
        k = np.rint(arr["time_boot_ms"] / 1000.0 / DT).astype(int)   # the tick it was sampled at
        assert np.all(arr["t_s"] >= t_boot[k] - 1e-9)               # arrives after it was sampled
        for field, col, sign in cols:
            np.testing.assert_allclose(arr[field], sign * log[col][k], atol=1e-5)


@pytest.mark.slow
@needs_link
def test_heartbeat_loss_in_track_balances_then_stops_upright():
    """A ground station that stops its heartbeat 3 s into the run: the vehicle
    switches from TRACK to BALANCE after FS_GCS_HOLD_S, later stops, never falls."""
    from hil_sim.gcs import Command, GroundStation, Wait, WaitHeartbeat

    d = load_dialect()

    def ground(ep):
        return GroundStation(ep, dialect=d, heartbeat_stop_s=3.0, script=[
            WaitHeartbeat(), Wait(1.0),
            Command(d.MAV_CMD_COMPONENT_ARM_DISARM, [1], name="arm"),
            Command(d.MAV_CMD_DO_SET_MODE, [d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2], name="track")])

    r = run_sil("circle", duration_s=16.0, link="spp", ground=ground, release_modes=("TRACK",))
    fwp = Firmware().params()
    hold, stop = fwp["FS_GCS_HOLD_S"], fwp["FS_GCS_STOP_S"]
    log, s = r.log, r.summary
    assert s["released"] and s["ended_by"] == "duration"
    t_boot = log["t_s"] + s["hold_s"]
    mode = log["mode"]
    # the GCS's last heartbeat left at t = 2 s (1 Hz from t = 0, none from 3 s on) and
    # reached the vehicle after the link's latency; HOLD follows FS_GCS_HOLD_S later
    cfg = r.link.config
    t_last_hb = 2.0
    k_bal = int(np.argmax((mode == 1) & (log["t_s"] >= 0)))
    assert mode[k_bal - 1] == 2 and log["t_s"][k_bal] > 0
    lo = t_last_hb + cfg.latency_base_s + hold
    hi = t_last_hb + cfg.latency_base_s + cfg.latency_jitter_max_s + hold + 2 * DT
    assert lo - 1e-9 <= t_boot[k_bal] <= hi, (lo, t_boot[k_bal], hi)
    assert np.all(mode[k_bal:] == 1)                     # BALANCE from then on, never back to TRACK
    fs = s["link"]["firmware"]
    assert fs["failsafe_holds"] == 1 and fs["failsafe_stops"] == 1 and fs["failsafe"] == 2
    # upright throughout (never tipped: no drop to IDLE; the stop from 0.5 m/s leans
    # it ~0.25 rad) and, after the stop, at a standstill
    tip = Firmware().get_param("SAFE_TIP_RAD")
    assert np.all(mode[log["t_s"] >= 0] != 0)
    assert np.abs(log["theta_rad"][log["t_s"] > 2.0]).max() < 0.8 * tip
    late = t_boot > 3.0 + stop + 2.0
    assert np.abs(log["v_mps"][late]).max() < 0.02
    assert np.abs(log["theta_rad"][late]).max() < 0.01


@pytest.mark.slow
@needs_link
def test_lossy_link_still_gets_the_vehicle_tracking():
    """SPP through a soft UART (0.5 % byte loss + 0.5 % corruption, stalls): frames
    are lost both ways, the ground station retransmits, the run still starts and
    every loss is counted where it happened."""
    r = run_sil("circle", duration_s=3.0, link="spp", link_options={"preset": "hc05-115200-softserial"})
    s, g = r.summary, r.gcs
    assert s["released"] and g.done and not s["diverged"]
    mock = s["link"]["mock"]
    lost_up = mock["ground_to_vehicle"]["bytes_dropped"] + mock["ground_to_vehicle"]["bytes_corrupted"]
    lost_down = mock["vehicle_to_ground"]["bytes_dropped"] + mock["vehicle_to_ground"]["bytes_corrupted"]
    assert lost_up > 0 and lost_down > 0
    fw = s["link"]["firmware"]
    assert fw["drop_bad_crc"] + fw["drop_unknown_msgid"] + fw["drop_bad_length"] > 0
    assert sum(g.bad_frames.values()) > 0
    # some request needed more than one attempt
    assert max([p["attempt"] for p in g.param_log] + [c["attempt"] for c in g.command_log]) > 1
