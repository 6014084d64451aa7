"""The batch runner (hil_sim.batch): one C call steps every firmware of a
batch, the vectorised plant equals the scalar one, a batch of one equals
run_sil, and vehicle k of a batch equals a batch of one."""
import math

import numpy as np
import pytest

from hil_sim.batch import (INPUTS_DTYPE, OUTPUTS_DTYPE, RUN_SIL_PLANT, BatchError, BatchPlant,
                           BATCH_SUMMARY_KEYS, batch_metrics, plant_step_c, run_batch)
from hil_sim.plant import Plant, PlantParams
from hil_sim.runner import run_sil
from pytwip.firmware import Firmware, ffi, lib
from pytwip.metrics import summarize


def test_numpy_dtypes_have_the_c_layout():
    inp = np.zeros(3, dtype=INPUTS_DTYPE)
    inp["tick"] = [7, 8, 9]
    inp["imu_burst"][1] = [1, -2, 300, -4000, 5, 6, -32768]
    inp["enc_right"][2] = 0xBEEF
    inp["uwb_range_m"][0] = [1.5, 2.5, 3.5, 4.5]
    inp["uwb_new_mask"][0] = 0b1011
    c = ffi.cast("twip_inputs_t *", ffi.from_buffer(inp))
    assert [c[i].tick for i in range(3)] == [7, 8, 9]
    raw = bytes(c[1].imu_burst)
    assert raw == np.array([1, -2, 300, -4000, 5, 6, -32768], dtype=">i2").tobytes()
    assert c[2].enc_right == 0xBEEF
    assert list(c[0].uwb_range_m) == [1.5, 2.5, 3.5, 4.5]
    assert c[0].uwb_new_mask == 0b1011
    assert INPUTS_DTYPE.itemsize == ffi.sizeof("twip_inputs_t")
    assert OUTPUTS_DTYPE.itemsize == ffi.sizeof("twip_outputs_t")


def test_step_batch_equals_single_steps():
    """twip_step_batch over N instances == twip_step on N separate Firmware objects."""
    n = 4
    fws = ffi.new("twip_fw_t[]", n)
    cfg = ffi.new("twip_cfg_t *")
    lib.twip_cfg_defaults(cfg)
    singles = [Firmware() for _ in range(n)]
    for i in range(n):
        assert lib.twip_init(ffi.addressof(fws, i), cfg) == lib.TWIP_OK
    inp = np.zeros(n, dtype=INPUTS_DTYPE)
    out = np.zeros(n, dtype=OUTPUTS_DTYPE)
    rng = np.random.default_rng(1)
    for k in range(50):
        inp["tick"] = k
        inp["imu_ok"] = 1
        burst = np.zeros((n, 7))
        burst[:, 0] = rng.integers(-300, 300, n)
        burst[:, 2] = 8192 + rng.integers(-50, 50, n)
        burst[:, 5] = rng.integers(-100, 100, n)
        inp["imu_burst"] = burst
        inp["enc_left"] = rng.integers(0, 65535, n)
        inp["enc_right"] = rng.integers(0, 65535, n)
        inp["imu_ok"][3] = 0 if k % 7 == 0 else 1      # some failures: statuses differ
        bad = lib.twip_step_batch(fws, ffi.cast("twip_inputs_t *", ffi.from_buffer(inp)),
                                  ffi.cast("twip_outputs_t *", ffi.from_buffer(out)), n)
        n_bad = 0
        for i, fw in enumerate(singles):
            ffi.memmove(fw.inputs, ffi.from_buffer(inp[i:i + 1]), ffi.sizeof("twip_inputs_t"))
            o = fw.step()
            assert (o.tau_left_nm, o.tau_right_nm, o.mode, o.flags, o.status) == tuple(
                out[i][["tau_left_nm", "tau_right_nm", "mode", "flags", "status"]].item())
            n_bad += o.status != lib.TWIP_OK
        assert bad == n_bad
    assert lib.twip_step_batch(ffi.NULL, ffi.NULL, ffi.NULL, 3) == 3


