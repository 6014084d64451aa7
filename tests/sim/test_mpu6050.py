"""The register-level MPU-6050 device model (hil_sim/mpu6050.py).

Expected numbers are typed in from the datasheet PS-MPU-6000A / the register map
RM-MPU-6000A or computed by hand here, not taken from the module's tables.
"""
import math
import random
import struct

import numpy as np
import pytest

from hil_sim.mpu6050 import Mpu6050Device, OVERRIDES, wake_and_configure
from hil_sim.sensors import decode_mpu6050, encode_mpu6050

G0 = 9.80665
DEG = math.pi / 180.0
# no noise, no per-unit error, DLPF on: to look at the filter alone
CLEAN = dict(gyro_noise_dps_rthz=0.0, accel_noise_ug_rthz=0.0, gyro_bias_dps=(0, 0, 0),
             accel_offset_mg=(0, 0, 0), gyro_scale_error=(0, 0, 0), accel_scale_error=(0, 0, 0),
             gyro_cross_axis=[[0] * 3] * 3, accel_cross_axis=[[0] * 3] * 3)
# datasheet DLPF table: cfg -> (accel delay ms, gyro delay ms)
DELAY_MS = {0: (0.0, 0.98), 1: (2.0, 1.9), 2: (3.0, 2.8), 3: (4.9, 4.8), 4: (8.5, 8.3),
            5: (13.8, 13.4), 6: (19.0, 18.6)}
BW_HZ = {0: (260, 256), 1: (184, 188), 2: (94, 98), 3: (44, 42), 4: (21, 20), 5: (10, 10),
         6: (5, 5)}
REST_F = (0.0, 0.0, G0)
ZERO = (0.0, 0.0, 0.0)


def raw7(dev):
    return struct.unpack(">7h", dev.i2c_read(0x3B, 14))


def booted(**kw):
    cfg = dict(smplrt_div=kw.pop("smplrt_div", 0), dlpf_cfg=kw.pop("dlpf_cfg", 3),
               gyro_fs_sel=kw.pop("gyro_fs_sel", 1), accel_fs_sel=kw.pop("accel_fs_sel", 1))
    dev = Mpu6050Device(**kw)
    assert wake_and_configure(dev, **cfg)
    return dev


# ----------------------------------------------------------------- register file
def test_power_on_reset_values():
    dev = Mpu6050Device(seed=5)
    regs = dev.registers
    assert isinstance(regs, bytearray) and len(regs) == 128
    for a in range(128):
        want = {0x6B: 0x40, 0x75: 0x68}.get(a, 0)
        assert regs[a] == want, hex(a)
    assert dev.i2c_read(0x75, 1) == b"\x68"
    assert dev.i2c_read(0x6B, 1) == b"\x40"


def test_asleep_data_stays_zero_until_woken():
    dev = Mpu6050Device(seed=1)
    for k in range(50):
        dev.update(k * 1e-3, (1.0, 2.0, 9.0), (0.1, 0.2, 0.3))
    assert dev.i2c_read(0x3B, 14) == bytes(14)
    assert dev.i2c_write(0x6B, b"\x00")              # wake (internal oscillator)
    dev.update(50e-3, (1.0, 2.0, 9.0), (0.1, 0.2, 0.3))
    ax, ay, az, t, gx, gy, gz = raw7(dev)
    # FS 0 after reset: 16384 LSB/g, 131 LSB/(deg/s); within per-unit errors
    assert abs(az - 9.0 / G0 * 16384) < 0.1 * 16384
    assert abs(gz - 0.3 / DEG * 131) < 0.05 * 0.3 / DEG * 131 + 20 * 131 * 0.5
    assert t == round((25.0 - 36.53) * 340)
    # back to sleep: the data freeze
    before = dev.i2c_read(0x3B, 14)
    assert dev.i2c_write(0x6B, b"\x40")
    for k in range(51, 80):
        dev.update(k * 1e-3, (-5.0, 0.0, 3.0), ZERO)
    assert dev.i2c_read(0x3B, 14) == before


