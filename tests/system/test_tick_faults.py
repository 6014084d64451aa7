"""Time you can trust (issue 16, "Time"; docs/firmware.md "Time: the tick policy"):
every case of the issue's adversarial campaign against the board's tick counter
as a regression test with its expected reaction, in the realistic world through
the SPP link and the scripted ground station (`pytwip sil --fault ...`):

- the counter's 2^32 wrap while tracking (`--start-tick`): the same run, bit for
  bit, as from tick 0 (a soak over a whole hexagon);
- a timer stuck for 1 s (`tick-stall@T+1`): a tick fault after SAFE_TICK_STALL, a
  controlled stop in BALANCE, still armed and balancing;
- a short stall (0.1 s): no fault, the run unchanged bit for bit;
- the counter set back by 100, jumps of +2000 and +1e9 ticks (`tick-jump@T:N`):
  a tick fault at once, the same controlled stop.

None ends armed and uncontrolled: the body never passes the tip angle while the
firmware reports itself armed (`fell_while_armed`)."""
import json

import numpy as np
import pytest

from hil_sim.faults import FaultSpecError, parse_fault
from hil_sim.runner import fault_reactions, fell_while_armed, run_sil
from pytwip.cli import main
from pytwip.firmware import MODES, lib

RATE = 200.0
ARMED = int(lib.TWIP_FLAG_ARMED)
TICK_FAULT = int(lib.TWIP_FLAG_TICK_FAULT)
#: a realistic circle through the SPP link, released after the stand's 20 s hold
RUN = dict(traj="circle", profile="realistic", link="spp", seed=3, duration_s=15.0)
T_FAULT = 5.0


def _run(*faults, **kw):
    return run_sil(**{**RUN, **kw}, faults=faults)


@pytest.fixture(scope="module")
def clean():
    return _run()


def _same_run(a, b):
    for k in a.log:
        if k == "fault_mask":          # the fault's span (the only difference allowed)
            continue
        assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k
    for k in ("steady_rms_pos_m", "rms_x_full_m", "rms_y_full_m", "t_end_s", "diverged"):
        assert a.summary.get(k) == b.summary.get(k), k


def _controlled_stop(res, t_reaction):
    """BALANCE from the reaction to the end, armed, balancing, brought to a stop."""
    s, log = res.summary, res.log
    assert not s["diverged"] and s["ended_by"] == "duration"
    assert s["fell_while_armed"] is False
    run = log["t_s"] >= t_reaction - 1e-9
    flags = log["fw_flags"][run].astype(np.int64)
    assert np.all(flags & ARMED)                                  # never disarmed ...
    assert np.all(log["mode"][run] == MODES["BALANCE"])           # ... stopped in place
    assert np.all(np.abs(log["tau_l_nm"][run]) + np.abs(log["tau_r_nm"][run]) > 0)  # torque on
    assert np.max(np.abs(log["theta_rad"][run])) < 0.2            # upright throughout
    assert abs(log["v_mps"][-1]) < 0.05                           # at a standstill at the end


@pytest.mark.parametrize("spec, after_s", [
    ("tick-stall@5+1", 0.25 + 1 / RATE),        # SAFE_TICK_STALL 0.25 s, then the next call
    ("tick-jump@5:-100", 0.0),                  # set back by 100: at once
    ("tick-jump@5:2000", 0.0),                  # +2000 ticks (old: 1.18 m error)
    ("tick-jump@5:1000000000", 0.0),            # +1e9 (old: the float32 clock, a fall)
])
def test_each_tick_fault_is_a_controlled_stop(spec, after_s, clean):
    res = _run(spec)
    (r,) = res.summary["fault_reactions"]
    assert r["spec"] == spec and r["mode"] == "BALANCE" and r["armed"]
    assert r["raised"] == ["TICK_FAULT"]
    assert r["after_s"] == pytest.approx(after_s, abs=0.5 / RATE)
    _controlled_stop(res, r["t_reaction_s"])
    # before the fault: the clean run, bit for bit
    pre = res.log["t_s"] < T_FAULT
    assert np.array_equal(res.log["x_m"][pre], clean.log["x_m"][pre])
    # the firmware's clock never jumped: the counters say what the board did
    c = res.summary["clock"]
    assert c["stalls"] + c["jumps"] + c["back"] == 1
    # the fault cleared 1 s of good ticks later (no re-entry of TRACK: BALANCE holds)
    assert not c["fault_active"]
    flags = res.log["fw_flags"].astype(np.int64)
    on = np.flatnonzero(flags & TICK_FAULT)
    assert res.log["t_s"][on[-1]] - res.log["t_s"][on[0]] == pytest.approx(
        1.0 + (1.0 - after_s if spec.startswith("tick-stall") else 0.0), abs=2 / RATE)