def _torques(k):
    return 0.05 * math.sin(0.01 * k), 0.04 * math.cos(0.013 * k) - 0.01


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["numpy", "c"])
def test_vectorised_plant_equals_scalar(engine):
    """2 s at 1 kHz with time-varying torques: every vehicle of the vectorised
    plant follows the scalar plant with its own parameters to ~1e-9."""
    masses = [1.4, 2.0, 2.6]
    pp = {k: np.full(3, v) for k, v in PlantParams().as_dict().items()}
    pp["m"] = np.array(masses)
    pp["l"] = np.array([0.09, 0.1, 0.12])
    s0 = {"x": 1.0, "y": -0.5, "delta": 0.3, "theta": 0.2, "v": 0.1}
    scal = [Plant(PlantParams(m=m, l=pp["l"][i]), s0) for i, m in enumerate(masses)]
    st = np.array([[s0.get(name, 0.0)] * 3 for name in
                   ("x", "y", "delta", "v", "w", "theta", "theta_rate", "phi_l", "phi_r")])
    bp = BatchPlant(pp, st)
    for k in range(2000):
        tl, tr = _torques(k)
        for p in scal:
            p.step(tl, tr, 0.001)
        if engine == "numpy":
            bp.rk4(np.full(3, tl), np.full(3, tr), 0.001)
        else:
            plant_step_c(bp, tl, tr, 0.001, 1)
    for i, p in enumerate(scal):
        np.testing.assert_allclose(bp.state[:, i], p.state, rtol=0, atol=1e-9)
    # and the motion is not trivial (the test can fail)
    assert abs(scal[0].state[0] - 1.0) > 0.01
    assert abs(scal[0].state[5] - scal[2].state[5]) > 1e-3


def test_c_kernel_accelerations_and_substeps():
    p = Plant(PlantParams(), {"theta": 0.1, "w": 0.3})
    bp = BatchPlant({k: np.full(1, v) for k, v in PlantParams().as_dict().items()},
                    np.array(p.state)[:, None])
    acc = plant_step_c(bp, 0.1, -0.05, 0.001, 5)
    for _ in range(5):
        p.step(0.1, -0.05, 0.001)
    np.testing.assert_allclose(bp.state[:, 0], p.state, atol=1e-12)
    np.testing.assert_allclose(acc[:, 0], p.accelerations(), atol=1e-12)


@pytest.mark.slow
def test_batch_of_one_equals_run_sil_paper():
    """Same firmware, same plant, same (paper) sensors: the trajectories agree."""
    b = run_batch("circle", "2S-B", n=1, duration_s=6.0, profile="paper", log_every=1,
                  **RUN_SIL_PLANT)
    r = run_sil("circle", "2S-B", duration_s=6.0, profile="paper", link="none")
    for col in ("x_m", "y_m", "theta_rad", "ref_x_m", "ref_y_m", "tau_l_nm", "tau_r_nm"):
        a, q = b.log[col][0], r.log[col]
        assert a.shape == q.shape
        np.testing.assert_allclose(a, q, rtol=0, atol=1e-9, equal_nan=True, err_msg=col)
    # the metrics follow pytwip.metrics' definitions
    s = r.summary
    m = b.metrics
    assert m["tilt_settling_s"][0] == pytest.approx(s["tilt_settling_s"], abs=1e-9)
    assert m["max_abs_tilt_rad"][0] == pytest.approx(s["max_abs_tilt_rad"], abs=1e-12)
    assert m["max_pos_err_m"][0] == pytest.approx(s["max_pos_err_m"], abs=1e-12)
    assert m["rms_x_full_m"][0] == pytest.approx(s["rms_x_full_m"], rel=1e-9)
    assert bool(m["diverged"][0]) is s["diverged"] is False


