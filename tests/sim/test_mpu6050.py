"""The MPU-6050 register model (hil_sim/mpu6050.py): the I2C device the
firmware boots on. The IMU's signal is the world's (tests/sim/test_world.py).

Expected numbers are typed in from the register map RM-MPU-6000A or computed
by hand here, not taken from the module's tables.
"""
import random
import struct

import pytest

from hil_sim.mpu6050 import Mpu6050Device, wake_and_configure
from hil_sim.sensors import encode_mpu6050

G0 = 9.80665
REST = encode_mpu6050((0.0, 0.0, G0), (0.0, 0.0, 0.0))


def booted(**cfg):
    dev = Mpu6050Device()
    assert wake_and_configure(dev, **cfg)
    return dev


def test_power_on_reset_values():
    dev = Mpu6050Device()
    regs = dev.registers
    assert isinstance(regs, bytearray) and len(regs) == 128
    for a in range(128):
        want = {0x6B: 0x40, 0x75: 0x68}.get(a, 0)
        assert regs[a] == want, hex(a)
    assert dev.i2c_read(0x75, 1) == b"\x68"
    assert dev.i2c_read(0x6B, 1) == b"\x40"
    # nothing samples a signal: the data registers read 0
    assert dev.i2c_read(0x3B, 14) == bytes(14) == dev.burst()
    assert not dev.running


def test_a_sample_lands_only_while_the_sample_clock_runs():
    dev = Mpu6050Device()
    assert dev.set_burst(REST) is False              # asleep after power-on
    assert dev.burst() == bytes(14)
    for clk in (4, 5, 6, 7):                        # no clock this board has
        dev.i2c_write(0x6B, bytes([clk]))
        assert not dev.running and dev.set_burst(REST) is False, clk
        assert dev.burst() == bytes(14), clk
    for clk in (0, 1, 2, 3):
        dev = Mpu6050Device()
        dev.i2c_write(0x6B, bytes([clk]))
        assert dev.running and dev.set_burst(REST) is True, clk
        assert dev.i2c_read(0x3B, 14) == REST, clk
    # back to sleep: the data stay as they were
    assert dev.i2c_write(0x6B, b"\x40")
    assert dev.set_burst(bytes(range(14))) is False and dev.burst() == REST
    with pytest.raises(ValueError):
        dev.set_burst(bytes(13))
    with pytest.raises(ValueError):
        dev.set_burst(5)


def test_device_reset_restores_reset_values_and_self_clears():
    dev = booted(smplrt_div=4, dlpf_cfg=5, gyro_fs_sel=2, accel_fs_sel=3)
    dev.i2c_write(0x38, b"\x01")
    assert dev.set_burst(REST)
    assert dev.i2c_read(0x19, 4) == bytes([4, 5, 0x10, 0x18])
    assert dev.dlpf_cfg == 5 and dev.gyro_fs_sel == 2 and dev.accel_fs_sel == 3
    assert dev.i2c_read(0x3B, 14) != bytes(14)
    assert dev.i2c_write(0x6B, b"\x80\x00")          # the rest of the write is dropped
    assert dev.i2c_read(0x6B, 1) == b"\x40"          # bit 7 cleared, asleep again
    assert dev.registers == bytearray([0x40 if a == 0x6B else 0x68 if a == 0x75 else 0
                                       for a in range(128)])
    assert dev.dlpf_cfg == 0 and dev.sample_rate_hz == 8000.0
    dev.i2c_write(0x6B, b"\x01")
    dev.set_burst(REST)
    dev.reset()                                      # a power cycle
    assert dev.registers[0x6B] == 0x40 and dev.burst() == bytes(14)


def test_who_am_i_default_configurable_and_read_only():
    assert Mpu6050Device().i2c_read(0x75, 1) == b"\x68"
    dev = Mpu6050Device(who_am_i=0x70)
    assert dev.i2c_read(0x75, 1) == b"\x70"
    assert dev.i2c_write(0x75, b"\x68")              # ACKed, ignored
    assert dev.i2c_read(0x75, 1) == b"\x70"
    dev.i2c_write(0x6B, b"\x80")                     # survives a reset
    assert dev.i2c_read(0x75, 1) == b"\x70"
    for bad in (256, -1, True, "0x68"):
        with pytest.raises(ValueError):
            Mpu6050Device(who_am_i=bad)


