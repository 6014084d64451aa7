"""Fault injection: parsing ``--fault`` specs and the run's fault schedule.

Syntax (times in seconds of the run clock: t = 0 is the release, the
trajectory's start; ``T`` >= 0, ``D`` > 0)::

    uwb-dropout@T+D               no UWB range at all for D s from T
    uwb-nlos@T+D:BIAS[:ANCHOR]    anchor ANCHOR (default 0) reads BIAS m long (> 0) for D s
    push@T:IMPULSE                a horizontal shove of IMPULSE N s (forward > 0) at the body CoM
    imu-stuck@T+D                 the MPU-6050 data registers freeze for D s
    encoder-glitch@T[:WHEEL]      one-sample jump of a counter (left|right|both, default left)
    link-loss@T+D                 the command link passes nothing, both ways, for D s
    tick-stall@T+D                the board delivers the same tick number for D s (then the
                                  counter's true value: it kept counting)
    tick-jump@T:N                 the board's tick counter jumps by N ticks (an integer;
                                  negative: set back)
    link-garbage@T+D:BYTES_PER_S  a second transmitter on the ground side of the command
                                  link sends random bytes at BYTES_PER_S (> 0) for D s,
                                  between the ground station's frames (seeded by the run)

Several faults may be given; all are deterministic (the noise of the run comes
from its seed, the faults from their specs). An instantaneous fault (push,
encoder-glitch, tick-jump) acts on the first control tick at or after T.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Iterable, List, Optional, Sequence, Tuple

FAULT_KINDS = ("uwb-dropout", "uwb-nlos", "push", "imu-stuck", "encoder-glitch", "link-loss",
               "tick-stall", "tick-jump", "link-garbage")
SPAN_KINDS = ("uwb-dropout", "uwb-nlos", "imu-stuck", "link-loss", "tick-stall", "link-garbage")
INSTANT_KINDS = ("push", "encoder-glitch", "tick-jump")
#: the faults of the board's tick counter (docs/firmware.md, "Time: the tick policy")
TICK_KINDS = ("tick-stall", "tick-jump")
#: the largest |N| of a tick-jump (the counter is 32 bits)
TICK_JUMP_MAX = 2 ** 32 - 1
WHEELS = ("left", "right", "both")
SYNTAX = {
    "uwb-dropout": "uwb-dropout@T+D",
    "uwb-nlos": "uwb-nlos@T+D:BIAS[:ANCHOR]",
    "push": "push@T:IMPULSE",
    "imu-stuck": "imu-stuck@T+D",
    "encoder-glitch": "encoder-glitch@T[:WHEEL]",
    "link-loss": "link-loss@T+D",
    "tick-stall": "tick-stall@T+D",
    "tick-jump": "tick-jump@T:N",
    "link-garbage": "link-garbage@T+D:BYTES_PER_S",
}
#: the highest BYTES_PER_S of a link-garbage (well above any mocked link's capacity)
LINK_GARBAGE_MAX_BPS = 1.0e6
#: a displayed span for instantaneous faults in the plot [s]
INSTANT_SPAN_S = 0.05


class FaultSpecError(ValueError):
    """A malformed ``--fault`` spec (the message names the expected syntax)."""


@dataclass(frozen=True)
class Fault:
    kind: str
    t_s: float                  #: start [s of the run clock]
    duration_s: float = 0.0     #: 0 for instantaneous faults
    bias_m: float = 0.0         #: uwb-nlos
    anchor: int = 0             #: uwb-nlos
    impulse_ns: float = 0.0     #: push [N s], forward > 0
    wheel: str = "left"         #: encoder-glitch
    ticks: int = 0              #: tick-jump: how many ticks the counter jumps (negative: back)
    rate_Bps: float = 0.0       #: link-garbage: random bytes per second
    spec: str = ""

    @property
    def t_end_s(self) -> float:
        return self.t_s + self.duration_s

    def active(self, t_s: float) -> bool:
        """True while a span fault acts: T <= t < T + D."""
        return self.t_s <= t_s < self.t_end_s

    def as_dict(self) -> dict:
        d = {"kind": self.kind, "spec": self.spec, "t_s": self.t_s, "t_end_s": self.t_end_s}
        if self.kind in SPAN_KINDS:
            d["duration_s"] = self.duration_s
        if self.kind == "uwb-nlos":
            d.update(bias_m=self.bias_m, anchor=self.anchor)
        if self.kind == "push":
            d["impulse_ns"] = self.impulse_ns
        if self.kind == "encoder-glitch":
            d["wheel"] = self.wheel
        if self.kind == "tick-jump":
            d["ticks"] = self.ticks
        if self.kind == "link-garbage":
            d["bytes_per_s"] = self.rate_Bps
        return d


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _num(kind: str, what: str, text: str) -> float:
    if not re.fullmatch(_NUM, text.strip()):
        raise FaultSpecError(f"fault {kind}: {what} {text!r} is not a number "
                             f"(syntax: {SYNTAX[kind]})")
    x = float(text)
    if not math.isfinite(x):
        raise FaultSpecError(f"fault {kind}: {what} must be finite")
    return x


def parse_fault(spec: str, n_anchors: int = 4) -> Fault:
    """Parse one spec, e.g. ``"uwb-nlos@10+20:0.5:2"``; FaultSpecError if malformed."""
    if not isinstance(spec, str):
        raise FaultSpecError(f"fault spec must be a string, got {spec!r}")
    text = spec.strip()
    kind, at, rest = text.partition("@")
    kind = kind.strip().lower()
    if kind not in FAULT_KINDS:
        raise FaultSpecError(f"unknown fault {kind!r} in {spec!r}; known: "
                             + ", ".join(SYNTAX[k] for k in FAULT_KINDS))
    if not at or not rest.strip():
        raise FaultSpecError(f"fault {spec!r}: missing '@T' (syntax: {SYNTAX[kind]})")
    fields = rest.split(":")
    when, extra = fields[0], fields[1:]
    if kind in SPAN_KINDS:
        t_txt, plus, d_txt = when.partition("+")
        if not plus:
            raise FaultSpecError(f"fault {spec!r}: needs a duration '@T+D' (syntax: {SYNTAX[kind]})")
        t = _num(kind, "time T", t_txt)
        d = _num(kind, "duration D", d_txt)
        if d <= 0.0:
            raise FaultSpecError(f"fault {spec!r}: duration D must be > 0 (syntax: {SYNTAX[kind]})")
    else:
        if not re.fullmatch(_NUM, when.strip()) and "+" in when.strip()[1:]:
            raise FaultSpecError(f"fault {spec!r}: {kind} is instantaneous, no '+D' "
                                 f"(syntax: {SYNTAX[kind]})")
        t = _num(kind, "time T", when)
        d = 0.0
    if t < 0.0:
        raise FaultSpecError(f"fault {spec!r}: time T must be >= 0 (t = 0 is the release)")
    n_extra = {"uwb-dropout": (0, 0), "imu-stuck": (0, 0), "link-loss": (0, 0),
               "uwb-nlos": (1, 2), "push": (1, 1), "encoder-glitch": (0, 1),
               "tick-stall": (0, 0), "tick-jump": (1, 1), "link-garbage": (1, 1)}[kind]
    if not n_extra[0] <= len(extra) <= n_extra[1]:
        raise FaultSpecError(f"fault {spec!r}: wrong number of ':' fields (syntax: {SYNTAX[kind]})")
    kw = {}
    if kind == "uwb-nlos":
        bias = _num(kind, "BIAS", extra[0])
        if bias <= 0.0:
            raise FaultSpecError(f"fault {spec!r}: NLOS BIAS must be > 0 m (a late path reads long)")
        anchor = 0
        if len(extra) == 2:
            if not re.fullmatch(r"\d+", extra[1].strip()):
                raise FaultSpecError(f"fault {spec!r}: ANCHOR must be an integer 0..{n_anchors - 1}")
            anchor = int(extra[1])
            if anchor >= n_anchors:
                raise FaultSpecError(f"fault {spec!r}: ANCHOR must be 0..{n_anchors - 1}")
        kw = dict(bias_m=bias, anchor=anchor)
    elif kind == "push":
        imp = _num(kind, "IMPULSE", extra[0])
        if imp == 0.0:
            raise FaultSpecError(f"fault {spec!r}: IMPULSE must be non-zero N s")
        kw = dict(impulse_ns=imp)
    elif kind == "encoder-glitch":
        wheel = extra[0].strip().lower() if extra else "left"
        if wheel not in WHEELS:
            raise FaultSpecError(f"fault {spec!r}: WHEEL must be one of {', '.join(WHEELS)}")
        kw = dict(wheel=wheel)
    elif kind == "tick-jump":
        n = _num(kind, "N", extra[0])
        if n != int(n) or n == 0 or abs(n) > TICK_JUMP_MAX:
            raise FaultSpecError(f"fault {spec!r}: N must be a non-zero whole number of ticks, "
                                 f"|N| < 2^32 (syntax: {SYNTAX[kind]})")
        kw = dict(ticks=int(n))
    elif kind == "link-garbage":
        rate = _num(kind, "BYTES_PER_S", extra[0])
        if not 0.0 < rate <= LINK_GARBAGE_MAX_BPS:
            raise FaultSpecError(f"fault {spec!r}: BYTES_PER_S must be > 0 and <= "
                                 f"{LINK_GARBAGE_MAX_BPS:g} (syntax: {SYNTAX[kind]})")
        kw = dict(rate_Bps=rate)
    return Fault(kind=kind, t_s=t, duration_s=d, spec=text, **kw)


@dataclass
class FaultSchedule:
    """The run's faults with per-tick queries (t = run clock; before release
    the runner passes a negative t and nothing is active)."""

    faults: Tuple[Fault, ...] = ()
    _fired: set = field(default_factory=set)

    @classmethod
    def from_specs(cls, specs: Iterable, n_anchors: int = 4) -> "FaultSchedule":
        out = []
        for s in specs or ():
            out.append(s if isinstance(s, Fault) else parse_fault(s, n_anchors))
        return cls(tuple(out))

    def __len__(self) -> int:
        return len(self.faults)

    def reset(self) -> None:
        self._fired = set()

    def active(self, kind: str, t_s: Optional[float]) -> List[Fault]:
        if t_s is None:
            return []
        return [f for f in self.faults if f.kind == kind and f.active(t_s)]

    def any_active(self, kind: str, t_s: Optional[float]) -> bool:
        return bool(self.active(kind, t_s))

    def fire(self, kind: str, t_s: Optional[float]) -> List[Fault]:
        """Instantaneous faults due at t_s (each returned exactly once)."""
        if t_s is None:
            return []
        due = []
        for i, f in enumerate(self.faults):
            if f.kind == kind and i not in self._fired and t_s >= f.t_s - 1e-9:
                self._fired.add(i)
                due.append(f)
        return due

    def nlos_bias_m(self, t_s: Optional[float], n_anchors: int) -> Tuple[float, ...]:
        b = [0.0] * n_anchors
        for f in self.active("uwb-nlos", t_s):
            b[f.anchor] += f.bias_m
        return tuple(b)

    def spans(self) -> List[Tuple[float, float, str]]:
        """(t0, t1, label) for the plot (instantaneous faults get a thin span)."""
        out = []
        for f in self.faults:
            t1 = f.t_end_s if f.kind in SPAN_KINDS else f.t_s + INSTANT_SPAN_S
            out.append((f.t_s, t1, f.spec or f.kind))
        return out

    def as_list(self) -> List[dict]:
        return [f.as_dict() for f in self.faults]


def parse_faults(specs: Sequence[str], n_anchors: int = 4) -> FaultSchedule:
    return FaultSchedule.from_specs(specs, n_anchors)