@pytest.mark.slow
def test_numpy_and_c_plant_engines_agree():
    a = run_batch("hexagon", "2S-B", n=2, duration_s=3.0, profile="paper", plant_engine="c",
                  log_every=1, plant={"m": [1.6, 2.5]})
    b = run_batch("hexagon", "2S-B", n=2, duration_s=3.0, profile="paper", plant_engine="numpy",
                  log_every=1, plant={"m": [1.6, 2.5]})
    np.testing.assert_allclose(a.log["theta_rad"], b.log["theta_rad"], atol=1e-9)
    np.testing.assert_allclose(a.log["x_m"], b.log["x_m"], atol=1e-9)


@pytest.mark.slow
def test_batch_metrics_match_summarize():
    b = run_batch("circle", "2S-B", n=2, duration_s=12.0, profile="paper", log_every=1,
                  plant={"m": [2.0, 2.4]})
    for i in range(2):
        log = {k: v[i] for k, v in b.log.items()}
        s = summarize(log)
        m = {k: v[i] for k, v in b.metrics.items()}
        for key in BATCH_SUMMARY_KEYS:
            want = s[key]
            if want is None:
                assert math.isnan(m[key]), key
            else:
                assert m[key] == want, key      # the same code: equal, not close
        assert bool(m["diverged"]) is s["diverged"]
        assert m["rms_pos_m"] == math.hypot(m["rms_x_m"], m["rms_y_m"]) or math.isnan(m["rms_pos_m"])


def test_batch_metrics_are_summarize_on_each_vehicle():
    """batch_metrics is summarize per vehicle (the sweep rows and a single run's
    summary use one metric code): on a synthetic two-vehicle log where one
    settles only for a moment at the end (the dwell rule: not settled) and the
    other settles, every figure equals summarize's."""
    t = np.arange(0.0, 20.0, 0.005)
    th = np.vstack([0.2 * np.exp(-t / 0.5), np.where(t < 19.8, 0.2, 0.0)])
    x = np.vstack([np.cos(t), np.cos(t) + 0.3 * np.exp(-t)])
    y = np.vstack([np.sin(t), np.sin(t)])
    log = {"t_s": np.vstack([t, t]), "theta_rad": th, "x_m": x, "y_m": y,
           "delta_rad": np.vstack([t + np.pi / 2] * 2), "ref_x_m": np.vstack([np.cos(t)] * 2),
           "ref_y_m": np.vstack([np.sin(t)] * 2), "ref_delta_rad": np.vstack([t + np.pi / 2] * 2),
           "tau_l_nm": np.vstack([np.sin(t), 0.5 * np.sin(t)]),
           "tau_r_nm": np.vstack([np.cos(t), 0.5 * np.cos(t)])}
    m = batch_metrics(log)
    assert math.isfinite(m["tilt_settling_s"][0]) and math.isnan(m["tilt_settling_s"][1])
    for i in range(2):
        s = summarize({k: v[i] for k, v in log.items()})
        for key in BATCH_SUMMARY_KEYS:
            assert (math.isnan(m[key][i]) if s[key] is None else m[key][i] == s[key]), key


@pytest.mark.slow
def test_vehicle_k_equals_batch_of_one():
    """Realistic world (noise, per-vehicle parameters, seeds): vehicle k of a
    batch of three is the same run as a batch of one with its seed/parameters."""
    kw = dict(traj="circle", ctrl="2S-B", duration_s=3.0, profile="realistic", log_every=1)
    seeds = [11, 5, 42]
    m = [1.5, 2.3, 2.0]
    sig = [0.05, 0.2, 0.1]
    full = run_batch(seeds=seeds, plant={"m": m}, sensor={"uwb.sigma_m": sig,
                                                         "bump.rate_hz": 2.0,
                                                         "bump.impulse_ns": 0.05}, **kw)
    one = run_batch(seeds=[seeds[1]], plant={"m": [m[1]]},
                    sensor={"uwb.sigma_m": [sig[1]], "bump.rate_hz": 2.0,
                            "bump.impulse_ns": 0.05}, **kw)
    for col in ("x_m", "theta_rad", "tau_l_nm", "ref_x_m"):
        np.testing.assert_array_equal(full.log[col][1], one.log[col][0], err_msg=col)
    # the seeds matter: vehicles 0 and 2 differ from 1 (not a constant world)
    assert not np.allclose(full.log["tau_l_nm"][0], full.log["tau_l_nm"][1])
    other = run_batch(seeds=[seeds[0]], plant={"m": [m[1]]},
                      sensor={"uwb.sigma_m": [sig[1]], "bump.rate_hz": 2.0,
                              "bump.impulse_ns": 0.05}, **kw)
    assert not np.array_equal(other.log["tau_l_nm"][0], one.log["tau_l_nm"][0])