def test_clock_stop_and_external_clock_stop_sampling():
    for clk in (4, 5, 6, 7):
        dev = Mpu6050Device(seed=1, ideal=True)
        dev.i2c_write(0x6B, bytes([clk]))
        for k in range(10):
            dev.update(k * 1e-3, REST_F, ZERO)
        assert dev.i2c_read(0x3B, 14) == bytes(14), clk
    for clk in (0, 1, 2, 3):
        dev = Mpu6050Device(seed=1, ideal=True)
        dev.i2c_write(0x6B, bytes([clk]))
        dev.update(0.0, REST_F, ZERO)
        assert raw7(dev)[2] == 16384, clk


def test_device_reset_restores_reset_values_and_self_clears():
    dev = booted(seed=2, smplrt_div=4, dlpf_cfg=5, gyro_fs_sel=2, accel_fs_sel=3)
    dev.i2c_write(0x38, b"\x01")
    for k in range(20):
        dev.update(k * 1e-3, REST_F, ZERO)
    assert dev.i2c_read(0x19, 4) == bytes([4, 5, 0x10, 0x18])
    assert dev.i2c_read(0x3B, 14) != bytes(14)
    assert dev.i2c_write(0x6B, b"\x80")
    assert dev.i2c_read(0x6B, 1) == b"\x40"          # bit 7 cleared, asleep again
    assert dev.registers == bytearray([0x40 if a == 0x6B else 0x68 if a == 0x75 else 0
                                       for a in range(128)])
    assert dev.dlpf_cfg == 0 and dev.sample_rate_hz == 8000.0


def test_who_am_i_default_configurable_and_read_only():
    assert Mpu6050Device().i2c_read(0x75, 1) == b"\x68"
    dev = Mpu6050Device(who_am_i=0x70)
    assert dev.i2c_read(0x75, 1) == b"\x70"
    assert dev.i2c_write(0x75, b"\x68")              # ACKed, ignored
    assert dev.i2c_read(0x75, 1) == b"\x70"
    dev.i2c_write(0x6B, b"\x80")                     # survives a reset
    assert dev.i2c_read(0x75, 1) == b"\x70"
    with pytest.raises(ValueError):
        Mpu6050Device(who_am_i=256)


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
    # writable byte lands (0x3A INT_STATUS read-only, then... 0x19 after 0x18)
    assert dev.i2c_write(0x18, b"\x33\x04")
    assert dev.registers[0x18] == 0 and dev.registers[0x19] == 0x04


def test_burst_read_auto_increments_and_equals_register_contents():
    dev = booted(seed=3)
    rng = random.Random(3)
    for k in range(30):
        dev.update(k * 1e-3, tuple(rng.uniform(-20, 20) for _ in range(3)),
                   tuple(rng.uniform(-3, 3) for _ in range(3)))
    regs = bytes(dev.registers)
    assert dev.i2c_read(0x3B, 14) == regs[0x3B:0x49] == dev.burst()
    for reg, n in ((0x00, 128), (0x19, 4), (0x41, 2), (0x6B, 11), (0x75, 1)):
        assert dev.i2c_read(reg, n) == regs[reg:reg + n]
    assert dev.i2c_read(0x7E, 4) == regs[0x7E:] + regs[:2]       # wraps at 0x7F
    assert dev.i2c_read(0x3B, 0) == b""
    # the individual registers add up to the burst
    assert b"".join(dev.i2c_read(a, 1) for a in range(0x3B, 0x49)) == regs[0x3B:0x49]
    assert dev.i2c_read(0x80, 1) is None and dev.i2c_write(0x80, b"\x00") is False


