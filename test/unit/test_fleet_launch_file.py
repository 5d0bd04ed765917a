"""launch/fleet.launch.py names real executables and real parameters, and setup.py installs it.

``launch`` and ``launch_ros`` are not on PyPI, so the file is read two ways without them:
parsed (``ast``) for the executables and parameter names it spells out, and run against
small stand-ins of the few launch classes it uses, which record what they are given, for
the nodes it builds from its arguments.
"""

from __future__ import annotations

import ast
import importlib.util
import shutil
import sys
import types
from pathlib import Path

import pytest
from pure_helpers import setup_script

from ppo_explorer import param_files
from ppo_explorer.nodes import agent

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / "launch" / "fleet.launch.py"
ARGUMENTS = {"robots", "params_file", "use_sim_time", "namespace", "policy_path"}
#: Executable -> its node's params-file stem (ppo_explorer.param_files).
NODE_FILES = {"coordinator": "coordinator", "agent": "agent", "world": "world"}
#: Parameters every node has besides its table's: rclpy's own, and the agent's robot_id
#: (declared apart: its default comes from the namespace).
EXTRA_PARAMETERS = {"coordinator": {"use_sim_time"}, "agent": {"use_sim_time", "robot_id"},
                    "world": {"use_sim_time"}}


def console_scripts() -> set[tuple[str, str]]:
    """(package, executable) of every console script, as ``ros2 run`` finds it:
    ``lib/<top-level package of its entry point>/<name>`` (setup.py's layout)."""
    found = set()
    for spec in setup_script().globals["CONSOLE_SCRIPTS"]:
        name, target = (part.strip() for part in spec.split("=", 1))
        found.add((target.split(".", 1)[0], name))
    return found


def parameter_names(executable: str) -> set[str]:
    rows = param_files.node_files()[NODE_FILES[executable]]["rows"]
    return {name for name, _, _ in rows} | EXTRA_PARAMETERS[executable]


def launch_tree() -> ast.Module:
    return ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))


def keyword_constants(call: ast.Call) -> dict[str, object]:
    return {kw.arg: kw.value.value for kw in call.keywords if isinstance(kw.value, ast.Constant)}


def calls_to(tree: ast.AST, name: str) -> list[ast.Call]:
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name) and node.func.id == name]


