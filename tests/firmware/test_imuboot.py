"""The firmware's MPU-6050 start-up over the board's I2C interface (reset, wake,
WHO_AM_I, configure, read-back verify, retries), the still-rig gyro
calibration, and arming refused with a reason until both succeeded — also over
MAVLink (COMMAND_ACK.result_param2). Driven by a small register-level fake
that follows the hil_sim.mpu6050 contract (power-on PWR_MGMT_1 = 0x40,
WHO_AM_I = 0x68, DEVICE_RESET, auto-increment reads, data registers encoded
with the configured full-scale ranges only while awake)."""
import math
import struct

import numpy as np
import pytest

from pytwip import mavlink_dialect as md
from pytwip._twip import ffi, lib
from pytwip.firmware import Firmware, TwipError

from hil_sim import rig
from hil_sim.mpu6050 import Mpu6050Device
from hil_sim.world import World, resolve
from twiptest import G0, Gcs, acks, burst, module_cfg, uwb_ranges

RATE = 200
CAL_TICKS = 100            # default CAL_TIME_S 0.5 s x 200 Hz
DPS = math.pi / 180.0
GYRO_LSB_PER_DPS = {0: 131.0, 1: 65.5, 2: 32.8, 3: 16.4}
ACC_LSB_PER_G = {0: 16384.0, 1: 8192.0, 2: 4096.0, 3: 2048.0}


class FakeMpu:
    """Register-level MPU-6050 fake (register map RM-MPU-6000A rev 4.2)."""

    def __init__(self, who_am_i=0x68, gyro_bias_dps=(0.0, 0.0, 0.0), gyro_noise_dps=0.0,
                 seed=0, reset_reads=1, stuck_regs=(), nack_first=0, bus_dead=False):
        self.who_am_i = who_am_i
        self.registers = bytearray(128)
        self.gyro_bias_dps = np.asarray(gyro_bias_dps, float)
        self.gyro_noise_dps = gyro_noise_dps
        self.rng = np.random.default_rng(seed)
        self.reset_reads = reset_reads      # PWR_MGMT_1 reads until DEVICE_RESET clears (None: never)
        self.stuck_regs = set(stuck_regs)   # writes to these are ignored
        self.nack_left = nack_first
        self.bus_dead = bus_dead
        self.writes = []                    # (reg, bytes) of every acknowledged write
        self.reads = []                     # (reg, n) of every acknowledged read
        self._resetting = 0
        self._power_on()

    def _power_on(self):
        self.registers[:] = bytes(128)
        self.registers[0x6B] = 0x40
        self.registers[0x75] = self.who_am_i

    def _bus_ok(self):
        if self.bus_dead:
            return False
        if self.nack_left > 0:
            self.nack_left -= 1
            return False
        return True

    def i2c_write(self, reg, data):
        if not self._bus_ok():
            return False
        self.writes.append((reg, bytes(data)))
        for i, b in enumerate(data):
            r = reg + i
            if r in self.stuck_regs or r == 0x75:
                continue
            if r == 0x6B and b & 0x80:
                self._power_on()
                self.registers[0x6B] |= 0x80          # reads back set until the reset is done
                self._resetting = self.reset_reads
                continue
            self.registers[r] = b
        return True

    def i2c_read(self, reg, n):
        if not self._bus_ok():
            return None
        self.reads.append((reg, n))
        if reg == 0x6B and self.registers[0x6B] & 0x80 and self._resetting is not None:
            self._resetting -= 1
            if self._resetting <= 0:
                self.registers[0x6B] &= 0x7F
        return bytes(self.registers[reg:reg + n])

    def sample(self, acc_mps2=(0.0, 0.0, G0), gyro_radps=(0.0, 0.0, 0.0)):
        """Latch one sample into 0x3B..0x48 (nothing while asleep or resetting)."""
        if self.registers[0x6B] & 0xC0:
            return
        gfs = (self.registers[0x1B] >> 3) & 3
        afs = (self.registers[0x1C] >> 3) & 3
        g_dps = np.degrees(np.asarray(gyro_radps, float)) + self.gyro_bias_dps
        if self.gyro_noise_dps > 0.0:
            g_dps = g_dps + self.rng.normal(0.0, self.gyro_noise_dps, 3)

        def i16(v):
            return max(-32768, min(32767, int(round(v))))
        a = [i16(x / G0 * ACC_LSB_PER_G[afs]) for x in acc_mps2]
        g = [i16(x * GYRO_LSB_PER_DPS[gfs]) for x in g_dps]
        self.registers[0x3B:0x49] = struct.pack(">7h", a[0], a[1], a[2], 0, g[0], g[1], g[2])


