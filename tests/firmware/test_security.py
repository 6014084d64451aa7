"""Link security (docs/security.md): MAVLink 2 signing, key provisioning, the
unsigned allow-list, replay protection, every known parser bug class as an
exact counted regression (each is also a seed of the fuzz corpus), a
differential check against pymavlink, and structure-aware property tests over
the whole firmware in the keyed configuration."""
import hashlib
import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as hst

from pytwip import badframes as bf
from pytwip import mavlink_dialect as md
from pytwip._twip import lib
from pytwip.firmware import TwipError

from twiptest import BareFirmware as Firmware  # hand-fed, no I2C start-up (as test_link)
from twiptest import ROOT, feed, hold_upright, link_settle, tilted

KEY = bf.CORPUS_KEY
OTHER = bytes(range(200, 232))
#: counters that move with any traffic (bytes, telemetry), left out of exact comparisons
NOISE = {"rx_bytes", "rx_parsed_bytes", "rx_rescans", "rx_rescanned_bytes", "tx_frames", "tx_bytes", "tx_pending_bytes",
         "max_tick_parsed_bytes", "last_tick_parsed_bytes", "param_values_sent", "gcs_hb_age_s",
         "failsafe", "enabled", "keyed", "gcs_seen",
         # the time-sliced signature work (its own tests below)
         "sig_blocks", "sig_tx_pending", "sig_rx_pending", "sig_tx_wait_ticks_max", "sig_rx_wait_ticks_max"}


def make(key=None, ticks=300, timestamp=0):
    fw = Firmware()
    hold_upright(fw, ticks)            # attitude and UWB position valid: arming possible
    if key is not None:
        fw.set_signing_key(key, timestamp)
    fw.link_tx(1 << 16)
    return fw


def delta(fw, s0):
    s1 = fw.link_stats()
    return {k: s1[k] - s0[k] for k in s1 if k not in NOISE and s1[k] != s0[k]}


def run(fw, data, ticks=None):
    if ticks is None:       # until parsed and checked (twiptest.link_settle)
        return delta(fw, link_settle(fw, data))
    s0 = fw.link_stats()
    assert fw.link_rx(data) == len(data)
    hold_upright(fw, ticks)
    return delta(fw, s0)


def decoder(key=None):
    m = md.MAVLink(None)
    m.robust_parsing = True
    if key is not None:
        m.signing.secret_key = key
    return m


def snapshot(fw):
    return fw.armed, fw.mode, fw.params(), fw.signing_key_id()


# ---- the frame builder agrees with pymavlink's packer -------------------------------
@pytest.mark.parametrize("signed", [False, True])
def test_raw_frames_are_byte_identical_to_pymavlink(signed):
    for name, msg in bf.handled_messages().items():
        mav = md.MAVLink(None, srcSystem=255, srcComponent=190)
        if signed:
            mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
            mav.signing.timestamp, mav.signing.link_id = 123456, 3
        want = msg.pack(mav)
        got = bf.raw_frame(msg.id, bf.payload_of(msg), key=KEY if signed else None,
                           timestamp=123456, link_id=3)
        assert got == want, name


# ---- the factory state ---------------------------------------------------------------
def test_factory_state_is_unsigned_and_drops_signed_frames():
    fw = make()
    st = fw.link_stats()
    assert st["keyed"] == 0 and fw.signing_key_id() == 0
    assert run(fw, bf.Signer(KEY).frame(bf.handled_messages()["arm"])) == {"drop_signed": 1}
    assert not fw.armed
    d = run(fw, bf.Signer(None).frame(bf.handled_messages()["arm"]))
    assert d == {"rx_frames": 1, "rx_handled": 1, "cmd_accepted": 1}
    assert fw.armed
    assert fw.link_tx(1 << 16)[2] == 0          # telemetry unsigned


def test_factory_state_refuses_setup_signing():
    fw = make()
    d = run(fw, bf.Signer(None).frame(bf.handled_messages()["setup_signing"]))
    assert d == {"rx_frames": 1, "refused_unsigned_key": 1}
    assert fw.signing_key_id() == 0 and fw.link_stats()["keyed"] == 0


