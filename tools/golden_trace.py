#!/usr/bin/env python3
"""The golden trace of the firmware (change indication, docs/firmware.md "The golden trace").

Every control tick of one fixed run — the paper-profile hexagon with the default
controller 2S-B, the rig's direct path (``link="none"``), the 1 s hold on the stand and
the first 10 s after the release — the firmware's whole ``twip_outputs_t`` and its
estimate (``twip_get_state``), stored in ``tests/golden/firmware_hexagon_paper.csv``
with every float32 exactly. ``tests/system/test_golden_trace.py`` compares a fresh run with
it bit for bit, so every change of the control or the estimation shows up as a change
of that file, to be reviewed and committed with the change.

    python tools/golden_trace.py            # --check: the diff summary, nothing written
    python tools/golden_trace.py --update   # the diff summary, then the trace rewritten

The summary gives, per column that differs, the number of differing ticks, the first
one (its firmware tick, its tick from the release k and the time t) and the largest
absolute difference. Exit status: 0 identical (or updated), 1 differs, 2 bad input.

The file: ``#`` lines (what it is, the run, how to regenerate), then CSV with a header.
``k`` counts ticks from the release (negative on the stand), ``tick`` is the
firmware's tick number, ``t_s`` = k / SYS_RATE_HZ; then the fields of
``twip_outputs_t`` (``flags`` in hex) and ``est_`` + the fields of ``twip_state_t``,
in the order of the C structs (read from the cffi declarations, so a new field is a
new column). A float32 is written as its shortest decimal that reads back to the same
float32 (numpy), or as ``float.hex`` in the rare case where reading through a double
would round it elsewhere, a NaN as ``nan:`` and its bits in hex; reading gives the
identical bits (-0.0 and NaN included).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:  # the installed pytwip, or (an in-place build) the checkout's; never shadow an install
    import pytwip  # noqa: F401
except ImportError:
    sys.path.insert(0, str(ROOT))

from hil_sim.runner import run_sil  # noqa: E402
from pytwip.firmware import Firmware, ffi  # noqa: E402

TRACE = ROOT / "tests" / "golden" / "firmware_hexagon_paper.csv"
COMMAND = "python tools/golden_trace.py --update"
#: the run of the trace. link="none": the rig arms the firmware and switches it to
#: TRACK through the C API after the hold, so the trace depends on the firmware, the
#: world and the rig only (not on the mocked link's timing, the scripted ground
#: station or pymavlink); the paper profile has no random draw (seed kept for the record).
RUN = {"traj": "hexagon", "ctrl": "2S-B", "profile": "paper", "link": "none", "seed": 0,
       "duration_s": 10.0}

#: column kinds: "i" integer, "x" integer in hex, "f" float32, "t" the run clock (text)
_INT_TYPES = {"uint8_t", "int8_t", "uint16_t", "int16_t", "uint32_t", "int32_t", "bool", "_Bool"}


def _struct_columns(ctype: str, prefix: str = "") -> List[tuple]:
    cols = []
    for name, field in ffi.typeof(ctype).fields:
        cname = field.type.cname
        if cname == "float":
            kind = "f"
        elif cname in _INT_TYPES:
            kind = "x" if name == "flags" else "i"
        else:                                   # a nested struct or array: not a column
            raise TypeError(f"{ctype}.{name} ({cname}): extend tools/golden_trace.py")
        cols.append((prefix + name, name, kind))
    return cols


OUT_COLUMNS = _struct_columns("twip_outputs_t")
EST_COLUMNS = _struct_columns("twip_state_t", "est_")
COLUMNS: List[tuple] = ([("k", None, "i"), ("tick", None, "i"), ("t_s", None, "t")]
                        + OUT_COLUMNS + EST_COLUMNS)
KINDS: Dict[str, str] = {name: kind for name, _, kind in COLUMNS}


@dataclasses.dataclass
class Trace:
    """A trace: the run it comes from and one array per column (float32 columns as
    np.float32, integers as np.int64, ``t_s`` as its text)."""
    run: Dict[str, str]
    rate_hz: float
    cols: Dict[str, np.ndarray]

    @property
    def n(self) -> int:
        return len(self.cols["k"])

    def __repr__(self) -> str:
        return f"Trace({self.n} ticks x {len(self.cols)} columns, run {self.run})"


class _Recorder(Firmware):
    """The firmware of the rig, noting its outputs and estimate after every tick."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.rows: List[tuple] = []

    def step(self):
        out = super().step()
        st = self.state()
        self.rows.append((int(self.inputs.tick),)
                         + tuple(getattr(out, f) for _, f, _ in OUT_COLUMNS)
                         + tuple(st[f] for _, f, _ in EST_COLUMNS))
        return out


