"""The nodes' params files (``config/*.yaml``) and parameter ranges.

* each file is what ``python -m ppo_explorer.param_files`` makes from the node's
  tables (a default changed in a table and not in the file fails here), holds every
  parameter after a one-line comment, and loads: a node started with it
  (``--ros-args --params-file``) has every declared default, and a value changed in a
  copy is taken;
* every numeric parameter of the three nodes has a ``ParameterDescriptor`` range, which
  ``describe_parameters`` shows, and rclpy refuses a value outside it: at start-up as a
  ``ValueError`` naming the parameter and the range, on a later set with a reason that
  names it;
* the mission launcher passes each node its file before its own ``-p`` overrides.
"""

import math
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from ppo_explorer import param_files
from ppo_explorer.mission import parse_args
from ppo_explorer.nodes import agent as agent_module
from ppo_explorer.nodes import world as world_module
from ppo_explorer.nodes.agent import ExplorerAgent
from ppo_explorer.nodes.world import World
from spectral_allocator.nodes import coordinator_parameters
from spectral_allocator.nodes.coordinator import Coordinator
from spectral_allocator.ros.parameters import FLOAT_NO_LIMIT, POSITIVE_MIN, config_dir

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
#: file stem -> (node class, namespace, its ranges)
NODES = {
    "coordinator": (Coordinator, None, coordinator_parameters.RANGES),
    "agent": (ExplorerAgent, "robot1", agent_module.RANGES),
    "world": (World, None, world_module.RANGES),
}
NUMERIC = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE)


def _start(ros, stem, *cli, overrides=()):
    factory, namespace, _ = NODES[stem]
    kwargs = {"namespace": namespace} if namespace else {}
    return ros.node(factory, cli_args=list(cli) or None, parameter_overrides=list(overrides), **kwargs)


def _with_file(ros, stem, path):
    return _start(ros, stem, "--ros-args", "--params-file", str(path))


def _plain(value):
    """A parameter value as the file writes it (arrays as lists; a typed array declared
    without a value, which the node reads as [], as [])."""
    return value if isinstance(value, (bool, int, float, str)) else list(value or [])


def _value(node, name):
    return _plain(node.get_parameter_or(name).value)


def _defaults(stem):
    return {name: default for name, default, _ in param_files.node_files()[stem]["rows"]}


def test_each_file_is_made_from_its_nodes_tables_one_comment_per_parameter():
    texts = param_files.file_texts()
    assert sorted(texts) == ["agent.yaml", "coordinator.yaml", "world.yaml"]
    stale = [name for name, text in texts.items() if (CONFIG / name).read_text() != text]
    assert not stale, f"{stale} differ from the node tables: run python -m ppo_explorer.param_files"
    assert param_files.main(["--check"]) == 0
    for stem in NODES:
        path = CONFIG / f"{stem}.yaml"
        (key, body), = yaml.safe_load(path.read_text()).items()
        assert key == param_files.node_files()[stem]["key"]
        assert body["ros__parameters"] == {name: _plain(value) if not isinstance(value, Parameter.Type)
                                           else [] for name, value in _defaults(stem).items()}
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.startswith("    ") and not line.lstrip().startswith("#"):
                name = line.split(":")[0].strip()
                assert lines[i - 1].startswith("    # "), f"{path.name}: {name} has no comment line"
                if name in NODES[stem][2]:
                    assert "range " in lines[i - 1], f"{path.name}: {name}'s comment has no range"


@pytest.mark.parametrize("stem", NODES)
def test_a_node_started_with_its_file_has_every_declared_default(ros, stem):
    node = _with_file(ros, stem, CONFIG / f"{stem}.yaml")
    values = {name: _value(node, name) for name in _defaults(stem)}
    assert values == _defaults(stem)
    # Every parameter the node declares is in its file (robot_id: the namespace's, below;
    # use_sim_time, start_type_description_service: rclpy's own).
    declared = set(node._parameters) - {"use_sim_time", "start_type_description_service", "robot_id"}
    assert declared - set(_defaults(stem)) == set()
    if stem == "agent":   # not in the file: the namespace's
        assert node.get_parameter("robot_id").value == "robot1"


#: file stem -> (file line, changed line, parameter, its new value)
CHANGES = {
    "coordinator": ("    seed: 0", "    seed: 7", "seed", 7),
    "agent": ("    goal_tolerance: 0.25", "    goal_tolerance: 0.4", "goal_tolerance", 0.4),
    "world": ("    time_scale: 10.0", "    time_scale: 25.0", "time_scale", 25.0),
}


