"""MAVLink 2 frames for the link's security tests, the fuzz corpus and the
differential check (docs/security.md): valid frames of every message the
firmware handles, signed and unsigned, and one input per known bug class of
MAVLink parsers (the classes are listed in docs/security.md).

Frames are built byte by byte (:func:`raw_frame`) so that a test controls every
field — length, incompat flags, CRC, signature, timestamp — and, for well-formed
frames, they are checked against pymavlink's own packer in tests/firmware/test_security.py.
"""
from __future__ import annotations

import hashlib
import struct
from typing import Dict, List, Optional, Tuple

from pymavlink.generator.mavcrc import x25crc

#: the key the committed fuzz corpus is signed with (fuzz/fuzz_link.c FUZZ_KEY)
CORPUS_KEY = bytes(range(1, 33))
#: MAVLink signing epoch: 2015-01-01 UTC, units of 10 us
EPOCH_UNIX_S = 1420070400
STX2, STX1 = 0xFD, 0xFE
IFLAG_SIGNED = 0x01
GCS = (255, 190)


def dialect():
    # the generated dialect is 1.8 MB of Python: loaded on first use, not at import
    from pytwip import mavlink_dialect as md
    return md


def crc_extra(msgid: int) -> Optional[int]:
    m = dialect().mavlink_map.get(msgid)
    return None if m is None else m.crc_extra


def raw_frame(msgid: int, payload: bytes, *, seq: int = 0, sysid: int = GCS[0], compid: int = GCS[1],
              incompat: int = 0, compat: int = 0, key: Optional[bytes] = None, link_id: int = 0,
              timestamp: int = 0, extra: Optional[int] = None, length: Optional[int] = None,
              bad_crc: bool = False, bad_sig: bool = False) -> bytes:
    """One MAVLink 2 frame. ``key``: sign it (sets incompat bit 0x01) with
    ``link_id``/``timestamp``. ``extra``: CRC_EXTRA (the dialect's by default; 0
    for unknown ids). ``length``: the header's len byte (default len(payload)).
    ``bad_crc``/``bad_sig``: flip a bit of the CRC / signature."""
    if key is not None:
        incompat |= IFLAG_SIGNED
    n = len(payload) if length is None else length
    hdr = bytes([STX2, n & 0xFF, incompat & 0xFF, compat & 0xFF, seq & 0xFF, sysid & 0xFF, compid & 0xFF,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    if extra is None:
        extra = crc_extra(msgid) or 0
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([extra]))
    ck = crc.crc ^ (0x0100 if bad_crc else 0)
    frame = hdr + payload + struct.pack("<H", ck)
    if key is not None:
        tail = bytes([link_id & 0xFF]) + struct.pack("<Q", timestamp)[:6]
        sig = hashlib.sha256(key + frame + tail).digest()[:6]
        if bad_sig:
            sig = bytes([sig[0] ^ 0x01]) + sig[1:]
        frame += tail + sig
    return frame


def raw_v1(msgid: int, payload: bytes, *, seq: int = 0, sysid: int = GCS[0], compid: int = GCS[1]) -> bytes:
    hdr = bytes([STX1, len(payload), seq & 0xFF, sysid, compid, msgid & 0xFF])
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([crc_extra(msgid) or 0]))
    return hdr + payload + struct.pack("<H", crc.crc)


def payload_of(msg) -> bytes:
    """The (zero-truncated, as sent) payload pymavlink packs for msg."""
    buf = msg.pack(dialect().MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1]))
    return buf[10:10 + buf[1]]


