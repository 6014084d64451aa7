"""docs/results.md is what `pytwip compare` produces: the test re-runs the command
line recorded in the committed document (through the Python API) and asserts the
regenerated markdown is byte-identical; the figures it links must exist.

The same comparison checks that each combination is classified correctly (diverged
or not) on each trajectory: the flag agrees with the run's own log."""
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from pytwip import compare as cmp
from pytwip import paper
from pytwip.cli import build_parser, compare_config

from twiptest import ROOT

DOCS = ROOT / "docs"
RESULTS_MD = DOCS / "results.md"


def recorded_argv():
    text = RESULTS_MD.read_text(encoding="utf-8")
    lines = [ln.strip() for ln in text.splitlines() if ln.startswith("    pytwip compare")]
    assert len(lines) == 1, "docs/results.md must record exactly one command line"
    argv = shlex.split(lines[0])
    assert argv[:2] == ["pytwip", "compare"]
    return argv[2:]


@pytest.fixture(scope="module")
def comparison():
    argv = recorded_argv()
    args = build_parser().parse_args(["compare"] + argv)
    assert args.results_md, "the recorded command writes the results document"
    cfg = compare_config(args)
    cfg.jobs = None                       # all cores; the results do not depend on it
    return argv, args, cmp.run_compare(cfg)


@pytest.mark.slow
def test_results_md_is_regenerated_identically(comparison, tmp_path):
    argv, args, result = comparison
    md = tmp_path / Path(args.results_md).name
    shutil.copyfile(cmp.discussion_path(RESULTS_MD), cmp.discussion_path(md))
    cmp.write_results_md(result, md, {}, cmp.command_line(argv))
    new = md.read_text(encoding="utf-8")
    old = RESULTS_MD.read_text(encoding="utf-8")
    assert new == old, ("docs/results.md is stale: regenerate it with the command line it "
                        "records (" + cmp.command_line(argv) + ")")


def test_results_md_figures_exist():
    text = RESULTS_MD.read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert links, "the document links its figures"
    for link in links:
        p = RESULTS_MD.parent / link
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", link


def test_results_md_records_the_definitions_and_discussion():
    text = RESULTS_MD.read_text(encoding="utf-8")
    from pytwip.metrics import CFI_DEFINITION
    assert CFI_DEFINITION in text
    disc = cmp.discussion_path(RESULTS_MD).read_text(encoding="utf-8").strip("\n")
    assert disc in text


#: What our firmware does with its default gains (tests/system/test_controllers.py checks the
#: same per combination): with the LQR-tuned P (tools/tuning/lqr_p.py) no combination
#: diverges on any path (the paper: P-D and P-B diverge on the trifolium and the hexagon;
#: docs/results.md discusses it; with the Ziegler-Nichols gains they fall on every path).
#: Not the paper's table: a difference is reported, not hidden.
def _expected_diverged(traj, ctrl):
    return False


@pytest.mark.slow
@pytest.mark.parametrize("traj", cmp.DEFAULT_TRAJS)
@pytest.mark.parametrize("ctrl", paper.CONTROLLERS)
def test_each_combination_is_classified_correctly(comparison, traj, ctrl):
    _, _, result = comparison
    runs = {(r.traj, r.ctrl): r for r in result.runs}
    assert (traj, ctrl) in runs, f"{traj} {ctrl} missing from the recorded comparison"
    r = runs[(traj, ctrl)]
    assert not r.error, r.error
    s = r.summary
    assert s["diverged"] == _expected_diverged(traj, ctrl), (
        f"{traj} {ctrl}: diverged={s['diverged']} "
        f"({s.get('diverged_reason')} at {s.get('diverged_at_s')})")
    # the flag agrees with the run's own log: a diverged run left the envelope
    # (|theta| > pi/2, or more than 2 m from the reference) or was cut off by the
    # firmware's tip-over latch, and ended early; a run that did not diverge stayed
    # inside it for the whole duration
    log = r.log
    th = np.abs(np.asarray(log["theta_rad"]))
    d = np.hypot(np.asarray(log["x_m"]) - np.asarray(log["ref_x_m"]),
                 np.asarray(log["y_m"]) - np.asarray(log["ref_y_m"]))
    t_end = float(np.asarray(log["t_s"])[-1])
    if s["diverged"]:
        assert s["diverged_at_s"] is not None and t_end < s["duration_s"]
        assert np.nanmax(th) > 0.5 or np.nanmax(d) > 2.0
    else:
        assert t_end >= s["duration_s"] - 0.1
        assert np.nanmax(th) < np.pi / 2 and np.nanmax(d) < 2.0
