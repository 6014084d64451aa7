"""A link that keeps its frames in noise (issue 16, "Link"; docs/link.md, "The
parser's rescan"): random bytes from a second transmitter on the ground side
of the SPP link (`pytwip sil --fault link-garbage@T+D:BYTES_PER_S`), up to the
link's whole capacity, lose no ground-station frame: every heartbeat the clean
run with the same seed delivered is delivered, the GCS failsafe never fires,
the mission is not abandoned, and the steady tracking RMS is that of the
clean run (within 10 %: the issue's bound). The parser discarded the bytes
after a false start byte before: 39 of 52 heartbeats at 8 KB/s on seed 0, four
GCS-failsafe HOLDs, the tracking abandoned (docs/link.md)."""
import json

import pytest

from hil_sim.faults import FaultSchedule
from hil_sim.runner import _Garbage
from pytwip.cli import main

SEED = 0
T0, D = 2.0, 20.0


def _sil(tmp_path, name, *extra):
    out = tmp_path / name
    rc = main(["sil", "--traj", "circle", "--link", "spp", "--seed", str(SEED),
               "--out", str(out), "--no-plot", *extra])
    assert rc == 0
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return _sil(tmp_path_factory.mktemp("clean"), "run")


@pytest.mark.parametrize("rate", [5000, 8000, 10000])
def test_random_bytes_on_spp_lose_no_frame(tmp_path, clean, rate):
    s = _sil(tmp_path, "run", "--fault", f"link-garbage@{T0:g}+{D:g}:{rate}")
    fw, ground = s["link"]["firmware"], s["link"]["ground"]
    g = s["link"]["garbage"][0]
    # the garbage went through: the whole span's bytes, all taken by the link
    assert g["bytes_offered"] == int(rate * D) and g["bytes_accepted"] == g["bytes_offered"]
    assert fw["rx_bytes"] >= g["bytes_offered"]
    # every heartbeat the clean run delivered, and every frame of the station's
    assert fw["gcs_heartbeats"] == clean["link"]["firmware"]["gcs_heartbeats"]
    assert fw["rx_frames"] == clean["link"]["firmware"]["rx_frames"]
    assert fw["rx_handled"] == clean["link"]["firmware"]["rx_handled"]
    # the ground-station failsafe never fired; the mission was not abandoned
    assert fw["failsafe_holds"] == 0 and fw["failsafe_stops"] == 0
    assert ground["failures"] == [] and s["ended_by"] == "duration" and not s["diverged"]
    assert s["fault_reactions"][0]["reaction"] == "none"
    assert s["fell_while_armed"] is False
    assert s["steady_rms_pos_m"] is not None
    assert abs(s["steady_rms_pos_m"] - clean["steady_rms_pos_m"]) <= 0.10 * clean["steady_rms_pos_m"]
    assert fw["rx_rescans"] > 0.05 * D * rate / 256        # false starts there were, rescanned
    # within the parser's per-tick budget
    assert fw["max_tick_parsed_bytes"] <= 256


def test_garbage_needs_a_link():
    from hil_sim.runner import run_sil
    with pytest.raises(ValueError, match="link-garbage fault needs a link"):
        run_sil("circle", link="none", duration_s=1.0, faults=["link-garbage@0+1:100"])


class _Ground:
    def __init__(self):
        self.chunks = []

    def write(self, data, t_s):
        self.chunks.append((t_s, bytes(data)))
        return len(data)


def _garbage(seed, spec="link-garbage@1+2:1000", rate_hz=200):
    g = _Garbage(FaultSchedule.from_specs([spec]), _Ground(), seed)
    for k in range(-100, 4 * rate_hz):
        t = k / rate_hz
        g.send(10.0 + t, t if k >= 0 else float("nan"))   # NaN: before the release
    return g


def test_garbage_is_seeded_deterministic_and_at_its_rate():
    a, b, c = _garbage(1), _garbage(1), _garbage(2)
    data = b"".join(d for _, d in a.ground.chunks)
    assert a.ground.chunks == b.ground.chunks
    assert data != b"".join(d for _, d in c.ground.chunks)
    assert len(data) == 2000 and a.summary()[0]["bytes_accepted"] == 2000
    times = [t for t, _ in a.ground.chunks]
    assert min(times) >= 11.0 - 1e-9 and max(times) <= 13.0 + 1e-9
    # about rate / tick rate bytes a tick: 5 at 1000 B/s and 200 Hz
    assert max(len(d) for _, d in a.ground.chunks) <= 6
    # bytes look random: every value appears (2000 draws of 256)
    assert len(set(data)) > 240
