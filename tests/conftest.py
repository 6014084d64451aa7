"""Shared by every test folder (tests/README.md): tests/twiptest.py importable
by name, and the fixtures built on it."""
import sys
from pathlib import Path

import pytest

# twiptest (the shared factories) lives beside this file. pytest's default
# "prepend" import mode already puts this folder on sys.path for a conftest
# outside a package; this line makes it so under any --import-mode too.
_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

import twiptest  # noqa: E402


@pytest.fixture
def pkg_env():
    """The environment of a subprocess that imports the pytwip under test
    (twiptest.pkg_env(); run it with a cwd off the checkout)."""
    return twiptest.pkg_env()


@pytest.fixture
def free_port():
    """A loopback TCP port that was free when the test started."""
    return twiptest.free_port()
