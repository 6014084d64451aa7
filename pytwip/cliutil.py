"""Helpers of the ``pytwip`` command line: exit codes, strict number parsing,
the output folder check and the progress bar.

Exit codes (README, "Exit codes and limits"; ``pytwip --help``):

* 0 — done;
* 1 — ``sil``: the vehicle was never released (never armed into BALANCE/TRACK);
  ``compare``: no run could start;
* 2 — bad input (a malformed option, a value out of range, an unusable output
  folder, a bad file): one line on stderr, checked before anything runs;
* 3 — ``sil``: the vehicle diverged (fell); the outputs are written. In
  ``compare`` and ``sweep`` a diverged run is a result (a table row, a
  ``success = false`` row), not an error: they exit 0;
* 130 — interrupted (Ctrl-C);
* 141 — stdout was closed early (``pytwip ... | head``): a quiet exit, as a
  shell reports a process ended by SIGPIPE.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import tempfile
from fnmatch import fnmatch
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

EXIT_OK = 0
EXIT_NOT_RELEASED = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141

EXIT_CODES_TEXT = """\
exit status:
  0    done
  1    sil: the vehicle was never released (never armed into BALANCE/TRACK);
       compare: no run could start
  2    bad input (one line on stderr; checked before anything runs, nothing written)
  3    sil: the vehicle diverged (fell); the outputs are written
       (compare, sweep: a diverged run is a result in the table, exit 0)
  130  interrupted (Ctrl-C)
  141  stdout closed early (e.g. piped into head): quiet exit"""


class BadInput(ValueError):
    """A refused input: its message is the one line printed (exit status 2)."""


# ----------------------------------------------------------------- numbers
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                       r"|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_INT_RE = re.compile(r"[+-]?[0-9]+")


def strict_float(text: str, what: str) -> float:
    """A decimal number as written (``1.5``, ``-2e-3``, ``nan``, ``inf``), nothing
    Python's ``float()`` also takes (``1_0``, surrounding blanks, ``٣``)."""
    s = str(text)
    if not _FLOAT_RE.fullmatch(s):
        raise BadInput(f"{what}: {s!r} is not a number" if what else f"{s!r} is not a number")
    return float(s)


def strict_int(text: str, what: str) -> int:
    s = str(text)
    if not _INT_RE.fullmatch(s):
        raise BadInput(f"{what}: {s!r} is not an integer" if what else f"{s!r} is not an integer")
    return int(s)


def _typed(fn, name: str):
    """An argparse ``type=`` from ``fn(text) -> value`` raising BadInput."""
    def conv(text):
        try:
            return fn(text)
        except BadInput as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    conv.__name__ = name
    return conv


def float_arg(lo: Optional[float] = None, hi: Optional[float] = None, *, lo_open: bool = False,
              unit: str = ""):
    """A finite number within [lo, hi] (``lo_open``: > lo)."""
    u = f" {unit}" if unit else ""

    def fn(text):
        v = strict_float(text, "")
        rng = []
        if lo is not None:
            rng.append(f"{'>' if lo_open else '>='} {lo:g}{u}")
        if hi is not None:
            rng.append(f"<= {hi:g}{u}")
        bad = (not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo))
               or (hi is not None and v > hi))
        if bad:
            raise BadInput(f"{text!r} is out of range (a finite number {' and '.join(rng)})"
                           if rng else f"{text!r} is not finite")
        return v
    return _typed(fn, "number")


def int_arg(lo: Optional[int] = None, hi: Optional[int] = None):
    def fn(text):
        v = strict_int(text, "")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            lim = (f"{lo}..{hi}" if lo is not None and hi is not None
                   else f">= {lo}" if lo is not None else f"<= {hi}")
            raise BadInput(f"{text!r} is out of range (an integer {lim})")
        return v
    return _typed(fn, "integer")


def split_items(values: Optional[Iterable[str]]) -> List[str]:
    """A repeatable, comma-separated option (``--traj a,b --traj c``) -> [a, b, c]."""
    out: List[str] = []
    for v in values or []:
        out += [p.strip() for p in str(v).split(",") if p.strip()]
    return out


# ----------------------------------------------------------------- argparse
class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2): ``PROG: error: MSG (see PROG --help)``."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# ----------------------------------------------------------------- output folders
#: what each command writes into its output folder (fnmatch patterns); a
#: non-empty --out folder is accepted only when it holds nothing else and
#: holds the command's marker file (a previous run of the same command)
OUTPUTS = {
    "sil": (("summary.json", "log.csv", "plot.png", "params.json"), "summary.json"),
    "compare": (("table.md", "table.csv", "summaries.json", "compare_*.png"), "summaries.json"),
    "sweep": (("results.csv", "results.parquet", "study.json", "success.png", "errors.png",
               "sensitivity.png", "*.png"), "study.json"),
    "mc": (("report.json", "report.md", "vehicles.csv", "hist.png", "cdf.png"), "report.json"),
}