def spelled_parameter_names(tree: ast.AST) -> set[str]:
    """Every string the file uses as a dict key or subscript key: the parameter names it
    spells out (``{"robots": ...}``, ``overrides["policy_path"] = ...``)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            names.update(key.value for key in node.keys if isinstance(key, ast.Constant))
        elif isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store) \
                and isinstance(node.slice, ast.Constant):
            names.add(node.slice.value)
    return names


def test_the_file_names_only_real_executables():
    nodes = [keyword_constants(call) for call in calls_to(launch_tree(), "Node")]
    launched = {(node["package"], node["executable"]) for node in nodes}
    assert launched == {("spectral_allocator", "coordinator"), ("ppo_explorer", "agent")}
    assert launched <= console_scripts()


def test_the_file_names_only_real_parameters():
    tree = launch_tree()
    launched = {keyword_constants(call)["executable"] for call in calls_to(tree, "Node")}
    real = set().union(*(parameter_names(executable) for executable in launched))
    assert not spelled_parameter_names(tree) - real


def test_the_check_finds_a_parameter_no_node_has():
    tree = ast.parse('overrides = {"use_sim_time": True, "polcy_path": "x"}\noverrides["speeed"] = 1\n')
    assert spelled_parameter_names(tree) - parameter_names("agent") == {"polcy_path", "speeed"}


def test_the_file_declares_the_documented_arguments():
    declared = {call.args[0].value for call in calls_to(launch_tree(), "DeclareLaunchArgument")}
    assert declared == ARGUMENTS


def test_setup_py_installs_it_into_the_share_folder():
    data_files = dict(setup_script().setup["data_files"])
    assert "launch/fleet.launch.py" in data_files["share/spectral_allocator/launch"]


# The stand-ins: just what the file uses of launch and launch_ros, recording their arguments.

class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context):
        return context.launch_configurations[self.args[0]]


def _stub_modules() -> dict[str, types.ModuleType]:
    modules = {name: types.ModuleType(name) for name in
               ("launch", "launch.actions", "launch.substitutions", "launch_ros", "launch_ros.actions")}
    modules["launch"].LaunchDescription = type("LaunchDescription", (_Recorded,), {})
    modules["launch.actions"].DeclareLaunchArgument = type("DeclareLaunchArgument", (_Recorded,), {})
    modules["launch.actions"].OpaqueFunction = type("OpaqueFunction", (_Recorded,), {})
    modules["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    modules["launch_ros.actions"].Node = type("Node", (_Recorded,), {})
    return modules


@pytest.fixture
def fleet(monkeypatch, tmp_path):
    """``fleet(**arguments)``: the Node stand-ins the file builds with those launch arguments
    (the others at their defaults), in an ament prefix that holds the installed config."""
    for name, module in _stub_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    index = tmp_path / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "spectral_allocator").touch()
    config = tmp_path / "share" / "spectral_allocator" / "config"
    config.mkdir(parents=True)
    for path in (ROOT / "config").glob("*.yaml"):
        shutil.copy(path, config)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    spec = importlib.util.spec_from_file_location("fleet_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    actions = description.args[0]
    defaults = {action.args[0]: action.kwargs["default_value"] for action in actions
                if type(action).__name__ == "DeclareLaunchArgument"}
    (opaque,) = [action for action in actions if type(action).__name__ == "OpaqueFunction"]

    def build(**arguments):
        context = types.SimpleNamespace(launch_configurations={**defaults, **arguments})
        return [node.kwargs for node in opaque.kwargs["function"](context)]

    build.config = config
    return build


def test_by_default_a_coordinator_and_four_agents_in_their_namespaces(fleet):
    coordinator, *agents = fleet()
    assert (coordinator["executable"], coordinator["namespace"]) == ("coordinator", "/")
    assert coordinator["parameters"] == [str(fleet.config / "coordinator.yaml"), {
        "robots": ["robot1", "robot2", "robot3", "robot4"], "use_sim_time": False}]
    assert [node["namespace"] for node in agents] == ["/robot1", "/robot2", "/robot3", "/robot4"]
    for node in agents:
        assert (node["package"], node["executable"]) == ("ppo_explorer", "agent")
        assert node["name"] == "explorer_agent"
        assert node["parameters"] == [str(fleet.config / "agent.yaml"), {"use_sim_time": False}]


def test_every_parameter_given_is_one_of_its_node(fleet):
    nodes = fleet(namespace="team_a", policy_path="/opt/policy.pt", use_sim_time="true")
    for node in nodes:
        overrides = node["parameters"][-1]
        assert not set(overrides) - parameter_names(node["executable"]), node["executable"]


def test_a_namespace_moves_the_team_and_every_team_topic_of_the_agents(fleet):
    coordinator, *agents = fleet(namespace="/team_a/", robots="alpha, beta")
    assert coordinator["namespace"] == "/team_a"
    assert coordinator["parameters"][-1]["robots"] == ["alpha", "beta"]
    assert [node["namespace"] for node in agents] == ["/team_a/alpha", "/team_a/beta"]
    # Every agent topic parameter whose default is absolute (a team topic: /allocation) is
    # given under the namespace, where the coordinator's relative names now resolve.
    absolute = {name: default for name, default, _ in agent.TOPIC_PARAMETERS if default.startswith("/")}
    overrides = agents[0]["parameters"][-1]
    assert {name: overrides.get(name) for name in absolute} == {
        name: "/team_a" + default for name, default in absolute.items()}


def test_the_arguments_reach_every_node(fleet):
    coordinator, *agents = fleet(params_file="/etc/fleet.yaml", use_sim_time="True",
                                 policy_path="/opt/policy.pt", robots="r1")
    assert coordinator["parameters"] == ["/etc/fleet.yaml", {"robots": ["r1"], "use_sim_time": True}]
    assert [node["parameters"] for node in agents] == [
        ["/etc/fleet.yaml", {"use_sim_time": True, "policy_path": "/opt/policy.pt"}]]


@pytest.mark.parametrize(("arguments", "message"), [
    ({"robots": ""}, "robots: '' names no robot"),
    ({"robots": "robot1,robot-2"}, "robots: 'robot-2' is not a ROS name token"),
    ({"robots": "robot1,robot1"}, "names a robot twice"),
    ({"namespace": "team a"}, "namespace: 'team a'"),
    ({"use_sim_time": "yes"}, "use_sim_time: 'yes' must be true or false"),
])
def test_a_bad_argument_is_refused_naming_it(fleet, arguments, message):
    with pytest.raises(ValueError, match=message):
        fleet(**arguments)
