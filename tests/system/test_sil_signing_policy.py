"""Issue 16's signing policy in a signed SIL run (docs/security.md, "Timestamp
policy"): one correctly signed frame of the ground station's own stream with
a timestamp a day ahead (its clock wrong for a moment) arrives in the middle
of a keyed hexagon run. Before the policy the firmware took it and moved its
own timestamp a day on; the scripted pymavlink ground station follows the
timestamps it receives (pymavlink moves its own up to them), so the run went on,
but both clocks were a day ahead from then on, and a board that persists its
timestamp (as docs/security.md advises) would, after a reboot, refuse every
frame of a ground station with the right clock (a new stream more than 1 min
behind). Now the frame is refused (LINK_TS_AHEAD), counted, and neither clock
moves; the run goes on in TRACK to the end."""
import numpy as np
import pytest

from hil_sim.gcs import SIGN_T0
from hil_sim.runner import run_sil
from pytwip import badframes as bf

KEY = bytes(range(11, 43))
DAY = 86_400 * 100_000


class MisclockedOwner:
    """A second transmitter with the owner's key and stream (sysid 255,
    compid 190, link id 0) whose clock is a day ahead: one HEARTBEAT at 6 s."""

    def __init__(self, endpoint, sniffed):
        self.ep, self.sniffed = endpoint, sniffed
        self.sent = []

    def poll(self, t_s):
        if not self.sent and t_s >= 6.0:
            s = bf.Signer(KEY, t0=SIGN_T0 + int(t_s * 100_000) + DAY)
            data = s.frame(bf.handled_messages()["heartbeat"])
            self.sent.append((t_s, data))
            self.ep.write(data, t_s)


@pytest.mark.slow
def test_a_day_ahead_frame_of_the_owner_does_not_lock_the_ground_station_out():
    holder = {}

    def factory(ep, sniffed):
        holder["tx"] = MisclockedOwner(ep, sniffed)
        return holder["tx"]

    r = run_sil("hexagon", duration_s=12.0, signing_key=KEY, intruder=factory)
    s = r.summary
    assert holder["tx"].sent, "the day-ahead frame was sent"
    fw = s["link"]["firmware"]
    assert fw["sig_ahead"] == 1 and fw["sig_replay"] == 0
    assert fw["failsafe"] == 0
    assert s["released"] and not s["diverged"]
    t, modes = np.asarray(r.log["t_s"]), np.asarray(r.log["mode"])
    assert (modes[t >= 0] == 2).all() and (t >= 10).any()   # TRACK from the release to the end
    assert not s["link"]["ground"]["failures"]
    # the ground station's own signing timestamp (in the frames it sent) never
    # jumped: the vehicle's frames it follows stayed on the same clock
    ground = b"".join(holder["tx"].sniffed)
    stamps, i = [], 0
    while i + 12 <= len(ground):
        if ground[i] != 0xFD:
            i += 1
            continue
        n = ground[i + 1]
        if ground[i + 2] & bf.IFLAG_SIGNED:
            stamps.append(int.from_bytes(ground[i + 12 + n + 1:i + 12 + n + 7], "little"))
            i += 12 + n + 13
        else:
            i += 12 + n
    assert len(stamps) > 20
    assert max(stamps) < SIGN_T0 + 60 * 100_000, (max(stamps) - SIGN_T0) / 100_000
