"""One progress library (tqdm) for every long command: a bar on stderr when it
is a terminal, nothing (no carriage returns) into a file or pipe or with --json."""
import io
import sys

import pytest

from pytwip import bench
from pytwip.cliutil import progress


class FakeTty(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("stream, enabled, drawn", [
    (FakeTty, True, True), (io.StringIO, True, False), (FakeTty, False, False)])
def test_the_bar_only_on_a_terminal(stream, enabled, drawn, monkeypatch):
    s = stream()
    monkeypatch.setattr(sys, "stderr", s)
    with progress(3, "x", enabled=enabled) as bar:
        for _ in range(3):
            bar.update(1)
    assert ("3/3" in s.getvalue() and "\r" in s.getvalue()) == drawn
    if not drawn:
        assert s.getvalue() == ""


def _fake_bench(monkeypatch):
    """bench's measurements replaced by instant ones that tick the bar as the real ones do."""
    def sil_rtf(traj, repeat, bar=None):
        for _ in range(repeat):
            bench._tick(bar, f"sil {traj}")
        return {"simulated_s": 1.0, "wall_s": [1.0], "cpu_s": [1.0], "rtf_best": 1.0,
                "rtf_median": 1.0, "rtf_cpu_best": 1.0}

    def end_to_end(traj, repeat, bar=None):
        for _ in range(repeat):
            bench._tick(bar, "end to end")
        return {"wall_s": [1.0], "best_s": 1.0, "median_s": 1.0, "cpu_best_s": 1.0}

    monkeypatch.setattr(bench, "sil_rtf", sil_rtf)
    monkeypatch.setattr(bench, "end_to_end", end_to_end)
    monkeypatch.setattr(bench, "tick_split", lambda traj: {"ticks": 1, "total": 1.0})
    monkeypatch.setattr(bench, "batch_figure", lambda: {"batch_rtf": None, "note": "skipped"})


def test_bench_shows_its_progress_on_a_terminal(monkeypatch):
    _fake_bench(monkeypatch)
    tty = FakeTty()
    monkeypatch.setattr(sys, "stderr", tty)
    bench.run_bench(["hexagon", "circle"], repeat=2, progress=True)
    # 2 trajectories x 2 runs, the tick split, 2 end-to-end runs (the pure-Python
    # reference is no longer part of bench: tools/bench/pyref_loop.py)
    assert "7/7" in tty.getvalue()
    quiet = FakeTty()
    monkeypatch.setattr(sys, "stderr", quiet)
    bench.run_bench(["hexagon"], repeat=1, progress=False)          # --json
    assert quiet.getvalue() == ""


def test_sweep_bar_on_a_terminal_and_none_in_a_pipe(tmp_path, monkeypatch):
    from pytwip.sweep import parse_study, run_sweep

    study = parse_study('[study]\nname = "p"\ncontrollers = ["2S-B"]\ntrajectories = ["circle"]\n'
                        'runs = 1\nseed = 1\nduration_s = 0.5\n')
    tty = FakeTty()
    monkeypatch.setattr(sys, "stderr", tty)
    run_sweep(study, workers=1, progress=True)
    assert "1/1" in tty.getvalue() and "sweep p" in tty.getvalue()
    pipe = io.StringIO()
    monkeypatch.setattr(sys, "stderr", pipe)
    run_sweep(study, workers=1, progress=True)
    assert pipe.getvalue() == ""
