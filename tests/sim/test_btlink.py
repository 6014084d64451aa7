"""Tests of the Bluetooth link mock (hil_sim/btlink.py).

Expected values are computed here from the configuration (rates, latency
distribution, connection-event grid), not read back from the mock's internals.
"""
import math
import random

import numpy as np
import pytest
from scipy import stats as sps

from hil_sim.btlink import PRESETS, BleConfig, SppConfig, make_link


# ----------------------------------------------------------------- helpers
def _pattern(n, seed=0):
    return random.Random(seed).randbytes(n)


def _byte_times(chunks):
    """Per-byte delivery times from read_timed() chunks."""
    out = []
    for t0, t1, data in chunks:
        n = len(data)
        out.append(np.full(1, t0) if n == 1 else np.linspace(t0, t1, n))
    return np.concatenate(out) if out else np.zeros(0)


def _stream(link, rate_Bps, write_bytes, t_end, read_dt=0.001, src=None):
    """Offer write_bytes every write_bytes/rate_Bps seconds from the vehicle;
    the ground reads every read_dt. Returns (written, chunks)."""
    period = write_bytes / rate_Bps
    n_w = int(t_end / period)
    written = []
    chunks = []
    data = src if src is not None else _pattern(write_bytes * n_w)
    k_r = 0
    t_prev = [-math.inf]

    def poll(tr):
        got = link.ground.read_timed(tr)
        for t0, t1, _ in got:      # each byte is handed out by the first read at/after its time
            assert t_prev[0] < t0 <= t1 <= tr + 1e-9, (t_prev[0], t0, t1, tr)
        t_prev[0] = tr
        return got

    for i in range(n_w):
        t = i * period
        while k_r * read_dt <= t:
            chunks += poll(k_r * read_dt)
            k_r += 1
        piece = data[i * write_bytes:(i + 1) * write_bytes]
        link.vehicle.write(piece, t)
        written.append(piece)
    while k_r * read_dt <= t_end + 1.0:
        chunks += poll(k_r * read_dt)
        k_r += 1
    return b"".join(written), chunks


def _trunc_exp_cdf(x, m, xmax):
    x = np.clip(x, 0.0, xmax)
    return (1.0 - np.exp(-x / m)) / (1.0 - math.exp(-xmax / m))


# ----------------------------------------------------------------- configuration
def test_defaults_are_the_reference_figures():
    spp = make_link("spp").config
    assert (spp.baud, spp.bits_per_byte, spp.radio_Bps) == (115200, 10, 10000.0)
    assert spp.latency_base_s == 0.025 and spp.latency_jitter_max_s == 0.015
    assert spp.loss_prob == 0.0 and spp.corrupt_prob == 0.0 and spp.stall_rate_hz == 0.0
    assert spp.stall_min_s == 0.05 and spp.stall_max_s == 0.2
    assert spp.capacity_Bps == 10000.0                      # radio-limited (UART 11520 B/s)
    ble = make_link("ble").config
    assert ble.mtu == 23 and ble.payload_bytes == 20
    assert ble.conn_interval_s == 0.015 and ble.packets_per_event == 4
    assert (ble.stack_latency_min_s, ble.stack_latency_max_s) == (0.001, 0.003)
    assert ble.supervision_timeout_s == 4.0
    assert ble.capacity_Bps == pytest.approx(4 * 20 / 0.015)
    assert 0.0 <= ble.conn_phase_s < 0.015                  # resolved from the seed


@pytest.mark.parametrize("kind,preset,cap", [
    ("spp", "paper", 10000.0),
    ("spp", "hc05-57600", 5760.0),
    ("spp", "hc05-115200-softserial", 10000.0),
    ("spp", "hc06-921600", 10000.0),
    ("ble", "nus-mtu23-15ms", 80 / 0.015),
    ("ble", "nus-mtu247-15ms", 2 * 244 / 0.015),
    ("ble", "nus-zephyr-50ms", 80 / 0.05),
    ("ble", "nus-android-7.5ms", 6 * 20 / 0.0075),
])
def test_presets_capacity(kind, preset, cap):
    link = make_link(kind, preset=preset)
    assert link.config.preset == preset
    assert link.capacity_Bps == pytest.approx(cap)


def test_every_preset_is_tested():
    assert set(PRESETS["spp"]) == {"paper", "hc05-57600", "hc05-115200-softserial", "hc06-921600"}
    assert set(PRESETS["ble"]) == {"nus-mtu23-15ms", "nus-mtu247-15ms", "nus-zephyr-50ms",
                                   "nus-android-7.5ms"}