@pytest.mark.parametrize("stem", NODES)
def test_a_value_changed_in_a_copy_of_the_file_is_taken(ros, tmp_path, stem):
    line, changed, name, value = CHANGES[stem]
    text = (CONFIG / f"{stem}.yaml").read_text()
    assert text.count(line + "\n") == 1
    copy = tmp_path / f"{stem}.yaml"
    copy.write_text(text.replace(line + "\n", changed + "\n"))
    node = _with_file(ros, stem, copy)
    assert node.get_parameter(name).value == value
    others = {n: _value(node, n) for n in _defaults(stem) if n != name}
    assert others == {n: v for n, v in _defaults(stem).items() if n != name}


@pytest.mark.parametrize("stem", NODES)
def test_every_numeric_parameter_has_its_range(ros, stem):
    node = _start(ros, stem)
    names = node.list_parameters([], 0).names
    ranges = NODES[stem][2]
    numeric = [d for d in node.describe_parameters(names) if d.type in NUMERIC]
    assert len(numeric) >= 8
    missing = [d.name for d in numeric if not (d.integer_range or d.floating_point_range)]
    assert not missing, f"{stem}: numeric parameters without a range: {missing}"
    for descriptor in numeric:
        declared = ranges[descriptor.name]
        shown = (descriptor.integer_range or descriptor.floating_point_range)[0]
        assert (shown.from_value, shown.to_value, shown.step) == (declared.low, declared.high, declared.step)
        assert declared.text() in descriptor.description


def test_describe_parameters_shows_the_ranges(ros):
    coordinator, agent, world = (_start(ros, stem) for stem in NODES)
    connectivity, status_period = coordinator.describe_parameters(["connectivity", "status_period"])
    assert [(r.from_value, r.to_value, r.step) for r in connectivity.integer_range] == [(4, 8, 4)]
    assert [(r.from_value, r.to_value) for r in status_period.floating_point_range] == [
        (POSITIVE_MIN, FLOAT_NO_LIMIT)]
    assert "no upper limit" in status_period.description and "> 0" in status_period.description
    slack, = agent.describe_parameters(["goal_timeout_slack"])
    assert slack.floating_point_range[0].from_value == 1.0 and slack.read_only
    victims, rate = world.describe_parameters(["victims", "rate_hz"])
    assert victims.integer_range[0].from_value == 0
    assert rate.floating_point_range[0].from_value == POSITIVE_MIN


REFUSED = [
    ("coordinator", "heartbeat_timeout", 0.0),
    ("coordinator", "status_period", -1.0),
    ("coordinator", "connectivity", 6),
    ("coordinator", "seed", -1),
    ("coordinator", "balance_tolerance", 1.0),
    ("coordinator", "stall_timeout", math.inf),
    ("agent", "speed", math.nan),
    ("agent", "max_nodes", 0),
    ("agent", "goal_timeout_slack", 0.5),
    ("agent", "max_peer_speed", -0.1),
    ("world", "time_scale", 0.0),
    ("world", "victims", -1),
    ("world", "rate_hz", -5.0),
    ("world", "max_cells", 0),
    ("world", "victim_room_weight", 0.0),
]


@pytest.mark.parametrize(("stem", "name", "value"), REFUSED)
def test_an_out_of_range_start_up_value_is_refused_naming_the_parameter_and_range(ros, stem, name, value):
    declared = NODES[stem][2][name]
    with pytest.raises(ValueError) as refused:
        _start(ros, stem, overrides=[Parameter(name, value=value)])
    message = str(refused.value)
    assert message.startswith(f"{name}: outside its {declared.text()}"), message


def test_an_out_of_range_set_is_refused_by_rclpy_naming_the_parameter(ros):
    coordinator = _start(ros, "coordinator")
    for name, value in (("seed", -3), ("max_nodes", 0), ("occupied_thresh", 101), ("cell_size", -0.5)):
        result = coordinator.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and f"Parameter {name} out of range" in result.reason, result.reason
        assert coordinator.get_parameter(name).value == _defaults("coordinator")[name]
    assert coordinator.set_parameters([Parameter("seed", value=5)])[0].successful


def test_the_launcher_passes_each_node_its_file_before_its_overrides(tmp_path):
    from ppo_explorer.launch.mission_plan import build_commands

    assert config_dir() == CONFIG
    args = parse_args(["--robots", "2", "--out", str(tmp_path / "out")])
    args.cell_size = 0.4   # plan_mission() resolves it
    commands = dict(build_commands(args, [1.0, 1.0, 2.0, 2.0], "greedy"))
    assert sorted(commands) == ["coordinator", "robot1", "robot2", "world"]
    for name, argv in commands.items():
        stem = "agent" if name.startswith("robot") else name
        ros_args = argv[argv.index("--ros-args") + 1:]
        assert ros_args[:2] == ["--params-file", str(CONFIG / f"{stem}.yaml")], argv
        assert "-p" in ros_args and ros_args.count("--params-file") == 1
