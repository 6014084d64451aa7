"""The ``pytwip`` command line.

    pytwip compare [--traj circle,trifolium,hexagon] [--ctrl P-D,P-B,S-D,S-B,2S-D,2S-B]
                   [--profile {paper,realistic}] [--seed N] [--jobs N] [--link ...]
                   [--set NAME=VALUE ...] [--duration S] [--out DIR] [--json] [--no-plot]
                   [--results-md FILE]

runs the paper's six-controller comparison (pytwip.compare) in parallel and
writes table.md, table.csv, summaries.json and compare_<traj>.png.

    pytwip sil --traj {circle,trifolium,hexagon,FILE.csv} [--ctrl 2S-B] [--duration S] [--seed N] [--out DIR] [--json]
               [--link {spp,ble,ideal,none}] [--gcs tcp:HOST:PORT] [--realtime]
               [--profile {paper,realistic}] [--fault SPEC ...] [--plant NAME=V,...]
               [--sensor GROUP.NAME=V,...] [--signing-key FILE]
    pytwip keygen FILE [--force]

runs the firmware in the loop against the simulated vehicle and reports the
paper's metrics, writing summary.json, log.csv and plot.png to DIR.
``--traj FILE.csv`` follows a user's path: ``t,x,y`` rows (a timed path) or
``x,y,speed`` rows (waypoints), fitted by a cubic spline that the firmware
evaluates itself (pytwip.paths; examples/paths/).

By default the vehicle is commanded over MAVLink 2 through a mocked Bluetooth
SPP link by a scripted ground station (configure, arm, TRACK); ``--link``
picks the mock (``none``: the rig drives the firmware's C API directly).
``--gcs tcp:HOST:PORT`` instead listens on that address for one real MAVLink
client (pymavlink, MAVProxy) and bridges it to the firmware through the mock;
the vehicle waits in IDLE for its commands. ``--realtime`` paces simulated
time to the wall clock.

``--profile realistic`` simulates noisy sensors (UWB noise, bias, NLOS,
outliers, dropouts; the MPU-6050 device model when present) and motors with a
torque limit, a first-order lag and a tick of computation delay; ``--fault``
injects repeatable faults (``uwb-dropout@T+D``, ``uwb-nlos@T+D:BIAS[:ANCHOR]``,
``push@T:IMPULSE``, ``imu-stuck@T+D``, ``encoder-glitch@T[:WHEEL]``,
``link-loss@T+D``; t = 0 at release); ``--plant m=2.4,l=0.12`` changes the
simulated vehicle (not the firmware's model); ``--sensor uwb.sigma_m=0.2``
the world's sensor and actuator figures.

    pytwip bench [--traj T ...] [--json] [--repeat N]

measures the SIL's speed (``pytwip.bench``): the real-time factor of
``pytwip sil`` per trajectory, the end-to-end time of one ``pytwip sil``, the
cost per control tick by component and the pure-Python reference loop's ratio.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TRAJ_CHOICES = ("circle", "trifolium", "hexagon")
PROFILES = ("paper", "realistic")
LINK_CHOICES = ("spp", "ble", "ideal", "none")


def _traj_arg(value: str) -> str:
    """--traj: a built-in name or an existing .csv file (parsed later, in cmd_sil)."""
    if value in TRAJ_CHOICES:
        return value
    if value.lower().endswith(".csv") and Path(value).is_file():
        return value
    if value.lower().endswith(".csv"):
        raise argparse.ArgumentTypeError(f"no such file: {value!r}")
    raise argparse.ArgumentTypeError(
        f"invalid choice: {value!r} (choose from {', '.join(repr(c) for c in TRAJ_CHOICES)} "
        f"or an existing .csv file)")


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


def _parse_kv_list(flag: str, items):
    """``["m=2.4,l=0.12", "J_w=4e-5"]`` -> {"m": 2.4, "l": 0.12, "J_w": 4e-5} (names kept as written)."""
    out = {}
    for item in items or []:
        for part in item.split(","):
            if not part.strip():
                continue
            name, sep, value = part.partition("=")
            if not sep or not name.strip():
                raise ValueError(f"{flag} expects NAME=VALUE[,NAME=VALUE...], got {part!r}")
            try:
                out[name.strip()] = float(value)
            except ValueError:
                raise ValueError(f"{flag} {name.strip()}: {value!r} is not a number") from None
    return out


def _format_world(summary) -> str:
    w = summary.get("world")
    if not w:
        return ""
    lines = [f"world: {w.get('profile')} (seed {w.get('seed')}, IMU {w.get('imu_model')})"]
    if w.get("config", {}).get("plant_overrides"):
        lines.append("  plant overrides: " + ", ".join(
            f"{k}={v:g}" for k, v in w["config"]["plant_overrides"].items()))
    u = w.get("uwb") or {}
    lines.append("  UWB ranges: " + ", ".join(f"{k} {v}" for k, v in u.items()))
    rj = summary.get("uwb_rejections") or {}
    if rj:
        lines.append("  firmware: " + ", ".join(
            f"{k} {v}" for k, v in rj.items() if k != "world_corrupted"))
    a = w.get("actuators") or {}
    if a:
        lines.append(f"  actuators: limit {a['tau_max_nm']:.3f} N m, lag {a['lag_s'] * 1e3:.1f} ms, "
                     f"delay {a['delay_ticks']} tick(s); max applied {a['max_abs_applied_nm']:.3f} N m, "
                     f"saturated ticks {a['saturated_ticks']}")
    for f in summary.get("faults") or []:
        lines.append(f"  fault {f['spec']}: {f['t_s']:g} .. {f['t_end_s']:g} s")
    for p in w.get("pushes") or []:
        lines.append(f"  push at {p['t_s']:.3f} s: dv {p['dv_mps']:+.3f} m/s, "
                     f"dtheta_rate {p['dtheta_rate_radps']:+.3f} rad/s")
    return "\n".join(lines)


def _format_link(summary) -> str:
    link = summary.get("link")
    if not link:
        return ""
    g, fw, mock = link.get("ground") or {}, link.get("firmware") or {}, link.get("mock") or {}
    lines = [f"link: {link.get('kind')}"
             + (f", released {link['release_at_boot_s']:.3f} s after boot"
                if link.get("release_at_boot_s") is not None else ", never released")]
    lines.append(f"  ground -> vehicle: {g.get('bytes_tx', 0)} B, {g.get('frames_tx', 0)} frames; "
                 f"vehicle -> ground: {g.get('bytes_rx', 0)} B, {g.get('frames_rx', 0)} frames")
    drops = {k: v for k, v in fw.items() if ("drop" in k or "overflow" in k) and v}
    lines.append("  firmware drops: " + (", ".join(f"{k} {v}" for k, v in drops.items()) or "none"))
    if fw.get("keyed"):
        sig = {k: v for k, v in fw.items()
               if (k.startswith(("sig_", "refused_unsigned", "unsigned_", "key_"))) and v}
        lines.append("  signing: " + ", ".join(f"{k} {v}" for k, v in sig.items()))
    for direction in ("ground_to_vehicle", "vehicle_to_ground"):
        d = mock.get(direction)
        if not isinstance(d, dict):
            continue
        lost = {k: v for k, v in (d.get("dropped") or {}).items() if v}
        if d.get("bytes_corrupted"):
            lost["corrupted"] = d["bytes_corrupted"]
        lat = d.get("latency_s") or {}
        lat_txt = (f", latency mean {lat['mean'] * 1e3:.1f} ms, max {lat['max'] * 1e3:.1f} ms"
                   if lat.get("mean") is not None else "")
        lines.append(f"  mock {direction.replace('_', ' ')}: {d.get('bytes_delivered', 0)} B delivered"
                     + lat_txt + "; " + (", ".join(f"{k} {v}" for k, v in lost.items()) or "no loss"))
    lat = g.get("command_latency_s") or {}
    if lat.get("n"):
        lines.append(f"  command latency: {lat['n']} acks, min {lat['min'] * 1e3:.1f} ms, "
                     f"mean {lat['mean'] * 1e3:.1f} ms, max {lat['max'] * 1e3:.1f} ms")
    rates = g.get("telemetry_rates_hz") or {}
    counts = g.get("frames_rx_by_type") or {}
    if counts:
        lines.append("  received: " + ", ".join(
            f"{k} {v}" + (f" ({rates[k]:.1f} Hz)" if k in rates else "") for k, v in sorted(counts.items())))
    bad = g.get("bad_frames_rx")
    if bad:
        lines.append("  ground station dropped: " + (", ".join(f"{k} {v}" for k, v in bad.items())
                                                     if isinstance(bad, dict) else f"{bad} bad frames"))
    if g.get("failures"):
        lines.append("  GCS failures: " + "; ".join(g["failures"]))
    return "\n".join(lines)


def read_key_file(path) -> bytes:
    """A ``pytwip keygen`` file: the 32-byte signing key as 64 hex characters."""
    text = Path(path).read_text().strip()
    if len(text) != 64:
        raise ValueError(f"{path}: a signing key file holds 64 hex characters, found {len(text)}")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"{path}: not hexadecimal") from None
    if key == bytes(32):
        raise ValueError(f"{path}: an all-zero key is refused")
    return key


def key_id(key: bytes) -> str:
    """The firmware's fingerprint of a key (twip_link_key_id): SHA-256's first 48 bits."""
    import hashlib
    return hashlib.sha256(key).hexdigest()[:12]


def cmd_keygen(args) -> int:
    import os
    import secrets

    path = Path(args.file)
    key = secrets.token_bytes(32)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if args.force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        print(f"pytwip keygen: {path} exists (use --force to overwrite)", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"pytwip keygen: {e}", file=sys.stderr)
        return 2
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)        # also when --force reused an existing file
        f.write(key.hex() + "\n")
    print(f"wrote a MAVLink 2 signing key to {path} (mode 0600), key id {key_id(key)}")
    return 0


def cmd_sil(args) -> int:
    from hil_sim.runner import SilError, run_sil, write_outputs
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
    if args.gcs and args.link == "none":
        print("pytwip sil: --gcs needs a link (--link spp, ble or ideal)", file=sys.stderr)
        return 2
    if args.link_preset and args.link == "none":
        print("pytwip sil: --link-preset needs a link", file=sys.stderr)
        return 2
    if not (args.wait_timeout > 0):
        print("pytwip sil: --wait-timeout must be positive", file=sys.stderr)
        return 2
    signing_key = None
    if args.signing_key:
        if args.link == "none":
            print("pytwip sil: --signing-key needs a link (--link spp, ble or ideal)", file=sys.stderr)
            return 2
        try:
            signing_key = read_key_file(args.signing_key)
        except (OSError, ValueError) as e:
            print(f"pytwip sil: --signing-key {e}", file=sys.stderr)
            return 2
    from pytwip.paths import PathError, resolve_traj

    try:
        traj_label, traj = resolve_traj(args.traj)
    except (PathError, ValueError) as e:
        print(f"pytwip sil: {e}", file=sys.stderr)
        return 2
    params = _parse_set(args.set)
    try:
        plant_over = _parse_kv_list("--plant", args.plant)
        sensor_over = _parse_kv_list("--sensor", args.sensor)
        _validate_world(args.profile, args.fault, plant_over, sensor_over)
    except (KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"pytwip sil: {msg}", file=sys.stderr)
        return 2
    kwargs = dict(traj=traj, ctrl=args.ctrl.upper(), duration_s=args.duration, seed=args.seed,
                  profile=args.profile, params=params, link=args.link, realtime=args.realtime,
                  link_options={"preset": args.link_preset} if args.link_preset else None,
                  faults=tuple(args.fault or ()), plant_overrides=plant_over or None,
                  sensor_overrides=sensor_over or None, signing_key=signing_key)
    bridge = None
    try:
        if args.gcs:
            from hil_sim.bridge import TcpBridge, parse_endpoint, wait_for_client

            try:
                host, port = parse_endpoint(args.gcs)
                bridge = TcpBridge(host, port)
            except (ValueError, OSError) as e:
                print(f"pytwip sil: {e}", file=sys.stderr)
                return 2
            # the rig's configuration is checked before anyone connects
            _validate_rig(kwargs)
            conn = wait_for_client(bridge, args.wait_timeout)
            if conn is None:
                print(f"pytwip sil: no client connected to {bridge.address} within "
                      f"{args.wait_timeout:g} s", file=sys.stderr)
                return 2
            kwargs.update(ground=bridge.attach(conn, signing_key=signing_key), wait_wall_s=args.wait_timeout)
        result = run_sil(**kwargs)
    except (TwipError, KeyError, ValueError, SilError) as e:
        print(f"pytwip sil: {e}", file=sys.stderr)
        return 2
    finally:
        if bridge is not None:
            bridge.close()
    out = Path(args.out) if args.out else _new_run_dir(Path(traj_label).stem, args.ctrl.upper())
    released = result.summary.get("released", True)
    write_outputs(result, out, plot=not args.no_plot and released)
    if args.json:
        print(json.dumps(json_safe(result.summary), indent=2))
    else:
        if released:
            print(format_summary(result.summary))
        else:
            print(f"twip run: the vehicle was never released (armed in BALANCE/TRACK); "
                  f"ended by {result.summary.get('ended_by')}")
        if not isinstance(traj, str):
            print(traj.describe())
        for text in (_format_world(json_safe(result.summary)), _format_link(json_safe(result.summary))):
            if text:
                print(text)
        print(f"\nwrote {out}/summary.json, log.csv" + ("" if args.no_plot or not released else ", plot.png"))
    if not released:
        print(f"pytwip sil: the vehicle was never armed into BALANCE/TRACK "
              f"({result.summary.get('ended_by')})", file=sys.stderr)
        return 1
    return 0


def _validate_world(profile, faults, plant_over, sensor_over) -> None:
    """Refuse bad --fault/--plant/--sensor before anything runs (clear messages)."""
    from hil_sim.faults import FaultSchedule
    from hil_sim.world import make_world

    make_world(profile, seed=0, plant_overrides=plant_over or None,
               sensor_overrides=sensor_over or None,
               faults=FaultSchedule.from_specs(faults or ()))


def _validate_rig(kwargs) -> None:
    """Refuse bad --traj/--set before waiting for a client (same checks as run_sil)."""
    from pytwip.firmware import TRAJ_PATH, TRAJECTORIES, Firmware, parse_ctrl

    inner, outer = parse_ctrl(kwargs["ctrl"])
    traj = kwargs["traj"]
    if isinstance(traj, str):
        fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj], "CTRL_INNER": inner, "CTRL_OUTER": outer})
    else:                                  # a user's path (PathSpec)
        fw = Firmware({"TRAJ_TYPE": TRAJ_PATH, "CTRL_INNER": inner, "CTRL_OUTER": outer}, path=traj)
    for name, value in (kwargs.get("params") or {}).items():
        fw.set_param(name, value)


def _split_list(text: str):
    return [p.strip() for p in str(text).split(",") if p.strip()]


def compare_config(args):
    """The parsed ``compare`` arguments -> :class:`pytwip.compare.CompareConfig`
    (ValueError with a clear message for a bad list, duration or --set)."""
    from pytwip.compare import CompareConfig, resolve_traj
    from pytwip.firmware import parse_ctrl
    from pytwip.paper import canonical_ctrl

    trajs = _split_list(args.traj)
    if not trajs:
        raise ValueError("--traj needs at least one trajectory")
    for tr in trajs:
        try:
            resolve_traj(tr)
        except ImportError as e:
            raise ValueError(f"--traj {tr}: CSV trajectories need pytwip.paths ({e})") from None
        except OSError as e:
            raise ValueError(f"--traj {tr}: {e}") from None
    ctrls = []
    for c in _split_list(args.ctrl):
        c = canonical_ctrl(c)
        parse_ctrl(c)
        if c not in ctrls:
            ctrls.append(c)
    if not ctrls:
        raise ValueError("--ctrl needs at least one combination")
    if args.duration is not None and not (args.duration > 0 and args.duration < float("inf")):
        raise ValueError("--duration must be positive")
    if args.jobs is not None and args.jobs < 1:
        raise ValueError("--jobs must be at least 1")
    params = _parse_set(args.set)
    if params:                 # the firmware range-checks them once, before any run
        from pytwip.firmware import Firmware, TwipError

        fw = Firmware()
        for name, value in params.items():
            try:
                fw.set_param(name, value)
            except (TwipError, KeyError) as e:
                raise ValueError(f"--set {name}={value:g}: {e}") from None
    return CompareConfig(trajs=tuple(trajs), ctrls=tuple(ctrls), profile=args.profile,
                         seed=args.seed, jobs=args.jobs, link=args.link, params=params,
                         duration_s=args.duration)


def cmd_compare(args, argv=None) -> int:
    from pytwip import compare as cmp
    from pytwip.metrics import json_safe

    try:
        cfg = compare_config(args)
    except ValueError as e:
        print(f"pytwip compare: {e}", file=sys.stderr)
        return 2
    if args.results_md and args.no_plot:
        print("pytwip compare: --results-md needs the figures (drop --no-plot)", file=sys.stderr)
        return 2
    show_bar = not args.json and sys.stderr.isatty()
    result = cmp.run_compare(cfg, progress=show_bar)
    if args.out:
        out = Path(args.out)
    else:
        out = Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-compare"
        k = 1
        while out.exists():
            k += 1
            out = out.with_name(f"{time.strftime('%Y%m%d-%H%M%S')}-compare-{k}")
    figs = cmp.write_outputs(result, out, plot=not args.no_plot)
    if args.results_md:
        cmp.write_results_md(result, args.results_md, figs,
                             cmp.command_line(argv if argv is not None else sys.argv[2:]))
    n_ok = sum(1 for r in result.runs if not r.error)
    if args.json:
        print(json.dumps(json_safe(result.summaries()), indent=2, allow_nan=False))
    else:
        print(cmp.table_markdown(result.runs), end="")
        print()
        print(cmp.timing_text(result))
        print(f"\nwrote {out}/table.md, table.csv, summaries.json"
              + ("" if not figs else ", " + ", ".join(p.name for p in figs.values()))
              + (f"; {args.results_md}" if args.results_md else ""))
    if n_ok < len(result.runs):
        print(f"pytwip compare: {len(result.runs) - n_ok} of {len(result.runs)} runs could not "
              f"start (error rows in the table)", file=sys.stderr)
    return 0 if n_ok else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pytwip", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sil", help="run the firmware in the loop against the simulated vehicle")
    s.add_argument("--traj", type=_traj_arg, default="hexagon", metavar="{circle,trifolium,hexagon,FILE.csv}",
                   help="reference trajectory: a built-in one, or a .csv file with a header "
                        "'t,x,y' (a timed path) or 'x,y,speed' (waypoints), e.g. examples/paths/figure8.csv")
    s.add_argument("--ctrl", default="2S-B", help="INNER-OUTER controller (default 2S-B)")
    s.add_argument("--duration", type=float, default=None,
                   help="simulated seconds after release (default: circle 30, trifolium one period, hexagon two "
                        "laps, a path file its duration, +5 s of final hold when it is not closed)")
    s.add_argument("--seed", type=int, default=0, help="random seed (noise-free paper profile ignores it)")
    s.add_argument("--profile", choices=PROFILES, default="realistic",
                   help="simulated world: realistic (default: MPU-6050 device model with noise, bias and "
                        "DLPF delay, UWB noise/bias/NLOS/outliers/dropouts, motor lag, torque limit, one "
                        "tick of delay) or paper (exact sensors, ideal motors: the paper's simulation)")
    s.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault (t = 0 at release): uwb-dropout@T+D, uwb-nlos@T+D:BIAS[:ANCHOR], "
                        "push@T:IMPULSE (N s, forward), imu-stuck@T+D, encoder-glitch@T[:left|right|both], "
                        "link-loss@T+D; repeatable")
    s.add_argument("--plant", action="append", metavar="NAME=V[,NAME=V]",
                   help="override the simulated vehicle's parameters (m, M_w, r, l, J_w, J_theta, "
                        "J_delta, D, g); the firmware keeps its nominal model; repeatable")
    s.add_argument("--sensor", action="append", metavar="GROUP.NAME=V[,...]",
                   help="override the world's sensor/actuator figures (uwb.sigma_m, uwb.outlier_p, "
                        "enc.cpr, act.tau_max_nm, act.lag_s, act.delay_ticks, imu.<device option>, ...); "
                        "realistic profile; repeatable")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter (range-checked by the firmware); repeatable")
    s.add_argument("--out", default=None, help="output folder (default: a new folder under runs/)")
    s.add_argument("--json", action="store_true", help="print summary.json to stdout")
    s.add_argument("--no-plot", action="store_true", help="skip plot.png")
    s.add_argument("--link", choices=LINK_CHOICES, default="spp",
                   help="command link: mocked Bluetooth SPP (default) or BLE UART, an ideal wire, "
                        "or none (the rig calls the firmware's C API, no MAVLink)")
    s.add_argument("--link-preset", default=None, metavar="NAME",
                   help="a named link configuration of hil_sim.btlink.PRESETS (e.g. hc05-57600, "
                        "nus-zephyr-50ms); default: the section-8 figures")
    s.add_argument("--gcs", metavar="tcp:HOST:PORT", default=None,
                   help="listen there for one MAVLink client (pymavlink, MAVProxy) and bridge it to "
                        "the vehicle through the link, instead of the scripted ground station")
    s.add_argument("--realtime", action="store_true", help="pace simulated time to the wall clock")
    s.add_argument("--wait-timeout", type=float, default=300.0, metavar="S",
                   help="with --gcs: wall-clock seconds to wait for the client to connect, and "
                        "again for it to arm the vehicle into BALANCE/TRACK (default 300)")
    s.add_argument("--signing-key", metavar="FILE", default=None,
                   help="provision the firmware with this key (pytwip keygen) and sign the "
                        "ground station's frames (docs/security.md)")
    s.set_defaults(func=cmd_sil)

    c = sub.add_parser("compare", help="the paper's six-controller comparison (Table 7, Figs 10-12)")
    c.add_argument("--traj", default="circle,trifolium,hexagon", metavar="LIST",
                   help="comma list of trajectories (default circle,trifolium,hexagon)")
    c.add_argument("--ctrl", default="P-D,P-B,S-D,S-B,2S-D,2S-B", metavar="LIST",
                   help="comma list of INNER-OUTER combinations (default all six)")
    c.add_argument("--profile", choices=PROFILES, default="paper",
                   help="simulated world: paper (default: the paper's simulation) or realistic")
    c.add_argument("--seed", type=int, default=0, help="random seed (every run)")
    c.add_argument("--jobs", type=int, default=None,
                   help="worker processes (default os.cpu_count())")
    c.add_argument("--link", choices=LINK_CHOICES, default="spp",
                   help="command link of every run (default spp; none: direct C API)")
    c.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter in every run; repeatable")
    c.add_argument("--duration", type=float, default=None,
                   help="simulated seconds after release (default per trajectory, as sil)")
    c.add_argument("--out", default=None, help="output folder (default: a new folder under runs/)")
    c.add_argument("--json", action="store_true",
                   help="print the per-run summaries as a JSON list (no table, no progress bar)")
    c.add_argument("--no-plot", action="store_true", help="skip the compare_<traj>.png figures")
    c.add_argument("--results-md", default=None, metavar="FILE",
                   help="write the results document there (figures copied to FILE's stem/ "
                        "beside it; discussion from <stem>_discussion.md)")
    c.set_defaults(func=cmd_compare)
    w = sub.add_parser("sweep", help="run a Monte Carlo study (a TOML file) on the batch runner")
    w.add_argument("study", help="study file (TOML; see examples/studies/ and docs/performance.md)")
    w.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local: worker processes on every core of this machine (default); "
                        "dask: a Dask distributed cluster (a LocalCluster, or --address)")
    w.add_argument("--address", default=None, metavar="tcp://HOST:8786",
                   help="with --engine dask: the scheduler of an existing cluster")
    w.add_argument("--workers", type=int, default=None,
                   help="worker processes (local engine / LocalCluster; default: all cores)")
    w.add_argument("--runs", type=int, default=None,
                   help="override the study's runs per controller x trajectory")
    w.add_argument("--out", default=None, help="output folder (default: a new folder under runs/)")
    w.add_argument("--format", choices=("auto", "parquet", "csv"), default="auto",
                   help="result file: parquet when pyarrow is installed (auto), else csv")
    w.add_argument("--no-plot", action="store_true", help="skip the summary plots")
    w.add_argument("--json", action="store_true", help="print study.json to stdout")
    w.set_defaults(func=cmd_sweep)
    b = sub.add_parser("bench", help="measure the SIL's speed: real-time factor per trajectory, "
                                     "end-to-end time, per-tick split, pure-Python reference")
    b.add_argument("--traj", action="append", choices=TRAJ_CHOICES, metavar="TRAJ",
                   help="trajectory to measure (repeatable; default: hexagon, circle, trifolium)")
    b.add_argument("--json", action="store_true", help="print the figures as JSON")
    b.add_argument("--repeat", type=int, default=3, metavar="N",
                   help="runs per figure, the best is reported (default 3)")
    b.set_defaults(func=cmd_bench)
    k = sub.add_parser("keygen", help="write a new MAVLink 2 signing key (64 hex characters, mode 0600)")
    k.add_argument("file", help="key file to create")
    k.add_argument("--force", action="store_true", help="overwrite an existing file")
    k.set_defaults(func=cmd_keygen)
    return p


def cmd_sweep(args) -> int:
    from pytwip.metrics import json_safe
    from pytwip.sweep import StudyError, format_summary, load_study, run_sweep

    try:
        study = load_study(args.study)
        if args.runs is not None:
            if args.runs < 1:
                raise StudyError("--runs must be >= 1")
            study.runs = args.runs
        if args.workers is not None and args.workers < 1:
            raise StudyError("--workers must be >= 1")
        out = Path(args.out) if args.out else _new_run_dir("sweep", study.name)
        res = run_sweep(study, engine=args.engine, workers=args.workers, address=args.address,
                        out_dir=out, fmt=args.format, plots=not args.no_plot)
    except StudyError as e:
        print(f"pytwip sweep: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(json_safe(res.summary), indent=2))
    else:
        print(format_summary(res.summary))
        print(f"  output: {out}")
    return 0


def cmd_bench(args) -> int:
    from pytwip.bench import main_bench

    if args.repeat < 1:
        print("pytwip bench: --repeat must be >= 1", file=sys.stderr)
        return 2
    return main_bench(args.traj, args.json, args.repeat)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.func is cmd_compare:
        raw = list(sys.argv[1:] if argv is None else argv)
        return cmd_compare(args, raw[raw.index("compare") + 1:] if "compare" in raw else [])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