@pytest.mark.parametrize("kind,kw", [
    ("spp", dict(baud=0)), ("spp", dict(baud=115200.0)), ("spp", dict(baud=True)),
    ("spp", dict(bits_per_byte=8)), ("spp", dict(radio_Bps=0.0)),
    ("spp", dict(radio_Bps=float("nan"))), ("spp", dict(radio_Bps=float("inf"))),
    ("spp", dict(fifo_bytes=0)), ("spp", dict(latency_base_s=-0.001)),
    ("spp", dict(latency_jitter_mean_s=float("nan"))),
    ("spp", dict(latency_jitter_mean_s=0.005, latency_jitter_max_s=0.0)),
    ("spp", dict(loss_prob=1.0)), ("spp", dict(loss_prob=-0.1)), ("spp", dict(corrupt_prob=2.0)),
    ("spp", dict(stall_rate_hz=-1.0)), ("spp", dict(stall_min_s=0.3, stall_max_s=0.2)),
    ("spp", dict(stall_rate_hz=1.0, stall_min_s=0.0, stall_max_s=0.0)),
    ("spp", dict(mtu=23)),                                   # a BLE option on SPP
    ("ble", dict(mtu=22)), ("ble", dict(mtu=518)),
    ("ble", dict(conn_interval_s=0.005)), ("ble", dict(conn_interval_s=5.0)),
    ("ble", dict(conn_interval_s=0.016)),                    # not a multiple of 1.25 ms
    ("ble", dict(packets_per_event=0)),
    ("ble", dict(stack_latency_min_s=0.004, stack_latency_max_s=0.003)),
    ("ble", dict(stack_latency_max_s=0.02)),                 # >= the interval
    ("ble", dict(packing="bytes")), ("ble", dict(conn_phase_s=0.015)),
    ("ble", dict(supervision_timeout_s=0.05)),
    ("ble", dict(conn_interval_s=0.1, supervision_timeout_s=0.2)),
    ("ble", dict(disconnect_at=[(1.0, 0.0)])), ("ble", dict(disconnect_at=[(-1.0, 1.0)])),
    ("ble", dict(disconnect_at=[(1.0, 2.0), (2.5, 1.0)])), ("ble", dict(disconnect_at=[(1.0,)])),
    ("ble", dict(disconnect_at=5)), ("ble", dict(disconnect_flush=1)),
    ("ble", dict(baud=9600)),
])
def test_bad_configs_refused(kind, kw):
    with pytest.raises(ValueError):
        make_link(kind, **kw)


def test_bad_kind_preset_seed_refused():
    with pytest.raises(ValueError, match="kind"):
        make_link("wifi")
    with pytest.raises(ValueError, match="preset"):
        make_link("spp", preset="nus-mtu23-15ms")
    with pytest.raises(ValueError, match="seed"):
        make_link("spp", seed=1.5)


def test_configs_are_frozen_and_valid_values_accepted():
    c = SppConfig(baud=9600, bits_per_byte=11)
    assert c.capacity_Bps == pytest.approx(9600 / 11)
    with pytest.raises(Exception):
        c.baud = 1
    b = BleConfig(conn_interval_s=4.0, supervision_timeout_s=32.0,
                  disconnect_at=[(5.0, 1.0), (1.0, 2.0)])
    assert b.disconnect_at == ((1.0, 2.0), (5.0, 1.0))       # sorted, tuples


def test_time_must_not_go_backwards():
    link = make_link("spp")
    link.vehicle.write(b"abc", 1.0)
    link.vehicle.write(b"d", 1.0 - 1e-9)          # float noise is absorbed
    with pytest.raises(ValueError, match="backwards"):
        link.vehicle.write(b"e", 0.5)
    with pytest.raises(ValueError):
        link.ground.read(float("nan"))
    with pytest.raises(ValueError):
        link.ground.read(float("inf"))
    ble = make_link("ble")
    ble.ground.read(2.0)
    with pytest.raises(ValueError, match="backwards"):
        ble.vehicle.write(b"x", 1.0)             # same direction (vehicle -> ground)
    ble.ground.write(b"x", 1.0)                   # the other direction has its own clock


# ----------------------------------------------------------------- ideal
def test_ideal_is_immediate_and_in_order():
    link = make_link("ideal")
    assert link.ground.read(0.0) == b""
    link.vehicle.write(b"hello", 0.5)
    assert link.ground.read(0.5) == b"hello"
    assert link.ground.read(0.5) == b""
    link.vehicle.write(b"later", 0.55)
    assert link.ground.read(0.55) == b"later"
    link.ground.write(b"ab", 0.6)
    link.ground.write(b"cd", 0.6)
    assert link.vehicle.read(0.6) == b"abcd"
    assert link.ground.read(0.7) == b""


