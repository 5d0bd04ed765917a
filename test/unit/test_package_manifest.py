"""package.xml declares what the code imports: a rosdep run on a full ROS install
must leave every node and every test working."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OWN = {"spectral_allocator", "ppo_explorer", "helpers", "pure_helpers"}

#: Module imported -> rosdep key. ROS packages are their own key; a module missing
#: here fails the test below, so a new import cannot slip past package.xml.
ROSDEP_KEY = {
    "rclpy": "rclpy", "builtin_interfaces": "builtin_interfaces", "std_msgs": "std_msgs",
    "std_srvs": "std_srvs", "geometry_msgs": "geometry_msgs", "nav_msgs": "nav_msgs",
    "rcl_interfaces": "rcl_interfaces", "visualization_msgs": "visualization_msgs",
    "diagnostic_msgs": "diagnostic_msgs", "lifecycle_msgs": "lifecycle_msgs",
    "sensor_msgs": "sensor_msgs",
    "tf2_msgs": "tf2_msgs",   # not used: the undeclared import of the check's own test
    "ament_index_python": "ament_index_python",
    "numpy": "python3-numpy", "scipy": "python3-scipy", "networkx": "python3-networkx",
    "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "yaml": "python3-yaml",
    "PIL": "python3-pil", "torch": "python3-torch", "pyamg": "python3-pyamg",
    "orjson": "python3-orjson", "msgspec": "python3-msgspec", "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "sklearn": "python3-sklearn", "pymetis": "python3-pymetis",
    "rosbags": "python3-rosbags", "tensorboard": "python3-tensorboard", "fast_tsp": "python3-fast-tsp",
    "cryptography": "python3-cryptography",
}


def imported_modules(folder: Path) -> dict[str, str]:
    """Top-level module -> the first file importing it, over every .py under ``folder``
    (imports inside functions count: a lazy import is still a dependency)."""
    found: dict[str, str] = {}
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], str(path.relative_to(folder.parent)))
    return found


def third_party(modules: dict[str, str]) -> dict[str, str]:
    return {name: where for name, where in modules.items()
            if name not in sys.stdlib_module_names and name not in OWN}


def declared(kinds: tuple[str, ...]) -> set[str]:
    tree = ElementTree.parse(ROOT / "package.xml")
    return {element.text.strip() for kind in kinds for element in tree.getroot().iter(kind)}


def missing(modules: dict[str, str], keys: set[str]) -> list[str]:
    problems = []
    for name, where in sorted(third_party(modules).items()):
        key = ROSDEP_KEY.get(name)
        if key is None:
            problems.append(f"{name} (imported in {where}) has no rosdep key in ROSDEP_KEY")
        elif key not in keys:
            problems.append(f"{name} (imported in {where}): package.xml lacks {key}")
    return problems


def test_every_import_of_the_nodes_and_tools_is_an_exec_depend():
    modules = imported_modules(ROOT / "spectral_allocator")
    modules.update(imported_modules(ROOT / "ppo_explorer"))
    # The benchmarks' peers are optional (setup.py's "bench" extra) and test depends, and so
    # is tensorboard (the "tensorboard" extra of train.py --tensorboard).
    for optional in ("sklearn", "pymetis", "tensorboard"):
        modules.pop(optional, None)
    assert not missing(modules, declared(("exec_depend", "depend")))


def test_every_import_of_the_tests_is_declared():
    modules = imported_modules(ROOT / "test")
    assert not missing(modules, declared(("exec_depend", "depend", "test_depend")))


def test_the_check_finds_an_undeclared_import(tmp_path):
    # What the two tests above rely on: an import of a ROS package missing from
    # package.xml, or of a module with no known key, is reported with its file.
    (tmp_path / "node.py").write_text("def f():\n    from tf2_msgs.msg import TFMessage\n"
                                      "import some_unknown_module\n")
    modules = imported_modules(tmp_path)
    problems = missing(modules, declared(("exec_depend", "depend", "test_depend")))
    assert any("tf2_msgs" in p and "lacks tf2_msgs" in p for p in problems)
    assert any("some_unknown_module" in p and "no rosdep key" in p for p in problems)