def test_full_scale_ranges_change_the_scale():
    f = (1.0, -4.0, G0)                 # 1 g on z
    w = (0.5, -1.0, 2.0)                # rad/s
    for afs, lsb_g in enumerate((16384, 8192, 4096, 2048)):
        for gfs, lsb_dps in enumerate((131.0, 65.5, 32.8, 16.4)):
            dev = booted(ideal=True, accel_fs_sel=afs, gyro_fs_sel=gfs)
            dev.update(0.0, f, w)
            ax, ay, az, _, gx, gy, gz = raw7(dev)
            assert az == lsb_g
            assert ax == round(1.0 / G0 * lsb_g) and ay == round(-4.0 / G0 * lsb_g)
            assert gy == round(-1.0 * 57.29577951308232 * lsb_dps)
            assert gz == round(2.0 * 57.29577951308232 * lsb_dps)
            assert gx == round(0.5 * 57.29577951308232 * lsb_dps)
    # hand values: 1 rad/s at +-500 deg/s = 57.2958 * 65.5 = 3752.87 -> 3753
    dev = booted(ideal=True)
    dev.update(0.0, REST_F, (1.0, 0.0, 0.0))
    assert raw7(dev)[4] == 3753


def test_saturation_at_the_configured_range():
    for ideal in (True, False):
        dev = booted(seed=4, ideal=ideal, accel_fs_sel=0, gyro_fs_sel=0)
        dev.update(0.0, (3 * G0, -3 * G0, 2.5 * G0), (300 * DEG, -300 * DEG, 0.0))
        ax, ay, az, _, gx, gy, gz = raw7(dev)
        assert (ax, ay, az, gx, gy) == (32767, -32768, 32767, 32767, -32768)
        # a wider range takes it
        dev.i2c_write(0x1B, b"\x08")
        dev.i2c_write(0x1C, b"\x08")
        for k in range(1, 60):
            dev.update(k * 1e-3, (3 * G0, -3 * G0, 2.5 * G0), (300 * DEG, -300 * DEG, 0.0))
        ax, ay, az, _, gx, gy, gz = raw7(dev)
        assert abs(ax - 3 * 8192) < 0.06 * 3 * 8192 and abs(gx - 300 * 65.5) < 0.06 * 300 * 65.5
        assert -32768 < ay < 0 and -32768 < gy < 0


def test_ideal_mode_matches_encode_mpu6050_exactly():
    rng = random.Random(11)
    for afs, gfs in ((0, 0), (1, 1), (2, 3), (3, 2)):
        for temp in (25.0, 31.0):
            dev = booted(seed=rng.randrange(100), ideal=True, accel_fs_sel=afs,
                         gyro_fs_sel=gfs, temp_c=temp)
            for k in range(300):
                f = tuple(rng.uniform(-30, 30) for _ in range(3))
                w = tuple(rng.uniform(-6, 6) for _ in range(3))
                dev.update(k * 1e-3, f, w)
                assert dev.i2c_read(0x3B, 14) == encode_mpu6050(f, w, temp, afs, gfs)
    assert Mpu6050Device(ideal=True).unit.gyro_bias_radps == (0.0, 0.0, 0.0)


def test_temperature_register():
    for temp, raw in ((25.0, -3920), (36.53, 0), (85.0, 16480), (-40.0, -26020)):
        dev = booted(ideal=True, temp_c=temp)
        dev.update(0.0, REST_F, ZERO)
        assert raw7(dev)[3] == raw
        assert abs(decode_mpu6050(dev.burst(), 1, 1).temp_c - temp) < 0.01
    with pytest.raises(ValueError):
        Mpu6050Device(temp_c=120.0)


# ----------------------------------------------------------------- signal model
@pytest.mark.slow
@pytest.mark.parametrize("cfg", [0, 2, 3, 4])
def test_noise_sigma_after_the_dlpf_matches_the_density(cfg):
    """sigma = ND sqrt(pi/2 BW): gyro 0.005 deg/s/rtHz, accel 400 ug/rtHz
    (DLPF 3, 44 Hz: 0.041 deg/s and 3.2 mg)."""
    dev = booted(seed=21, dlpf_cfg=cfg, accel_fs_sel=0, gyro_fs_sel=0)
    n = 30000
    rows = np.empty((n, 7))
    for k in range(n):
        dev.update(k * 1e-3, REST_F, ZERO)
        rows[k] = raw7(dev)
    rows = rows[200:]
    abw, gbw = BW_HZ[cfg]
    gyro_sd_dps = rows[:, 4:7].std(axis=0) / 131.0
    accel_sd_mg = rows[:, 0:3].std(axis=0) / 16384.0 * 1000.0
    want_g = 0.005 * math.sqrt(math.pi / 2 * gbw)
    want_a = 400e-3 * math.sqrt(math.pi / 2 * abw)
    if cfg == 3:
        assert abs(want_g - 0.041) < 0.001 and abs(want_a - 3.3) < 0.1
    for sd in gyro_sd_dps:
        assert abs(sd / want_g - 1.0) < 0.10, (sd, want_g)
    for sd in accel_sd_mg:
        assert abs(sd / want_a - 1.0) < 0.10, (sd, want_a)
    # the noise is low-passed: correlation at lag 1 ms equals exp(-2 pi BW * 1 ms)
    x = rows[:, 5] - rows[:, 5].mean()
    rho = float(np.dot(x[1:], x[:-1]) / np.dot(x, x))
    assert abs(rho - math.exp(-2 * math.pi * gbw * 1e-3)) < 0.05


