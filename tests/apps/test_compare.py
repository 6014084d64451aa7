"""pytwip compare: the six-controller comparison (CLI subsets, error rows, JSON,
the table against the summaries, the paper's cells, agreement verdicts)."""
import csv
import io
import json
import math
import sys

import numpy as np
import pytest

from pytwip import compare as cmp
from pytwip import paper
from pytwip.cli import main
from pytwip.metrics import summarize

REQUIRED_KEYS = {"traj", "ctrl", "profile", "duration_s", "diverged", "tilt_settling_s",
                 "tilt_overshoot_pct", "ex_settling_s", "ey_settling_s", "edelta_settling_s",
                 "ex_overshoot_pct", "ey_overshoot_pct", "edelta_overshoot_pct",
                 "cfi", "rms_x_m", "rms_y_m", "peak_tau_v_nm", "peak_tau_w_nm", "error"}


def _run_cli(args, capsys):
    code = main(["compare"] + args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.slow
def test_cli_subset_writes_table_csv_json_and_figure(tmp_path, capsys):
    out = tmp_path / "cmp"
    code, text, _ = _run_cli(["--traj", "circle", "--ctrl", "2S-B", "--duration", "4",
                              "--out", str(out)], capsys)
    assert code == 0
    rows = list(csv.DictReader(io.StringIO((out / "table.csv").read_text())))
    assert [(r["traj"], r["ctrl"]) for r in rows] == [("circle", "2S-B")]
    assert rows[0]["error"] == "" and rows[0]["diverged"] == "no"
    sums = json.loads((out / "summaries.json").read_text())
    assert len(sums) == 1 and sums[0]["duration_s"] == 4.0 and sums[0]["profile"] == "paper"
    assert sums[0]["link_kind"] == "spp"            # the sil default link
    png = (out / "compare_circle.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    # the printed table is table.md, then the timing (printed only)
    assert (out / "table.md").read_text() in text
    assert "x real time" in text and "1 runs (1 ran, 0 could not start)" in text


def test_table_contents_equal_the_summaries(tmp_path, capsys):
    out = tmp_path / "cmp"
    code, _, _ = _run_cli(["--traj", "circle,hexagon", "--ctrl", "2S-B", "--duration", "5",
                           "--link", "none", "--out", str(out), "--no-plot"], capsys)
    assert code == 0
    assert not list(out.glob("*.png"))
    rows = list(csv.DictReader(io.StringIO((out / "table.csv").read_text())))
    sums = json.loads((out / "summaries.json").read_text())
    assert [(r["traj"], r["ctrl"]) for r in rows] == [(s["traj"], s["ctrl"]) for s in sums] \
        == [("circle", "2S-B"), ("hexagon", "2S-B")]
    for row, s in zip(rows, sums):
        assert s["link_kind"] == "none"
        for key, _, head, fmt in cmp.TABLE_COLUMNS:
            v = s.get(key)
            if v is None:
                assert row[head] in ("n.s.", "-")
            else:
                decimals = int(fmt[3])
                assert float(row[head]) == pytest.approx(v, abs=0.51 * 10 ** -decimals), key
        assert row["diverged"] == ("no" if not s["diverged"] else row["diverged"])
        assert row["paper"] == cmp.paper_cell(s["traj"], s["ctrl"])
    # the hexagon has reference jumps: its release-transient settling differs from the whole run's
    hexa = sums[1]
    assert hexa["n_reference_jumps"] >= 1
    assert rows[1]["theta_settling_release_s"] == f"{hexa['tilt_settling_release_s']:.2f}"


def test_json_output_parseable_with_expected_keys(tmp_path, capsys):
    code, text, err = _run_cli(["--traj", "hexagon", "--ctrl", "2S-B", "--duration", "3",
                                "--link", "none", "--out", str(tmp_path), "--no-plot", "--json"],
                               capsys)
    assert code == 0
    data = json.loads(text)                    # stdout is only the JSON list
    assert isinstance(data, list) and len(data) == 1
    s = data[0]
    assert REQUIRED_KEYS <= set(s)
    assert s["traj"] == "hexagon" and s["ctrl"] == "2S-B" and s["error"] is None
    assert s == json.loads((tmp_path / "summaries.json").read_text())[0]
    assert "[#" not in err and "[." not in err


class _FakeTty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_tty_and_off_with_json(tmp_path, capsys, monkeypatch):
    args = ["--traj", "circle", "--ctrl", "2S-B", "--duration", "2", "--link", "none",
            "--no-plot"]
    fake = _FakeTty()
    monkeypatch.setattr(sys, "stderr", fake)
    assert main(["compare"] + args + ["--out", str(tmp_path / "a")]) == 0
    assert "| 1/1 [" in fake.getvalue() and "\r" in fake.getvalue()   # tqdm's bar, on stderr
    capsys.readouterr()
    fake2 = _FakeTty()
    monkeypatch.setattr(sys, "stderr", fake2)
    assert main(["compare"] + args + ["--out", str(tmp_path / "b"), "--json"]) == 0
    assert "1/1" not in fake2.getvalue() and "\r" not in fake2.getvalue()
    assert isinstance(json.loads(capsys.readouterr().out), list)


def test_progress_bar_off_when_stderr_is_not_a_tty(tmp_path, capsys):
    code, _, err = _run_cli(["--traj", "circle", "--ctrl", "2S-B", "--duration", "1",
                             "--link", "none", "--no-plot", "--out", str(tmp_path)], capsys)
    assert code == 0 and "1/1" not in err and "\r" not in err


@pytest.mark.slow
def test_a_run_that_cannot_start_is_an_error_row(tmp_path, capsys, monkeypatch):
    """A controller the firmware refuses becomes an error row, not a crash (jobs 1:
    in this process, so the refusal can be injected whatever the firmware has)."""
    import hil_sim.runner as runner
    from pytwip.firmware import TwipError

    real = runner.run_sil

    def refusing(**kw):
        if kw["ctrl"] == "P-D":
            raise TwipError(-4, "set parameter CTRL_INNER=0")
        return real(**kw)
    monkeypatch.setattr(runner, "run_sil", refusing)
    out = tmp_path / "cmp"
    code, text, err = _run_cli(["--traj", "circle", "--ctrl", "P-D,2S-B", "--duration", "2",
                                "--link", "none", "--jobs", "1", "--out", str(out)], capsys)
    assert code == 0
    assert "1 of 2 runs could not start" in err
    rows = list(csv.DictReader(io.StringIO((out / "table.csv").read_text())))
    pd_row, sb_row = rows
    assert pd_row["ctrl"] == "P-D" and pd_row["diverged"] == "ERROR"
    assert pd_row["error"].startswith("TwipError: ") and "CTRL_INNER=0" in pd_row["error"]
    assert all(pd_row[c[2]] == "" for c in cmp.TABLE_COLUMNS)
    assert pd_row["paper"] == "θ ts ≈ 7.06 s; e_x ts 4.44 s"       # the paper's cell still shown
    assert sb_row["error"] == "" and sb_row["diverged"] == "no"
    md = (out / "table.md").read_text()
    assert "| circle | P-D | ERROR |" in md and "run failed: TwipError" in md
    sums = json.loads((out / "summaries.json").read_text())
    assert sums[0]["error"] == pd_row["error"] and sums[0]["diverged"] is None
    # the figure shows the run that ran and names the one that did not
    assert (out / "compare_circle.png").exists()


def test_all_runs_failing_exits_1(tmp_path, capsys, monkeypatch):
    import hil_sim.runner as runner

    def refusing(**kw):
        raise ValueError("nothing runs")
    monkeypatch.setattr(runner, "run_sil", refusing)
    code, _, err = _run_cli(["--traj", "circle", "--ctrl", "2S-B", "--jobs", "1",
                             "--out", str(tmp_path), "--no-plot"], capsys)
    assert code == 1 and "1 of 1 runs could not start" in err


def test_parallel_matches_serial(tmp_path):
    cfg = cmp.CompareConfig(trajs=("circle", "hexagon"), ctrls=("2S-B",), duration_s=2.0,
                            link="none", jobs=2)
    par = cmp.run_compare(cfg)
    cfg.jobs = 1
    ser = cmp.run_compare(cfg)
    assert par.jobs == 2 and ser.jobs == 1
    strip = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "realtime_factor")}
    assert [strip(s) for s in par.summaries()] == [strip(s) for s in ser.summaries()]
    assert cmp.table_csv(par.runs) == cmp.table_csv(ser.runs)


