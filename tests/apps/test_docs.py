"""The documentation stands alone and agrees with the code.

* every ``docs/model.md §N.M`` citation in the repository resolves to a heading of
  docs/model.md, and the sections the code leans on still say what it expects;
* every tag the code and the docs use (``[3p]``, ``[choice]``, ...) is defined in
  docs/model.md §0.1 (units in brackets, ``[rad]``, are listed in §0.2);
* no product file cites the workspace outside the repository;
* checkable claims of README.md and docs/ (parameter count, ``--sensor`` names,
  ``--plant`` names, the fault table, default durations) match the code;
* (slow) every ``pytwip sil`` command line shown in README.md runs and does not
  diverge.
"""
from __future__ import annotations

import io
import json
import math
import re
import shlex
import subprocess
import tokenize
from pathlib import Path

import pytest

from twiptest import ROOT, pkg_env, run_pytwip

MODEL = ROOT / "docs" / "model.md"
README = ROOT / "README.md"
SELF = Path(__file__).resolve()

#: directories and files of the product that are scanned (text files only)
SCAN_DIRS = ("firmware", "pytwip", "hil_sim", "tests", "tools", "docs", "examples", "fuzz",
             "cmake", ".ci")
SCAN_FILES = ("README.md", "CMakeLists.txt", "CMakePresets.json", "setup.py", "pyproject.toml")
TEXT_SUFFIXES = {".c", ".h", ".py", ".md", ".txt", ".toml", ".cmake", ".json", ".sh", ".xml",
                 ".csv", ".cfg", ".ini", ".yml", ".yaml", ""}
SKIP_PARTS = {".git", "build", "__pycache__", "runs", ".pytest_cache", ".hypothesis"}


def _tracked():
    """The files git tracks (None outside a git checkout, e.g. an unpacked sdist)."""
    try:
        p = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True,
                           timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    if p.returncode != 0:
        return None
    return {ROOT / f for f in p.stdout.decode("utf-8", "replace").split("\0") if f}


def product_files():
    """The repository's text files (tracked ones in a git checkout: generated files such
    as pytwip/mavlink_dialect.py are not the project's words), this file excepted (it
    spells out what it looks for)."""
    tracked = _tracked()
    out = [ROOT / f for f in SCAN_FILES if (ROOT / f).is_file()]
    for d in SCAN_DIRS:
        base = ROOT / d
        if not base.is_dir():
            continue
        for p in sorted(base.rglob("*")):
            rel = p.relative_to(ROOT)
            if any(part in SKIP_PARTS or part.endswith(".egg-info") for part in rel.parts):
                continue
            if p.is_file() and p.suffix in TEXT_SUFFIXES and p != SELF and (
                    tracked is None or p in tracked):
                try:
                    p.read_text(encoding="utf-8")
                except UnicodeDecodeError:
                    continue
                out.append(p)
    return out


def rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


# ------------------------------------------------------------------ model.md

def model_text() -> str:
    return MODEL.read_text(encoding="utf-8")


HEADING = re.compile(r"^#{2,4}\s+(\d+(?:\.\d+)*)\.?\s", re.M)


def model_sections() -> dict:
    """section number -> its text (up to the next heading of any level)."""
    text = model_text()
    marks = [(m.group(1), m.start()) for m in HEADING.finditer(text)]
    out = {}
    for i, (num, start) in enumerate(marks):
        end = marks[i + 1][1] if i + 1 < len(marks) else len(text)
        out[num] = text[start:end]
    return out


def section_with_subsections(num: str) -> str:
    secs = model_sections()
    return "".join(t for n, t in secs.items() if n == num or n.startswith(num + "."))


def test_model_md_exists_and_has_numbered_sections():
    secs = model_sections()
    for num in ("0.1", "0.2", "1.1", "1.2", "1.3", "1.4", "1.5", "2", "2.1", "2.2", "2.3",
                "2.4", "2.5", "2.6", "3", "4", "5", "5.1", "5.2", "5.6", "5.10", "6", "7"):
        assert num in secs, f"docs/model.md has no section {num}"


