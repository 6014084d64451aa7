"""docs/firmware.md's supervisor table is the firmware's transition table
(``k_rows`` in firmware/src/supervisor.c, read through ``twip_supervisor_table``),
made by tools/supervisor_table.py: regenerate it with
``python tools/supervisor_table.py --update`` after changing a row."""
import sys

from twiptest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import supervisor_table as st  # noqa: E402  (tools/supervisor_table.py)
from pytwip._twip import lib  # noqa: E402


def test_firmware_md_supervisor_table_is_the_firmwares():
    text = st.FIRMWARE_MD.read_text(encoding="utf-8")
    assert st.current(text) == st.block(), (
        "docs/firmware.md's supervisor table is stale: python tools/supervisor_table.py --update")


def test_the_table_has_the_rows_the_behaviour_needs():
    rows = st.rows()
    lines = st.table(rows).splitlines()[2:]
    assert len(lines) == len(rows) > 30
    by = {(r["event"], tuple(r["from"])): r for r in rows}
    arm = by[("ARM", ("DISARMED", "TIPPED", "IMU_FS"))]
    assert arm["guard"] == "prearm" and arm["to"] == "IDLE" and arm["action"] == "arm"
    tip = by[("TIP", ("BALANCE", "TRACK", "MANUAL", "BRAKING"))]
    assert tip["to"] == "TIPPED"
    assert by[("GCS_LOST", ("TRACK", "MANUAL"))]["to"] == "BALANCE"
    assert by[("STOPPED", ("BRAKING",))]["to"] == "DISARMED"
    # every state and event has a name (none is "?")
    names = {n for r in rows for n in r["from"] + [r["event"], r["to"], r["guard"], r["action"]]}
    assert "?" not in names
    assert {r["event"] for r in rows} == {
        st._name(lib.twip_supervisor_event_name, e) for e in range(lib.TWIP_SUP_N_EVENTS)}


def test_a_changed_table_makes_the_check_fail(monkeypatch, capsys):
    assert st.main(["--check"]) == 0
    rows = st.rows()
    rows[0] = dict(rows[0], to="BALANCE")
    monkeypatch.setattr(st, "rows", lambda: rows)
    assert st.main(["--check"]) == 1
    assert "--update" in capsys.readouterr().out