# ----------------------------------------------------------------- SPP
@pytest.mark.slow
@pytest.mark.parametrize("kw,rate", [
    ({}, 10000.0),                                    # radio-limited
    ({"baud": 57600}, 5760.0),                        # UART-limited, 8N1
    ({"baud": 9600, "bits_per_byte": 11}, 9600 / 11),  # 8E1
    ({"radio_Bps": 20000.0, "baud": 921600}, 20000.0),
])
def test_spp_saturated_throughput(kw, rate):
    link = make_link("spp", **kw)
    T = 20.0
    _, chunks = _stream(link, 2.0 * rate, 100, T, read_dt=0.002)
    bt = _byte_times(chunks)
    n = np.count_nonzero((bt >= 5.0) & (bt < 15.0))
    assert n / 10.0 == pytest.approx(rate, rel=0.02)
    s = link.stats()["vehicle_to_ground"]
    assert s["dropped"]["overflow"] > 0
    # what was accepted by the end of offering = drained at `rate` + at most a FIFO
    assert s["bytes_accepted"] <= rate * T + link.config.fifo_bytes + 100
    assert s["bytes_accepted"] >= rate * T + link.config.fifo_bytes - 200


def test_spp_sparse_write_timing_exact():
    link = make_link("spp", latency_jitter_mean_s=0.0)
    R, L = 10000.0, 0.025
    data = _pattern(200)
    link.vehicle.write(data, 1.0)
    t_first, t_last = 1.0 + 1 / R + L, 1.0 + 200 / R + L
    assert link.ground.read(t_first - 1e-6) == b""
    got = link.ground.read_timed(t_first + 49.5 / R)       # bytes 0..49 so far
    assert len(got) == 1 and got[0][2] == data[:50]
    assert got[0][0] == pytest.approx(t_first, abs=1e-12)
    assert got[0][1] == pytest.approx(t_first + 49 / R, abs=1e-12)
    rest = link.ground.read_timed(t_last)
    assert rest[0][2] == data[50:] and rest[0][1] == pytest.approx(t_last, abs=1e-12)
    lat = link.stats()["vehicle_to_ground"]["latency_s"]
    assert lat["count"] == 1 and lat["max"] == pytest.approx(200 / R + L)


def test_spp_latency_distribution():
    cfg = dict(latency_base_s=0.025, latency_jitter_mean_s=0.005, latency_jitter_max_s=0.015)
    link = make_link("spp", seed=3, **cfg)
    R = link.capacity_Bps
    n = 4000
    t_w = np.arange(n) * 0.1                    # gaps > max latency: no queueing
    deliveries = []
    for t in t_w:
        deliveries += link.ground.read_timed(t)
        link.vehicle.write(b"\x55", t)
    deliveries += link.ground.read_timed(t_w[-1] + 1.0)
    d = np.array([c[0] for c in deliveries])
    assert d.size == n
    jitter = d - t_w - 1.0 / R - 0.025
    assert jitter.min() >= -1e-9 and jitter.max() <= 0.015 + 1e-9
    ks = sps.kstest(jitter, lambda x: _trunc_exp_cdf(x, 0.005, 0.015))
    assert ks.pvalue > 1e-3
    # analytic moments of the truncated exponential
    m, M = 0.005, 0.015
    mean_j = m - M * math.exp(-M / m) / (1.0 - math.exp(-M / m))
    median_j = -m * math.log(1.0 - 0.5 * (1.0 - math.exp(-M / m)))
    lat = link.stats()["vehicle_to_ground"]["latency_s"]
    sd = math.sqrt(np.var(jitter) / n)
    assert lat["count"] == n
    assert lat["mean"] == pytest.approx(0.025 + 1 / R + mean_j, abs=4 * sd)
    assert lat["p50"] == pytest.approx(0.025 + 1 / R + median_j, abs=6 * sd)
    assert 0.025 <= lat["min"] and lat["max"] <= 0.040 + 1 / R + 1e-9
    # and the documented default figure: 25-40 ms, mean 29.21 ms
    assert 0.025 + mean_j == pytest.approx(0.02921, abs=5e-5)


def test_spp_flood_latency_is_fifo_over_rate():
    """Flooding fills the sender FIFO: latency -> fifo/rate + base (the HC-05 forum effect)."""
    link = make_link("spp", fifo_bytes=2000, latency_jitter_mean_s=0.0)
    _stream(link, 20000.0, 50, 10.0)
    lat = link.stats()["vehicle_to_ground"]["latency_s"]
    expect = 2000 / 10000.0 + 0.025             # 0.225 s
    assert lat["p50"] == pytest.approx(expect, abs=50 / 10000.0 + 1e-3)


