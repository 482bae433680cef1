"""The tests' own layout: a test file runs on its own (``pytest tests/util/test_workers.py``),
not only in a whole run that happened to collect the folder it imports from first."""

from __future__ import annotations

import ast

from conftest import TESTS


def test_a_test_module_imports_only_the_top_level_helpers_and_its_own_folders_modules():
    # pytest puts tests/ (pythonpath) and each test file's own folder on sys.path.
    helpers = {path.stem for path in TESTS.glob("*.py")}
    crossing = []
    for path in sorted(TESTS.rglob("test_*.py")):
        siblings = {p.stem for p in path.parent.glob("*.py")}
        elsewhere = {p.stem for p in TESTS.rglob("*.py")} - helpers - siblings
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            names += [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
            crossing += [f"{path.relative_to(TESTS)} imports {name}" for name in names if name in elsewhere]
    assert not crossing, "move what these share into a module of tests/: " + "; ".join(crossing)
