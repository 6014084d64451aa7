"""A scripted ground station built on pymavlink, for the simulated command link.

It talks MAVLink 2 to the firmware through a byte endpoint — the ground side
of a link mock (``hil_sim.btlink.make_link(...).ground``) — never a socket::

    endpoint.write(data: bytes, t_s)      # bytes the GCS transmits at sim time t_s
    endpoint.read(t_s) -> bytes           # bytes delivered to the GCS by t_s

:meth:`GroundStation.poll` is called by the runner at the GCS's own rate with
the simulation time. Each poll decodes what arrived (pymavlink's ``MAVLink``
class of the dialect: ``pytwip.mavlink_dialect`` when built, else
``pymavlink.dialects.v20.common``), records it, sends the 1 Hz HEARTBEAT and
advances the script one step at a time:

    default_script(params)   =  wait for the vehicle's HEARTBEAT
                                for each parameter: PARAM_REQUEST_READ (learn its
                                MAV_PARAM_TYPE), PARAM_SET with that type, wait for
                                the PARAM_VALUE echo (retransmit on timeout; an echo
                                that differs from the request twice is a refusal
                                and fails the script)
                                wait ``settle_s`` (the estimator re-initialises
                                on EST_YAW0 and re-acquires its UWB position)
                                COMMAND_LONG ARM → COMMAND_ACK (retry while the
                                vehicle answers TEMPORARILY_REJECTED)
                                COMMAND_LONG DO_SET_MODE TRACK → COMMAND_ACK
                                wait for a HEARTBEAT armed in TRACK

Everything is in simulation time, so a run is deterministic. Recorded: every
decoded message (counts per type, arrival times), the telemetry series
(ATTITUDE, LOCAL_POSITION_NED, SYS_STATUS, HEARTBEAT and the dialect's
tracking message) with times, command and parameter round-trip latencies
(send → reply, per attempt that was answered), and failures.
"""
from __future__ import annotations

import dataclasses
import importlib
import math
import struct
from typing import Dict, List, Optional, Sequence

import numpy as np

GCS_SYSID = 255
GCS_COMPID = 190            # MAV_COMP_ID_MISSIONPLANNER
VEHICLE_SYSID = 1
VEHICLE_COMPID = 1          # MAV_COMP_ID_AUTOPILOT1

MODES = {"IDLE": 0, "BALANCE": 1, "TRACK": 2, "MANUAL": 3}

#: signing timestamp of simulation time 0 (MAVLink units of 10 us since
#: 2015-01-01): 2026-01-01 UTC, fixed so that a signed run is reproducible
SIGN_T0 = (1767225600 - 1420070400) * 100_000
MODE_NAMES = {v: k for k, v in MODES.items()}

#: message types whose fields are kept as time series (others are only counted)
SERIES_TYPES = ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS")
#: names the tracking-state message may have in the dialect (twip.xml)
TRACKING_TYPES = ("TWIP_TRACKING", "TWIP_TRACKING_STATE", "TRACKING_STATE", "TWIP_STATE")


def load_dialect(dialect=None):
    """The pymavlink dialect module: ``dialect`` itself when a module is given,
    a name under ``pymavlink.dialects.v20`` when a string is given, else
    ``pytwip.mavlink_dialect`` (generated from firmware/mavlink/twip.xml at
    build time) falling back to ``pymavlink.dialects.v20.common``."""
    if dialect is not None and not isinstance(dialect, str):
        return dialect
    if isinstance(dialect, str):
        if "." in dialect:
            return importlib.import_module(dialect)
        return importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    try:
        return importlib.import_module("pytwip.mavlink_dialect")
    except ImportError:
        return importlib.import_module("pymavlink.dialects.v20.common")


def f32(x: float) -> float:
    """x rounded to float32, as it travels in a PARAM_SET/PARAM_VALUE float."""
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


