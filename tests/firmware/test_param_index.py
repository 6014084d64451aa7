"""The sorted parameter-name index (twip_fw_t.param_by_name, built by
twip_init; twip_param_index_fw's binary search, the link's PARAM_SET /
PARAM_REQUEST_READ lookup) against the linear scan it replaces
(twip_param_index / twip_param_find): the same answer for every name, every
edge of MAVLink's 16-char param_id and any 16-byte buffer; the index is the
sorted order of the table, per firmware object."""
import random

import pytest

from pytwip import mavlink_dialect as md
from pytwip._twip import ffi, lib
# no start-up over I2C (hand-fed, as in test_link / test_params)
from twiptest import BareFirmware as Firmware
from twiptest import Gcs, tick

NAME_MAX = 16


N = lib.twip_param_count()
NAMES = [ffi.string(lib.twip_param_desc(i).name) for i in range(N)]


def key(name: bytes) -> bytes:
    """What twip_param_find compares: up to the first NUL, at most 16 chars."""
    return name.split(b"\0", 1)[0][:NAME_MAX]


def buf(data: bytes, size: int = 40):
    """A caller buffer holding exactly `data` then 0xEE filler (no NUL unless
    data has one): the lookups must stop at 16 chars or the first NUL."""
    b = ffi.new(f"char[{max(size, len(data))}]")
    ffi.memmove(b, data + b"\xee" * (len(b) - len(data)), len(b))
    return b


def linear(name) -> int:
    return lib.twip_param_index(name)


def fast(fw, name) -> int:
    return lib.twip_param_index_fw(fw, name)


@pytest.fixture(scope="module")
def fw():
    return Firmware().raw


def test_table_size_matches_the_header_and_names_fit():
    assert ffi.sizeof(ffi.typeof(ffi.new("twip_fw_t *").param_by_name)) == N  # TWIP_PARAM_COUNT
    assert len(set(NAMES)) == N and all(1 <= len(n) <= NAME_MAX for n in NAMES)
    assert N <= 256                                                   # uint8_t indices


def buckets(sorted_names):
    """first[j]: rank of the first name not starting below 'A' + j."""
    return [sum(1 for n in sorted_names if n is not None and n[:1] < bytes([ord("A") + j]))
            for j in range(27)]


def test_index_is_the_sorted_order_of_the_table(fw):
    order = list(fw.param_by_name)
    assert sorted(order) == list(range(N)), "the index is not a permutation of the table"
    names = [NAMES[i] for i in order]
    assert all(a < b for a, b in zip(names, names[1:])), "the index is not sorted by name"
    assert order == sorted(range(N), key=lambda i: NAMES[i])
    assert list(fw.param_first) == buckets(names), "the first-char buckets are wrong"
    assert fw.param_first[26] == N                                   # every name is A..Z first


def test_every_parameter_fast_equals_linear(fw):
    for i, name in enumerate(NAMES):
        assert linear(name) == i
        assert fast(fw, name) == i, name
        # the same name in a buffer with bytes after its NUL
        assert fast(fw, buf(name + b"\0")) == i, name


def test_sixteen_char_names_match_without_nul_and_ignore_what_follows(fw):
    full = [n for n in NAMES if len(n) == NAME_MAX]
    assert full, "the table has no 16-char name to test with"
    for name in full:
        i = NAMES.index(name)
        for tail in (b"", b"X", b"\0", b"ZZZZZZZZ", b"\xff\x01"):
            b = buf(name + tail, size=len(name) + len(tail))   # no NUL at all when tail has none
            assert linear(b) == i and fast(fw, b) == i, (name, tail)
        # one changed char anywhere in the 16 is another name
        for k in range(NAME_MAX):
            other = name[:k] + bytes([name[k] ^ 0x01]) + name[k + 1:]
            if other not in NAMES:
                assert linear(buf(other)) == -1 and fast(fw, buf(other)) == -1, other


def test_a_shorter_name_must_end_where_the_entry_ends(fw):
    for i, name in enumerate(NAMES):
        if len(name) < NAME_MAX:
            longer = name + b"X"
            want = NAMES.index(longer) if longer in NAMES else -1
            assert linear(buf(longer)) == want and fast(fw, buf(longer)) == want, name