class OutDir:
    """An output folder checked before the run: usable, and empty or a previous
    run folder of the same command. ``prepare()`` creates it (and records what
    it created so that ``discard()`` can remove it if the run ends without
    writing); ``clear_previous()`` removes the previous run's files of this
    command just before the new ones are written, so the folder holds exactly
    one run."""

    def __init__(self, path: Path, cmd: str):
        self.path = path
        self.cmd = cmd
        self.created: List[Path] = []
        self.previous: List[Path] = []

    @classmethod
    def check(cls, arg: Optional[str], cmd: str, default: Path) -> "OutDir":
        if arg is not None and not str(arg).strip():
            raise BadInput("--out is empty: give a folder")
        p = Path(arg) if arg is not None else default
        what = f"--out {p}" if arg is not None else f"the output folder {p}"
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise BadInput(f"{what} exists and is not a folder")
            names, marker = OUTPUTS[cmd]
            entries = sorted(os.listdir(p))
            foreign = [e for e in entries if not any(fnmatch(e, pat) for pat in names)]
            if foreign or (entries and marker not in entries):
                shown = ", ".join(foreign[:3] or entries[:3]) + (", ..." if len(foreign) > 3 else "")
                raise BadInput(f"{what} is not empty and not a previous pytwip {cmd} run folder "
                               f"(it holds {shown}): give a new or empty folder")
            out = cls(p, cmd)
            out.previous = [p / e for e in entries]
            _check_writable(p, what)
            return out
        anc, missing = _existing_ancestor(p)
        for q in missing:
            if q.is_symlink():
                raise BadInput(f"{what}: {q} is a dangling link")
        if anc.exists() and not anc.is_dir():
            raise BadInput(f"{what}: {anc} is a file, not a folder")
        return cls(p, cmd)

    def prepare(self) -> Path:
        """Create the folder (and missing parents); BadInput if that fails."""
        _, missing = _existing_ancestor(self.path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise BadInput(f"cannot create the output folder {self.path}: "
                           f"{e.strerror or e}") from None
        self.created = missing          # deepest first
        _check_writable(self.path, f"the output folder {self.path}")
        return self.path

    def clear_previous(self) -> None:
        for f in self.previous:
            try:
                if f.is_file() or f.is_symlink():
                    f.unlink()
            except OSError:
                pass
        self.previous = []

    def discard(self) -> None:
        """Remove the folders prepare() created, if they are still empty."""
        for d in self.created:
            try:
                d.rmdir()
            except OSError:
                break
        self.created = []


def _existing_ancestor(p: Path):
    """``(anc, missing)``: the nearest of ``p`` and its parents that exists (the
    root if none does) and the ones below it that don't, deepest first."""
    missing = []
    anc = p
    while not anc.exists() and anc.parent != anc:
        missing.append(anc)
        anc = anc.parent
    return anc, missing


def _check_writable(p: Path, what: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise BadInput(f"{what} is not writable: {e.strerror or e}") from None


def check_writable_file(arg: str, flag: str) -> Path:
    """A file the command will write (e.g. --results-md): not a folder, its
    folder creatable."""
    if not str(arg).strip():
        raise BadInput(f"{flag} is empty: give a file name")
    p = Path(arg)
    if p.is_dir():
        raise BadInput(f"{flag} {p} is a folder, not a file")
    anc, _ = _existing_ancestor(p.parent)
    if anc.exists() and not anc.is_dir():
        raise BadInput(f"{flag} {p}: {anc} is a file, not a folder")
    if anc.exists():
        _check_writable(anc, f"{flag} {p}: the folder {anc}")
    return p


# ----------------------------------------------------------------- progress
def progress(total: int, desc: str, *, enabled: bool = True, unit: str = "run"):
    """A tqdm bar on stderr: only on a terminal (tqdm's ``disable=None``), never
    when ``enabled`` is false (``--json``)."""
    # LAZY: tqdm loads when a bar is made, not with the CLI (``pytwip --help``)
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=True,
                dynamic_ncols=True, disable=None if enabled else True)


# ----------------------------------------------------------------- the entry point
def run_main(fn, argv: Optional[Sequence[str]] = None) -> int:
    """Run ``fn(argv)`` with the CLI's conventions: a closed stdout is a quiet
    exit 141, Ctrl-C a one-line exit 130."""
    try:
        try:
            rc = fn(argv)
        except SystemExit as e:     # argparse's --help, --version and errors
            sys.stdout.flush()
            raise e
        sys.stdout.flush()          # a broken pipe shows here when the output was buffered
        return rc
    except BrokenPipeError:
        # Python's recipe (docs: "Note on SIGPIPE"): point stdout at devnull so
        # that the interpreter's final flush does not fail again
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print("pytwip: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