@pytest.mark.parametrize("args, msg", [
    (["--traj", "figure8"], "unknown trajectory 'figure8'"),
    (["--ctrl", "2S-B,LQR"], "unknown controller 'LQR'"),
    (["--traj", ""], "--traj needs at least one"),
    (["--duration", "-1"], "argument --duration: '-1' is out of range (a finite number > 0 s"),
    (["--jobs", "0"], "argument -j/--jobs: '0' is out of range (an integer 1..256)"),
    (["--set", "SYS_RATE_HZ=5"], "SYS_RATE_HZ"),
    (["--results-md", "x.md", "--no-plot"], "--results-md needs the figures"),
])
def test_bad_arguments_are_clear_errors(args, msg, capsys, tmp_path):
    try:
        code, _, err = _run_cli(args + ["--out", str(tmp_path)], capsys)
    except SystemExit as e:            # refused by the parser (a number out of its range)
        code, err = e.code, capsys.readouterr().err
    assert code == 2 and msg in err


def test_ctrl_list_is_canonical_and_deduplicated(capsys):
    from pytwip.cli import build_parser, compare_config
    cfg = compare_config(build_parser().parse_args(["compare", "--ctrl", "2s-b, 2SB,s-d",
                                                    "--traj", "hexagon,circle"]))
    assert cfg.ctrls == ("2S-B", "S-D") and cfg.trajs == ("hexagon", "circle")
    assert [(s["traj"], s["ctrl"]) for s in cfg.specs()] == [
        ("hexagon", "2S-B"), ("hexagon", "S-D"), ("circle", "2S-B"), ("circle", "S-D")]
    d = compare_config(build_parser().parse_args(["compare"]))
    assert d.trajs == ("circle", "trifolium", "hexagon") and d.ctrls == paper.CONTROLLERS
    assert d.profile == "paper" and d.link == "spp" and d.jobs is None


