"""The layout's rules, read from the source (docs/ARCHITECTURE.md):

* imports go one way, from a higher layer to a lower one (or within a layer):
  ``spectral_allocator.core`` < ``ppo_explorer.core`` < ``spectral_allocator.ros`` <
  ``*.nodes`` < ``ppo_explorer.launch`` < the tools (the packages' top-level modules and
  the ``benchmarks`` subpackages);
* no module of ``spectral_allocator`` imports ``ppo_explorer``;
* nothing in a core imports rclpy or a ROS message package;
* no import cycles, counting imports inside functions;
* what a reader holds in mind is bounded: a function's body (its docstring aside) at most
  :data:`MAX_FUNCTION_LINES` lines, a class at most :data:`MAX_CLASS_LINES`, but for the
  exceptions ARCHITECTURE.md names with their reason;
* no module reads another module's ``_private`` names (an attribute ``x._name`` that the
  module itself never defines, on anything but ``self``, ``cls`` or ``super()``, or
  ``from m import _name``);
* no run of six or more identical code lines in two source files.

Each rule is a function over parsed sources, run once on the package and once on a
planted breach, so that a rule that can no longer fail fails its own test.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

import networkx as nx
import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("spectral_allocator", "ppo_explorer")
#: (module prefix, layer), most specific first; any other module of the packages is a tool.
LAYERS = (
    ("spectral_allocator.core", 0),
    ("ppo_explorer.core", 1),
    ("spectral_allocator.ros", 2),
    ("spectral_allocator.nodes", 3),
    ("ppo_explorer.nodes", 3),
    ("ppo_explorer.launch", 4),
)
TOOLS = 5
LAYER_NAMES = {0: "spectral_allocator.core", 1: "ppo_explorer.core", 2: "spectral_allocator.ros",
               3: "nodes", 4: "ppo_explorer.launch", 5: "tools"}
ROS_PACKAGES = re.compile(r"^(rclpy|rcl_interfaces|builtin_interfaces|\w+_msgs)(\.|$)")
MAX_FUNCTION_LINES = 60
MAX_CLASS_LINES = 300
COPY_LINES = 6
#: ``module:qualified name`` of the functions and classes allowed past the limits; each
#: must be named, with its reason, in docs/ARCHITECTURE.md ("Size rules"), and each must
#: still need it (a test fails on an exception that the code no longer uses).
SIZE_EXCEPTIONS: frozenset[str] = frozenset()
ARCHITECTURE_DOC = REPO / "docs" / "ARCHITECTURE.md"


def source_files():
    return sorted(path for package in PACKAGES for path in (REPO / package).rglob("*.py"))


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> int:
    for prefix, layer in LAYERS:
        if module == prefix or module.startswith(prefix + "."):
            return layer
    return TOOLS


def imports_of(tree: ast.AST) -> set[str]:
    """Every module ``tree`` imports, at any depth (functions included)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            # ``from pkg import module`` imports a module, not only a name.
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


# --------------------------------------------------------------------------- the rules

def import_graph(trees: dict[str, ast.AST]) -> nx.DiGraph:
    graph = nx.DiGraph()
    graph.add_nodes_from(trees)
    for name, tree in trees.items():
        for target in imports_of(tree):
            if target in trees and target != name:
                graph.add_edge(name, target)
    return graph


def upward_imports(graph: nx.DiGraph) -> list[str]:
    return [f"{a} ({LAYER_NAMES[layer_of(a)]}) imports {b} ({LAYER_NAMES[layer_of(b)]})"
            for a, b in graph.edges if layer_of(b) > layer_of(a)]


def cross_package_imports(trees: dict[str, ast.AST]) -> list[str]:
    """``spectral_allocator`` is the lower package: it never imports ``ppo_explorer``."""
    return [f"{name} imports {target}" for name, tree in trees.items()
            if name.split(".")[0] == "spectral_allocator"
            for target in sorted(imports_of(tree)) if target.split(".")[0] == "ppo_explorer"]


def ros_in_cores(trees: dict[str, ast.AST]) -> list[str]:
    return [f"{name} imports {target}" for name, tree in trees.items() if layer_of(name) <= 1
            for target in sorted(imports_of(tree)) if ROS_PACKAGES.match(target)]


def import_cycles(graph: nx.DiGraph) -> list[list[str]]:
    return [sorted(component) for component in nx.strongly_connected_components(graph)
            if len(component) > 1]


