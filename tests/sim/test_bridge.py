"""`pytwip sil --gcs tcp:...` driven by a separate pymavlink process.

The simulator runs as one subprocess (listening on a free loopback port,
paced to the wall clock); the client below runs as another, built only on
pymavlink's ``mavutil`` (as a user's script or MAVProxy would connect). It
waits for the vehicle's heartbeat, sets and reads back parameters, arms,
switches to TRACK and records what the vehicle reports; the test checks the
vehicle armed, tracked the circle and that the simulator's summary saw it.
Everything is bounded in time; both processes are killed on failure.
"""
import json
import math
import subprocess
import sys
import time

import pytest

CLIENT = r'''
import json, math, os, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

port, budget = int(sys.argv[1]), float(sys.argv[2])
deadline = time.monotonic() + budget
out = {"steps": [], "heartbeats": [], "positions": [], "attitudes": [], "params": {}, "acks": []}

def done(ok, why=""):
    out["ok"], out["why"] = ok, why
    print(json.dumps(out), flush=True)
    sys.exit(0 if ok else 1)

conn = None
while conn is None:
    try:
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                          source_component=190, dialect="common", retries=0)
    except OSError:
        if time.monotonic() > deadline:
            done(False, "could not connect")
        time.sleep(0.2)
try:
    import pytwip.mavlink_dialect as dialect          # the firmware's own dialect, when built
    conn.mav = dialect.MAVLink(conn, srcSystem=255, srcComponent=190)
    conn.mav.robust_parsing = True
except ImportError:
    dialect = mavutil.mavlink
m = dialect
last_hb = [0.0]

def pump(timeout=0.05):
    """Receive one message (or None) and keep our 1 Hz heartbeat going."""
    now = time.monotonic()
    if now - last_hb[0] >= 1.0:
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        last_hb[0] = now
    if now > deadline:
        done(False, "time budget exhausted at step " + (out["steps"][-1] if out["steps"] else "start"))
    msg = conn.recv_match(blocking=True, timeout=timeout)
    if msg is None or msg.get_type() == "BAD_DATA":
        return None
    if msg.get_srcSystem() != 1:
        return msg
    t = msg.get_type()
    if t == "HEARTBEAT":
        out["heartbeats"].append([time.monotonic(), msg.custom_mode, msg.base_mode, msg.type])
    elif t == "LOCAL_POSITION_NED":
        out["positions"].append([time.monotonic(), msg.x, msg.y, msg.z])
    elif t == "ATTITUDE":
        out["attitudes"].append([time.monotonic(), msg.pitch])
    return msg

def wait_for(pred, timeout, what):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        msg = pump()
        if msg is not None and pred(msg):
            return msg
    done(False, f"timeout waiting for {what}")

wait_for(lambda x: x.get_type() == "HEARTBEAT" and x.get_srcSystem() == 1, 10, "vehicle heartbeat")
out["steps"].append("heartbeat")

types = {}

def param_read(name):
    for attempt in range(5):
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            msg = pump()
            if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                types[name] = msg.param_type
                return msg.param_value
    done(False, f"no PARAM_VALUE for read of {name}")

def param_set(name, value):
    for attempt in range(5):
        conn.mav.param_set_send(1, 1, name.encode(), float(value), types[name])
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            msg = pump()
            if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                out["params"][name] = msg.param_value
                return msg.param_value
    done(False, f"no PARAM_VALUE for {name}")

for name, value in (("TRAJ_TYPE", 0), ("CTRL_INNER", 2), ("CTRL_OUTER", 1)):
    param_read(name)                      # learn its type (and that it exists)
    if param_set(name, value) != value:
        done(False, f"vehicle refused {name}={value}")
    if param_read(name) != value:
        done(False, f"read-back of {name} differs")
out["steps"].append("params")

def command(cmd, *params):
    p = list(params) + [0] * (7 - len(params))
    for attempt in range(150):   # the realistic stand's calibration refuses arming for ~20 s
        conn.mav.command_long_send(1, 1, cmd, 0, *p)
        t_end = time.monotonic() + 1.0
        ack = None
        while time.monotonic() < t_end and ack is None:
            msg = pump()
            if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                ack = msg
        if ack is None:
            continue
        out["acks"].append([cmd, ack.result])
        if ack.result == m.MAV_RESULT_ACCEPTED:
            return
        if ack.result != m.MAV_RESULT_TEMPORARILY_REJECTED:
            done(False, f"command {cmd} refused: {ack.result}")
        time.sleep(0.2)
    done(False, f"command {cmd} never accepted")

command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
out["steps"].append("armed")
command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)
out["steps"].append("track")
wait_for(lambda x: x.get_type() == "HEARTBEAT" and x.get_srcSystem() == 1 and x.custom_mode == 2
         and (x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED), 5, "a TRACK heartbeat")
t_track = time.monotonic()
out["t_track"] = t_track
while time.monotonic() - t_track < 3.5:      # watch it track
    pump()
out["steps"].append("watched")
conn.close()
done(True)
'''