def test_randomised_mass_changes_the_lean():
    """The firmware keeps its nominal model; a heavier body (same CoM height)
    needs a larger torque to recover the same initial tilt. Each vehicle equals
    the scalar plant's physics (run_sil with plant_overrides)."""
    b = run_batch("circle", "2S-B", n=2, duration_s=2.0, profile="paper", log_every=1,
                  plant={"m": [1.4, 2.6]}, **RUN_SIL_PLANT)
    light, heavy = b.log["theta_rad"]
    assert np.max(np.abs(light - heavy)) > 1e-3
    r = run_sil("circle", "2S-B", duration_s=2.0, profile="paper", link="none",
                plant_overrides={"m": 2.6})
    np.testing.assert_allclose(heavy, r.log["theta_rad"], atol=1e-9)
    assert b.metrics["peak_tau_l_nm"][1] > b.metrics["peak_tau_l_nm"][0]


def test_firmware_params_are_range_checked_before_running():
    with pytest.raises(BatchError, match="CTRL_TAU_MAX"):
        run_batch("circle", "2S-B", n=2, duration_s=1.0, params={"CTRL_TAU_MAX": [0.5, 1e6]})
    with pytest.raises(BatchError, match="unknown firmware parameter"):
        run_batch("circle", "2S-B", n=1, duration_s=1.0, params={"NOPE": 1.0})
    with pytest.raises(BatchError, match="finite"):
        run_batch("circle", "2S-B", n=1, duration_s=1.0, params={"CTRL_TAU_MAX": float("nan")})


def test_bad_batch_inputs_are_refused():
    with pytest.raises(BatchError, match="unknown plant parameter"):
        run_batch(n=1, duration_s=1.0, plant={"mass": 2.0})
    with pytest.raises(BatchError, match="positive"):
        run_batch(n=1, duration_s=1.0, plant={"m": -1.0})
    with pytest.raises(BatchError, match="needs profile realistic"):
        run_batch(n=1, duration_s=1.0, profile="paper", sensor={"uwb.sigma_m": 0.2})
    with pytest.raises(BatchError, match="unknown sensor parameter"):
        run_batch(n=1, duration_s=1.0, profile="realistic", sensor={"uwb.sigmaa": 0.2})
    with pytest.raises(BatchError, match="probability"):
        run_batch(n=1, duration_s=1.0, profile="realistic", sensor={"uwb.dropout_p": 1.5})
    with pytest.raises(BatchError, match="3 values"):
        run_batch(n=3, duration_s=1.0, plant={"m": [2.0, 2.1]})
    with pytest.raises(BatchError, match="trajectory"):
        run_batch("square", n=1, duration_s=1.0)
    with pytest.raises(BatchError, match="controller"):
        run_batch(ctrl="3S-Q", n=1, duration_s=1.0)


@pytest.mark.slow
def test_uwb_dropout_fault_starves_the_estimator():
    """A UWB outage (per vehicle) lets the position estimate drift on odometry
    only; with the realistic profile's noise the position error grows."""
    kw = dict(traj="circle", ctrl="2S-B", duration_s=8.0, profile="realistic", seeds=[3, 3])
    b = run_batch(sensor={"fault.uwb_dropout_t_s": [0.0, 2.0], "fault.uwb_dropout_s": [0.0, 6.0],
                          "imu.gyro_bias_sigma_dps": 0.0}, **kw)
    # vehicle 0 (no fault) and vehicle 1 (outage from 2 s) share the seed:
    # identical until the outage, different after it
    t = b.log["t_s"][0]
    before = t < 2.0
    np.testing.assert_array_equal(b.log["x_m"][0][before], b.log["x_m"][1][before])
    assert not np.array_equal(b.log["x_m"][0][~before], b.log["x_m"][1][~before])