def _ramp_lag_ms(cfg, which):
    """Steady-state lag of a ramp through the model [ms], from the registers."""
    dev = booted(seed=1, dlpf_cfg=cfg, accel_fs_sel=3, gyro_fs_sel=3, **CLEAN)
    sa, sg = 200.0, 20.0          # m/s^2 per s, rad/s per s
    t_end = 0.3
    dt = 1.0 / 8000 if cfg == 0 else 1e-3
    n = int(round(t_end / dt))
    for k in range(n + 1):
        t = k * dt
        dev.update(t, (sa * t - 30.0, 0.0, 0.0), (0.0, sg * t - 3.0, 0.0))
    r = decode_mpu6050(dev.burst(), 3, 3)
    if which == "accel":
        return (t_end - (r.accel_mps2[0] + 30.0) / sa) * 1e3
    return (t_end - (r.gyro_radps[1] + 3.0) / sg) * 1e3


@pytest.mark.parametrize("cfg", range(7))
def test_group_delay_of_a_ramp_matches_the_table(cfg):
    a_ms, g_ms = DELAY_MS[cfg]
    assert abs(_ramp_lag_ms(cfg, "accel") - a_ms) < 0.5
    assert abs(_ramp_lag_ms(cfg, "gyro") - g_ms) < 0.5


def test_step_response_is_causal_and_settles():
    dev = booted(seed=1, dlpf_cfg=3, **CLEAN, gyro_fs_sel=3)
    ys = []
    for k in range(200):
        t = k * 1e-3
        dev.update(t, REST_F, (0.0, 1.0 if k >= 50 else 0.0, 0.0))
        ys.append(decode_mpu6050(dev.burst(), 1, 3).gyro_radps[1])
    assert all(y == 0.0 for y in ys[:51])          # pure delay ~1 ms: step at 50 not yet out
    assert all(b >= a for a, b in zip(ys, ys[1:]))  # monotonic (first order)
    assert abs(ys[-1] - 1.0) < 2e-3
    # a first-order lag plus a pure delay crosses 1 - 1/e at the group delay (4.8 ms)
    cross = next(k for k, y in enumerate(ys) if y >= 1 - math.exp(-1)) - 50
    assert 4 <= cross <= 6


def test_filters_do_not_depend_on_the_update_cadence():
    """Samples are taken on the device's own 1 kHz clock; feeding a ramp at 1 kHz
    or at 4 kHz gives the same registers at each ms."""
    out = []
    for sub in (1, 4):
        dev = booted(seed=1, dlpf_cfg=2, gyro_fs_sel=3, accel_fs_sel=3, **CLEAN)
        seq = []
        for k in range(0, 100 * sub + 1):
            t = k * 1e-3 / sub
            dev.update(t, (100 * t, 0.0, G0), (0.0, 0.0, 10 * t))
            if k % sub == 0:
                seq.append(dev.burst())
        out.append(seq)
    assert out[0] == out[1]