# ------------------------------------------------------------------ citations

#: any mention of model.md; group "pre" is what stands right before it
MENTION = re.compile(r"(?P<pre>[\w./-]*)model\.md")
#: a citation of docs/model.md with one or more section numbers after it: "§2.5" (or, in
#: the ASCII C sources, "section 2.5"), lists as "§1.3, §2"
_SEC = r"(?:§|section\s)\s*\d+(?:\.\d+)*"
CITATION = re.compile(
    r"docs/model\.md[`'s)]*\s*(?:,\s*)?(?P<secs>" + _SEC + r"(?:\s*(?:,|and|\+)\s*" + _SEC + r")*)")
#: a section number given without "§" or "section" ("model.md 1.3")
BARE_NUMBER = re.compile(r"docs/model\.md[`'s)]*\s+(?:sections\s+)?\d")


def citations():
    """(file, line, section) of every docs/model.md § citation outside docs/model.md."""
    out = []
    for p in product_files():
        if p == MODEL:
            continue
        text = p.read_text(encoding="utf-8")
        for m in CITATION.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            for num in re.findall(r"(?:§|section\s)\s*(\d+(?:\.\d+)*)", m.group("secs")):
                out.append((rel(p), line, num))
    return out


def test_every_model_md_mention_is_docs_model_md():
    bad = []
    for p in product_files():
        if p == MODEL:
            continue
        text = p.read_text(encoding="utf-8")
        for m in MENTION.finditer(text):
            if m.group("pre") != "docs/":
                line = text.count("\n", 0, m.start()) + 1
                bad.append(f"{rel(p)}:{line}: {m.group(0)!r}")
    assert not bad, "cite docs/model.md (with its section):\n" + "\n".join(bad)


def test_no_section_number_without_section_sign():
    bad = []
    for p in product_files():
        text = p.read_text(encoding="utf-8")
        for m in BARE_NUMBER.finditer(text):
            bad.append(f"{rel(p)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}")
    assert not bad, "write 'docs/model.md §N.M' (or 'section N.M'):\n" + "\n".join(bad)


def test_every_citation_resolves_to_a_heading():
    secs = model_sections()
    cites = citations()
    assert len(cites) > 50          # the code cites the model in many places
    missing = [f"{f}:{line}: §{num}" for f, line, num in cites if num not in secs]
    assert not missing, "citations of sections docs/model.md does not have:\n" + "\n".join(missing)


#: what the citing code expects to find in a section (a renumbering or a
#: rewrite that drops it breaks the citations silently otherwise)
SECTION_CONTRACT = {
    "0.1": ("[3p]", "[choice]", "[paper]", "[derived]"),
    "1.2": ("Table 1", "MDL_M", "3.17", "0.17 m"),
    "1.3": ("f1 =", "f2 =", "f3 =", "g1 =", "g2 =", "g3 =", "P = 0.0230", "Q = 2.0996",
            "α = 0.004307", "22.3", "−τ_v", "[[Q, m l cosθ], [m l cosθ, P]]", "RK4", "T + V"),
    "1.4": ("φ_rel = φ − θ", "h_imu"),
    "1.5": ("`paper`", "`realistic`", "oise-free"),
    "2": ("P-D, P-B, S-D, S-B, 2S-D", "2S-B"),
    "2.1": ("e_x =", "e_y =", "e_δ ="),
    "2.2": ("v_d = v_r cos e_δ + λ2 e_x", "λ1"),
    "2.3": ("tanh", "CTRL_B_WEY"),
    "2.4": ("Ziegler", "CTRL_P_KP"),
    "2.5": ("c4 > 0", "+0.53", "−3.5", "−1.77", "K1 sat(s1/Φ1)", "twip_control_sliding_charpoly",
            "3p"),
    "2.6": ("super-twisting", "k3 = 2 ε k1", "STW_", "STV_"),
    "3": ("(1.3, −0.3)", "2π/3", "0.6π", "θ0 = 0.2 rad", "62.8 s", "48 s"),
    "4": ("0.01 rad", "0.01 m", "2 %", "CFI", "RMS", "π/2"),
    "5": ("BoardConfig", "twip_sim_vehicle_t", "World.sense", "World.act"),
    "5.1": ("UWB_CAL_X", "EST_YAW0", "CAL_TIME_S", "IMU_BOOT_REQ", "θ0 = 0.2 rad", "t = 0"),
    "5.2": ("f_x =", "f_y =", "f_z =", "DLPF_TABLE", "α = T/(τ + T)", "N_d √(π/2 · BW)",
            "AR(1)", "TEMP_OUT"),
    "5.5": ("RK4 at 1 kHz", "one RK4 step per 200 Hz tick", "*exact*", "*step*"),
    "5.6": ("M(θ)⁻¹ (J, J l cosθ)", "[[Q, m l cosθ], [m l cosθ, P]]"),
    "5.8": ("xoshiro256**", "--link none"),
    "5.10": ("world-table:begin",),
    "7": ("1.55", "7.06", "4.37", "3.3 s", "0.1036", "0.0841", "±1.5°"),
    "6": ("atan2", "2 (a_i − a_0)ᵀ p", "Gauss–Newton", "K = τ/(τ + Δt)", "NIS"),
}