# ---- wired provisioning ---------------------------------------------------------------
def test_set_key_rules_and_fingerprint():
    fw = make()
    for bad, status in ((KEY[:31], lib.TWIP_ERR_INVALID), (KEY + b"\x00", lib.TWIP_ERR_INVALID),
                        (bytes(32), lib.TWIP_ERR_INVALID)):
        with pytest.raises(TwipError) as e:
            fw.set_signing_key(bad)
        assert e.value.status == status
    with pytest.raises(TwipError) as e:
        fw.set_signing_key(KEY, 1 << 48)
    assert e.value.status == lib.TWIP_ERR_RANGE
    assert fw.link_stats()["keyed"] == 0 and fw.link_stats()["key_changes"] == 0
    fw.arm()
    with pytest.raises(TwipError) as e:
        fw.set_signing_key(KEY)
    assert e.value.status == lib.TWIP_ERR_STATE
    with pytest.raises(TwipError):
        fw.clear_signing_key()
    fw.disarm()
    fw.set_signing_key(KEY, 5_000_000)
    assert fw.signing_key_id() == int.from_bytes(hashlib.sha256(KEY).digest()[:6], "big")
    assert fw.signing_timestamp() >= 5_000_000
    assert fw.link_stats()["keyed"] == 1
    fw.clear_signing_key()
    assert fw.signing_key_id() == 0 and fw.link_stats()["keyed"] == 0
    assert fw.signing_timestamp() >= 5_000_000          # never goes back


def test_key_is_not_readable_as_a_parameter_or_in_telemetry():
    fw = make()
    p0 = fw.params()
    fw.set_signing_key(KEY)
    assert fw.params() == p0                    # the key is in no parameter
    names = [d["name"] for d in Firmware.param_table()]
    assert not [n for n in names if "KEY" in n or n.startswith(("SIGN", "LINK_SIGN"))]
    s = bf.Signer(KEY)
    msgs = bf.handled_messages()
    fw.link_rx(s.frame(msgs["heartbeat"]) + s.frame(msgs["param_list"]))
    hold_upright(fw, 600)
    tx = fw.link_tx(1 << 20)
    assert KEY not in tx and KEY[:8] not in tx and KEY[-8:] not in tx


# ---- keyed operation -------------------------------------------------------------------
def test_keyed_signed_commands_work_and_replies_are_signed():
    fw = make(KEY)
    s = bf.Signer(KEY, t0=10_000_000)
    msgs = bf.handled_messages()
    d = run(fw, s.frame(msgs["heartbeat"]) + s.frame(msgs["arm"]) + s.frame(msgs["mode_balance"]))
    assert d == {"rx_frames": 3, "rx_handled": 3, "sig_ok": 3, "cmd_accepted": 2, "gcs_heartbeats": 1}
    assert fw.armed and fw.mode == "BALANCE"
    # our timestamp jumped to the newest correctly signed inbound one
    assert fw.signing_timestamp() > 10_000_002
    hold_upright(fw, 200)                     # a heartbeat falls due
    tx = fw.link_tx(1 << 16)
    dec = decoder(KEY)
    got = [m for m in dec.parse_buffer(tx) or []]
    assert got and all(m.get_type() != "BAD_DATA" for m in got)
    assert {m.get_type() for m in got} >= {"COMMAND_ACK", "HEARTBEAT"}
    assert dec.signing.goodsig_count == len(got) and dec.signing.badsig_count == 0
    # timestamps of what we sent strictly increase, beyond the GCS's
    i, stamps = 0, []
    while i < len(tx):
        n = tx[i + 1]
        assert tx[i + 2] == bf.IFLAG_SIGNED
        stamps.append(int.from_bytes(tx[i + 12 + n + 1:i + 12 + n + 7], "little"))
        i += 12 + n + 13
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps) and stamps[0] >= 10_000_001


def test_unsigned_heartbeat_is_not_gcs_presence_so_the_failsafe_still_fires():
    fw = make(KEY)
    s = bf.Signer(KEY)
    msgs = bf.handled_messages()
    run(fw, s.frame(msgs["heartbeat"]) + s.frame(msgs["arm"]) + s.frame(msgs["mode_manual"]))
    assert fw.mode == "MANUAL"
    attacker = bf.Signer(None)
    holds0 = fw.link_stats()["failsafe_holds"]
    for _ in range(5):                      # an attacker's 1 Hz heartbeats, 5 s
        fw.link_rx(attacker.frame(msgs["heartbeat"]))
        hold_upright(fw, 200)
    st = fw.link_stats()
    assert st["unsigned_allowed"] == 5 and st["gcs_heartbeats"] == 1
    assert st["failsafe_holds"] == holds0 + 1 and fw.mode == "BALANCE"


