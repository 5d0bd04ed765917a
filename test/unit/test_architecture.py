"""The layout's rules, read from the source (docs/ARCHITECTURE.md):

* imports go one way, from a higher layer to a lower one (or within a layer):
  ``spectral_allocator.core`` < ``ppo_explorer.core`` < ``spectral_allocator.ros`` <
  ``*.nodes`` < ``ppo_explorer.launch`` < the tools (the packages' top-level modules);
* nothing in a core imports rclpy or a ROS message package;
* no import cycles, counting imports inside functions;
* no source file over 700 lines;
* no run of six or more identical code lines in two source files.
"""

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
MAX_LINES = 700
COPY_LINES = 6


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


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth (functions included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            # ``from pkg import module`` imports a module, not only a name.
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


@pytest.fixture(scope="module")
def modules():
    return {module_name(path): path for path in source_files()}


@pytest.fixture(scope="module")
def import_graph(modules):
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    for name, path in modules.items():
        for target in imports_of(path):
            if target in modules and target != name:
                graph.add_edge(name, target)
    return graph


def test_the_layers_are_found(modules):
    # The rules below must not pass for want of modules to check.
    counts = defaultdict(int)
    for name in modules:
        counts[layer_of(name)] += 1
    assert all(counts[layer] > 0 for layer in LAYER_NAMES), dict(counts)


def test_imports_go_from_a_higher_layer_to_a_lower_one(import_graph):
    upward = [f"{a} ({LAYER_NAMES[layer_of(a)]}) imports {b} ({LAYER_NAMES[layer_of(b)]})"
              for a, b in import_graph.edges if layer_of(b) > layer_of(a)]
    assert not upward, "\n".join(upward)


def test_the_cores_do_not_import_ros(modules):
    ros = [f"{name} imports {target}" for name, path in modules.items() if layer_of(name) <= 1
           for target in sorted(imports_of(path)) if ROS_PACKAGES.match(target)]
    assert not ros, "\n".join(ros)


def test_there_are_no_import_cycles(import_graph):
    cycles = [sorted(component) for component in nx.strongly_connected_components(import_graph)
              if len(component) > 1]
    assert not cycles, cycles


def test_no_source_file_is_longer_than_the_limit():
    long = {str(path.relative_to(REPO)): count for path in source_files()
            if (count := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def _code_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, text with white space folded) of the lines that carry code."""
    lines = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = " ".join(line.split())
        if not text or text.startswith(("#", "import ", "from ")) or len(re.sub(r"\W", "", text)) < 4:
            continue
        lines.append((number, text))
    return lines


def test_no_run_of_code_lines_stands_in_two_source_files():
    runs = defaultdict(set)
    for path in source_files():
        lines = _code_lines(path)
        for i in range(len(lines) - COPY_LINES + 1):
            window = tuple(text for _, text in lines[i:i + COPY_LINES])
            runs[window].add(f"{path.relative_to(REPO)}:{lines[i][0]}")
    copies = [sorted(places) for places in runs.values()
              if len({place.split(":")[0] for place in places}) > 1]
    assert not copies, copies[:5]
