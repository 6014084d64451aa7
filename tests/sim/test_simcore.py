"""The compiled world core (hil_sim/csrc/simcore.c) gives the Python models'
numbers bit for bit: the plant's RK4 with the motor lag and the IMU inputs,
the MPU-6050's DLPF, noise blocks, block updates and register updates; and a
SIL run is the same with or without it."""
import math
import random

import numpy as np
import pytest

from hil_sim import mpu6050 as mpu
from hil_sim.mpu6050 import Mpu6050Device, wake_and_configure
from hil_sim.plant import Plant, PlantCore, PlantParams, core_available
from hil_sim.sensors import body_angular_velocity, specific_force_body
from hil_sim.world import RealisticActuators

pytestmark = pytest.mark.skipif(not core_available(), reason="hil_sim._simcore is not built")

S0 = {"x": 2.3, "y": -0.1, "delta": 2.1, "theta": 0.2, "v": 0.3, "w": -0.4, "theta_rate": 0.5}


def test_plant_core_matches_plant_step_with_lag_and_imu_inputs():
    pp = PlantParams(m=2.3, l=0.12)
    a_ref = RealisticActuators(0.8, lag_s=0.01, delay_ticks=1)
    a_core = RealisticActuators(0.8, lag_s=0.01, delay_ticks=1)
    p_ref, p_core = Plant(pp, S0), Plant(pp, S0)
    core = PlantCore(p_core, a_core, h_imu_m=0.1)
    rng = random.Random(3)
    h = 0.001
    for tick in range(400):
        tl, tr = rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)    # some beyond the limit
        a_ref.command(tl, tr)
        a_core.command(tl, tr)
        ref_imu = []
        for _ in range(5):
            ul, ur = a_ref.substep(h)
            p_ref.step(ul, ur, h)
            acc = p_ref.accelerations()
            ref_imu += list(specific_force_body(p_ref.state, acc, 0.1, pp.g)
                            + body_angular_velocity(p_ref.state))
        got = core.advance(0.0, 0.0, h, 5)
        assert p_core.state == p_ref.state            # exactly, every tick
        assert got == (ul, ur) and core.acc == tuple(p_ref.accelerations())
        assert list(core.imu[0:30]) == ref_imu
        assert a_core.y == a_ref.y and a_core.max_abs_applied_nm == a_ref.max_abs_applied_nm
        assert p_core.t == p_ref.t and (p_core.tau_l, p_core.tau_r) == (p_ref.tau_l, p_ref.tau_r)


def test_plant_core_without_actuators_matches_substepped_plant():
    p_ref, p_core = Plant(PlantParams(), S0, substeps=5), Plant(PlantParams(), S0)
    core = PlantCore(p_core)
    for k in range(300):
        tl, tr = 0.3 * math.sin(0.05 * k), 0.2 * math.cos(0.03 * k)
        p_ref.step(tl, tr, 0.005)
        core.advance(tl, tr, 0.001, 5, imu=False, dt_total=0.005)
        assert p_core.state == p_ref.state and p_core.t == p_ref.t


def test_plant_core_refuses_non_finite_torque_and_bad_steps():
    core = PlantCore(Plant(PlantParams(), S0))
    with pytest.raises(ValueError):
        core.advance(math.nan, 0.0, 0.001, 5)
    with pytest.raises(ValueError):
        core.advance(0.0, 0.0, 0.0, 5)
    with pytest.raises(ValueError):
        core.advance(0.0, 0.0, 0.001, 0)


def _inputs(k):
    return ([0.3 * math.sin(0.01 * k), 0.05 * math.cos(0.02 * k), 9.7 + 0.1 * math.sin(0.03 * k)],
            [0.2 * math.sin(0.015 * k), 0.4 * math.cos(0.01 * k), -0.1 + 0.05 * math.sin(0.04 * k)])


@pytest.mark.slow
@pytest.mark.parametrize("dlpf,div", [(1, 4), (3, 0), (0, 0), (6, 1)])
def test_update_block_and_compiled_device_match_pure_python_updates(dlpf, div):
    """Block updates on the compiled device == per-sample updates on the
    pure-Python device, register for register (noise, per-unit errors, DLPF,
    sample-rate divider, DATA_RDY; DLPF 0 runs the gyro at 8 kHz: the block
    falls back to update())."""
    a = Mpu6050Device(seed=11)
    b = Mpu6050Device(seed=11, compiled=False)
    for d in (a, b):
        wake_and_configure(d, smplrt_div=div, dlpf_cfg=dlpf)
        d.i2c_write(0x38, b"\x01")
    from hil_sim._simcore import ffi
    buf = ffi.new("double[30]")
    for tick in range(2500):                        # past a 4096-sample noise block
        xs = []
        for j in range(5):
            f, w = _inputs(5 * tick + j)
            b.update(0.005 * tick + (j + 1) * 0.001, f, w)
            xs += f + w
        buf[0:30] = xs
        a.update_block(0.005 * tick, 0.001, 5, buf)
        assert a.registers == b.registers, tick
        assert a.i2c_read(0x3A, 1) == b.i2c_read(0x3A, 1)


