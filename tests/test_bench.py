"""``pytwip bench`` prints its figures (no speed is asserted: the figures
depend on the machine and its load; the bench only has to measure them)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_bench_json_prints_the_keys(tmp_path):
    # the pytwip this test imported (installed, or the in-place build), not
    # whatever a working directory would shadow it with
    import pytwip
    where = str(Path(pytwip.__file__).resolve().parents[1])
    p = subprocess.run([sys.executable, "-m", "pytwip.cli", "bench", "--json", "--repeat", "1",
                        "--traj", "circle"], cwd=tmp_path, capture_output=True, text=True,
                       env={**__import__("os").environ, "PYTHONPATH": where})
    assert p.returncode == 0, p.stderr
    b = json.loads(p.stdout)
    for key in ("rtf_hexagon", "batch_rtf", "rtf", "end_to_end_s", "tick_us"):
        assert key in b
    # the pure-Python port is a benchmark tool (tools/bench/pyref_loop.py), not the product's
    assert "python_ref_ratio" not in b and "python_ref" not in b
    assert b["rtf_hexagon"] is None                      # hexagon was not measured
    assert b["rtf"]["circle"] > 0 and b["end_to_end_s"] > 0
    split = b["tick_us"]
    for part in ("firmware", "plant", "sensors", "link", "logging", "other"):
        assert split[part] >= 0.0
    assert all(split[p] > 0.0 for p in ("firmware", "plant", "sensors", "logging"))
    if b["batch_rtf"] is None:
        assert b["batch_note"]


def test_bench_refuses_bad_repeat(capsys):
    from pytwip.cli import main

    # refused by the parser (argparse exits with status 2), before anything runs
    with pytest.raises(SystemExit) as e:
        main(["bench", "--repeat", "0"])
    assert e.value.code == 2
    assert "--repeat" in capsys.readouterr().err
