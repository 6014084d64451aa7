"""The realistic world (hil_sim.world): UWB statistics, actuators, push physics,
overrides, reproducibility and an end-to-end realistic run."""
import json
import math

import numpy as np
import pytest

from hil_sim.plant import ITHETA, ITHETA_RATE, IV, Plant, PlantParams
from hil_sim.runner import WORLD_COLUMNS, run_sil
from hil_sim.world import (ActuatorConfig, RealisticActuators, RealisticUwb, UwbConfig,
                           generalized_momentum, make_world, push_velocity_jump,
                           split_sensor_overrides)

STILL = (0.3, -0.4, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)   # x, y, delta, v, w, theta, ...


def collect(cfg, n_ticks, seed=1, tick_hz=None):
    """Ranges of a still tag at tick rate == UWB rate (every anchor every tick)."""
    tick_hz = tick_hz or cfg.rate_hz
    uwb = RealisticUwb(cfg, PlantParams(), tick_hz=tick_hz)
    uwb.reset(seed)
    true = np.array(uwb.geom.true_ranges(STILL))
    r = np.full((n_ticks, 4), np.nan)
    for k in range(n_ticks):
        s = uwb.sample(k, STILL)
        for i in range(4):
            if s.new_mask >> i & 1:
                r[k, i] = s.ranges_m[i]
    return uwb, true, r


CLEAN = dict(nlos_p=0.0, outlier_p=0.0, dropout_p=0.0, stagger=0)


@pytest.mark.slow
def test_uwb_noise_sigma_and_per_anchor_bias():
    uwb, true, r = collect(UwbConfig(**CLEAN), 20000)
    assert not np.isnan(r).any()
    sig = np.array([uwb.signal_bias_m(d) for d in true])
    for i in range(4):
        e = r[:, i] - true[i]
        # the mean error is the anchor's constant bias plus the signal-level bias
        assert e.mean() == pytest.approx(uwb.bias_m[i] + sig[i], abs=4 * 0.1 / math.sqrt(len(e)))
        assert e.std() == pytest.approx(0.1, rel=0.03)


def test_uwb_bias_is_uniform_within_bound_across_units():
    b = []
    for seed in range(400):
        u = RealisticUwb(UwbConfig(), PlantParams())
        u.reset(seed)
        b += list(u.bias_m)
    b = np.array(b)
    assert np.all(np.abs(b) <= 0.1)
    assert b.mean() == pytest.approx(0.0, abs=4 * 0.0577 / math.sqrt(len(b)))
    assert b.std() == pytest.approx(0.2 / math.sqrt(12), rel=0.06)     # U(-0.1, 0.1)


def test_signal_bias_is_log_of_range():
    u = RealisticUwb(UwbConfig(sig_bias_m=0.05, sig_ref_m=5.0), PlantParams())
    assert u.signal_bias_m(5.0) == pytest.approx(0.0)
    assert u.signal_bias_m(50.0) == pytest.approx(0.05)
    assert u.signal_bias_m(0.5) == pytest.approx(-0.05)


@pytest.mark.slow
def test_uwb_outlier_rate_and_spread():
    cfg = UwbConfig(sigma_m=0.0, nlos_p=0.0, dropout_p=0.0, outlier_p=0.01, outlier_m=3.0, stagger=0)
    uwb, true, r = collect(cfg, 25000)
    sig = np.array([uwb.signal_bias_m(d) for d in true])
    e = r - true - np.array(uwb.bias_m) - sig
    out = np.abs(e) > 1e-9
    n = e.size
    assert out.mean() == pytest.approx(0.01, abs=4 * math.sqrt(0.01 * 0.99 / n))
    assert np.all(np.abs(e[out]) <= 3.0 + 1e-9)
    assert e[out].std() == pytest.approx(3.0 / math.sqrt(3.0), rel=0.12)      # U(-3, 3)
    assert uwb.stats["outliers"] == out.sum()


