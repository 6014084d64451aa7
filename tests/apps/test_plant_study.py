"""tools/bench/batch_plant_step.py (the plant integrator study of docs/performance.md)
with tiny settings: its open-loop replay through hil_sim.world.World reproduces the
recorded runs at the recording's integrator (to the last bits), and its figures order as the
integrators' accuracy does (a smoke test of the benchmark tool, not of the figures)."""
import sys

import numpy as np
import pytest

from twiptest import ROOT

sys.path.insert(0, str(ROOT / "tools" / "bench"))
import batch_plant_step as ps  # noqa: E402  (tools/bench/batch_plant_step.py)


@pytest.mark.slow
def test_open_loop_replay_is_the_recording_and_orders_the_integrators():
    lines = []
    configs = {k: ps.CONFIGS[k] for k in ("200 step", "1k step", "200 exact", "10k exact")}
    res = ps.open_loop([0], 2.5, 0.1, 0.5, configs=configs, out=lines.append)
    for profile in ("realistic", "paper"):
        r = res[profile]
        assert r["windows"] >= 3
        # the commands, delay and motor-lag state taken from the log drive the world
        # along the logged states: exactly, but for the heading, which the log holds
        # wrapped to [-pi, pi] (one rounding of 2 pi, ~1e-15, grown by the unstable
        # plant over the window); a tick's misalignment of the commands gives ~1e-3
        assert max(r["check"].values()) < 1e-12, r["check"]
        for e in ("pos", "theta"):
            assert np.all(np.isfinite(r["200 step"][e]))
            assert r["10k exact"][e].max() < r["200 exact"][e].max()
    real = res["realistic"]
    # with a 10 ms motor lag, stepping the lag is first order and solving it fourth
    # order: 200 Hz exact beats 1 kHz stepped by orders of magnitude
    for e in ("pos", "delta", "theta"):
        assert real["200 exact"][e].max() * 100 < real["1k step"][e].max()
        assert real["1k step"][e].max() < real["200 step"][e].max()
    assert any("realistic's" in ln for ln in lines)
