"""The generic parameter machinery and the firmware's parameter table."""
import math

import pytest

from pytwip._twip import ffi, lib
from pytwip.firmware import Firmware as _Firmware, TwipError

# hand-made bursts like a board that configured the MPU-6050 itself (no I2C start-up)
from twiptest import BareFirmware as Firmware
from twiptest import hold_upright


def desc(type_, lo, hi):
    name = ffi.new("char[]", b"TEST_P")
    d = ffi.new("twip_param_desc_t *", {"name": name, "type": type_, "offset": 0,
                                         "min": lo, "max": hi})
    return d, name


@pytest.mark.parametrize("type_,ctype", [(lib.TWIP_PARAM_U8, "uint8_t"), (lib.TWIP_PARAM_I8, "int8_t"),
                                         (lib.TWIP_PARAM_U16, "uint16_t"), (lib.TWIP_PARAM_I16, "int16_t"),
                                         (lib.TWIP_PARAM_U32, "uint32_t"), (lib.TWIP_PARAM_I32, "int32_t")])
def test_integer_types_round_trip_and_refuse(type_, ctype):
    d, _keep = desc(type_, -5 if ctype.startswith("int") else 0, 100)
    store = ffi.new(f"{ctype}[1]")
    assert lib.twip_param_put(d, store, 42.0) == lib.TWIP_OK
    assert store[0] == 42 and lib.twip_param_get(d, store) == 42.0
    assert lib.twip_param_put(d, store, 2.5) == lib.TWIP_ERR_TYPE
    assert lib.twip_param_put(d, store, 101.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_param_put(d, store, float("nan")) == lib.TWIP_ERR_NAN
    assert store[0] == 42


def test_float_bounds_inclusive():
    d, _keep = desc(lib.TWIP_PARAM_F32, -1.0, 1.0)
    store = ffi.new("float[1]")
    assert lib.twip_param_put(d, store, 1.0) == lib.TWIP_OK
    assert lib.twip_param_put(d, store, -1.0) == lib.TWIP_OK
    assert lib.twip_param_put(d, store, 1.0001) == lib.TWIP_ERR_RANGE
    assert lib.twip_param_put(d, store, float("-inf")) == lib.TWIP_ERR_NAN
    assert store[0] == -1.0


def test_find_compares_sixteen_chars():
    table = lib.twip_param_desc(0)
    n = lib.twip_param_count()
    assert n > 30
    name0 = ffi.string(table.name)
    assert lib.twip_param_find(table, n, name0) == 0
    assert lib.twip_param_find(table, n, b"NO_SUCH_PARAM") == -1
    assert lib.twip_param_find(table, n, name0[:-1]) != 0


def test_table_is_well_formed():
    rows = Firmware.param_table()
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names))
    for r in rows:
        assert 1 <= len(r["name"]) <= 16 and r["name"] == r["name"].upper(), r
        assert r["min"] <= r["default"] <= r["max"], r
        assert not math.isnan(r["default"]), r
        assert r["desc"], r
    for required in ("TRAJ_TYPE", "CTRL_INNER", "CTRL_OUTER", "SYS_RATE_HZ", "EST_YAW0"):
        assert required in names


def test_firmware_refuses_bad_values_and_changes_nothing():
    fw = Firmware()
    before = fw.params()
    for name, bad in (("SYS_RATE_HZ", 50.0), ("SYS_RATE_HZ", float("nan")), ("TRAJ_TYPE", 3.0),
                      ("TRAJ_TYPE", 1.5), ("SAFE_TIP_RAD", -1.0)):
        with pytest.raises(TwipError):
            fw.set_param(name, bad)
    with pytest.raises(KeyError):
        fw.set_param("NOT_A_PARAM", 1.0)
    assert fw.params() == before


def test_defaults_match_table_and_writes_read_back():
    fw = _Firmware()              # the real defaults, no test override
    for r in Firmware.param_table():
        assert fw.get_param(r["name"]) == pytest.approx(r["default"], rel=1e-6, abs=1e-9), r["name"]
    fw.set_param("TRAJ_TYPE", 1)
    assert fw.get_param("TRAJ_TYPE") == 1.0
    fw.set_param("SYS_RATE_HZ", 500)
    assert fw.get_param("SYS_RATE_HZ") == 500.0
    assert fw.raw.cfg.est.dt_s == pytest.approx(0.002)


def test_params_locked_while_armed():
    fw = Firmware()
    hold_upright(fw, ticks=50)
    fw.arm()
    with pytest.raises(TwipError) as e:
        fw.set_param("TRAJ_TYPE", 0)
    assert e.value.status == lib.TWIP_ERR_STATE
    fw.disarm()
    fw.set_param("TRAJ_TYPE", 0)
