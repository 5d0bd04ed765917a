"""A team on real robots: the coordinator and one explorer agent per robot.

    ros2 launch spectral_allocator fleet.launch.py robots:=robot1,robot2,robot3 \\
        [params_file:=FLEET.yaml] [use_sim_time:=false] [namespace:=team_a] [policy_path:=FILE]

Starts ``spectral_allocator coordinator`` (node ``coordinator``) and, for each name in
``robots``, ``ppo_explorer agent`` (node ``explorer_agent``) in the robot's namespace
(``/robot1``; its ``robot_id`` is the namespace's last part). No world: the map comes
from map_server on ``map``, the poses and goals from each robot's Nav2
(docs/DEPLOYMENT.md).

Arguments:

* ``robots``: comma-separated robot names, each a ROS name token (letters, digits, ``_``,
  not starting with a digit), unique; the coordinator's ``robots``.
* ``params_file``: one params file for every node (its ``/**/coordinator`` and
  ``/**/explorer_agent`` sections); ``''`` (the default) gives each node its installed
  file, ``share/spectral_allocator/config/{coordinator,agent}.yaml``.
* ``use_sim_time``: every node's ``use_sim_time``.
* ``namespace``: the whole team under ``/NAMESPACE``: the coordinator, the agents
  (``/NAMESPACE/robot1``) and the team topics (``/NAMESPACE/map``,
  ``/NAMESPACE/allocation``, ...); ``''`` (the default) is the root namespace.
* ``policy_path``: the agents' ``policy_path``; ``''`` leaves the params file's (default:
  the shipped policy).

``test/unit/test_fleet_launch_file.py`` checks the executables and parameter names
against setup.py and the nodes' parameter tables.
"""

import os
import re

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

SHARE_PACKAGE = "spectral_allocator"
DEFAULT_ROBOTS = "robot1,robot2,robot3,robot4"
#: The agent's team topic parameters (absolute by default: ``/allocation``) -> the topic.
#: The coordinator names its topics relative to its namespace and follows ``namespace``
#: by itself; an agent, one namespace deeper, is given these as ``/NAMESPACE/TOPIC``.
AGENT_TEAM_TOPICS = {
    "allocation_topic": "allocation",
    "map_topic": "map",
    "map_graph_topic": "map_graph",
    "progress_topic": "progress",
    "heartbeat_topic": "heartbeat",
    "reports_topic": "victim_reports",
    "acks_topic": "victim_acks",
    "status_topic": "mission_status",
    "lockstep_topic": "lockstep",
    "coverage_topic": "coverage",
}
_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def robot_names(text):
    """The ``robots`` argument's names; ValueError naming the argument on a bad one."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ValueError(f"robots: {text!r} names no robot (e.g. robots:=robot1,robot2)")
    for name in names:
        if not _NAME_TOKEN.fullmatch(name):
            raise ValueError(f"robots: {name!r} is not a ROS name token (letters, digits, _)")
    if len(set(names)) != len(names):
        raise ValueError(f"robots: {text!r} names a robot twice")
    return names


def team_namespace(text):
    """``/NAME/...`` of the ``namespace`` argument, ``''`` for the root namespace."""
    parts = [part for part in text.strip().split("/") if part]
    for part in parts:
        if not _NAME_TOKEN.fullmatch(part):
            raise ValueError(f"namespace: {text!r} has {part!r}, not a ROS name token")
    return "".join(f"/{part}" for part in parts)


def flag(name, text):
    """A true/false launch argument as a bool; ValueError naming the argument otherwise."""
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise ValueError(f"{name}: {text!r} must be true or false")
    return value == "true"


def params_files(params_file, node_file):
    """The params files of one node: the given one, else the node's installed file."""
    if params_file:
        return [params_file]
    from ament_index_python.packages import get_package_share_directory

    return [os.path.join(get_package_share_directory(SHARE_PACKAGE), "config", node_file)]


def fleet_nodes(context):
    """The coordinator and the agents, from the launch arguments' values."""
    value = {name: LaunchConfiguration(name).perform(context)
             for name in ("robots", "params_file", "use_sim_time", "namespace", "policy_path")}
    robots = robot_names(value["robots"])
    namespace = team_namespace(value["namespace"])
    use_sim_time = flag("use_sim_time", value["use_sim_time"])
    coordinator = Node(
        package="spectral_allocator", executable="coordinator", name="coordinator",
        namespace=namespace or "/", output="screen",
        parameters=[*params_files(value["params_file"], "coordinator.yaml"),
                    {"robots": robots, "use_sim_time": use_sim_time}])
    overrides = {"use_sim_time": use_sim_time}
    if value["policy_path"]:
        overrides["policy_path"] = value["policy_path"]
    if namespace:
        overrides.update({name: f"{namespace}/{topic}" for name, topic in AGENT_TEAM_TOPICS.items()})
    agents = [Node(package="ppo_explorer", executable="agent", name="explorer_agent",
                   namespace=f"{namespace}/{robot}", output="screen",
                   parameters=[*params_files(value["params_file"], "agent.yaml"), overrides])
              for robot in robots]
    return [coordinator, *agents]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("robots", default_value=DEFAULT_ROBOTS,
                              description="comma-separated robot names (their namespaces)"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="params file of every node; '' = each node's installed "
                                          "share/spectral_allocator/config/NODE.yaml"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="use the /clock topic's time (true or false)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace of the whole team; '' = the root"),
        DeclareLaunchArgument("policy_path", default_value="",
                              description="the agents' policy_path; '' = the params file's"),
        OpaqueFunction(function=fleet_nodes),
    ])
