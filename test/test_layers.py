"""The layout's rules (docs/ARCHITECTURE.md, "Layers and folders"), checked on the source.

`make layers` (part of `make test`) runs lint-imports and mypy over the whole tree; the tests
here check that those checks do refuse what they are meant to refuse, and the rules that
neither tool states: module names unique across the project, and an import inside a
function only with its reason beside it.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
VENV_BIN = Path(sys.executable).parent
PACKAGE_DIRS = [SRC / name / name for name in
                ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")]
RUNTIME_DIRS = [SRC / "hammer_control" / "hammer_control" / role
                for role in ("controller", "planner", "hmi", "records")]
# File names every package may repeat: they name a role in Python, not a module's content.
GENERIC_NAMES = {"__init__.py", "__main__.py"}


def sources(*dirs: Path) -> list[Path]:
    return sorted(p for d in dirs for p in d.rglob("*.py") if "__pycache__" not in p.parts)


def imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    """Every module an import statement names, wherever it stands (functions included)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def test_no_two_modules_share_a_file_name():
    seen: dict[str, list[str]] = {}
    for path in sources(*PACKAGE_DIRS):
        if path.name not in GENERIC_NAMES:
            seen.setdefault(path.name, []).append(str(path.relative_to(SRC)))
    assert {name: where for name, where in seen.items() if len(where) > 1} == {}


def test_the_runtime_imports_neither_the_simulator_nor_the_laboratory():
    offending = []
    for path in sources(*RUNTIME_DIRS):
        for line, module in imported_modules(ast.parse(path.read_text())):
            if module.split(".")[0] == "hammer_plant" or module.startswith("hammer_control.lab"):
                offending.append(f"{path.relative_to(SRC)}:{line}: {module}")
    assert offending == []


def _has_reason(lines: list[str], node: ast.stmt) -> bool:
    """A comment at the end of the import's line, or on the comment lines right above the
    group of import statements it stands in."""
    if "#" in lines[node.end_lineno - 1]:
        return True
    row = node.lineno - 2
    while row >= 0 and lines[row].strip().startswith(("import ", "from ")):
        if "#" in lines[row]:
            return True
        row -= 1
    return row >= 0 and lines[row].strip().startswith("#")


def test_every_import_inside_a_function_gives_its_reason():
    missing = []
    for path in sources(*PACKAGE_DIRS):
        text = path.read_text()
        lines = text.splitlines()
        for function in ast.walk(ast.parse(text)):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if isinstance(node, (ast.Import, ast.ImportFrom)) and not _has_reason(lines, node):
                    missing.append(f"{path.relative_to(SRC)}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    assert missing == []


def _lint_imports(tree_root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        str(tree_root / "src" / name) for name in
        ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")))
    return subprocess.run([str(VENV_BIN / "lint-imports"), "--no-cache",
                           str(tree_root / ".importlinter")], cwd=tree_root, env=env,
                          capture_output=True, text=True, timeout=300)


def _copy_tree(tmp_path: Path) -> Path:
    copy = tmp_path / "tree"
    shutil.copytree(SRC, copy / "src", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / ".importlinter", copy / ".importlinter")
    return copy


def _planted(tmp_path: Path, module: str, imported: str) -> subprocess.CompletedProcess:
    """lint-imports on a copy of the tree in which ``module`` (a path under src/) gains a
    function importing ``imported``."""
    copy = _copy_tree(tmp_path)
    path = copy / "src" / module
    path.write_text(path.read_text() + f"\n\ndef _probe():\n    {imported}\n")
    return _lint_imports(copy)


def test_the_tree_as_it_is_keeps_every_contract(tmp_path):
    run = _lint_imports(_copy_tree(tmp_path))
    assert run.returncode == 0 and "Contracts: 5 kept, 0 broken." in run.stdout, run.stdout


def test_lint_imports_refuses_the_planner_importing_the_simulator_inside_a_function(tmp_path):
    run = _planted(tmp_path, "hammer_control/hammer_control/planner/settings.py",
                   "from hammer_plant.model import HammerPlant")
    assert run.returncode != 0
    assert "Contracts: 4 kept, 1 broken." in run.stdout
    assert "hammer_control.planner is not allowed to import hammer_plant" in run.stdout
    assert "hammer_control.planner.settings -> hammer_plant.model" in run.stdout


def test_lint_imports_refuses_a_cycle_between_laboratory_modules(tmp_path):
    # robustness imports the harness (through plant_variants); the harness importing it back
    # inside a function closes a cycle.
    run = _planted(tmp_path, "hammer_control/hammer_control/lab/harness.py",
                   "from hammer_control.lab import robustness")
    assert run.returncode != 0
    assert "Contracts: 4 kept, 1 broken." in run.stdout
    assert "No cycles are allowed in hammer_control.lab" in run.stdout


def test_mypy_refuses_an_untyped_definition_under_the_repository_config(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def scale(value):\n    return 2 * value\n")
    run = subprocess.run([str(VENV_BIN / "mypy"), "--config-file", str(ROOT / "mypy.ini"),
                          "--cache-dir", str(tmp_path / "cache"), str(probe)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, run.stdout
    assert "Function is missing a type annotation" in run.stdout