@pytest.mark.parametrize("num", sorted(SECTION_CONTRACT))
def test_cited_sections_say_what_the_code_expects(num):
    text = section_with_subsections(num)
    missing = [s for s in SECTION_CONTRACT[num] if s not in text]
    assert not missing, f"docs/model.md §{num} lacks {missing}"


def test_model_md_check_values_match_the_plant():
    # the numbers §1.3 prints are the plant's (rounded as printed)
    from hil_sim.plant import Plant, PlantParams

    p = PlantParams()
    text = section_with_subsections("1.3")
    assert f"P = {p.P:.4f}" in text
    assert f"Q = {p.Q:.4f}" in text
    assert f"α = {p.alpha:.6f}" in text
    assert f"β = {p.beta(0.0):.6f}" in text
    terms = Plant(p).explicit_terms([0.0] * 9)
    assert f"g1 = {terms['g1']:.1f}" in text
    assert f"g2 = {terms['g2']:.2f}" in text
    assert f"g3 = {terms['g3']:.1f}".replace("-", "−") in text
    assert f"+{Plant(p).linearize().tilt_pole:.1f} rad/s" in text


def test_model_md_sliding_poles_match_the_firmware():
    np = pytest.importorskip("numpy")
    from pytwip._twip import ffi, lib

    def slowest(c2, c3, c4):
        a = ffi.new("float[3]")
        pp = ffi.addressof(lib.twip_plant_params_default)
        assert lib.twip_control_sliding_charpoly(pp, c2, c3, c4, a, a + 1, a + 2) == lib.TWIP_OK
        return float(np.max(np.roots([1.0, a[0], a[1], a[2]]).real))

    text = section_with_subsections("2.5")
    assert f"+{slowest(0.4, 4.0, 0.2):.2f} rad/s" in text
    assert f"−{-slowest(2.0, 8.0, -5.0):.1f} ± " in text
    assert f"−{-slowest(1.0, 5.0, -2.0):.2f} rad/s" in text
    cfg = lib.twip_control_cfg_default             # the module's standalone defaults
    assert (f"defaults ({cfg.c2:g}, {cfg.c3:g}, {cfg.c4:g}) give "
            f"−{-slowest(cfg.c2, cfg.c3, cfg.c4):.2f}".replace("-", "−")
            in text.replace("\n", " "))
    from pytwip.firmware import Firmware               # the firmware's defaults
    fw = {e["name"]: e["default"] for e in Firmware().param_table()}
    c2, c3, c4 = (round(fw[k], 4) for k in ("CTRL_C2", "CTRL_C3", "CTRL_C4"))
    assert (f"firmware's defaults ({c2:g}, {c3:g}, {c4:g}) give −{-slowest(c2, c3, c4):.2f}"
            .replace("-", "−") in text.replace("\n", " "))