@pytest.mark.slow
def test_realistic_imu_and_actuators_keep_balance():
    """The realistic subset's IMU (per-unit errors, noise, DLPF lag) and
    actuators (limit, delay, lag) with error-free UWB: every seed stays up and
    on its path; the per-unit gyro bias is what the firmware's calibration removes."""
    clean_uwb = {"uwb.sigma_m": 0.0, "uwb.bias_max_m": 0.0, "uwb.sig_bias_m": 0.0,
                 "uwb.nlos_p": 0.0, "uwb.outlier_p": 0.0, "uwb.dropout_p": 0.0}
    b = run_batch("circle", "2S-B", seeds=[0, 1, 2, 3], duration_s=10.0, profile="realistic",
                  sensor=clean_uwb)
    assert not b.metrics["diverged"].any()
    assert np.all(b.metrics["max_abs_tilt_rad"] < 0.5)
    assert np.all(b.metrics["max_pos_err_m"] < 1.0)
    assert b.rtf > 0 and set(b.timing) >= {"firmware", "plant", "sensors", "logging"}
    # without the calibration's work a 2 deg/s bias would tilt the estimate: the
    # estimate's tilt error stays small
    err = b.log["est_theta_rad"] - b.log["theta_rad"]
    assert np.nanmax(np.abs(err[:, b.log["t_s"][0] > 2.0])) < 0.05


def test_batch_metrics_flag_divergence():
    t = np.arange(0, 2.0, 0.01)
    n = t.size
    log = {c: np.zeros((2, n)) for c in ("x_m", "y_m", "delta_rad", "ref_x_m", "ref_y_m",
                                          "ref_delta_rad", "tau_l_nm", "tau_r_nm")}
    log["t_s"] = np.tile(t, (2, 1))
    log["theta_rad"] = np.zeros((2, n))
    log["theta_rad"][1, 150:] = 2.0          # vehicle 1 falls at t = 1.5 s
    m = batch_metrics(log)
    assert list(m["diverged"]) == [False, True]
    assert m["diverged_at_s"][1] == pytest.approx(1.5)


@pytest.mark.slow
def test_c_sensors_equal_numpy_sensors_realistic():
    """The C sensor pass (twip_sim_sense: IMU with the realistic DLPF lag, per-unit
    errors and noise, encoders) and the C plant reproduce the numpy engine's run
    exactly (run_sil's stepped lag, which both engines have)."""
    kw = dict(traj="circle", ctrl="2S-B", seeds=[4, 9], duration_s=3.0, profile="realistic",
              log_every=1, plant_lag="step", plant={"m": [1.7, 2.3]})
    a = run_batch(plant_engine="c", **kw)
    b = run_batch(plant_engine="numpy", **kw)
    for col in ("x_m", "theta_rad", "tau_l_nm", "est_theta_rad"):
        np.testing.assert_array_equal(a.log[col], b.log[col], err_msg=col)
    assert np.nanmax(np.abs(a.log["tau_l_nm"])) > 0.01
    with pytest.raises(BatchError, match="plant_lag"):
        run_batch(plant_engine="numpy", **{**kw, "plant_lag": "exact"})
    with pytest.raises(BatchError, match="plant_lag"):
        run_batch(n=1, duration_s=1.0, plant_lag="held")