def test_writes_auto_increment_and_read_only_registers_ignore_writes():
    dev = Mpu6050Device()
    assert dev.i2c_write(0x19, bytes([7, 2, 0x18, 0x10]))
    assert bytes(dev.registers[0x19:0x1D]) == bytes([7, 2, 0x18, 0x10])
    assert dev.gyro_fs_sel == 3 and dev.accel_fs_sel == 2 and dev.dlpf_cfg == 2
    assert dev.sample_rate_hz == 1000.0 / 8
    snapshot = bytes(dev.registers)
    for reg in (0x3A, 0x3B, 0x41, 0x48, 0x72, 0x73, 0x75, 0x00, 0x7F):
        assert dev.i2c_write(reg, b"\x55\xaa")
    # 0x3B.., 0x41.., 0x72.. are read-only; 0x48 -> 0x49 (ext sens data, read-only);
    # 0x75 -> 0x76 unmapped; 0x00/0x01 unmapped; 0x7F -> wraps to 0x00
    assert bytes(dev.registers) == snapshot
    # (0x73 -> 0x74 FIFO_R_W feeds the FIFO, not modelled: dropped)
    assert dev.i2c_write(0x37, b"\x10\x01")           # INT_PIN_CFG, INT_ENABLE
    assert dev.registers[0x37] == 0x10 and dev.registers[0x38] == 0x01
    # a write running from a read-only register into a writable one: only the
    # writable byte lands (0x18 unmapped, then 0x19 SMPLRT_DIV)
    assert dev.i2c_write(0x18, b"\x33\x04")
    assert dev.registers[0x18] == 0 and dev.registers[0x19] == 0x04
    # a write wrapping past 0x7F lands at 0x00.. (unmapped: ignored) and goes on
    assert dev.i2c_write(0x7F, bytes(0x1A) + b"\x06")     # ... 0x19 SMPLRT_DIV = 6
    assert dev.registers[0x19] == 6


def test_burst_read_auto_increments_and_equals_register_contents():
    dev = booted()
    rng = random.Random(3)
    raw = bytes(rng.randrange(256) for _ in range(14))
    assert dev.set_burst(raw)
    regs = bytes(dev.registers)
    assert dev.i2c_read(0x3B, 14) == regs[0x3B:0x49] == dev.burst() == raw
    for reg, n in ((0x00, 128), (0x19, 4), (0x41, 2), (0x6B, 11), (0x75, 1)):
        assert dev.i2c_read(reg, n) == regs[reg:reg + n]
    assert dev.i2c_read(0x7E, 4) == regs[0x7E:] + regs[:2]       # wraps at 0x7F
    assert dev.i2c_read(0x3B, 0) == b""
    # the individual registers add up to the burst
    assert b"".join(dev.i2c_read(a, 1) for a in range(0x3B, 0x49)) == regs[0x3B:0x49]
    assert struct.unpack(">7h", dev.i2c_read(0x3B, 14)) == struct.unpack(">7h", raw)
    assert dev.i2c_read(0x80, 1) is None and dev.i2c_write(0x80, b"\x00") is False


def test_sample_rate_from_dlpf_cfg_and_smplrt_div():
    # RM p.12: gyro output 8 kHz with DLPF_CFG 0 or 7, else 1 kHz; / (1 + SMPLRT_DIV)
    for cfg, div, want in ((0, 0, 8000.0), (0, 1, 4000.0), (7, 7, 1000.0), (1, 0, 1000.0),
                           (3, 4, 200.0), (6, 9, 100.0), (2, 255, 1000.0 / 256)):
        dev = booted(dlpf_cfg=cfg, smplrt_div=div)
        assert dev.sample_rate_hz == want, (cfg, div)
        assert dev.gyro_output_rate_hz == (8000.0 if cfg in (0, 7) else 1000.0)


