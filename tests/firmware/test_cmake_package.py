"""The C library's CMake package version is the Python package's version (one
release, one number: firmware/CMakeLists.txt's project(VERSION) makes
twipConfigVersion.cmake). The package itself is exercised by CTest's
c_consumer_find_package (tests/c/consumer_check.cmake, run by .ci/run)."""
import re

from twiptest import ROOT


def test_cmake_project_version_matches_pyproject():
    cm = (ROOT / "firmware" / "CMakeLists.txt").read_text()
    m = re.search(r"project\(twip_firmware VERSION (\d+\.\d+\.\d+)", cm)
    assert m, "firmware/CMakeLists.txt: project(twip_firmware VERSION x.y.z ...)"
    py = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    assert py and py.group(1) == m.group(1)