# ----------------------------------------------------------------- script steps
@dataclasses.dataclass
class WaitHeartbeat:
    """Wait for the vehicle's HEARTBEAT (optionally: armed in a given mode)."""
    mode: Optional[int] = None
    armed: Optional[bool] = None
    timeout_s: float = 10.0
    name: str = "wait heartbeat"


@dataclasses.dataclass
class SetParam:
    """PARAM_SET name=value; done when PARAM_VALUE echoes the requested value."""
    param: str
    value: float
    name: str = ""


@dataclasses.dataclass
class Command:
    """COMMAND_LONG; done on MAV_RESULT_ACCEPTED. TEMPORARILY_REJECTED is retried
    after ``retry_s`` (up to ``max_rejects`` times); other results fail."""
    command: int
    params: Sequence[float]
    name: str = "command"
    retry_s: float = 0.25
    max_rejects: int = 40


@dataclasses.dataclass
class Wait:
    """Do nothing for ``seconds`` of simulation time."""
    seconds: float
    name: str = "wait"


class ScriptError(RuntimeError):
    """The scripted ground station could not complete its script."""


def default_script(mav_module, params: Optional[Dict[str, float]] = None, *,
                   mode: str = "TRACK", settle_s: float = 1.0) -> list:
    """Heartbeat, PARAM_SET each of ``params`` (in order), settle, ARM, set ``mode``,
    wait for the vehicle's HEARTBEAT armed in that mode."""
    m = mav_module
    steps: list = [WaitHeartbeat()]
    for name, value in (params or {}).items():
        steps.append(SetParam(name.upper(), float(value), name=f"set {name.upper()}"))
    if settle_s > 0:
        steps.append(Wait(settle_s, name="settle"))
    steps.append(Command(m.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], name="arm"))
    steps.append(Command(m.MAV_CMD_DO_SET_MODE,
                         [m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[mode], 0, 0, 0, 0, 0],
                         name=f"mode {mode}"))
    steps.append(WaitHeartbeat(mode=MODES[mode], armed=True, name=f"heartbeat {mode}"))
    return steps


class _Sink:
    """File-like object pymavlink's MAVLink.send() writes frames into."""

    def __init__(self):
        self.buf = bytearray()

    def write(self, data) -> None:
        self.buf += data