def test_a_short_stall_changes_nothing(clean):
    """0.1 s of a repeated tick (under SAFE_TICK_STALL): one period per call, no
    fault; the counter's true value afterwards is no jump. The run is the clean one."""
    res = _run("tick-stall@5+0.1")
    (r,) = res.summary["fault_reactions"]
    assert r["reaction"] == "none" and r["mode"] == "TRACK"
    _same_run(res, clean)
    # 20 ticks of the span: the first delivers a new value, 19 repeat it
    assert res.summary["clock"]["repeated"] == 19 and res.summary["clock"]["stalls"] == 0


def test_the_2_32_wrap_while_tracking_changes_nothing():
    """Soak: the whole feasible hexagon (52.9 s) with the counter started so
    that it wraps about 10 s after the release; the same run as from tick 0."""
    start = 2 ** 32 - int(32 * RATE)
    a = run_sil(traj="hexagon", profile="realistic", link="spp", seed=5)
    b = run_sil(traj="hexagon", profile="realistic", link="spp", seed=5, start_tick=start)
    wrap_t = 32.0 - b.summary["hold_s"]               # the wrap on the run clock
    assert 5.0 < wrap_t < b.summary["t_end_s"] - 30.0
    _same_run(a, b)
    assert b.summary["start_tick"] == start and not b.summary["fell_while_armed"]
    assert b.summary["clock"]["now"] < 20000                      # past the wrap
    assert b.summary["clock"]["now"] == b.summary["clock"]["board"]
    c = b.summary["clock"]
    assert c["stalls"] == c["jumps"] == c["back"] == c["missed"] == 0
    assert np.all(b.log["mode"][b.log["t_s"] >= 0] == MODES["TRACK"])


def test_the_wrap_on_the_direct_path_too():
    a = run_sil(traj="circle", profile="realistic", link="none", seed=2, duration_s=12)
    b = run_sil(traj="circle", profile="realistic", link="none", seed=2, duration_s=12,
                start_tick=2 ** 32 - int((20 + 5) * RATE))   # 5 s after the 20 s hold
    _same_run(a, b)


def test_fell_while_armed_and_the_reactions_from_a_log():
    """The two summary figures from a made-up log: a body past the tip angle
    while armed; a fault answered by a disarm (tip-over) 0.1 s later."""
    t = np.arange(0, 2, 0.005)
    theta = np.where(t > 1.0, 1.0, 0.0)
    flags = np.full(t.size, ARMED, dtype=float)
    log = {"t_s": t, "theta_rad": theta, "fw_flags": flags, "mode": np.full(t.size, 2.0)}
    f = fell_while_armed(log, 0.7)
    assert f["fell_while_armed"] and f["fell_while_armed_t_s"] == pytest.approx(1.005)
    flags[t > 1.0] = int(lib.TWIP_FLAG_TIP_LATCHED)      # disarmed on that tick: no
    assert not fell_while_armed(log, 0.7)["fell_while_armed"]
    log["mode"][t > 1.0] = 0.0
    (r,) = fault_reactions(log, [parse_fault("tick-jump@0.9:5")], 0.005)
    assert r["reaction"] == "IDLE, disarmed (tip_latched)"
    assert r["after_s"] == pytest.approx(0.105) and r["cleared"] == ["ARMED"]