# ------------------------------------------------------------------ tags

#: a bracketed word in prose: not an index (x[0]), not a link ([a](b)), not code
TAG = re.compile(r"(?<![\w\]\[`'\".])\[([A-Za-z0-9][^\[\]\s]{0,11})\](?![(\[:=\w])")
#: the candidates that must be defined: lowercase words with a letter (3p, choice)
TAG_WORD = re.compile(r"^[a-z0-9]*[a-z][a-z0-9]*$")


def _prose_c(text):
    for m in re.finditer(r"/\*.*?\*/|//[^\n]*", text, re.S):
        yield m.group(0)


def _prose_py(text):
    """Comments and docstrings (a string that is a statement of its own)."""
    prev = None
    depth = 0
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError):
        return
    for t in toks:
        if t.type == tokenize.COMMENT:
            yield t.string
        elif t.type == tokenize.STRING and depth == 0 and (prev is None or prev.type in (
                tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT,
                tokenize.ENCODING)):
            yield t.string
        elif t.type == tokenize.OP and t.string in "([{":
            depth += 1
        elif t.type == tokenize.OP and t.string in ")]}":
            depth = max(0, depth - 1)
        if t.type != tokenize.COMMENT:
            prev = t


def _prose_md(text):
    yield re.sub(r"```.*?```", "", text, flags=re.S)


def _strip_code(chunk: str) -> str:
    chunk = re.sub(r"``.*?``|`[^`\n]*`", "", chunk, flags=re.S)   # inline code
    # lines that are TOML/INI table headers ("[study]") inside a docstring
    return "\n".join(ln for ln in chunk.splitlines() if not ln.strip().startswith("["))


def tags_in(text: str, suffix: str):
    prose = {".c": _prose_c, ".h": _prose_c, ".py": _prose_py, ".md": _prose_md}.get(suffix)
    if prose is None:
        return []
    out = []
    for chunk in prose(text):
        for m in TAG.finditer(_strip_code(chunk)):
            if TAG_WORD.match(m.group(1)):
                out.append(m.group(1))
    return out


def defined_tags():
    return set(re.findall(r"^\|\s*\[([^\]]+)\]\s*\|", model_sections()["0.1"], re.M))


def defined_units():
    return set(re.findall(r"\[([^\]\s]+)\]", model_sections()["0.2"]))


def test_tag_scanner_finds_tags_and_skips_code():
    c = "/* the start pose [3p]; x[0] is not a tag,\n   [study] at a line start neither */\nint a[3];"
    assert tags_in(c, ".c") == ["3p"]
    py = ('"""Doc [choice].\n\n    [study]\n    runs = 3\n"""\nx = y["key"]  # a [guess]\n'
          'raise E(f"a",\n        f"[fixed] [vary]")\n')
    assert tags_in(py, ".py") == ["choice", "guess"]
    md = "A claim **[paper]**, a [link](x.md), `code [s]` and\n```\n[fixed]\n```\n"
    assert tags_in(md, ".md") == ["paper"]


def test_every_tag_used_is_defined_in_model_md():
    tags, units = defined_tags(), defined_units()
    assert {"paper", "3p", "derived", "choice"} <= tags
    used = {}
    for p in product_files():
        for t in tags_in(p.read_text(encoding="utf-8"), p.suffix):
            used.setdefault(t, set()).add(rel(p))
    assert "3p" in used and "choice" in used        # the scan sees the code's tags
    undefined = {t: sorted(f) for t, f in used.items() if t not in tags and t not in units}
    assert not undefined, ("tags used but not defined in docs/model.md §0.1 (or, for a unit, "
                           f"listed in §0.2): {undefined}")


# ------------------------------------------------------------------ standalone

def test_no_product_file_cites_the_workspace_outside_the_repository():
    needles = (".." + "/shared", "shared" + "/reference")
    bad = []
    for p in product_files():
        text = p.read_text(encoding="utf-8")
        for n in needles:
            if n in text:
                bad.append(f"{rel(p)}: {n}")
    assert not bad, "the project must stand alone:\n" + "\n".join(bad)


