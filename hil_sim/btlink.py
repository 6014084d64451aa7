"""Bluetooth command-link mock: byte streams both ways in simulation time.

The vehicle's MAVLink byte stream reaches the ground station (phone, laptop)
over Bluetooth. This module carries those bytes between two endpoints with
the timing, throughput limits and faults of the real links, deterministic for
a seed, cheap enough to run every control tick::

    link = make_link("spp", seed=0)            # or "ble", "ideal"; preset=..., **overrides
    link.vehicle.write(tx_bytes, t_s)          # what the vehicle transmits at sim time t_s
    rx = link.vehicle.read(t_s)                # what has reached the vehicle by t_s, in order
    link.ground.write(data, t_s); link.ground.read(t_s)
    link.ground.read_timed(t_s)                # [(t_first_s, t_last_s, bytes), ...] with delivery times
    link.stats()                               # per direction counters, latency, throughput
    link.config                                # the resolved, validated configuration (frozen dataclass)

Time is simulation time in seconds. Calls that touch one direction (its
sender's ``write`` and its receiver's ``read``) must have non-decreasing
``t_s`` (1 us of float slack is absorbed; more raises ``ValueError``).
``write`` returns the number of bytes accepted into the sender's FIFO.
``read(t)`` returns every byte whose delivery time is <= t, in order.

Kinds
-----
``ideal``
    No delay, infinite bandwidth, no faults: bytes written at t are readable at t.

``spp`` -- Bluetooth Classic Serial Port Profile, HC-05/HC-06 class module
    (figures from the sources cited inline below):

    * **Throughput.** One bottleneck per direction at
      ``min(baud / bits_per_byte, radio_Bps)``. The module's TTL UART runs
      at ``baud`` (HC-05/06 accept 300..115200 bps [adriangin.wordpress.com
      2012/08/21/bluetooth-uart]; 8N1 = 10 bits per byte). The radio carries
      ``radio_Bps`` per direction: default 10 000 B/s, the full-duplex figure
      measured on an HC-06 (loopback ~10.8 KB/s, "~20 KB/s half-duplex or
      10 KB/s full-duplex" [hackaday.io project 21323 log]). Half-duplex
      sharing of the air time is not modelled; set ``radio_Bps=20000`` for a
      one-way stream. At the default 115200 baud the radio (10 000 B/s) is
      the bottleneck; at 57600 baud the UART (5 760 B/s) is.
    * **Sender FIFO.** ``fifo_bytes`` (default 1024, an assumption; the
      module's buffer size is not published) holds bytes that have not yet
      passed the bottleneck. Bytes that do not fit are dropped from the tail
      of the write, as a UART RX overrun would (counted as ``overflow``).
      Flooding fills it and latency grows to fifo/rate, the ~0.5 s
      button-to-LED latency seen between two HC-05s [forum.arduino.cc
      t/672492].
    * **Latency.** After passing the bottleneck, each write's bytes take a
      one-way latency ``L = latency_base_s + J``; ``J`` is an exponential of
      mean ``latency_jitter_mean_s`` truncated (not clipped: no atom) to
      ``[0, latency_jitter_max_s]``, drawn once per write. Defaults 25 ms +
      exp(5 ms) truncated at 15 ms give L in [25, 40] ms, Free2move's
      "~25-40 ms" SPP latency [F2M03 FAQ], mean 25 + 4.21 = 29.21 ms. So a
      sparse n-byte write is complete at ``t + n / rate + L``. Delivery is
      in order: a write is never delivered before the previous one, so under
      sustained load the effective latency drifts to the upper end.
    * **Loss and corruption** (default 0, the "paper" world): each byte that
      passed the bottleneck is lost with ``loss_prob`` (its slot stays
      empty); each surviving byte is corrupted with ``corrupt_prob`` (XOR
      with a uniform non-zero mask, as a UART framing error garbles a whole
      byte). Draws are geometric skips, so cost does not grow with traffic.
    * **Stalls** (default off): radio-level pauses that stop both directions'
      bottleneck; starts form a Poisson process of rate ``stall_rate_hz``
      over link-up time, durations uniform in ``[stall_min_s, stall_max_s]``
      (default 50-200 ms, the "occasional burst stalls" of section 8.1).
      Bytes keep queueing (and overflowing) meanwhile; bytes already past the
      bottleneck still arrive. ``link.stalls_until(t)`` lists them.
    * **Presets:** ``paper`` (default, no faults), ``hc05-57600`` (57600 baud,
      the benchmark's "best stable" rate [jmieses.com hc05-uart-rate-
      benchmark]; loss and corruption 0.03 % each, inside section 8.1's
      0.01-0.1 %; a stall every ~10 s), ``hc05-115200-softserial`` (115200
      baud through an Arduino SoftwareSerial, which "lost bytes"
      [forum.arduino.cc t/313573]; loss 0.5 % + corruption 0.5 % = the
      "up to ~1 %" of section 8.1; a stall every ~5 s), ``hc06-921600``
      (921600 baud UART, radio-limited at 10 000 B/s).

``ble`` -- BLE UART, Nordic UART Service (section 8.2):

    * **Packets.** Bytes are packed into notifications of ``mtu - 3`` payload
      bytes (ATT header 3 B): MTU 23 (the default ATT_MTU) -> 20 B, MTU 247
      -> 244 B [Nordic infocenter lib_ble_gatt; devzone 184273]. ``packing``
      ``"stream"`` (default) coalesces the queued bytes across writes, as a
      UART-to-BLE bridge does; ``"per_write"`` gives every write its own
      notifications (an app calling ``ble_nus_data_send`` per write), so a
      30-byte write takes two packets.
    * **Connection events** every ``conn_interval_s`` (default 15 ms, the iOS
      minimum; spec range 7.5 ms-4 s in units of 1.25 ms [Silicon Labs
      connection parameters guide]) at ``conn_phase_s + k * interval``
      (phase drawn from the seed unless given). At each event at most
      ``packets_per_event`` (default 4) notifications per direction are sent,
      made of bytes written at or before the event; they are delivered
      together at ``event + s``, ``s`` uniform in ``[stack_latency_min_s,
      stack_latency_max_s]`` (default 1-3 ms) per event and direction. So the
      one-way latency of a sparse byte is uniform in (0, interval] plus the
      stack time, and the capacity is ``packets_per_event * (mtu - 3) /
      interval`` per direction: 80 B / 15 ms = 5 333 B/s by default (the
      MP280B module's ~4 KB/s at 20 ms [MP280B user's guide] is 4 packets at
      20 ms). Link-layer retransmission means no loss and no corruption.
      Air time per packet is not checked: keep ``packets_per_event``
      physically feasible for the PHY.
    * **Sender FIFO** ``fifo_bytes`` (default 1024, assumption): overflow drops
      the tail of a write (``overflow``).
    * **Outages and disconnects**: ``disconnect_at=[(t0_s, duration_s), ...]``.
      No connection event happens in ``[t0, t0 + duration)``. An outage
      shorter than ``supervision_timeout_s`` (default 4 s, Zephyr's default
      [Nordic nRF Connect SDK guide part 3]) only delays data (the link layer
      retries; the FIFO may overflow). A longer one is a disconnect, declared
      at ``t0 + supervision_timeout_s``: with ``disconnect_flush=True``
      (default) the queued notifications are lost (counted as ``disconnect``)
      and writes are refused until the reconnection at ``t0 + duration``, as
      ``ble_nus_data_send`` fails with no connection; with
      ``disconnect_flush=False`` the app keeps its buffer (FIFO-limited) and
      sends it after reconnecting. The new connection's events start at a
      fresh random phase.
    * **Presets:** ``nus-mtu23-15ms`` (default), ``nus-mtu247-15ms`` (244 B x 2
      packets per 15 ms ~ 260 kbps [blefyi BLE throughput guide]),
      ``nus-zephyr-50ms`` (Zephyr's default central, 50 ms),
      ``nus-android-7.5ms`` (7.5 ms, 6 packets per event, best case).

Randomness: every random element (latency, loss, corruption, stalls, phases,
stack latency) has its own ``random.Random`` stream derived from the seed, so
switching one fault on does not change the others' draws, and the link's
behaviour does not depend on how often it is polled.
"""
from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