@pytest.mark.slow
def test_uwb_dropout_rate():
    cfg = UwbConfig(sigma_m=0.0, nlos_p=0.0, outlier_p=0.0, dropout_p=0.02, stagger=0)
    uwb, _, r = collect(cfg, 25000)
    miss = np.isnan(r)
    assert miss.mean() == pytest.approx(0.02, abs=4 * math.sqrt(0.02 * 0.98 / r.size))
    assert uwb.stats["dropped"] == miss.sum()


@pytest.mark.slow
def test_uwb_nlos_bursts_positive_exponential():
    p, L, mean = 0.005, 10.0, 0.3
    cfg = UwbConfig(sigma_m=0.0, outlier_p=0.0, dropout_p=0.0, nlos_p=p, nlos_len=L,
                    nlos_mean_m=mean, stagger=0)
    uwb, true, r = collect(cfg, 60000)
    sig = np.array([uwb.signal_bias_m(d) for d in true])
    e = r - true - np.array(uwb.bias_m) - sig
    nl = e > 1e-12
    assert not np.any(e < -1e-9)                        # NLOS only lengthens ranges
    pi = p / (p + 1.0 / L)                              # stationary share of the Markov chain
    assert nl.mean() == pytest.approx(pi, rel=0.15)
    assert e[nl].mean() == pytest.approx(mean, rel=0.08)
    # bursts: mean run length of consecutive NLOS ranges ~ L
    runs = []
    for i in range(4):
        x = np.concatenate([[0], nl[:, i].astype(int), [0]])
        d = np.diff(x)
        runs += list(np.flatnonzero(d == -1) - np.flatnonzero(d == 1))
    assert np.mean(runs) == pytest.approx(L, rel=0.15)


def test_uwb_rate_and_staggered_phases():
    uwb = RealisticUwb(UwbConfig(dropout_p=0.0), PlantParams(), tick_hz=200.0)
    assert uwb.period_ticks == 20
    assert uwb.phase_ticks == (0, 5, 10, 15)
    masks = [uwb.sample(k, STILL).new_mask for k in range(400)]
    for i in range(4):
        ticks = [k for k, m in enumerate(masks) if m >> i & 1]
        assert ticks == list(range(5 * i, 400, 20))     # 10 Hz each, own phase


def test_uwb_rate_must_divide_tick_rate():
    with pytest.raises(ValueError, match="divide"):
        RealisticUwb(UwbConfig(rate_hz=7.0), PlantParams(), tick_hz=200.0)


# ----------------------------------------------------------------- actuators
def test_motor_lag_time_constant():
    dt, n_sub, tau = 0.005, 5, 0.010
    act = RealisticActuators(0.8, lag_s=tau, delay_ticks=1)
    ys = []
    for k in range(20):
        act.command(0.5, -0.25)
        for _ in range(n_sub):
            ys.append(act.substep(dt / n_sub))
    y = np.array(ys)
    h = dt / n_sub
    t_end = np.arange(1, len(y) + 1) * h
    # nothing during the first tick (delay), then 1 - exp(-t / tau) from t = dt
    assert np.all(y[:n_sub] == 0.0)
    exp = 0.5 * (1 - np.exp(-(t_end[n_sub:] - dt) / tau))
    assert np.allclose(y[n_sub:, 0], exp, atol=1e-12)
    assert np.allclose(y[n_sub:, 1], -exp / 2, atol=1e-12)
    # the 63.2 % point is at tau after the delay (interpolated)
    t63 = np.interp(0.5 * (1 - math.exp(-1)), y[:, 0], t_end)
    assert t63 - dt == pytest.approx(tau, abs=h)


def test_computation_delay_is_exactly_one_tick():
    rng = np.random.default_rng(3)
    cmds = rng.uniform(-0.7, 0.7, size=(50, 2))
    act = RealisticActuators(0.8, lag_s=0.0, delay_ticks=1)
    out = []
    for c in cmds:
        act.command(*c)
        out.append(act.substep(0.005))
    out = np.array(out)
    assert np.all(out[0] == 0.0)
    assert np.array_equal(out[1:], cmds[:-1])