# ------------------------------------------------------------------ README / docs claims

def readme() -> str:
    return README.read_text(encoding="utf-8")


def docs_text() -> dict:
    out = {"README.md": readme()}
    for p in sorted((ROOT / "docs").glob("*.md")):
        out[rel(p)] = p.read_text(encoding="utf-8")
    return out


def test_parameter_counts_in_the_docs_are_the_firmwares():
    from pytwip.firmware import Firmware

    n = len(Firmware().param_table())
    twip_h = (ROOT / "firmware" / "include" / "twip" / "twip.h").read_text(encoding="utf-8")
    assert int(re.search(r"#define TWIP_PARAM_COUNT (\d+)", twip_h).group(1)) == n
    bad = []
    claim = re.compile(r"(\d[\d,]*) (?:firmware )?(?:parameters|parameter entries|entries|"
                       r"one-line descriptions|names)\b")
    about_params = re.compile(r"param|k_params", re.I)
    for name, text in docs_text().items():
        for para in re.split(r"\n\s*\n", text):
            if "param" not in para.lower() or "when the table had" in para:
                continue
            for m in claim.finditer(para):
                k = int(m.group(1).replace(",", ""))
                near = para[max(0, m.start() - 120):m.end() + 40]
                if k != n and about_params.search(near):
                    bad.append(f"{name}: {m.group(0)!r} (the table has {n})")
    assert not bad, "\n".join(bad)


def test_readme_sensor_and_plant_names_match_the_world():
    from hil_sim import world
    from hil_sim.plant import PlantParams

    text = " ".join(readme().split())              # line breaks do not matter
    m = re.search(r"Table 1\s+names: `([^`]+)`\)", text)
    assert m, "README lists the --plant names"
    assert [s.strip() for s in m.group(1).split(",")] == list(PlantParams.field_names())
    groups = {}
    for name in world.sensor_names():
        g, field = name.split(".", 1)
        groups.setdefault(g, []).append(field)
    for group in groups:
        m = re.search(rf"`{group}\.\*` \(`([^`]+)`", text)
        assert m, f"README lists the {group}.* names"
        listed = [s.strip() for s in m.group(1).split(",")]
        fields = [n.split(".", 1)[1] for n in world.PARAMS if n.startswith(group + ".")]
        assert listed == fields, f"{group}.*: README {listed} vs hil_sim.world.PARAMS {fields}"
    # what the README says the paper profile accepts is the registry's PAPER_OK
    m = re.search(r"the paper profile accepts ([^,]+(?:, `[^`]+`)*) and `([a-z]+)\.\*`", text)
    assert m, "README says which world parameters the paper profile accepts"
    said = re.findall(r"`([a-z_.*]+)`", m.group(0))
    ok = set(world.PAPER_OK)
    for item in said:
        covered = {n for n in ok if n == item or (item.endswith(".*")
                                                  and n.startswith(item[:-1]))}
        assert covered, f"README: the paper profile accepts {item}, the registry does not"
        ok -= covered
    assert not ok, f"README omits paper-profile parameters {sorted(ok)}"


def test_readme_fault_table_matches_faults_py():
    from hil_sim import faults

    text = readme()
    kinds = re.findall(r"^\| `([a-z-]+)[@`]", text, re.M)
    assert kinds, "README has the fault table"
    assert sorted(kinds) == sorted(faults.FAULT_KINDS)


def test_readme_default_durations_match_the_runner():
    from hil_sim import runner

    text = readme()
    m = re.search(r"Default durations: circle (\d+(?:\.\d+)?) s, trifolium one period "
                  r"\((\d+(?:\.\d+)?) s\), hexagon two laps \((\d+(?:\.\d+)?) s\)", text)
    assert m, "README states the default durations"
    got = {k: runner.default_duration_s(k) for k in ("circle", "trifolium", "hexagon")}
    assert float(m.group(1)) == pytest.approx(got["circle"])
    assert float(m.group(2)) == pytest.approx(got["trifolium"], abs=0.05)
    assert float(m.group(3)) == pytest.approx(got["hexagon"])