__all__ = ["SppConfig", "BleConfig", "IdealConfig", "Link", "Endpoint", "make_link",
           "PRESETS", "DEFAULT_PRESET"]

_INF = math.inf
#: calls may go back in time by this much (float noise) without error [s]
TIME_SLACK_S = 1e-6
#: float tolerance when comparing a delivery time with a read time [s]
_EPS_S = 1e-9
#: BLE connection interval unit (spec) [s]
BLE_CI_UNIT_S = 0.00125
#: ATT header of a notification [bytes]
ATT_HEADER_BYTES = 3


# ----------------------------------------------------------------- validation
def _num(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def _rng(name: str, v: Any, lo: float, hi: float, hi_open: bool = False) -> float:
    f = _num(name, v)
    if f < lo or f > hi or (hi_open and f >= hi):
        raise ValueError(f"{name} must be in [{lo}, {hi}{')' if hi_open else ']'}, got {v!r}")
    return f


# ----------------------------------------------------------------- configs
@dataclasses.dataclass(frozen=True)
class IdealConfig:
    """No delay, infinite bandwidth, no faults (tests, debugging)."""
    preset: str = "ideal"

    kind = "ideal"

    @property
    def capacity_Bps(self) -> float:
        return _INF


@dataclasses.dataclass(frozen=True)
class SppConfig:
    """Classic Bluetooth SPP (HC-05/HC-06 class); see the module docstring."""
    baud: int = 115200               #: module UART rate [bit/s]
    bits_per_byte: int = 10          #: UART frame: 8N1 = 10, 8E1/8N2 = 11, 8E2 = 12
    radio_Bps: float = 10000.0       #: radio throughput per direction, full duplex [B/s]
    fifo_bytes: int = 1024           #: sender buffer before the bottleneck [bytes]
    latency_base_s: float = 0.025    #: fixed one-way latency after the bottleneck [s]
    latency_jitter_mean_s: float = 0.005   #: scale of the exponential jitter [s] (0: none)
    latency_jitter_max_s: float = 0.015    #: truncation of the jitter [s]
    loss_prob: float = 0.0           #: per-byte loss probability
    corrupt_prob: float = 0.0        #: per-(surviving)-byte corruption probability
    stall_rate_hz: float = 0.0       #: stall starts per second of link-up time (0: none)
    stall_min_s: float = 0.05        #: shortest stall [s]
    stall_max_s: float = 0.2         #: longest stall [s]
    preset: str = "paper"

    kind = "spp"

    def __post_init__(self) -> None:
        _int("baud", self.baud, 300, 4_000_000)
        _int("bits_per_byte", self.bits_per_byte, 9, 12)
        r = _num("radio_Bps", self.radio_Bps)
        if r <= 0.0:
            raise ValueError(f"radio_Bps must be > 0, got {self.radio_Bps!r}")
        _int("fifo_bytes", self.fifo_bytes, 1, 1 << 30)
        _rng("latency_base_s", self.latency_base_s, 0.0, 10.0)
        _rng("latency_jitter_mean_s", self.latency_jitter_mean_s, 0.0, 10.0)
        _rng("latency_jitter_max_s", self.latency_jitter_max_s, 0.0, 10.0)
        if self.latency_jitter_mean_s > 0.0 and self.latency_jitter_max_s <= 0.0:
            raise ValueError("latency_jitter_max_s must be > 0 when latency_jitter_mean_s > 0")
        _rng("loss_prob", self.loss_prob, 0.0, 1.0, hi_open=True)
        _rng("corrupt_prob", self.corrupt_prob, 0.0, 1.0, hi_open=True)
        _rng("stall_rate_hz", self.stall_rate_hz, 0.0, 1000.0)
        lo = _rng("stall_min_s", self.stall_min_s, 0.0, 3600.0)
        hi = _rng("stall_max_s", self.stall_max_s, 0.0, 3600.0)
        if hi < lo:
            raise ValueError(f"stall_max_s ({hi}) must be >= stall_min_s ({lo})")
        if self.stall_rate_hz > 0.0 and hi <= 0.0:
            raise ValueError("stalls need stall_max_s > 0")

    @property
    def uart_Bps(self) -> float:
        return self.baud / self.bits_per_byte

    @property
    def capacity_Bps(self) -> float:
        """Per-direction byte rate of the bottleneck (UART or radio)."""
        return min(self.uart_Bps, float(self.radio_Bps))


@dataclasses.dataclass(frozen=True)
class BleConfig:
    """BLE UART (Nordic UART Service); see the module docstring."""
    mtu: int = 23                        #: negotiated ATT_MTU (23..517)
    conn_interval_s: float = 0.015       #: connection interval, 7.5 ms..4 s in 1.25 ms units
    packets_per_event: int = 4           #: notifications per direction per event
    stack_latency_min_s: float = 0.001   #: stack time after the event, low end [s]
    stack_latency_max_s: float = 0.003   #: high end [s]
    fifo_bytes: int = 1024               #: sender buffer [bytes]
    packing: str = "stream"              #: "stream" (coalesce writes) or "per_write"
    conn_phase_s: Optional[float] = None  #: first event time in [0, interval); None: from the seed
    supervision_timeout_s: float = 4.0   #: outage length that counts as a disconnect [s]
    disconnect_at: Tuple[Tuple[float, float], ...] = ()  #: outages (t0_s, duration_s)
    disconnect_flush: bool = True        #: a disconnect loses queued bytes and refuses writes
    preset: str = "nus-mtu23-15ms"

    kind = "ble"

    def __post_init__(self) -> None:
        _int("mtu", self.mtu, 23, 517)
        ci = _rng("conn_interval_s", self.conn_interval_s, 0.0075, 4.0)
        units = ci / BLE_CI_UNIT_S
        if abs(units - round(units)) > 1e-6:
            raise ValueError(f"conn_interval_s must be a multiple of 1.25 ms, got {ci!r}")
        _int("packets_per_event", self.packets_per_event, 1, 1000)
        lo = _rng("stack_latency_min_s", self.stack_latency_min_s, 0.0, 1.0)
        hi = _rng("stack_latency_max_s", self.stack_latency_max_s, 0.0, 1.0)
        if hi < lo:
            raise ValueError(f"stack_latency_max_s ({hi}) must be >= stack_latency_min_s ({lo})")
        if hi >= ci:
            raise ValueError("stack latency must stay below the connection interval")
        _int("fifo_bytes", self.fifo_bytes, 1, 1 << 30)
        if self.packing not in ("stream", "per_write"):
            raise ValueError(f"packing must be 'stream' or 'per_write', got {self.packing!r}")
        if self.conn_phase_s is not None:
            _rng("conn_phase_s", self.conn_phase_s, 0.0, ci, hi_open=True)
        sup = _rng("supervision_timeout_s", self.supervision_timeout_s, 0.1, 32.0)
        if sup <= 2.0 * ci:
            raise ValueError("supervision_timeout_s must exceed 2 x conn_interval_s (BLE spec)")
        if not isinstance(self.disconnect_flush, bool):
            raise ValueError(f"disconnect_flush must be a bool, got {self.disconnect_flush!r}")
        try:
            outs = [tuple(o) for o in self.disconnect_at]
        except TypeError:
            raise ValueError("disconnect_at must be a sequence of (t0_s, duration_s)") from None
        clean = []
        for o in outs:
            if len(o) != 2:
                raise ValueError(f"disconnect_at entries are (t0_s, duration_s), got {o!r}")
            t0 = _rng("disconnect_at t0_s", o[0], 0.0, 1e9)
            d = _num("disconnect_at duration_s", o[1])
            if d <= 0.0:
                raise ValueError(f"disconnect_at duration_s must be > 0, got {o[1]!r}")
            clean.append((t0, d))
        clean.sort()
        for (a0, ad), (b0, _) in zip(clean, clean[1:]):
            if b0 < a0 + ad:
                raise ValueError("disconnect_at outages overlap")
        object.__setattr__(self, "disconnect_at", tuple(clean))

    @property
    def payload_bytes(self) -> int:
        return self.mtu - ATT_HEADER_BYTES

    @property
    def capacity_Bps(self) -> float:
        return self.packets_per_event * self.payload_bytes / self.conn_interval_s


_CONFIG_CLASSES = {"ideal": IdealConfig, "spp": SppConfig, "ble": BleConfig}

#: named parameter sets per kind (overrides on top of the dataclass defaults)
PRESETS: Dict[str, Dict[str, Dict[str, Any]]] = {
    "ideal": {"ideal": {}},
    "spp": {
        "paper": {},
        "hc05-57600": dict(baud=57600, loss_prob=3e-4, corrupt_prob=3e-4, stall_rate_hz=0.1),
        "hc05-115200-softserial": dict(baud=115200, loss_prob=5e-3, corrupt_prob=5e-3,
                                       stall_rate_hz=0.2),
        "hc06-921600": dict(baud=921600),
    },
    "ble": {
        "nus-mtu23-15ms": {},
        "nus-mtu247-15ms": dict(mtu=247, packets_per_event=2),
        "nus-zephyr-50ms": dict(conn_interval_s=0.05),
        "nus-android-7.5ms": dict(conn_interval_s=0.0075, packets_per_event=6),
    },
}
DEFAULT_PRESET = {"ideal": "ideal", "spp": "paper", "ble": "nus-mtu23-15ms"}


# ----------------------------------------------------------------- directions
def _substream(seed: int, tag: str) -> random.Random:
    # str seeds go through SHA-512: stable across processes (unlike hash()).
    return random.Random(f"twip-btlink:{seed}:{tag}")


class _Direction:
    """One byte stream (sender -> receiver). Delivery queue of segments
    ``[t_first, dt, data, pos]``: byte i of data is delivered at t_first + i*dt."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._lazy = False              # True: _advance() must run before delivering
        self._t = -_INF                 # the direction's clock (last call time)
        self._out: deque = deque()
        self._head_t = _INF             # delivery time of the next undelivered byte
        self._last_deliv = -_INF        # delivery time of the last scheduled byte
        self.offered = 0
        self.accepted = 0
        self.delivered = 0
        self.drop_overflow = 0
        self.drop_loss = 0
        self.drop_disconnect = 0
        self.corrupted = 0
        self.writes = 0
        self.t_first_offer: Optional[float] = None
        self.t_last_deliv: Optional[float] = None
        self._lat: List[Tuple[float, float]] = []   # (t_complete, latency) per write

    # -- clock
    def _clock(self, t: float) -> float:
        if self._t <= t < _INF:
            self._t = t
            return t
        try:
            tf = float(t)
        except (TypeError, ValueError):
            tf = math.nan
        if isinstance(t, bool) or not math.isfinite(tf):
            raise ValueError(f"{self.name}: time must be a finite number of seconds, got {t!r}")
        if t >= self._t - TIME_SLACK_S:
            return self._t
        raise ValueError(f"{self.name}: time went backwards ({t!r} s after {self._t!r} s); "
                         "calls on one direction need non-decreasing sim time")

    def _offer(self, n: int, t: float) -> None:
        """Account an offered write of n > 0 bytes at time t."""
        if self.t_first_offer is None:
            self.t_first_offer = t
        self.offered += n

    # -- delivery
    def _push(self, t_first: float, dt: float, data: bytes) -> None:
        if not self._out:
            self._head_t = t_first
        self._out.append([t_first, dt, data, 0])
        self._last_deliv = t_first + dt * (len(data) - 1)

    def read(self, t_s: float) -> bytes:
        if self._t <= t_s < _INF:        # inlined _clock() fast path
            self._t = t = t_s
        else:
            t = self._clock(t_s)
        if self._lazy:
            self._advance(t)
        if t + _EPS_S < self._head_t:
            return b""
        res = self._pop(t)
        return res[0][2] if len(res) == 1 else b"".join([r[2] for r in res])

    def read_timed(self, t_s: float) -> List[Tuple[float, float, bytes]]:
        """Like read(), with delivery times: [(t_first_s, t_last_s, data)], the
        bytes of one entry delivered evenly spaced from t_first_s to t_last_s."""
        t = self._clock(t_s)
        if self._lazy:
            self._advance(t)
        if t + _EPS_S < self._head_t:
            return []
        return self._pop(t)

    def _pop(self, t: float):
        out = self._out
        res = []
        n_tot = 0
        te = t + _EPS_S
        while out:
            seg = out[0]
            t0, dt, data, pos = seg
            n = len(data)
            if t0 > te:
                break
            if dt > 0.0:
                k = int((te - t0) / dt) + 1      # bytes with t0 + i*dt <= t (te >= t0: floor)
                if k > n:
                    k = n
            else:
                k = n
            if k <= pos:
                break
            res.append((t0 + pos * dt, t0 + (k - 1) * dt, data[pos:k] if (pos or k < n) else data))
            n_tot += k - pos
            if k < n:
                seg[3] = k
                break
            out.popleft()
        if out:
            seg = out[0]
            self._head_t = seg[0] + seg[3] * seg[1]
        else:
            self._head_t = _INF
        if n_tot:
            self.delivered += n_tot
            self.t_last_deliv = res[-1][1]
        return res

    def _advance(self, t: float) -> None:       # overridden by kinds with lazy events
        pass

    # -- stats
    def queued_bytes(self) -> int:
        """Accepted bytes not yet delivered, lost or flushed."""
        return self.accepted - self.delivered - self.drop_loss - self._dropped_after_accept()

    def _dropped_after_accept(self) -> int:
        return 0

    def stats(self) -> Dict[str, Any]:
        lat = [l for tc, l in self._lat if tc <= self._t + _EPS_S]
        if lat:
            a = np.asarray(lat)
            p50, p95 = np.percentile(a, [50.0, 95.0])
            lat_d = {"count": len(lat), "mean": float(a.mean()), "p50": float(p50),
                     "p95": float(p95), "max": float(a.max()), "min": float(a.min())}
        else:
            lat_d = {"count": 0, "mean": math.nan, "p50": math.nan, "p95": math.nan,
                     "max": math.nan, "min": math.nan}
        span = (self._t - self.t_first_offer) if self.t_first_offer is not None else 0.0
        dropped = {"overflow": self.drop_overflow, "loss": self.drop_loss,
                   "disconnect": self.drop_disconnect}
        return {
            "bytes_offered": self.offered,
            "bytes_accepted": self.accepted,
            "bytes_delivered": self.delivered,
            "bytes_dropped": sum(dropped.values()),
            "dropped": dropped,
            "bytes_corrupted": self.corrupted,
            "bytes_queued": self.queued_bytes(),
            "writes": self.writes,
            "latency_s": lat_d,
            "throughput_Bps": (self.delivered / span) if span > 0.0 else 0.0,
        }


class _IdealDirection(_Direction):
    def write(self, data: bytes, t_s: float) -> int:
        t = self._clock(t_s)
        n = len(data)
        if not n:
            return 0
        self._offer(n, t)
        self.accepted += n
        self.writes += 1
        self._push(t, 0.0, bytes(data))
        self._lat.append((t, 0.0))
        return n


class _StallTimeline:
    """Radio-level stalls shared by both SPP directions, generated lazily
    (renewal process: exponential link-up gaps of mean 1/rate, uniform durations)."""

    def __init__(self, cfg: SppConfig, rng: random.Random) -> None:
        self._rate = float(cfg.stall_rate_hz)
        self._lo = float(cfg.stall_min_s)
        self._hi = float(cfg.stall_max_s)
        self._rng = rng
        self.stalls: List[Tuple[float, float]] = []
        self._gen_t = 0.0   # end of the last generated stall

    def _extend(self, t: float) -> None:
        """Generate stalls until one starts after t."""
        while not self.stalls or self.stalls[-1][0] <= t:
            s = self._gen_t + self._rng.expovariate(self._rate)
            e = s + self._rng.uniform(self._lo, self._hi)
            self.stalls.append((s, e))
            self._gen_t = e

    def serve(self, start: float, n: int, dt: float) -> Tuple[List[Tuple[float, int]], float]:
        """Departure pieces for n bytes served back to back from ``start`` at one
        byte per dt, pausing in stalls: [(t_base, count)], byte j of a piece
        departs at t_base + (j+1)*dt. Returns (pieces, time the server frees)."""
        pieces: List[Tuple[float, int]] = []
        t = start
        i = self._first_ending_after(t)
        while n > 0:
            self._extend(t + n * dt)
            s, e = self.stalls[i]
            if e <= t:
                i += 1
                continue
            if s <= t:
                t = e
                i += 1
                continue
            room = int((s - t) / dt + 1e-9)     # bytes departing at or before s
            if room >= n:
                pieces.append((t, n))
                t += n * dt
                n = 0
            else:
                if room > 0:
                    pieces.append((t, room))
                    n -= room
                t = e
                i += 1
        return pieces, t

    def _first_ending_after(self, t: float) -> int:
        st = self.stalls
        lo, hi = 0, len(st)
        while lo < hi:
            mid = (lo + hi) // 2
            if st[mid][1] <= t:
                lo = mid + 1
            else:
                hi = mid
        return lo


class _SppDirection(_Direction):
    def __init__(self, name: str, cfg: SppConfig, seed: int,
                 stalls: Optional[_StallTimeline]) -> None:
        super().__init__(name)
        self._dt = 1.0 / cfg.capacity_Bps
        self._fifo = cfg.fifo_bytes
        self._base = float(cfg.latency_base_s)
        jm, jx = float(cfg.latency_jitter_mean_s), float(cfg.latency_jitter_max_s)
        self._jmean = jm if (jm > 0.0 and jx > 0.0) else 0.0
        # truncated exponential by inverse CDF: J = -m ln(1 - U (1 - exp(-max/m)))
        self._jfrac = -math.expm1(-jx / jm) if self._jmean else 0.0
        self._lat_rng = _substream(seed, name + ":latency")
        self._p_loss = float(cfg.loss_prob)
        self._p_corr = float(cfg.corrupt_prob)
        self._loss_rng = _substream(seed, name + ":loss")
        self._corr_rng = _substream(seed, name + ":corrupt")
        self._loss_l1p = math.log1p(-self._p_loss) if self._p_loss else 0.0
        self._corr_l1p = math.log1p(-self._p_corr) if self._p_corr else 0.0
        self._loss_cd = self._geo(self._loss_rng, self._loss_l1p)
        self._corr_cd = self._geo(self._corr_rng, self._corr_l1p)
        self._stalls = stalls
        self._busy_until = -_INF
        self._dep: deque = deque()      # departure pieces (t_base, count) not fully departed
        self._in_server = 0              # bytes in the pieces of _dep

    @staticmethod
    def _geo(rng: random.Random, l1p: float) -> float:
        """Bytes before the next event (geometric), or inf when p = 0."""
        if l1p == 0.0:
            return _INF
        return float(int(math.log(1.0 - rng.random()) / l1p))

    def _backlog(self, t: float) -> int:
        dep, dt = self._dep, self._dt
        while dep:
            tb, c = dep[0]
            if tb + c * dt <= t + _EPS_S:
                dep.popleft()
                self._in_server -= c
            else:
                gone = int((t + _EPS_S - tb) / dt) if t > tb else 0
                return self._in_server - gone
        return 0

    def write(self, data: bytes, t_s: float) -> int:
        t = self._clock(t_s)
        n = len(data)
        if not n:
            return 0
        self._offer(n, t)
        room = self._fifo - self._backlog(t)
        if n > room:
            self.drop_overflow += n - max(room, 0)
            n = max(room, 0)
            if not n:
                return 0
            data = data[:n]
        data = bytes(data)
        self.accepted += n
        self.writes += 1
        dt = self._dt
        start = t if t > self._busy_until else self._busy_until
        if self._stalls is None:
            pieces = [(start, n)]
            self._busy_until = start + n * dt
        else:
            pieces, self._busy_until = self._stalls.serve(start, n, dt)
        self._dep.extend(pieces)
        self._in_server += n
        # one-way latency of this write, order-preserving
        lat = self._base
        if self._jmean:
            lat += -self._jmean * math.log1p(-self._lat_rng.random() * self._jfrac)
        first_dep = pieces[0][0] + dt
        if first_dep + lat < self._last_deliv:
            lat = self._last_deliv - first_dep
        # loss and corruption (geometric skips)
        lost: List[int] = []
        if self._loss_cd < n:
            pos, cd = 0, self._loss_cd
            while cd < n - pos:
                idx = pos + int(cd)
                lost.append(idx)
                pos = idx + 1
                cd = self._geo(self._loss_rng, self._loss_l1p)
            self._loss_cd = cd - (n - pos)
            self.drop_loss += len(lost)
        else:
            self._loss_cd -= n
        m = n - len(lost)
        if self._corr_cd < m:
            buf = bytearray(data)
            pos, cd = 0, self._corr_cd
            lost_set = set(lost)
            surv = [i for i in range(n) if i not in lost_set] if lost else None
            while cd < m - pos:
                s_idx = pos + int(cd)
                idx = surv[s_idx] if surv is not None else s_idx
                buf[idx] ^= self._corr_rng.randrange(1, 256)
                self.corrupted += 1
                pos = s_idx + 1
                cd = self._geo(self._corr_rng, self._corr_l1p)
            self._corr_cd = cd - (m - pos)
            data = bytes(buf)
        else:
            self._corr_cd -= m
        # delivery segments: departure pieces split around lost bytes
        if len(pieces) == 1 and not lost:
            self._push(first_dep + lat, dt, data)
        else:
            runs = []
            a = 0
            for idx in lost:
                if idx > a:
                    runs.append((a, idx))
                a = idx + 1
            if a < n:
                runs.append((a, n))
            off = 0
            ri = 0
            for tb, c in pieces:
                p0, p1 = off, off + c
                while ri < len(runs) and runs[ri][0] < p1:
                    r0, r1 = runs[ri]
                    s0, s1 = max(r0, p0), min(r1, p1)
                    if s0 < s1:
                        self._push(tb + (s0 - p0 + 1) * dt + lat, dt, data[s0:s1])
                    if r1 <= p1:
                        ri += 1
                    else:
                        break
                off = p1
        if m:
            self._lat.append((self._last_deliv, self._last_deliv - t))
        return n


class _BleClock:
    """Connection-event timeline shared by both BLE directions."""

    def __init__(self, cfg: BleConfig, rng: random.Random) -> None:
        self.ci = float(cfg.conn_interval_s)
        sup = float(cfg.supervision_timeout_s)
        self.phase0 = float(cfg.conn_phase_s) if cfg.conn_phase_s is not None else rng.uniform(0.0, self.ci)
        self.outages = [(t0, t0 + d) for t0, d in cfg.disconnect_at]
        self.epochs: List[Tuple[float, float]] = [(-_INF, self.phase0)]   # (start, anchor)
        #: disconnects: (declared_at, reconnect_at)
        self.disconnects: List[Tuple[float, float]] = []
        for t0, t1 in self.outages:
            if t1 - t0 >= sup:
                self.disconnects.append((t0 + sup, t1))
                self.epochs.append((t1, t1 + rng.uniform(0.0, self.ci)))

    def event_at_or_after(self, t: float) -> float:
        ci = self.ci
        while True:
            for a, b in self.outages:
                if a <= t < b:
                    t = b
            anchor = self.phase0
            for start, anc in self.epochs:
                if start <= t:
                    anchor = anc
                else:
                    break
            k = math.ceil((t - anchor) / ci - 1e-9)
            e = anchor + k * ci
            if e < t:       # float guard
                e += ci
            for a, b in self.outages:
                if a <= e < b:
                    t = b
                    break
            else:
                return e

    def events(self, t0: float, t1: float) -> List[float]:
        """Connection event times in [t0, t1]."""
        out = []
        e = self.event_at_or_after(t0)
        while e <= t1:
            out.append(e)
            e = self.event_at_or_after(e + 1e-6)
        return out

    def disconnected_at(self, t: float) -> bool:
        for f, r in self.disconnects:
            if f <= t < r:
                return True
        return False


class _BleDirection(_Direction):
    def __init__(self, name: str, cfg: BleConfig, seed: int, clock: _BleClock) -> None:
        super().__init__(name)
        self._cfg = cfg
        self._clk = clock
        self._payload = cfg.payload_bytes
        self._ppe = cfg.packets_per_event
        self._stream = cfg.packing == "stream"
        self._fifo = cfg.fifo_bytes
        self._flush = cfg.disconnect_flush
        self._smin = float(cfg.stack_latency_min_s)
        self._smax = float(cfg.stack_latency_max_s)
        self._srng = _substream(seed, name + ":stack")
        self._q: deque = deque()        # [arrival_t, data, pos]
        self._queued = 0
        self._next_ev = _INF            # next event to serve (valid while _q is non-empty)
        self._last_ev = -_INF
        self._flushes = [f for f, _ in clock.disconnects] if self._flush else []
        self._flush_i = 0
        self._next_flush = self._flushes[0] if self._flushes else _INF
        self.flushed = 0
        self.packets = 0
        self.events_used = 0
        self._lazy = True

    def _dropped_after_accept(self) -> int:
        return self.flushed

    def _advance(self, t: float) -> None:
        te = t + _EPS_S
        while True:
            nf = self._next_flush
            if self._q and self._next_ev <= te and self._next_ev < nf:
                self._serve(self._next_ev)
                continue
            if nf <= te:
                if self._queued:
                    self.flushed += self._queued
                    self.drop_disconnect += self._queued
                    self._q.clear()
                    self._queued = 0
                self._flush_i += 1
                self._next_flush = (self._flushes[self._flush_i]
                                    if self._flush_i < len(self._flushes) else _INF)
                continue
            return

    def _serve(self, e: float) -> None:
        q, payload = self._q, self._payload
        budget = self._ppe
        parts = []
        done = []
        nbytes = 0
        if self._stream:
            cap = budget * payload
            while q and nbytes < cap and q[0][0] <= e + _EPS_S:
                item = q[0]
                data, pos = item[1], item[2]
                take = min(len(data) - pos, cap - nbytes)
                parts.append(data[pos:pos + take])
                nbytes += take
                if pos + take == len(data):
                    done.append(item[0])
                    q.popleft()
                else:
                    item[2] = pos + take
            self.packets += -(-nbytes // payload)
        else:
            while q and budget and q[0][0] <= e + _EPS_S:
                item = q[0]
                data, pos = item[1], item[2]
                take = min(len(data) - pos, budget * payload)
                pk = -(-take // payload)
                budget -= pk
                self.packets += pk
                parts.append(data[pos:pos + take])
                nbytes += take
                if pos + take == len(data):
                    done.append(item[0])
                    q.popleft()
                else:
                    item[2] = pos + take
        self._last_ev = e
        if q:
            self._next_ev = self._clk.event_at_or_after(max(e + 1e-6, q[0][0]))
        else:
            self._next_ev = _INF
        if not nbytes:
            return
        self.events_used += 1
        self._queued -= nbytes
        d = e + (self._srng.uniform(self._smin, self._smax) if self._smax > 0.0 else 0.0)
        if d < self._last_deliv:
            d = self._last_deliv
        self._push(d, 0.0, b"".join(parts))
        for ta in done:
            self._lat.append((d, d - ta))

    def write(self, data: bytes, t_s: float) -> int:
        t = self._clock(t_s)
        self._advance(t)
        n = len(data)
        if not n:
            return 0
        self._offer(n, t)
        if self._flush and self._clk.disconnects and self._clk.disconnected_at(t):
            self.drop_disconnect += n
            return 0
        room = self._fifo - self._queued
        if n > room:
            self.drop_overflow += n - max(room, 0)
            n = max(room, 0)
            if not n:
                return 0
            data = data[:n]
        self.accepted += n
        self.writes += 1
        if not self._q:
            self._next_ev = self._clk.event_at_or_after(max(t, self._last_ev + 1e-6))
        self._q.append([t, bytes(data), 0])
        self._queued += n
        return n


# ----------------------------------------------------------------- link
class Endpoint:
    """One side of the link: ``write(data, t_s) -> accepted``, ``read(t_s) -> bytes``,
    ``read_timed(t_s) -> [(t_first_s, t_last_s, bytes)]``."""

    __slots__ = ("name", "write", "read", "read_timed")

    def __init__(self, name: str, tx: _Direction, rx: _Direction) -> None:
        self.name = name
        self.write = tx.write           # bound methods: no extra call layer per tick
        self.read = rx.read
        self.read_timed = rx.read_timed

    def __repr__(self) -> str:
        return f"<btlink endpoint {self.name}>"


class Link:
    """A mocked Bluetooth link; build it with :func:`make_link`."""

    def __init__(self, config: Any, seed: int) -> None:
        self.seed = seed
        kind = config.kind
        self._stalls: Optional[_StallTimeline] = None
        self._bleclk: Optional[_BleClock] = None
        if kind == "ideal":
            v2g: _Direction = _IdealDirection("vehicle_to_ground")
            g2v: _Direction = _IdealDirection("ground_to_vehicle")
        elif kind == "spp":
            if config.stall_rate_hz > 0.0:
                self._stalls = _StallTimeline(config, _substream(seed, "stalls"))
            v2g = _SppDirection("vehicle_to_ground", config, seed, self._stalls)
            g2v = _SppDirection("ground_to_vehicle", config, seed, self._stalls)
        else:
            self._bleclk = _BleClock(config, _substream(seed, "ble-phase"))
            config = dataclasses.replace(config, conn_phase_s=self._bleclk.phase0)
            v2g = _BleDirection("vehicle_to_ground", config, seed, self._bleclk)
            g2v = _BleDirection("ground_to_vehicle", config, seed, self._bleclk)
        self.config = config
        self.kind = kind
        self._v2g, self._g2v = v2g, g2v
        self.vehicle = Endpoint("vehicle", v2g, g2v)
        self.ground = Endpoint("ground", g2v, v2g)

    @property
    def capacity_Bps(self) -> float:
        """Configured byte rate per direction."""
        return self.config.capacity_Bps

    def stalls_until(self, t_s: float) -> List[Tuple[float, float]]:
        """SPP: the stalls (start_s, end_s) that start at or before t_s."""
        if self._stalls is None:
            return []
        self._stalls._extend(t_s)
        return [s for s in self._stalls.stalls if s[0] <= t_s]

    def event_times(self, t0_s: float, t1_s: float) -> List[float]:
        """BLE: connection event times in [t0_s, t1_s]."""
        if self._bleclk is None:
            raise ValueError("event_times() is for BLE links")
        return self._bleclk.events(t0_s, t1_s)

    def stats(self) -> Dict[str, Any]:
        s: Dict[str, Any] = {"kind": self.kind, "preset": self.config.preset, "seed": self.seed,
                             "capacity_Bps": self.capacity_Bps,
                             "vehicle_to_ground": self._v2g.stats(),
                             "ground_to_vehicle": self._g2v.stats()}
        now = max(self._v2g._t, self._g2v._t)
        if self.kind == "spp":
            st = self.stalls_until(now) if self._stalls is not None and now > -_INF else []
            s["stalls"] = len(st)
            s["stall_time_s"] = float(sum(min(e, now) - a for a, e in st))
        elif self.kind == "ble":
            s["disconnects"] = sum(1 for f, _ in self._bleclk.disconnects if f <= now)
            for d in (self._v2g, self._g2v):
                s[d.name]["packets"] = d.packets
                s[d.name]["events_used"] = d.events_used
        return s

    def __repr__(self) -> str:
        return f"<btlink {self.kind} preset={self.config.preset!r} seed={self.seed}>"


def make_link(kind: str, seed: Optional[int] = 0, preset: Optional[str] = None,
              **overrides: Any) -> Link:
    """Build a link. ``kind``: "spp", "ble" or "ideal"; ``preset``: a name from
    ``PRESETS[kind]`` (default ``DEFAULT_PRESET[kind]``); ``overrides``: config
    fields (see SppConfig / BleConfig). ``seed=None`` draws a fresh seed,
    recorded in ``link.seed``. Raises ValueError on anything invalid."""
    if kind not in _CONFIG_CLASSES:
        raise ValueError(f"unknown link kind {kind!r}; choose from {sorted(_CONFIG_CLASSES)}")
    if seed is None:
        seed = random.SystemRandom().randrange(1 << 31)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an int or None, got {seed!r}")
    if preset is None:
        preset = DEFAULT_PRESET[kind]
    if preset not in PRESETS[kind]:
        raise ValueError(f"unknown {kind} preset {preset!r}; choose from {sorted(PRESETS[kind])}")
    cls = _CONFIG_CLASSES[kind]
    names = {f.name for f in dataclasses.fields(cls)} - {"preset"}
    bad = sorted(set(overrides) - names)
    if bad:
        raise ValueError(f"unknown {kind} link option(s) {bad}; valid: {sorted(names)}")
    params = dict(PRESETS[kind][preset])
    params.update(overrides)
    return Link(cls(preset=preset, **params), seed)
