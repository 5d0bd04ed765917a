"""package.xml declares what the code imports: a rosdep run on a full ROS install,
with pip for the distributions rosdep has no key for, must leave every node and every test
working.

* Every third-party import has a rosdep key in package.xml, or is one of setup.py's
  ``PIP_ONLY`` distributions, required by setup.py and named in package.xml's pip-only
  comment.
* Every key in package.xml is one that rosdep resolves on Jazzy: it is in
  ``test/data/rosdep_keys.txt``, the snapshot of the keys read from ros/rosdistro.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from pure_helpers import setup_script

ROOT = Path(__file__).resolve().parents[2]
OWN = {"spectral_allocator", "ppo_explorer", "helpers", "pure_helpers"}
ROSDEP_SNAPSHOT = ROOT / "test" / "data" / "rosdep_keys.txt"
DEPEND_KINDS = ("depend", "build_depend", "buildtool_depend", "build_export_depend", "exec_depend",
                "test_depend", "doc_depend")

#: Module imported -> rosdep key. ROS packages are their own key; a module missing
#: here (and from setup.py's PIP_ONLY) fails the tests below, so a new import cannot slip
#: past package.xml.
ROSDEP_KEY = {
    "rclpy": "rclpy", "builtin_interfaces": "builtin_interfaces", "std_msgs": "std_msgs",
    "std_srvs": "std_srvs", "geometry_msgs": "geometry_msgs", "nav_msgs": "nav_msgs",
    "rcl_interfaces": "rcl_interfaces", "visualization_msgs": "visualization_msgs",
    "diagnostic_msgs": "diagnostic_msgs", "lifecycle_msgs": "lifecycle_msgs",
    "action_msgs": "action_msgs", "unique_identifier_msgs": "unique_identifier_msgs", "tf2_ros": "tf2_ros",
    "sensor_msgs": "sensor_msgs",
    "tf2_msgs": "tf2_msgs",   # not used: the undeclared import of the check's own test
    "ament_index_python": "ament_index_python",
    "numpy": "python3-numpy", "scipy": "python3-scipy", "networkx": "python3-networkx",
    "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "yaml": "python3-yaml",
    "PIL": "python3-pil", "torch": "python3-torch",
    "orjson": "python3-orjson", "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis", "sklearn": "python3-sklearn",
    "rosbags": "python3-rosbags-pip", "tensorboard": "python3-tensorboard-pip",
    "cryptography": "python3-cryptography", "packaging": "python3-packaging",
    "setuptools": "python3-setuptools", "launch": "launch", "launch_ros": "launch_ros",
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


def pip_only_comment() -> dict[str, list[str]]:
    """package.xml's pip-only comment: ``runtime`` and ``test`` -> the distributions it names
    (its lines ``pip-only runtime: a b`` and ``pip-only test: c``)."""
    parser = ElementTree.XMLParser(target=ElementTree.TreeBuilder(insert_comments=True))
    root = ElementTree.parse(ROOT / "package.xml", parser).getroot()
    named: dict[str, list[str]] = {}
    for comment in root.iter(ElementTree.Comment):
        for kind, names in re.findall(r"^\s*pip-only (runtime|test): (.*)$", comment.text, re.MULTILINE):
            named[kind] = names.split()
    return named


def requirement_names(requirements) -> set[str]:
    return {canonicalize_name(Requirement(text).name) for text in requirements}


def runtime_requirements() -> set[str]:
    return requirement_names(setup_script().globals["INSTALL_REQUIRES"])


def all_requirements() -> set[str]:
    extras = setup_script().setup["extras_require"].values()
    return runtime_requirements() | {name for extra in extras for name in requirement_names(extra)}


def pip_only_modules(required: set[str]) -> dict[str, str]:
    """Module -> its PIP_ONLY distribution, for those among ``required`` (setup.py's
    requirements) that package.xml's pip-only comment names."""
    commented = {canonicalize_name(name) for names in pip_only_comment().values() for name in names}
    return {module: dist for dist, module in setup_script().globals["PIP_ONLY"].items()
            if canonicalize_name(dist) in required and canonicalize_name(dist) in commented}


def missing(modules: dict[str, str], keys: set[str], pip_only: dict[str, str] | None = None) -> list[str]:
    """What is wrong with the third-party ``modules`` (module -> the file importing it)
    against package.xml's ``keys`` and the accepted ``pip_only`` modules."""
    pip_only = pip_only or {}
    problems = []
    for name, where in sorted(third_party(modules).items()):
        key = ROSDEP_KEY.get(name)
        if key is None and name in pip_only:
            continue
        if key is None:
            problems.append(f"{name} (imported in {where}) has no rosdep key in ROSDEP_KEY and is not "
                            "a pip-only distribution (setup.py PIP_ONLY, required by setup.py, named in "
                            "package.xml's pip-only comment)")
        elif key not in keys:
            problems.append(f"{name} (imported in {where}): package.xml lacks {key}")
    return problems


