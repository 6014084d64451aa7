"""docs/model.md §5.10's parameter table is the world's registry
(``hil_sim.world.PARAMS``), made by tools/world_table.py: regenerate it with
``python tools/world_table.py --update`` after changing a world parameter."""
import dataclasses
import sys

from twiptest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import world_table as wt  # noqa: E402  (tools/world_table.py)
from hil_sim import world  # noqa: E402


def test_model_md_world_table_is_the_registry():
    text = wt.MODEL.read_text(encoding="utf-8")
    assert wt.current(text) == wt.block(), (
        "docs/model.md §5.10 is stale: python tools/world_table.py --update")


def test_the_table_has_one_row_per_parameter_with_its_figures():
    rows = [ln for ln in wt.table().splitlines()[2:]]
    assert len(rows) == len(world.PARAMS)
    by_name = {r.split("|")[1].strip().strip("`"): r for r in rows}
    assert set(by_name) == set(world.PARAMS)
    sig = by_name["uwb.sigma_m"]
    assert "| 0.1 | m | [0, 10] | `uwb.sigma` | fixed at 0 |" in sig
    assert "(0, ∞)" in by_name["plant.m"] and "settable" in by_name["plant.m"]
    assert "the firmware's ODO_CPR" in by_name["enc.cpr"] and "integer" in by_name["enc.cpr"]
    assert "fixed at the default" in by_name["uwb.rate_hz"]


def test_a_changed_registry_makes_the_check_fail(monkeypatch, capsys):
    assert wt.main(["--check"]) == 0
    p = world.PARAMS["uwb.sigma_m"]
    monkeypatch.setitem(wt.PARAMS, "uwb.sigma_m", dataclasses.replace(p, default=0.2))
    assert wt.main(["--check"]) == 1
    assert "--update" in capsys.readouterr().out