def test_setup_signing_with_the_current_key_changes_it_only_while_disarmed():
    fw = make(KEY)
    s = bf.Signer(KEY)
    new = bytes(range(101, 133))
    msg = md.MAVLink_setup_signing_message(1, 1, new, 20_000_000)
    run(fw, s.frame(bf.handled_messages()["arm"]))
    assert fw.armed
    assert run(fw, s.frame(msg)) == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1, "key_refused": 1}
    assert fw.signing_key_id() == int.from_bytes(hashlib.sha256(KEY).digest()[:6], "big")
    run(fw, s.frame(bf.handled_messages()["disarm"]))
    assert run(fw, bf.Signer(OTHER).frame(msg)) == {"sig_bad": 1}
    assert run(fw, s.frame(msg)) == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1, "key_changes": 1}
    assert fw.signing_key_id() == int.from_bytes(hashlib.sha256(new).digest()[:6], "big")
    assert fw.signing_timestamp() >= 20_000_000
    # the old key no longer works, the new one does
    assert run(fw, s.frame(bf.handled_messages()["arm"])) == {"sig_bad": 1}
    d = run(fw, bf.Signer(new, t0=30_000_000).frame(bf.handled_messages()["arm"]))
    assert d == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1, "cmd_accepted": 1} and fw.armed
    # an all-zero key is refused
    run(fw, bf.Signer(new, t0=30_000_010).frame(bf.handled_messages()["disarm"]))
    zero = md.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
    assert run(fw, bf.Signer(new, t0=30_000_020).frame(zero))["key_refused"] == 1


# ---- every bug class: exact counted reactions --------------------------------------
BASE = {"rx_frames": 1, "rx_handled": 1}
FACTORY = {
    "bad_crc_signed": {"drop_bad_crc": 1},
    "bad_crc_garbage_signed_flag": {"drop_bad_crc": 1},
    "bad_crc_unsigned": {"drop_bad_crc": 1},
    # the rescan (docs/link.md): the bad frame's last byte 0xFD is tried as a start byte, the
    # good frame's length byte then fails as its incompat byte, and the good frame is taken
    "crc_stx_resync": {"drop_bad_crc": 1, "drop_incompat": 1, **BASE, "gcs_heartbeats": 1},
    "crc_stx_good": {"rx_frames": 2, "rx_handled": 2, "gcs_heartbeats": 2},
    "over_length": {"drop_bad_length": 1},
    "over_length_255": {"drop_bad_length": 1},
    # the cut frame used to swallow the next two; the rescan gives them back (docs/link.md)
    "truncated_then_good": {"drop_bad_crc": 1, "rx_frames": 3, "rx_handled": 3, "gcs_heartbeats": 3},
    "short_len_zero": {**BASE, "cmd_unsupported": 1},
    "incompat_0x02": {"drop_incompat": 1, **BASE, "gcs_heartbeats": 1},
    "incompat_0x80": {"drop_incompat": 1},
    "v1_arm": {"drop_v1": 1},
    "v1_heartbeat": {"drop_v1": 1},
    "msgid_ffffff": {"drop_unknown_msgid": 1},
    "msgid_unknown": {"drop_unknown_msgid": 1},
}


def _signed(d):
    """The keyed reaction of a factory input whose good frames are now signed
    (an over-length frame is refused before its signature is checked)."""
    out = dict(d)
    ok = d.get("rx_frames", 0)
    if ok:
        out["sig_ok"] = ok
    return out


KEYED = {**{k: _signed(v) for k, v in FACTORY.items()},
         "replay": {**BASE, "sig_ok": 1, "cmd_accepted": 1, "sig_replay": 1},
         "old_timestamp": {**BASE, "sig_ok": 1, "gcs_heartbeats": 1, "sig_old": 1},
         "bad_signature": {"sig_bad": 1},
         "wrong_key": {"sig_bad": 1},
         "unsigned_arm": {"unsigned_dropped": 1, "refused_unsigned_arm": 1},
         "unsigned_mode": {"unsigned_dropped": 2, "refused_unsigned_mode": 2},
         "unsigned_param_set": {"unsigned_dropped": 1, "refused_unsigned_param": 1},
         "unsigned_manual": {"unsigned_dropped": 1, "refused_unsigned_manual": 1},
         "unsigned_setup_signing": {"unsigned_dropped": 1, "refused_unsigned_key": 1},
         "unsigned_heartbeat": {"unsigned_allowed": 1},
         # the 9th stream evicts the least recently used one (it was refused, sig_streams_full,
         # before the LRU policy of issue 16: a lockout once 8 streams were taken)
         "streams_full": {"rx_frames": 9, "rx_handled": 9, "sig_ok": 9, "gcs_heartbeats": 9,
                          "sig_evicted": 1},
         # issue 16's signing policy (tests/firmware/test_signing_policy.py has the details)
         "far_ahead": {"rx_frames": 2, "rx_handled": 2, "sig_ok": 2, "gcs_heartbeats": 2, "sig_ahead": 1},
         "lru_evict_replay": {"rx_frames": 9, "rx_handled": 9, "sig_ok": 9, "gcs_heartbeats": 9,
                              "sig_evicted": 1, "sig_replay": 1}}