def run(fw, dev, ticks, acc=(0.0, 0.0, G0), gyro=(0.0, 0.0, 0.0), gcs=None, imu_ok=True):
    """Step the firmware `ticks` times reading the 14-byte burst from dev."""
    inp = fw.inputs
    for _ in range(ticks):
        k = getattr(fw, "_k", 0)
        dev.sample(acc, gyro)
        b = dev.i2c_read(0x3B, 14) if imu_ok else None
        inp.tick = k
        inp.imu_ok = 1 if b is not None else 0
        if b is not None:
            fw.set_imu_burst(b)
        uwb_ranges(inp, k)
        fw.step()
        if gcs is not None:
            gcs.poll()
        fw._k = k + 1
    return fw.outputs


def cal_bias_dps(fw):
    return np.degrees(np.array(fw.boot_info()["cal_bias_radps"]))


# ---- the start-up sequence -------------------------------------------------------

@pytest.mark.parametrize("params, regs", [
    ({}, (0x04, 0x01, 0x08, 0x08)),                                    # defaults (DLPF 1: system tuning)
    ({"IMU_DLPF": 0, "IMU_SMPLRT_DIV": 39, "IMU_GYRO_FS": 3, "IMU_ACC_FS": 2},
     (39, 0x00, 0x18, 0x10)),
    ({"IMU_DLPF": 6, "IMU_SMPLRT_DIV": 0, "IMU_GYRO_FS": 0, "IMU_ACC_FS": 0},
     (0x00, 0x06, 0x00, 0x00)),
    ({"IMU_DLPF": 1, "IMU_SMPLRT_DIV": 255, "IMU_GYRO_FS": 2, "IMU_ACC_FS": 3},
     (0xFF, 0x01, 0x10, 0x18)),
])
def test_boot_writes_exactly_the_sequence_and_verifies(params, regs):
    fw = Firmware(params)
    dev = FakeMpu()
    fw.boot_imu(dev)
    smplrt, config, gyro, accel = regs
    assert dev.writes == [(0x6B, b"\x80"), (0x6B, b"\x01"), (0x19, bytes([smplrt])),
                          (0x1A, bytes([config])), (0x1B, bytes([gyro])), (0x1C, bytes([accel]))]
    assert dev.reads == [(0x6B, 1), (0x75, 1), (0x19, 4), (0x6B, 1)]
    assert bytes(dev.registers[0x19:0x1D]) == bytes(regs) and dev.registers[0x6B] == 0x01
    info = fw.boot_info()
    assert info["state"] == lib.TWIP_BOOT_OK and info["error"] == lib.TWIP_BOOT_ERR_NONE
    assert info["who_am_i"] == 0x68 and info["attempts"] == 1
    assert info["n_writes"] == 6 and info["n_reads"] == 4 and info["n_nacks"] == 0
    assert info["cal_state"] == "running"


def test_reset_is_polled_until_it_clears():
    fw = Firmware()
    dev = FakeMpu(reset_reads=4)
    fw.boot_imu(dev)
    assert dev.reads[:4] == [(0x6B, 1)] * 4 and dev.reads[4] == (0x75, 1)
    # never clearing: RESET_TIMEOUT after IMU reset_polls (10) reads per attempt, 3 attempts
    fw2 = Firmware()
    dev2 = FakeMpu(reset_reads=None)
    with pytest.raises(TwipError, match="DEVICE_RESET never cleared") as e:
        fw2.boot_imu(dev2)
    assert e.value.status == lib.TWIP_ERR_STATE
    assert dev2.reads == [(0x6B, 1)] * 30 and dev2.writes == [(0x6B, b"\x80")] * 3
    assert fw2.boot_info()["error"] == lib.TWIP_BOOT_ERR_RESET_TIMEOUT
    assert fw2.arm_reason() == "IMU_BOOT_FAILED"


@pytest.mark.parametrize("who", [0x70, 0x00, 0x72, 0xFF])
def test_wrong_who_am_i_is_refused_with_the_reason_and_nothing_is_configured(who):
    fw = Firmware()
    dev = FakeMpu(who_am_i=who)
    with pytest.raises(TwipError, match=f"wrong device .WHO_AM_I 0x{who:02X}, expected 0x68") as e:
        fw.boot_imu(dev)
    assert e.value.status == lib.TWIP_ERR_INVALID
    # no retry for a different chip, and no configuration written to it
    assert dev.writes == [(0x6B, b"\x80"), (0x6B, b"\x01")]
    info = fw.boot_info()
    assert info["state"] == lib.TWIP_BOOT_FAILED and info["error"] == lib.TWIP_BOOT_ERR_WRONG_ID
    assert info["who_am_i"] == who and info["attempts"] == 1 and info["cal_state"] == "idle"
    run(fw, dev, 300)
    assert fw.arm_reason() == "IMU_BOOT_FAILED" and fw.boot_info()["cal_state"] == "idle"
    with pytest.raises(TwipError):
        fw.arm()
    assert not fw.armed