def test_spp_order_and_content_preserved():
    link = make_link("spp", seed=5, fifo_bytes=1 << 20)
    rng = random.Random(1)
    t, written, got = 0.0, [], []
    for _ in range(3000):
        t += rng.expovariate(200.0)
        d = _pattern(rng.randint(1, 120), seed=rng.getrandbits(30))
        assert link.vehicle.write(d, t) == len(d)
        written.append(d)
        got.append(link.ground.read(t))
    got.append(link.ground.read(t + 100.0))
    assert b"".join(got) == b"".join(written)
    s = link.stats()["vehicle_to_ground"]
    assert s["bytes_delivered"] == s["bytes_offered"] == len(b"".join(written))


def test_spp_loss_rate_and_subsequence():
    p = 0.01
    link = make_link("spp", seed=11, loss_prob=p, fifo_bytes=1 << 20)
    src = _pattern(400_000, seed=2)
    written, chunks = _stream(link, 9000.0, 90, 400_000 / 9000.0, read_dt=0.01, src=src)
    got = b"".join(c[2] for c in chunks)
    N = len(written)
    lost = N - len(got)
    assert abs(lost - N * p) < 4 * math.sqrt(N * p * (1 - p))
    s = link.stats()["vehicle_to_ground"]
    assert s["dropped"]["loss"] == lost and s["bytes_corrupted"] == 0
    # survivors are an in-order subsequence of what was sent
    it = iter(written)
    assert all(b in it for b in got)


@pytest.mark.slow
def test_spp_loss_counts_across_tiny_writes():
    """The geometric skip carries over between writes: 1-byte writes see the same rate."""
    p = 0.02
    link = make_link("spp", seed=4, loss_prob=p, latency_jitter_mean_s=0.0)
    N = 60_000
    for i in range(N):
        link.vehicle.write(b"\x01", i * 2e-4)       # 5000 B/s < capacity
    got = link.ground.read(N * 2e-4 + 1.0)
    lost = N - len(got)
    assert abs(lost - N * p) < 4 * math.sqrt(N * p * (1 - p))


def test_spp_corruption_rate_and_count():
    p = 0.005
    link = make_link("spp", seed=12, corrupt_prob=p, fifo_bytes=1 << 20)
    src = _pattern(300_000, seed=3)
    written, chunks = _stream(link, 9000.0, 150, 300_000 / 9000.0, read_dt=0.01, src=src)
    got = b"".join(c[2] for c in chunks)
    assert len(got) == len(written)
    bad = int(np.count_nonzero(np.frombuffer(got, np.uint8) != np.frombuffer(written, np.uint8)))
    N = len(written)
    assert abs(bad - N * p) < 4 * math.sqrt(N * p * (1 - p))
    assert link.stats()["vehicle_to_ground"]["bytes_corrupted"] == bad   # every corruption changes the byte


def test_spp_fifo_accounting_exact():
    """The FIFO holds what has not yet passed the bottleneck (hand-computed)."""
    link = make_link("spp", fifo_bytes=1000)          # 10 000 B/s
    assert link.vehicle.write(bytes(1200), 0.0) == 1000
    # at 0.05 s, 500 bytes have left: room for 500 of 600
    assert link.vehicle.write(bytes(600), 0.05) == 500
    # at 0.0501 one more byte has left (departures at (j+1) x 0.1 ms)
    assert link.vehicle.write(bytes(5), 0.0501) == 1
    s = link.stats()["vehicle_to_ground"]
    assert s["dropped"]["overflow"] == 200 + 100 + 4
    assert s["bytes_accepted"] == 1501


@pytest.mark.parametrize("p", [0.3, 0.05])
def test_spp_high_rate_faults_are_independent_per_byte(p):
    link = make_link("spp", seed=13, corrupt_prob=p, fifo_bytes=1 << 20)
    written, chunks = _stream(link, 9000.0, 90, 5.0, read_dt=0.01)
    got = b"".join(c[2] for c in chunks)
    bad = np.frombuffer(got, np.uint8) != np.frombuffer(written, np.uint8)
    N = bad.size
    assert abs(bad.sum() - N * p) < 4 * math.sqrt(N * p * (1 - p))
    pairs = np.count_nonzero(bad[1:] & bad[:-1])          # independence: P(both) = p^2
    assert abs(pairs - (N - 1) * p * p) < 5 * math.sqrt((N - 1) * p * p)
    lossy = make_link("spp", seed=13, loss_prob=p, fifo_bytes=1 << 20)
    written, chunks = _stream(lossy, 9000.0, 90, 5.0, read_dt=0.01)
    lost = len(written) - sum(len(c[2]) for c in chunks)
    N = len(written)
    assert abs(lost - N * p) < 4 * math.sqrt(N * p * (1 - p))