def record() -> Trace:
    """Run the trace's run on the project's rig (hil_sim.runner.run_sil) and return
    what the firmware gave on every tick."""
    made: List[_Recorder] = []

    def factory(*args, **kwargs):
        made.append(_Recorder(*args, **kwargs))
        return made[-1]

    res = run_sil(firmware_factory=factory, **RUN)
    if len(made) != 1:
        raise RuntimeError(f"the rig made {len(made)} firmware objects, expected 1")
    rows, log, summary = made[0].rows, res.log, res.summary
    # a build whose vehicle falls ends the run early: fewer rows, which the diff reports
    if not summary.get("released") or summary.get("ended_by") not in ("duration", "fell"):
        raise RuntimeError(f"the trace's run did not run: released "
                           f"{summary.get('released')}, ended by {summary.get('ended_by')}")
    n = len(rows)
    if n != len(log["t_s"]):
        raise RuntimeError(f"{n} firmware ticks, {len(log['t_s'])} logged rows")
    rate_hz = float(summary["rate_hz"])
    k_rel = int(np.count_nonzero(log["t_s"] < 0))
    a = list(zip(*rows))
    cols: Dict[str, np.ndarray] = {"tick": np.array(a[0], np.int64)}
    for j, (name, _, kind) in enumerate(OUT_COLUMNS + EST_COLUMNS, start=1):
        cols[name] = np.array(a[j], np.float32 if kind == "f" else np.int64)
    if not np.array_equal(cols["tick"], np.arange(n)):
        raise RuntimeError("the rig's tick numbers are not 0, 1, 2, ...")
    cols["k"] = cols["tick"] - k_rel
    cols["t_s"] = np.array([_fmt_t(k, rate_hz) for k in cols["k"].tolist()])
    # what the recorder saw is what the rig logged (the same run, tick for tick)
    for name, logged in (("tau_left_nm", "tau_l_nm"), ("tau_right_nm", "tau_r_nm"),
                         ("mode", "mode"), ("est_theta_rad", "est_theta_rad")):
        if name in cols and not np.array_equal(cols[name].astype(np.float64), log[logged]):
            raise RuntimeError(f"the recorded {name} is not the rig's logged {logged}")
    return Trace(run={k: _fmt_run_value(v) for k, v in RUN.items()}, rate_hz=rate_hz,
                 cols={name: cols[name] for name, _, _ in COLUMNS})


def _fmt_t(k: int, rate_hz: float) -> str:
    return f"{k / rate_hz:.4f}"


def _fmt_run_value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


# ---- the file ------------------------------------------------------------------------

def _fmt_f32(x: np.float32) -> str:
    bits = int(x.view(np.uint32))
    if np.isnan(x):                             # its sign and payload: the bits
        return f"nan:{bits:08x}"
    s = str(x)                                  # numpy: the shortest that reads back as x
    if int(np.float32(float(s)).view(np.uint32)) == bits:
        return s
    return float(x).hex()                       # exact, read with float.fromhex


def _parse_f32(s: str) -> np.float32:
    if s.startswith("nan:"):
        return np.array([int(s[4:], 16)], np.uint32).view(np.float32)[0]
    if s.lstrip("+-").startswith("0x"):
        return np.float32(float.fromhex(s))
    return np.float32(float(s))


def format_trace(tr: Trace) -> str:
    lines = [
        "# twip golden trace: the firmware's twip_outputs_t and estimate (twip_get_state) per control tick",
        "# run: " + " ".join(f"{k}={v}" for k, v in tr.run.items()) + f" rate_hz={tr.rate_hz:g}",
        "# k: ticks from the release (negative: held on the stand); compared exactly by "
        "tests/system/test_golden_trace.py",
        f"# regenerate after a reviewed change: {COMMAND} (docs/firmware.md, \"The golden trace\")",
        ",".join(name for name, _, _ in COLUMNS),
    ]
    cells = []
    for name, _, kind in COLUMNS:
        col = tr.cols[name]
        if kind == "f":
            cells.append([_fmt_f32(x) for x in col])
        elif kind == "x":
            cells.append([f"0x{int(x):04x}" for x in col.tolist()])
        elif kind == "t":
            cells.append([str(x) for x in col.tolist()])
        else:
            cells.append([str(int(x)) for x in col.tolist()])
    lines += [",".join(row) for row in zip(*cells)]
    return "\n".join(lines) + "\n"