def test_csv_trajectory_goes_through_pytwip_paths(monkeypatch):
    import pytwip.paths as mod     # compare imports it at its top: the function is replaced
    calls = []
    monkeypatch.setattr(mod, "resolve_traj", lambda arg: calls.append(arg) or ("mypath", {"csv": arg}))
    assert cmp.resolve_traj("/data/my_path.CSV") == ("mypath", {"csv": "/data/my_path.CSV"})
    assert calls == ["/data/my_path.CSV"]
    assert cmp.resolve_traj("Circle") == ("circle", "circle")
    monkeypatch.setattr(mod, "resolve_traj", lambda arg: open(arg))
    code = main(["compare", "--traj", "/nonexistent/x.csv"])
    assert code == 2
    monkeypatch.undo()             # an unknown name is pytwip.paths' own refusal
    with pytest.raises(ValueError, match="unknown trajectory"):
        cmp.resolve_traj("square")


# ---------------------------------------------------------------- synthetic runs

def _synthetic_log(n=2001, t_end=20.0):
    """theta = 0.2 e^-t, e_x = 0.5 e^-t/2 (never crosses), e_y = 0.1 e^-t cos(pi t/2)."""
    t = np.linspace(0.0, t_end, n)
    xr, yr = t * 0.5, np.zeros_like(t)
    ex = 0.5 * np.exp(-t / 2)
    ey = 0.1 * np.exp(-t) * np.cos(np.pi * t / 2)
    return {"t_s": t, "x_m": xr - ex, "y_m": yr - ey, "ref_x_m": xr, "ref_y_m": yr,
            "delta_rad": np.zeros_like(t), "ref_delta_rad": np.zeros_like(t),
            "theta_rad": 0.2 * np.exp(-t), "e_x_m": ex, "e_y_m": ey,
            "e_delta_rad": np.zeros_like(t), "tau_v_nm": 1.5 * np.sin(t),
            "tau_w_nm": -0.25 * np.exp(-t)}