def test_sample_rate_decimation():
    # DLPF on: 1 kHz / (1 + 4) = 200 Hz: registers change only every 5 ms
    dev = booted(ideal=True, smplrt_div=4, dlpf_cfg=3)
    assert dev.sample_rate_hz == 200.0
    dev.i2c_write(0x38, b"\x01")                  # DATA_RDY_EN
    changes, ready = [], []
    prev = None
    for k in range(100):
        dev.update(k * 1e-3, (0.01 * k, 0.0, G0), (0.0, 0.0, 0.001 * k))
        b = dev.burst()
        if b != prev:
            changes.append(k)
        ready.append(dev.i2c_read(0x3A, 1)[0] & 1)
        prev = b
    assert changes == list(range(0, 100, 5))
    assert ready == [1 if k % 5 == 0 else 0 for k in range(100)]
    # DLPF off: gyro output 8 kHz, accel 1 kHz; SMPLRT_DIV = 1 -> 4 kHz
    dev = booted(ideal=True, smplrt_div=1, dlpf_cfg=0)
    assert dev.sample_rate_hz == 4000.0
    gch, ach = [], []
    dev.update(0.0, (0.0, 0.0, G0), ZERO)
    prev = dev.burst()
    for k in range(1, 81):
        t = k / 8000
        dev.update(t, (100 * t, 0.0, G0), (0.0, 0.0, 100 * t))
        b = dev.burst()
        if b[8:] != prev[8:]:
            gch.append(k)
        if b[:6] != prev[:6]:
            ach.append(k)
        prev = b
    assert gch == list(range(2, 81, 2))
    assert ach == list(range(8, 81, 8))


def test_data_ready_needs_int_enable_and_rd_clear():
    dev = booted(ideal=True)
    dev.update(0.0, REST_F, ZERO)
    assert dev.i2c_read(0x3A, 1) == b"\x00"       # interrupt not enabled
    dev.i2c_write(0x38, b"\x01")
    dev.update(1e-3, REST_F, ZERO)
    assert dev.i2c_read(0x3B, 14) and dev.registers[0x3A] == 1   # not cleared by data reads
    assert dev.i2c_read(0x3A, 1) == b"\x01" and dev.i2c_read(0x3A, 1) == b"\x00"
    dev.i2c_write(0x37, b"\x10")                  # INT_RD_CLEAR: any read clears
    dev.update(2e-3, REST_F, ZERO)
    dev.i2c_read(0x3B, 14)
    assert dev.registers[0x3A] == 0


def test_signal_path_and_sig_cond_reset():
    dev = booted(ideal=True)
    dev.update(0.0, REST_F, ZERO)
    assert dev.i2c_write(0x6A, b"\x01")
    assert dev.registers[0x6A] == 0 and dev.burst() == bytes(14)
    dev.i2c_write(0x68, b"\x07")
    assert dev.registers[0x68] == 0
    dev.update(1e-3, REST_F, ZERO)
    assert raw7(dev)[2] == 8192


def test_dlpf_change_reconfigures():
    dev = booted(seed=1, dlpf_cfg=6, gyro_fs_sel=3, **CLEAN)
    dev.update(0.0, REST_F, ZERO)
    for k in range(1, 100):
        dev.update(k * 1e-3, REST_F, (0.0, 1.0, 0.0))
    slow = decode_mpu6050(dev.burst(), 1, 3).gyro_radps[1]
    dev.i2c_write(0x1A, b"\x01")
    dev.update(0.1, REST_F, (0.0, 1.0, 0.0))
    # the filter continues from where it was (no restart on the new input)
    right_after = decode_mpu6050(dev.burst(), 1, 3).gyro_radps[1]
    assert slow - 2e-3 <= right_after < 1.0 - 1e-3
    for k in range(101, 200):
        dev.update(k * 1e-3, REST_F, (0.0, 1.0, 0.0))
    assert abs(decode_mpu6050(dev.burst(), 1, 3).gyro_radps[1] - 1.0) < 2e-3
    # 99 ms through 18.6 ms of first-order lag: 1 - exp(-99/18.6) = 0.995
    assert abs(slow - (1 - math.exp(-99 / 18.6))) < 2e-3