def test_dead_bus_is_a_fault_not_a_crash():
    fw = Firmware()
    dev = FakeMpu(bus_dead=True)
    with pytest.raises(TwipError, match="no device") as e:
        fw.boot_imu(dev)
    assert e.value.status == lib.TWIP_ERR_NOT_FOUND
    info = fw.boot_info()
    assert info["error"] == lib.TWIP_BOOT_ERR_NO_DEVICE and info["attempts"] == 3
    assert info["n_nacks"] == 3 and info["failed_reg"] == 0x6B
    # the control loop keeps running on a dead bus: IMU faults, zero torque, never armed
    out = run(fw, dev, 50)
    assert out.flags & lib.TWIP_FLAG_IMU_FAULT and out.tau_left_nm == 0.0
    assert fw.arm_reason() == "IMU_BOOT_FAILED" and not fw.armed
    # a bus that answers writes but not reads fails the same way
    fw2 = Firmware()

    class WriteOnly(FakeMpu):
        def i2c_read(self, reg, n):
            return None
    with pytest.raises(TwipError, match="no device"):
        fw2.boot_imu(WriteOnly())
    # a short read is a failed read, not garbage
    fw3 = Firmware()

    class Short(FakeMpu):
        def i2c_read(self, reg, n):
            return super().i2c_read(reg, n)[:-1]
    with pytest.raises(TwipError, match="no device"):
        fw3.boot_imu(Short())


def test_transient_nacks_are_retried_within_the_bound():
    fw = Firmware()
    dev = FakeMpu(nack_first=2)            # attempt 1: reset NACK; attempt 2: reset NACK; attempt 3 ok
    fw.boot_imu(dev)
    info = fw.boot_info()
    assert info["state"] == lib.TWIP_BOOT_OK and info["attempts"] == 3 and info["n_nacks"] == 2
    fw2 = Firmware()
    with pytest.raises(TwipError, match="no device"):
        fw2.boot_imu(FakeMpu(nack_first=3))
    assert fw2.boot_info()["attempts"] == 3


def test_register_that_does_not_take_its_value_fails_verification():
    fw = Firmware()
    dev = FakeMpu(stuck_regs={0x1A})
    with pytest.raises(TwipError, match="read-back mismatch .register 0x1A, 3 attempt") as e:
        fw.boot_imu(dev)
    assert e.value.status == lib.TWIP_ERR_STATE
    assert fw.boot_info()["error"] == lib.TWIP_BOOT_ERR_VERIFY
    assert fw.arm_reason() == "IMU_BOOT_FAILED"


def test_device_model_bug_is_raised_not_hidden():
    class Broken(FakeMpu):
        def i2c_read(self, reg, n):
            raise ZeroDivisionError("model bug")
    with pytest.raises(ZeroDivisionError):
        Firmware().boot_imu(Broken())


def test_boot_refused_while_armed_and_null_board():
    fw = Firmware()
    dev = FakeMpu()
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS + 50)
    fw.arm()
    n = len(dev.writes)
    with pytest.raises(TwipError, match="refused while armed") as e:
        fw.boot_imu(dev)
    assert e.value.status == lib.TWIP_ERR_STATE and len(dev.writes) == n and fw.armed
    assert lib.twip_imu_boot(fw.raw, ffi.NULL) == lib.TWIP_ERR_STATE and fw.armed
    fw.disarm()
    assert lib.twip_imu_boot(ffi.NULL, ffi.NULL) == lib.TWIP_ERR_NULL
    assert lib.twip_imu_boot(fw.raw, ffi.NULL) == lib.TWIP_ERR_NULL
    assert fw.arm_reason() == "IMU_BOOT_FAILED"


# ---- calibration ------------------------------------------------------------------

@pytest.mark.parametrize("bias_dps, fs", [((1.234, -0.77, 0.41), 1), ((-5.5, 3.3, 12.0), 1),
                                          ((0.05, 0.0, -0.09), 0), ((15.0, -15.0, 7.7), 3)])