def test_table_row_matches_hand_computed_metrics():
    log = _synthetic_log()
    s = summarize(log, traj="circle", ctrl="2S-B", profile="paper")
    s["error"] = None
    row = cmp.table_rows([cmp.RunResult("circle", "2S-B", s, None, 0.0)])[0]
    # theta: band max(2 % of 0.2, 0.01) = 0.01 -> 0.2 e^-t = 0.01 at t = ln 20
    assert row["theta_settling_s"] == f"{math.log(20.0):.2f}" == "3.00"
    assert row["theta_overshoot_pct"] == "0.0"
    # e_x: band max(0.01, 0.01) -> 0.5 e^-t/2 = 0.01 at t = 2 ln 50
    assert row["ex_settling_s"] == f"{2 * math.log(50.0):.2f}"
    # e_y: first negative peak of 0.1 e^-t cos(pi t / 2): d/dt = 0 at tan(pi t/2) = -2/pi
    tp = (math.pi - math.atan(2 / math.pi)) * 2 / math.pi
    assert row["ey_overshoot_pct"] == f"{-100 * math.exp(-tp) * math.cos(math.pi * tp / 2):.1f}"
    # CFI: d = hypot(e_x, e_y) decreases from hypot(0.5, 0.1) to about 0.5 e^-10
    t = log["t_s"]
    d = np.hypot(log["e_x_m"], log["e_y_m"])
    dn = (d - d.min()) / (d.max() - d.min())
    assert row["cfi"] == f"{np.trapezoid(dn, t) / t[-1]:.3f}"
    assert row["peak_tau_v_nm"] == "1.50" and row["peak_tau_w_nm"] == "0.25"
    assert row["diverged"] == "no"
    # RMS of x - x_r = -e_x over the steady-state window (t >= 10 s)
    keep = t >= 10.0
    want = math.sqrt(np.trapezoid(log["e_x_m"][keep] ** 2, t[keep]) / (t[keep][-1] - t[keep][0]))
    assert float(row["steady_rms_x_m"]) == pytest.approx(want, abs=6e-4)


def test_diverged_cell_and_not_settled():
    s = {"diverged": True, "diverged_reason": "fell", "diverged_at_s": 3.456,
         "tilt_settling_s": None, "cfi": None, "error": None}
    row = cmp.table_rows([cmp.RunResult("hexagon", "P-D", s, None, 0.0)])[0]
    assert row["diverged"] == "yes (fell, 3.46 s)"
    assert row["theta_settling_s"] == "n.s." and row["cfi"] == "-"
    assert row["paper"] == "diverges"


def test_paper_cells_present_for_every_quoted_cell():
    for (traj, ctrl), figs in paper.SIMULATION.items():
        cell = cmp.paper_cell(traj, ctrl)
        assert cell, (traj, ctrl)
        assert cell.count(";") == len(figs) - 1 + len(paper.EXPERIMENT.get((traj, ctrl), {}))
    assert cmp.paper_cell("circle", "2S-B").startswith("θ ts ≈ 1.55 s; e_x ts 0.95 s; exp. ")
    assert cmp.paper_cell("circle", "P-D") == "θ ts ≈ 7.06 s; e_x ts 4.44 s"
    assert cmp.paper_cell("trifolium", "S-B") == "θ ts ≈ 4.37 s; max abs τ_ω < 2.0 N·m"
    assert cmp.paper_cell("trifolium", "S-D") == "θ ts ≈ 2.30 s; max abs τ_ω ≈ 20.0 N·m"
    assert cmp.paper_cell("hexagon", "2S-B") == "θ ts rel ≈ 2.30 s"   # a release transient
    assert cmp.paper_cell("hexagon", "S-D") == "θ ts rel ≈ 3.30 s; e_x ts ≈ 7.00 s; e_y ts ≈ 7.00 s"
    for traj in ("trifolium", "hexagon"):
        for ctrl in ("P-D", "P-B"):
            assert cmp.paper_cell(traj, ctrl) == "diverges"
    assert cmp.paper_cell("circle", "S-B") == ""          # the paper quotes nothing there