# ------------------------------------------------------------------ README command lines (slow)

def readme_sil_commands():
    """Every `pytwip sil ...` command line of README.md that can run here: in code
    blocks and inline code, without placeholders (FILE, DIR, SPEC, {a,b}, [...])
    and without an external ground station (--gcs)."""
    text = readme()
    cands = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
        for ln in block.splitlines():
            cands.append(ln)
    cands += re.findall(r"`(pytwip sil [^`]+)`", text)
    out = []
    for ln in cands:
        ln = ln.split("#")[0].strip()
        for part in re.split(r"&&|;", ln):
            part = part.strip()
            if not part.startswith("pytwip sil "):
                continue
            if re.search(r"[\[\]{}]|\.\.\.|\bFILE\b|\bDIR\b|\bSPEC\b|\bNAME\b|\bS\b|\bN\b|"
                         r"--gcs\b", part):
                continue
            if part not in out:
                out.append(part)
    return out


def test_readme_sil_commands_are_found():
    cmds = readme_sil_commands()
    assert any("--traj hexagon" in c for c in cmds)          # the quick start
    assert any("--plant" in c for c in cmds)                  # the world examples
    assert any("--sensor" in c for c in cmds)


@pytest.mark.slow
@pytest.mark.parametrize("cmd", readme_sil_commands())
def test_readme_sil_command_runs_and_does_not_diverge(cmd, tmp_path):
    argv = shlex.split(cmd)[2:]                        # after "pytwip sil"
    # paths in the README are relative to the repository root
    argv = [str(ROOT / a) if (ROOT / a).is_file() else a for a in argv]
    if "--duration" not in argv:
        argv += ["--duration", "3"]
    if "--no-plot" not in argv:
        argv += ["--no-plot"]
    argv += ["--out", str(tmp_path / "run")]
    # the pytwip this test process imports (an in-place build or the installed one)
    p = run_pytwip("sil", *argv, cwd=tmp_path, env=pkg_env(MPLBACKEND="Agg"), timeout=600)
    assert p.returncode == 0, f"{cmd}: exit {p.returncode}\n{p.stderr[-2000:]}"
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["diverged"] is False, (
        f"{cmd}: diverged at {summary['diverged_at_s']} s ({summary['diverged_reason']})")
    assert summary["t_end_s"] >= 2.9
    assert math.isfinite(summary["max_abs_tilt_rad"])


def test_readme_world_and_firmware_figures_match_the_code():
    from hil_sim import rig, runner, world
    from pytwip.firmware import Firmware

    text = " ".join(readme().split())              # line breaks do not matter
    params = {e["name"]: e for e in Firmware().param_table()}
    V = {n: p.default for n, p in world.PARAMS.items()}
    claims = {
        f"each anchor ranges at {V['uwb.rate_hz']:g} Hz": True,
        f"noise σ {V['uwb.sigma_m']:g} m": True,
        f"bias U(−{V['uwb.bias_max_m']:g}, {V['uwb.bias_max_m']:g}) m": True,
        f"{V['uwb.sig_bias_m']:g}·log10(d / {V['uwb.sig_ref_m']:g} m)": True,
        f"enter with p {V['uwb.nlos_p']:g} per range, mean {V['uwb.nlos_len']:g} ranges, "
        f"extra path Exp(mean {V['uwb.nlos_mean_m']:g} m)": True,
        f"gross outliers ({V['uwb.outlier_p'] * 100:g} %, U(±{V['uwb.outlier_m']:g} m)); "
        f"dropouts ({V['uwb.dropout_p'] * 100:g} %)": True,
        f"`ODO_CPR` ({params['ODO_CPR']['default']:g})": True,
        f"`CTRL_TAU_MAX` ({params['CTRL_TAU_MAX']['default']:g} N·m": True,
        f"motor lag of {V['act.lag_s'] * 1000:g} ms": True,
        f"`enc.glitch_counts` ({V['enc.glitch_counts']:g})": True,
        f"`CAL_TIME_S` + {rig.CAL_MARGIN_S:g} s": True,
        f"within {runner.RELEASE_TIMEOUT_S:g} s of simulated time after the stand's hold": True,
        f"({params['SYS_RATE_HZ']['default']:g} Hz default, {params['SYS_RATE_HZ']['min']:g}–"
        f"{params['SYS_RATE_HZ']['max']:g} Hz)": True,
    }
    assert V["enc.cpr"] == 0 and V["act.tau_max_nm"] == 0     # the firmware's figures
    assert V["act.delay_ticks"] == 1 and "one control tick of computation delay" in text
    rate, lag = world.PLANT_INTEGRATOR["realistic"]
    assert (rate, lag) == (200.0, "exact") and (
        "one RK4 step per 200 Hz tick with the lag solved exactly" in text)
    assert world.PLANT_INTEGRATOR["paper"][0] == 1000.0 and "RK4 at 1 kHz" in text
    missing = [c for c in claims if c not in text]
    assert not missing, f"README states other figures than the code: {missing}"


