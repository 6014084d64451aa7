"""Fault injection: parsing the specs (hil_sim.faults), each fault acting in the
world (hil_sim.world.World, driven directly) at its time on the run clock and
only then, without shifting any random draw, and the faults of a closed-loop
run on the rig (the log's fault mask, the summary, the plot's spans, the
command link's outage)."""
import numpy as np
import pytest

from hil_sim.faults import FaultSchedule, FaultSpecError, parse_fault
from hil_sim.runner import run_sil
from twiptest import drive, make_world


# ----------------------------------------------------------------- parsing
@pytest.mark.parametrize("spec, want", [
    ("uwb-dropout@10+2", dict(kind="uwb-dropout", t_s=10.0, duration_s=2.0)),
    ("uwb-nlos@5+20:0.5", dict(kind="uwb-nlos", t_s=5.0, duration_s=20.0, bias_m=0.5, anchor=0)),
    ("uwb-nlos@5.5+1e1:0.25:3", dict(kind="uwb-nlos", t_s=5.5, duration_s=10.0, bias_m=0.25, anchor=3)),
    ("push@12:3", dict(kind="push", t_s=12.0, duration_s=0.0, impulse_ns=3.0)),
    ("push@0:-1.5", dict(kind="push", t_s=0.0, impulse_ns=-1.5)),
    ("imu-stuck@3+0.5", dict(kind="imu-stuck", t_s=3.0, duration_s=0.5)),
    ("encoder-glitch@4", dict(kind="encoder-glitch", t_s=4.0, wheel="left")),
    ("encoder-glitch@4:Right", dict(kind="encoder-glitch", t_s=4.0, wheel="right")),
    ("encoder-glitch@4:both", dict(kind="encoder-glitch", wheel="both")),
    ("link-loss@1+1", dict(kind="link-loss", t_s=1.0, duration_s=1.0)),
    ("link-garbage@2+20:8000", dict(kind="link-garbage", t_s=2.0, duration_s=20.0, rate_Bps=8000.0)),
    ("link-garbage@0+0.5:1e4", dict(kind="link-garbage", t_s=0.0, duration_s=0.5, rate_Bps=1e4)),
    ("  UWB-Dropout@1+2 ", dict(kind="uwb-dropout", t_s=1.0, duration_s=2.0)),
])
def test_parse_good(spec, want):
    f = parse_fault(spec)
    for k, v in want.items():
        assert getattr(f, k) == v, k


@pytest.mark.parametrize("spec, msg", [
    ("foo@1", "unknown fault 'foo'.*uwb-dropout@T\\+D"),
    ("uwb-dropout", "missing '@T'"),
    ("uwb-dropout@", "missing '@T'"),
    ("uwb-dropout@1", "needs a duration"),
    ("uwb-dropout@1+0", "D must be > 0"),
    ("uwb-dropout@1+-2", "D must be > 0"),
    ("uwb-dropout@-1+2", "T must be >= 0"),
    ("uwb-dropout@a+2", "time T 'a' is not a number"),
    ("uwb-dropout@1+2:3", "wrong number of ':'"),
    ("uwb-nlos@1+2", "wrong number of ':'.*BIAS"),
    ("uwb-nlos@1+2:0", "BIAS must be > 0"),
    ("uwb-nlos@1+2:0.5:4", "ANCHOR must be 0..3"),
    ("uwb-nlos@1+2:0.5:x", "ANCHOR must be an integer"),
    ("uwb-nlos@1+2:0.5:1:2", "wrong number"),
    ("push@1", "wrong number of ':'.*IMPULSE"),
    ("push@1+2:3", "instantaneous"),
    ("push@1:0", "non-zero"),
    ("push@1:nan", "not a number"),
    ("push@1:inf", "not a number"),
    ("encoder-glitch@1:top", "left, right, both"),
    ("encoder-glitch@1+1", "instantaneous"),
    ("link-loss@2", "needs a duration"),
    ("link-garbage@2+1", "wrong number of ':'.*BYTES_PER_S"),
    ("link-garbage@2:8000", "needs a duration"),
    ("link-garbage@2+1:0", "BYTES_PER_S must be > 0"),
    ("link-garbage@2+1:-5", "BYTES_PER_S must be > 0"),
    ("link-garbage@2+1:2e6", "BYTES_PER_S must be > 0 and <= 1e\\+06"),
    ("link-garbage@2+1:x", "BYTES_PER_S 'x' is not a number"),
    ("imu-stuck@1+x", "duration D 'x' is not a number"),
])
def test_parse_malformed(spec, msg):
    with pytest.raises(FaultSpecError, match=msg):
        parse_fault(spec)