@pytest.mark.parametrize("name", [
    b"", b"\0", b"NO_SUCH_PARAM", b"est_yaw0", b"EST_YAW", b"EST_YAW0_SI", b"EST_YAW0_SIGX",
    b"A", b"ZZZZZZZZZZZZZZZZ", b"\x01", b"\xff" * 16, b"EST_\xffYAW0", b" EST_YAW0", b"EST_YAW0 ",
    b"EST_YAW0\0_SIG", b"EST_YAW0_SIG\0GARBAGE", b"SAFE_IMU_FAULT_\0",
])
def test_edge_names_fast_equals_linear(fw, name):
    want = NAMES.index(key(name)) if key(name) in NAMES else -1
    b = buf(name)
    assert linear(b) == want
    assert fast(fw, b) == want


def test_embedded_nul_ends_the_name(fw):
    i = NAMES.index(b"EST_YAW0")
    assert fast(fw, buf(b"EST_YAW0\0_SIG")) == i == linear(buf(b"EST_YAW0\0_SIG"))
    assert fast(fw, buf(b"\0EST_YAW0")) == -1


def test_null_arguments():
    f = Firmware().raw
    assert lib.twip_param_index_fw(f, ffi.NULL) == -1
    assert lib.twip_param_index_fw(ffi.NULL, b"EST_YAW0") == NAMES.index(b"EST_YAW0")  # linear fallback
    assert lib.twip_param_index_fw(ffi.NULL, b"NOPE") == -1


def random_buffers(rng: random.Random, n: int):
    """16-byte MAVLink param_id buffers: random bytes (no NUL), random bytes
    from the names' alphabet (NUL included), real names, their prefixes, one
    changed char, a changed last char, a name running on into another (no
    NUL), a name then NUL then garbage."""
    alphabet = bytes(sorted(set(b"".join(NAMES)))) + b"\x00\x01\x7f\x80\xff"

    def noise(k):
        return bytes(rng.randrange(256) for _ in range(k))

    for _ in range(n):
        kind = rng.randrange(8)
        name = rng.choice(NAMES)
        if kind == 0:
            b = bytes(rng.randrange(1, 256) for _ in range(16))
        elif kind == 1:
            b = bytes(rng.choice(alphabet) for _ in range(16))
        elif kind == 2:
            b = name[:rng.randrange(0, len(name) + 1)] + b"\0"
        elif kind == 3:
            k = rng.randrange(len(name))
            b = name[:k] + bytes([rng.choice(alphabet)]) + name[k + 1:] + b"\0"
        elif kind == 4:
            b = name[:-1] + bytes([rng.randrange(256)]) + b"\0"
        elif kind == 5:
            b = name + b"\0"
        elif kind == 6:
            b = name + b"_" + rng.choice(NAMES)
        else:
            b = name + b"\0" + noise(16)
        b = b[:16]
        yield b + noise(16 - len(b))


@pytest.mark.slow
def test_random_buffers_fast_equals_linear(fw):
    rng = random.Random(20261214)
    hits = misses = 0
    for data in random_buffers(rng, 20000):
        assert len(data) == 16
        b = ffi.new("char[16]")                 # exactly the 16 bytes, nothing after
        ffi.memmove(b, data, 16)
        want = linear(b)
        got = fast(fw, b)
        assert got == want, data
        expect = NAMES.index(key(data)) if key(data) in NAMES else -1
        assert want == expect, data
        hits += want >= 0
        misses += want < 0
    assert hits > 2000 and misses > 2000      # both outcomes exercised


# ---- the generic pair on hand-made tables (duplicates, unnamed, > 16 chars) ----
def make_table(names):
    keep = [ffi.new("char[]", n) if n is not None else ffi.NULL for n in names]
    t = ffi.new("twip_param_desc_t[]", len(names))
    for i, p in enumerate(keep):
        t[i].name = p
    return t, keep