def test_calibration_finds_a_noise_free_bias(bias_dps, fs):
    fw = Firmware({"IMU_GYRO_FS": fs})
    dev = FakeMpu(gyro_bias_dps=bias_dps)
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS - 1)
    assert fw.boot_info()["cal_state"] == "running" and fw.arm_reason() == "NOT_CALIBRATED"
    run(fw, dev, 1)
    assert fw.boot_info()["cal_state"] == "done"
    est = cal_bias_dps(fw)
    lsb = GYRO_LSB_PER_DPS[fs]
    quantised = np.round(np.array(bias_dps) * lsb) / lsb      # what the device can express
    np.testing.assert_allclose(est, quantised, atol=1e-4)
    if fs <= 1:
        assert np.all(np.abs(est - np.array(bias_dps)) < 0.01)
    # the bias went to the attitude filter, which restarted from the accelerometer
    np.testing.assert_allclose(np.degrees(list(fw.raw.att.gyro_bias_radps)), est, atol=1e-5)
    # (without the restart theta would carry the complementary filter's b*tau
    # offset, ~ bias_y x 1.2 s; what is left is the restart's own transient of
    # the differenced gyro in the mount compensation, decaying)
    run(fw, dev, 200)
    assert abs(fw.state()["theta_rad"]) < 1e-6
    assert abs(fw.state()["theta_rate_radps"]) < 1e-6
    assert fw.arm_reason() == "NONE"
    fw.arm()
    assert fw.armed


@pytest.mark.parametrize("one_g", [1.04, 0.965, 1.002])
def test_calibration_gives_the_attitude_gate_the_units_own_one_g(one_g):
    """The calibration's window also averages |f|: a unit reading 1 g as 1.04 g
    (or 0.965 g) at rest would otherwise stay outside the firmware's 3 % gate
    (ATT_ACC_GATE) for good and its tilt would be the gyro's alone; after the
    calibration the gate compares with the unit's own 1 g and the accelerometer is
    used. Within 0.5 % of g (1.002 g) the gate keeps g."""
    fw = Firmware()
    dev = FakeMpu()
    fw.boot_imu(dev)
    acc = (0.0, 0.0, one_g * G0)
    run(fw, dev, CAL_TICKS, acc=acc)
    assert fw.boot_info()["cal_state"] == "done"
    want = one_g * G0 if abs(one_g - 1) > 0.005 else G0
    assert fw.raw.cal.accel_norm_mps2 == pytest.approx(one_g * G0, abs=2 * 9.80665 / 8192)
    assert fw.raw.att.accel_ref_mps2 == pytest.approx(want, abs=2 * 9.80665 / 8192)
    gated = fw.raw.att.n_gated
    run(fw, dev, 100, acc=acc)
    assert fw.raw.att.accel_used and fw.raw.att.n_gated == gated


def test_calibration_with_noise_is_within_the_noise_of_the_mean():
    sigma = 0.05                      # deg/s per sample, ~ the MPU-6050 at DLPF 44 Hz
    bias = np.array([2.0, -1.5, 0.7])
    errs = []
    for seed in range(8):
        fw = Firmware()
        dev = FakeMpu(gyro_bias_dps=bias, gyro_noise_dps=sigma, seed=seed)
        fw.boot_imu(dev)
        run(fw, dev, CAL_TICKS)
        assert fw.boot_info()["cal_state"] == "done" and fw.boot_info()["cal_restarts"] == 0
        errs.append(cal_bias_dps(fw) - bias)
    errs = np.array(errs)
    sd_mean = sigma / math.sqrt(CAL_TICKS)            # 0.005 deg/s
    lsb = 1.0 / GYRO_LSB_PER_DPS[1]
    # quantisation of a dithered signal adds ~lsb/sqrt(12) per sample, also averaged
    sd = math.hypot(sd_mean, lsb / math.sqrt(12.0 * CAL_TICKS))
    assert np.all(np.abs(errs) < 4.5 * sd), errs
    assert abs(errs.mean()) < 4.5 * sd / math.sqrt(errs.size)
    assert 0.4 * sd < errs.std() < 1.8 * sd


def test_motion_restarts_the_window_and_does_not_leak_into_the_bias():
    bias = (1.0, -2.0, 0.5)
    fw = Firmware()
    dev = FakeMpu(gyro_bias_dps=bias)
    fw.boot_imu(dev)
    run(fw, dev, 60)
    run(fw, dev, 5, gyro=(0.0, 0.4, 0.0))           # someone rocks the vehicle
    assert fw.boot_info()["cal_restarts"] == 1 and fw.boot_info()["cal_count"] < 6
    run(fw, dev, CAL_TICKS - 2)
    assert fw.boot_info()["cal_state"] == "running"  # a full still window is needed again
    run(fw, dev, 2)
    assert fw.boot_info()["cal_state"] == "done"
    assert np.all(np.abs(cal_bias_dps(fw) - np.array(bias)) < 0.01)
    # an accelerometer off g (lifted, pushed) restarts it too
    fw2 = Firmware()
    dev2 = FakeMpu(gyro_bias_dps=bias)
    fw2.boot_imu(dev2)
    run(fw2, dev2, 60)
    run(fw2, dev2, 3, acc=(7.0, 0.0, G0))   # |f| - g = 2.2 m/s^2 > CAL_ACC_TOL
    run(fw2, dev2, CAL_TICKS - 1)
    assert fw2.boot_info()["cal_state"] == "running" and fw2.boot_info()["cal_restarts"] == 1
    run(fw2, dev2, 1)
    assert fw2.boot_info()["cal_state"] == "done"
    # and an IMU read failure
    fw3 = Firmware()
    dev3 = FakeMpu()
    fw3.boot_imu(dev3)
    run(fw3, dev3, 50)
    run(fw3, dev3, 1, imu_ok=False)
    run(fw3, dev3, CAL_TICKS - 1)
    assert fw3.boot_info()["cal_state"] == "running"
    run(fw3, dev3, 1)
    assert fw3.boot_info()["cal_state"] == "done"