@pytest.mark.parametrize("spec", ["tick-jump@5:0", "tick-jump@5:1.5", "tick-jump@5",
                                  "tick-stall@5", "tick-stall@5+0", "tick-jump@5+1:3",
                                  "tick-jump@5:4294967296"])
def test_bad_tick_fault_specs_are_refused(spec):
    with pytest.raises(FaultSpecError):
        parse_fault(spec)


def test_tick_fault_specs():
    f = parse_fault("tick-jump@2.5:-100")
    assert f.kind == "tick-jump" and f.ticks == -100 and f.as_dict()["ticks"] == -100
    assert parse_fault("tick-jump@1:1e9").ticks == 10 ** 9
    g = parse_fault("tick-stall@3+1")
    assert g.duration_s == 1.0 and g.active(3.5) and not g.active(4.0)


def test_cli_start_tick_and_tick_faults(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["sil", "--traj", "circle", "--duration", "8", "--start-tick", "4294961296",
               "--fault", "tick-jump@4:2000", "--out", str(out), "--no-plot"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "firmware's reaction to tick-jump@4:2000: BALANCE (tick_fault) at 4.000 s" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["start_tick"] == 4294961296 and s["fell_while_armed"] is False
    assert s["fault_reactions"][0]["raised"] == ["TICK_FAULT"]
    with pytest.raises(SystemExit) as e:
        main(["sil", "--traj", "circle", "--start-tick", "4294967296", "--out", str(tmp_path / "x")])
    assert e.value.code == 2
    assert main(["sil", "--traj", "circle", "--fault", "tick-jump@4:0.5",
                 "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_batch_vehicle_with_a_start_tick_and_a_tick_fault_is_the_single_run():
    from hil_sim.batch import run_batch
    start = 2 ** 32 - int(22 * RATE)                  # wraps 2 s after the 20 s hold
    faults = [["tick-jump@4:2000"]]
    b = run_batch("circle", "2S-B", seeds=[2], duration_s=6.0, profile="realistic",
                  faults=faults, columns=None, log_every=1, start_tick=start)
    r = run_sil("circle", "2S-B", duration_s=6.0, seed=2, profile="realistic", link="none",
                faults=faults[0], start_tick=start)
    for col, want in r.log.items():
        assert np.array_equal(b.log[col][0], want, equal_nan=True), col
    assert r.summary["fault_reactions"][0]["mode"] == "BALANCE"


def test_a_keyed_run_across_the_wrap_is_the_run_from_tick_0():
    """A signed session (docs/security.md) whose counter wraps while tracking, or
    starts elsewhere, is the one from tick 0: the same frames checked and
    accepted, the same signing timestamp at the end. (The firmware's timestamp
    advances with its clock from its first step, wrap-safe; here the ground
    station's newer timestamps also carry it forward, so this run alone would not
    see a timestamp that failed to advance across the wrap.)"""
    from pytwip.firmware import Firmware
    key = bytes(range(1, 33))
    made = []

    def factory(*args, **kwargs):
        made.append(Firmware(*args, **kwargs))
        return made[-1]

    kw = dict(traj="circle", profile="realistic", link="spp", seed=4, duration_s=12.0,
              signing_key=key, firmware_factory=factory)
    a = run_sil(**kw)
    b = run_sil(**kw, start_tick=2 ** 32 - int(30 * RATE))   # wraps ~8 s after the release
    c = run_sil(**kw, start_tick=12345)
    _same_run(a, b)
    _same_run(a, c)
    ts = [fw.signing_timestamp() for fw in made]
    assert ts[0] > 0 and ts[0] == ts[1] == ts[2]
    fa = a.summary["link"]["firmware"]
    assert fa["sig_ok"] > 0
    for r in (b, c):
        f = r.summary["link"]["firmware"]
        assert f["rx_frames"] == fa["rx_frames"] and f["tx_frames"] == fa["tx_frames"]
        assert f["sig_ok"] == fa["sig_ok"]
