"""The firmware's golden trace (change indication; docs/firmware.md "The golden trace"):
the paper-profile hexagon with 2S-B on the rig's direct path, every tick of the hold and
of the 10 s after the release, twip_outputs_t and the estimate compared bit for bit with
tests/golden/firmware_hexagon_paper.csv. A deliberate change of the control or the
estimation changes the trace: regenerate it with ``python tools/golden_trace.py --update``
and commit it with the change, its summary in the commit message."""
import sys
from pathlib import Path

import numpy as np
import pytest

from twiptest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import golden_trace as gt  # noqa: E402  (tools/golden_trace.py)
from pytwip.firmware import lib  # noqa: E402


def check_against_stored(new: gt.Trace, stored_path: Path = gt.TRACE) -> None:
    """The assertion of the golden test: its message is the tool's summary and the
    command that regenerates the trace."""
    d = gt.diff(gt.read_trace(stored_path), new)
    name = (stored_path.relative_to(ROOT).as_posix() if stored_path.is_relative_to(ROOT)
            else str(stored_path))
    if not d.identical:
        pytest.fail(
            f"the firmware no longer reproduces its golden trace {name}:\n"
            f"{gt.format_summary(d, name)}\n"
            f"If the change of control or estimation is intended: {gt.COMMAND} (prints this "
            f"summary), review it, and commit the trace with the change (docs/firmware.md, "
            f"\"The golden trace\").", pytrace=False)


@pytest.fixture(scope="module")
def recorded() -> gt.Trace:
    return gt.record()


@pytest.fixture(scope="module")
def stored() -> gt.Trace:
    return gt.read_trace(gt.TRACE)


def test_the_firmware_reproduces_its_golden_trace(recorded):
    check_against_stored(recorded)


def test_the_trace_is_the_hold_and_10_s_after_the_release_of_the_paper_hexagon(stored):
    k, t = stored.cols["k"], stored.cols["t_s"]
    assert stored.run == {"traj": "hexagon", "ctrl": "2S-B", "profile": "paper", "link": "none",
                          "seed": "0", "duration_s": "10"}
    assert stored.rate_hz == 200.0
    assert k[0] == -200 and k[-1] == 2000 and np.array_equal(np.diff(k), np.ones(len(k) - 1))
    assert t[list(k).index(0)] == "0.0000" and t[-1] == "10.0000"
    # every field of twip_outputs_t and of twip_state_t is a column
    for ctype, prefix in (("twip_outputs_t", ""), ("twip_state_t", "est_")):
        for name, _ in gt.ffi.typeof(ctype).fields:
            assert prefix + name in stored.cols
    run = k >= 0      # released into TRACK (mode 2), armed, balancing: torques move
    assert set(stored.cols["mode"][run].tolist()) == {2} and set(stored.cols["mode"][~run].tolist()) == {0}
    assert np.all(stored.cols["flags"][run] & lib.TWIP_FLAG_ARMED)
    assert np.all(stored.cols["tau_left_nm"][~run] == 0)
    assert np.count_nonzero(stored.cols["tau_left_nm"][run]) > 1900
    assert np.all(stored.cols["status"] == 0)
    assert gt.TRACE.stat().st_size < 1_000_000


def test_the_trace_is_what_the_rigs_ordinary_run_logs(stored):
    """Recording changes nothing: run_sil without the recorder logs the same torques,
    mode and estimate, tick for tick (float32 widened exactly)."""
    log = gt.run_sil(**gt.RUN).log
    assert len(log["t_s"]) == stored.n
    assert np.array_equal(np.round(log["t_s"] * stored.rate_hz).astype(np.int64), stored.cols["k"])
    for col, logged in (("tau_left_nm", "tau_l_nm"), ("tau_right_nm", "tau_r_nm"),
                        ("mode", "mode")):
        assert np.array_equal(stored.cols[col].astype(np.float64), log[logged]), col
    for name, _ in gt.ffi.typeof("twip_state_t").fields:
        assert np.array_equal(stored.cols["est_" + name].astype(np.float64), log["est_" + name]), name


def _copy(tr: gt.Trace) -> gt.Trace:
    return gt.Trace(run=dict(tr.run), rate_hz=tr.rate_hz,
                    cols={name: col.copy() for name, col in tr.cols.items()})