# ----------------------------------------------------------------- the ground station
class GroundStation:
    """Scripted MAVLink 2 ground station on a byte endpoint (see module doc).

    ``script``: a list of steps (:func:`default_script`), or ``None`` for a
    passive station that only sends heartbeats and records telemetry.
    ``timeout_s``: reply timeout before a PARAM_SET/COMMAND_LONG is resent
    (``retries`` resends, then the script fails; 20 by default: at 0.5 s each that rides out the ~1 % byte loss and stalls of a soft-UART HC-05, where 5 failed on 4 of 6 seeds).
    ``signing_key``: 32 bytes: sign every frame sent (pymavlink ``mav.signing``,
    link id ``signing_link_id``, timestamp ``SIGN_T0`` + simulation time in
    10 us units, +1 per frame) and accept only correctly signed frames from the
    vehicle (docs/security.md).
    """

    def __init__(self, endpoint, *, dialect=None, sysid: int = GCS_SYSID, compid: int = GCS_COMPID,
                 script: Optional[list] = None, target_sysid: int = VEHICLE_SYSID,
                 target_compid: int = VEHICLE_COMPID, heartbeat_hz: float = 1.0,
                 timeout_s: float = 0.5, retries: int = 20, heartbeat_stop_s: Optional[float] = None,
                 signing_key: Optional[bytes] = None, signing_link_id: int = 0):
        self.endpoint = endpoint
        self.dialect = load_dialect(dialect)
        self._sink = _Sink()
        self.mav = self.dialect.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.signing_key = None if signing_key is None else bytes(signing_key)
        if self.signing_key is not None:
            if len(self.signing_key) != 32:
                raise ValueError("signing_key must be 32 bytes")
            self.mav.signing.secret_key = self.signing_key
            self.mav.signing.link_id = int(signing_link_id)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = SIGN_T0
        self._t_now_s = 0.0
        self.target_sysid, self.target_compid = target_sysid, target_compid
        self.heartbeat_period_s = 1.0 / heartbeat_hz
        self.heartbeat_stop_s = heartbeat_stop_s
        self.timeout_s, self.retries = float(timeout_s), int(retries)
        self.script = list(script) if script is not None else []
        self.scripted = script is not None
        self.step_index = 0
        self._step_t0: Optional[float] = None    # when the current step started
        self._sent_t: Optional[float] = None     # when its request was (last) sent
        self._attempts = 0
        self._rejects = 0
        self._phase: Optional[str] = None     # SetParam: "read" (learn the type) or "set"
        self._mismatches = 0
        self._next_hb_s: Optional[float] = None
        self.t_last_s: Optional[float] = None
        # records
        self.counts: Dict[str, int] = {}
        self.arrivals: Dict[str, List[float]] = {}
        self.series: Dict[str, List[tuple]] = {}
        self.bad_frames: Dict[str, int] = {}
        self.v1_frames = 0
        self.foreign_frames = 0
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.bytes_tx_refused = 0     # not accepted by the link (its sender FIFO full)
        self.frames_tx: Dict[str, int] = {}
        self.command_log: List[dict] = []     # one entry per answered COMMAND_LONG attempt
        self.param_log: List[dict] = []       # one entry per answered PARAM_SET / READ attempt
        self.params_seen: Dict[str, float] = {}
        self.param_types: Dict[str, int] = {}
        self.param_count: Optional[int] = None
        self.failures: List[str] = []
        self.events: List[tuple] = []         # (t, text): script progress
        self.vehicle_hb: Optional[object] = None
        self.vehicle_hb_t: Optional[float] = None
        self._pending_reply: List[object] = []

    # ------------------------------------------------------------- state
    @property
    def vehicle_mode(self) -> Optional[int]:
        return None if self.vehicle_hb is None else int(self.vehicle_hb.custom_mode)

    @property
    def vehicle_armed(self) -> Optional[bool]:
        if self.vehicle_hb is None:
            return None
        return bool(self.vehicle_hb.base_mode & self.dialect.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def done(self) -> bool:
        """The script has completed (a passive station is never done)."""
        return self.scripted and self.step_index >= len(self.script) and not self.failures

    @property
    def failed(self) -> bool:
        return bool(self.failures)

    # ------------------------------------------------------------- I/O
    def _send(self, msg) -> None:
        if self.signing_key is not None:
            # our clock: simulation time; never backwards (+1 per frame in pymavlink)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp,
                                             SIGN_T0 + int(self._t_now_s * 100_000))
        self.mav.send(msg)
        name = msg.get_type()
        self.frames_tx[name] = self.frames_tx.get(name, 0) + 1

    def send_heartbeat(self) -> None:
        d = self.dialect
        self._send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                               d.MAV_STATE_ACTIVE, 3))

    def send_param_set(self, name: str, value: float, param_type: Optional[int] = None) -> None:
        """PARAM_SET with the entry's type as last reported by the vehicle (REAL32 if never seen)."""
        d = self.dialect
        ptype = param_type if param_type is not None else self.param_types.get(name, d.MAV_PARAM_TYPE_REAL32)
        self._send(d.MAVLink_param_set_message(self.target_sysid, self.target_compid,
                                               name.encode("ascii"), float(value), ptype))

    def send_param_request_read(self, name: str = "", index: int = -1) -> None:
        """PARAM_REQUEST_READ by name (index -1) or by index."""
        self._send(self.dialect.MAVLink_param_request_read_message(
            self.target_sysid, self.target_compid, name.encode("ascii"), index))

    def send_param_request_list(self) -> None:
        self._send(self.dialect.MAVLink_param_request_list_message(self.target_sysid, self.target_compid))

    def send_command_long(self, command: int, params: Sequence[float], confirmation: int = 0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._send(self.dialect.MAVLink_command_long_message(
            self.target_sysid, self.target_compid, command, confirmation, *[float(v) for v in p[:7]]))

    def send_manual_control(self, x: int, y: int = 0, z: int = 0, r: int = 0, buttons: int = 0) -> None:
        self._send(self.dialect.MAVLink_manual_control_message(self.target_sysid, x, y, z, r, buttons))

    def _flush(self, t_s: float) -> None:
        if self._sink.buf:
            data = bytes(self._sink.buf)
            self._sink.buf.clear()
            self.bytes_tx += len(data)
            accepted = self.endpoint.write(data, t_s)
            if accepted is not None and accepted < len(data):
                self.bytes_tx_refused += len(data) - accepted

    # ------------------------------------------------------------- receive
    def _record(self, msg, t_s: float) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            reason = str(getattr(msg, "reason", "bad data"))
            key = ("bad_crc" if "crc" in reason.lower() else
                   "bad_prefix" if "prefix" in reason.lower() else
                   "unknown_msgid" if "unknown" in reason.lower() else
                   "signature" if "signature" in reason.lower() else
                   "incompat_flags" if "incompat" in reason.lower() else "other")
            self.bad_frames[key] = self.bad_frames.get(key, 0) + 1
            return
        hdr = msg.get_header()
        if msg.get_msgbuf()[:1] != b"\xfd":
            self.v1_frames += 1
        if hdr.srcSystem != self.target_sysid or hdr.srcComponent != self.target_compid:
            self.foreign_frames += 1
            return
        self.counts[name] = self.counts.get(name, 0) + 1
        self.arrivals.setdefault(name, []).append(t_s)
        if name in SERIES_TYPES or name in TRACKING_TYPES or name.startswith("TWIP_"):
            fields = {k: getattr(msg, k) for k in msg.get_fieldnames()}
            self.series.setdefault(name, []).append((t_s, fields))
        if name == "HEARTBEAT":
            self.vehicle_hb, self.vehicle_hb_t = msg, t_s
        elif name == "PARAM_VALUE":
            self.params_seen[msg.param_id] = float(msg.param_value)
            self.param_types[msg.param_id] = int(msg.param_type)
            self.param_count = int(msg.param_count)
        if name in ("PARAM_VALUE", "COMMAND_ACK"):
            self._pending_reply.append(msg)

    # ------------------------------------------------------------- the poll
    def poll(self, t_s: float) -> None:
        """Receive what arrived by ``t_s``, send the heartbeat when due, advance the script."""
        t_s = float(t_s)
        self._t_now_s = t_s
        data = self.endpoint.read(t_s)
        if data:
            self.bytes_rx += len(data)
            for msg in self.mav.parse_buffer(data) or ():
                self._record(msg, t_s)
        if self._next_hb_s is None:
            self._next_hb_s = t_s
        if t_s >= self._next_hb_s and (self.heartbeat_stop_s is None or t_s < self.heartbeat_stop_s):
            self.send_heartbeat()
            while self._next_hb_s <= t_s:
                self._next_hb_s += self.heartbeat_period_s
        self._run_script(t_s)
        self._pending_reply.clear()
        self._flush(t_s)
        self.t_last_s = t_s

    def _fail(self, t_s: float, why: str) -> None:
        step = self.script[self.step_index] if self.step_index < len(self.script) else None
        self.failures.append(f"t={t_s:.3f} s: {getattr(step, 'name', '?')}: {why}")

    def _next_step(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))
        self.step_index += 1
        self._step_t0 = None
        self._sent_t = None
        self._attempts = 0
        self._rejects = 0
        self._phase = None
        self._mismatches = 0

    def _run_script(self, t_s: float) -> None:
        # at most one step completes per poll, then the next one starts at once
        for _ in range(2):
            if self.failures or self.step_index >= len(self.script):
                return
            step = self.script[self.step_index]
            if self._step_t0 is None:
                self._step_t0 = t_s
            if not self._advance(step, t_s):
                return

    def _advance_param(self, step: "SetParam", t_s: float) -> bool:
        """PARAM_REQUEST_READ first when the parameter's type is not known yet (the
        set must carry the table's MAV_PARAM_TYPE), then PARAM_SET until the
        PARAM_VALUE echo. An echo with another value is taken as a refusal only
        when a second PARAM_SET gets the same answer (a late reply to an earlier
        request can overtake nothing on an in-order link, but may follow it)."""
        reading = self._phase == "read" or (self._phase is None and step.param not in self.param_types)
        if self._phase is None:
            self._phase = "read" if reading else "set"
        for msg in self._pending_reply:
            if msg.get_type() != "PARAM_VALUE" or msg.param_id != step.param or self._sent_t is None:
                continue
            self.param_log.append({"param": step.param, "op": self._phase, "t_send_s": self._sent_t,
                                   "t_reply_s": t_s, "latency_s": t_s - self._sent_t,
                                   "attempt": self._attempts, "value": float(msg.param_value)})
            if self._phase == "read":
                self._phase, self._sent_t, self._attempts = "set", None, 0
                break
            want = f32(step.value)
            if float(msg.param_value) == want:
                self._next_step(t_s, f"{step.name} = {want:g}")
                return True
            self._mismatches += 1
            if self._mismatches >= 2:
                self._fail(t_s, f"refused: vehicle kept {step.param} = {msg.param_value:g} "
                                f"(requested {step.value:g})")
                return False
            self._sent_t = None          # ask once more
            break
        if self._sent_t is None or t_s - self._sent_t >= self.timeout_s:
            if self._attempts > self.retries:
                what = "PARAM_REQUEST_READ" if self._phase == "read" else "PARAM_SET"
                self._fail(t_s, f"no PARAM_VALUE after {self._attempts} {what} attempts")
                return False
            if self._phase == "read":
                self.send_param_request_read(step.param)
            else:
                self.send_param_set(step.param, step.value)
            self._sent_t = t_s
            self._attempts += 1
        return False

    def _advance(self, step, t_s: float) -> bool:
        """Work on ``step``; True when it completed in this poll."""
        d = self.dialect
        if isinstance(step, Wait):
            if t_s - self._step_t0 >= step.seconds - 1e-9:
                self._next_step(t_s, step.name)
                return True
            return False
        if isinstance(step, WaitHeartbeat):
            hb = self.vehicle_hb
            if hb is not None and (step.mode is None or int(hb.custom_mode) == step.mode) and (
                    step.armed is None or self.vehicle_armed == step.armed):
                self._next_step(t_s, step.name)
                return True
            if t_s - self._step_t0 > step.timeout_s:
                self._fail(t_s, f"no matching vehicle HEARTBEAT within {step.timeout_s} s")
            return False
        if isinstance(step, SetParam):
            return self._advance_param(step, t_s)
        if isinstance(step, Command):
            for msg in self._pending_reply:
                if msg.get_type() == "COMMAND_ACK" and msg.command == step.command and self._sent_t is not None:
                    result = int(msg.result)
                    self.command_log.append({"command": step.name, "id": step.command, "t_send_s": self._sent_t,
                                             "t_ack_s": t_s, "latency_s": t_s - self._sent_t,
                                             "attempt": self._attempts, "result": result,
                                             "result_name": enum_name(d, "MAV_RESULT", result)})
                    if result == d.MAV_RESULT_ACCEPTED:
                        self._next_step(t_s, step.name)
                        return True
                    if result == d.MAV_RESULT_TEMPORARILY_REJECTED and self._rejects < step.max_rejects:
                        self._rejects += 1
                        self._retry_at = t_s + step.retry_s
                        self._sent_t = None
                        self._attempts = 0
                        return False
                    self._fail(t_s, f"COMMAND_ACK {enum_name(d, 'MAV_RESULT', result)}")
                    return False
            if self._sent_t is None:
                if self._rejects and t_s < getattr(self, "_retry_at", -math.inf):
                    return False
                self.send_command_long(step.command, step.params, confirmation=0)
                self._sent_t = t_s
                self._attempts = 1
            elif t_s - self._sent_t >= self.timeout_s:
                if self._attempts > self.retries:
                    self._fail(t_s, f"no COMMAND_ACK after {self._attempts} attempts")
                    return False
                # a retransmission carries an incremented confirmation (MAVLink command protocol)
                self.send_command_long(step.command, step.params, confirmation=min(self._attempts, 255))
                self._sent_t = t_s
                self._attempts += 1
            return False
        raise TypeError(f"unknown script step {step!r}")

    # ------------------------------------------------------------- results
    def series_arrays(self, name: str) -> Dict[str, np.ndarray]:
        """One recorded message type as arrays: ``t_s`` and every field."""
        rows = self.series.get(name, [])
        out = {"t_s": np.array([r[0] for r in rows], dtype=float)}
        if rows:
            for k, v in rows[0][1].items():
                if isinstance(v, (int, float)):
                    out[k] = np.array([r[1][k] for r in rows], dtype=float)
        return out

    def rates_hz(self, t_from_s: Optional[float] = None) -> Dict[str, float]:
        """Mean arrival rate of each message type (from ``t_from_s``, default its
        first arrival) up to the last poll."""
        out = {}
        t_end = self.t_last_s
        for name, ts in self.arrivals.items():
            ts = [t for t in ts if t_from_s is None or t >= t_from_s]
            if len(ts) >= 2 and t_end is not None:
                t0 = ts[0] if t_from_s is None else t_from_s
                span = max(t_end - t0, 1e-9)
                out[name] = (len(ts) - (1 if t_from_s is None else 0)) / span
        return out

    def stats(self) -> dict:
        lat = [c["latency_s"] for c in self.command_log]
        plat = [p["latency_s"] for p in self.param_log]
        return {
            "scripted": self.scripted, "done": self.done, "failures": list(self.failures),
            "bytes_rx": self.bytes_rx, "bytes_tx": self.bytes_tx,
            "bytes_tx_refused": self.bytes_tx_refused,
            "frames_rx": int(sum(self.counts.values())), "frames_tx": int(sum(self.frames_tx.values())),
            "frames_tx_by_type": dict(self.frames_tx), "frames_rx_by_type": dict(self.counts),
            "bad_frames_rx": dict(self.bad_frames), "v1_frames_rx": self.v1_frames,
            "foreign_frames_rx": self.foreign_frames,
            "telemetry_rates_hz": self.rates_hz(),
            "commands": list(self.command_log),
            "command_latency_s": lat_stats(lat),
            "param_latency_s": lat_stats(plat),
            "params_set": [p["param"] for p in self.param_log
                           if p["op"] == "set" and p["value"] == self.params_seen.get(p["param"])],
            "events": [{"t_s": t, "event": e} for t, e in self.events],
            "signing": None if self.signing_key is None else {
                k: int(getattr(self.mav.signing, k, 0))
                for k in ("goodsig_count", "badsig_count", "unsigned_count", "reject_count")},
        }


def lat_stats(v: List[float]) -> dict:
    """Count, min, mean and max of latencies (s); None for each of an empty list.
    The summaries' latency blocks (this module's and hil_sim.bridge's)."""
    if not v:
        return {"n": 0, "min": None, "mean": None, "max": None}
    return {"n": len(v), "min": float(min(v)), "mean": float(sum(v) / len(v)), "max": float(max(v))}


def enum_name(dialect, enum: str, value: int) -> str:
    """The name of ``value`` in the dialect's MAVLink enum ``enum`` (its number as
    text when the dialect does not know it)."""
    try:
        return dialect.enums[enum][value].name
    except (AttributeError, KeyError):
        return str(value)
