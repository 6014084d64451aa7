"""Bad input on the command line: every case ends in ONE clear line on stderr and
exit status 2, checked before any work starts (the run functions are replaced
by ones that fail the test if called; nothing is written anywhere: the test's
folder, where the command runs, is the same before and after).

Also: the exit codes of a closed stdout (141), a diverged run (3), --version,
one spelling per option (--jobs, comma lists / repeated --traj), the output
folder rules, a UTF-8 BOM in a path file, and the parquet check."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pytwip import limits
from pytwip.cli import main

# PKG_ROOT: where the pytwip under test lives (this tree after an in-place
# build, or site-packages after pip install .): what a subprocess must import
from twiptest import PKG_ROOT, ROOT, run_pytwip

STUDY = """
[study]
name = "t"
profile = "realistic"
controllers = ["2S-B"]
trajectories = ["circle"]
runs = 1
seed = 3
duration_s = 1.5
"""


class Ran(AssertionError):
    pass


def _never(*a, **k):
    raise Ran("a run started on bad input")


@pytest.fixture
def ws(tmp_path, monkeypatch):
    """A workspace: the command's cwd (so a default runs/ folder would show),
    a file, a non-empty foreign folder, and the run functions disarmed."""
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "study.toml").write_text(STUDY)
    monkeypatch.chdir(tmp_path)
    import hil_sim.runner
    import pytwip.bench
    import pytwip.compare
    import pytwip.sweep

    monkeypatch.setattr(hil_sim.runner, "run_sil", _never)
    monkeypatch.setattr(pytwip.compare, "run_compare", _never)
    monkeypatch.setattr(pytwip.compare, "run_one", _never)
    monkeypatch.setattr(pytwip.sweep, "run_sweep", _never)
    monkeypatch.setattr(pytwip.sweep, "run_task", _never)
    monkeypatch.setattr(pytwip.bench, "run_bench", _never)
    return tmp_path


def _snapshot(root: Path):
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            st = p.lstat()
            out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


# ---------------------------------------------------------------- files the cases need
def _csv(ws, name, text):
    p = ws / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return str(p)


def _big_rows(ws):            # the 2-million-row path file (12 MB)
    return _csv(ws, "big.csv", "t,x,y\n" + "0,0,0\n" * 2_000_000)


def _many_rows(ws):           # under the size limit, over the row limit
    rows = "".join(f"{i * 0.01:.2f},0,0\n" for i in range(limits.MAX_PATH_ROWS + 1))
    return _csv(ws, "rows.csv", "t,x,y\n" + rows)


def _study(ws, text, name="s.toml"):
    p = ws / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return str(p)


W = lambda ws: str(ws)              # noqa: E731
CASES = [
    # ---- sil: numbers and ranges
    ("sil-duration-1e7", lambda ws: ["sil", "--duration", "1e7"], "--duration"),
    ("sil-duration-0", lambda ws: ["sil", "--duration", "0"], "--duration"),
    ("sil-duration-neg", lambda ws: ["sil", "--duration", "-1"], "--duration"),
    ("sil-duration-nan", lambda ws: ["sil", "--duration", "nan"], "--duration"),
    ("sil-duration-inf", lambda ws: ["sil", "--duration", "inf"], "--duration"),
    ("sil-duration-abc", lambda ws: ["sil", "--duration", "abc"], "not a number"),
    ("sil-duration-underscore", lambda ws: ["sil", "--duration", "1_0"], "not a number"),
    ("sil-duration-ticks", lambda ws: ["sil", "--duration", "1000", "--set", "SYS_RATE_HZ=1000"],
     "control ticks"),
    ("sil-wait-inf", lambda ws: ["sil", "--gcs", "tcp:127.0.0.1:0", "--wait-timeout", "inf"],
     "--wait-timeout"),
    ("sil-wait-nan", lambda ws: ["sil", "--wait-timeout", "nan"], "--wait-timeout"),
    ("sil-wait-neg", lambda ws: ["sil", "--wait-timeout", "-5"], "--wait-timeout"),
    ("sil-wait-zero", lambda ws: ["sil", "--wait-timeout", "0"], "--wait-timeout"),
    ("sil-seed-neg", lambda ws: ["sil", "--seed", "-1"], "--seed"),
    ("sil-seed-float", lambda ws: ["sil", "--seed", "1.5"], "--seed"),
    ("sil-seed-huge", lambda ws: ["sil", "--seed", "99999999999999"], "--seed"),
    # ---- sil: --set
    ("sil-set-abc", lambda ws: ["sil", "--set", "CTRL_TAU_MAX=abc"], "'abc' is not a number"),
    ("sil-set-noeq", lambda ws: ["sil", "--set", "CTRL_TAU_MAX"], "NAME=VALUE"),
    ("sil-set-novalue", lambda ws: ["sil", "--set", "CTRL_TAU_MAX="], "no value"),
    ("sil-set-underscore", lambda ws: ["sil", "--set", "CTRL_TAU_MAX=1_0"], "'1_0' is not a number"),
    ("sil-set-noname", lambda ws: ["sil", "--set", "=1"], "NAME=VALUE"),
    ("sil-set-unknown", lambda ws: ["sil", "--set", "NOPE=1"], "NOPE"),
    ("sil-set-range", lambda ws: ["sil", "--set", "CTRL_TAU_MAX=1000"], "CTRL_TAU_MAX"),
    ("sil-set-nan", lambda ws: ["sil", "--set", "CTRL_TAU_MAX=nan"], "CTRL_TAU_MAX"),
    # ---- sil: the world
    ("sil-sensor-tau0", lambda ws: ["sil", "--sensor", "act.tau_max_nm=0"], "must be > 0"),
    ("sil-sensor-cpr0", lambda ws: ["sil", "--sensor", "enc.cpr=0"], "must be > 0"),
    ("sil-sensor-underscore", lambda ws: ["sil", "--sensor", "uwb.sigma_m=1_0"], "not a number"),
    ("sil-sensor-unknown", lambda ws: ["sil", "--sensor", "uwb.nope=1"], "valid names"),
    ("sil-sensor-rate", lambda ws: ["sil", "--sensor", "uwb.rate_hz=7"], "does not divide"),
    ("sil-plant-underscore", lambda ws: ["sil", "--plant", "m=1_0"], "not a number"),
    ("sil-plant-neg", lambda ws: ["sil", "--plant", "m=-1"], "positive"),
    ("sil-fault-unknown", lambda ws: ["sil", "--fault", "bogus@1"], "unknown fault"),
    ("sil-fault-syntax", lambda ws: ["sil", "--fault", "push@1"], "push@T:IMPULSE"),
    ("sil-ctrl", lambda ws: ["sil", "--ctrl", "LQR"], "unknown controller"),
    ("sil-profile", lambda ws: ["sil", "--profile", "nope"], "invalid choice"),
    # ---- sil: --traj files
    ("sil-traj-dir", lambda ws: ["sil", "--traj", str(ws / "empty")], "is a folder"),
    ("sil-traj-missing", lambda ws: ["sil", "--traj", str(ws / "nope.csv")], "no such file"),
    ("sil-traj-2M-rows", lambda ws: ["sil", "--traj", _big_rows(ws)], "larger than"),
    ("sil-traj-rows", lambda ws: ["sil", "--traj", _many_rows(ws)], "data rows"),
    ("sil-traj-speed-1e-12", lambda ws: ["sil", "--traj", _csv(ws, "slow.csv",
                                         "x,y,speed\n0,0,1e-12\n1,0,\n1,1,\n")], "speed 1e-12"),
    ("sil-traj-long", lambda ws: ["sil", "--traj", _csv(ws, "long.csv",
                                  "x,y,speed\n0,0,0.05\n900,0,\n900,900,\n")], "lasts more than"),
    ("sil-traj-binary", lambda ws: ["sil", "--traj", _csv(ws, "bin.csv", b"\xff\xfe\x00\x01" * 64)],
     "not UTF-8"),
    ("sil-traj-header", lambda ws: ["sil", "--traj", _csv(ws, "hdr.csv", "a,b,c\n1,2,3\n")],
     "unknown header"),
    ("sil-traj-name", lambda ws: ["sil", "--traj", "figure8"], "invalid choice"),
    # ---- sil: the output folder
    ("sil-out-empty-string", lambda ws: ["sil", "--out", ""], "--out is empty"),
    ("sil-out-file", lambda ws: ["sil", "--out", str(ws / "afile")], "not a folder"),
    ("sil-out-under-file", lambda ws: ["sil", "--out", str(ws / "afile" / "run")], "is a file"),
    ("sil-out-proc", lambda ws: ["sil", "--out", "/proc/twip-run"], "cannot create"),
    ("sil-out-proc-itself", lambda ws: ["sil", "--out", "/proc"], "not empty"),
    ("sil-out-foreign", lambda ws: ["sil", "--out", str(ws / "full")], "not a previous pytwip sil run"),
    # ---- sil: link options
    ("sil-gcs-garbage", lambda ws: ["sil", "--gcs", "garbage"], "--gcs"),
    ("sil-gcs-port", lambda ws: ["sil", "--gcs", "tcp:127.0.0.1:99999"], "port"),
    ("sil-gcs-nolink", lambda ws: ["sil", "--gcs", "tcp:127.0.0.1:0", "--link", "none"], "needs a link"),
    ("sil-preset", lambda ws: ["sil", "--link-preset", "nope"], "unknown spp preset"),
    ("sil-key-missing", lambda ws: ["sil", "--signing-key", str(ws / "nokey")], "--signing-key"),
    ("sil-key-bad", lambda ws: ["sil", "--signing-key", str(ws / "afile")], "64 hex"),
    ("sil-option", lambda ws: ["sil", "--bogus"], "unrecognized arguments"),
    # ---- compare
    ("cmp-traj-empty", lambda ws: ["compare", "--traj", ""], "--traj needs at least one"),
    ("cmp-traj-unknown", lambda ws: ["compare", "--traj", "circle,figure8"], "figure8"),
    ("cmp-traj-dir", lambda ws: ["compare", "--traj", str(ws / "empty")], "is a folder"),
    ("cmp-traj-speed", lambda ws: ["compare", "--traj", _csv(ws, "slow.csv",
                                   "x,y,speed\n0,0,1e-12\n1,0,\n1,1,\n")], "speed 1e-12"),
    ("cmp-ctrl", lambda ws: ["compare", "--ctrl", "2S-B", "--ctrl", "LQR"], "LQR"),
    ("cmp-jobs-0", lambda ws: ["compare", "--jobs", "0"], "--jobs"),
    ("cmp-jobs-neg", lambda ws: ["compare", "--jobs", "-2"], "--jobs"),
    ("cmp-jobs-abc", lambda ws: ["compare", "--jobs", "abc"], "--jobs"),
    ("cmp-jobs-huge", lambda ws: ["compare", "--jobs", "100000"], "--jobs"),
    ("cmp-duration-1e7", lambda ws: ["compare", "--duration", "1e7"], "--duration"),
    ("cmp-duration-nan", lambda ws: ["compare", "--duration", "nan"], "--duration"),
    ("cmp-duration-ticks", lambda ws: ["compare", "--duration", "1000", "--set", "SYS_RATE_HZ=1000"],
     "control ticks"),
    ("cmp-set-underscore", lambda ws: ["compare", "--set", "CTRL_TAU_MAX=1_0"], "not a number"),
    ("cmp-set-noeq", lambda ws: ["compare", "--set", "CTRL_TAU_MAX"], "NAME=VALUE"),
    ("cmp-set-range", lambda ws: ["compare", "--set", "SYS_RATE_HZ=5"], "SYS_RATE_HZ"),
    ("cmp-seed", lambda ws: ["compare", "--seed", "-1"], "--seed"),
    ("cmp-out-file", lambda ws: ["compare", "--out", str(ws / "afile")], "not a folder"),
    ("cmp-out-foreign", lambda ws: ["compare", "--out", str(ws / "full")], "not a previous pytwip compare"),
    ("cmp-out-empty-string", lambda ws: ["compare", "--out", ""], "--out is empty"),
    ("cmp-md-dir", lambda ws: ["compare", "--results-md", str(ws / "empty")], "is a folder"),
    ("cmp-md-under-file", lambda ws: ["compare", "--results-md", str(ws / "afile" / "r.md")], "is a file"),
    ("cmp-md-noplot", lambda ws: ["compare", "--results-md", str(ws / "r.md"), "--no-plot"],
     "needs the figures"),
    # ---- sweep
    ("sweep-missing", lambda ws: ["sweep", str(ws / "nope.toml")], "cannot read"),
    ("sweep-dir", lambda ws: ["sweep", str(ws / "empty")], "is a folder"),
    ("sweep-binary", lambda ws: ["sweep", _study(ws, bytes(range(256)) * 4)], "not UTF-8"),
    ("sweep-nul", lambda ws: ["sweep", _study(ws, "[study]\x00\nruns = 1\n")], "NUL"),
    ("sweep-not-toml", lambda ws: ["sweep", _study(ws, "this is = = not toml\n")], "not valid TOML"),
    ("sweep-huge", lambda ws: ["sweep", _study(ws, "#" * (limits.MAX_STUDY_FILE_BYTES + 1))], "larger than"),
    ("sweep-duration-1e12", lambda ws: ["sweep", _study(ws, STUDY.replace("1.5", "1e12"))], "duration_s"),
    ("sweep-duration-inf", lambda ws: ["sweep", _study(ws, STUDY.replace("1.5", "inf"))], "duration_s"),
    ("sweep-runs-0-file", lambda ws: ["sweep", _study(ws, STUDY.replace("runs = 1", "runs = 0"))], "runs"),
    ("sweep-ctrl", lambda ws: ["sweep", _study(ws, STUDY.replace('["2S-B"]', '["LQR"]'))], "LQR"),
    ("sweep-tau0", lambda ws: ["sweep", _study(ws, STUDY + '[fixed]\n"act.tau_max_nm" = 0.0\n')],
     "act.tau_max_nm"),
    ("sweep-runs-0", lambda ws: ["sweep", str(ws / "study.toml"), "--runs", "0"], "--runs"),
    ("sweep-runs-neg", lambda ws: ["sweep", str(ws / "study.toml"), "--runs", "-3"], "--runs"),
    ("sweep-runs-total", lambda ws: ["sweep", _study(ws, STUDY.replace('["2S-B"]', '["2S-B", "S-D"]')
                                                    + '[vary.m]\ndist = "grid"\nvalues = [1.9, 2.0, 2.1, '
                                                      '2.2, 2.3, 2.4]\n'),
                                     "--runs", "1000000"], "10 million"),
    ("sweep-jobs-0", lambda ws: ["sweep", str(ws / "study.toml"), "--jobs", "0"], "--jobs"),
    ("sweep-workers-0", lambda ws: ["sweep", str(ws / "study.toml"), "--workers", "0"], "--workers"),
    ("sweep-address", lambda ws: ["sweep", str(ws / "study.toml"), "--address", "tcp://x:1"],
     "--address is for --engine dask"),
    ("sweep-format", lambda ws: ["sweep", str(ws / "study.toml"), "--format", "xlsx"], "invalid choice"),
    ("sweep-out-file", lambda ws: ["sweep", str(ws / "study.toml"), "--out", str(ws / "afile")],
     "not a folder"),
    ("sweep-out-foreign", lambda ws: ["sweep", str(ws / "study.toml"), "--out", str(ws / "full")],
     "not a previous pytwip sweep"),
    # ---- bench
    ("bench-repeat-0", lambda ws: ["bench", "--repeat", "0"], "--repeat"),
    ("bench-repeat-neg", lambda ws: ["bench", "--repeat", "-1"], "--repeat"),
    ("bench-repeat-underscore", lambda ws: ["bench", "--repeat", "1_0"], "--repeat"),
    ("bench-repeat-huge", lambda ws: ["bench", "--repeat", "100000"], "--repeat"),
    ("bench-traj", lambda ws: ["bench", "--traj", "circle,figure8"], "figure8"),
    ("bench-traj-empty", lambda ws: ["bench", "--traj", ","], "at least one"),
    # ---- keygen
    ("keygen-empty", lambda ws: ["keygen", ""], "empty"),
    ("keygen-exists", lambda ws: ["keygen", str(ws / "afile")], "exists"),
    ("keygen-dir", lambda ws: ["keygen", str(ws / "empty")], "is a folder"),
    ("keygen-under-file", lambda ws: ["keygen", str(ws / "afile" / "k")], "cannot create"),
    # ---- the command itself
    ("no-command", lambda ws: [], "required"),
    ("unknown-command", lambda ws: ["fly"], "invalid choice"),
]


@pytest.mark.parametrize("make_argv, needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2_before_any_work(ws, make_argv, needle, capsys):
    argv = make_argv(ws)
    before = _snapshot(ws)
    try:
        code = main(argv)
    except SystemExit as e:            # refused by the parser
        code = e.code
    cap = capsys.readouterr()
    assert code == 2, (code, cap.err)
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert "Traceback" not in cap.err
    assert needle in lines[0], lines[0]
    assert cap.out == ""
    assert _snapshot(ws) == before        # nothing written: no runs/, no --out, no key


def test_parquet_without_pyarrow_is_refused_before_the_study(ws, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyarrow", None)        # import pyarrow -> ImportError
    before = _snapshot(ws)
    assert main(["sweep", str(ws / "study.toml"), "--format", "parquet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--format parquet needs pyarrow" in err[0]
    assert _snapshot(ws) == before


def test_the_cases_cover_every_command():
    prefixes = [c[0].split("-")[0] for c in CASES]
    for cmd in ("sil", "cmp", "sweep", "bench", "keygen"):
        assert prefixes.count(cmd) >= 4, cmd
    assert len(CASES) >= 100 and len({c[0] for c in CASES}) == len(CASES)


# ---------------------------------------------------------------- accepted input
def test_a_path_file_with_a_utf8_bom_is_read(tmp_path):
    from pytwip.paths import load_path_csv

    text = Path(ROOT / "examples/paths/figure8.csv").read_text()
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    a = load_path_csv(p)
    b = load_path_csv(ROOT / "examples/paths/figure8.csv")
    assert a.kind == "t,x,y" and (a.coeffs == b.coeffs).all()


def test_strict_numbers():
    from pytwip.cliutil import BadInput, strict_float, strict_int

    assert strict_float("1.5e-3", "x") == 1.5e-3 and strict_float("-2", "x") == -2.0
    assert strict_float(".5", "x") == 0.5 and strict_float("inf", "x") == float("inf")
    for bad in ("1_0", " 1", "1 ", "0x10", "", "1e", "١"):
        with pytest.raises(BadInput):
            strict_float(bad, "x")
    assert strict_int("42", "n") == 42
    for bad in ("1_0", "1.0", "", "+", "٣"):
        with pytest.raises(BadInput):
            strict_int(bad, "n")


def test_jobs_and_workers_are_one_option_in_sweep_and_compare():
    from pytwip.cli import build_parser

    p = build_parser()
    assert p.parse_args(["sweep", "s.toml", "--jobs", "3"]).jobs == 3
    assert p.parse_args(["sweep", "s.toml", "-j", "2"]).jobs == 2
    assert p.parse_args(["sweep", "s.toml", "--workers", "4"]).jobs == 4     # the hidden alias
    assert p.parse_args(["compare", "-j", "5"]).jobs == 5
    assert "--workers" not in p._subparsers._group_actions[0].choices["sweep"].format_help()


def test_traj_lists_take_commas_and_repetition_in_compare_and_bench(monkeypatch):
    from pytwip.cli import build_parser, compare_config

    p = build_parser()
    for argv in (["--traj", "hexagon,circle"], ["--traj", "hexagon", "--traj", "circle"],
                 ["--traj", "hexagon", "--traj", "circle,"]):
        assert compare_config(p.parse_args(["compare"] + argv)).trajs == ("hexagon", "circle")
    cfg = compare_config(p.parse_args(["compare", "--ctrl", "2S-B", "--ctrl", "s-d,2S-B"]))
    assert cfg.ctrls == ("2S-B", "S-D")
    import pytwip.bench

    seen = []
    monkeypatch.setattr(pytwip.bench, "main_bench", lambda t, j, r: seen.append(t) or 0)
    for argv in (["--traj", "hexagon,circle"], ["--traj", "hexagon", "--traj", "circle"]):
        assert main(["bench"] + argv) == 0
    assert seen == [["hexagon", "circle"], ["hexagon", "circle"]]


def test_help_states_each_commands_default_profile_and_the_exit_codes(capsys):
    for cmd, default, other in (("sil", "realistic", "paper"), ("compare", "paper", "realistic")):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert f"{default} (the default of {cmd}" in text
        assert f"defaults to {other}" in text
        assert "3 sil: the vehicle diverged" in text and "141 stdout closed" in text


# ---------------------------------------------------------------- the output folder
def test_out_accepts_a_previous_run_of_the_same_command_and_replaces_it(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["sil", "--traj", "circle", "--duration", "1", "--link", "none", "--profile", "paper",
            "--out", str(out)]
    assert main(args) == 0                                   # new folder
    assert (out / "plot.png").exists()
    assert main(args + ["--no-plot"]) == 0                   # the same command's folder: replaced
    assert sorted(p.name for p in out.iterdir()) == ["log.csv", "params.json", "summary.json"] \
        or sorted(p.name for p in out.iterdir()) == ["log.csv", "summary.json"]
    assert not (out / "plot.png").exists()                   # no stale file of the first run
    capsys.readouterr()
    # a compare run folder is not a sil run folder, and the other way round
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "summaries.json").write_text("[]")
    assert main(args[:-1] + [str(tmp_path / "c")]) == 2
    assert "not a previous pytwip sil run folder" in capsys.readouterr().err


def test_the_default_folder_stays_under_runs(tmp_path, monkeypatch):
    from pytwip.cli import _new_run_dir

    monkeypatch.chdir(tmp_path)
    for name in ("../../etc", "/abs/x", "a/b", "..", ""):
        d = _new_run_dir("sweep", name)
        assert d.parent == Path("runs") and ".." not in d.parts and len(d.parts) == 2, d


def test_a_failed_start_leaves_no_output_folder(tmp_path, monkeypatch, capsys):
    """The folder is created before the run; a run that cannot start removes it."""
    import hil_sim.runner
    from hil_sim.runner import SilError

    def stuck(**kw):
        assert (tmp_path / "a" / "b").is_dir()         # created before the run
        raise SilError("the ground station never got the vehicle into TRACK")
    monkeypatch.setattr(hil_sim.runner, "run_sil", stuck)
    assert main(["sil", "--duration", "1", "--out", str(tmp_path / "a" / "b")]) == 2
    assert "never got the vehicle" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- exit codes
def test_version_is_the_package_metadata():
    from importlib.metadata import version

    r = run_pytwip("--version", cwd=PKG_ROOT, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"pytwip {version('pytwip')}"


@pytest.mark.parametrize("argv, code", [
    # argparse writes --help/--version itself: Python 3.11 swallows the write error
    # (exit 0), 3.10 raises it and run_main makes it the quiet 141
    (["sil", "--help"], (0, 141)), (["--version"], (0, 141)),
    (["sil", "--traj", "circle", "--duration", "1", "--link", "none", "--profile", "paper",
      "--no-plot", "--json", "--out", "OUT"], 141),
    (["sil", "--traj", "circle", "--duration", "1", "--link", "none", "--profile", "paper",
      "--no-plot", "--out", "OUT"], 141)])
def test_a_closed_stdout_is_a_quiet_exit(argv, code, tmp_path):
    """`pytwip ... | head`: stdout's reader is gone before anything is written
    (a pipe whose read end is closed: every write fails with EPIPE)."""
    argv = [a.replace("OUT", str(tmp_path / "o")) for a in argv]
    r_fd, w_fd = os.pipe()
    os.close(r_fd)
    try:
        p = run_pytwip(*argv, stdout=w_fd, stderr=subprocess.PIPE, cwd=tmp_path, timeout=120)
    finally:
        os.close(w_fd)
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
    assert p.stderr == ""
    assert p.returncode in (code if isinstance(code, tuple) else (code,))


def test_a_diverged_run_exits_3_with_its_outputs(tmp_path, capsys):
    """A tilt past the cut-off at release (theta0 far beyond what the plant
    recovers from with a torque limit this small) diverges; sil exits 3."""
    out = tmp_path / "o"
    code = main(["sil", "--traj", "circle", "--duration", "3", "--link", "none", "--profile",
                 "paper", "--set", "CTRL_TAU_MAX=0.05", "--no-plot", "--out", str(out)])
    cap = capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["diverged"] is True
    assert code == 3
    assert "diverged" in cap.err.splitlines()[-1]


def test_a_run_that_holds_exits_0(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["sil", "--traj", "circle", "--duration", "2", "--link", "none", "--profile",
                 "paper", "--no-plot", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["diverged"] is False
    head = capsys.readouterr().out.splitlines()[0]
    assert head.startswith("pytwip sil: circle with 2S-B, paper profile,") and "seed 0" in head


def test_in_compare_and_sweep_a_diverged_run_is_a_result_exit_0(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["compare", "--traj", "circle", "--ctrl", "2S-B", "--duration", "3", "--link", "none",
                 "--set", "CTRL_TAU_MAX=0.05", "--no-plot", "--out", str(out)]) == 0
    assert json.loads((out / "summaries.json").read_text())[0]["diverged"] is True
    study = tmp_path / "s.toml"
    study.write_text(STUDY.replace('profile = "realistic"', 'profile = "paper"')
                     .replace("1.5", "3.0") + "[fixed]\nCTRL_TAU_MAX = 0.05\n")
    assert main(["sweep", str(study), "--jobs", "1", "--no-plot", "--format", "csv", "--json",
                 "--out", str(tmp_path / "w")]) == 0
    s = json.loads((tmp_path / "w" / "study.json").read_text())
    assert s["success_rate"][0]["success"] == 0 and s["runs"] == 1


def test_ctrl_c_is_one_line_and_exit_130(tmp_path, monkeypatch, capsys):
    import hil_sim.runner

    def interrupted(**kw):
        raise KeyboardInterrupt
    monkeypatch.setattr(hil_sim.runner, "run_sil", interrupted)
    assert main(["sil", "--duration", "1", "--out", str(tmp_path / "o")]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["pytwip: interrupted"]
    assert not (tmp_path / "o").exists()
