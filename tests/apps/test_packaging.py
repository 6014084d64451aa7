"""The package as a user meets it: ``pytwip.Firmware`` (README), a cheap
``import pytwip``, Python 3.10 (tomli for the study loader) and the sdist's
contents (everything the build needs, no build product)."""
import os
import subprocess
import sys
import tarfile

import pytest

import pytwip

# PKG_ROOT: where the pytwip under test lives (this tree, or site-packages after pip install .)
from twiptest import PKG_ROOT, ROOT, pkg_env

TINY_STUDY = ROOT / "examples" / "studies" / "tiny.toml"


def _python(code: str, **kw):
    """Runs ``code`` in a fresh interpreter that imports the pytwip under test."""
    # cwd: `python -c` puts the current folder first on sys.path, so a run from the
    # checkout would import its uncompiled pytwip instead of the installed one
    kw.setdefault("cwd", PKG_ROOT)
    return subprocess.run([sys.executable, "-c", code], env=pkg_env(), capture_output=True, text=True,
                          timeout=120, **kw)


# -- pytwip.Firmware -----------------------------------------------------------

def test_firmware_is_exported_from_the_package():
    from pytwip import firmware

    assert pytwip.Firmware is firmware.Firmware
    assert pytwip.TwipError is firmware.TwipError
    assert {"Firmware", "TwipError"} <= set(dir(pytwip))
    fw = pytwip.Firmware()
    assert fw.mode == "IDLE"


def test_from_pytwip_import_firmware():
    r = _python("from pytwip import Firmware; print(Firmware.__module__, Firmware.__name__)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["pytwip.firmware", "Firmware"]


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Firmwar'"):
        pytwip.Firmwar  # noqa: B018
    assert not hasattr(pytwip, "nothing_here")


def test_import_pytwip_does_not_load_the_extension():
    r = _python("import sys, pytwip; print(sorted(m for m in ('pytwip._twip', 'pytwip.firmware') "
                "if m in sys.modules))")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# -- Python 3.10: the study loader without tomllib ------------------------------

def test_study_loader_works_with_the_running_python():
    from pytwip import sweep

    st = sweep.load_study(TINY_STUDY)
    assert st.runs > 0 and st.controllers
    expected = "tomllib" if sys.version_info >= (3, 11) else "tomli"
    assert sweep.tomllib.__name__ == expected


@pytest.mark.slow
def test_study_loader_falls_back_to_tomli_without_tomllib():
    """What Python 3.10 sees: no tomllib in the standard library."""
    pytest.importorskip("tomli")
    code = (
        "import sys\n"
        "sys.modules['tomllib'] = None  # import tomllib raises ImportError, as on 3.10\n"
        "sys.version_info = (3, 10, 13, 'final', 0)\n"
        "from pytwip import sweep\n"
        f"st = sweep.load_study({str(TINY_STUDY)!r})\n"
        "print(sweep.tomllib.__name__, st.runs)\n")
    r = _python(code)
    assert r.returncode == 0, r.stderr
    name, runs = r.stdout.split()
    assert name == "tomli" and int(runs) > 0


def test_pyproject_requires_tomli_before_3_11():
    from packaging.markers import Marker  # noqa: F401  (pytest depends on packaging)
    from packaging.requirements import Requirement

    from pytwip.sweep import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    reqs = [Requirement(r) for r in meta["project"]["dependencies"]]
    tomli = [r for r in reqs if r.name == "tomli"]
    assert len(tomli) == 1 and tomli[0].marker is not None
    assert tomli[0].marker.evaluate({"python_version": "3.10"})
    assert not tomli[0].marker.evaluate({"python_version": "3.11"})
    assert meta["project"]["requires-python"] == ">=3.10"


# -- setup.py --------------------------------------------------------------------

def test_manifest_sources_stay_relative_after_the_build_sets_absolute_ones():
    """``pip install -e .`` runs build_ext, then writes the manifest in the same
    process: setuptools refuses an absolute path there, and build_ext.run() gives
    the extensions absolute (partly generated) sources."""
    if not (ROOT / "setup.py").is_file():
        pytest.skip("not a source tree")
    pytest.importorskip("setuptools")
    code = (
        "from pathlib import Path\n"
        "from setuptools._distutils.core import run_setup\n"
        "dist = run_setup('setup.py', stop_after='init')\n"
        "cmd = dist.get_command_obj('build_ext')\n"
        "cmd.ensure_finalized()\n"
        "for ext in cmd.extensions:  # as CMakeCffiBuild.run() leaves them\n"
        "    ext.sources = [str(Path('/tmp/build/twip/_gen.c')), str(Path.cwd() / 'hil_sim/csrc/simcore.c')]\n"
        "print('\\n'.join(cmd.get_source_files()))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    files = r.stdout.split()
    assert "hil_sim/csrc/simcore.c" in files and "hil_sim/csrc/twip_sim.h" in files
    for f in files:
        assert not os.path.isabs(f) and (ROOT / f).is_file(), f


# -- the sdist -------------------------------------------------------------------

#: what the build of the wheel from the sdist reads (setup.py, firmware/CMakeLists.txt,
#: pytwip/_ffi_spec.py, the world's C in hil_sim/csrc/) and what the README's commands use
SDIST_NEEDS = ["setup.py", "pyproject.toml", "README.md", "LICENSE", "MANIFEST.in",
               "firmware/CMakeLists.txt", "firmware/mavlink/twip.xml",
               "hil_sim/csrc/simcore.c", "hil_sim/csrc/simcore.h",
               "hil_sim/csrc/twip_world.c", "hil_sim/csrc/twip_sim.h",
               "CMakeLists.txt", "CMakePresets.json", "cmake/arm-none-eabi.cmake",
               "examples/paths/figure8.csv", "examples/studies/tiny.toml"]


@pytest.fixture(scope="module")
def sdist(tmp_path_factory):
    if not (ROOT / "setup.py").is_file() or not (ROOT / "firmware").is_dir():
        pytest.skip("not a source tree")
    pytest.importorskip("setuptools")
    out = tmp_path_factory.mktemp("sdist")
    # setuptools' own sdist (what python -m build runs in its isolated environment)
    r = subprocess.run([sys.executable, "setup.py", "-q", "sdist", "-d", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    (tgz,) = out.glob("pytwip-*.tar.gz")
    with tarfile.open(tgz) as tf:
        names = tf.getnames()
    top = names[0].split("/")[0]
    return {n[len(top) + 1:] for n in names if n.startswith(top + "/")}


@pytest.mark.slow
def test_sdist_holds_what_the_build_needs(sdist):
    missing = [p for p in SDIST_NEEDS if p not in sdist]
    assert not missing, missing
    for d in ("firmware/src", "firmware/include/twip", "firmware/target"):
        tree = {p.relative_to(ROOT).as_posix() for p in (ROOT / d).iterdir() if p.is_file()}
        assert tree <= sdist, sorted(tree - sdist)


@pytest.mark.slow
def test_sdist_holds_no_build_product(sdist):
    bad = sorted(p for p in sdist
                 if p.endswith((".so", ".o", ".a", ".pyc"))
                 or p.split("/")[0] in ("build", "dist", "runs", "fuzz")
                 or "/runs/" in p or p.startswith("firmware/build")
                 or p == "pytwip/mavlink_dialect.py" or "__pycache__" in p)
    assert not bad, bad[:20]