def test_torque_limit_never_exceeded():
    rng = np.random.default_rng(4)
    act = RealisticActuators(0.8, lag_s=0.01, delay_ticks=1)
    peak = 0.0
    n_sat = 0
    for _ in range(2000):
        c = rng.uniform(-5, 5, size=2)
        act.command(*c)
        n_sat += int(np.any(np.abs(c) > 0.8))
        for _ in range(5):
            tl, tr = act.substep(0.001)
            peak = max(peak, abs(tl), abs(tr))
    assert peak <= 0.8
    assert peak > 0.75                 # it does get to the limit
    assert act.n_saturated == n_sat
    assert act.max_abs_applied_nm == peak


def test_actuator_config_defaults_and_validation():
    c = ActuatorConfig()
    assert c.lag_s == 0.01 and c.delay_ticks == 1
    with pytest.raises(ValueError):
        ActuatorConfig(lag_s=-1.0)
    w = make_world("realistic", tau_max_nm=0.8)
    assert w.actuators.tau_max_nm == 0.8 and w.actuators.delay_ticks == 1
    w = make_world("realistic", sensor_overrides={"act.tau_max_nm": 0.5, "act.lag": 0.02})
    assert w.actuators.tau_max_nm == 0.5 and w.actuators.lag_s == 0.02


def test_realistic_run_torque_within_limit_and_delayed():
    r = run_sil("circle", profile="realistic", seed=2, duration_s=6.0, link="none",
                sensor_overrides={"act.tau_max_nm": 0.3})
    log = r.log
    run = log["t_s"] >= 0
    tl = log["tau_l_applied_nm"][run]
    assert np.nanmax(np.abs(tl)) <= 0.3 + 1e-12
    assert np.nanmax(np.abs(log["tau_r_applied_nm"][run])) <= 0.3 + 1e-12
    assert r.summary["world"]["actuators"]["max_abs_applied_nm"] <= 0.3 + 1e-12
    assert tl[0] == 0.0                 # the release tick's command acts from the next tick


# ----------------------------------------------------------------- push
def mass_matrix_from_energy(pp, theta):
    """Hessian of the plant's kinetic energy in (v, theta_rate), by finite differences
    of Plant.energy (independent of hil_sim.world)."""
    plant = Plant(pp)
    base = [0.0] * 9
    base[ITHETA] = theta
    V = plant.energy(base)

    def T(v, thd):
        s = list(base)
        s[IV], s[ITHETA_RATE] = v, thd
        return plant.energy(s) - V

    e = 1e-3
    M = np.zeros((2, 2))
    M[0, 0] = (T(e, 0) - 2 * T(0, 0) + T(-e, 0)) / e ** 2
    M[1, 1] = (T(0, e) - 2 * T(0, 0) + T(0, -e)) / e ** 2
    M[0, 1] = M[1, 0] = (T(e, e) - T(e, -e) - T(-e, e) + T(-e, -e)) / (4 * e * e)
    return M


@pytest.mark.parametrize("theta", [0.0, 0.1, -0.3])
@pytest.mark.parametrize("J", [3.0, -1.5])
def test_push_generalized_impulse(theta, J):
    pp = PlantParams()
    dv, dthd = push_velocity_jump(pp, theta, J)
    M = mass_matrix_from_energy(pp, theta)
    # the CoM's forward coordinate is s + l sin(theta): generalized impulse (J, J l cos theta)
    assert M @ np.array([dv, dthd]) == pytest.approx([J, J * pp.l * math.cos(theta)], rel=1e-6)
    s0 = (0, 0, 0, 0.2, 0.1, theta, -0.5, 0, 0)
    p0 = generalized_momentum(pp, s0)
    s1 = list(s0)
    s1[IV] += dv
    s1[ITHETA_RATE] += dthd
    p1 = generalized_momentum(pp, s1)
    assert p1[0] - p0[0] == pytest.approx(J, rel=1e-12)


