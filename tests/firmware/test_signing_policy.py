"""The signing policy of issue 16 (docs/security.md, "Timestamp policy" and
"Stream table"): a correctly signed frame far ahead of the vehicle's own
timestamp is refused once the clock is synchronised (LINK_TS_AHEAD), so one
frame from a ground station with a wrong clock can no longer lock the owner
out; a full stream table evicts its least recently used stream instead of
refusing every new one; a replay stays a replay throughout."""
from pytwip import badframes as bf
from pytwip import mavlink_dialect as md

from twiptest import BareFirmware as Firmware
from twiptest import hold_upright, link_settle

KEY = bf.CORPUS_KEY
MSGS = bf.handled_messages()
DAY = 86_400 * 100_000           # one day in MAVLink's 10 us units
SEC = 100_000
NOISE = {"rx_bytes", "rx_parsed_bytes", "tx_frames", "tx_bytes", "tx_pending_bytes",
         "max_tick_parsed_bytes", "last_tick_parsed_bytes", "param_values_sent", "gcs_hb_age_s",
         "failsafe", "enabled", "keyed", "gcs_seen", "sig_blocks", "sig_tx_pending",
         "sig_rx_pending", "sig_tx_wait_ticks_max", "sig_rx_wait_ticks_max"}


def make(**params):
    fw = Firmware()
    hold_upright(fw, 300)
    for k, v in params.items():
        fw.set_param(k, v)
    fw.set_signing_key(KEY, 0)
    fw.link_tx(1 << 16)
    return fw


def run(fw, data):
    """Feed data, tick until it is parsed and its last signed frame checked
    (then one tick more); the change of the non-traffic counters."""
    s0 = link_settle(fw, data)
    s1 = fw.link_stats()
    return {k: s1[k] - s0[k] for k in s1 if k not in NOISE and s1[k] != s0[k]}


def texts(fw):
    """The STATUSTEXTs the vehicle sent (once every queued frame is signed)."""
    for _ in range(100):
        if not fw.link_stats()["sig_tx_pending"]:
            break
        hold_upright(fw, 1)
    dec = md.MAVLink(None)
    dec.robust_parsing = True
    dec.signing.secret_key = KEY
    return [m.text for m in dec.parse_buffer(fw.link_tx(1 << 16)) or [] if m.get_type() == "STATUSTEXT"]


def synced(**params):
    """A keyed vehicle whose owner (the default GCS stream) has been heard once:
    the vehicle's timestamp is synchronised, the bound holds."""
    fw = make(**params)
    owner = bf.Signer(KEY, t0=10_000_000)
    assert run(fw, owner.frame(MSGS["heartbeat"]))["sig_ok"] == 1
    return fw, owner


# ---- the forward bound (LINK_TS_AHEAD) ------------------------------------------------
def test_a_day_ahead_signed_frame_is_refused_and_the_owner_keeps_control():
    """Issue 16: one correctly signed frame a day ahead made every later frame of
    the owner a replay (locked out until reboot, or across reboots with the
    timestamp persisted). Now it is refused, changes nothing, is counted and
    reported once; the owner's next frames are accepted."""
    fw, owner = synced()
    assert fw.params()["LINK_TS_AHEAD"] == 60
    ts0 = fw.signing_timestamp()
    texts(fw)
    ahead = bf.Signer(KEY, t0=owner.timestamp + DAY)     # the owner's stream, its clock a day ahead
    assert run(fw, ahead.frame(MSGS["arm"]) + ahead.frame(MSGS["heartbeat"])) == {"sig_ahead": 2}
    assert not fw.armed
    assert fw.signing_timestamp() < ts0 + 10 * SEC       # not moved a day on
    got = texts(fw)
    assert got.count("Signing: timestamp too far ahead") == 1, got   # once, not per frame
    d = run(fw, owner.frame(MSGS["arm"]))
    assert d == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1, "cmd_accepted": 1}
    assert fw.armed
    # after an accepted frame, a new episode is reported again
    run(fw, ahead.frame(MSGS["heartbeat"]))
    assert texts(fw).count("Signing: timestamp too far ahead") == 1


def test_the_bound_edge_follows_the_vehicles_own_timestamp():
    """A frame exactly LINK_TS_AHEAD ahead of the vehicle's timestamp read before
    it is fed is accepted (the vehicle's clock only moves on meanwhile); one the
    bound plus the check's duration ahead is refused; the vehicle's estimate
    follows accepted frames, so a clock ahead by less than the bound is tracked."""
    fw, owner = synced(LINK_TS_AHEAD=2)
    s = bf.Signer(KEY, compid=150)
    e0 = fw.signing_timestamp()
    s.timestamp = e0 + 2 * SEC
    assert run(fw, s.frame(MSGS["heartbeat"]))["sig_ok"] == 1
    assert fw.signing_timestamp() >= e0 + 2 * SEC        # followed the accepted frame
    e1 = fw.signing_timestamp()
    margin = SEC // 2                                    # 100 ticks: more than one check lasts
    s.timestamp = e1 + 2 * SEC + margin
    assert run(fw, s.frame(MSGS["heartbeat"])) == {"sig_ahead": 1}
    assert fw.signing_timestamp() < e1 + margin          # so the frame was beyond the bound
    # the same stream, back within the bound: accepted (its last timestamp was not moved)
    s.timestamp = fw.signing_timestamp() + SEC
    assert run(fw, s.frame(MSGS["heartbeat"]))["sig_ok"] == 1
    # a larger bound admits what the smaller refused
    fw.set_param("LINK_TS_AHEAD", 3)
    s.timestamp = fw.signing_timestamp() + 2 * SEC + margin
    assert run(fw, s.frame(MSGS["heartbeat"]))["sig_ok"] == 1


