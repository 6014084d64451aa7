"""pytwip: Python bindings, SIL runner and CLI for the twip firmware.

``pytwip.Firmware`` (and ``pytwip.TwipError``) are :mod:`pytwip.firmware`'s,
loaded on first use: ``import pytwip`` alone does not load the compiled
extension.
"""
import importlib

__version__ = "0.1.0"

#: names served from pytwip.firmware on first access (PEP 562)
_LAZY = {"Firmware": "pytwip.firmware", "TwipError": "pytwip.firmware"}

__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later accesses skip this hook
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
