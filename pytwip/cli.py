"""The ``pytwip`` command line.

    pytwip sil --traj hexagon [--ctrl 2S-B] [--duration S] [--seed N] [--out DIR] [--json]
               [--link {spp,ble,ideal,none}] [--gcs tcp:HOST:PORT] [--realtime]
               [--profile {paper,realistic}] [--fault SPEC ...] [--plant NAME=V,...]
               [--sensor GROUP.NAME=V,...] [--signing-key FILE]
    pytwip keygen FILE [--force]

runs the firmware in the loop against the simulated vehicle and reports the
paper's metrics, writing summary.json, log.csv and plot.png to DIR.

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
    params = _parse_set(args.set)
    try:
        plant_over = _parse_kv_list("--plant", args.plant)
        sensor_over = _parse_kv_list("--sensor", args.sensor)
        _validate_world(args.profile, args.fault, plant_over, sensor_over)
    except (KeyError, ValueError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"pytwip sil: {msg}", file=sys.stderr)
        return 2
    kwargs = dict(traj=args.traj, ctrl=args.ctrl.upper(), duration_s=args.duration, seed=args.seed,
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
    out = Path(args.out) if args.out else _new_run_dir(args.traj, args.ctrl.upper())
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
    from pytwip.firmware import TRAJECTORIES, Firmware, parse_ctrl

    inner, outer = parse_ctrl(kwargs["ctrl"])
    fw = Firmware({"TRAJ_TYPE": TRAJECTORIES[kwargs["traj"]], "CTRL_INNER": inner, "CTRL_OUTER": outer})
    for name, value in (kwargs.get("params") or {}).items():
        fw.set_param(name, value)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pytwip", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sil", help="run the firmware in the loop against the simulated vehicle")
    s.add_argument("--traj", choices=TRAJ_CHOICES, default="hexagon", help="reference trajectory")
    s.add_argument("--ctrl", default="2S-B", help="INNER-OUTER controller (default 2S-B)")
    s.add_argument("--duration", type=float, default=None,
                   help="simulated seconds after release (default: circle 30, trifolium one period, hexagon two laps)")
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
    k = sub.add_parser("keygen", help="write a new MAVLink 2 signing key (64 hex characters, mode 0600)")
    k.add_argument("file", help="key file to create")
    k.add_argument("--force", action="store_true", help="overwrite an existing file")
    k.set_defaults(func=cmd_keygen)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