def test_spp_loss_and_corruption_together():
    link = make_link("spp", seed=9, loss_prob=0.01, corrupt_prob=0.01, fifo_bytes=1 << 20)
    written, chunks = _stream(link, 9000.0, 90, 20.0, read_dt=0.01)
    got = b"".join(c[2] for c in chunks)
    s = link.stats()["vehicle_to_ground"]
    assert s["bytes_delivered"] == len(got) == len(written) - s["dropped"]["loss"]
    m = len(got)
    assert abs(s["bytes_corrupted"] - m * 0.01) < 4 * math.sqrt(m * 0.01 * 0.99)


@pytest.mark.slow
def test_spp_stalls():
    lam = 0.5
    link = make_link("spp", seed=21, stall_rate_hz=lam, latency_jitter_mean_s=0.0,
                     fifo_bytes=1 << 22)
    T = 200.0
    _, chunks = _stream(link, 12000.0, 120, T, read_dt=0.005)
    stalls = link.stalls_until(T)
    durs = np.array([e - s for s, e in stalls])
    assert durs.min() >= 0.05 and durs.max() <= 0.2
    # renewal process: mean cycle = 1/lam + mean duration
    n_exp = T / (1 / lam + 0.125)
    assert abs(len(stalls) - n_exp) < 5 * math.sqrt(n_exp)
    bt = _byte_times(chunks)
    R, L = 10000.0, 0.025
    assert np.all(np.diff(bt) >= 0)
    for s, e in stalls:                           # nothing comes out during a stall
        i = np.searchsorted(bt, s + L + 1e-9, side="right")
        assert i == bt.size or bt[i] >= e + L + 1 / R - 1e-9, (s, e)
    # the stream is saturated: delivered = rate x (time not stalled)
    t1, t2 = 10.0, 190.0
    stalled = sum(max(0.0, min(e + L, t2) - max(s + L, t1)) for s, e in stalls)
    n = np.count_nonzero((bt >= t1) & (bt < t2))
    assert n == pytest.approx(R * (t2 - t1 - stalled), rel=0.002)
    st = link.stats()                             # the link's clock is at the last read, T + 1
    upto = link.stalls_until(T + 1.0)
    assert st["stalls"] == len(upto)
    assert st["stall_time_s"] == pytest.approx(sum(min(e, T + 1.0) - s for s, e in upto), abs=1e-9)


def test_spp_stall_fills_fifo_and_overflows():
    link = make_link("spp", seed=2, stall_rate_hz=0.05, stall_min_s=0.2, stall_max_s=0.2,
                     fifo_bytes=1000, latency_jitter_mean_s=0.0)
    stalls = link.stalls_until(1000.0)
    s0 = stalls[0][0]
    # 5000 B/s (half capacity): no overflow except while stalled (0.2 s x 5000 = 1000 B queued)
    t, k = 0.0, 0
    while t < s0 + 1.0:
        link.vehicle.write(b"x" * 25, t)
        k += 1
        t = k * 0.005
    st = link.stats()["vehicle_to_ground"]
    # backlog at stall end would be 1000 B + what the first byte's slot leaves: at most one write over
    assert 0 <= st["dropped"]["overflow"] <= 25


# ----------------------------------------------------------------- BLE
def _event_grid(phase, ci, t0, t1):
    k0 = math.ceil((t0 - phase) / ci)
    return phase + ci * np.arange(k0, math.floor((t1 - phase) / ci) + 1)


@pytest.mark.slow
@pytest.mark.parametrize("kw", [{}, {"mtu": 247, "packets_per_event": 2},
                                {"conn_interval_s": 0.0075, "packets_per_event": 6},
                                {"conn_interval_s": 0.05}])