def test_generic_sort_and_find_on_awkward_tables():
    rng = random.Random(7)
    pool = [b"B", b"A", b"AB", b"ABCDEFGHIJKLMNOP", b"ABCDEFGHIJKLMNOPQ", b"ABCDEFGHIJKLMNOPR",
            b"\xff", b"\x7f", b"\x80Z", b"A\xe9", None, b"Z" * 20, b"", b"a1", b"1A", b"_X", b"@",
            b"[", b"ZZ", b"M\x01"]
    for _ in range(200):
        names = [rng.choice(pool) for _ in range(rng.randrange(1, 40))]
        t, _keep = make_table(names)
        order = ffi.new("uint8_t[]", len(names))
        first = ffi.new("uint8_t[27]")
        assert lib.twip_param_sort(t, len(names), order, len(names), first) == lib.TWIP_OK
        assert sorted(order) == list(range(len(names)))
        # sorted by the 16-char key, unnamed last, ties in table order
        keys = [(0, key(names[i]), i) if names[i] is not None else (1, b"", i) for i in order]
        assert keys == sorted(keys)
        assert list(first) == buckets([names[i] for i in order])
        for q in pool + [b"ABCDEFGHIJKLMNOPZZ", b"C", b"AA", b"\0", b"Y", b"\x01"]:
            if q is None:
                continue
            b = buf(q)
            assert lib.twip_param_find_sorted(t, len(names), order, first, b) == \
                lib.twip_param_find(t, len(names), b), (names, q)


def test_generic_sort_refuses_null_and_overflow():
    t, _keep = make_table([b"A", b"B"])
    order = ffi.new("uint8_t[2]", [9, 9])
    first = ffi.new("uint8_t[27]", [7] * 27)
    assert lib.twip_param_sort(ffi.NULL, 2, order, 2, first) == lib.TWIP_ERR_NULL
    assert lib.twip_param_sort(t, 2, ffi.NULL, 2, first) == lib.TWIP_ERR_NULL
    assert lib.twip_param_sort(t, 2, order, 2, ffi.NULL) == lib.TWIP_ERR_NULL
    assert lib.twip_param_sort(t, 2, order, 1, first) == lib.TWIP_ERR_RANGE
    assert list(order) == [9, 9] and list(first) == [7] * 27         # untouched
    big, _k = make_table([b"X"] * 256)
    many = ffi.new("uint8_t[256]")
    assert lib.twip_param_sort(big, 256, many, 256, first) == lib.TWIP_ERR_RANGE
    assert lib.twip_param_sort(big, 255, many, 256, first) == lib.TWIP_OK     # the most it orders
    assert lib.twip_param_find_sorted(big, 255, many, first, b"X") == 0
    assert lib.twip_param_find_sorted(t, 2, ffi.NULL, first, b"A") == -1
    assert lib.twip_param_find_sorted(t, 2, order, ffi.NULL, b"A") == -1
    assert lib.twip_param_find_sorted(ffi.NULL, 2, order, first, b"A") == -1


# ---- the checks above can fail: a broken index is caught -----------------------
def lookups_with(order_values=None, first_values=None, names=NAMES):
    f = ffi.new("twip_fw_t *")
    assert lib.twip_init(f, Firmware()._cfg) == lib.TWIP_OK
    if order_values is not None:
        f.param_by_name = order_values
    if first_values is not None:
        f.param_first = first_values
    return [lib.twip_param_index_fw(f, n) for n in names]


