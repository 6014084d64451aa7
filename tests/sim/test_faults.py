"""Fault injection (hil_sim.faults): parsing, and each fault acting at its time and only then."""
import numpy as np
import pytest

from hil_sim.faults import Fault, FaultSchedule, FaultSpecError, parse_fault
from hil_sim.plant import PlantParams
from hil_sim.runner import run_sil
from hil_sim.world import make_world, push_velocity_jump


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


# ----------------------------------------------------------------- acting in time
STATE = (0.3, -0.4, 0.7, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0)


def frames(world, ticks, t_of, dt=0.005):
    """World samples along a made-up motion (200 Hz ticks; the IMU device, when
    modelled, is woken and fed at 1 kHz)."""
    out = []
    if world.imu_device is not None:
        world.configure_device(1, 1)

    def state(k):
        s = list(STATE)
        s[7] = s[8] = 0.01 * k           # wheels turn: encoder counts change
        s[5] = 0.05 + 0.001 * k          # tilt changes: IMU burst changes
        return tuple(s)

    for k in ticks:
        out.append(world.sample(k, state(k), (0.0, 0.0, 0.0), t_of(k)))
        for j in range(5):
            t = t_of(k)
            world.advance_imu(k * dt + (j + 1) * dt / 5, state(k + (j + 1) / 5), (0.0, 0.0, 0.0),
                              None if t is None else t + (j + 1) * dt / 5)
    return out


@pytest.mark.slow
def test_uwb_nlos_fault_biases_one_anchor_only_during_its_span():
    t_of = lambda k: k * 0.005
    clean = frames(make_world("realistic", seed=3), range(2000), t_of)
    world = make_world("realistic", seed=3, faults=["uwb-nlos@3+2:0.5:1"])
    biased = frames(world, range(2000), t_of)
    for k, (a, b) in enumerate(zip(clean, biased)):
        assert a.uwb_new_mask == b.uwb_new_mask
        for i in range(4):
            if not a.uwb_new_mask >> i & 1:
                continue
            d = b.uwb_ranges_m[i] - a.uwb_ranges_m[i]
            want = 0.5 if (i == 1 and 3.0 <= t_of(k) < 5.0) else 0.0
            assert d == pytest.approx(want, abs=1e-12), (k, i)
            if want:
                assert b.uwb_corrupt_mask >> i & 1
    n_in = sum(1 for k, a in enumerate(clean) if a.uwb_new_mask >> 1 & 1 and 3.0 <= t_of(k) < 5.0)
    assert 18 <= n_in <= 20                          # 2 s at 10 Hz, less random dropouts
    assert world.uwb.stats["fault_biased"] == n_in


@pytest.mark.parametrize("profile", ["realistic", "paper"])
def test_uwb_dropout_fault_silences_all_anchors_during_its_span(profile):
    t_of = lambda k: k * 0.005
    sens = {"uwb.dropout_p": 0.0} if profile == "realistic" else None
    world = make_world(profile, seed=3, faults=["uwb-dropout@2+1.5"], sensor_overrides=sens)
    fr = frames(world, range(1200), t_of)
    t = np.array([t_of(k) for k in range(1200)])
    m = np.array([f.uwb_new_mask for f in fr])
    inside = (t >= 2.0) & (t < 3.5)
    assert np.all(m[inside] == 0)
    assert np.count_nonzero(m[~inside]) > 0
    assert np.count_nonzero(m[(t >= 3.5) & (t < 3.7)]) > 0        # back right after
    # outside the span every anchor reports at 10 Hz (no random dropouts configured)
    assert sum(bin(x).count("1") for x in m[~inside]) == round((~inside).sum() * 4 / 20)


def test_faults_do_nothing_before_release():
    world = make_world("realistic", seed=1, faults=["uwb-dropout@0+100", "encoder-glitch@0"])
    fr = frames(world, range(100), lambda k: None)
    assert any(f.uwb_new_mask for f in fr)
    assert world.encoders.n_glitches == 0


@pytest.mark.slow
@pytest.mark.parametrize("wheel, dl, dr", [("left", 1000, 0), ("right", 0, 1000), ("both", 1000, 1000)])
def test_encoder_glitch_is_a_one_sample_jump(wheel, dl, dr):
    t_of = lambda k: k * 0.005
    clean = frames(make_world("realistic"), range(400), t_of)
    g = frames(make_world("realistic", faults=[f"encoder-glitch@1.0:{wheel}"]), range(400), t_of)
    for k, (a, b) in enumerate(zip(clean, g)):
        want = (dl, dr) if k == 200 else (0, 0)
        assert ((b.enc_left - a.enc_left) & 0xFFFF, (b.enc_right - a.enc_right) & 0xFFFF) == want, k


def test_encoder_glitch_size_configurable_and_wraps():
    t_of = lambda k: k * 0.005
    clean = frames(make_world("paper"), [0], t_of)[0]
    g = frames(make_world("paper", faults=["encoder-glitch@0"],
                          sensor_overrides={"enc.glitch_counts": 70000}), [0], t_of)[0]
    assert g.enc_left == (clean.enc_left + 70000) & 0xFFFF


def test_imu_stuck_freezes_the_burst_during_its_span():
    t_of = lambda k: k * 0.005
    world = make_world("realistic", faults=["imu-stuck@1+0.5"])
    fr = frames(world, range(400), t_of)
    raw = [f.imu_raw for f in fr]
    t = np.array([t_of(k) for k in range(400)])
    inside = np.flatnonzero((t >= 1.0) & (t < 1.5))
    assert len({raw[k] for k in inside}) == 1               # frozen from T
    assert raw[inside[0]] != raw[inside[0] - 1]            # at the sample of T
    assert raw[inside[-1] + 1] != raw[inside[-1]]          # live again after
    assert len({raw[k] for k in range(150, 199)}) > 40     # live before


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
    th = r.log["theta_rad"][k]
    dv, dthd = push_velocity_jump(PlantParams(), th, 1.5)
    assert p[0]["dv_mps"] == pytest.approx(dv) and p[0]["dtheta_rate_radps"] == pytest.approx(dthd)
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
