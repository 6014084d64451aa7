"""The batch runner (hil_sim.batch): one C call steps every firmware of a
batch, N vehicles of the one world (hil_sim.world.World) on the one rig; a
batch of one equals run_sil, vehicle k of a batch equals a batch of one, the
metrics are pytwip.metrics.summarize per vehicle, bad input is refused
before anything runs. (Batch == single runs on the realistic profile, the
issue's acceptance test: tests/system/test_batch_single.py.)"""
import math

import numpy as np
import pytest

from hil_sim.batch import BATCH_SUMMARY_KEYS, BatchError, batch_metrics, run_batch
from hil_sim.rig import OUT_DTYPE
from hil_sim.runner import run_sil
from hil_sim.world import cstruct_dtype
from pytwip.firmware import Firmware, ffi, lib
from pytwip.metrics import summarize

INPUTS_DTYPE = cstruct_dtype("twip_inputs_t")
OUTPUTS_DTYPE = OUT_DTYPE


def test_numpy_dtypes_have_the_c_layout():
    inp = np.zeros(3, dtype=INPUTS_DTYPE)
    inp["tick"] = [7, 8, 9]
    # the burst is the MPU-6050's 14 register bytes (big-endian int16 words)
    inp["imu_burst"][1] = np.frombuffer(
        np.array([1, -2, 300, -4000, 5, 6, -32768], dtype=">i2").tobytes(), dtype=np.uint8)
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
        burst = np.zeros((n, 7), dtype=">i2")
        burst[:, 0] = rng.integers(-300, 300, n)
        burst[:, 2] = 8192 + rng.integers(-50, 50, n)
        burst[:, 5] = rng.integers(-100, 100, n)
        inp["imu_burst"] = burst.view(np.uint8).reshape(n, 14)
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