# ---- the messages the firmware acts on -----------------------------------------
def handled_messages(target=(1, 1)) -> Dict[str, object]:
    """One message object of every kind the firmware handles."""
    md = dialect()
    ts, tc = target
    cl = md.MAVLink_command_long_message
    return {
        "heartbeat": md.MAVLink_heartbeat_message(md.MAV_TYPE_GCS, md.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  md.MAV_STATE_ACTIVE, 3),
        "arm": cl(ts, tc, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        "disarm": cl(ts, tc, md.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0),
        "mode_balance": cl(ts, tc, md.MAV_CMD_DO_SET_MODE, 0, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1,
                           0, 0, 0, 0, 0),
        "mode_track": cl(ts, tc, md.MAV_CMD_DO_SET_MODE, 0, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2,
                         0, 0, 0, 0, 0),
        "mode_manual": cl(ts, tc, md.MAV_CMD_DO_SET_MODE, 0, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3,
                          0, 0, 0, 0, 0),
        "set_mode": md.MAVLink_set_mode_message(ts, md.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1),
        "request_message": cl(ts, tc, md.MAV_CMD_REQUEST_MESSAGE, 0, md.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                              0, 0, 0, 0, 0, 0),
        "message_interval": cl(ts, tc, md.MAV_CMD_SET_MESSAGE_INTERVAL, 0, md.MAVLINK_MSG_ID_ATTITUDE,
                               50000, 0, 0, 0, 0, 0),
        "command_int": md.MAVLink_command_int_message(ts, tc, 0, md.MAV_CMD_DO_REPOSITION, 0, 0,
                                                      0, 0, 0, 0, 0, 0, 0),
        "param_set": md.MAVLink_param_set_message(ts, tc, b"TEL_ATT_HZ", 20.0, md.MAV_PARAM_TYPE_REAL32),
        "param_set_ctrl": md.MAVLink_param_set_message(ts, tc, b"TRAJ_TYPE", 0.0, md.MAV_PARAM_TYPE_REAL32),
        "param_read": md.MAVLink_param_request_read_message(ts, tc, b"LINK_RX_BUDGET", -1),
        "param_list": md.MAVLink_param_request_list_message(ts, tc),
        "manual": md.MAVLink_manual_control_message(ts, 300, 0, 0, -200, 0),
        "setup_signing": md.MAVLink_setup_signing_message(ts, tc, bytes(range(101, 133)), 0),
    }


class Signer:
    """Frames from one (sysid, compid, link id) stream, signed with ``key``
    (or unsigned when key is None), timestamps ``t0, t0+1, ...``."""

    def __init__(self, key: Optional[bytes] = None, *, sysid: int = GCS[0], compid: int = GCS[1],
                 link_id: int = 0, t0: int = 1_000_000):
        self.key, self.sysid, self.compid, self.link_id = key, sysid, compid, link_id
        self.timestamp = int(t0)
        self.seq = 0

    def frame(self, msg, **kw) -> bytes:
        kw.setdefault("key", self.key)
        kw.setdefault("timestamp", self.timestamp)
        f = raw_frame(msg.id, kw.pop("payload", None) or payload_of(msg), seq=self.seq, sysid=self.sysid,
                      compid=self.compid, link_id=self.link_id, **kw)
        self.seq = (self.seq + 1) & 0xFF
        self.timestamp += 1
        return f


def frame_with_ck1(msg, byte: int, signer: Signer) -> bytes:
    """A HEARTBEAT-like frame of msg whose second CRC byte equals ``byte``
    (searching its seq and then its custom_mode; the signer's timestamp moves
    on only for the frame returned)."""
    seq0, t0 = signer.seq, signer.timestamp
    for mode in range(64):
        msg.custom_mode = mode
        for seq in range(256):
            signer.seq, signer.timestamp = seq, t0
            f = signer.frame(msg)
            if f[11 + f[1]] == byte:
                msg.custom_mode = 0
                return f
    raise RuntimeError("no seq/custom_mode gives that CRC byte")


def bug_class_inputs(key: Optional[bytes]) -> Dict[str, Tuple[bytes, str]]:
    """name → (link bytes, what it is). ``key``: the vehicle's key (the signed
    frames are signed with it), or None for the factory state. Each is also a
    fuzz seed and a pytest regression (tests/firmware/test_security.py)."""
    md = dialect()
    msgs = handled_messages()
    s = Signer(key)
    hb = msgs["heartbeat"]
    arm = msgs["arm"]
    out: Dict[str, Tuple[bytes, str]] = {}
    # pymavlink#64/#1019: a bad CRC must not pass through the signing branch
    out["bad_crc_signed"] = (s.frame(arm, key=key or CORPUS_KEY, bad_crc=True),
                             "ARM, signed (valid signature over the bad CRC), CRC wrong")
    out["bad_crc_garbage_signed_flag"] = (
        raw_frame(arm.id, payload_of(arm), incompat=IFLAG_SIGNED, bad_crc=True) + bytes(13),
        "ARM, incompat 0x01 with 13 garbage signature bytes, CRC wrong")
    out["bad_crc_unsigned"] = (s.frame(arm, key=None, bad_crc=True), "ARM unsigned, CRC wrong")
    # pymavlink#387: a bad frame whose 2nd CRC byte is STX, then a good frame
    bad = bytearray(frame_with_ck1(hb, STX2, Signer(None)))
    bad[10] ^= 0x01        # payload bit flipped: CRC now wrong, last CRC byte still 0xFD
    out["crc_stx_resync"] = (bytes(bad) + s.frame(hb), "bad HEARTBEAT ending in 0xFD, then a good HEARTBEAT")
    out["crc_stx_good"] = (frame_with_ck1(hb, STX2, s) + s.frame(hb),
                           "good HEARTBEAT whose CRC ends in 0xFD, then another")
    # lengths beyond a message's maximum (CRC valid over the long payload)
    out["over_length"] = (s.frame(hb, payload=payload_of(hb) + bytes(12) + b"\x01"),
                          "HEARTBEAT with 22 payload bytes (max 9), valid CRC")
    out["over_length_255"] = (s.frame(arm, payload=bytes(range(255))), "COMMAND_LONG len 255, valid CRC")
    # truncated payloads: a frame cut short, then a complete frame
    full = s.frame(arm)
    out["truncated_then_good"] = (full[:14] + s.frame(hb) + s.frame(hb) + s.frame(hb),
                                  "ARM cut after 14 bytes, then three HEARTBEATs")
    out["short_len_zero"] = (s.frame(arm, payload=b"\x00"), "COMMAND_LONG with 1 payload byte (zero-filled)")
    # unknown incompat flags: dropped, the parser resynchronises
    out["incompat_0x02"] = (raw_frame(arm.id, payload_of(arm), incompat=0x02) + s.frame(hb),
                            "ARM with incompat 0x02, then a HEARTBEAT")
    out["incompat_0x80"] = (raw_frame(arm.id, payload_of(arm), incompat=0x80), "ARM with incompat 0x80")
    # MAVLink 1 (CVE-2020-10282/10283): never accepted
    out["v1_arm"] = (raw_v1(arm.id, payload_of(arm) + bytes(33 - len(payload_of(arm)))), "ARM as MAVLink 1")
    out["v1_heartbeat"] = (raw_v1(hb.id, payload_of(hb)), "HEARTBEAT as MAVLink 1")
    # huge/unknown msgids (pymavlink#343)
    out["msgid_ffffff"] = (raw_frame(0xFFFFFF, b"\x01\x02\x03", extra=0), "msgid 0xFFFFFF")
    out["msgid_unknown"] = (raw_frame(0x0100FF, b"\x00" * 8, extra=0), "msgid 65791 (not in the dialect)")
    # replayed timestamp: the same signed frame twice
    if key is not None:
        f = s.frame(arm)
        out["replay"] = (f + f, "a signed ARM, then the same bytes again")
        out["old_timestamp"] = (Signer(key, compid=192, t0=50_000_000).frame(hb) +
                                Signer(key, compid=191, t0=1).frame(hb),
                                "a signed HEARTBEAT at t = 500 s moves our timestamp on; then a new "
                                "stream's signed HEARTBEAT at t = 0, more than 1 min behind")
        out["bad_signature"] = (s.frame(arm, bad_sig=True), "ARM with a wrong signature")
        out["wrong_key"] = (Signer(bytes(32 - 1) + b"\x01").frame(arm), "ARM signed with another key")
        out["unsigned_arm"] = (Signer(None).frame(arm), "ARM unsigned while keyed")
        out["unsigned_mode"] = (Signer(None).frame(msgs["mode_track"]) + Signer(None).frame(msgs["set_mode"]),
                                "DO_SET_MODE and SET_MODE unsigned")
        out["unsigned_param_set"] = (Signer(None).frame(msgs["param_set"]), "PARAM_SET unsigned")
        out["unsigned_manual"] = (Signer(None).frame(msgs["manual"]), "MANUAL_CONTROL unsigned")
        out["unsigned_setup_signing"] = (Signer(None).frame(msgs["setup_signing"]), "SETUP_SIGNING unsigned")
        out["unsigned_heartbeat"] = (Signer(None).frame(hb), "HEARTBEAT unsigned (allow-listed)")
        day = 86_400 * 100_000   # 10 us units
        owner = Signer(key, t0=2_000_000)
        ahead = Signer(key, t0=2_000_000 + day)
        out["far_ahead"] = (owner.frame(hb) + ahead.frame(arm) + owner.frame(hb),
                            "a signed HEARTBEAT (the vehicle's clock synchronised), then the same "
                            "stream's signed ARM a day ahead (refused: LINK_TS_AHEAD), then the "
                            "owner's next HEARTBEAT (accepted: not a replay)")
        lru = [Signer(key, compid=100 + i, t0=2_000_000) for i in range(9)]
        first = lru[0].frame(arm)
        out["lru_evict_replay"] = (b"".join(f.frame(hb) for f in lru) + first,
                                   "9 signed streams (the 9th evicts the first), then the evicted "
                                   "stream's ARM older than its last, as a captured one is (a replay)")
        out["streams_full"] = (b"".join(Signer(key, compid=100 + i, t0=2_000_000).frame(hb)
                                        for i in range(9)),
                               "9 signed streams (table holds 8): the 9th evicts the least recently used")
    return out
