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
``link-loss@T+D``, ``tick-stall@T+D``, ``tick-jump@T:N``, ``link-garbage@T+D:BYTES_PER_S``; t = 0 at release;
``--start-tick N`` starts the board's tick counter at N); ``--plant m=2.4,l=0.12`` changes the
simulated vehicle (not the firmware's model); ``--sensor uwb.sigma_m=0.2``
the world's sensor and actuator figures.

    pytwip mc [--population NAME] [--path P] [-n N] [--seed0 S] [--push J] [--out DIR]

runs N vehicles of a population (hil_sim.world.POPULATIONS) on a path through the
batch runner (``pytwip.mc``): percentiles, falls, issue 15's targets, histograms,
a report.

    pytwip bench [--traj T ...] [--json] [--repeat N]

measures the SIL's speed (``pytwip.bench``): the real-time factor of
``pytwip sil`` per trajectory, the end-to-end time of one ``pytwip sil``, the
cost per control tick by component.

Every command checks its input before any work starts (one line on stderr,
exit status 2; the limits are ``pytwip.limits``); the exit codes are those of
``pytwip.cliutil`` (``pytwip --help``). ``--traj``/``--ctrl`` lists are
comma-separated and/or repeated; ``--jobs`` is the one spelling of the worker
count (``sweep --workers`` a hidden alias).

Start-up: this module's top imports only argparse, ``pytwip.limits`` and
``pytwip.cliutil``, so that ``pytwip --help`` (and a refused option) answers
without loading the compiled firmware, the simulator (``hil_sim``), numpy or
matplotlib. Each sub-command imports what it needs when it runs; those imports
are marked ``# LAZY`` (tests/apps/test_layers.py checks that --help loads none of it).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import secrets
import sys
import time
from pathlib import Path

from pytwip import limits
from pytwip.cliutil import (EXIT_BAD_INPUT, EXIT_CODES_TEXT, EXIT_DIVERGED, EXIT_NOT_RELEASED,
                            BadInput, OutDir, Parser, check_writable_file, float_arg, int_arg,
                            progress, run_main, split_items, strict_float)

TRAJ_CHOICES = ("circle", "trifolium", "hexagon")
PROFILES = ("paper", "realistic")
#: each command's default world: sil simulates the vehicle as it would be
#: (realistic), compare reproduces the paper's Table 7 (paper)
PROFILE_DEFAULT = {"sil": "realistic", "compare": "paper"}
LINK_CHOICES = ("spp", "ble", "ideal", "none")


def _traj_arg(value: str) -> str:
    """--traj: a built-in name or an existing .csv file (parsed later, in cmd_sil)."""
    if value in TRAJ_CHOICES:
        return value
    if Path(value).is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is a folder, not a .csv file")
    if value.lower().endswith(".csv") and Path(value).is_file():
        return value
    if value.lower().endswith(".csv"):
        raise argparse.ArgumentTypeError(f"no such file: {value!r}")
    raise argparse.ArgumentTypeError(
        f"invalid choice: {value!r} (choose from {', '.join(repr(c) for c in TRAJ_CHOICES)} "
        f"or an existing .csv file)")


def _new_run_dir(traj: str, ctrl: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    # one folder under runs/ whatever the labels hold (a study's name, a file's stem)
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in f"{traj}-{ctrl}")
    base = Path("runs") / f"{stamp}-{safe.strip('.') or 'run'}"
    d, k = base, 1
    while d.exists():
        k += 1
        d = base.with_name(f"{base.name}-{k}")
    return d


def _parse_set(items):
    """``--set NAME=VALUE`` items -> {NAME: value}; BadInput for anything that is
    not NAME=NUMBER (the firmware range-checks the values later, before the run)."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise BadInput(f"--set expects NAME=VALUE, got {item!r}")
        if not value.strip():
            raise BadInput(f"--set {name}: no value after '='")
        v = strict_float(value.strip(), f"--set {name}")
        out[name.upper()] = v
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
            out[name.strip()] = strict_float(value.strip(), f"{flag} {name.strip()}")
    return out


def _format_world(summary) -> str:
    w = summary.get("world")
    if not w:
        return ""
    lines = [f"world: {w.get('profile')} (seed {w.get('seed')}, IMU {w.get('imu_model')})"]
    if w.get("config", {}).get("plant_overrides"):
        lines.append("  plant overrides: " + ", ".join(
            f"{k}={v:g}" for k, v in w["config"]["plant_overrides"].items()))
    veh = summary.get("vehicle") or {}
    if veh.get("drawn"):
        lines.append(f"  vehicle drawn from population {veh.get('population')}: " + ", ".join(
            f"{k}={v:.4g}" for k, v in veh["drawn"].items()))
    u = w.get("uwb") or {}
    lines.append("  UWB ranges: " + ", ".join(f"{k} {v}" for k, v in u.items()))
    rj = summary.get("uwb_rejections") or {}
    if rj:
        lines.append("  firmware: " + ", ".join(
            f"{k} {v}" for k, v in rj.items() if k != "world_corrupted"))
    a = w.get("actuators") or {}
    mo = w.get("motor")
    if a and mo:                          # the gearmotor world (docs/model.md §5.13)
        lines.append(f"  gearmotors: delay {a['delay_ticks']} tick(s); max applied "
                     f"{a['max_abs_applied_nm']:.3f} N m, peak current {mo['peak_current_a']:.2f} A "
                     f"(driver limit hit in {mo['current_limited_substeps']} substeps), peak wheel "
                     f"speed {mo['peak_wheel_speed_radps']:.1f} rad/s = "
                     f"{100 * mo['peak_wheel_speed_frac_free']:.0f} % of free run, max |duty| "
                     f"{mo['max_abs_duty']:.2f}, backlash closures {mo['backlash_closures']}")
        lines.append(f"  battery: min {mo['min_batt_v']:.2f} V, end {mo['batt_v_end']:.2f} V, charge "
                     f"{mo['soc_start']:.2f} -> {mo['soc_end']:.4f} ({mo['charge_used_mah']:.1f} mA h)")
    elif a:
        lines.append(f"  actuators: limit {a['tau_max_nm']:.3f} N m, lag {a['lag_s'] * 1e3:.1f} ms, "
                     f"delay {a['delay_ticks']} tick(s); max applied {a['max_abs_applied_nm']:.3f} N m, "
                     f"saturated ticks {a['saturated_ticks']}")
    for f in summary.get("faults") or []:
        lines.append(f"  fault {f['spec']}: {f['t_s']:g} .. {f['t_end_s']:g} s")
    for r in summary.get("fault_reactions") or []:
        when = (f" at {r['t_reaction_s']:.3f} s ({r['after_s']:.3f} s after the onset)"
                if r.get("t_reaction_s") is not None else "")
        lines.append(f"  firmware's reaction to {r['spec']}: {r['reaction']}{when}")
    if summary.get("start_tick"):
        lines.append(f"  firmware tick counter started at {summary['start_tick']}")
    if summary.get("fell_while_armed"):
        lines.append(f"  FELL WHILE ARMED at {summary['fell_while_armed_t_s']:.3f} s (the body past "
                     f"the tip angle while the firmware reported itself armed)")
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
    return hashlib.sha256(key).hexdigest()[:12]


def cmd_keygen(args) -> int:
    if not str(args.file).strip():
        print("pytwip keygen: the key file name is empty", file=sys.stderr)
        return EXIT_BAD_INPUT
    path = Path(args.file)
    if path.is_dir():
        print(f"pytwip keygen: {path} is a folder", file=sys.stderr)
        return EXIT_BAD_INPUT
    key = secrets.token_bytes(32)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if args.force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        print(f"pytwip keygen: {path} exists (use --force to overwrite)", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"pytwip keygen: cannot create {path}: {e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)        # also when --force reused an existing file
        f.write(key.hex() + "\n")
    print(f"wrote a MAVLink 2 signing key to {path} (mode 0600), key id {key_id(key)}")
    return 0


def _bad(cmd: str, msg) -> int:
    print(f"pytwip {cmd}: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def cmd_sil(args) -> int:
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from hil_sim.bridge import TcpBridge, parse_endpoint, wait_for_client
    from hil_sim.runner import SilError, make_command_link, run_sil
    from pytwip.firmware import TwipError, parse_ctrl
    from pytwip.metrics import format_summary, json_safe
    from pytwip.paths import PathError, resolve_traj
    from pytwip.report import write_outputs

    try:
        parse_ctrl(args.ctrl)
    except ValueError as e:
        return _bad("sil", e)
    if args.gcs and args.link == "none":
        return _bad("sil", "--gcs needs a link (--link spp, ble or ideal)")
    if args.link_preset and args.link == "none":
        return _bad("sil", "--link-preset needs a link")
    if args.link_preset:
        try:
            make_command_link(args.link, options={"preset": args.link_preset})
        except ValueError as e:
            return _bad("sil", e)
    signing_key = None
    if args.signing_key:
        if args.link == "none":
            return _bad("sil", "--signing-key needs a link (--link spp, ble or ideal)")
        try:
            signing_key = read_key_file(args.signing_key)
        except (OSError, ValueError) as e:
            return _bad("sil", f"--signing-key {e}")
    try:
        traj_label, traj = resolve_traj(args.traj)
    except (PathError, ValueError) as e:
        return _bad("sil", e)
    try:
        params = _parse_set(args.set)
        plant_over = _parse_kv_list("--plant", args.plant)
        sensor_over = _parse_kv_list("--sensor", args.sensor)
        _validate_world(args.profile, args.fault, plant_over, sensor_over, args.population,
                        args.seed)
    except (KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        return _bad("sil", msg)
    kwargs = dict(traj=traj, ctrl=args.ctrl.upper(), duration_s=args.duration, seed=args.seed,
                  profile=args.profile, params=params, link=args.link, realtime=args.realtime,
                  link_options={"preset": args.link_preset} if args.link_preset else None,
                  faults=tuple(args.fault or ()), plant_overrides=plant_over or None,
                  sensor_overrides=sensor_over or None, signing_key=signing_key,
                  population=args.population, start_tick=args.start_tick)
    try:
        # the rig's configuration (--set values, the run's length) is checked
        # before anything runs or anyone connects
        _validate_rig(kwargs)
        out = OutDir.check(args.out, "sil",
                           _new_run_dir(Path(traj_label).stem, args.ctrl.upper()))
    except (TwipError, KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        return _bad("sil", msg)
    bridge = None
    written = False
    try:
        try:
            out.prepare()
        except BadInput as e:
            return _bad("sil", e)
        try:
            if args.gcs:
                try:
                    host, port = parse_endpoint(args.gcs)
                    bridge = TcpBridge(host, port)
                except (ValueError, OSError) as e:
                    return _bad("sil", e)
                conn = wait_for_client(bridge, args.wait_timeout)
                if conn is None:
                    return _bad("sil", f"no client connected to {bridge.address} within "
                                       f"{args.wait_timeout:g} s")
                kwargs.update(ground=bridge.attach(conn, signing_key=signing_key),
                              wait_wall_s=args.wait_timeout)
            result = run_sil(**kwargs)
        except (TwipError, KeyError, ValueError, SilError) as e:
            return _bad("sil", e)
        finally:
            if bridge is not None:
                bridge.close()
        released = result.summary.get("released", True)
        out.clear_previous()
        write_outputs(result, out.path, plot=not args.no_plot and released)
        written = True
    finally:
        if not written:
            out.discard()
    out = out.path
    if args.json:
        print(json.dumps(json_safe(result.summary), indent=2))
    else:
        print(_run_header("sil", args, f"{traj_label} with {args.ctrl.upper()}"))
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
        return EXIT_NOT_RELEASED
    if result.summary.get("diverged"):
        at = result.summary.get("diverged_at_s")
        print("pytwip sil: the vehicle diverged (fell)"
              + (f" at t = {at:.3f} s" if isinstance(at, (int, float)) else "")
              + f"; the outputs are written (exit status {EXIT_DIVERGED})", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


def _run_header(cmd: str, args, what: str) -> str:
    """The first printed line: what ran, in which world (and whose default that is)."""
    other = "compare" if cmd == "sil" else "sil"
    prof = f"{args.profile} profile"
    if args.profile == PROFILE_DEFAULT[cmd]:
        prof += (f" ({cmd}'s default; pytwip {other} defaults to "
                 f"{PROFILE_DEFAULT[other]})")
    return f"pytwip {cmd}: {what}, {prof}, seed {args.seed}, link {args.link}"


def _validate_world(profile, faults, plant_over, sensor_over, population=None,
                    seed=0) -> None:
    """Refuse bad --fault/--plant/--sensor/--population before anything runs (clear messages)."""
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from hil_sim.faults import FaultSchedule
    from hil_sim.world import WorldError, resolve

    try:
        resolve(profile, 1, sensor=sensor_over or None, plant=plant_over or None, seeds=[seed],
                population=population)
    except WorldError as e:
        raise ValueError(str(e)) from None
    FaultSchedule.from_specs(faults or ())


def _validate_rig(kwargs) -> None:
    """Refuse bad --traj/--set before waiting for a client (same checks as run_sil)."""
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from hil_sim.runner import check_run_length
    from hil_sim.world import resolve, uwb_period_ticks
    from pytwip.firmware import TRAJ_PATH, TRAJECTORIES, Firmware, TwipError, parse_ctrl

    inner, outer = parse_ctrl(kwargs["ctrl"])
    traj = kwargs["traj"]
    if isinstance(traj, str):
        fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[traj], "CTRL_INNER": inner, "CTRL_OUTER": outer})
    else:                                  # a user's path (PathSpec)
        fw = Firmware({"TRAJ_TYPE": TRAJ_PATH, "CTRL_INNER": inner, "CTRL_OUTER": outer}, path=traj)
    for name, value in (kwargs.get("params") or {}).items():
        try:
            fw.set_param(name, value)
        except TwipError as e:
            raise ValueError(f"--set {name}={value:g}: {e}") from None
    duration = kwargs.get("duration_s")
    rate = fw.get_param("SYS_RATE_HZ")
    check_run_length(fw.run_duration_s() if duration is None else duration, rate)
    # the world's UWB ranging period is a whole number of these control ticks
    world = resolve(kwargs["profile"], 1, sensor=kwargs.get("sensor_overrides"))
    uwb_period_ticks(float(world["uwb.rate_hz"][0]), rate)


def _split_list(values):
    """A --traj/--ctrl value: a comma list, or (repeated option) a list of them."""
    return split_items([values] if isinstance(values, str) else values)


def compare_config(args):
    """The parsed ``compare`` arguments -> :class:`pytwip.compare.CompareConfig`
    (ValueError with a clear message for a bad list, duration or --set)."""
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from hil_sim.runner import check_run_length
    from pytwip.compare import CompareConfig, resolve_traj
    from pytwip.firmware import Firmware, TwipError, parse_ctrl
    from pytwip.paper import canonical_ctrl

    trajs = _split_list(args.traj if args.traj is not None else DEFAULT_COMPARE_TRAJS)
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
    for c in _split_list(args.ctrl if args.ctrl is not None else DEFAULT_COMPARE_CTRLS):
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
    fw = Firmware()
    for name, value in params.items():     # the firmware range-checks them once, before any run
        try:
            fw.set_param(name, value)
        except (TwipError, KeyError) as e:
            raise ValueError(f"--set {name}={value:g}: {e}") from None
    if args.duration is not None:
        check_run_length(args.duration, fw.get_param("SYS_RATE_HZ"))
    return CompareConfig(trajs=tuple(trajs), ctrls=tuple(ctrls), profile=args.profile,
                         seed=args.seed, jobs=args.jobs, link=args.link, params=params,
                         duration_s=args.duration)


def cmd_compare(args, argv=None) -> int:
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from pytwip import compare as cmp
    from pytwip.metrics import json_safe

    try:
        cfg = compare_config(args)
        if args.results_md and args.no_plot:
            raise BadInput("--results-md needs the figures (drop --no-plot)")
        if args.results_md:
            check_writable_file(args.results_md, "--results-md")
        stamp = time.strftime("%Y%m%d-%H%M%S")
        default = Path("runs") / f"{stamp}-compare"
        k = 1
        while default.exists():
            k += 1
            default = default.with_name(f"{stamp}-compare-{k}")
        out = OutDir.check(args.out, "compare", default)
        out.prepare()
    except ValueError as e:
        return _bad("compare", e)
    written = False
    try:
        if not args.json:
            print(_run_header("compare", args, f"{len(cfg.trajs) * len(cfg.ctrls)} runs "
                                               f"({', '.join(cfg.trajs)} x {', '.join(cfg.ctrls)})"),
                  flush=True)
        result = cmp.run_compare(cfg, progress=not args.json)
        out.clear_previous()
        figs = cmp.write_outputs(result, out.path, plot=not args.no_plot)
        written = True
    finally:
        if not written:
            out.discard()
    out = out.path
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
    return 0 if n_ok else EXIT_NOT_RELEASED


_DURATION = float_arg(0.0, limits.MAX_DURATION_S, lo_open=True, unit="s")
_WAIT = float_arg(0.0, limits.MAX_WAIT_TIMEOUT_S, lo_open=True, unit="s")
_SEED = int_arg(0, limits.MAX_SEED)
_TICK = int_arg(0, 2 ** 32 - 1)
_JOBS = int_arg(1, limits.MAX_JOBS)
_RUNS = int_arg(1, limits.MAX_RUNS)
_REPEAT = int_arg(1, limits.MAX_REPEAT)
_PUSH = float_arg(0.0, 100.0, unit="N s")
DEFAULT_COMPARE_TRAJS = "circle,trifolium,hexagon"
DEFAULT_COMPARE_CTRLS = "P-D,P-B,S-D,S-B,2S-D,2S-B"
_OUT_HELP = ("output folder: new, empty, or the folder of a previous run of the same command "
             "(its files are replaced); anything else is refused (default: a new folder under runs/)")


def _version() -> str:
    # LAZY: importlib.metadata (about 10 ms) only for --version
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pytwip")
    except PackageNotFoundError:
        return "(not installed: a source checkout)"


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = Parser(prog="pytwip", description=__doc__.split("\n\n")[0], epilog=EXIT_CODES_TEXT,
               formatter_class=fmt)
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="{sil,compare,sweep,mc,bench,keygen}")
    s = sub.add_parser("sil", help="run the firmware in the loop against the simulated vehicle",
                       epilog=EXIT_CODES_TEXT, formatter_class=fmt)
    s.add_argument("--traj", type=_traj_arg, default="hexagon", metavar="{circle,trifolium,hexagon,FILE.csv}",
                   help="reference trajectory: a built-in one, or a .csv file with a header "
                        "'t,x,y' (a timed path) or 'x,y,speed' (waypoints), e.g. examples/paths/figure8.csv")
    s.add_argument("--ctrl", default="2S-B", help="INNER-OUTER controller (default 2S-B)")
    s.add_argument("--duration", type=_DURATION, default=None, metavar="S",
                   help="simulated seconds after release, at most %g (default: the firmware's for the "
                        "configured trajectory: circle 30, trifolium one "
                        "period, hexagon two laps, a path file its duration, +5 s of final hold when it "
                        "is not closed)" % limits.MAX_DURATION_S)
    s.add_argument("--seed", type=_SEED, default=0,
                   help="random seed, 0..2**32-1 (noise-free paper profile ignores it)")
    s.add_argument("--profile", choices=PROFILES, default=PROFILE_DEFAULT["sil"],
                   help="simulated world: realistic (the default of sil; pytwip compare defaults to paper: "
                        "MPU-6050 device model with noise, bias and "
                        "DLPF delay, UWB noise/bias/NLOS/outliers/dropouts, motor lag, torque limit, one "
                        "tick of delay) or paper (exact sensors, ideal motors: the paper's simulation)")
    s.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault (t = 0 at release): uwb-dropout@T+D, uwb-nlos@T+D:BIAS[:ANCHOR], "
                        "push@T:IMPULSE (N s, forward), imu-stuck@T+D, encoder-glitch@T[:left|right|both], "
                        "link-loss@T+D, tick-stall@T+D (the board repeats its tick number), "
                        "tick-jump@T:N (the tick counter jumps by N, negative: back), "
                        "link-garbage@T+D:BYTES_PER_S (random bytes into the vehicle's link); repeatable")
    s.add_argument("--start-tick", type=_TICK, default=0, metavar="N",
                   help="the board's tick counter at the run's first tick (the boot), 0..2**32-1 "
                        "(e.g. 4294961296 = 2**32 - 6000 crosses the counter's wrap 30 s after the "
                        "boot at 200 Hz: about 10 s after the realistic stand's release)")
    s.add_argument("--plant", action="append", metavar="NAME=V[,NAME=V]",
                   help="override the simulated vehicle's parameters (m, M_w, r, l, J_w, J_theta, "
                        "J_delta, D, g); the firmware keeps its nominal model; repeatable")
    s.add_argument("--population", default=None, metavar="NAME",
                   help="the population the vehicle is drawn from by its seed (nominal, default, "
                        "stress; hil_sim.world.POPULATIONS; default: the profile's, realistic "
                        "'default', paper 'nominal'); --plant/--sensor names are not drawn")
    s.add_argument("--sensor", action="append", metavar="GROUP.NAME=V[,...]",
                   help="override the world's sensor/actuator figures (uwb.sigma_m, uwb.outlier_p, "
                        "enc.cpr, act.tau_max_nm, act.lag_s, act.delay_ticks, imu.<device option>, ...); "
                        "realistic profile; repeatable")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter (range-checked by the firmware); repeatable")
    s.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP)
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
    s.add_argument("--wait-timeout", type=_WAIT, default=300.0, metavar="S",
                   help="with --gcs: wall-clock seconds to wait for the client to connect, and "
                        "again for it to arm the vehicle into BALANCE/TRACK (default 300, "
                        "at most %g)" % limits.MAX_WAIT_TIMEOUT_S)
    s.add_argument("--signing-key", metavar="FILE", default=None,
                   help="provision the firmware with this key (pytwip keygen) and sign the "
                        "ground station's frames (docs/security.md)")
    s.set_defaults(func=cmd_sil)

    c = sub.add_parser("compare", help="the paper's six-controller comparison (Table 7, Figs 10-12)",
                       epilog=EXIT_CODES_TEXT, formatter_class=fmt)
    c.add_argument("--traj", action="append", default=None, metavar="LIST",
                   help="trajectories: built-in names or .csv files, comma-separated and/or "
                        "repeated (default %s)" % DEFAULT_COMPARE_TRAJS)
    c.add_argument("--ctrl", action="append", default=None, metavar="LIST",
                   help="INNER-OUTER combinations, comma-separated and/or repeated (default all six)")
    c.add_argument("--profile", choices=PROFILES, default=PROFILE_DEFAULT["compare"],
                   help="simulated world: paper (the default of compare, which reproduces the paper's "
                        "Table 7; pytwip sil defaults to realistic) or realistic")
    c.add_argument("--seed", type=_SEED, default=0, help="random seed (every run), 0..2**32-1")
    c.add_argument("-j", "--jobs", type=_JOBS, default=None, metavar="N",
                   help="worker processes, 1..%d (default: every core)" % limits.MAX_JOBS)
    c.add_argument("--link", choices=LINK_CHOICES, default="spp",
                   help="command link of every run (default spp; none: direct C API)")
    c.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter in every run; repeatable")
    c.add_argument("--duration", type=_DURATION, default=None, metavar="S",
                   help="simulated seconds after release, at most %g (default per trajectory, "
                        "as sil)" % limits.MAX_DURATION_S)
    c.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP)
    c.add_argument("--json", action="store_true",
                   help="print the per-run summaries as a JSON list (no table, no progress bar)")
    c.add_argument("--no-plot", action="store_true", help="skip the compare_<traj>.png figures")
    c.add_argument("--results-md", default=None, metavar="FILE",
                   help="write the results document there (figures copied to FILE's stem/ "
                        "beside it; discussion from <stem>_discussion.md)")
    c.set_defaults(func=cmd_compare)
    w = sub.add_parser("sweep", help="run a Monte Carlo study (a TOML file) on the batch runner",
                       epilog="the world is the study file's [study] profile (default paper).\n\n"
                              + EXIT_CODES_TEXT, formatter_class=fmt)
    w.add_argument("study", help="study file (TOML; see examples/studies/ and docs/performance.md)")
    w.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local: worker processes on every core of this machine (default); "
                        "dask: a Dask distributed cluster (a LocalCluster, or --address)")
    w.add_argument("--address", default=None, metavar="tcp://HOST:8786",
                   help="with --engine dask: the scheduler of an existing cluster")
    w.add_argument("-j", "--jobs", type=_JOBS, default=None, metavar="N", dest="jobs",
                   help="worker processes, 1..%d (local engine / LocalCluster; default: every "
                        "core)" % limits.MAX_JOBS)
    # the former spelling, kept as a hidden alias of --jobs (README)
    w.add_argument("--workers", type=_JOBS, dest="jobs", help=argparse.SUPPRESS)
    w.add_argument("--runs", type=_RUNS, default=None, metavar="N",
                   help="override the study's runs per controller x trajectory (1..%d)"
                        % limits.MAX_RUNS)
    w.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP)
    w.add_argument("--format", choices=("auto", "parquet", "csv"), default="auto",
                   help="result file: parquet when pyarrow is installed (auto), else csv")
    w.add_argument("--no-plot", action="store_true", help="skip the summary plots")
    w.add_argument("--json", action="store_true", help="print study.json to stdout")
    w.set_defaults(func=cmd_sweep)
    m = sub.add_parser("mc", help="a population benchmark: N vehicles of a population on a path "
                                  "(percentiles, falls, the issue's targets, histograms, report)",
                       epilog="vehicle k is `pytwip sil --seed SEED0+k --population POP --link none`."
                              "\n\n" + EXIT_CODES_TEXT, formatter_class=fmt)
    m.add_argument("--population", default=None, metavar="NAME",
                   help="nominal, default or stress (hil_sim.world.POPULATIONS; default: the "
                        "profile's, realistic 'default', paper 'nominal')")
    m.add_argument("--path", "--traj", dest="path", choices=TRAJ_CHOICES, default="circle",
                   help="the built-in path (default circle)")
    m.add_argument("-n", type=_RUNS, default=500, metavar="N",
                   help="vehicles (default 500, at most %d)" % limits.MAX_RUNS)
    m.add_argument("--seed0", type=_SEED, default=0, help="seed of vehicle 0 (default 0)")
    m.add_argument("--profile", choices=PROFILES, default="realistic",
                   help="simulated world (default realistic)")
    m.add_argument("--controller", "--ctrl", dest="ctrl", default="2S-B",
                   help="INNER-OUTER controller (default 2S-B)")
    m.add_argument("--push", type=_PUSH, default=0.0, metavar="J",
                   help="shove each vehicle once with J N s at a random time and direction "
                        "(pytwip.mc; default 0: no push)")
    m.add_argument("--duration", type=_DURATION, default=None, metavar="S",
                   help="simulated seconds after release (default: the path's, as sil)")
    m.add_argument("--plant", action="append", metavar="NAME=V[,NAME=V]",
                   help="fix plant parameters of every vehicle (not drawn then); repeatable")
    m.add_argument("--sensor", action="append", metavar="GROUP.NAME=V[,...]",
                   help="fix world parameters of every vehicle (not drawn then); repeatable")
    m.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a firmware parameter (every vehicle); repeatable")
    m.add_argument("-j", "--jobs", type=_JOBS, default=None, metavar="N",
                   help="worker processes, 1..%d (default: every core)" % limits.MAX_JOBS)
    m.add_argument("--dask", action="store_true",
                   help="run the batches on a Dask cluster (a LocalCluster, or --scheduler)")
    m.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="the scheduler of an existing Dask cluster (implies --dask)")
    m.add_argument("--out", default=None, metavar="DIR", help=_OUT_HELP)
    m.add_argument("--json", action="store_true", help="print report.json to stdout")
    m.add_argument("--no-plot", action="store_true", help="skip hist.png and cdf.png")
    m.set_defaults(func=cmd_mc)
    b = sub.add_parser("bench", help="measure the SIL's speed: real-time factor per trajectory, "
                                     "end-to-end time, per-tick split, pure-Python reference",
                       epilog="bench always runs sil's default world (the realistic profile).\n\n"
                              + EXIT_CODES_TEXT, formatter_class=fmt)
    b.add_argument("--traj", action="append", default=None, metavar="LIST",
                   help="built-in trajectories to measure, comma-separated and/or repeated "
                        "(default: hexagon,circle,trifolium)")
    b.add_argument("--json", action="store_true", help="print the figures as JSON (no progress bar)")
    b.add_argument("--repeat", type=_REPEAT, default=3, metavar="N",
                   help="runs per figure, the best is reported (default 3, at most %d)"
                        % limits.MAX_REPEAT)
    b.set_defaults(func=cmd_bench)
    k = sub.add_parser("keygen", help="write a new MAVLink 2 signing key (64 hex characters, mode 0600)",
                       epilog=EXIT_CODES_TEXT, formatter_class=fmt)
    k.add_argument("file", help="key file to create")
    k.add_argument("--force", action="store_true", help="overwrite an existing file")
    k.set_defaults(func=cmd_keygen)
    return p


def cmd_sweep(args) -> int:
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from pytwip.metrics import json_safe
    from pytwip.sweep import (StudyError, check_engine, check_format, expand, format_summary,
                              load_study, run_sweep)

    try:
        study = load_study(args.study)
        if args.runs is not None:
            study.runs = args.runs
            expand(study)          # the study's size and draws, checked again with --runs
        check_format(args.format)
        check_engine(args.engine, args.address)
        out = OutDir.check(args.out, "sweep", _new_run_dir("sweep", study.name))
        out.prepare()
    except (StudyError, BadInput) as e:
        return _bad("sweep", e)
    written = False
    try:
        try:
            res = run_sweep(study, engine=args.engine, workers=args.jobs, address=args.address,
                            out_dir=out.path, fmt=args.format, plots=not args.no_plot,
                            progress=not args.json, before_write=out.clear_previous)
        except StudyError as e:
            return _bad("sweep", e)
        written = True
    finally:
        if not written:
            out.discard()
    if args.json:
        print(json.dumps(json_safe(res.summary), indent=2))
    else:
        print(format_summary(res.summary))
        print(f"  output: {out.path}")
    return 0


def cmd_mc(args, argv=None) -> int:
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from hil_sim.batch import BatchError
    from pytwip.firmware import TwipError
    from pytwip.mc import (McError, build_report, check_engine, command_line, format_report,
                           git_revision, run_mc, write_report)

    engine = "dask" if (args.dask or args.scheduler) else "local"
    try:
        params = _parse_set(args.set)
        plant_over = _parse_kv_list("--plant", args.plant)
        sensor_over = _parse_kv_list("--sensor", args.sensor)
        _validate_world(args.profile, (), plant_over, sensor_over, args.population, args.seed0)
        check_engine(engine)
        out = OutDir.check(args.out, "mc", _new_run_dir("mc", f"{args.population or args.profile}"
                                                              f"-{args.path}"))
    except (KeyError, ValueError, McError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        return _bad("mc", msg)
    bar = progress(args.n, "mc", enabled=not args.json, unit="vehicle")
    written = False
    try:
        try:
            out.prepare()
            res = run_mc(args.population, args.path, args.n, args.seed0, args.profile,
                         args.ctrl.upper(), args.push, args.duration, args.jobs, engine,
                         args.scheduler, plant=plant_over or None, sensor=sensor_over or None,
                         params=params or None, progress=bar.update)
        except (McError, BatchError, TwipError, BadInput, ValueError) as e:
            return _bad("mc", e)
        finally:
            bar.close()
        rep = build_report(res, command_line(argv), git_revision())
        out.clear_previous()
        write_report(res, rep, out.path, plots=not args.no_plot)
        written = True
    finally:
        if not written:
            out.discard()
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(format_report(rep))
        print(f"wrote {out.path}/report.md, report.json, vehicles.csv"
              + ("" if args.no_plot else ", hist.png, cdf.png"))
    return 0


def cmd_bench(args) -> int:
    # LAZY: loaded when this sub-command runs (module docstring, "Start-up")
    from pytwip.bench import main_bench

    trajs = split_items(args.traj)
    bad = [t for t in trajs if t not in TRAJ_CHOICES]
    if bad:
        return _bad("bench", f"--traj: unknown trajectory {bad[0]!r} (bench measures the "
                             f"built-in ones: {', '.join(TRAJ_CHOICES)})")
    if args.traj is not None and not trajs:
        return _bad("bench", "--traj needs at least one trajectory")
    return main_bench(trajs or None, args.json, args.repeat)


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.func is cmd_compare:
        raw = list(sys.argv[1:] if argv is None else argv)
        return cmd_compare(args, raw[raw.index("compare") + 1:] if "compare" in raw else [])
    if args.func is cmd_mc:
        return cmd_mc(args, list(sys.argv[1:] if argv is None else argv))
    return args.func(args)


def main(argv=None) -> int:
    """The ``pytwip`` entry point (exit codes: ``pytwip --help``, README)."""
    return run_main(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