def test_push_by_hand_numbers():
    # Table 1: Q = 2.0996, P = 0.023, m l = 0.2, det = Q P - (m l)^2 = 0.0082908
    pp = PlantParams()
    dv, dthd = push_velocity_jump(pp, 0.0, 3.0)
    Q = 2.0 + 0.06 + 2 * 3.17e-5 / 0.04 ** 2
    det = Q * 0.023 - 0.04
    assert dv == pytest.approx((0.023 * 3 - 0.2 * 0.3) / det, rel=1e-9)
    assert dthd == pytest.approx((-0.2 * 3 + Q * 0.3) / det, rel=1e-9)
    assert dthd > 0                    # a shove above the axle tips the body forward


# ----------------------------------------------------------------- overrides
def test_sensor_override_parsing_and_errors():
    g = split_sensor_overrides({"uwb.sigma": 0.2, "act.delay_ticks": 2.0, "imu.gyro_bias_dps": 5})
    assert g["uwb"] == {"sigma_m": 0.2} and g["act"] == {"delay_ticks": 2}
    assert g["imu"] == {"gyro_bias_dps": 5}
    with pytest.raises(KeyError, match="valid names: uwb.rate_hz"):
        split_sensor_overrides({"uwb.sgma": 1})
    with pytest.raises(KeyError, match="valid names"):
        split_sensor_overrides({"sigma": 1})
    with pytest.raises(ValueError, match="integer"):
        split_sensor_overrides({"act.delay_ticks": 1.5})
    with pytest.raises(ValueError, match="probability"):
        make_world("realistic", sensor_overrides={"uwb.outlier_p": 2})
    with pytest.raises(ValueError, match="realistic"):
        make_world("paper", sensor_overrides={"uwb.sigma_m": 0.2})
    w = make_world("realistic", sensor_overrides={"uwb.sigma_m": 0.25, "enc.cpr": 2048})
    assert w.uwb.cfg.sigma_m == 0.25 and w.encoders.cpr == 2048


def test_plant_overrides_change_the_world_not_the_firmware():
    with pytest.raises(KeyError, match="valid names"):
        make_world("realistic", plant_overrides={"mass": 2.4})
    with pytest.raises(ValueError):
        make_world("realistic", plant_overrides={"m": -1})
    r = run_sil("circle", profile="paper", duration_s=1.0, link="none",
                plant_overrides={"m": 2.4, "l": 0.12})
    assert r.summary["world"]["plant"]["m"] == 2.4 and r.summary["world"]["plant"]["l"] == 0.12
    base = run_sil("circle", profile="paper", duration_s=1.0, link="none")
    assert r.params == base.params           # the firmware kept its nominal parameters
    assert not np.allclose(base.log["theta_rad"], r.log["theta_rad"])


def test_unknown_profile():
    with pytest.raises(ValueError, match="realistic"):
        make_world("lab")


# ----------------------------------------------------------------- reproducibility
@pytest.mark.slow
def test_runs_reproducible_by_seed():
    kw = dict(traj="circle", profile="realistic", duration_s=4.0, link="none")
    a = run_sil(seed=5, **kw).log
    b = run_sil(seed=5, **kw).log
    c = run_sil(seed=6, **kw).log
    for name in ("x_m", "theta_rad", "est_x_m", "uwb_new_mask", "tau_l_nm"):
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert not np.array_equal(a["est_x_m"], c["est_x_m"], equal_nan=True)
    assert not np.array_equal(a["uwb_new_mask"], c["uwb_new_mask"])


def test_different_seeds_different_anchor_bias():
    assert make_world("realistic", seed=1).uwb.bias_m != make_world("realistic", seed=2).uwb.bias_m


