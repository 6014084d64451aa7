"""MPU-6050 burst decoding (firmware/src/imu.c)."""
import math
import struct

import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg, snapshot

DEG = math.pi / 180.0
G0 = 9.80665
GYRO_LSB_PER_DPS = [131.0, 65.5, 32.8, 16.4]
ACCEL_LSB_PER_G = [16384.0, 8192.0, 4096.0, 2048.0]


def make_imu(gyro_fs=1, accel_fs=1, axis_map=(0, 1, 2), axis_sign=(1, 1, 1)):
    return make_module("imu", gyro_fs_sel=gyro_fs, accel_fs_sel=accel_fs, axis_map=list(axis_map),
                       axis_sign=list(axis_sign))


def decode(ctx, burst):
    assert len(burst) == lib.TWIP_IMU_BURST_NBYTES == 14
    buf = ffi.new("uint8_t[14]", list(burst))
    out = ffi.new("twip_imu_sample_t *")
    assert lib.twip_imu_decode(ctx, buf, out) == lib.TWIP_OK
    return out


def burst_of(ax, ay, az, t, gx, gy, gz):
    return struct.pack(">7h", ax, ay, az, t, gx, gy, gz)


def test_default_config():
    d = lib.twip_imu_cfg_default
    assert d.gyro_fs_sel == 1 and d.accel_fs_sel == 1
    assert list(d.axis_map) == [0, 1, 2] and list(d.axis_sign) == [1, 1, 1]


def test_hand_computed_bytes_default_scale():
    ctx = make_imu()  # +-500 deg/s, +-4 g
    # accel x = 0x2000 = 8192 -> 1 g; accel y = 0xE000 = -8192 -> -1 g;
    # accel z = 0x1000 = 4096 -> 0.5 g; temp 0x0000 -> 36.53 degC;
    # gyro x = 0x0041 = 65 -> 65/65.5 deg/s, gyro y = 0xFFBF = -65; gyro z = 0x0083 = 131
    burst = bytes([0x20, 0x00, 0xE0, 0x00, 0x10, 0x00, 0x00, 0x00,
                   0x00, 0x41, 0xFF, 0xBF, 0x00, 0x83])
    s = decode(ctx, burst)
    assert s.accel_mps2[0] == pytest.approx(G0, rel=1e-6)
    assert s.accel_mps2[1] == pytest.approx(-G0, rel=1e-6)
    assert s.accel_mps2[2] == pytest.approx(0.5 * G0, rel=1e-6)
    assert s.temp_degc == pytest.approx(36.53, abs=1e-5)
    assert s.gyro_radps[0] == pytest.approx(65 / 65.5 * DEG, rel=1e-6)
    assert s.gyro_radps[1] == pytest.approx(-65 / 65.5 * DEG, rel=1e-6)
    assert s.gyro_radps[2] == pytest.approx(2.0 * DEG, rel=1e-6)
    assert s.saturated_mask == 0


def test_byte_order_is_big_endian():
    ctx = make_imu(gyro_fs=0, accel_fs=0)
    s = decode(ctx, bytes([0x01, 0x02] + [0] * 12))
    # 0x0102 = 258 (big-endian), not 0x0201 = 513
    assert s.accel_mps2[0] == pytest.approx(258 / 16384 * G0, rel=1e-6)
    s = decode(ctx, bytes([0] * 8 + [0x00, 0x00, 0x12, 0x34, 0x00, 0x00]))
    assert s.gyro_radps[1] == pytest.approx(0x1234 / 131.0 * DEG, rel=1e-6)
    assert s.gyro_radps[0] == 0.0 and s.gyro_radps[2] == 0.0


@pytest.mark.parametrize("fs", [0, 1, 2, 3])
def test_full_scale_extremes_every_setting(fs):
    ctx = make_imu(gyro_fs=fs, accel_fs=fs)
    # -32768 = 0x80 0x00 on every channel
    s = decode(ctx, bytes([0x80, 0x00] * 7))
    for i in range(3):
        assert s.accel_mps2[i] == pytest.approx(-32768 / ACCEL_LSB_PER_G[fs] * G0, rel=1e-6)
        assert s.gyro_radps[i] == pytest.approx(-32768 / GYRO_LSB_PER_DPS[fs] * DEG, rel=1e-6)
    assert s.temp_degc == pytest.approx(-32768 / 340 + 36.53, rel=1e-6)
    assert s.saturated_mask == 0x3F
    # +32767 = 0x7F 0xFF
    s = decode(ctx, bytes([0x7F, 0xFF] * 7))
    for i in range(3):
        assert s.accel_mps2[i] == pytest.approx(32767 / ACCEL_LSB_PER_G[fs] * G0, rel=1e-6)
        assert s.gyro_radps[i] == pytest.approx(32767 / GYRO_LSB_PER_DPS[fs] * DEG, rel=1e-6)
    assert s.saturated_mask == 0x3F
    # the nominal ranges: +-2/4/8/16 g and +-250/500/1000/2000 deg/s
    assert 32768 / ACCEL_LSB_PER_G[fs] == [2, 4, 8, 16][fs]
    assert 32768 / GYRO_LSB_PER_DPS[fs] == pytest.approx([250, 500, 1000, 2000][fs], rel=0.002)
    # one LSB inside the range is not saturated
    s = decode(ctx, burst_of(-32767, 32766, 0, 0, -32767, 32766, 1))
    assert s.saturated_mask == 0
    assert lib.twip_imu_gyro_radps_per_lsb(ctx) == pytest.approx(DEG / GYRO_LSB_PER_DPS[fs], rel=1e-6)
    assert lib.twip_imu_accel_mps2_per_lsb(ctx) == pytest.approx(G0 / ACCEL_LSB_PER_G[fs], rel=1e-6)