# ----------------------------------------------------------------- per-unit errors
def test_per_unit_errors_reproducible_by_seed_and_different_across_seeds():
    assert Mpu6050Device(seed=3).unit == Mpu6050Device(seed=3).unit
    assert Mpu6050Device(seed=3).unit != Mpu6050Device(seed=4).unit
    a, b = booted(seed=9), booted(seed=9)
    c = booted(seed=10)
    sa, sb, sc = [], [], []
    for k in range(200):
        for d, s in ((a, sa), (b, sb), (c, sc)):
            d.update(k * 1e-3, REST_F, (0.0, 0.1, 0.0))
            s.append(d.burst())
    assert sa == sb and sa != sc
    # overriding one parameter leaves the other draws of the seed alone
    u, v = Mpu6050Device(seed=3).unit, Mpu6050Device(seed=3, gyro_bias_dps=(1, 2, 3)).unit
    assert v.gyro_bias_radps == pytest.approx((1 * DEG, 2 * DEG, 3 * DEG))
    assert u.accel_offset_mps2 == v.accel_offset_mps2 and u.gyro_matrix == v.gyro_matrix


@pytest.mark.slow
def test_per_unit_error_statistics():
    units = [Mpu6050Device(seed=s).unit for s in range(600)]
    gb = np.array([u.gyro_bias_radps for u in units]) / DEG
    ao = np.array([u.accel_offset_mps2 for u in units]) / G0 * 1000.0
    gm = np.array([u.gyro_matrix for u in units])
    am = np.array([u.accel_matrix for u in units])
    assert np.all(np.abs(gb) <= 20.0)
    assert np.all(np.abs(ao[:, :2]) <= 50.0) and np.all(np.abs(ao[:, 2]) <= 80.0)
    assert abs(gb.std() / 2.0 - 1) < 0.08 and abs(gb.mean()) < 0.2
    assert abs(ao[:, :2].std() / 20.0 - 1) < 0.08 and abs(ao[:, 2].std() / 30.0 - 1) < 0.1
    for m in (gm, am):
        diag = m[:, [0, 1, 2], [0, 1, 2]] - 1.0
        off = m[:, [0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]]
        assert np.all(np.abs(diag) <= 0.03 + 1e-12) and np.all(np.abs(off) <= 0.02 + 1e-12)
        assert abs(diag.std() / 0.01 - 1) < 0.08 and abs(off.std() / 0.005 - 1) < 0.08


def test_registers_show_the_unit_errors():
    """At rest the mean reading is M f + offset (accel) and the ZRO (gyro)."""
    dev = booted(seed=17, accel_fs_sel=0, gyro_fs_sel=0)
    u = dev.unit
    rows = np.array([(dev.update(k * 1e-3, REST_F, ZERO), raw7(dev))[1] for k in range(4000)])
    mean = rows[500:].mean(axis=0)
    want_a = (np.array(u.accel_matrix) @ np.array(REST_F) + np.array(u.accel_offset_mps2))
    assert np.all(np.abs(mean[0:3] / 16384 * G0 - want_a) < 4e-4 * G0)
    assert np.all(np.abs(mean[4:7] / 131 * DEG - np.array(u.gyro_bias_radps)) < 0.01 * DEG)
    # a rate on y shows through scale and cross-axis
    dev = booted(seed=17, accel_fs_sel=0, gyro_fs_sel=0, gyro_noise_dps_rthz=0.0)
    for k in range(100):
        dev.update(k * 1e-3, REST_F, (0.0, 1.0, 0.0))
    g = np.array(decode_mpu6050(dev.burst(), 0, 0).gyro_radps)
    want = np.array(u.gyro_matrix)[:, 1] + np.array(u.gyro_bias_radps)
    assert np.all(np.abs(g - want) < 1.0 / 131 * DEG)


# ----------------------------------------------------------------- faults
def test_bus_dead_fault():
    dev = booted(seed=1)
    dev.update(0.0, REST_F, ZERO)
    before = dev.burst()
    dev.set_fault(bus_dead=True)
    assert dev.i2c_read(0x3B, 14) is None and dev.i2c_read(0x75, 1) is None
    assert dev.i2c_write(0x6B, b"\x80") is False
    dev.update(1e-3, REST_F, ZERO)              # the part keeps running
    dev.set_fault()
    assert dev.i2c_read(0x6B, 1) == b"\x01"     # the reset write never arrived
    assert dev.i2c_read(0x3B, 14) is not None and before is not None