def test_a_one_ulp_change_fails_with_the_summary_and_the_command(stored, tmp_path):
    new = _copy(stored)
    i = int(np.flatnonzero(new.cols["k"] == 500)[0])
    th = new.cols["est_theta_rad"]
    th[i] = np.nextafter(th[i], np.float32(np.inf))          # one ulp
    ulp = float(th[i]) - float(stored.cols["est_theta_rad"][i])
    assert ulp > 0
    j = int(np.flatnonzero(new.cols["k"] == -100)[0])
    new.cols["flags"][j] ^= lib.TWIP_FLAG_UWB_FIX
    new.cols["tau_right_nm"][i:i + 3] = -new.cols["tau_right_nm"][i:i + 3]   # a sign: 3 ticks

    d = gt.diff(stored, new)
    assert not d.identical
    by = {c.name: c for c in d.columns}
    assert sorted(by) == ["est_theta_rad", "flags", "tau_right_nm"]
    c = by["est_theta_rad"]
    assert (c.n_diff, c.first_k, c.first_tick, c.first_t) == (1, 500, 700, "2.5000")
    assert c.max_abs == ulp
    f = by["flags"]
    assert (f.n_diff, f.first_k, f.bits) == (1, -100, lib.TWIP_FLAG_UWB_FIX)
    tr = by["tau_right_nm"]
    assert (tr.n_diff, tr.first_k) == (3, 500)
    assert tr.max_abs == pytest.approx(2 * np.max(np.abs(stored.cols["tau_right_nm"][i:i + 3])))
    text = gt.format_summary(d)
    assert "3 of 17 columns differ" in text
    assert f"est_theta_rad  {1:>6}  {700:>10}  {500:>6}  {'2.5000':>8}  {ulp:.9g}" in text

    # the golden test's own assertion fails on it, with that summary and the command
    path = tmp_path / "perturbed.csv"
    gt.write_trace(stored, path)
    with pytest.raises(pytest.fail.Exception) as e:
        check_against_stored(new, path)
    msg = str(e.value)
    assert gt.COMMAND in msg and "est_theta_rad" in msg and "3 of 17 columns differ" in msg


def test_rows_and_columns_that_appear_or_vanish_are_reported(stored):
    new = _copy(stored)
    keep = new.cols["k"] < 1990                       # the run ended 11 ticks early
    new.cols = {name: col[keep] for name, col in new.cols.items()}
    del new.cols["est_w_radps"]
    new.run["duration_s"] = "9.945"
    d = gt.diff(stored, new)
    assert d.only_stored == list(range(1990, 2001)) and d.only_new == []
    assert d.removed == ["est_w_radps"] and d.columns == []
    assert d.run_changes == {"duration_s": ("10", "9.945")}
    text = gt.format_summary(d)
    assert "rows only in the stored trace: 11 (k 1990 .. 2000)" in text
    assert "columns removed: est_w_radps" in text


def test_the_file_holds_every_float32_exactly(stored, tmp_path):
    """Random bit patterns (denormals, infinities, NaNs, -0.0 among them) read back
    as the same bits; integer and flag columns as the same integers."""
    rng = np.random.default_rng(0)
    tr = _copy(stored)
    n = tr.n
    for name, _, kind in gt.COLUMNS:
        if kind == "f":
            bits = rng.integers(0, 2 ** 32, n, dtype=np.uint64).astype(np.uint32)
            bits[:6] = [0x80000000, 0x00000001, 0x007fffff, 0x7f800000, 0xff800000, 0x7fc00000]
            tr.cols[name] = bits.view(np.float32)
    tr.cols["flags"] = rng.integers(0, 2 ** 32, n, dtype=np.int64)
    tr.cols["status"] = rng.integers(-2 ** 31, 2 ** 31, n, dtype=np.int64)
    path = tmp_path / "trace.csv"
    gt.write_trace(tr, path)
    back = gt.read_trace(path)
    assert gt.diff(tr, back).identical
    for name, _, kind in gt.COLUMNS:
        if kind == "f":
            assert np.array_equal(back.cols[name].view(np.uint32), tr.cols[name].view(np.uint32))
        else:
            assert np.array_equal(back.cols[name], tr.cols[name])


def test_check_writes_nothing_and_update_rewrites_the_trace(recorded, tmp_path, monkeypatch,
                                                             capsys):
    monkeypatch.setattr(gt, "record", lambda: recorded)   # the run itself: the first test
    path = tmp_path / "trace.csv"
    old = _copy(recorded)
    old.cols["tau_left_nm"][-1] = np.float32(0.5)
    gt.write_trace(old, path)
    before = path.read_bytes()

    assert gt.main(["--check", "--trace", str(path)]) == 1
    out = capsys.readouterr().out
    assert "1 of 17 columns differ" in out and "tau_left_nm" in out and gt.COMMAND in out
    assert path.read_bytes() == before
    assert gt.main(["--trace", str(path)]) == 1              # --check is the default
    assert path.read_bytes() == before

    assert gt.main(["--update", "--trace", str(path)]) == 0
    out = capsys.readouterr().out
    assert "tau_left_nm" in out and "wrote" in out           # the summary, then the write
    assert path.read_text() == gt.format_trace(recorded)
    assert gt.main(["--check", "--trace", str(path)]) == 0
    assert "identical" in capsys.readouterr().out

    missing = tmp_path / "none.csv"
    assert gt.main(["--check", "--trace", str(missing)]) == 2 and not missing.exists()
    assert gt.main(["--update", "--trace", str(missing)]) == 0
    assert missing.read_text() == gt.format_trace(recorded)