@pytest.mark.slow
def test_batch_of_one_equals_run_sil_paper():
    """Same firmware, same plant, same (paper) sensors: the trajectories agree."""
    b = run_batch("circle", "2S-B", n=1, duration_s=6.0, profile="paper", log_every=1,
                  columns=None)
    r = run_sil("circle", "2S-B", duration_s=6.0, profile="paper", link="none")
    assert set(b.log) == set(r.log)
    for col, q in r.log.items():
        a = b.log[col][0]
        assert a.shape == q.shape
        assert np.array_equal(a, q, equal_nan=True), col
    # the metrics are the summary's figures, equal
    s = r.summary
    m = b.metrics
    for key in BATCH_SUMMARY_KEYS:
        assert (math.isnan(m[key][0]) if s[key] is None else m[key][0] == s[key]), key
    assert bool(m["diverged"][0]) is s["diverged"] is False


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
                  plant={"m": [1.4, 2.6]})
    light, heavy = b.log["theta_rad"]
    assert np.max(np.abs(light - heavy)) > 1e-3
    r = run_sil("circle", "2S-B", duration_s=2.0, profile="paper", link="none",
                plant_overrides={"m": 2.6})
    assert np.array_equal(heavy, r.log["theta_rad"])
    # the release tick's command depends only on the (same) start state, and with STV_K2 45
    # (was 10) it is both vehicles' peak; the recovery after it is where the mass tells
    assert b.metrics["peak_tau_l_nm"][1] >= b.metrics["peak_tau_l_nm"][0]
    after = b.log["t_s"][0] > 0
    tau = np.abs(b.log["tau_l_nm"][:, after])
    assert tau[1].max() > tau[0].max()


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
    with pytest.raises(BatchError, match="does not divide"):
        run_batch(n=1, duration_s=1.0, profile="realistic", sensor={"uwb.rate_hz": 7.0})
    with pytest.raises(BatchError, match="fault"):
        run_batch(n=2, duration_s=1.0, faults=["push@1+2:0.3"])
    with pytest.raises(BatchError, match="2 lists"):
        run_batch(n=2, duration_s=1.0, faults=[["push@1:0.3"]])
    with pytest.raises(BatchError, match="plant_lag"):
        run_batch(n=1, duration_s=1.0, plant_lag="held")
    with pytest.raises(BatchError, match="log_every"):
        run_batch(n=1, duration_s=1.0, log_every=0)
    with pytest.raises(BatchError, match="seeds"):
        run_batch(seeds=[-1], duration_s=1.0)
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
    # the nominal vehicle: a check of the IMU and actuator models, not of a population;
    # on the paper's raw circle, where these bounds were measured: on the feasible
    # reference (docs/model.md §3.7), at rest during the release, a vehicle's catch
    # of the 0.2 rad release can carry it ~1 m behind (seed 3: 1.05 m; realistic
    # circle seeds 0-59: p99 0.97 m), which tests/system/test_reference.py covers
    b = run_batch("circle", "2S-B", seeds=[0, 1, 2, 3], duration_s=10.0, profile="realistic",
                  sensor=clean_uwb, params={"REF_MODE": 0.0}, timing={}, population="nominal")
    assert not b.metrics["diverged"].any()
    # the release transient from theta0 = 0.2 rad peaks 0.12-0.18 s after release:
    # measured 0.42/0.53/0.62/0.39 rad on the one world (issue 14). The bound was
    # 0.5 for the old batch's own world (0.46/0.40/0.35/0.41 rad); the old single
    # runs' world already peaked at 0.42-0.56 rad (realistic circle, seeds 0-5).
    assert np.all(b.metrics["max_abs_tilt_rad"] < 0.7)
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
def test_paper_integrator_at_200_hz_metrics_match_the_1_khz_default():
    """Paper profile (no motor lag), circle 12 s, three masses: RK4 at 200 Hz (the
    realistic profile's integrator) against the paper profile's RK4 at 1 kHz
    (measured |d| 8.1e-6 rad max tilt, 5.0e-7 m max position error, 3.2e-5 m RMS
    after settling, 3.9e-4 m whole-run RMS)."""
    kw = dict(traj="circle", ctrl="2S-B", n=3, duration_s=12.0, profile="paper",
              plant={"m": [1.4, 2.0, 2.6]})
    a = run_batch(**kw)
    b = run_batch(plant_rate_hz=200.0, plant_lag="exact", **kw)
    assert a.world.plant_rate_hz == 1000.0 and b.world.plant_rate_hz == 200.0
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
    integrator and of RK4 at 1 kHz with the same exact lag agree (measured on
    issue 14's world: max |theta| 0.46627 vs 0.46626 rad, whole-run RMS 182.66 vs
    182.62 mm, no divergence; before: 0.4505 vs 0.4506 rad, 215.5 vs 215.4 mm,
    one divergence each; with issue 15's estimator and stand calibration: 0.47746
    vs 0.47748 rad, 172.03 vs 172.00 mm); holding the lag over a 5 ms step instead
    shifts the peak tilt by -5.7 % (now -5.6 %). The push recovery is off, as in the
    world these were measured in: it starts at the release's tilt rate, a threshold
    that makes each run's path depend on the integrator's rounding (with it on the
    whole-run RMS means differ by 2 %, seed by seed by up to 0.07 m)."""
    # issue 14's world, which the figures and bounds are of (here: 0.456 rad, held -5.4 %):
    # the nominal vehicle, the ideal actuator (its first-order lag is what the integrators
    # differ on; the gearmotor is the default now), no GM bias, misalignment or vibration,
    # the raw reference and STV_K2 10. On the defaults with motor.model 0 the held lag
    # shifts the (smaller, 0.21 rad) peak tilt by -1.4 % only
    kw = dict(traj="circle", ctrl="2S-B", duration_s=10.0, profile="realistic", seeds=range(40),
              population="nominal", params={"STV_K2": 10.0, "REF_MODE": 0, "RCV_ENABLE": 0},
              sensor={"motor.model": 0, "uwb.gm_sigma_m": 0.0, "imu.misalign_sigma_deg": 0.0,
                      "imu.vib_accel_mg_per_radps": 0.0, "imu.vib_gyro_dps_per_radps": 0.0})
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