@pytest.mark.slow
def test_default_integrator_open_loop_accuracy():
    """Open loop: 0.2 s windows of a realistic closed-loop run (10 ms motor lag)
    replayed with the same commands. The default (one RK4 step per 200 Hz tick,
    lag exact at the stage times) stays within 5e-5 rad / 5e-6 m of RK4 at
    5 kHz (measured 5.1e-5 rad, 4.8e-6 m max over 22 windows; 6.3e-5 rad over the
    study's 240); stepping the lag per substep and holding it (run_sil's 1 kHz
    scheme) is first order in the step: 0.05 rad."""
    from hil_sim.batch import replay_open_loop

    r = run_batch("circle", "2S-B", seeds=[0, 1], duration_s=6.0, profile="realistic",
                  log_every=1, log_state=True, **RUN_SIL_PLANT)
    t = r.log["t_s"][0]
    starts = [int(np.searchsorted(t, s)) for s in np.arange(0.0, 5.5, 0.5)]
    veh, i0 = np.repeat([0, 1], len(starts)), np.tile(starts, 2)
    ref = replay_open_loop(r.log, veh, i0, 40, 5000.0, "exact", 0.010)

    def err(hz, lag):
        o = replay_open_loop(r.log, veh, i0, 40, hz, lag, 0.010)
        return (np.abs(o[:, 3] - ref[:, 3]).max(),
                np.hypot(o[:, 0] - ref[:, 0], o[:, 1] - ref[:, 1]).max())

    th, pos = err(200.0, "exact")
    assert th < 3e-4 and pos < 3e-5
    th_step, _ = err(1000.0, "step")
    assert th_step > 100 * th          # the reference tells the schemes apart
    th_400, _ = err(400.0, "exact")
    assert th_400 < th / 8             # fourth order: 2x the rate, ~16x smaller


@pytest.mark.slow
def test_default_integrator_paper_metrics_match_run_sil_plant():
    """Paper profile (no motor lag), circle 12 s, three masses: the default
    integrator's metrics against run_sil's 1 kHz plant (measured |d| 8.1e-6 rad
    max tilt, 5.4e-7 m max position error, 1.8e-5 m RMS after settling, 3.9e-4 m
    whole-run RMS)."""
    kw = dict(traj="circle", ctrl="2S-B", n=3, duration_s=12.0, profile="paper",
              plant={"m": [1.4, 2.0, 2.6]})
    a = run_batch(**kw, **RUN_SIL_PLANT)
    b = run_batch(**kw)
    d = {k: np.max(np.abs(a.metrics[k] - b.metrics[k]))
         for k in ("max_abs_tilt_rad", "max_pos_err_m", "rms_pos_m", "rms_pos_full_m")}
    assert d["max_abs_tilt_rad"] < 1e-4
    assert d["max_pos_err_m"] < 1e-5
    assert d["rms_pos_m"] < 2e-4
    assert d["rms_pos_full_m"] < 3e-3
    assert not a.metrics["diverged"].any() and not b.metrics["diverged"].any()
    assert d["max_abs_tilt_rad"] > 0          # a different integrator, not the same one


@pytest.mark.slow
def test_default_integrator_realistic_distribution():
    """Realistic profile, 40 seeds, circle 10 s: the metric means of the default
    integrator and of RK4 at 1 kHz with the same exact lag agree (measured:
    max |theta| 0.4505 vs 0.4506 rad, whole-run RMS 215.5 vs 215.4 mm, one
    divergence each); holding the lag over a 5 ms step instead shifts the peak
    tilt by -5 %."""
    kw = dict(traj="circle", ctrl="2S-B", duration_s=10.0, profile="realistic", seeds=range(40))
    ref = run_batch(plant_rate_hz=1000.0, **kw).metrics
    new = run_batch(**kw).metrics
    held = run_batch(plant_rate_hz=200.0, plant_lag="step", **kw).metrics

    def rel(m, key):
        ok = ~ref["diverged"] & ~m["diverged"]
        return abs(np.mean(m[key][ok]) / np.mean(ref[key][ok]) - 1.0)

    assert abs(int(new["diverged"].sum()) - int(ref["diverged"].sum())) <= 1
    assert rel(new, "max_abs_tilt_rad") < 0.01
    assert rel(new, "rms_pos_full_m") < 0.01
    assert rel(new, "max_pos_err_m") < 0.01
    assert rel(held, "max_abs_tilt_rad") > 0.02