def test_figure_verdicts():
    fig = paper.SIMULATION[("circle", "2S-B")]["tilt_settling_s"]      # ≈ 1.55 s
    assert cmp.figure_verdict({"tilt_settling_s": 1.55 * 1.24}, "tilt_settling_s", fig)[0] == "agrees"
    assert cmp.figure_verdict({"tilt_settling_s": 1.55 * 0.76}, "tilt_settling_s", fig)[0] == "agrees"
    assert cmp.figure_verdict({"tilt_settling_s": 1.55 * 1.26}, "tilt_settling_s", fig)[0] == "differs"
    assert cmp.figure_verdict({"tilt_settling_s": None}, "tilt_settling_s", fig) == \
        ("differs", "not settled")
    assert cmp.figure_verdict({"error": "x"}, "tilt_settling_s", fig)[0] == "not run"
    below = paper.SIMULATION[("trifolium", "S-B")]["peak_tau_w_nm"]     # < 2 N m
    assert cmp.figure_verdict({"peak_tau_w_nm": 1.9}, "peak_tau_w_nm", below)[0] == "agrees"
    assert cmp.figure_verdict({"peak_tau_w_nm": 2.1}, "peak_tau_w_nm", below)[0] == "differs"
    dv = paper.SIMULATION[("hexagon", "P-D")]["diverged"]
    assert cmp.figure_verdict({"diverged": True}, "diverged", dv)[0] == "agrees"
    assert cmp.figure_verdict({"diverged": False}, "diverged", dv)[0] == "differs"
    # the hexagon's tilt figure is set beside the release transient's settling
    # (the paper's figure is keyed as one: like beside like, the whole run's 40 s is not used)
    hexfig = paper.SIMULATION[("hexagon", "2S-B")]["tilt_settling_release_s"]   # ≈ 2.3 s
    assert "tilt_settling_s" not in paper.SIMULATION[("hexagon", "2S-B")]
    s = {"tilt_settling_s": 40.0, "tilt_settling_release_s": 2.2, "n_reference_jumps": 23}
    assert cmp.figure_verdict(s, "tilt_settling_release_s", hexfig) == ("agrees", "2.20 s")
    assert cmp.paper_cell("hexagon", "2S-B").startswith("θ ts rel ")


def _summ(**kw):
    base = {"error": None, "diverged": False}
    base.update(kw)
    return base


def test_claim_verdicts():
    claim = next(c for c in paper.claims_for("circle") if c.ctrl == "2S-B" and c.metrics == ("cfi",))
    good = {c: _summ(cfi=0.1 + 0.01 * i) for i, c in enumerate(reversed(paper.CONTROLLERS))}
    assert cmp.claim_verdict(claim, good)[0] == "agrees"
    bad = dict(good, **{"S-D": _summ(cfi=0.01)})
    v, detail = cmp.claim_verdict(claim, bad)
    assert v == "differs" and "S-D" in detail
    # a diverged run ranks last even with a small figure
    dv = dict(good, **{"S-D": _summ(cfi=0.01, diverged=True)})
    assert cmp.claim_verdict(claim, dv)[0] == "agrees"
    # a missing or failed run makes it not evaluable
    part = {c: s for c, s in good.items() if c != "P-B"}
    assert cmp.claim_verdict(claim, part) == ("not evaluable", "no run of P-B")
    failed = dict(good, **{"P-D": {"error": "TwipError: x"}})
    assert cmp.claim_verdict(claim, failed)[0] == "not evaluable"
    # pairs with a factor ("much smaller": under half)
    much = next(c for c in paper.claims_for("trifolium") if c.kind == "less")
    runs = {"S-B": _summ(rms_x_full_m=0.1, rms_y_full_m=0.1),
            "S-D": _summ(rms_x_full_m=0.3, rms_y_full_m=0.3),
            "2S-B": _summ(rms_x_full_m=0.1, rms_y_full_m=0.1),
            "2S-D": _summ(rms_x_full_m=0.3, rms_y_full_m=0.19)}
    assert cmp.claim_verdict(much, runs)[0] == "differs"          # 0.1 is not < 0.5 * 0.19
    runs["2S-D"]["rms_y_full_m"] = 0.21
    assert cmp.claim_verdict(much, runs)[0] == "agrees"
    # a max claim with a never-settled value (inf) is the largest
    worst = next(c for c in paper.claims_for("circle") if c.kind == "max" and
                 c.metrics == ("tilt_settling_s",))
    r = {c: _summ(tilt_settling_s=1.0 + i) for i, c in enumerate(paper.CONTROLLERS)}
    r["P-D"] = _summ(tilt_settling_s=None)
    assert cmp.claim_verdict(worst, r)[0] == "agrees"


