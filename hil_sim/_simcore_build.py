"""cffi description of hil_sim's compiled core (hil_sim/csrc/simcore.[ch]).

Used by setup.py (``python setup.py build_ext --inplace``) to build the
``hil_sim._simcore`` extension; the header is the cdef (include guard
dropped)."""
from pathlib import Path

from cffi import FFI

CSRC = Path(__file__).resolve().parent / "csrc"


def make_ffi():
    ffi = FFI()
    header = (CSRC / "simcore.h").read_text()
    # the cdef: the header without its include guard (cffi takes integer #defines)
    ffi.cdef("\n".join(line for line in header.splitlines()
                       if not line.lstrip().startswith(("#ifndef", "#endif", "#define TWIP_SIMCORE_H"))))
    ffi.set_source("hil_sim._simcore", '#include "simcore.h"\n',
                   sources=[str(CSRC / "simcore.c")], include_dirs=[str(CSRC)],
                   extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
                   libraries=["m"])
    return ffi
