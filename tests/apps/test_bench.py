"""``pytwip bench`` prints its figures (no speed is asserted: the figures
depend on the machine and its load; the bench only has to measure them)."""
import json

import pytest

from twiptest import run_pytwip


@pytest.mark.slow
def test_bench_json_prints_the_keys(tmp_path):
    # run_pytwip: the pytwip this test imported (installed, or the in-place
    # build), not whatever a working directory would shadow it with
    p = run_pytwip("bench", "--json", "--repeat", "1", "--traj", "circle", cwd=tmp_path, timeout=None)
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