@pytest.mark.parametrize("name", sorted(FACTORY))
def test_bug_class_factory(name):
    data, what = bf.bug_class_inputs(None)[name]
    fw = make()
    before = snapshot(fw)
    assert run(fw, data) == FACTORY[name], what
    assert snapshot(fw) == before, what


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(KEYED))
def test_bug_class_keyed(name):
    data, what = bf.bug_class_inputs(KEY)[name]
    fw = make(KEY)
    before = snapshot(fw)
    assert run(fw, data) == KEYED[name], what
    after = snapshot(fw)
    if name == "replay":           # the first copy armed; the replay changed nothing more
        assert after[0] and after[2] == before[2]
    else:
        assert after == before, what


def test_replay_after_disarm_does_not_rearm():
    fw = make(KEY)
    s = bf.Signer(KEY)
    arm = s.frame(bf.handled_messages()["arm"])
    run(fw, arm)
    run(fw, s.frame(bf.handled_messages()["disarm"]))
    assert not fw.armed
    assert run(fw, arm) == {"sig_replay": 1} and not fw.armed


@pytest.mark.slow
def test_bug_classes_are_in_the_committed_corpus_generator():
    import importlib.util
    p = ROOT / "fuzz" / "make_corpus.py"
    spec = importlib.util.spec_from_file_location("make_corpus", p)
    mc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mc)
    names = {n for n, _ in mc.seeds()}
    for k in KEYED:
        assert f"c1_bug_{k}" in names
    for k in FACTORY:
        assert f"c0_bug_{k}" in names
    corpus = ROOT / "fuzz" / "corpus"
    files = list(corpus.iterdir())
    assert 20 <= len(files) and sum(f.stat().st_size for f in files) < 512 * 1024