def _kill(p):
    if p.poll() is None:
        p.kill()
        p.wait(timeout=10)


@pytest.mark.slow
def test_real_pymavlink_client_arms_and_tracks_through_the_bridge(tmp_path, free_port, pkg_env):
    # pkg_env: the subprocesses run the pytwip this test imported (site-packages
    # after `pip install`, the checkout for an in-place build), never a source
    # tree without the compiled extension
    port = free_port
    env = pkg_env
    out_dir = tmp_path / "run"
    # REF_MODE=0: the paper's raw circle, moving from the release (the feasible
    # reference waits 1.5 s (REF_START_S) of these 5 at the start point; docs/model.md §3.7)
    # --sensor: the world the radius bounds were set on (the ideal actuator, no GM range
    # bias, misalignment or vibration; the realistic defaults since the hard-defaults
    # commit: motor.model 1, 0.03 m, 0.5 deg, on, where the radius drifts to ~0.6 m)
    sim = subprocess.Popen([sys.executable, "-m", "pytwip.cli", "sil", "--traj", "circle",
                            "--set", "REF_MODE=0", "--sensor",
                            "motor.model=0,uwb.gm_sigma_m=0,imu.misalign_sigma_deg=0,"
                            "imu.vib_accel_mg_per_radps=0,imu.vib_gyro_dps_per_radps=0",
                            "--gcs", f"tcp:127.0.0.1:{port}", "--realtime", "--duration", "5",
                            "--wait-timeout", "60", "--no-plot", "--out", str(out_dir), "--json"],
                           cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    script = tmp_path / "client.py"
    script.write_text(CLIENT)
    client = subprocess.Popen([sys.executable, str(script), str(port), "80"], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        try:
            c_out, c_err = client.communicate(timeout=120)
        finally:
            _kill(client)
        if client.returncode != 0:
            _kill(sim)
        s_out, s_err = sim.communicate(timeout=60)
    finally:
        _kill(client)
        _kill(sim)
    assert client.returncode == 0, f"client: {c_out[-2000:]}\n{c_err[-2000:]}\nsim: {s_err[-3000:]}"
    res = json.loads(c_out.strip().splitlines()[-1])
    assert res["ok"], res["why"]
    assert res["steps"] == ["heartbeat", "params", "armed", "track", "watched"]
    # the stand's UWB calibration (UWB_CAL_N, a pre-arm check) refused the first arming
    # attempts as TEMPORARILY_REJECTED (1); the client's retries armed it once done
    arms = [a[1] for a in res["acks"] if a[0] == 400]
    assert arms[0] == 1 and arms[-1] == 0 and set(arms[:-1]) == {1}
    assert sim.returncode == 0, s_err[-3000:]
    assert "listening on tcp:127.0.0.1:%d" % port in s_err

    # the vehicle reported itself armed in TRACK (heartbeat custom_mode 2)
    armed_flag = 128                                   # MAV_MODE_FLAG_SAFETY_ARMED
    hb_after = [h for h in res["heartbeats"] if h[0] > res["t_track"]]
    assert hb_after and all(h[1] == 2 and h[2] & armed_flag for h in hb_after)
    assert all(h[3] == 10 for h in res["heartbeats"])  # MAV_TYPE_GROUND_ROVER

    # ... and moved along the unit circle centred at the origin (X = x_ned, Y = -y_ned)
    pos = [(t, x, -y) for t, x, y, _ in res["positions"] if t > res["t_track"] + 1.5]
    assert len(pos) >= 5
    radii = [math.hypot(x, y) for _, x, y in pos]
    assert all(0.7 < r < 1.3 for r in radii), radii
    ang = [math.atan2(y, x) for _, x, y in pos]
    turned = sum(math.atan2(math.sin(b - a), math.cos(b - a)) for a, b in zip(ang, ang[1:]))
    dt = pos[-1][0] - pos[0][0]
    assert turned > 0.2 * dt, (turned, dt)            # counter-clockwise, near 0.5 rad/s
    assert turned < 1.0 * dt

    # the simulator's own summary saw the same session
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["released"] is True
    assert summary["link_kind"] == "spp"
    g = summary["link"]["ground"]
    assert g["scripted"] is False
    assert g["frames_tx_by_type"]["COMMAND_LONG"] >= 2 and g["frames_tx_by_type"]["PARAM_SET"] >= 3
    assert g["frames_rx_by_type"]["HEARTBEAT"] >= 3
    lat = g["command_latency_s"]
    assert lat["n"] >= 2 and lat["min"] > 0
    assert not summary["diverged"]