def test_decimate_log_keeps_released_part_and_last_sample():
    t = np.arange(-100, 10001) * 0.005
    log = {c: np.arange(t.size, dtype=float) for c in cmp.FIG_COLUMNS}
    log["t_s"] = t
    log["extra"] = np.zeros(t.size)
    d = cmp.decimate_log(log, max_points=1000)
    assert set(d) == set(cmp.FIG_COLUMNS)
    assert d["t_s"][0] == 0.0 and d["t_s"][-1] == t[-1]
    assert len(d["t_s"]) <= 1001 and np.all(np.diff(d["t_s"]) > 0)
    assert np.array_equal(d["x_m"], np.nonzero(np.isin(t, d["t_s"]))[0].astype(float))


@pytest.mark.slow
def test_trajectory_figure_overlays_runs_in_fixed_colours(tmp_path):
    from matplotlib.colors import to_rgb
    from matplotlib.image import imread
    from twiptest import closed_loop_log as _closed_loop_log

    good = _closed_loop_log()
    bad = _closed_loop_log(diverge_at=4.0)
    sg = summarize(good, traj="circle", ctrl="2S-B", profile="paper")
    sb = summarize(bad, traj="circle", ctrl="P-D", profile="paper")
    assert sb["diverged"] and not sg["diverged"]
    runs = [cmp.RunResult("circle", "P-D", sb, cmp.decimate_log(bad), 0.0),
            cmp.RunResult("circle", "S-D", {"error": "TwipError: x"}, None, 0.0),
            cmp.RunResult("circle", "2S-B", sg, cmp.decimate_log(good), 0.0)]
    out = cmp.plot_trajectory(runs, tmp_path / "c.png", "circle", "paper")
    img = imread(str(out))[..., :3]

    def share(name):
        c = np.array(to_rgb(cmp.CTRL_COLORS[name]))
        return np.mean(np.all(np.abs(img - c) < 0.02, axis=-1))
    assert share("2S-B") > 1e-3 and share("P-D") > 1e-4     # both drawn, in their colours
    assert share("S-D") < 1e-5                               # the error row is not drawn
    # only error rows: no figure
    assert cmp.plot_trajectory(runs[1:2], tmp_path / "none.png", "circle", "paper") is None
    assert not (tmp_path / "none.png").exists()


def test_realistic_profile_and_seed_reach_every_run(tmp_path, capsys):
    code, text, _ = _run_cli(["--traj", "circle", "--ctrl", "2S-B", "--profile", "realistic",
                              "--seed", "3", "--duration", "2", "--link", "none", "--no-plot",
                              "--json", "--out", str(tmp_path)], capsys)
    assert code == 0
    (s,) = json.loads(text)
    assert s["profile"] == "realistic" and s["seed"] == 3 and s["world"]["seed"] == 3
    assert s["error"] is None


def test_results_markdown_is_deterministic_and_has_no_wall_clock(tmp_path):
    cfg = cmp.CompareConfig(trajs=("circle",), ctrls=("2S-B",), duration_s=2.0, link="none",
                            jobs=1)
    a, b = cmp.run_compare(cfg), cmp.run_compare(cfg)
    figs = {"circle": "results/compare_circle.png"}
    ma = cmp.results_markdown(a, "pytwip compare --x", figs, "hand text")
    mb = cmp.results_markdown(b, "pytwip compare --x", figs, "hand text")
    assert ma == mb
    assert "pytwip compare --x" in ma and ma.rstrip().endswith("hand text")
    assert "wall" not in ma and "real time" not in ma
    assert "duration 2 s after release" in ma
    assert cmp.table_markdown(a.runs).strip() in ma