def test_update_block_with_a_list_and_errors_like_update():
    dev = Mpu6050Device(seed=2)
    wake_and_configure(dev)
    dev.update_block(0.0, 0.001, 2, [0.0, 0.0, 9.8, 0.0, 0.0, 0.0] * 2)
    with pytest.raises(ValueError):
        dev.update_block(0.002, 0.001, 1, [math.nan, 0.0, 9.8, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        dev.update_block(0.0, 0.001, 1, [0.0, 0.0, 9.8, 0.0, 0.0, 0.0])   # time went backwards


def test_noise_blocks_same_in_c_and_python():
    c = mpu._Noise(np.random.default_rng(5), compiled=True)
    p = mpu._Noise(np.random.default_rng(5), compiled=False)
    for n in (c, p):
        n.configure(0.01, 44.0, 1000.0)
    for _ in range(9000):
        assert c.next() == p.next()


def test_dlpf_filter_same_in_c_and_python():
    for bw, delay, rate in ((184.0, 2e-3, 1000.0), (256.0, 0.98e-3, 8000.0), (5.0, 19e-3, 1000.0)):
        fc, fp = mpu._CFilter(bw, delay, rate, True), mpu._Filter(bw, delay, rate, True)
        for k in range(500):
            x = (math.sin(0.1 * k), math.cos(0.07 * k), 0.01 * k)
            assert fc.step(*x) == fp.step(*x)
        g = mpu._CFilter(bw, delay, rate, True)
        g.carry(fc)
        assert g.y == fc.y


def test_plant_core_failure_changes_nothing():
    acts = RealisticActuators(0.8, lag_s=0.01, delay_ticks=0)
    plant = Plant(PlantParams(), S0)
    core = PlantCore(plant, acts)
    acts.command(0.2, 0.1)
    core.advance(0.0, 0.0, 0.001, 5)
    before = (plant.state, plant.t, list(acts.y), acts.max_abs_applied_nm)
    acts._cmd = (math.inf, 0.0)                # what command() would refuse
    with pytest.raises(ValueError):
        core.advance(0.0, 0.0, 0.001, 5)
    assert (plant.state, plant.t, list(acts.y), acts.max_abs_applied_nm) == before


def test_general_update_after_compiled_blocks_matches_pure_python():
    """After compiled blocks, an irregular update() (interpolating from the
    last block's inputs, filter output and noise) is the pure-Python one."""
    from hil_sim._simcore import ffi

    a, b = Mpu6050Device(seed=4), Mpu6050Device(seed=4, compiled=False)
    for d in (a, b):
        wake_and_configure(d, smplrt_div=0, dlpf_cfg=1)
    buf = ffi.new("double[30]")
    t = 0.0
    for rnd in range(6):
        for tick in range(50):
            xs = []
            for j in range(5):
                f, w = _inputs(5 * tick + j + 1000 * rnd)
                b.update(t + (j + 1) * 0.001, f, w)
                xs += f + w
            buf[0:30] = xs
            a.update_block(t, 0.001, 5, buf)
            t += 0.005
            assert a.registers == b.registers
        f, w = _inputs(rnd)
        t += 0.0035                                 # 3.5 ms: the general, interpolating path
        for d in (a, b):
            d.update(t, f, w)
        assert a.registers == b.registers, rnd
        t = math.floor(t * 1000.0 + 1e-6) / 1000.0  # back onto the 1 kHz grid


@pytest.mark.slow
def test_runner_log_growth_gives_the_same_log(monkeypatch):
    """The tick loop's preallocated records (columns, raw struct rows, state
    references) grow when a hold runs long: starting them tiny changes nothing."""
    import hil_sim.runner as R

    a = R.run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    orig = R._Log.__init__
    monkeypatch.setattr(R._Log, "__init__", lambda self, n: orig(self, 16))
    b = R.run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    assert a.log.keys() == b.log.keys()
    for k in a.log:
        assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k
    assert a.summary["n_samples"] == b.summary["n_samples"] > 0
