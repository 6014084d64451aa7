"""Build glue: the firmware is built by its own CMake project (the one source
list), then a cffi API-mode extension is generated from the public headers and
linked against that static library.

Dev loop inside a checkout:  python setup.py build_ext --inplace
"""
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT / "pytwip"))
import _ffi_spec  # noqa: E402  (pure-Python helper that makes the cdef)


class CMakeCffiBuild(build_ext):
    def run(self):
        build_root = Path(self.build_temp).resolve() / "twip"
        fw_build = build_root / "firmware"
        fw_build.mkdir(parents=True, exist_ok=True)
        cmake = shutil.which("cmake") or "cmake"
        gen = ["-G", "Ninja"] if shutil.which("ninja") else []
        subprocess.check_call([cmake, "-S", str(ROOT / "firmware"), "-B", str(fw_build), *gen,
                               "-DCMAKE_BUILD_TYPE=Release",
                               "-DCMAKE_POSITION_INDEPENDENT_CODE=ON"])
        subprocess.check_call([cmake, "--build", str(fw_build), "--parallel"])
        lib = fw_build / "libtwip.a"
        c_file = build_root / "_twip.c"
        ffi = _ffi_spec.make_ffi(ROOT / "firmware", fw_build)
        ffi.emit_c_code(str(c_file))
        for ext in self.extensions:
            if ext.name == "pytwip._twip":
                ext.sources = [str(c_file)]
                ext.include_dirs = _ffi_spec.include_dirs(ROOT / "firmware", fw_build)
                ext.extra_objects = [str(lib)]
                ext.depends = [str(lib)]  # relink when only a firmware .c changed
                ext.libraries = ["m"]
        super().run()


setup(
    ext_modules=[Extension("pytwip._twip", sources=[])],
    cmdclass={"build_ext": CMakeCffiBuild},
)