def test_an_unsorted_or_incomplete_index_misses_names_but_never_answers_wrong():
    good = sorted(range(N), key=lambda i: NAMES[i])
    assert lookups_with(good) == list(range(N))
    swapped = list(good)
    swapped[10], swapped[N - 10] = swapped[N - 10], swapped[10]
    got = lookups_with(swapped)
    assert got != list(range(N))                                    # caught by the all-names test
    assert all(g in (-1, i) for i, g in enumerate(got))             # a miss, never another entry
    missing = list(good)
    missing[N // 2] = missing[N // 2 - 1]                           # one entry lost
    got = lookups_with(missing)
    assert got[good[N // 2]] == -1 and all(g in (-1, i) for i, g in enumerate(got))
    got = lookups_with([255] * N)                                   # not indices of the table
    assert got == [-1] * N
    # wrong buckets: names are missed, never mistaken (char 0 is checked)
    good_first = buckets([NAMES[i] for i in good])
    shifted = good_first[1:] + [N]                                  # every bucket one letter off
    got = lookups_with(first_values=shifted)
    assert got != list(range(N)) and all(g in (-1, i) for i, g in enumerate(got))
    got = lookups_with(first_values=[255] * 27)                     # beyond the table: clamped
    assert all(g in (-1, i) for i, g in enumerate(got))
    got = lookups_with(first_values=[0] * 27)                       # every bucket empty
    assert got == [-1] * N


# ---- per firmware object ------------------------------------------------------
def test_index_is_built_by_twip_init_per_object_over_garbage():
    cfg = Firmware()._cfg
    a = ffi.new("twip_fw_t *")
    b = ffi.new("twip_fw_t *")
    for f in (a, b):
        ffi.memmove(f, b"\xa5" * ffi.sizeof("twip_fw_t"), ffi.sizeof("twip_fw_t"))
    assert lib.twip_init(a, cfg) == lib.TWIP_OK
    assert [fast(a, n) for n in NAMES] == list(range(N))
    assert list(b.param_by_name) == [0xA5] * N                     # b untouched by a's init
    assert lib.twip_init(b, cfg) == lib.TWIP_OK
    want = sorted(range(N), key=lambda i: NAMES[i])
    assert list(a.param_by_name) == want and list(b.param_by_name) == want
    # re-init over a corrupted index rebuilds it; the other object is unaffected
    a.param_by_name = [0] * N
    assert fast(a, NAMES[5]) == -1                                  # (all compares hit entry 0)
    assert lib.twip_init(a, cfg) == lib.TWIP_OK
    assert [fast(a, n) for n in NAMES] == list(range(N)) == [fast(b, n) for n in NAMES]


def test_parameter_writes_and_steps_leave_the_index_alone():
    fw = Firmware()
    before = list(fw.raw.param_by_name)
    fw.set_param("SYS_RATE_HZ", 250.0)          # G_ALL: every module re-initialised
    fw.set_param("TRAJ_TYPE", 2)
    assert list(fw.raw.param_by_name) == before
    tick(fw, None, n=20)
    assert [fast(fw.raw, n) for n in NAMES] == list(range(N))


# ---- through the link: PARAM_REQUEST_READ / PARAM_SET by name -------------------
def test_link_resolves_every_name_through_the_index():
    fw = Firmware()
    gcs = Gcs(fw)
    tick(fw, gcs)
    got = {}
    for chunk in range(0, N, 8):
        for name in NAMES[chunk:chunk + 8]:
            gcs.send(gcs.tx.param_request_read_encode(1, 1, name, -1))
        for m in gcs.of("PARAM_VALUE", tick(fw, gcs)):
            got[m.param_id.encode()] = m.param_index
    assert got == {n: i for i, n in enumerate(NAMES)}
    # a prefix, a changed last char and a lower-case name are unknown
    unknown0 = fw.link_stats()["param_unknown"]
    for name in (b"EST_YAW", b"EST_YAW1", b"est_yaw0"):
        gcs.send(gcs.tx.param_request_read_encode(1, 1, name, -1))
    assert gcs.of("PARAM_VALUE", tick(fw, gcs)) == []
    assert fw.link_stats()["param_unknown"] == unknown0 + 3
    # PARAM_SET of a 16-char name (no NUL on the wire)
    gcs.send(gcs.tx.param_set_encode(1, 1, b"SAFE_IMU_FAULT_N", 17, md.MAV_PARAM_TYPE_REAL32))
    pv = gcs.of("PARAM_VALUE", tick(fw, gcs))
    assert [(m.param_id, m.param_value) for m in pv] == [("SAFE_IMU_FAULT_N", 17.0)]
    assert fw.get_param("SAFE_IMU_FAULT_N") == 17.0


def test_a_wrong_bucket_cannot_lend_its_first_char():
    """Within a letter's bucket char 0 is not compared; with buckets that are
    not twip_param_sort's the answer's char 0 is checked, so "AX" never
    resolves to "BX"."""
    t, _keep = make_table([b"AX", b"BX"])
    order = ffi.new("uint8_t[2]")
    first = ffi.new("uint8_t[27]")
    assert lib.twip_param_sort(t, 2, order, 2, first) == lib.TWIP_OK
    assert list(order) == [0, 1] and list(first)[:3] == [0, 1, 2]
    assert lib.twip_param_find_sorted(t, 2, order, first, b"AX") == 0
    assert lib.twip_param_find_sorted(t, 2, order, first, b"BX") == 1
    first[0], first[1] = 1, 2                  # 'A' now points at "BX"'s rank
    assert lib.twip_param_find_sorted(t, 2, order, first, b"AX") == -1
    assert lib.twip_param_find(t, 2, b"AX") == 0