def _body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of a function from its first statement after the docstring to its end."""
    body = node.body
    first = body[0]
    has_docstring = (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                     and isinstance(first.value.value, str))
    if has_docstring and len(body) > 1:
        return node.end_lineno - body[1].lineno + 1
    return node.end_lineno - node.lineno + 1


def _definitions(tree: ast.AST, prefix: str = ""):
    """(qualified name, node) of every function and class, nested ones included."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = f"{prefix}{node.name}"
            yield name, node
            yield from _definitions(node, name + ".")
        else:
            yield from _definitions(node, prefix)


def oversized(trees: dict[str, ast.AST]) -> dict[str, str]:
    """``module:qualname`` -> what is over the limit, for every function and class."""
    found = {}
    for module, tree in trees.items():
        for name, node in _definitions(tree):
            if isinstance(node, ast.ClassDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_CLASS_LINES:
                    found[f"{module}:{name}"] = f"class of {lines} lines (limit {MAX_CLASS_LINES})"
            elif (lines := _body_lines(node)) > MAX_FUNCTION_LINES:
                found[f"{module}:{name}"] = f"function body of {lines} lines (limit {MAX_FUNCTION_LINES})"
    return found


def _own_names(tree: ast.AST) -> set[str]:
    """The names a module defines: functions, classes, assigned names and attributes, arguments."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    return names


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _on_self(value: ast.expr) -> bool:
    """``self._x``, ``cls._x``, ``super()._x``: a class and its subclasses share their
    underscore names by convention (a subclass in another module extends its base)."""
    if isinstance(value, ast.Name):
        return value.id in ("self", "cls")
    return (isinstance(value, ast.Call) and isinstance(value.func, ast.Name)
            and value.func.id == "super")


def private_reads(trees: dict[str, ast.AST]) -> list[str]:
    """Reads of ``_private`` names that another module defines."""
    found = []
    for module, tree in trees.items():
        own = _own_names(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                found.extend(f"{module}:{node.lineno} imports {node.module}.{alias.name}"
                             for alias in node.names if _private(alias.name))
            elif (isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in own
                  and not _on_self(node.value)):
                found.append(f"{module}:{node.lineno} reads {ast.unparse(node)}")
    return found


def _code_lines(text: str) -> list[tuple[int, str]]:
    """(line number, text with white space folded) of the lines that carry code."""
    lines = []
    for number, line in enumerate(text.splitlines(), start=1):
        folded = " ".join(line.split())
        if not folded or folded.startswith(("#", "import ", "from ")) or len(re.sub(r"\W", "", folded)) < 4:
            continue
        lines.append((number, folded))
    return lines


def copied_runs(texts: dict[str, str]) -> list[list[str]]:
    runs = defaultdict(set)
    for where, text in texts.items():
        lines = _code_lines(text)
        for i in range(len(lines) - COPY_LINES + 1):
            window = tuple(folded for _, folded in lines[i:i + COPY_LINES])
            runs[window].add(f"{where}:{lines[i][0]}")
    return [sorted(places) for places in runs.values()
            if len({place.split(":")[0] for place in places}) > 1]


# --------------------------------------------------------------------------- the package

@pytest.fixture(scope="module")
def texts():
    return {module_name(path): path.read_text() for path in source_files()}


@pytest.fixture(scope="module")
def trees(texts):
    return {name: ast.parse(text, filename=name) for name, text in texts.items()}


@pytest.fixture(scope="module")
def graph(trees):
    return import_graph(trees)


def test_the_layers_are_found(trees):
    # The rules below must not pass for want of modules to check.
    counts = defaultdict(int)
    for name in trees:
        counts[layer_of(name)] += 1
    assert all(counts[layer] > 0 for layer in LAYER_NAMES), dict(counts)


def test_imports_go_from_a_higher_layer_to_a_lower_one(graph):
    assert not (found := upward_imports(graph)), "\n".join(found)


def test_spectral_allocator_never_imports_ppo_explorer(trees):
    assert not (found := cross_package_imports(trees)), "\n".join(found)


def test_the_cores_do_not_import_ros(trees):
    assert not (found := ros_in_cores(trees)), "\n".join(found)


def test_there_are_no_import_cycles(graph):
    assert not (found := import_cycles(graph)), found


def test_functions_and_classes_stay_within_their_limits(trees):
    over = {name: why for name, why in oversized(trees).items() if name not in SIZE_EXCEPTIONS}
    assert not over, "\n".join(f"{name}: {why}" for name, why in sorted(over.items()))


def test_every_size_exception_is_needed_and_documented(trees):
    over = oversized(trees)
    unused = sorted(SIZE_EXCEPTIONS - set(over))
    assert not unused, f"exceptions no longer over a limit (remove them): {unused}"
    doc = ARCHITECTURE_DOC.read_text()
    undocumented = sorted(name for name in SIZE_EXCEPTIONS if f"`{name}`" not in doc)
    assert not undocumented, f"exceptions without their reason in {ARCHITECTURE_DOC.name}: {undocumented}"


def test_no_module_reads_another_modules_private_names(trees):
    assert not (found := private_reads(trees)), "\n".join(found)


def test_no_run_of_code_lines_stands_in_two_source_files(texts):
    assert not (found := copied_runs(texts)), found[:5]


# --------------------------------------------------------------------------- planted breaches

def _parsed(**sources: str) -> dict[str, ast.AST]:
    return {name.replace("__", "."): ast.parse(text) for name, text in sources.items()}


def test_each_rule_fails_on_a_planted_breach():
    upward = import_graph(_parsed(
        spectral_allocator__core__graph="import spectral_allocator.nodes.coordinator\n",
        spectral_allocator__nodes__coordinator=""))
    assert upward_imports(upward) == [
        "spectral_allocator.core.graph (spectral_allocator.core) imports "
        "spectral_allocator.nodes.coordinator (nodes)"]

    across = _parsed(spectral_allocator__partition="from ppo_explorer.nodes import agent\n")
    assert cross_package_imports(across) == [
        "spectral_allocator.partition imports ppo_explorer.nodes",
        "spectral_allocator.partition imports ppo_explorer.nodes.agent"]
    # The other way is allowed.
    assert not cross_package_imports(_parsed(ppo_explorer__train="import spectral_allocator.core.graph\n"))

    assert ros_in_cores(_parsed(ppo_explorer__core__engine="import rclpy\n")) == [
        "ppo_explorer.core.engine imports rclpy"]

    cycle = import_graph(_parsed(ppo_explorer__a="import ppo_explorer.b\n",
                                 ppo_explorer__b="def f():\n    import ppo_explorer.a\n"))
    assert import_cycles(cycle) == [["ppo_explorer.a", "ppo_explorer.b"]]


def test_the_size_rules_fail_on_planted_breaches():
    docstring = '    """' + "why\n" * 30 + '    """\n'
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    at_limit = f"def fits():\n{docstring}{body}"
    assert oversized(_parsed(m=at_limit)) == {}, "a long docstring must not count"
    over = f"def long():\n{body}    return x0\n"
    assert oversized(_parsed(m=over)) == {
        "m:long": f"function body of {MAX_FUNCTION_LINES + 2} lines (limit {MAX_FUNCTION_LINES})"}
    method = "class C:\n" + "".join(f"    def m{i}(self):\n        return {i}\n\n" for i in range(101))
    assert oversized(_parsed(m=method)) == {"m:C": "class of 303 lines (limit 300)"}
    nested = "class C:\n    def m(self):\n" + "".join(f"        y{i} = {i}\n" for i in range(61))
    assert set(oversized(_parsed(m=nested))) == {"m:C.m"}


def test_the_private_rule_fails_on_planted_breaches():
    reader = "def f(engine):\n    return engine._gain_total\n"
    assert private_reads(_parsed(features=reader)) == ["features:2 reads engine._gain_total"]
    assert private_reads(_parsed(m="from spectral_allocator.core.graph import _index\n")) == [
        "m:1 imports spectral_allocator.core.graph._index"]
    # Its own names, on another instance of its class too, and its base's names on self.
    own = ("class T(Base):\n    def __init__(self):\n        self._ids = {}\n"
           "    def carry(self, old):\n        return old._ids, self._base, super()._x, other._x\n")
    assert private_reads(_parsed(m=own)) == ["m:5 reads other._x"]
    dunder = "class C:\n    __slots__ = ()\n    def f(self):\n        return self.__class__\n"
    assert private_reads(_parsed(m=dunder)) == []


def test_the_copy_rule_fails_on_a_planted_breach():
    run = "".join(f"value_{i} = compute_{i}(argument)\n" for i in range(COPY_LINES))
    assert copied_runs({"a.py": run, "b.py": "x = 1\n" + run}) == [["a.py:1", "b.py:2"]]
    assert copied_runs({"a.py": run, "b.py": run[: run.rindex("value_")]}) == []
