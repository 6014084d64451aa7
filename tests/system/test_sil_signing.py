"""A signed SIL run (docs/security.md): the firmware provisioned over the wired
path, the scripted ground station signing; an intruder on the same link sends
unsigned ARM/DISARM/mode/PARAM_SET frames, frames signed with another key and a
replay of a captured signed frame. None of it changes anything; each is counted."""
import numpy as np
import pytest

from hil_sim.runner import run_sil
from pytwip import badframes as bf
from pytwip import mavlink_dialect as md

KEY = bytes(range(11, 43))


class Intruder:
    """Sends hostile frames into the ground side of the link at set times."""

    def __init__(self, endpoint, sniffed):
        self.ep, self.sniffed = endpoint, sniffed
        self.unsigned = bf.Signer(None)
        self.wrong = bf.Signer(bytes(range(100, 132)), t0=40_000_000_000_000)
        m = bf.handled_messages()
        self.plan = [  # (boot time s, what)
            (0.5, lambda: self.unsigned.frame(m["arm"])),
            (5.0, lambda: self.unsigned.frame(m["disarm"])),
            (5.5, lambda: self.unsigned.frame(m["mode_balance"]) + self.unsigned.frame(m["set_mode"])),
            (6.0, lambda: self.unsigned.frame(md.MAVLink_param_set_message(
                1, 1, b"TEL_ATT_HZ", 1.0, md.MAV_PARAM_TYPE_REAL32))),
            (6.5, lambda: self.unsigned.frame(m["manual"])),
            (7.0, lambda: self.wrong.frame(m["disarm"])),
            (7.5, self.replay),
            (8.0, lambda: self.unsigned.frame(md.MAVLink_setup_signing_message(1, 1, bytes(range(1, 33)), 0))),
        ]
        self.replayed = None
        self.sent = []

    def replay(self):
        """The ground station's own signed ARM command, captured off the air."""
        dec = md.MAVLink(None)
        dec.robust_parsing = True
        for m in dec.parse_buffer(b"".join(self.sniffed)) or []:
            if m.get_type() == "COMMAND_LONG" and m.command == md.MAV_CMD_COMPONENT_ARM_DISARM:
                self.replayed = bytes(m.get_msgbuf())
        assert self.replayed is not None and self.replayed[2] & bf.IFLAG_SIGNED
        return self.replayed

    def poll(self, t_s):
        while self.plan and t_s >= self.plan[0][0]:
            _, make = self.plan.pop(0)
            data = make()
            self.sent.append((t_s, data))
            self.ep.write(data, t_s)


@pytest.fixture(scope="module")
def runs():
    holder = {}

    def factory(ep, sniffed):
        holder["intruder"] = Intruder(ep, sniffed)
        return holder["intruder"]

    signed = run_sil("hexagon", duration_s=12.0, signing_key=KEY, intruder=factory)
    return signed, holder["intruder"]


@pytest.mark.slow
def test_signed_run_reaches_track_and_tracks(runs):
    r, _ = runs
    s = r.summary
    assert s["released"] and not s["diverged"]
    fw = s["link"]["firmware"]
    assert fw["keyed"] == 1 and fw["sig_ok"] > 20 and fw["key_changes"] == 1
    g = s["link"]["ground"]
    assert g["done"] and not g["failures"]
    # the vehicle's frames are all signed; the GCS rejects only its first one or
    # two heartbeats, sent before the vehicle heard a signed frame and moved its
    # timestamp on from the boot value (a new stream > 1 min behind the GCS's)
    assert g["signing"]["goodsig_count"] > 200
    assert g["signing"]["badsig_count"] + g["signing"]["reject_count"] <= 3
    assert s["max_pos_err_m"] < 0.5
    t, modes = np.asarray(r.log["t_s"]), np.asarray(r.log["mode"])
    assert (modes[t >= 0] == 2).all() and (t >= 10).any()  # TRACK from the release to the end


@pytest.mark.slow
def test_intruder_changed_nothing_and_was_counted(runs):
    r, intr = runs
    fw = r.summary["link"]["firmware"]
    assert not intr.plan                                    # everything was sent
    assert fw["refused_unsigned_arm"] == 2                  # ARM at 0.5 s, DISARM at 5 s
    assert fw["refused_unsigned_mode"] == 2
    assert fw["refused_unsigned_param"] == 1
    assert fw["refused_unsigned_manual"] == 1
    assert fw["refused_unsigned_key"] == 1
    assert fw["sig_bad"] == 1                               # the other key's DISARM
    assert fw["sig_replay"] == 1                            # the captured ARM
    assert fw["param_sets_accepted"] == len(r.summary["link"]["ground"]["params_set"])
    assert r.params["TEL_ATT_HZ"] != 1.0
