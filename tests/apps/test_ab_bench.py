"""tools/bench/ab_bench.py: ``pytwip bench``'s two target figures for two trees
side by side. The tool's own logic on made-up figures (fast), and one real
run of the tool with both trees = the pytwip under test at minimal settings
(structure and finite positive ratios only: no timing bound, the machine is
shared)."""
import importlib.util
import json
import math
import subprocess
import sys

import pytest

from twiptest import PKG_ROOT, ROOT, pkg_env

TOOL = ROOT / "tools" / "bench" / "ab_bench.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("ab_bench", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _runs(*values, cpu=None):
    return [{"value": v, "cpu_value": cpu, "via": "x"} for v in values]


def test_summary_best_median_ratio_and_targets():
    ab = load_tool()
    raw = {"rtf_hexagon": {"old": _runs(90.0, 120.0, 100.0), "new": _runs(150.0, 200.0, 180.0)},
           "batch_rtf": {"old": _runs(6000.0), "new": _runs(4000.0, cpu=4500.0)}}
    f = ab.summarise(raw)
    single, batch = f["rtf_hexagon"], f["batch_rtf"]
    # higher is faster: best is the largest factor, as pytwip bench's best of --repeat
    assert single["old"]["best"] == 120.0 and single["old"]["median"] == 100.0
    assert single["new"]["best"] == 200.0 and single["new"]["median"] == 180.0
    assert single["ratio_best"] == pytest.approx(200.0 / 120.0)
    assert single["ratio_median"] == pytest.approx(1.8)
    assert single["target"] == 100.0 and batch["target"] == 5000.0
    assert single["old"]["pass"] is True and single["new"]["pass"] is True
    assert batch["old"]["pass"] is True and batch["new"]["pass"] is False
    assert batch["new"]["cpu_best"] == 4500.0 and batch["old"]["cpu_best"] is None
    assert batch["ratio_best"] == pytest.approx(4000.0 / 6000.0)
    # shortened settings: figures and ratios, but no verdict against the targets
    g = ab.summarise(raw, targets_apply=False)
    assert all(g[k][t]["pass"] is None for k in g for t in ("old", "new"))
    assert g["rtf_hexagon"]["ratio_best"] == single["ratio_best"]
    # a tree without a figure (e.g. no batch_rtf in that tree): n/a, not a crash
    h = ab.summarise({"rtf_hexagon": raw["rtf_hexagon"],
                      "batch_rtf": {"old": [{"value": None, "via": "x"}], "new": _runs(5000.0)}})
    assert h["batch_rtf"]["old"]["best"] is None and h["batch_rtf"]["ratio_best"] is None
    assert h["batch_rtf"]["new"]["pass"] is True


def test_rounds_alternate_which_tree_goes_first():
    ab = load_tool()
    assert [ab.order(i) for i in range(4)] == [("old", "new"), ("new", "old")] * 2


def test_table_names_every_figure_ratio_and_verdict():
    ab = load_tool()
    raw = {"rtf_hexagon": {"old": _runs(120.0), "new": _runs(80.0)},
           "batch_rtf": {"old": _runs(5100.0), "new": _runs(5200.0)}}
    result = {"trees": {"old": {"path": "/a", "commit": "abc"}, "new": {"path": "/b", "commit": None}},
              "settings": {"bench_settings": True, "single_setting": "s", "batch_setting": "b"},
              "figures": ab.summarise(raw), "cpu_count": 2, "load_avg_start": 1.0,
              "load_avg_end": 1.5}
    text = ab.format_table(result)
    single = next(line for line in text.splitlines() if line.strip().startswith("single hexagon RTF "))
    assert "120.0x" in single and "80.0x" in single and "0.667" in single
    assert ">= 100x" in single and single.split()[-2:] == ["pass", "FAIL"]
    batch = next(line for line in text.splitlines() if line.strip().startswith("batch RTF "))
    assert "5,100x" in batch and ">= 5,000x" in batch and batch.split()[-2:] == ["pass", "pass"]