def test_stuck_fault_freezes_data_registers():
    dev = booted(ideal=True)
    dev.update(0.0, REST_F, ZERO)
    frozen = dev.burst()
    dev.set_fault(stuck=True)
    for k in range(1, 50):
        dev.update(k * 1e-3, (5.0, 0.0, 3.0), (1.0, 1.0, 1.0))
    assert dev.i2c_read(0x3B, 14) == frozen
    dev.set_fault(stuck=False)
    dev.update(50e-3, (5.0, 0.0, 3.0), (1.0, 1.0, 1.0))
    assert dev.burst() == encode_mpu6050((5.0, 0.0, 3.0), (1.0, 1.0, 1.0))


# ----------------------------------------------------------------- validation
def test_input_validation():
    with pytest.raises(ValueError):
        Mpu6050Device(gyro_noise=1.0)               # unknown override
    with pytest.raises(ValueError):
        Mpu6050Device(gyro_bias_dps=(1, 2))
    with pytest.raises(ValueError):
        Mpu6050Device(gyro_bias_dps=(30, 0, 0))     # beyond the +-20 deg/s tolerance
    with pytest.raises(ValueError):
        Mpu6050Device(scale_sigma=-0.1)
    with pytest.raises(ValueError):
        Mpu6050Device(seed=-1)
    with pytest.raises(ValueError):
        Mpu6050Device(h_imu_m=float("nan"))
    assert set(OVERRIDES) >= {"gyro_noise_dps_rthz", "accel_noise_ug_rthz", "gyro_bias_dps"}
    dev = booted(seed=1)
    dev.update(0.01, REST_F, ZERO)
    snap = bytes(dev.registers)
    for bad in ((float("nan"), 0, 0), (0, float("inf"), 0)):
        with pytest.raises(ValueError):
            dev.update(0.02, bad, ZERO)
    with pytest.raises(ValueError):
        dev.update(0.005, REST_F, ZERO)             # time went backwards
    with pytest.raises(ValueError):
        dev.update(0.02, REST_F, (0.0, "x", 0.0))
    assert bytes(dev.registers) == snap
    with pytest.raises(ValueError):
        dev.i2c_read(-1, 1)
    with pytest.raises(ValueError):
        dev.i2c_read(0x3B, 300)
    for bad in ([300], 5, "x"):
        with pytest.raises(ValueError):
            dev.i2c_write(0x6B, bad)
    assert bytes(dev.registers) == snap
    with pytest.raises(ValueError):
        dev.set_fault(bus_dead=1)


def test_update_state_uses_the_mount_point_helpers():
    from hil_sim.sensors import body_angular_velocity, specific_force_body
    state = (0.0, 0.0, 0.3, 0.5, 0.2, 0.1, -0.4, 0.0, 0.0)
    acc = (0.3, -0.1, 2.0)
    a, b = booted(ideal=True, h_imu_m=0.12), booted(ideal=True)
    a.update_state(0.0, state, acc, 9.81)
    b.update(0.0, specific_force_body(state, acc, 0.12, 9.81), body_angular_velocity(state))
    assert a.burst() == b.burst() != bytes(14)


def test_ideal_rounding_and_saturation_edges_match_encode_mpu6050():
    k = 2048 / G0
    gk = 16.4 / DEG
    vals = [100.5, -100.5, 0.5, -0.5, 0.49999, -0.49999, 32766.5, 32766.49, -32767.5,
            -32767.51, 40000.0, -40000.0, 0.0]
    dev = booted(ideal=True, accel_fs_sel=3, gyro_fs_sel=3)
    for i, v in enumerate(vals):
        f = (v / k, -v / k, v / k)
        w = (v / gk, -v / gk, 0.0)
        dev.update(i * 1e-3, f, w)
        assert dev.burst() == encode_mpu6050(f, w, 25.0, 3, 3), v