def test_first_contact_after_a_key_install_may_jump_any_distance():
    """The vehicle has no wall clock: after a wired key install (a boot) its
    timestamp is only the persisted lower bound, so the first signed frame may
    set it (the SIL's ground station is 11 years ahead of a zero timestamp);
    the bound holds from that frame on."""
    fw = make()
    far = bf.Signer(KEY, t0=11 * 365 * DAY)
    assert run(fw, far.frame(MSGS["heartbeat"]))["sig_ok"] == 1
    assert fw.signing_timestamp() >= 11 * 365 * DAY
    far.timestamp += DAY
    assert run(fw, far.frame(MSGS["heartbeat"])) == {"sig_ahead": 1}


def test_a_ground_station_ahead_recovers_with_setup_signing_or_a_key_reinstall():
    """The recovery paths docs/security.md gives for a ground station whose
    clock is ahead by more than the bound: a SETUP_SIGNING (the same key is
    allowed) signed with a timestamp inside the bound, e.g. the vehicle's own
    from its signed telemetry, makes the next frame a first contact; so does the
    wired path (a reboot's key install)."""
    fw, owner = synced()
    gcs = bf.Signer(KEY, t0=owner.timestamp + DAY)
    assert run(fw, gcs.frame(MSGS["heartbeat"])) == {"sig_ahead": 1}
    setup = md.MAVLink_setup_signing_message(1, 1, KEY, 0)
    near = bf.Signer(KEY, t0=fw.signing_timestamp() + SEC)
    assert run(fw, near.frame(setup))["key_changes"] == 1
    assert run(fw, gcs.frame(MSGS["heartbeat"]))["sig_ok"] == 1
    assert fw.signing_timestamp() >= owner.timestamp + DAY
    # wired path
    fw2, owner2 = synced()
    gcs2 = bf.Signer(KEY, t0=owner2.timestamp + DAY)
    assert run(fw2, gcs2.frame(MSGS["heartbeat"])) == {"sig_ahead": 1}
    fw2.set_signing_key(KEY, fw2.signing_timestamp())
    assert run(fw2, gcs2.frame(MSGS["heartbeat"]))["sig_ok"] == 1


def test_a_replay_is_still_a_replay_and_an_ahead_refusal_moves_no_stream():
    fw, owner = synced()
    arm = owner.frame(MSGS["arm"])
    assert run(fw, arm)["cmd_accepted"] == 1 and fw.armed
    run(fw, owner.frame(MSGS["disarm"]))
    assert run(fw, arm) == {"sig_replay": 1} and not fw.armed
    # a far-ahead frame of the owner's stream is refused; the stream's last
    # timestamp did not move, so the owner's next frame is no replay
    ahead = bf.Signer(KEY, t0=owner.timestamp + DAY)
    assert run(fw, ahead.frame(MSGS["arm"])) == {"sig_ahead": 1}
    assert run(fw, arm) == {"sig_replay": 1} and not fw.armed
    assert run(fw, owner.frame(MSGS["arm"]))["cmd_accepted"] == 1 and fw.armed


# ---- the stream table: least recently used eviction -------------------------------------
def test_a_full_table_evicts_the_least_recently_used_stream_which_can_come_back():
    fw = make()
    ss = [bf.Signer(KEY, compid=100 + i, t0=2_000_000 + 100 * i) for i in range(9)]
    captured = {}
    for i in range(8):
        captured[i] = ss[i].frame(MSGS["arm"])
        assert run(fw, captured[i])["sig_ok"] == 1
        run(fw, ss[i].frame(MSGS["disarm"]))
    assert not fw.armed
    # stream 0 is the oldest, but it speaks again: stream 1 is now the least recently used
    assert run(fw, ss[0].frame(MSGS["heartbeat"])) == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1,
                                                       "gcs_heartbeats": 1}
    # a 9th stream: accepted, one eviction (refused before: sig_streams_full, a lockout)
    assert run(fw, ss[8].frame(MSGS["heartbeat"])) == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1,
                                                       "gcs_heartbeats": 1, "sig_evicted": 1}
    # stream 0 (the most recent before) is still known: its frame evicts nobody
    assert "sig_evicted" not in run(fw, ss[0].frame(MSGS["heartbeat"]))
    # stream 1's captured ARM replayed after its eviction: still a replay, not a new stream
    assert run(fw, captured[1]) == {"sig_replay": 1} and not fw.armed
    # stream 1 itself comes back with a fresh frame (evicting stream 2, now the oldest)
    d = run(fw, ss[1].frame(MSGS["arm"]))
    assert d == {"rx_frames": 1, "rx_handled": 1, "sig_ok": 1, "cmd_accepted": 1, "sig_evicted": 1}
    assert fw.armed
    assert fw.link_stats()["sig_evicted"] == 2
    # and the owner's own stream was never the one evicted while it was in use
    run(fw, ss[1].frame(MSGS["disarm"]))
    assert run(fw, captured[0]) == {"sig_replay": 1} and not fw.armed