def test_ble_events_budget_and_throughput(kw):
    link = make_link("ble", seed=7, fifo_bytes=1 << 20, **kw)
    c = link.config
    budget = c.packets_per_event * c.payload_bytes
    T = 10.0
    written, chunks = _stream(link, 2.0 * c.capacity_Bps, 37, T, read_dt=0.0005)
    grid = _event_grid(c.conn_phase_s, c.conn_interval_s, -1.0, T + 2.0)
    assert np.allclose(grid[grid >= 0][:50], link.event_times(0.0, T + 2.0)[:50])
    times = np.array([ch[0] for ch in chunks])
    assert np.all(np.diff(times) > 0)                       # one chunk per event
    k = np.searchsorted(grid, times, side="right") - 1      # latest event <= delivery
    off = times - grid[k]
    assert off.min() >= 0.001 - 1e-9 and off.max() <= 0.003 + 1e-9
    sizes = np.array([len(ch[2]) for ch in chunks])
    assert sizes.max() <= budget
    sat = (times > 1.0) & (times < T - 1.0)
    assert np.all(sizes[sat] == budget)                      # saturated: full every event
    assert b"".join(ch[2] for ch in chunks) == written[:sum(sizes)]
    bt = times[sat]
    rate = sizes[sat].sum() / (len(bt) * c.conn_interval_s)
    assert rate == pytest.approx(c.capacity_Bps, rel=0.02)
    rest = link.ground.read_timed(T + 60.0)                 # drain the backlog
    sizes = np.concatenate([sizes, [len(ch[2]) for ch in rest]]).astype(int)
    s = link.stats()["vehicle_to_ground"]
    assert s["bytes_queued"] == 0
    assert s["packets"] == sum(-(-int(n) // c.payload_bytes) for n in sizes)


def test_ble_latency_uniform_over_interval():
    link = make_link("ble", seed=8)
    c = link.config
    ci = c.conn_interval_s
    rng = np.random.default_rng(0)
    n = 3000
    t_w = np.arange(n) * 0.06 + rng.uniform(0.0, 2 * ci, n)   # uniform phase, no queueing
    deliveries = []
    for t in t_w:
        deliveries += link.ground.read_timed(t)
        link.vehicle.write(b"\xaa", t)
    deliveries += link.ground.read_timed(t_w[-1] + 1.0)
    d = np.array([x[0] for x in deliveries])
    assert d.size == n
    grid = _event_grid(c.conn_phase_s, ci, 0.0, t_w[-1] + 1.0)
    e = grid[np.searchsorted(grid, t_w - 1e-12, side="left")]   # first event >= write
    wait = e - t_w
    stack = d - e
    assert wait.min() >= 0.0 and wait.max() < ci + 1e-9
    assert stack.min() >= 0.001 - 1e-9 and stack.max() <= 0.003 + 1e-9
    assert sps.kstest(wait / ci, "uniform").pvalue > 1e-3
    assert sps.kstest((stack - 0.001) / 0.002, "uniform").pvalue > 1e-3
    lat = link.stats()["vehicle_to_ground"]["latency_s"]
    assert lat["mean"] == pytest.approx(ci / 2 + 0.002, abs=4 * math.sqrt((ci**2 + 0.002**2) / 12 / n))


def test_ble_per_write_packing():
    link = make_link("ble", seed=1, packing="per_write", fifo_bytes=1 << 20)
    c = link.config
    T = 6.0
    written, chunks = _stream(link, 2 * c.capacity_Bps, 30, T, read_dt=0.001)
    sizes = np.array([len(ch[2]) for ch in chunks])
    times = np.array([ch[0] for ch in chunks])
    sat = (times > 1.0) & (times < T - 1.0)
    # 30 B writes need 2 notifications each: 2 writes (60 B) per 4-packet event
    assert np.all(sizes[sat] == 60)
    assert b"".join(ch[2] for ch in chunks) == written[:sizes.sum()]
    assert link.stats()["vehicle_to_ground"]["packets"] == 2 * (sizes.sum() // 30)
    stream = make_link("ble", seed=1, packing="stream", fifo_bytes=1 << 20)
    _, ch2 = _stream(stream, 2 * c.capacity_Bps, 30, T, read_dt=0.001)
    s2 = np.array([len(x[2]) for x in ch2])
    t2 = np.array([x[0] for x in ch2])
    assert np.all(s2[(t2 > 1.0) & (t2 < T - 1.0)] == 80)


def test_ble_order_both_directions():
    link = make_link("ble", seed=3, fifo_bytes=1 << 20)
    rng = random.Random(2)
    t, up, down, got_up, got_down = 0.0, [], [], [], []
    for _ in range(4000):
        t += rng.expovariate(300.0)
        a = _pattern(rng.randint(1, 40), rng.getrandbits(30))
        b = _pattern(rng.randint(0, 10), rng.getrandbits(30))
        link.vehicle.write(a, t)
        link.ground.write(b, t)
        up.append(a)
        down.append(b)
        got_up.append(link.ground.read(t))
        got_down.append(link.vehicle.read(t))
    got_up.append(link.ground.read(t + 60))
    got_down.append(link.vehicle.read(t + 60))
    assert b"".join(got_up) == b"".join(up)
    assert b"".join(got_down) == b"".join(down)


def test_ble_short_outage_only_delays():
    link = make_link("ble", seed=4, disconnect_at=[(1.0, 0.5)], fifo_bytes=1 << 20)
    c = link.config
    written, chunks = _stream(link, 2000.0, 10, 3.0, read_dt=0.001)
    times = np.array([x[0] for x in chunks])
    assert not np.any((times >= 1.0 + 0.003) & (times < 1.5))
    assert b"".join(x[2] for x in chunks) == written                  # nothing lost
    # events resume on the same grid (no disconnect, no new phase)
    grid = _event_grid(c.conn_phase_s, c.conn_interval_s, 1.5, 3.5)
    after = times[times >= 1.5]
    k = np.searchsorted(grid, after, side="right") - 1
    assert np.all((after - grid[k] >= 0.001 - 1e-9) & (after - grid[k] <= 0.003 + 1e-9))
    # the backlog built during the outage (1000 B) drains at 80 B per event
    assert max(len(x[2]) for x in chunks if x[0] >= 1.5) == 80
    st = link.stats()
    assert st["disconnects"] == 0 and st["vehicle_to_ground"]["bytes_dropped"] == 0


def test_ble_disconnect_flushes_and_refuses_then_reconnects():
    t0, dur, sup = 1.0, 6.0, 4.0
    link = make_link("ble", seed=5, disconnect_at=[(t0, dur)], supervision_timeout_s=sup,
                     fifo_bytes=1 << 20)
    c = link.config
    ci = c.conn_interval_s
    period = 0.01
    n_w = int(10.0 / period)
    got = []
    for i in range(n_w):
        t = i * period
        got += link.ground.read_timed(t)
        link.vehicle.write(bytes([i % 256]) * 10, t)
    got += link.ground.read_timed(12.0)
    times = np.array([x[0] for x in got])
    assert not np.any((times >= t0 + 0.003) & (times < t0 + dur))
    assert np.any(times >= t0 + dur)                                    # reconnected
    grid = _event_grid(c.conn_phase_s, ci, 0.0, t0)
    e_last = grid[grid < t0][-1]
    # every write after the last event before the outage, until the reconnection, is lost
    t_w = np.arange(n_w) * period
    lost_writes = np.count_nonzero((t_w > e_last + 1e-12) & (t_w < t0 + dur))
    s = link.stats()
    assert s["disconnects"] == 1
    v = s["vehicle_to_ground"]
    assert v["dropped"]["disconnect"] == 10 * lost_writes
    assert v["bytes_delivered"] == 10 * (n_w - lost_writes)
    # the refused writes were not accepted; the flushed ones were
    refused = np.count_nonzero((t_w >= t0 + sup) & (t_w < t0 + dur))
    assert v["bytes_accepted"] == 10 * (n_w - refused)
    # new connection: a fresh grid after t0 + dur (spacing ci)
    after = times[times >= t0 + dur]
    gaps = np.diff(after) - np.round(np.diff(after) / ci) * ci
    assert np.all(np.abs(gaps) <= 0.002 + 1e-9)


def test_ble_disconnect_keep_queue():
    link = make_link("ble", seed=6, disconnect_at=[(1.0, 5.0)], disconnect_flush=False,
                     fifo_bytes=1 << 20)
    written, chunks = _stream(link, 1000.0, 10, 8.0, read_dt=0.001)
    assert b"".join(x[2] for x in chunks) == written
    times = np.array([x[0] for x in chunks])
    assert not np.any((times >= 1.003) & (times < 6.0))
    st = link.stats()
    assert st["disconnects"] == 1 and st["vehicle_to_ground"]["bytes_dropped"] == 0
    # the 5 s of queued bytes (5000 B) drain at full events after reconnecting
    first = [len(x[2]) for x in chunks if x[0] >= 6.0][:20]
    assert first == [80] * 20


def test_ble_fifo_overflow():
    link = make_link("ble", seed=1, fifo_bytes=500)
    c = link.config
    T = 5.0
    _stream(link, 3 * c.capacity_Bps, 50, T)
    s = link.stats()["vehicle_to_ground"]
    # accepted = sent by the events up to T + at most a FIFO
    assert s["bytes_accepted"] == pytest.approx(c.capacity_Bps * T + 500, abs=80 + 50)
    assert s["bytes_offered"] == s["bytes_accepted"] + s["dropped"]["overflow"]


# ----------------------------------------------------------------- all kinds
def _traffic(link, seconds=20.0):
    rng = random.Random(0)
    out = {"v": [], "g": []}
    for k in range(int(seconds * 200)):
        t = k / 200.0
        out["v"] += link.vehicle.read_timed(t)
        link.vehicle.write(_pattern(rng.randint(0, 60), k), t)
        if k % 4 == 0:
            out["g"] += link.ground.read_timed(t)
            if k % 50 == 0:
                link.ground.write(_pattern(21, -k), t)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind,kw", [
    ("spp", {"preset": "hc05-115200-softserial"}), ("spp", {"preset": "hc05-57600"}),
    ("ble", {"disconnect_at": [(5.0, 4.5)]}), ("ble", {"packing": "per_write"}),
])
def test_determinism_per_seed(kind, kw):
    a = _traffic(make_link(kind, seed=42, **kw))
    b = _traffic(make_link(kind, seed=42, **kw))
    c = _traffic(make_link(kind, seed=43, **kw))
    assert a == b
    assert a != c


@pytest.mark.slow
@pytest.mark.parametrize("kind,kw", [
    ("ideal", {}), ("spp", {}), ("spp", {"preset": "hc05-115200-softserial"}),
    ("ble", {}), ("ble", {"disconnect_at": [(3.0, 5.0)]}),
    ("ble", {"disconnect_at": [(3.0, 5.0)], "disconnect_flush": False}),
])
def test_stats_conservation(kind, kw):
    link = make_link(kind, seed=1, **kw)
    _traffic(link, 15.0)
    s = link.stats()
    for d in ("vehicle_to_ground", "ground_to_vehicle"):
        x = s[d]
        assert x["bytes_offered"] == x["bytes_delivered"] + x["bytes_dropped"] + x["bytes_queued"]
        assert x["bytes_queued"] >= 0
        assert x["bytes_dropped"] == sum(x["dropped"].values())
        assert x["writes"] > 0
    assert s["kind"] == kind and s["seed"] == 1


def test_runner_pattern_at_10kBps_does_not_overflow():
    """The runner's pattern (vehicle read+write every 5 ms with ~10 KB/s, ground polling at
    50 Hz): no overflow drops on SPP or on BLE with MTU 247. Its cost is measured by the
    benchmark tools/bench/btlink_cost.py, not here."""
    frame, hb = bytes(range(50)), bytes(21)
    for kind in ("spp", "ble"):
        link = make_link(kind, seed=1, preset="nus-mtu247-15ms" if kind == "ble" else None)
        v, g = link.vehicle, link.ground
        got = 0
        for k in range(48 * 200):
            t = k * 0.005
            v.read(t)
            v.write(frame, t)
            if k % 4 == 0:
                got += len(g.read(t))
                if k % 200 == 0:
                    g.write(hb, t)
        st = link.stats()["vehicle_to_ground"]
        assert st["dropped"]["overflow"] == 0, kind
        assert got == st["bytes_delivered"] and got > 0.95 * 48 * 200 * len(frame), kind


# ----------------------------------------------------------------- MAVLink over the mock
@pytest.mark.slow
@pytest.mark.parametrize("kind,kw", [("spp", {}), ("ble", {}),
                                     ("spp", {"preset": "hc05-115200-softserial"})])
def test_mavlink_frames_cross_the_link(kind, kw):
    """pymavlink frames written at 50 Hz arrive decodable; on a faulty link the CRC
    rejects damaged frames and nothing that was not sent is ever decoded."""
    from pymavlink.dialects.v20 import common as mav
    tx = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    link = make_link(kind, seed=2, **kw)
    sent, frames, got = {}, [], []
    n = 1500
    for i in range(n):
        t = i * 0.02
        for b in link.ground.read(t):
            m = rx.parse_char(bytes([b]))
            if m is not None and m.get_type() == "ATTITUDE":
                got.append(m.time_boot_ms)
        msg = mav.MAVLink_attitude_message(i * 20, 0.1 * i, 0.2, 0.3, 0.0, 0.0, 0.0)
        buf = msg.pack(tx)
        sent[i * 20] = buf
        frames.append(buf)
        link.vehicle.write(buf, t)
    for b in link.ground.read(n * 0.02 + 1.0):
        m = rx.parse_char(bytes([b]))
        if m is not None and m.get_type() == "ATTITUDE":
            got.append(m.time_boot_ms)
    s = link.stats()["vehicle_to_ground"]
    assert got == sorted(got) and set(got) <= set(sent)
    if s["bytes_dropped"] == 0 and s["bytes_corrupted"] == 0:
        assert len(got) == n
    else:
        # a frame survives only if all its bytes do: at most (1-pl)^L (1-pc)^L of them
        L = len(frames[0])
        c = link.config
        p_ok = ((1 - c.loss_prob) * (1 - c.corrupt_prob)) ** L
        assert len(got) <= n * p_ok + 4 * math.sqrt(n * p_ok * (1 - p_ok))
        assert len(got) >= 0.5 * n * p_ok