# ----------------------------------------------------------------- end to end
@pytest.mark.slow
def test_realistic_circle_cli_end_to_end(tmp_path, capsys):
    from pytwip.cli import main
    from pytwip.metrics import read_log_csv

    from pytwip.firmware import Firmware

    extra = []
    if not hasattr(Firmware, "boot_imu"):
        # a firmware without the start-up gyro calibration cannot cope with the
        # MPU-6050's per-unit zero-rate offset (up to +-20 deg/s): zero it here
        extra = ["--sensor", "imu.gyro_bias_sigma_dps=0"]
    rc = main(["sil", "--traj", "circle", "--profile", "realistic", "--seed", "1",
               "--out", str(tmp_path), "--fault", "uwb-dropout@10+2", "--fault", "push@20:1"]
              + extra)
    assert rc == 0
    text = capsys.readouterr().out
    assert "world: realistic" in text and "fault uwb-dropout@10+2" in text
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["profile"] == "realistic" and s["released"]
    assert not s["diverged"]
    assert s["t_end_s"] == pytest.approx(30.0, abs=0.01)
    assert [f["spec"] for f in s["faults"]] == ["uwb-dropout@10+2", "push@20:1"]
    assert s["fault_spans"][0][:2] == [10.0, 12.0]
    assert s["world"]["uwb"]["outliers"] > 0 and s["world"]["uwb"]["nlos"] >= 0
    assert "uwb_accepted" in s["uwb_rejections"]
    assert (tmp_path / "plot.png").stat().st_size > 10000
    log = read_log_csv(tmp_path / "log.csv")
    for c in WORLD_COLUMNS:
        assert c in log
    run = log["t_s"] >= 0
    assert np.nanmax(np.abs(log["tau_l_applied_nm"][run])) <= s["world"]["actuators"]["tau_max_nm"]


@pytest.mark.parametrize("argv, msg", [
    (["--sensor", "uwb.sgma=1"], "valid names: uwb.rate_hz"),
    (["--sensor", "uwb.sigma_m"], "expects NAME=VALUE"),
    (["--sensor", "uwb.sigma_m=abc"], "is not a number"),
    (["--profile", "paper", "--sensor", "uwb.sigma_m=0.2"], "realistic"),
    (["--plant", "mass=2"], "valid names: m, M_w"),
    (["--plant", "m=0"], "positive"),
    (["--fault", "uwb-nlos@1+2:0.5:9"], "ANCHOR must be 0..3"),
])
def test_cli_refuses_bad_world_options(argv, msg, capsys, tmp_path):
    from pytwip.cli import main

    rc = main(["sil", "--profile", "realistic", "--out", str(tmp_path / "o")] + argv)
    assert rc == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_paper_device_is_ideal():
    w = make_world("paper", paper_device=True)
    assert w.imu_device is not None and w.imu_device.ideal
    assert make_world("paper").imu_device is None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_imu_device_delivers_real_samples_from_the_first_tick(seed):
    """The device is sampling before the firmware's first read: with its per-unit
    errors zeroed the firmware's tilt at release matches the rig's 0.2 rad (a
    first all-zero burst would initialise the attitude at 0 and leave it short)."""
    from hil_sim.world import _device_class

    if _device_class() is None:
        pytest.skip("no MPU-6050 device model in this build")
    zero = {"imu.gyro_bias_sigma_dps": 0, "imu.accel_offset_sigma_mg": 0, "imu.scale_sigma": 0,
            "imu.cross_axis_sigma": 0}
    r = run_sil("circle", profile="realistic", seed=seed, link="none", duration_s=0.05,
                sensor_overrides=zero)
    assert r.summary["world"]["imu_model"] == "mpu6050-device"
    k = int(np.flatnonzero(r.log["t_s"] >= 0)[0])
    assert r.log["est_theta_rad"][k] == pytest.approx(0.2, abs=0.01)


def test_plot_uwb_event_times():
    from pytwip.plots import _uwb_event_times

    t = np.arange(6) * 0.1
    nan = np.full(6, np.nan)
    log = {"t_s": t, "fw_gated_mask": nan, "fw_fix_rejected": np.array([0, 0, 1, 1, 3, 3.0]),
           "fw_uwb_rejected": np.array([0, 1, 1, 1, 1, 1.0]),
           "uwb_corrupt_mask": np.array([0, 0, 0, 4, 0, 1.0])}
    rej, cor = _uwb_event_times(log)
    assert np.allclose(rej, [0.1, 0.2, 0.4]) and np.allclose(cor, [0.3, 0.5])
    log["fw_gated_mask"] = np.array([0, 0, 0, 0, 0, 2.0])      # the EKF's mask wins
    rej, _ = _uwb_event_times(log)
    assert np.allclose(rej, [0.5])
