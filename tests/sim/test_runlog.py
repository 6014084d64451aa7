"""The rig's log (hil_sim.rig.RunLog) holds its samples in one buffer that
doubles when a run is longer than expected: the growth changes nothing in the log."""
import numpy as np
import pytest

from hil_sim import rig, runner
from hil_sim.runner import run_sil


@pytest.mark.slow
def test_the_log_does_not_depend_on_its_buffer_growing(monkeypatch):
    a = run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    grown = []

    class Small(rig.RunLog):
        def __init__(self, *args, **kw):
            kw["capacity"] = 16                        # doubled 16 -> 32 -> ... during the run
            super().__init__(*args, **kw)

        def _alloc(self, cap):
            grown.append(cap)
            super()._alloc(cap)

    monkeypatch.setattr(runner, "RunLog", Small)
    b = run_sil("circle", profile="realistic", link="spp", duration_s=2.0)
    assert len(grown) > 3
    assert a.log.keys() == b.log.keys()
    for k in a.log:
        assert np.array_equal(a.log[k], b.log[k], equal_nan=True), k
    assert a.summary["n_samples"] == b.summary["n_samples"] > 16