def test_fault_spec_error_is_value_error_and_cli_reports_it(capsys):
    from pytwip.cli import main

    assert issubclass(FaultSpecError, ValueError)
    assert main(["sil", "--fault", "push@1", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert "push@T:IMPULSE" in err


def test_schedule_active_and_fire_once():
    s = FaultSchedule.from_specs(["uwb-dropout@1+2", "push@3:1", "uwb-nlos@0+1:0.4:2",
                                  "uwb-nlos@0.5+1:0.1:2"])
    assert not s.any_active("uwb-dropout", None)
    assert not s.any_active("uwb-dropout", 0.999)
    assert s.any_active("uwb-dropout", 1.0) and s.any_active("uwb-dropout", 2.999)
    assert not s.any_active("uwb-dropout", 3.0)
    assert s.fire("push", 2.99) == [] and s.fire("push", None) == []
    assert [f.spec for f in s.fire("push", 3.0)] == ["push@3:1"]
    assert s.fire("push", 3.1) == []                          # only once
    assert s.nlos_bias_m(0.7, 4) == (0.0, 0.0, pytest.approx(0.5), 0.0)   # biases add up
    assert s.nlos_bias_m(1.2, 4) == (0.0, 0.0, 0.1, 0.0)
    assert s.spans()[0] == (1.0, 3.0, "uwb-dropout@1+2")
    s.reset()
    assert len(s.fire("push", 5.0)) == 1


# ----------------------------------------------------------------- in the world
REL = 20                       # the release tick of the world-level tests (t = 0)
STATE = [0.3, -0.4, 0.7, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0]


def _pair(profile, faults, ticks=200, sensor=None, tau=None, before=None, seeds=(3,)):
    """A clean world and the same world with ``faults``, driven alike (released
    at REL); returns (world, drive) of each."""
    out = []
    for f in (None, faults):
        w = make_world(profile, n=len(seeds), seeds=list(seeds), sensor=sensor, faults=f,
                       state0=STATE)
        out.append((w, drive(w, ticks, release_tick=REL, tau=tau,
                             before=(lambda k, w=w: before(w, k)) if before else None)))
    return out


def _wheels_turn(w, k):
    """The wheels turn and the tilt changes, so the encoders and the IMU change."""
    w.view["state"][:, 7:9] = 0.01 * k
    w.view["state"][:, 5] = 0.05 + 0.001 * k


def _in(t, t0, t1):
    return (t >= t0 - 1e-9) & (t < t1 - 1e-9)


@pytest.mark.parametrize("profile", ["realistic", "paper"])
def test_imu_stuck_freezes_the_burst_for_its_span_only(profile):
    """imu-stuck@T+D: the data registers keep their contents for T <= t < T + D
    (the burst of the tick before T), live before and after; the noise runs
    on underneath (after the span the burst is the clean world's again)."""
    (_, a), (w, b) = _pair(profile, ["imu-stuck@0.2+0.15"], before=_wheels_turn)
    t = b["t"]
    inside = np.flatnonzero(_in(t, 0.2, 0.35))
    assert len(inside) == 30                                  # 0.15 s of 5 ms ticks
    frozen = b["bursts"][inside[0] - 1, 0]
    assert np.all(b["bursts"][inside, 0] == frozen)
    assert not np.array_equal(a["bursts"][inside[0], 0], frozen)     # it would have changed
    outside = np.setdiff1d(np.arange(len(t)), inside)
    assert np.array_equal(a["bursts"][outside], b["bursts"][outside])
    assert len({bytes(x) for x in b["bursts"][:inside[0], 0]}) == inside[0]   # live before


@pytest.mark.parametrize("kind", ["imu-stuck", "uwb-dropout"])
def test_span_is_half_open_on_the_run_clock(kind):
    """A span fault acts for T <= t < T + D: T = 0.25 and T + D = 0.375 fall exactly
    on ticks (50 and 75 after release): the first is inside, the second not
    (every anchor reports on every tick here)."""
    (_, a), (_, b) = _pair("realistic", [f"{kind}@0.25+0.125"], before=_wheels_turn,
                           sensor={"uwb.rate_hz": 200.0, "uwb.dropout_p": 0.0})
    t = b["t"]
    k0, k1 = REL + 50, REL + 75
    assert t[k0] == 0.25 and t[k1] == 0.375
    if kind == "imu-stuck":
        frozen = b["bursts"][k0 - 1, 0]
        assert np.all(b["bursts"][k0:k1, 0] == frozen)
        assert not np.array_equal(b["bursts"][k1, 0], frozen)
        assert not np.array_equal(a["bursts"][k0, 0], frozen)
    else:
        assert b["new"][k0 - 1, 0] == 0xF and np.all(b["new"][k0:k1, 0] == 0)
        assert b["new"][k1, 0] == 0xF and np.all(a["new"][k0:k1, 0] == 0xF)


def test_imu_stuck_acts_on_the_run_clock_not_before_release():
    # a fault at t = 0 acts from the release tick, never on the hold
    (_, a), (_, b) = _pair("realistic", ["imu-stuck@0+0.05"], before=_wheels_turn)
    assert np.array_equal(a["bursts"][:REL], b["bursts"][:REL])
    assert np.all(b["bursts"][REL:REL + 10, 0] == b["bursts"][REL - 1, 0])
    w = make_world("realistic", faults=["imu-stuck@0+100"], state0=STATE)
    d = drive(w, 40, before=lambda k: _wheels_turn(w, k))      # never released
    assert len({bytes(x) for x in d["bursts"][:, 0]}) == 40


@pytest.mark.parametrize("wheel, dl, dr", [("left", 1000, 0), ("right", 0, 1000),
                                           ("both", 1000, 1000)])
def test_encoder_glitch_one_sample_jump_once_on_the_wheels_named(wheel, dl, dr):
    """encoder-glitch@T:WHEEL adds enc.glitch_counts to the named counter(s) on the
    first tick at or after T (T = 0.0123: between ticks), once; counted once."""
    (_, a), (w, b) = _pair("realistic", [f"encoder-glitch@0.0123:{wheel}"], before=_wheels_turn)
    diff = (b["enc"][:, 0] - a["enc"][:, 0]) & 0xFFFF
    k = REL + 3                                               # t = 0.015 >= 0.0123
    assert diff[k].tolist() == [dl, dr]
    assert np.all(np.delete(diff, k, axis=0) == 0)
    assert w.summary(0)["encoder_glitches"] == 1
    assert np.array_equal(a["imu"], b["imu"]) and np.array_equal(a["ranges"], b["ranges"])


def test_encoder_glitch_size_wraps_and_two_glitches_count_twice():
    (_, a), (w, b) = _pair("realistic", ["encoder-glitch@0", "encoder-glitch@0.1:right"],
                           sensor={"enc.glitch_counts": 32767}, before=_wheels_turn)
    diff = (b["enc"][:, 0] - a["enc"][:, 0]) & 0xFFFF
    assert diff[REL].tolist() == [32767, 0] and diff[REL + 20].tolist() == [0, 32767]
    assert np.count_nonzero(diff) == 2
    assert w.summary(0)["encoder_glitches"] == 2
    w = make_world("paper", faults=["encoder-glitch@0"])
    drive(w, 30)                                              # never released: none
    assert w.summary(0)["encoder_glitches"] == 0


@pytest.mark.parametrize("profile", ["realistic", "paper"])
def test_uwb_dropout_fault_no_ranges_in_its_span_draws_unshifted(profile):
    """uwb-dropout@T+D: no range at all for T <= t < T + D, each one counted as
    fault_dropped; outside, the same ranges as without the fault (the random
    draws of the dropped ranges still happen)."""
    (wa, a), (w, b) = _pair(profile, ["uwb-dropout@0.3+0.4"], ticks=300)
    inside = _in(b["t"], 0.3, 0.7)
    assert np.all(b["new"][inside] == 0)
    assert np.array_equal(a["new"][~inside], b["new"][~inside])
    fresh = lambda d: np.where((d["new"][..., None] >> np.arange(4)) & 1, d["ranges"], np.nan)  # noqa: E731
    assert np.array_equal(fresh(a)[~inside], fresh(b)[~inside], equal_nan=True)
    lost = int(sum(bin(int(m)).count("1") for m in a["new"][inside, 0]))
    s = w.summary(0)["uwb"]
    # every range due in the span (4 anchors x 0.4 s x 10 Hz) is a fault drop,
    # whether or not the random dropout would have taken it
    assert s["fault_dropped"] == 16 and lost <= 16
    assert s["ranges"] == wa.summary(0)["uwb"]["ranges"] - lost
    assert np.count_nonzero(b["new"][(b["t"] >= 0.7) & (b["t"] < 0.8)]) > 0   # back after


@pytest.mark.parametrize("profile", ["realistic", "paper"])
def test_uwb_nlos_fault_biases_one_anchor_in_its_span(profile):
    """uwb-nlos@T+D:BIAS:ANCHOR: that anchor's ranges read BIAS longer for
    T <= t < T + D, marked corrupt and counted; the others as without the
    fault; two overlapping faults add."""
    faults = ["uwb-nlos@0.2+0.5:0.5:1", "uwb-nlos@0.4+0.1:0.25:1"]
    (_, a), (w, b) = _pair(profile, faults, ticks=300, sensor=(
        {"uwb.dropout_p": 0.0} if profile == "realistic" else None))
    assert np.array_equal(a["new"], b["new"])
    t = b["t"]
    new1 = ((b["new"][:, 0] >> 1) & 1).astype(bool)
    want = 0.5 * _in(t, 0.2, 0.7) + 0.25 * _in(t, 0.4, 0.5)
    dr = b["ranges"][:, 0] - a["ranges"][:, 0]
    assert np.allclose(dr[new1, 1], want[new1], rtol=0, atol=2e-6)
    assert np.all(dr[:, [0, 2, 3]] == 0.0)
    biased = new1 & (want > 0)
    assert biased.sum() == 5                                  # 0.5 s at 10 Hz
    marked = ((b["corrupt"][:, 0] >> 1) & 1).astype(bool)
    assert np.all(marked[biased])
    assert np.array_equal(marked & ~biased, ((a["corrupt"][:, 0] >> 1) & 1).astype(bool) & ~biased)
    assert np.array_equal(b["corrupt"][:, 0] & 0b1101, a["corrupt"][:, 0] & 0b1101)
    assert w.summary(0)["uwb"]["fault_biased"] == biased.sum()


def test_push_fires_once_at_the_first_tick_at_or_after_T_and_is_recorded():
    """push@T:J acts before the plant step of the first tick with t >= T (here
    T = 0.0125: the tick at t = 0.015), once; the states are the clean world's
    before it; the summary records it."""
    (_, a), (w, b) = _pair("paper", ["push@0.0125:0.8"], ticks=60)
    k = REL + 3
    assert np.array_equal(a["state"][:k], b["state"][:k])
    assert not np.array_equal(a["state"][k], b["state"][k])
    (p,) = w.summary(0)["pushes"]
    # the run-clock time of the tick it acted on, not the spec's T
    assert p["spec"] == "push@0.0125:0.8" and p["t_s"] == pytest.approx(3 * w.dt_s, abs=1e-12)
    assert p["dp_s_ns"] == pytest.approx(0.8, rel=1e-12)
    assert w.view["fault"][0]["fired"][0] == 1
    w = make_world("paper", faults=["push@0:1"], state0=STATE)
    d = drive(w, 30)                                          # never released: no push
    assert w.summary(0)["pushes"] == [] and np.all(d["state"][..., :9] == np.array(STATE))


def test_faults_do_nothing_before_release():
    faults = ["uwb-dropout@0+100", "uwb-nlos@0+100:1:2", "imu-stuck@0+100", "encoder-glitch@0",
              "push@0:1"]
    (wa, a), (w, b) = _pair("realistic", faults, ticks=REL, before=_wheels_turn)
    for key in ("bursts", "enc", "ranges", "new", "corrupt", "state"):
        assert np.array_equal(a[key], b[key], equal_nan=True), key
    s = w.summary(0)
    assert s["encoder_glitches"] == 0 and s["pushes"] == []
    assert s["uwb"]["fault_dropped"] == s["uwb"]["fault_biased"] == 0
    assert [f["spec"] for f in s["faults"]] == faults


def test_fault_numbers_are_the_same_faults_as_specs():
    """The fault.* parameters (what a sweep varies) make the faults their specs do."""
    nums = {"fault.uwb_dropout_t_s": 0.1, "fault.uwb_dropout_s": 0.2, "fault.nlos_t_s": 0.4,
            "fault.nlos_s": 0.3, "fault.nlos_bias_m": 0.6, "fault.nlos_anchor": 2}
    specs = ["uwb-dropout@0.1+0.2", "uwb-nlos@0.4+0.3:0.6:2"]
    w1 = make_world("paper", sensor=nums, state0=STATE)
    w2 = make_world("paper", faults=specs, state0=STATE)
    d1, d2 = drive(w1, 200, release_tick=REL), drive(w2, 200, release_tick=REL)
    for key in ("ranges", "new", "corrupt"):
        assert np.array_equal(d1[key], d2[key]), key
    assert [f["spec"] for f in w1.summary(0)["faults"]] == specs
    assert w1.summary(0)["uwb"] == w2.summary(0)["uwb"]
    assert w1.summary(0)["uwb"]["fault_dropped"] > 0 and w1.summary(0)["uwb"]["fault_biased"] > 0
    # a length of 0 (the default) is no fault
    assert make_world("paper", sensor={"fault.nlos_bias_m": 1.0}).summary(0)["faults"] == []


def test_link_loss_is_not_the_worlds():
    """link-loss acts on the command link (the rig), not on any sensor."""
    (_, a), (_, b) = _pair("realistic", ["link-loss@0+1"], ticks=80, before=_wheels_turn)
    for key in ("bursts", "enc", "ranges", "new", "state"):
        assert np.array_equal(a[key], b[key], equal_nan=True), key


# ----------------------------------------------------------------- on the rig (closed loop)
def _closed(faults, **kw):
    return run_sil("circle", profile="paper", duration_s=4.0, link="none", faults=faults, **kw)


def test_push_acts_at_its_time_and_changes_momentum_by_the_impulse():
    base = _closed(())
    r = _closed(["push@2:1.5"])
    t = r.log["t_s"]
    before = t < 2.0
    for c in ("x_m", "v_mps", "theta_rad", "theta_rate_radps"):
        assert np.array_equal(base.log[c][before], r.log[c][before]), c
    k = int(np.flatnonzero(t >= 2.0 - 1e-9)[0])
    assert not np.isclose(base.log["v_mps"][k + 1], r.log["v_mps"][k + 1])
    p = r.summary["world"]["pushes"]
    assert len(p) == 1 and p[0]["t_s"] == pytest.approx(2.0)
    assert p[0]["dp_s_ns"] == pytest.approx(1.5, rel=1e-12)
    assert r.summary["fault_spans"][0][0] == 2.0
    fm = r.log["fault_mask"]
    assert np.nansum(fm[t >= 0]) == 1 and fm[k] == 1       # marked on its tick only


def test_push_3ns_vehicle_stays_upright_paper():
    r = _closed(["push@2:3"])
    assert not r.summary["diverged"]
    assert np.nanmax(np.abs(r.log["theta_rad"])) < 0.8


@pytest.mark.slow
def test_link_loss_passes_nothing_both_ways_during_its_span():
    kw = dict(traj="circle", profile="paper", duration_s=6.0, link="ideal")
    base = run_sil(**kw)
    r = run_sil(faults=["link-loss@2+2"], **kw)
    gb = base.summary["link"]["ground"]["frames_rx_by_type"]
    gr = r.summary["link"]["ground"]["frames_rx_by_type"]
    # ATTITUDE streams at 10 Hz: the 2 s outage loses about 20 of them
    lost = gb["ATTITUDE"] - gr["ATTITUDE"]
    assert 18 <= lost <= 22
    # the vehicle heard nothing either: the ground station's heartbeats during the
    # outage did not arrive (the firmware counts the frames it received)
    fb, fr = base.summary["link"]["firmware"], r.summary["link"]["firmware"]
    key = next(k for k in fb if "rx" in k and "frame" in k)
    assert fr[key] < fb[key]
    # before the outage the runs are identical
    t = r.log["t_s"]
    assert np.array_equal(base.log["x_m"][t < 2.0], r.log["x_m"][t < 2.0])


@pytest.mark.slow
def test_fault_spans_go_into_summary_and_plot(tmp_path, monkeypatch):
    import pytwip.plots as plots
    from pytwip.report import write_outputs

    got = {}

    def fake_plot_run(log, summary, path, **kw):
        got.update(kw)
        return path

    monkeypatch.setattr(plots, "plot_run", fake_plot_run)
    r = _closed(["uwb-dropout@1+1", "encoder-glitch@2"])
    write_outputs(r, tmp_path)
    assert got["spans"] == [(1.0, 2.0, "uwb-dropout@1+1"), (2.0, 2.05, "encoder-glitch@2")]
    assert [f["kind"] for f in r.summary["faults"]] == ["uwb-dropout", "encoder-glitch"]
