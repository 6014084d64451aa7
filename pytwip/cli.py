"""The ``pytwip`` command line.

    pytwip sil --traj hexagon [--ctrl 2S-B] [--duration S] [--seed N] [--out DIR] [--json]

runs the firmware in the loop against the simulated vehicle and reports the
paper's metrics, writing summary.json, log.csv and plot.png to DIR.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TRAJ_CHOICES = ("circle", "trifolium", "hexagon")
PROFILES = ("paper",)


def _new_run_dir(traj: str, ctrl: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stamp}-{traj}-{ctrl}"
    d, k = base, 1
    while d.exists():
        k += 1
        d = base.with_name(f"{base.name}-{k}")
    return d


def _parse_set(items):
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"pytwip: --set expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise SystemExit(f"pytwip: --set {name}: {value!r} is not a number") from None
    return out


def cmd_sil(args) -> int:
    from hil_sim.runner import run_sil, write_outputs
    from pytwip.firmware import TwipError, parse_ctrl
    from pytwip.metrics import format_summary, json_safe

    try:
        parse_ctrl(args.ctrl)
    except ValueError as e:
        print(f"pytwip sil: {e}", file=sys.stderr)
        return 2
    if args.duration is not None and not (args.duration > 0):
        print("pytwip sil: --duration must be positive", file=sys.stderr)
        return 2
    try:
        result = run_sil(traj=args.traj, ctrl=args.ctrl.upper(), duration_s=args.duration,
                         seed=args.seed, profile=args.profile, params=_parse_set(args.set))
    except (TwipError, KeyError, ValueError) as e:
        print(f"pytwip sil: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else _new_run_dir(args.traj, args.ctrl.upper())
    write_outputs(result, out, plot=not args.no_plot)
    if args.json:
        print(json.dumps(json_safe(result.summary), indent=2))
    else:
        print(format_summary(result.summary))
        print(f"\nwrote {out}/summary.json, log.csv" + ("" if args.no_plot else ", plot.png"))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pytwip", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sil", help="run the firmware in the loop against the simulated vehicle")
    s.add_argument("--traj", choices=TRAJ_CHOICES, default="hexagon", help="reference trajectory")
    s.add_argument("--ctrl", default="2S-B", help="INNER-OUTER controller (default 2S-B)")
    s.add_argument("--duration", type=float, default=None,
                   help="simulated seconds after release (default: circle 30, trifolium one period, hexagon two laps)")
    s.add_argument("--seed", type=int, default=0, help="random seed (noise-free paper profile ignores it)")
    s.add_argument("--profile", choices=PROFILES, default="paper", help="simulated world")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter (range-checked by the firmware); repeatable")
    s.add_argument("--out", default=None, help="output folder (default: a new folder under runs/)")
    s.add_argument("--json", action="store_true", help="print summary.json to stdout")
    s.add_argument("--no-plot", action="store_true", help="skip plot.png")
    s.set_defaults(func=cmd_sil)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
