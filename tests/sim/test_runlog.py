"""The rig's log (hil_sim.rig.RunLog) collects its records in chunks: the
chunk size changes nothing in the log."""
import numpy as np
import pytest

from hil_sim.rig import RunLog
from hil_sim.runner import run_sil


@pytest.mark.slow
def test_the_log_does_not_depend_on_its_chunk_size(monkeypatch):
    a = run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    monkeypatch.setattr(RunLog, "CHUNK_ELEMS", 16)     # a flush every 16 ticks
    b = run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    assert a.log.keys() == b.log.keys()
    for k in a.log:
        assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k
    assert a.summary["n_samples"] == b.summary["n_samples"] > 16
