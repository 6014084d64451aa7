"""docs/results.md is what `pytwip compare` produces: the test re-runs the command
line recorded in the committed document (through the Python API) and asserts the
regenerated markdown is byte-identical; the figures it links must exist.

The same comparison checks that each combination that exists in the firmware is
classified as the paper reports (diverged or not) on each trajectory."""
import re
import shlex
import shutil
from pathlib import Path

import pytest

from pytwip import compare as cmp
from pytwip import paper
from pytwip.cli import build_parser, compare_config

DOCS = Path(__file__).resolve().parents[1] / "docs"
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


#: What the paper reports: P-D and P-B diverge on the trifolium and the hexagon,
#: nothing diverges on the circle, S-* and 2S-* never diverge.
def _paper_diverges(traj, ctrl):
    fig = paper.SIMULATION.get((traj, ctrl), {}).get("diverged")
    return bool(fig and fig.value)


@pytest.mark.parametrize("traj", cmp.DEFAULT_TRAJS)
@pytest.mark.parametrize("ctrl", paper.CONTROLLERS)
def test_each_combination_is_classified_as_the_paper_reports(comparison, traj, ctrl):
    _, _, result = comparison
    runs = {(r.traj, r.ctrl): r for r in result.runs}
    if (traj, ctrl) not in runs:
        pytest.skip(f"{traj} {ctrl} not in the recorded comparison")
    r = runs[(traj, ctrl)]
    if r.error:
        # only a combination the firmware does not have yet may be an error row
        assert ctrl != "2S-B", r.error
        assert re.search(r"CTRL_(INNER|OUTER)=\d", r.error), r.error
        pytest.skip(f"{ctrl} is not in the firmware yet ({r.error})")
    assert r.summary["diverged"] == _paper_diverges(traj, ctrl), (
        f"{traj} {ctrl}: diverged={r.summary['diverged']} "
        f"({r.summary.get('diverged_reason')} at {r.summary.get('diverged_at_s')})")