def write_trace(tr: Trace, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(format_trace(tr))


def read_trace(path: Path) -> Trace:
    run: Dict[str, str] = {}
    rate_hz = float("nan")
    header: Optional[List[str]] = None
    raw: List[List[str]] = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if line.startswith("# run:"):
            for item in line[len("# run:"):].split():
                key, _, value = item.partition("=")
                if key == "rate_hz":
                    rate_hz = float(value)
                else:
                    run[key] = value
            continue
        if not line or line.startswith("#"):
            continue
        cells = line.split(",")
        if header is None:
            header = cells
            continue
        if len(cells) != len(header):
            raise ValueError(f"{path}:{lineno}: {len(cells)} cells, the header has {len(header)}")
        raw.append(cells)
    if header is None:
        raise ValueError(f"{path}: no header row")
    cols: Dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        kind = KINDS.get(name, "f")
        vals = [r[j] for r in raw]
        if kind == "f":
            cols[name] = np.array([_parse_f32(v) for v in vals], np.float32)
        elif kind == "x":
            cols[name] = np.array([int(v, 16) for v in vals], np.int64)
        elif kind == "t":
            cols[name] = np.array(vals)
        else:
            cols[name] = np.array([int(v) for v in vals], np.int64)
    if "k" not in cols:
        raise ValueError(f"{path}: no k column")
    return Trace(run=run, rate_hz=rate_hz, cols=cols)


# ---- the comparison ------------------------------------------------------------------

@dataclasses.dataclass
class ColumnDiff:
    name: str
    n_diff: int          # ticks (of those in both traces) where the values differ
    first_k: int         # the first of them: ticks from the release
    first_tick: int      # ... the firmware's tick number (the new trace's)
    first_t: str         # ... the run clock
    max_abs: float       # largest |new - stored| (float and integer columns)
    n_nan: int = 0       # ticks where exactly one of the two is NaN
    bits: int = 0        # flags: the bits that differ somewhere


@dataclasses.dataclass
class Diff:
    stored_n: int
    new_n: int
    run_changes: Dict[str, tuple]     # run key -> (stored, new)
    added: List[str]                  # columns only in the new trace
    removed: List[str]                # columns only in the stored trace
    only_stored: List[int]            # k of rows only in the stored trace
    only_new: List[int]               # k of rows only in the new trace
    columns: List[ColumnDiff]

    @property
    def identical(self) -> bool:
        return not (self.run_changes or self.added or self.removed or self.only_stored
                    or self.only_new or self.columns)


def diff(stored: Trace, new: Trace) -> Diff:
    """Compare two traces row by row on k (ticks from the release), bit for bit."""
    run_changes = {key: (stored.run.get(key), new.run.get(key))
                   for key in sorted(set(stored.run) | set(new.run))
                   if stored.run.get(key) != new.run.get(key)}
    if not (stored.rate_hz == new.rate_hz):
        run_changes["rate_hz"] = (stored.rate_hz, new.rate_hz)
    ks, kn = stored.cols["k"], new.cols["k"]
    common, i_s, i_n = np.intersect1d(ks, kn, assume_unique=True, return_indices=True)
    cols = []
    for name in new.cols:
        if name not in stored.cols or name == "k":
            continue
        a, b = stored.cols[name][i_s], new.cols[name][i_n]
        kind = KINDS.get(name, "f")
        nan_one = np.zeros(len(common), bool)
        if kind == "f":
            differs = a.view(np.uint32) != b.view(np.uint32)
            with np.errstate(invalid="ignore"):      # a signalling NaN widens quietly
                fa, fb = a.astype(np.float64), b.astype(np.float64)
            nan_one = np.isnan(fa) != np.isnan(fb)
            both = differs & ~np.isnan(fa) & ~np.isnan(fb)
            max_abs = float(np.max(np.abs(fb[both] - fa[both]))) if both.any() else 0.0
        elif kind == "t":
            differs = a != b
            max_abs = 0.0
        else:
            differs = a != b
            max_abs = float(np.max(np.abs(b[differs] - a[differs]))) if differs.any() else 0.0
        if not differs.any():
            continue
        j = int(np.argmax(differs))
        cols.append(ColumnDiff(
            name=name, n_diff=int(differs.sum()), first_k=int(common[j]),
            first_tick=int(new.cols["tick"][i_n][j]) if "tick" in new.cols else int(common[j]),
            first_t=_fmt_t(int(common[j]), new.rate_hz), max_abs=max_abs,
            n_nan=int(nan_one.sum()),
            bits=int(np.bitwise_or.reduce(a[differs] ^ b[differs])) if kind == "x" else 0))
    return Diff(stored_n=stored.n, new_n=new.n, run_changes=run_changes,
                added=[c for c in new.cols if c not in stored.cols],
                removed=[c for c in stored.cols if c not in new.cols],
                only_stored=sorted(set(ks.tolist()) - set(kn.tolist())),
                only_new=sorted(set(kn.tolist()) - set(ks.tolist())),
                columns=cols)


def _span(ks: Sequence[int]) -> str:
    return f"{len(ks)} (k {ks[0]} .. {ks[-1]})"


def format_summary(d: Diff, stored_name: str = "the stored trace") -> str:
    n_cols = len(COLUMNS)
    if d.identical:
        return (f"golden trace: identical to {stored_name} ({d.new_n} ticks x {n_cols} columns, "
                f"bit for bit)")
    lines = [f"golden trace: this build differs from {stored_name} "
             f"({d.stored_n} ticks stored, {d.new_n} now; {len(d.columns)} of {n_cols} "
             f"columns differ)"]
    for key, (a, b) in d.run_changes.items():
        lines.append(f"  run {key}: stored {a}, now {b}")
    if d.added:
        lines.append("  columns added: " + ", ".join(d.added))
    if d.removed:
        lines.append("  columns removed: " + ", ".join(d.removed))
    if d.only_stored:
        lines.append("  rows only in the stored trace: " + _span(d.only_stored))
    if d.only_new:
        lines.append("  rows only in this build's: " + _span(d.only_new))
    if d.columns:
        w = max(len("column"), *(len(c.name) for c in d.columns))
        lines.append(f"  {'column':<{w}}  {'ticks':>6}  {'first tick':>10}  {'k':>6}  "
                     f"{'t [s]':>8}  max |diff|")
        for c in d.columns:
            extra = ""
            if c.n_nan:
                extra += f"  ({c.n_nan} NaN on one side)"
            if c.bits:
                extra += f"  (bits 0x{c.bits:04x})"
            lines.append(f"  {c.name:<{w}}  {c.n_diff:>6}  {c.first_tick:>10}  {c.first_k:>6}  "
                         f"{c.first_t:>8}  {c.max_abs:.9g}{extra}")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        description="The firmware's golden trace (paper-profile hexagon, 2S-B, link none, "
                    "the hold and 10 s after the release): compare this build with the "
                    "stored trace, or rewrite it.")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true",
                      help="print the diff summary, write nothing (the default)")
    mode.add_argument("--update", action="store_true",
                      help="print the diff summary, then rewrite the stored trace")
    ap.add_argument("--trace", type=Path, default=TRACE,
                    help=f"the stored trace (default {TRACE.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    new = record()
    name = str(args.trace)
    if args.trace.exists():
        try:
            stored = read_trace(args.trace)
        except (OSError, ValueError) as e:
            if not args.update:
                print(f"golden_trace: cannot read {name}: {e}", file=sys.stderr)
                return 2
            print(f"golden trace: {name} unreadable ({e}); writing it afresh")
            stored = None
        if stored is not None:
            d = diff(stored, new)
            print(format_summary(d, name))
            if d.identical and (not args.update or args.trace.read_text() == format_trace(new)):
                return 0
    elif not args.update:
        print(f"golden_trace: no stored trace at {name}; create it with {COMMAND}", file=sys.stderr)
        return 2
    else:
        print(f"golden trace: {name} does not exist yet")
    if not args.update:
        print(f"If the change is intended: {COMMAND}, review this summary and commit the trace "
              f"with the change.")
        return 1
    write_trace(new, args.trace)
    print(f"wrote {name}: {new.n} ticks x {len(COLUMNS)} columns, "
          f"{args.trace.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
