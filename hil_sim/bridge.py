"""TCP bridge: a real ground station (a pymavlink script, MAVProxy) talks to
the simulated firmware through the mocked Bluetooth link.

    pytwip sil --gcs tcp:127.0.0.1:5760 [--realtime]

listens on that address and accepts one client (pymavlink
``mavutil.mavlink_connection('tcp:127.0.0.1:5760')`` or MAVProxy
``--master=tcp:127.0.0.1:5760`` connect as TCP clients). Every poll the
bridge moves what the client sent into the link's ground side
(``link.ground.write(data, t)``) and what the link delivered
(``link.ground.read(t)``) back to the client. The bytes are not changed; a
pymavlink parser on each direction only watches them to count frames by type
and to time COMMAND_LONG → COMMAND_ACK round trips for the summary.

The client disconnecting sets :attr:`BridgeClient.closed`, which ends the run.

Signed link (``pytwip sil --gcs tcp:... --signing-key FILE``, docs/security.md):
the firmware is provisioned with the key and then acts only on correctly
signed frames; the bridge still passes bytes unchanged, but its watchers check
the signatures with the key and the summary counts what the client sent
unsigned or badly signed (the vehicle drops those). The external ground station
needs the same key, e.g. pymavlink::

    m = mavutil.mavlink_connection("tcp:127.0.0.1:5760")
    m.setup_signing(bytes.fromhex(open(FILE).read().strip()), sign_outgoing=True)

(MAVProxy's ``signing setup`` takes a passphrase and uses its SHA-256 as the
key, so it cannot load a ``pytwip keygen`` file as is.)
"""
from __future__ import annotations

import errno
import socket
import sys
import time
from typing import Dict, List, Optional, Tuple

from .gcs import enum_name, lat_stats, load_dialect