def test_absurd_bias_fails_the_calibration():
    fw = Firmware()
    dev = FakeMpu(gyro_bias_dps=(0.0, 25.0, 0.0))     # beyond CAL_MAX_BIAS (20 deg/s)
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS + 100)
    info = fw.boot_info()
    assert info["cal_state"] == "failed" and abs(cal_bias_dps(fw)[1] - 25.0) < 0.01
    assert fw.arm_reason() == "CAL_FAILED"
    with pytest.raises(TwipError):
        fw.arm()
    # the attitude filter did not take the implausible bias
    assert list(fw.raw.att.gyro_bias_radps) == [0.0, 0.0, 0.0]
    # just inside the bound is accepted (the bound is a parameter)
    fw2 = Firmware({"CAL_MAX_BIAS": 30.0 * DPS})
    dev2 = FakeMpu(gyro_bias_dps=(0.0, 25.0, 0.0))
    fw2.boot_imu(dev2)
    run(fw2, dev2, CAL_TICKS)
    assert fw2.boot_info()["cal_state"] == "done"


def test_cal_time_parameter_sets_the_window():
    fw = Firmware({"CAL_TIME_S": 1.5})
    dev = FakeMpu()
    fw.boot_imu(dev)
    run(fw, dev, 299)
    assert fw.arm_reason() == "NOT_CALIBRATED"
    run(fw, dev, 1)
    assert fw.arm_reason() == "NONE"


# ---- arming rules ------------------------------------------------------------------

def test_without_boot_imu_boot_req_decides():
    fw = Firmware({"IMU_BOOT_REQ": 0})
    dev = FakeMpu()
    dev.registers[0x6B] = 0x01  # a board that configured the part itself
    dev.registers[0x1B] = dev.registers[0x1C] = 0x08
    run(fw, dev, 300)
    assert fw.arm_reason() == "NONE"      # IMU_BOOT_REQ = 0: the board's own configuration is trusted
    fw2 = Firmware({"IMU_BOOT_REQ": 1})
    run(fw2, dev, 300)
    assert fw2.arm_reason() == "IMU_NOT_BOOTED"
    with pytest.raises(TwipError):
        fw2.arm()
    fw2.boot_imu(FakeMpu())
    assert fw2.arm_reason() == "NOT_CALIBRATED"


def test_register_parameter_after_boot_needs_a_new_boot():
    fw = Firmware()
    dev = FakeMpu(gyro_bias_dps=(0.3, 0.2, 0.1))
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS)
    assert fw.arm_reason() == "NONE"
    fw.set_param("IMU_GYRO_FS", 2)
    assert fw.arm_reason() == "IMU_NOT_BOOTED"
    fw.boot_imu(dev)
    assert dev.writes[-2] == (0x1B, b"\x10")
    run(fw, dev, CAL_TICKS)
    assert fw.arm_reason() == "NONE"
    assert np.all(np.abs(cal_bias_dps(fw) - [0.3, 0.2, 0.1]) < 0.5 / 32.8 + 1e-6)
    # a filter parameter keeps the calibrated bias; the mount restarts the calibration
    bias = list(fw.raw.att.gyro_bias_radps)
    fw.set_param("ATT_TAU_S", 0.8)
    assert list(fw.raw.att.gyro_bias_radps) == bias
    assert fw.arm_reason() == "ATTITUDE_NOT_READY"     # the filter restarts ...
    run(fw, dev, 1)
    assert fw.arm_reason() == "NONE"                   # ... and needs no new calibration
    fw.set_param("IMU_SIGN_X", -1)
    assert fw.arm_reason() == "NOT_CALIBRATED"


