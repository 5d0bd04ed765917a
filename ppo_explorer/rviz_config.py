"""An RViz2 configuration for a team's own robot names, made from the shipped one.

.. code-block:: sh

    python -m ppo_explorer.rviz_config --names tb1 tb2 tb3 --out team.rviz
    python -m ppo_explorer.rviz_config --names tb1 tb2 --pose-type pose_with_covariance --out team.rviz
    rviz2 -d team.rviz

The shipped ``rviz/mission.rviz`` draws the team displays (map, regions, coverage,
victims) and one group per robot of ``make demo``'s team (``robot1`` .. ``robot4``):
pose, goal, plan, tour and scan. This command keeps the team displays and makes one
such group per name of ``--names`` from the first robot's group: its topics in the
robot's namespace, a colour of its own (matplotlib's tab10, as ``mission.png``), and the
pose display of ``--pose-type`` (AMCL's ``amcl_pose`` as PoseWithCovariance, a
robot_localization odometry as Odometry), with the QoS of that topic.
"""

from __future__ import annotations

import argparse
import copy
import re
import sys
from pathlib import Path

import yaml

from ppo_explorer.launch.arguments import POSE_TOPICS
from spectral_allocator.ros.topics import pose_qos

SHIPPED = Path(__file__).resolve().parents[1] / "rviz" / "mission.rviz"
#: matplotlib's tab10, as RViz writes colours (mission.png draws the robots in these).
TAB10 = ["31; 119; 180", "255; 127; 14", "44; 160; 44", "214; 39; 40", "148; 103; 189",
         "140; 86; 75", "227; 119; 194", "127; 127; 127", "188; 189; 34", "23; 190; 207"]
#: ``--pose-type`` -> the RViz display class of the robot's pose.
POSE_DISPLAYS = {"pose_stamped": "rviz_default_plugins/Pose",
                 "pose_with_covariance": "rviz_default_plugins/PoseWithCovariance",
                 "odometry": "rviz_default_plugins/Odometry"}
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _displays(config: dict) -> list:
    return config["Visualization Manager"]["Displays"]


def robot_group(template: dict, name: str, index: int, pose_type: str) -> dict:
    """The template robot's display group for robot ``name`` (its ``index``-th colour)."""
    group = copy.deepcopy(template)
    old = f"/{template['Name']}/"
    group["Name"] = name
    for display in group["Displays"]:
        if "Color" in display:
            display["Color"] = TAB10[index % len(TAB10)]
        topic = display.get("Topic")
        if topic and isinstance(topic.get("Value"), str):
            topic["Value"] = topic["Value"].replace(old, f"/{name}/")
        if display.get("Name") == "pose":
            display["Class"] = POSE_DISPLAYS[pose_type]
            topic["Value"] = f"/{name}/{POSE_TOPICS[pose_type]}"
            profile = pose_qos(pose_type)
            topic["Durability Policy"] = ("Transient Local" if profile.durability.name == "TRANSIENT_LOCAL"
                                          else "Volatile")
            topic["Depth"] = profile.depth
    return group


def team_config(names: list[str], pose_type: str = "pose_stamped", shipped: Path = SHIPPED) -> dict:
    """The shipped configuration with one robot group per name of ``names``."""
    if not names or len(set(names)) != len(names) or not all(NAME.fullmatch(n) for n in names):
        raise ValueError(f"--names: {names} must be unique ROS name tokens (letters, digits, _)")
    if pose_type not in POSE_DISPLAYS:
        raise ValueError(f"--pose-type: {pose_type!r} must be one of {sorted(POSE_DISPLAYS)}")
    config = yaml.safe_load(shipped.read_text())
    displays = _displays(config)
    groups = [d for d in displays if d.get("Class") == "rviz_common/Group"]
    team = [d for d in displays if d.get("Class") != "rviz_common/Group"]
    config["Visualization Manager"]["Displays"] = team + [
        robot_group(groups[0], name, index, pose_type) for index, name in enumerate(names)]
    return config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.rviz_config",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--names", nargs="+", required=True, help="the robots' names (their namespaces)")
    parser.add_argument("--pose-type", choices=sorted(POSE_DISPLAYS), default="pose_stamped")
    parser.add_argument("--out", required=True, help="the .rviz file to write")
    args = parser.parse_args(argv)
    try:
        config = team_config(args.names, args.pose_type)
    except ValueError as error:
        parser.error(str(error))
    header = (f"# RViz2 configuration of a team: {', '.join(args.names)} (made by python -m "
              f"ppo_explorer.rviz_config from rviz/mission.rviz). Open with: rviz2 -d {args.out}\n")
    Path(args.out).write_text(header + yaml.safe_dump(config, sort_keys=False))
    print(f"rviz_config: wrote {args.out} ({len(args.names)} robots, poses {args.pose_type})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