def parse_endpoint(spec: str) -> Tuple[str, int]:
    """'tcp:HOST:PORT' → (host, port); ValueError with the expected form otherwise."""
    kind, sep, rest = spec.partition(":")
    host, sep2, port = rest.rpartition(":")
    if kind.lower() != "tcp" or not sep or not sep2 or not host:
        raise ValueError(f"--gcs expects tcp:HOST:PORT, got {spec!r}")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--gcs {spec!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--gcs {spec!r}: port {p} out of range 0..65535")
    return host.strip("[]"), p


class _Watch:
    """A pymavlink parser watching one direction of the bridged bytes."""

    def __init__(self, dialect, signing_key: Optional[bytes] = None):
        self.mav = dialect.MAVLink(None)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
        self.counts: Dict[str, int] = {}
        self.bad = 0

    def feed(self, data: bytes):
        msgs = self.mav.parse_buffer(data) or []
        for m in msgs:
            name = m.get_type()
            if name == "BAD_DATA":
                self.bad += 1
            else:
                self.counts[name] = self.counts.get(name, 0) + 1
        return msgs


class BridgeClient:
    """One accepted TCP client bridged to a link endpoint (``poll(t_s)`` per tick)."""

    def __init__(self, sock: socket.socket, endpoint, peer, dialect=None,
                 signing_key: Optional[bytes] = None):
        self.sock = sock
        self.sock.setblocking(False)
        self.endpoint = endpoint
        self.peer = peer
        self.dialect = load_dialect(dialect)
        self.signing_key = signing_key
        self.up = _Watch(self.dialect, signing_key)       # client → vehicle
        self.down = _Watch(self.dialect, signing_key)     # vehicle → client
        self.closed = False
        self.close_reason: Optional[str] = None
        self.bytes_up = 0
        self.bytes_down = 0
        self.bytes_down_dropped = 0
        self._pending: Dict[int, float] = {}  # command id → sim time of its COMMAND_LONG
        self.commands: List[dict] = []
        self._out = bytearray()

    def poll(self, t_s: float) -> None:
        if self.closed:
            return
        # client → link
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                break
            except OSError as e:
                self._close(f"recv: {e}")
                break
            if not data:
                self._close("client disconnected")
                break
            self.bytes_up += len(data)
            for m in self.up.feed(data):
                if m.get_type() == "COMMAND_LONG":
                    self._pending.setdefault(int(m.command), t_s)
            self.endpoint.write(data, t_s)
        # link → client
        data = self.endpoint.read(t_s)
        if data:
            for m in self.down.feed(data):
                if m.get_type() == "COMMAND_ACK" and int(m.command) in self._pending:
                    t0 = self._pending.pop(int(m.command))
                    self.commands.append({"id": int(m.command), "t_send_s": t0, "t_ack_s": t_s,
                                          "latency_s": t_s - t0, "result": int(m.result),
                                          "result_name": enum_name(self.dialect, "MAV_RESULT", int(m.result))})
            self._out += data
        if self._out and not self.closed:
            try:
                n = self.sock.send(self._out)
                self.bytes_down += n
                del self._out[:n]
            except BlockingIOError:
                pass
            except OSError as e:
                self._close(f"send: {e}")
            if len(self._out) > 1 << 20:     # a client that stopped reading: don't grow forever
                self.bytes_down_dropped += len(self._out)
                self._out.clear()

    def _close(self, why: str) -> None:
        self.closed = True
        self.close_reason = why
        try:
            self.sock.close()
        except OSError:
            pass

    def close(self) -> None:
        if not self.closed:
            self._close("run ended")

    def stats(self) -> dict:
        return {
            "scripted": False, "peer": f"{self.peer[0]}:{self.peer[1]}",
            "close_reason": self.close_reason,
            "bytes_rx": self.bytes_down, "bytes_tx": self.bytes_up,
            "bytes_rx_dropped": self.bytes_down_dropped,
            "frames_rx": int(sum(self.down.counts.values())), "frames_tx": int(sum(self.up.counts.values())),
            "frames_rx_by_type": dict(self.down.counts), "frames_tx_by_type": dict(self.up.counts),
            "bad_frames_rx": self.down.bad, "bad_frames_tx": self.up.bad,
            "commands": list(self.commands),
            "command_latency_s": lat_stats([c["latency_s"] for c in self.commands]),
            "signing": None if self.signing_key is None else {
                "client_frames_unsigned_or_bad": int(getattr(self.up.mav.signing, "reject_count", 0)
                                                     + getattr(self.up.mav.signing, "badsig_count", 0)),
                "client_frames_signed_ok": int(getattr(self.up.mav.signing, "goodsig_count", 0))},
        }


class TcpBridge:
    """Listens on (host, port); :meth:`accept` waits for one client."""

    def __init__(self, host: str, port: int, dialect=None):
        self.host, self.port = host, port
        self.dialect = dialect
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.server = socket.socket(family, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as e:
            self.server.close()
            why = "address in use" if e.errno == errno.EADDRINUSE else str(e)
            raise OSError(e.errno, f"cannot listen on tcp:{host}:{port}: {why}") from None
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.client: Optional[BridgeClient] = None

    @property
    def address(self) -> str:
        return f"tcp:{self.host}:{self.port}"

    def accept(self, timeout_s: Optional[float]) -> Optional[Tuple[socket.socket, tuple]]:
        """Wait (wall clock) for a client; None on timeout."""
        self.server.settimeout(timeout_s)
        try:
            sock, peer = self.server.accept()
        except socket.timeout:
            return None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock, peer

    def attach(self, conn, signing_key: Optional[bytes] = None) -> "callable":
        """A ``ground`` factory for :func:`hil_sim.runner.run_sil`."""
        sock, peer = conn

        def factory(endpoint):
            self.client = BridgeClient(sock, endpoint, peer, dialect=self.dialect,
                                       signing_key=signing_key)
            return self.client
        return factory

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.server.close()


def log(msg: str) -> None:
    print(f"pytwip sil: {msg}", file=sys.stderr, flush=True)


def wait_for_client(bridge: TcpBridge, timeout_s: Optional[float]):
    log(f"listening on {bridge.address} for one MAVLink client")
    t0 = time.monotonic()
    conn = bridge.accept(timeout_s)
    if conn is None:
        return None
    log(f"client {conn[1][0]}:{conn[1][1]} connected after {time.monotonic() - t0:.1f} s")
    return conn