def test_saturation_bits_per_channel():
    ctx = make_imu()
    vals = [0] * 7
    for ch, bit in [(0, 1), (1, 2), (2, 4), (4, 8), (5, 16), (6, 32)]:
        v = list(vals)
        v[ch] = 32767 if bit & 0x15 else -32768
        s = decode(ctx, burst_of(*v))
        assert s.saturated_mask == bit
    # temperature at an extreme is not a saturation flag
    s = decode(ctx, burst_of(0, 0, 0, -32768, 0, 0, 0))
    assert s.saturated_mask == 0


def test_temperature():
    ctx = make_imu()
    # datasheet: offset -521 LSB at 35 degC; 0xFDF7 = -521
    s = decode(ctx, bytes([0] * 6 + [0xFD, 0xF7] + [0] * 6))
    assert s.temp_degc == pytest.approx(-521 / 340 + 36.53, abs=1e-5)
    assert s.temp_degc == pytest.approx(35.0, abs=0.01)
    s = decode(ctx, burst_of(0, 0, 0, 340, 0, 0, 0))
    assert s.temp_degc == pytest.approx(37.53, abs=1e-5)


def test_mount_remap():
    # sensor mounted rotated 90 deg about z: body x = sensor y, body y = -sensor x
    ctx = make_imu(gyro_fs=0, accel_fs=0, axis_map=(1, 0, 2), axis_sign=(1, -1, 1))
    s = decode(ctx, burst_of(1000, 2000, 3000, 0, 131, 262, 393))
    assert s.accel_mps2[0] == pytest.approx(2000 / 16384 * G0, rel=1e-6)
    assert s.accel_mps2[1] == pytest.approx(-1000 / 16384 * G0, rel=1e-6)
    assert s.accel_mps2[2] == pytest.approx(3000 / 16384 * G0, rel=1e-6)
    assert s.gyro_radps[0] == pytest.approx(2 * DEG, rel=1e-6)
    assert s.gyro_radps[1] == pytest.approx(-1 * DEG, rel=1e-6)
    assert s.gyro_radps[2] == pytest.approx(3 * DEG, rel=1e-6)
    # saturation bits follow the body axes: saturated sensor accel x is body y
    s = decode(ctx, burst_of(-32768, 0, 0, 0, 0, 0, 32767))
    assert s.saturated_mask == (lib.TWIP_IMU_SAT_ACCEL_Y | lib.TWIP_IMU_SAT_GYRO_Z)
    assert s.accel_mps2[1] == pytest.approx(2 * G0, rel=1e-6)  # -1 * -2 g


def test_upside_down_mount():
    # rotated 180 deg about x: body y = -sensor y, body z = -sensor z
    ctx = make_imu(axis_map=(0, 1, 2), axis_sign=(1, -1, -1))
    s = decode(ctx, burst_of(0, 0, -8192, 0, 0, 655, 0))
    assert s.accel_mps2[2] == pytest.approx(G0, rel=1e-6)
    assert s.gyro_radps[1] == pytest.approx(-10 * DEG, rel=1e-6)


@pytest.mark.parametrize("field,value,expect", [
    ("gyro_fs_sel", 4, "TWIP_ERR_RANGE"),
    ("accel_fs_sel", 255, "TWIP_ERR_RANGE"),
    ("axis_map", [0, 0, 2], "TWIP_ERR_INVALID"),
    ("axis_map", [0, 1, 3], "TWIP_ERR_INVALID"),
    ("axis_map", [-1, 1, 2], "TWIP_ERR_INVALID"),
    ("axis_sign", [1, 0, 1], "TWIP_ERR_INVALID"),
    ("axis_sign", [1, 1, 2], "TWIP_ERR_INVALID"),
    ("axis_sign", [-2, 1, 1], "TWIP_ERR_INVALID"),
])
def test_invalid_config_refused_ctx_unchanged(field, value, expect):
    ctx = make_imu(gyro_fs=2, accel_fs=3)
    before = snapshot(ctx)
    cfg = module_cfg("imu", **{field: value})
    assert lib.twip_imu_init(ctx, cfg) == getattr(lib, expect)
    assert snapshot(ctx) == before


def test_null_and_uninitialised():
    ctx = make_imu()
    cfg = module_cfg("imu")
    assert lib.twip_imu_init(ffi.NULL, cfg) == lib.TWIP_ERR_NULL
    assert lib.twip_imu_init(ctx, ffi.NULL) == lib.TWIP_ERR_NULL
    buf = ffi.new("uint8_t[14]")
    out = ffi.new("twip_imu_sample_t *")
    assert lib.twip_imu_decode(ffi.NULL, buf, out) == lib.TWIP_ERR_NULL
    assert lib.twip_imu_decode(ctx, ffi.NULL, out) == lib.TWIP_ERR_NULL
    assert lib.twip_imu_decode(ctx, buf, ffi.NULL) == lib.TWIP_ERR_NULL
    fresh = ffi.new("twip_imu_t *")  # zeroed, never initialised
    out.temp_degc = 123.0
    assert lib.twip_imu_decode(fresh, buf, out) == lib.TWIP_ERR_STATE
    assert out.temp_degc == 123.0


def test_default_init_decodes_at_default_scale():
    ctx = ffi.new("twip_imu_t *")
    assert lib.twip_imu_init(ctx, ffi.addressof(lib.twip_imu_cfg_default)) == lib.TWIP_OK
    s = decode(ctx, burst_of(0, 0, 8192, 0, 0, 655, 0))
    assert s.accel_mps2[2] == pytest.approx(G0, rel=1e-6)
    assert s.gyro_radps[1] == pytest.approx(10 * DEG, rel=1e-6)