def test_two_instances_boot_and_calibrate_independently():
    a, b = Firmware(), Firmware()
    da, db = FakeMpu(gyro_bias_dps=(1.0, 0.0, 0.0)), FakeMpu(gyro_bias_dps=(0.0, -3.0, 0.0))
    a.boot_imu(da)
    b.boot_imu(db)
    for _ in range(CAL_TICKS):
        run(a, da, 1)
        run(b, db, 1)
    np.testing.assert_allclose(cal_bias_dps(a), [1.0, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(cal_bias_dps(b), [0.0, -3.0, 0.0], atol=0.01)
    assert len(da.writes) == len(db.writes) == 6


def test_refusals_are_visible_over_mavlink():
    def arm_ack(fw, dev):
        g = Gcs(fw)
        fw.link_tx(1 << 16)
        g.heartbeat()
        g.command(md.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        run(fw, dev, 1, gcs=g)
        a = acks(g.msgs, md.MAV_CMD_COMPONENT_ARM_DISARM)
        assert len(a) == 1
        return a[0]

    fw = Firmware()
    dev = FakeMpu()
    fw.boot_imu(dev)
    run(fw, dev, 20)
    a = arm_ack(fw, dev)
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_NOT_CALIBRATED == lib.TWIP_REASON_NOT_CALIBRATED
    assert not fw.armed
    run(fw, dev, CAL_TICKS)
    a = arm_ack(fw, dev)
    assert a.result == md.MAV_RESULT_ACCEPTED and fw.armed

    fw = Firmware()
    dev = FakeMpu(who_am_i=0x70)
    with pytest.raises(TwipError):
        fw.boot_imu(dev)
    run(fw, dev, 50)
    a = arm_ack(fw, dev)
    assert a.result == md.MAV_RESULT_DENIED
    assert a.result_param2 == md.TWIP_CMD_REASON_IMU_BOOT_FAILED and not fw.armed

    fw = Firmware()
    dev = FakeMpu(gyro_bias_dps=(30.0, 0.0, 0.0))
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS + 10)
    a = arm_ack(fw, dev)
    assert a.result == md.MAV_RESULT_DENIED and a.result_param2 == md.TWIP_CMD_REASON_CAL_FAILED

    fw = Firmware({"IMU_BOOT_REQ": 1})
    dev = FakeMpu()
    run(fw, dev, 50)
    a = arm_ack(fw, dev)
    assert a.result == md.MAV_RESULT_TEMPORARILY_REJECTED
    assert a.result_param2 == md.TWIP_CMD_REASON_IMU_NOT_BOOTED


# ---- against the simulator: its MPU-6050 register model and the world's IMU -------

def _run_model(fw, dev, ticks, k0=0, omega=(0.0, 0.0, 0.0)):
    """The firmware at 200 Hz reading the 14-byte burst from the register
    model each tick; the part samples a still vehicle (rate ``omega``)."""
    inp = fw.inputs
    for k in range(k0, k0 + ticks):
        dev.set_burst(burst(gyro_radps=omega))
        b = dev.i2c_read(0x3B, 14)
        inp.tick = k
        inp.imu_ok = 0 if b is None else 1
        if b is not None:
            fw.set_imu_burst(b)
        fw.step()
    return k0 + ticks


def test_boot_and_calibrate_against_the_mpu6050_register_model():
    # an exact part: configured as written, zero bias found
    fw = Firmware()
    dev = Mpu6050Device()
    fw.boot_imu(dev)
    assert dev.registers[0x6B] == 0x01 and bytes(dev.registers[0x19:0x1D]) == b"\x04\x01\x08\x08"
    _run_model(fw, dev, CAL_TICKS)
    assert fw.boot_info()["cal_state"] == "done" and np.all(np.abs(cal_bias_dps(fw)) < 1e-6)
    assert fw.arm_reason() == "NONE"


def test_calibration_finds_the_realistic_worlds_gyro_offset():
    """The rig's start-up (the firmware boots on the register model, the world
    takes its configuration), then the world's realistic MPU-6050 (noise,
    per-unit ZRO / offset / scale, DLPF delay) while held, several seeds: the
    calibrated bias is the unit's ZRO within the noise of a 0.5 s mean
    (0.005 deg/s/rtHz / sqrt(0.5 s) = 0.007 deg/s) and half an LSB (0.0076 deg/s)."""
    for seed in range(5):
        fw = Firmware()
        board = rig.boot_imu(fw, rig.board_config(fw.get_param))
        world = World("realistic", [seed], resolve("realistic", 1), [board], np.zeros((9, 1)))
        for k in range(CAL_TICKS):
            world.sense(k, math.nan, fw.inputs)
            fw.step()
        info = fw.boot_info()
        assert info["cal_state"] == "done" and info["cal_restarts"] == 0, info
        true = np.degrees(world.view["offset"][0][3:6])
        assert np.all(np.abs(true) > 0.01), true          # a unit's ZRO, drawn from its seed
        assert np.all(np.abs(cal_bias_dps(fw) - true) < 4 * 0.007 + 0.0076), (seed, true)
        assert fw.arm_reason() == "NONE"


def test_model_faults_at_start_up():
    fw = Firmware()
    dev = Mpu6050Device(who_am_i=0x70)
    with pytest.raises(TwipError, match="WHO_AM_I 0x70"):
        fw.boot_imu(dev)
    assert fw.arm_reason() == "IMU_BOOT_FAILED"
    fw = Firmware()
    dev = Mpu6050Device()
    dev.set_fault(bus_dead=True)
    with pytest.raises(TwipError, match="no device"):
        fw.boot_imu(dev)
    _run_model(fw, dev, 20)                  # keeps stepping on the dead bus
    assert fw.arm_reason() == "IMU_BOOT_FAILED" and not fw.armed
    # a part rotating during the calibration (vehicle not held) keeps it running
    fw = Firmware()
    dev = Mpu6050Device()
    fw.boot_imu(dev)
    k = _run_model(fw, dev, 50)
    k = _run_model(fw, dev, 20, k, omega=(0.0, 1.0, 0.0))
    k = _run_model(fw, dev, CAL_TICKS - 10, k)
    assert fw.boot_info()["cal_restarts"] >= 1 and fw.arm_reason() == "NOT_CALIBRATED"
    _run_model(fw, dev, 20, k)
    assert fw.boot_info()["cal_state"] == "done"


# ---- C-level validation ------------------------------------------------------------

def test_boot_run_and_calibration_validate_their_inputs():
    info = ffi.new("twip_mpu_boot_info_t *")
    cfg = module_cfg("mpu_boot")
    board = ffi.new("twip_board_t *")          # no I2C functions
    assert lib.twip_mpu_boot_run(board, cfg, info) == lib.TWIP_ERR_NULL
    assert info.state == lib.TWIP_BOOT_FAILED and info.error == lib.TWIP_BOOT_ERR_CONFIG
    assert lib.twip_mpu_boot_run(ffi.NULL, cfg, info) == lib.TWIP_ERR_NULL
    assert lib.twip_mpu_boot_run(board, cfg, ffi.NULL) == lib.TWIP_ERR_NULL
    for field, bad in (("dlpf_cfg", 7), ("gyro_fs_sel", 4), ("accel_fs_sel", 4), ("attempts", 0),
                       ("attempts", 11), ("reset_polls", 0), ("reset_polls", 101)):
        c = module_cfg("mpu_boot", **{field: bad})
        assert lib.twip_mpu_boot_cfg_check(c) == lib.TWIP_ERR_RANGE, field
    assert lib.twip_mpu_boot_cfg_check(cfg) == lib.TWIP_OK

    cal = ffi.new("twip_gyrocal_t *")
    assert lib.twip_gyrocal_init(cal, ffi.new("twip_gyrocal_cfg_t *", lib.twip_gyrocal_cfg_default)) == 0
    cal.restarts = 77                          # a marker: a refused init leaves ctx untouched
    for field, bad, st in (("n_samples", 0, lib.TWIP_ERR_RANGE), ("max_spread_radps", 0.0, lib.TWIP_ERR_RANGE),
                           ("max_bias_radps", -1.0, lib.TWIP_ERR_RANGE),
                           ("max_accel_dev_mps2", float("nan"), lib.TWIP_ERR_NAN),
                           ("g_mps2", float("inf"), lib.TWIP_ERR_NAN)):
        c = module_cfg("gyrocal", **{field: bad})
        assert lib.twip_gyrocal_init(cal, c) == st, field
        assert cal.restarts == 77
    # a non-finite sample restarts the window and says so
    lib.twip_gyrocal_start(cal)
    s = ffi.new("twip_imu_sample_t *")
    s.accel_mps2 = [0.0, 0.0, 9.81]
    assert lib.twip_gyrocal_update(cal, s) == lib.TWIP_OK and cal.count == 1
    s.gyro_radps = [float("nan"), 0.0, 0.0]
    assert lib.twip_gyrocal_update(cal, s) == lib.TWIP_ERR_NAN and cal.count == 0 and cal.restarts == 1


@pytest.mark.parametrize("name, bad", [("IMU_DLPF", 7), ("IMU_SMPLRT_DIV", 256), ("IMU_BOOT_REQ", 2),
                                       ("CAL_TIME_S", 0.0), ("CAL_TIME_S", float("nan")),
                                       ("CAL_MAX_BIAS", 2.0), ("CAL_GYRO_SPREAD", 0.0)])
def test_bad_boot_and_cal_parameters_are_refused_and_change_nothing(name, bad):
    fw = Firmware()
    dev = FakeMpu()
    fw.boot_imu(dev)
    run(fw, dev, 30)
    before = (fw.params(), fw.boot_info())
    with pytest.raises(TwipError):
        fw.set_param(name, bad)
    assert (fw.params(), fw.boot_info()) == before


# ---- the level calibration (ATT_TRIM_CAL -> ATT_TRIM_Y) ---------------------------

def _pitched(theta, alpha):
    """The specific force a still vehicle at tilt theta gives a sensor pitched by
    alpha about body y (a mount's misalignment; an x zero-g offset b reads alike,
    alpha ~ -b/g)."""
    return (-G0 * math.sin(theta + alpha), 0.0, G0 * math.cos(theta + alpha))


@pytest.mark.parametrize("stand", [0.0, 0.2])
def test_level_calibration_measures_the_trim_and_the_tilt_reads_true(stand):
    """With ATT_TRIM_CAL = 1 the gyro calibration's still window also measures the
    level trim against the stand's tilt ATT_CAL_TILT (the ArduPilot accelerometer
    level calibration's AHRS_TRIM_Y): a sensor pitched by 1.5 deg then reads the
    level body as level. Without it (the default) the tilt reads 1.5 deg."""
    alpha = math.radians(1.5)
    lsb = G0 / 8192                          # one accelerometer count (+-4 g)
    for cal in (0, 1):
        fw = Firmware({"ATT_TRIM_CAL": cal, "ATT_CAL_TILT": stand})
        dev = FakeMpu()
        fw.boot_imu(dev)
        run(fw, dev, CAL_TICKS, acc=_pitched(stand, alpha))
        assert fw.boot_info()["cal_state"] == "done"
        trim = fw.get_param("ATT_TRIM_Y")
        if cal:
            assert trim == pytest.approx(alpha, abs=2 * lsb / G0)
            assert fw.raw.att.cfg.trim_y_rad == trim
        else:
            assert trim == 0.0
        run(fw, dev, 2000, acc=_pitched(0.0, alpha))          # then level, 10 s
        th = fw.raw.att.theta_rad
        assert th == pytest.approx(alpha - trim, abs=2 * lsb / G0)
    assert abs(th) < math.radians(0.02)


def test_level_calibration_refuses_a_vehicle_that_is_not_on_its_stand():
    """A reading 30 deg off the stand's tilt is no trim (|ATT_TRIM_Y| <= 10 deg):
    the calibration fails (arming refused: calibration failed) and the trim stays."""
    fw = Firmware({"ATT_TRIM_CAL": 1, "ATT_TRIM_Y": 0.01})
    dev = FakeMpu()
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS, acc=_pitched(0.0, math.radians(30)))
    assert fw.boot_info()["cal_state"] == "failed"
    assert fw.get_param("ATT_TRIM_Y") == pytest.approx(0.01)


def test_level_calibration_over_mavlink_is_one_shot():
    """MAV_CMD_PREFLIGHT_CALIBRATION with param5 = 2 (ArduPilot's "level"): ACCEPTED
    disarmed after a boot; the restarted calibration measures ATT_TRIM_Y and
    ATT_TRIM_CAL is 0 again after it. Before a boot it is TEMPORARILY_REJECTED
    (IMU_NOT_BOOTED); another calibration (param1 = 1, the gyro) is UNSUPPORTED."""
    alpha = math.radians(-2.0)
    fw = Firmware()
    dev = FakeMpu()
    g = Gcs(fw)
    g.heartbeat()
    g.command(md.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 2)
    run(fw, dev, 1, gcs=g)
    a = acks(g.msgs, md.MAV_CMD_PREFLIGHT_CALIBRATION)
    assert [x.result for x in a] == [md.MAV_RESULT_TEMPORARILY_REJECTED]
    assert a[0].result_param2 == lib.TWIP_REASON_IMU_NOT_BOOTED
    fw.boot_imu(dev)
    run(fw, dev, CAL_TICKS, acc=_pitched(0.0, alpha), gcs=g)      # the boot's own calibration
    assert fw.boot_info()["cal_state"] == "done" and fw.get_param("ATT_TRIM_Y") == 0.0
    g.command(md.MAV_CMD_PREFLIGHT_CALIBRATION, 1)
    g.command(md.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 2)
    run(fw, dev, 2, acc=_pitched(0.0, alpha), gcs=g)
    a = acks(g.msgs, md.MAV_CMD_PREFLIGHT_CALIBRATION)
    assert [x.result for x in a[1:]] == [md.MAV_RESULT_UNSUPPORTED, md.MAV_RESULT_ACCEPTED]
    assert fw.get_param("ATT_TRIM_CAL") == 1.0 and fw.boot_info()["cal_state"] == "running"
    run(fw, dev, CAL_TICKS, acc=_pitched(0.0, alpha), gcs=g)
    assert fw.boot_info()["cal_state"] == "done"
    assert fw.get_param("ATT_TRIM_Y") == pytest.approx(alpha, abs=2 / 8192)
    assert fw.get_param("ATT_TRIM_CAL") == 0.0
    assert abs(fw.raw.att.theta_rad) < 2 / 8192
