"""tests/README.md's rules hold for the tests themselves: every test file sits
in one of the folders its table names, basenames are unique, no test file
imports another one (shared code is twiptest's) and none finds the repository
or the installed package by counting a file's parent folders."""
import ast
import re

from twiptest import ROOT

TESTS = ROOT / "tests"


def readme_folders():
    """The folders of the table in tests/README.md (`name/` in the first column)."""
    text = (TESTS / "README.md").read_text(encoding="utf-8")
    return re.findall(r"^\| `([a-z]+)/` \|", text, re.M)


def _test_files():
    return sorted(TESTS.rglob("test_*.py"))


def test_every_test_file_is_in_a_folder_the_readme_names():
    folders = readme_folders()
    assert {"firmware", "sim", "apps", "system", "c"} <= set(folders), folders
    for f in folders:
        assert (TESTS / f).is_dir(), f"tests/README.md names tests/{f}/, which does not exist"
    misplaced = [str(p.relative_to(TESTS)) for p in _test_files()
                 if p.parent.parent != TESTS or p.parent.name not in folders]
    assert not misplaced, f"test files outside the folders of tests/README.md: {misplaced}"
    for f in folders:
        if f != "c":
            assert list((TESTS / f).glob("test_*.py")), f"tests/{f}/ holds no test file"


def test_basenames_are_unique_and_folders_are_not_packages():
    names = [p.name for p in _test_files()]
    assert len(names) == len(set(names)), sorted(n for n in set(names) if names.count(n) > 1)
    assert not list(TESTS.rglob("__init__.py"))


def test_no_test_file_imports_another_or_counts_parent_folders():
    stems = {p.stem for p in _test_files()}
    maybe = re.compile(r"^\s*(?:from|import)\s+test_", re.M)    # only such files are parsed
    bad = []
    for p in _test_files():
        src = p.read_text(encoding="utf-8")
        for node in ast.walk(ast.parse(src)) if maybe.search(src) else ():
            if isinstance(node, ast.ImportFrom) and node.module in stems:
                bad.append(f"{p.relative_to(TESTS)}:{node.lineno}: from {node.module} import")
            elif isinstance(node, ast.Import):
                bad += [f"{p.relative_to(TESTS)}:{node.lineno}: import {a.name}"
                        for a in node.names if a.name in stems]
        for _ in re.finditer(r"__file__\)(?:\.resolve\(\))?\.parents?\b", src):
            bad.append(f"{p.relative_to(TESTS)}: a folder found by counting a file's parents "
                       "(use twiptest.ROOT or PKG_ROOT)")
    assert not bad, "\n".join(bad)