def test_link_md_parameter_stream_time():
    from pytwip.firmware import Firmware

    table = Firmware().param_table()
    hz = next(e["default"] for e in table if e["name"] == "LINK_PARAM_HZ")
    text = (ROOT / "docs" / "link.md").read_text(encoding="utf-8")
    m = re.search(r"default (\d+) Hz; the table's (\d+) entries take (\d+(?:\.\d+)?) s", text)
    assert m, "docs/link.md states how long the parameter stream takes"
    assert float(m.group(1)) == hz
    assert int(m.group(2)) == len(table)
    assert float(m.group(3)) == pytest.approx(len(table) / hz, abs=0.05)


#: .md files the tools write (named in the docs as outputs, not as references)
OUTPUT_MD = {"table.md", "report.md"}


def test_every_markdown_file_the_prose_names_is_in_the_repository():
    """The project stands alone: a comment, docstring or document that names a .md
    file names one of the repository's (or an output the tools write)."""
    # a file name (not a pattern such as ``<stem>_discussion.md``)
    name = re.compile(r"(?<![\w.<>-])((?:[\w.-]+/)*[A-Za-z0-9][\w-]*\.md)\b")
    bad = []
    for p in product_files():
        prose = {".c": _prose_c, ".h": _prose_c, ".py": _prose_py}.get(p.suffix)
        text = p.read_text(encoding="utf-8")
        chunks = prose(text) if prose else ([text] if p.suffix == ".md" else [])
        for chunk in chunks:
            for m in name.finditer(chunk):
                ref = m.group(1)
                if Path(ref).name in OUTPUT_MD:
                    continue
                if not any((base / ref).is_file() for base in (ROOT, ROOT / "docs", p.parent)):
                    bad.append(f"{rel(p)}: {ref}")
    assert not bad, "names of files that are not in the repository:\n" + "\n".join(sorted(set(bad)))


def test_model_md_parameter_defaults_are_the_firmwares():
    """Every "`NAME` = value" of docs/model.md (§0.3) is the firmware's default."""
    from pytwip.firmware import Firmware

    table = {e["name"]: e["default"] for e in Firmware().param_table()}
    pin = re.compile(r"`([A-Z][A-Z0-9_]{2,})` = (−?\d+(?:\.\d+)?)")
    seen, bad = 0, []
    for m in pin.finditer(model_text()):
        name, txt = m.group(1), m.group(2).replace("−", "-")
        if name not in table:
            bad.append(f"{name}: not a firmware parameter")
            continue
        seen += 1
        decimals = len(txt.split(".")[1]) if "." in txt else 0
        tol = 0.5 * 10 ** -decimals + 1e-6 * abs(table[name])   # as printed
        if abs(float(txt) - table[name]) > tol:
            bad.append(f"{name} = {txt} in docs/model.md, the firmware's default is "
                       f"{table[name]:.6g}")
    assert seen >= 60
    assert not bad, "\n".join(bad)
