"""Build glue: the firmware is built by its own CMake project (the one source
list), then a cffi API-mode extension is generated from the public headers and
linked against that static library.

Dev loop inside a checkout:  pip install -e '.[test]'  (or python setup.py build_ext --inplace);
the sdist's contents: MANIFEST.in.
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


def _drop_stale_cache(fw_build: Path, cmake: str, ninja):
    """pip builds in a fresh isolated environment each time, so a CMake cache
    left in the tree by an earlier build may name tools that no longer exist
    (or another generator): start that build directory afresh."""
    cache = fw_build / "CMakeCache.txt"
    if not cache.exists():
        return
    text = cache.read_text(errors="replace")
    wanted = {"CMAKE_COMMAND": str(Path(cmake).resolve()),
              "CMAKE_MAKE_PROGRAM": str(Path(ninja).resolve()) if ninja else None}
    for line in text.splitlines():
        key, _, value = line.partition("=")
        name = key.split(":")[0]
        if name in wanted and wanted[name] is not None and str(Path(value).resolve()) != wanted[name]:
            shutil.rmtree(fw_build)
            fw_build.mkdir(parents=True)
            return
        if name == "CMAKE_GENERATOR" and (value == "Ninja") != bool(ninja):
            shutil.rmtree(fw_build)
            fw_build.mkdir(parents=True)
            return


class CMakeCffiBuild(build_ext):
    def get_source_files(self):
        """The extensions' sources for the manifest (egg_info, sdist): the files in
        the tree, relative to it. run() points ext.sources at absolute paths,
        partly generated in build_temp; setuptools refuses absolute paths in its
        manifest (``pip install -e .`` writes one after building)."""
        return sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "hil_sim" / "csrc").glob("*.[ch]"))

    def run(self):
        build_root = Path(self.build_temp).resolve() / "twip"
        fw_build = build_root / "firmware"
        fw_build.mkdir(parents=True, exist_ok=True)
        cmake = shutil.which("cmake") or "cmake"
        ninja = shutil.which("ninja")
        gen = ["-G", "Ninja", f"-DCMAKE_MAKE_PROGRAM={ninja}"] if ninja else []
        _drop_stale_cache(fw_build, cmake, ninja)
        subprocess.check_call([cmake, "-S", str(ROOT / "firmware"), "-B", str(fw_build), *gen,
                               "-DCMAKE_BUILD_TYPE=Release",
                               "-DCMAKE_POSITION_INDEPENDENT_CODE=ON",
                               # the extension needs the command link (pymavlink is a
                               # build requirement): never a build without it
                               "-DTWIP_LINK=ON", "-DTWIP_TESTS=OFF",
                               f"-DPython3_EXECUTABLE={sys.executable}"])
        subprocess.check_call([cmake, "--build", str(fw_build), "--parallel"])
        lib = fw_build / "libtwip.a"
        c_file = build_root / "_twip.c"
        ffi = _ffi_spec.make_ffi(ROOT / "firmware", fw_build)
        ffi.emit_c_code(str(c_file))
        for ext in self.extensions:
            if ext.name == "pytwip._twip":
                ext.sources = [str(c_file)] + _ffi_spec.SIM_SOURCES
                ext.include_dirs = _ffi_spec.include_dirs(ROOT / "firmware", fw_build)
                ext.extra_objects = [str(lib)]
                # relink when only a firmware .c changed; rebuild on a world header change
                ext.depends = [str(lib)] + [str(_ffi_spec.SIM_DIR / h)
                                            for h in ("twip_sim.h", "simcore.h")]
                ext.libraries = ["m"]
                # the simulator's C (twip_world.c, simcore.c): the plant's arithmetic
                # exactly as hil_sim/plant.py's (no fused multiply-add, no fast math)
                ext.extra_compile_args = ["-O2", "-ffp-contract=off", "-fno-fast-math"]
        self._make_python_dialect(build_root)
        super().run()

    def _make_python_dialect(self, build_root: Path):
        """pytwip.mavlink_dialect: pymavlink's mavgen run on our dialect XML (in-place
        builds: into the source tree, where it is gitignored)."""
        import pymavlink

        xml_dir = build_root / "mavlink_xml"
        xml_dir.mkdir(parents=True, exist_ok=True)
        src = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copyfile(src / name, xml_dir / name)
        shutil.copyfile(ROOT / "firmware" / "mavlink" / "twip.xml", xml_dir / "twip.xml")
        pkg = ROOT / "pytwip" if self.inplace else Path(self.build_lib) / "pytwip"
        pkg.mkdir(parents=True, exist_ok=True)
        out = pkg / "mavlink_dialect.py"
        subprocess.check_call([sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python",
                               "--wire-protocol=2.0", "-o", str(out), str(xml_dir / "twip.xml")],
                              stdout=subprocess.DEVNULL)
        # byte-compile it now: the generated module is 1.8 MB of source, and an
        # interpreter that may not write bytecode (PYTHONDONTWRITEBYTECODE)
        # would otherwise compile it again at every start-up (~1 s of pytwip sil)
        import py_compile

        py_compile.compile(str(out), doraise=True)


setup(
    ext_modules=[Extension("pytwip._twip", sources=[])],
    cmdclass={"build_ext": CMakeCffiBuild},
)
