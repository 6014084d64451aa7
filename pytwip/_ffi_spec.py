"""Makes the cffi FFI description of the firmware from its public headers.

The cdef is the firmware's own umbrella header run through the C preprocessor
with TWIP_CDEF defined (system includes are skipped there), so the C API is
declared exactly once, in firmware/include/twip/*.h.
"""
import os
import shlex
import subprocess
import sysconfig
from pathlib import Path

from cffi import FFI


def include_dirs(fw_dir: Path, fw_build: Path):
    dirs = [str(Path(fw_dir) / "include"), str(SIM_DIR)]
    gen = Path(fw_build) / "generated"
    if gen.is_dir():
        dirs.append(str(gen))
    return dirs


def preprocess_cdef(fw_dir: Path) -> str:
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cmd = shlex.split(cc) + ["-E", "-P", "-DTWIP_CDEF", "-I", str(Path(fw_dir) / "include"),
                             str(Path(fw_dir) / "include" / "twip" / "twip.h")]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return out


# The board's I2C functions (board.h) implemented in Python: Firmware.boot_imu
# routes them to a device object through the board's user pointer.
PY_CALLBACKS = """
extern "Python" bool twip_py_i2c_write(void *user, uint8_t dev_addr, uint8_t reg,
                                       const uint8_t *data, uint16_t len);
extern "Python" bool twip_py_i2c_read(void *user, uint8_t dev_addr, uint8_t reg,
                                      uint8_t *data, uint16_t len);
"""


#: the simulated world (hil_sim/csrc: simulator code, not firmware) is
#: compiled into the same extension: twip_world.c and the plant it integrates,
#: simcore.c; twip_sim.h, the world's interface, is its cdef
SIM_DIR = Path(__file__).resolve().parents[1] / "hil_sim" / "csrc"
SIM_SOURCES = [str(SIM_DIR / "twip_world.c"), str(SIM_DIR / "simcore.c"),
               str(SIM_DIR / "twip_motor.c")]


def make_ffi(fw_dir: Path, fw_build: Path):
    ffi = FFI()
    ffi.cdef(preprocess_cdef(fw_dir))
    ffi.cdef(PY_CALLBACKS)
    ffi.cdef((SIM_DIR / "twip_sim.h").read_text())
    ffi.set_source("pytwip._twip", '#include "twip/twip.h"\n#include "twip_sim.h"\n')
    return ffi