def rosdep_snapshot() -> set[str]:
    lines = (line.split("#", 1)[0].strip() for line in ROSDEP_SNAPSHOT.read_text().splitlines())
    return {line for line in lines if line}


def unknown_keys(keys: set[str], snapshot: set[str]) -> list[str]:
    return sorted(keys - snapshot)


def test_every_import_of_the_nodes_tools_and_launch_files_is_an_exec_depend():
    modules = imported_modules(ROOT / "spectral_allocator")
    modules.update(imported_modules(ROOT / "ppo_explorer"))
    modules.update(imported_modules(ROOT / "launch"))
    # The benchmarks' peers are optional (setup.py's "bench" extra) and test depends, and so
    # is tensorboard (the "tensorboard" extra of train.py --tensorboard).
    for optional in ("sklearn", "pymetis", "tensorboard"):
        modules.pop(optional, None)
    assert not missing(modules, declared(("exec_depend", "depend")), pip_only_modules(runtime_requirements()))


def test_every_import_of_the_tests_is_declared():
    modules = imported_modules(ROOT / "test")
    assert not missing(modules, declared(("exec_depend", "depend", "test_depend")),
                       pip_only_modules(all_requirements()))


def test_every_key_of_package_xml_is_one_rosdep_resolves():
    assert not unknown_keys(declared(DEPEND_KINDS), rosdep_snapshot())


def test_the_pip_only_comment_names_exactly_setup_pys_pip_only_distributions():
    named = pip_only_comment()
    pip_only = {canonicalize_name(dist) for dist in setup_script().globals["PIP_ONLY"]}
    runtime = runtime_requirements()
    assert sorted(named) == ["runtime", "test"], named
    assert {canonicalize_name(name) for name in named["runtime"]} == pip_only & runtime
    assert {canonicalize_name(name) for name in named["test"]} == pip_only - runtime
    # Each is a requirement of setup.py, so that pip installs it.
    assert pip_only <= all_requirements()


def test_a_module_is_either_a_rosdep_key_or_pip_only():
    pip_only = setup_script().globals["PIP_ONLY"]
    assert not set(ROSDEP_KEY) & set(pip_only.values())
    # And the snapshot agrees that rosdep has no key for them.
    snapshot = rosdep_snapshot()
    assert not [dist for dist in pip_only if {f"python3-{dist}", f"python3-{dist}-pip"} & snapshot]


def test_the_check_finds_an_undeclared_import(tmp_path):
    # What the two tests above rely on: an import of a ROS package missing from
    # package.xml, or of a module with no known key, is reported with its file.
    (tmp_path / "node.py").write_text("def f():\n    from tf2_msgs.msg import TFMessage\n"
                                      "import some_unknown_module\n")
    modules = imported_modules(tmp_path)
    problems = missing(modules, declared(("exec_depend", "depend", "test_depend")))
    assert any("tf2_msgs" in p and "lacks tf2_msgs" in p for p in problems)
    assert any("some_unknown_module" in p and "no rosdep key" in p for p in problems)


def test_a_pip_only_module_is_accepted_only_when_setup_py_requires_it(tmp_path):
    (tmp_path / "node.py").write_text("import pymetis\nimport pyamg\n")
    modules = imported_modules(tmp_path)
    keys = declared(("exec_depend", "depend", "test_depend"))
    # pymetis is a test (bench extra) requirement, not a runtime one; pyamg is both.
    problems = missing(modules, keys, pip_only_modules(runtime_requirements()))
    assert [p for p in problems if p.startswith("pymetis ")] and not [p for p in problems if "pyamg" in p]
    assert not missing(modules, keys, pip_only_modules(all_requirements()))
    # Without its entry in PIP_ONLY's accepted set it is refused like any unknown module.
    assert any(p.startswith("pyamg ") for p in missing(modules, keys, {}))


def test_the_check_finds_a_key_rosdep_lacks():
    # Keys rosdistro has none for (python3-pyamg) or only with pip (python3-rosbags-pip).
    snapshot = rosdep_snapshot()
    assert unknown_keys({"rclpy", "python3-pyamg", "python3-rosbags"}, snapshot) == [
        "python3-pyamg", "python3-rosbags"]
    assert "python3-rosbags-pip" in snapshot



def test_deployment_md_pip_installs_the_pip_only_runtime_requirements_at_their_ranges():
    # The one pip command of "Installing on a Jazzy machine" (docs/DEPLOYMENT.md).
    text = (ROOT / "docs" / "DEPLOYMENT.md").read_text()
    (command,) = [line for line in text.splitlines() if line.startswith("python3 -m pip install ")]
    pip_only = {canonicalize_name(dist) for dist in setup_script().globals["PIP_ONLY"]}
    wanted = {str(Requirement(t)) for t in setup_script().globals["INSTALL_REQUIRES"]
              if canonicalize_name(Requirement(t).name) in pip_only}
    assert {str(Requirement(quoted)) for quoted in re.findall(r"'([^']+)'", command)} == wanted