def test_refuses_a_folder_that_is_no_tree(tmp_path):
    ab = load_tool()
    with pytest.raises(SystemExit) as e:
        ab.parse_args(["--base", str(tmp_path)])
    assert e.value.code == 2


@pytest.mark.slow
def test_one_run_on_the_same_tree_twice(tmp_path):
    # both trees = the pytwip under test (the in-place build, or site-packages);
    # the wrapper runs the tool in this interpreter and checks afterwards that
    # the tool's own process never imported pytwip or hil_sim
    wrapper = ("import runpy, sys; sys.argv = sys.argv[1:]; "
               "code = 0\ntry: runpy.run_path(sys.argv[0], run_name='__main__')\n"
               "except SystemExit as e: code = e.code\n"
               "leak = sorted(m for m in sys.modules if m.split('.')[0] in ('pytwip', 'hil_sim'))\n"
               "assert not leak, leak\nsys.exit(code)")
    argv = [sys.executable, "-c", wrapper, str(TOOL), "--base", str(PKG_ROOT), "--new", str(PKG_ROOT),
            "--runs", "1", "--batch-runs", "1", "--warmup", "0", "--single-duration", "0.5",
            "--batch-n", "2", "--batch-duration", "0.2", "--json"]
    env = pkg_env()
    env.pop("PYTHONPATH")      # nothing importable in the tool's process but through the tool
    p = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["settings"]["bench_settings"] is False
    assert r["trees"]["old"]["path"] == r["trees"]["new"]["path"] == str(PKG_ROOT.resolve())
    for fig, via in (("rtf_hexagon", "hil_sim.runner.run_sil(duration_s=0.5)"),
                     ("batch_rtf", "hil_sim.batch.batch_rtf(profile='realistic', n=2, duration_s=0.2)")):
        f = r["figures"][fig]
        for t in ("old", "new"):
            assert f[t]["n"] == 1 and f[t]["via"] == [via]
            assert math.isfinite(f[t]["best"]) and f[t]["best"] > 0
            assert f[t]["pass"] is None            # shortened settings: no verdict
        for k in ("ratio_best", "ratio_median"):
            assert math.isfinite(f[k]) and f[k] > 0
        assert len(r["raw"][fig]["old"]) == len(r["raw"][fig]["new"]) == 1
    # each measurement imported the tree it was given
    for t in ("old", "new"):
        got = r["raw"]["rtf_hexagon"][t][0]["pytwip_file"]
        assert str(PKG_ROOT.resolve()) in got
    assert r["raw"]["batch_rtf"]["new"][0]["n"] == 2


@pytest.mark.slow
def test_default_single_figure_is_the_bench_s_own(tmp_path):
    # no shortened duration: the figure comes from the tree's pytwip.bench.sil_rtf
    # (what pytwip bench reports as rtf_hexagon), one hexagon run per tree
    p = subprocess.run([sys.executable, str(TOOL), "--base", str(PKG_ROOT), "--new", str(PKG_ROOT),
                        "--runs", "1", "--batch-runs", "0", "--warmup", "0", "--json"],
                       cwd=tmp_path, env=pkg_env(), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    f = r["figures"]["rtf_hexagon"]
    for t in ("old", "new"):
        run = r["raw"]["rtf_hexagon"][t][0]
        assert run["via"] == "pytwip.bench.sil_rtf"
        assert run["simulated_s"] > 40.0          # the hexagon's default two laps (48 s)
        assert run["value"] == pytest.approx(run["simulated_s"] / run["wall_s"])
        assert math.isfinite(f[t]["best"]) and f[t]["best"] > 0
    assert math.isfinite(f["ratio_best"]) and f["ratio_best"] > 0
    assert r["figures"]["batch_rtf"]["ratio_best"] is None        # --batch-runs 0
    assert r["raw"]["batch_rtf"] == {"old": [], "new": []}
