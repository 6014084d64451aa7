"""Every symbol the firmware exports is prefixed twip_ (glibc's step() and
friends would otherwise interpose), and the firmware core uses no heap/stdio."""
import re
import shutil
import subprocess

import pytest

import pytwip._twip as ext

# What the firmware objects may call: float libm, and memory/string helpers.
from twiptest import ALLOWED_UNDEFINED, ROOT

FIRMWARE_SRC = ROOT / "firmware" / "src"


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs binutils' nm")
def test_exported_symbols_are_prefixed():
    out = subprocess.run(["nm", "-D", "--defined-only", ext.__file__], capture_output=True,
                         text=True, check=True).stdout
    names = [line.split()[-1] for line in out.splitlines() if line.strip()]
    ours = [n for n in names if not n.startswith(("PyInit_", "_init", "_fini", "__bss", "_edata", "_end", "__"))]
    bad = [n for n in ours if not n.startswith("twip_")]
    assert not bad, f"unprefixed exported symbols: {bad}"
    assert "twip_step" in ours and "twip_init" in ours


FIRMWARE_DIR = FIRMWARE_SRC.parent


@pytest.fixture(scope="module")
def firmware_lib(tmp_path_factory):
    if shutil.which("cmake") is None or shutil.which("nm") is None or not FIRMWARE_DIR.is_dir():
        pytest.skip("needs cmake, nm and the source tree")
    b = tmp_path_factory.mktemp("fw")
    subprocess.run(["cmake", "-S", str(FIRMWARE_DIR), "-B", str(b), "-DCMAKE_BUILD_TYPE=Release"],
                   check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(b)], check=True, capture_output=True)
    return b / "libtwip.a"


@pytest.mark.slow
def test_firmware_library_calls_only_float_libm_and_mem(firmware_lib):
    out = subprocess.run(["nm", "--undefined-only", str(firmware_lib)], capture_output=True,
                         text=True, check=True).stdout
    undefined = {line.split()[-1] for line in out.splitlines() if line.strip().startswith("U ")}
    defined_out = subprocess.run(["nm", "--defined-only", "--extern-only", str(firmware_lib)],
                                 capture_output=True, text=True, check=True).stdout
    defined = {line.split()[-1] for line in defined_out.splitlines() if len(line.split()) == 3}
    external = undefined - defined
    assert external <= ALLOWED_UNDEFINED, f"unexpected calls: {sorted(external - ALLOWED_UNDEFINED)}"
    assert all(n.startswith("twip_") for n in defined), sorted(n for n in defined if not n.startswith("twip_"))


def test_firmware_sources_use_no_double_math_or_heap():
    if not FIRMWARE_SRC.is_dir():
        pytest.skip("source tree not available")
    for src in FIRMWARE_SRC.glob("*.c"):
        text = re.sub(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\])*\"", "", src.read_text(), flags=re.S)
        assert not re.search(r"\b(malloc|calloc|realloc|free|printf|fprintf|puts)\s*\(", text), src
        assert not re.search(r"\b(sin|cos|tan|atan2|sqrt|fabs|exp|log|pow|floor|ceil|fmod)\s*\(", text), src
        assert not re.search(r"\bdouble\b", text), src