# ---- differential check: the firmware and pymavlink agree on valid frames ----------
def _mutants(rng, frames, n):
    out = []
    for _ in range(n):
        f = bytearray(rng.choice(frames))
        op = rng.randrange(5)
        if op == 0:
            i = rng.randrange(len(f))
            f[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            f = f[:rng.randrange(1, len(f))]
        elif op == 2:
            f[1] = rng.randrange(256)
        elif op == 3:
            f[2] = rng.choice([0, 1, 2, 0x80])
        else:
            i = rng.randrange(len(f))
            f[i] = rng.randrange(256)
        out.append(bytes(f))
    return out


def _fw_valid(fw, data, keyed):
    s0 = fw.link_stats()
    fw.link_rx(data + bytes(300))
    for _ in range(40):   # until parsed and the check (LINK_SIG_BLOCKS per tick) is done
        hold_upright(fw, 1)
        s1 = fw.link_stats()
        if s1["rx_parsed_bytes"] - s0["rx_parsed_bytes"] >= len(data) + 300 and not s1["sig_rx_pending"]:
            break
    hold_upright(fw, 1)
    s1 = fw.link_stats()
    return (s1["sig_ok"] - s0["sig_ok"]) if keyed else (s1["rx_frames"] - s0["rx_frames"])


def _py_valid(dec, data):
    # pymavlink stores a signed frame's timestamp in its stream table *before*
    # checking the signature (see test_pymavlink_stream_poisoning_...), so a
    # rejected frame's stream update is undone here to keep it a fair oracle
    streams = dict(dec.signing.stream_timestamps)
    # pymavlink hands out frames of ids it does not know as UNKNOWN_<id>, unchecked
    n = sum(1 for m in dec.parse_buffer(data + bytes(300)) or []
            if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN_"))
    if n == 0:
        dec.signing.stream_timestamps = streams
    return n


def _documented_difference(data):
    if data[0] == bf.STX1:
        return True
    if data[0] != bf.STX2 or len(data) < 10:
        return False
    msgid = data[7] | data[8] << 8 | data[9] << 16
    return msgid in md.mavlink_map and data[1] > md.mavlink_map[msgid].unpacker.size


@pytest.mark.slow
@pytest.mark.parametrize("keyed", [False, True])
def test_differential_firmware_and_pymavlink_agree_on_valid_frames(keyed):
    rng = random.Random(6 + keyed)
    key = KEY if keyed else None
    s = bf.Signer(key, t0=1_000_000)
    msgs = list(bf.handled_messages().values())
    valid = [s.frame(m) for m in msgs for _ in range(3)]
    mutated = _mutants(rng, valid, 400)
    fw = make(key)
    dec = decoder(key)
    counts = {"agree_valid": 0, "agree_invalid": 0, "fw_only": 0, "py_only": 0}
    disagreements = []
    # the mutants first (their timestamps are older than what follows), then fresh valid frames
    fresh = [s.frame(m) for m in msgs]
    for data in mutated + fresh:
        if data in valid and keyed:
            continue                     # an exact copy is a replay for both
        a, b = _fw_valid(fw, data, keyed), _py_valid(dec, data)
        if a and b:
            counts["agree_valid"] += 1
        elif not a and not b:
            counts["agree_invalid"] += 1
        else:
            counts["fw_only" if a else "py_only"] += 1
            disagreements.append((data, a, b))
    print("differential", "keyed" if keyed else "factory", counts)
    # the firmware never accepts what pymavlink rejects
    assert counts["fw_only"] == 0, disagreements[:3]
    # pymavlink accepts MAVLink 1 frames (we never do) and does not bound a
    # payload by the message's maximum length (we drop it): the only differences
    for data, a, b in disagreements:
        assert _documented_difference(data), data.hex()
    assert counts["agree_valid"] >= len(fresh) and counts["agree_invalid"] > 100


def test_pymavlink_stream_poisoning_does_not_affect_the_firmware():
    """pymavlink (2.4.x check_signature) records a frame's timestamp for its
    stream before it verifies the signature: one forged frame with a far-future
    timestamp makes it reject the real sender's frames as old. The generated C
    code the firmware uses verifies first, so the same bytes leave it working."""
    fw = make(KEY)
    dec = decoder(KEY)
    hb = bf.handled_messages()["heartbeat"]
    forged = bf.Signer(KEY, t0=(1 << 47)).frame(hb, bad_sig=True)
    real = bf.Signer(KEY, t0=1_000_000).frame(hb)
    assert _fw_valid(fw, forged, True) == 0
    assert _fw_valid(fw, real, True) == 1
    dec.parse_buffer(forged)
    assert not [m for m in dec.parse_buffer(real) or [] if m.get_type() == "HEARTBEAT"]


# ---- structure-aware property test: keyed firmware, attacker + owner frames --------
MSG_NAMES = sorted(bf.handled_messages())


@hst.composite
def actions(draw):
    acts = []
    for _ in range(draw(hst.integers(1, 14))):
        kind = draw(hst.sampled_from(["owner", "owner", "unsigned", "wrong_key", "mutated", "replay",
                                      "bytes", "ticks"]))
        if kind == "bytes":
            acts.append((kind, draw(hst.binary(max_size=80))))
        elif kind == "ticks":
            acts.append((kind, draw(hst.integers(1, 50))))
        else:
            name = draw(hst.sampled_from(MSG_NAMES))
            extra = draw(hst.integers(0, 10**6))
            acts.append((kind, name, extra))
    return acts


def _expected_param(fw, name, value):
    """What an accepted PARAM_SET of name to value leaves in the table (the model)."""
    d = {e["name"]: e for e in Firmware.param_table()}[name]
    v = struct.unpack("<f", struct.pack("<f", value))[0]
    return v if d["min"] <= v <= d["max"] else None


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions())
def test_only_valid_signed_commands_change_anything(acts):
    fw = make(KEY)
    owner = bf.Signer(KEY, t0=5_000_000)
    attacker_wrong = bf.Signer(OTHER, t0=9_000_000)
    unsigned = bf.Signer(None)
    sent = []
    key_id = fw.signing_key_id()
    params0 = fw.params()
    in_sync = True          # the parser is between frames (no partial frame pending)
    for act in acts:
        before = snapshot(fw)
        s0 = fw.link_stats()
        if act[0] == "ticks":
            hold_upright(fw, act[1])
            assert snapshot(fw)[:3] == before[:3]
            continue
        if act[0] == "bytes":
            data, msg = act[1], None
        else:
            kind, name, extra = act
            msg = bf.handled_messages()[name]
            if name == "setup_signing":
                msg = md.MAVLink_setup_signing_message(1, 1, bytes(range(50, 82)), 0)
            if name == "param_set":
                msg = md.MAVLink_param_set_message(1, 1, b"TEL_ATT_HZ", float(extra % 80),
                                                   md.MAV_PARAM_TYPE_REAL32)
            if name == "manual":
                msg = md.MAVLink_manual_control_message(1, extra % 2001 - 1000, 0, 0, 0, 0)
            if kind == "owner":
                data = owner.frame(msg)
                sent.append(data)
            elif kind == "unsigned":
                data = unsigned.frame(msg)
            elif kind == "wrong_key":
                data = attacker_wrong.frame(msg)
            elif kind == "replay":
                data = sent[extra % len(sent)] if sent else owner.frame(msg, bad_sig=True)
            else:
                f = bytearray(owner.frame(msg))
                i = extra % len(f)
                f[i] ^= 1 << (extra % 8)
                data = bytes(f)
        arm_ok = lib.twip_arm_check(fw._fw) == 0
        fw.link_rx(data)
        feed(fw, tilted(0.0), 2)
        for _ in range(len(data) + 8):   # a signed frame is checked over a few ticks
            st = fw.link_stats()
            if st["rx_parsed_bytes"] - s0["rx_parsed_bytes"] >= len(data) and not st["sig_rx_pending"]:
                break
            feed(fw, tilted(0.0), 1)
        after = snapshot(fw)
        s1 = fw.link_stats()
        assert s1["rx_parsed_bytes"] - s0["rx_parsed_bytes"] == len(data)
        assert fw.mode in ("IDLE", "BALANCE", "TRACK", "MANUAL")
        for e in Firmware.param_table():
            v = fw.params()[e["name"]]
            assert e["min"] <= v <= e["max"]
        authorised = s1["sig_ok"] > s0["sig_ok"]
        if act[0] == "owner" and in_sync:
            assert authorised
        # random bytes or a mutated length byte may leave a partial frame that
        # swallows the start of the next frame (as in any MAVLink parser)
        in_sync = act[0] not in ("bytes", "mutated") and (in_sync or authorised)
        if not authorised:
            # nothing but counters changed
            assert after == before, act
            assert s1["rx_frames"] == s0["rx_frames"] and s1["gcs_heartbeats"] == s0["gcs_heartbeats"]
            continue
        # the model of what the accepted command does
        name = act[1] if act[0] != "bytes" else None
        if name == "arm":
            assert after[0] == (before[0] or arm_ok)
        elif name == "disarm":
            assert not after[0] and after[1] == "IDLE"
        elif name == "param_set":
            want = _expected_param(fw, "TEL_ATT_HZ", float(act[2] % 80))
            got = after[2]["TEL_ATT_HZ"]
            assert got == (want if want is not None else before[2]["TEL_ATT_HZ"])
            assert {k: v for k, v in after[2].items() if k != "TEL_ATT_HZ"} == \
                {k: v for k, v in before[2].items() if k != "TEL_ATT_HZ"}
        elif name == "setup_signing":
            if before[0]:
                assert after[3] == before[3]
            else:
                assert after[3] == int.from_bytes(hashlib.sha256(bytes(range(50, 82))).digest()[:6], "big")
                owner.key = bytes(range(50, 82))
                sent.clear()
        if name not in ("arm", "disarm", "mode_balance", "mode_track", "mode_manual", "set_mode"):
            assert after[0] == before[0]
        if name not in ("param_set", "param_set_ctrl", "message_interval"):
            assert after[2] == before[2]
    assert set(fw.params()) == set(params0)
    assert key_id != 0


# ---- time-sliced signing (LINK_SIG_BLOCKS compressions per tick) ---------------------
def signed_frames(tx, keys):
    """Cut a drained TX stream into signed MAVLink 2 frames, each checked with
    hashlib (an oracle independent of the firmware's SHA-256) against one of
    keys; asserts the stream is whole signed frames only. Returns
    [(frame, index of the key that signed it, timestamp)]."""
    out, i = [], 0
    while i < len(tx):
        assert tx[i] == bf.STX2 and i + 25 <= len(tx), f"not a whole signed frame at {i}"
        n = tx[i + 1]
        assert tx[i + 2] == bf.IFLAG_SIGNED, "an unsigned frame while keyed"
        f = tx[i:i + 25 + n]
        assert len(f) == 25 + n, "partial frame at the end of a drain"
        body, sig = f[:-6], f[-6:]
        which = [k for k, key in enumerate(keys) if hashlib.sha256(key + body).digest()[:6] == sig]
        assert which, f"bad signature on frame {f.hex()}"
        out.append((f, which[0], int.from_bytes(f[-12:-6], "little")))
        i += 25 + n
    return out


def steps(fw):
    return fw.link_stats()["sig_blocks"]


@pytest.mark.slow
@pytest.mark.parametrize("blocks", [1, 3])
def test_signature_work_per_tick_is_bounded_and_only_signed_frames_leave(blocks):
    """Heavy keyed telemetry plus a parameter list stream: no tick does more
    SHA-256 compressions than LINK_SIG_BLOCKS, and every drain is whole frames,
    each correctly signed, timestamps strictly increasing, sequence numbers
    without a gap (a frame the signer cannot keep up with is not queued, and
    counted). At 1 block per tick (200 compressions/s) this load is more than
    the signer can do, so frames are refused; at 3 it keeps up."""
    fw = make(KEY)
    fw.set_param("LINK_SIG_BLOCKS", blocks)
    for p in ("TEL_ATT_HZ", "TEL_POS_HZ", "TEL_TRK_HZ"):
        fw.set_param(p, 50)
    s = bf.Signer(KEY, t0=20_000_000)
    fw.link_rx(s.frame(md.MAVLink_param_request_list_message(1, 1)))
    drained, per_tick = b"", []
    ovf0 = fw.link_stats()["tx_overflow_frames"]
    for t in range(600):
        if t % 100 == 0:
            fw.link_rx(s.frame(bf.handled_messages()["heartbeat"]))
        b0 = steps(fw)
        hold_upright(fw, 1)
        per_tick.append(steps(fw) - b0)
        chunk = fw.link_tx(1 << 16)
        signed_frames(chunk, [KEY])          # every drain: whole, signed frames
        drained += chunk
    st = fw.link_stats()
    assert max(per_tick) == blocks and min(per_tick) >= 0
    frames = signed_frames(drained, [KEY])
    stamps = [ts for _, _, ts in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    seqs = [f[4] for f, _, _ in frames]
    gaps = sum((b - a) % 256 - 1 for a, b in zip(seqs, seqs[1:]))   # a refused frame had its seq
    dec = decoder(KEY)
    got = dec.parse_buffer(drained) or []
    assert len(got) == len(frames) and dec.signing.badsig_count == 0
    assert sum(m.get_type() == "PARAM_VALUE" for m in got) > 0
    overflow = st["tx_overflow_frames"] - ovf0
    assert 0 <= gaps <= overflow
    if blocks == 1:
        assert overflow > 0 and sum(per_tick) == 600      # saturated: one compression every tick
    else:
        assert overflow == 0 and gaps == 0 and st["sig_tx_wait_ticks_max"] <= 4


def test_a_signed_frame_is_checked_over_ticks_while_the_parser_waits():
    fw = make(KEY)
    fw.link_tx(1 << 16)
    s = bf.Signer(KEY, t0=30_000_000)
    msg = md.MAVLink_param_set_message(1, 1, b"TEL_ATT_HZ", 7.0, md.MAV_PARAM_TYPE_REAL32)
    a, b = s.frame(msg), s.frame(md.MAVLink_param_set_message(1, 1, b"TEL_POS_HZ", 3.0,
                                                             md.MAV_PARAM_TYPE_REAL32))
    fw.link_rx(a + b)
    hold_upright(fw, 1)
    st = fw.link_stats()
    # 32 key + 19 frame + 23 payload bytes: two compressions, so not yet
    assert st["sig_rx_pending"] == 1 and fw.get_param("TEL_ATT_HZ") != 7.0
    assert fw._fw.link.rx_count == len(b)       # the second frame waits unparsed
    hold_upright(fw, 1)
    assert fw.get_param("TEL_ATT_HZ") == 7.0 and fw.get_param("TEL_POS_HZ") != 3.0
    for _ in range(6):
        hold_upright(fw, 1)
    assert fw.get_param("TEL_POS_HZ") == 3.0
    st = fw.link_stats()
    assert st["sig_ok"] >= 2 and st["sig_rx_pending"] == 0 and st["sig_rx_wait_ticks_max"] >= 1
    # with enough compressions per tick a frame is checked in the tick it arrives
    fw2 = make(KEY)
    fw2.set_param("LINK_SIG_BLOCKS", 2)
    fw2.link_rx(s.frame(md.MAVLink_param_set_message(1, 1, b"TEL_ATT_HZ", 9.0, md.MAV_PARAM_TYPE_REAL32)))
    hold_upright(fw2, 1)
    assert fw2.get_param("TEL_ATT_HZ") == 9.0


@pytest.mark.slow
def test_every_payload_length_is_checked_right():
    """The time-sliced SHA-256 (its own padding split over ticks) against
    hashlib for every payload length 0..255, i.e. every position of the last
    block (the input is 51 + length bytes): good signatures pass, one flipped
    bit in any of the 6 signature bytes fails."""
    fw = make(KEY)
    s = bf.Signer(KEY, t0=40_000_000)
    msg = md.MAVLink_encapsulated_data_message(0, bytes(253))   # ENCAPSULATED_DATA: up to 255 bytes
    for n in range(256):
        payload = bytes((i * 7 + n) & 0xFF for i in range(n))
        good = s.frame(msg, payload=payload)
        bad = bytearray(s.frame(msg, payload=payload))
        bad[-1 - (n % 6)] ^= 1 << (n % 8)
        d = run(fw, good + bytes(bad))
        assert d.get("sig_ok") == 1 and d.get("sig_bad") == 1, (n, d)


@pytest.mark.slow
def test_a_keyed_parameter_download_skips_no_parameter_under_telemetry_load():
    """PARAM_REQUEST_LIST while keyed, with more telemetry than one compression
    per tick signs: the stream waits for TX room (50 bytes signed) and a
    signing slot, so every parameter arrives exactly once, in order, signed
    (telemetry frames are refused meanwhile)."""
    fw = make(KEY)
    for p in ("TEL_ATT_HZ", "TEL_POS_HZ", "TEL_TRK_HZ"):
        fw.set_param(p, 50)
    s = bf.Signer(KEY, t0=50_000_000)
    fw.link_rx(s.frame(md.MAVLink_param_request_list_message(1, 1)))
    tx = b""
    for _ in range(3000):
        hold_upright(fw, 1)
        tx += fw.link_tx(1 << 16)
        if not fw._fw.link.param_streaming and fw.link_stats()["sig_tx_pending"] == 0:
            break
    got = [m for m in decoder(KEY).parse_buffer(tx) or [] if m.get_type() == "PARAM_VALUE"]
    assert [m.param_index for m in got] == list(range(len(Firmware.param_table())))
    assert fw.link_stats()["tx_overflow_frames"] > 0      # the load was real


def test_removing_the_key_discards_the_frames_awaiting_their_signature():
    fw = make(KEY)
    for p in ("TEL_ATT_HZ", "TEL_POS_HZ", "TEL_TRK_HZ"):
        fw.set_param(p, 50)
    hold_upright(fw, 20)                       # more frames than one compression per tick signs
    st = fw.link_stats()
    pending = st["sig_tx_pending"]
    assert pending > 0
    fw.clear_signing_key()
    st = fw.link_stats()
    assert st["tx_unsigned_discarded"] == pending and st["sig_tx_pending"] == 0
    tx = fw.link_tx(1 << 16)
    assert signed_frames(tx, [KEY])            # what was signed before still goes, whole
    hold_upright(fw, 20)                       # then unsigned frames (factory state)
    tx = fw.link_tx(1 << 16)
    assert tx and tx[2] == 0


def test_a_key_change_restarts_the_hash_under_way():
    fw = make(KEY)
    for p in ("TEL_ATT_HZ", "TEL_POS_HZ", "TEL_TRK_HZ"):
        fw.set_param(p, 50)
    hold_upright(fw, 20)
    assert fw.link_stats()["sig_tx_pending"] > 0
    fw.set_signing_key(OTHER)
    hold_upright(fw, 200)
    frames = signed_frames(fw.link_tx(1 << 16), [KEY, OTHER])   # every frame valid under one key
    keys = [k for _, k, _ in frames]
    assert keys[0] == 0 and keys[-1] == 1 and keys == sorted(keys)


# ---- pytwip keygen / --signing-key ----------------------------------------------------
def test_keygen_writes_a_private_hex_key_and_refuses_to_overwrite(tmp_path, capsys):
    import os
    import stat
    from pytwip import cli

    p = tmp_path / "gcs.key"
    assert cli.main(["keygen", str(p)]) == 0
    text = p.read_text()
    assert len(text.strip()) == 64 and bytes.fromhex(text.strip()) != bytes(32)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    key = cli.read_key_file(p)
    out = capsys.readouterr().out
    assert cli.key_id(key) in out and key.hex() not in out
    assert cli.main(["keygen", str(p)]) == 2 and p.read_text() == text
    os.chmod(p, 0o644)
    assert cli.main(["keygen", str(p), "--force"]) == 0
    assert p.read_text() != text and stat.S_IMODE(os.stat(p).st_mode) == 0o600
    fw = make()
    fw.set_signing_key(cli.read_key_file(p))
    assert "%012x" % fw.signing_key_id() == cli.key_id(cli.read_key_file(p))


@pytest.mark.parametrize("content", ["", "00" * 32, "zz" * 32, "ab" * 31, "ab" * 33])
def test_bad_key_files_are_refused(tmp_path, content):
    from pytwip import cli

    p = tmp_path / "k"
    p.write_text(content)
    with pytest.raises(ValueError):
        cli.read_key_file(p)
    assert cli.main(["sil", "--duration", "1", "--signing-key", str(p), "--out", str(tmp_path / "o")]) == 2
    assert cli.main(["sil", "--link", "none", "--signing-key", str(tmp_path / "nofile")]) == 2
