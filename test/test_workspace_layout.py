"""The workspace is a proper colcon/ament_python workspace, and its executables resolve."""
from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from installed import INSTALL, PACKAGES, executable_path, install_env

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
# ROS packages a module may import; each one imported must be declared in package.xml.
ROS_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs",
                "rosgraph_msgs", "builtin_interfaces", "rcl_interfaces", "std_srvs",
                "ament_index_python", *PACKAGES}


def test_colcon_lists_four_ament_python_packages():
    out = subprocess.run([str(VENV_BIN / "colcon"), "list", "--base-paths", "src"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    listed = {line.split()[0]: line.split()[-1] for line in out.splitlines() if line.strip()}
    assert listed == {name: "(ros.ament_python)" for name in PACKAGES}


@pytest.mark.parametrize("name", PACKAGES)
def test_package_xml_parses_and_declares_imports(name):
    from catkin_pkg.package import parse_package

    warnings: list[str] = []
    pkg = parse_package(ROOT / "src" / name / "package.xml", warnings=warnings)
    assert warnings == []
    assert pkg.package_format == 3 and pkg.name == name
    assert pkg.get_build_type() == "ament_python"
    declared = {d.name for d in pkg.exec_depends}
    imported = set()
    for path in (ROOT / "src" / name / name).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                imported.add(node.module.split(".")[0])
    needed = (imported & ROS_PACKAGES) - {name}
    assert needed <= declared, f"{name} imports {sorted(needed - declared)} without exec_depend"
    assert (ROOT / "src" / name / "resource" / name).is_file()
    assert (INSTALL / name / "share" / name / "package.xml").is_file()


def documented_executables() -> list[tuple[str, str]]:
    text = (ROOT / "README.md").read_text()
    return sorted(set(re.findall(r"ros2 run (hammer_\w+) (\w+)", text)))


def entry_points() -> set[tuple[str, str]]:
    pairs = set()
    for name in PACKAGES:
        setup = (ROOT / "src" / name / "setup.py").read_text()
        pairs |= {(name, exe) for exe in re.findall(r"'(\w+) = [\w.]+:main'", setup)}
    return pairs


def test_every_entry_point_is_documented():
    assert entry_points() and entry_points() <= set(documented_executables())


@pytest.mark.parametrize("package, executable", documented_executables())
def test_ros2_run_pair_resolves_and_prints_help(package, executable):
    env = install_env()
    path = executable_path(package, executable)
    assert os.path.isfile(path) and os.access(path, os.X_OK), path
    result = subprocess.run([path, "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage" in result.stdout.lower()