def test_data_ready_needs_int_enable_and_rd_clear():
    dev = booted()
    dev.set_burst(REST)
    assert dev.i2c_read(0x3A, 1) == b"\x00"       # interrupt not enabled
    dev.i2c_write(0x38, b"\x01")
    dev.set_burst(REST)
    assert dev.i2c_read(0x3B, 14) and dev.registers[0x3A] == 1   # not cleared by data reads
    assert dev.i2c_read(0x3A, 1) == b"\x01" and dev.i2c_read(0x3A, 1) == b"\x00"
    dev.set_burst(REST)
    assert dev.i2c_read(0x38, 4)[2] == 1          # a read covering INT_STATUS clears it
    assert dev.registers[0x3A] == 0
    dev.set_burst(REST)
    assert dev.i2c_read(0x7F, 0x3C)[0x3B] == 1    # ... also one wrapping past 0x7F
    assert dev.registers[0x3A] == 0
    dev.i2c_write(0x37, b"\x10")                  # INT_RD_CLEAR: any read clears
    dev.set_burst(REST)
    dev.i2c_read(0x3B, 14)
    assert dev.registers[0x3A] == 0
    dev.i2c_write(0x6B, b"\x40")                  # asleep: no sample, no DATA_RDY
    dev.set_burst(REST)
    assert dev.registers[0x3A] == 0


def test_signal_path_and_sig_cond_reset():
    dev = booted()
    dev.set_burst(REST)
    assert dev.i2c_write(0x6A, b"\x01")
    assert dev.registers[0x6A] == 0 and dev.burst() == bytes(14)
    assert dev.i2c_write(0x6A, b"\x41")           # the other bits are stored
    assert dev.registers[0x6A] == 0x40
    dev.set_burst(REST)
    dev.i2c_write(0x68, b"\x07")
    assert dev.registers[0x68] == 0 and dev.burst() == REST


def test_bus_dead_fault():
    dev = booted()
    dev.set_burst(REST)
    dev.set_fault(bus_dead=True)
    assert dev.i2c_read(0x3B, 14) is None and dev.i2c_read(0x75, 1) is None
    assert dev.i2c_write(0x6B, b"\x80") is False
    dev.set_fault()
    assert dev.i2c_read(0x6B, 1) == b"\x01"     # the reset write never arrived
    assert dev.i2c_read(0x3B, 14) == REST
    with pytest.raises(ValueError):
        dev.set_fault(bus_dead=1)


def test_wake_and_configure_writes_and_validates():
    dev = Mpu6050Device()
    assert wake_and_configure(dev, smplrt_div=4, dlpf_cfg=1, gyro_fs_sel=1, accel_fs_sel=2,
                              clksel=3)
    assert dev.registers[0x6B] == 3 and bytes(dev.registers[0x19:0x1D]) == b"\x04\x01\x08\x10"
    dev.set_fault(bus_dead=True)
    assert wake_and_configure(dev) is False
    for bad in (dict(smplrt_div=256), dict(dlpf_cfg=8), dict(gyro_fs_sel=-1),
                dict(accel_fs_sel=True), dict(clksel=1.0)):
        with pytest.raises(ValueError):
            wake_and_configure(Mpu6050Device(), **bad)


def test_input_validation():
    dev = booted()
    dev.set_burst(REST)
    snap = bytes(dev.registers)
    with pytest.raises(ValueError):
        dev.i2c_read(-1, 1)
    with pytest.raises(ValueError):
        dev.i2c_read(0x3B, 300)
    with pytest.raises(ValueError):
        dev.i2c_read(0x3B, True)
    for bad in ([300], 5, "x"):
        with pytest.raises(ValueError):
            dev.i2c_write(0x6B, bad)
    with pytest.raises(ValueError):
        dev.i2c_write(256, b"\x00")
    assert bytes(dev.registers) == snap
