"""``python -m ppo_explorer.param_files``: write (or ``--check``) ``config/*.yaml``,
the nodes' params files, from the nodes' parameter tables.

One file per node, in the standard ROS 2 params-file format, holding every parameter's
default after a one-line comment (what it is, unit, range)::

    ros2 run spectral_allocator coordinator --ros-args \\
        --params-file install/spectral_allocator/share/spectral_allocator/config/coordinator.yaml

``colcon build`` installs them into ``share/spectral_allocator/config/``; the mission
launcher passes them before its own ``-p`` overrides. Change a table, then run this
command: ``test/node/test_parameter_files.py`` fails while a file and its table differ.
The command stands in ``ppo_explorer``, whose modules may import both packages' nodes
(``spectral_allocator`` imports nothing of ``ppo_explorer``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ppo_explorer.nodes import agent, world
from spectral_allocator.nodes import coordinator_parameters as coordinator
from spectral_allocator.ros.parameters import params_file_text

CONFIG = Path(__file__).resolve().parents[1] / "config"
HEADER = """\
Parameters of the {node} node ({executable}), every one at its default.
Made by `python -m ppo_explorer.param_files` from the node's parameter table
({table}); edit a copy, or change the table and run that command again.
Use: ros2 run {executable} --ros-args --params-file {node}.yaml [-p NAME:=VALUE ...]"""


def node_files() -> dict[str, dict]:
    """File stem -> what its file is made of: the key (which nodes it applies to), the rows
    (name, default, description), the ranges and the header."""
    def typed(rows, empty):
        # Typed empty arrays (Parameter.Type.DOUBLE_ARRAY, ...) are [] in the file.
        return [(name, empty.get(name, default), text) for name, default, text in rows]

    return {
        "coordinator": dict(
            key="/**/coordinator", ranges=coordinator.RANGES,
            rows=typed(coordinator.SETTINGS_PARAMETERS + coordinator.MISSION_PARAMETERS
                       + coordinator.TOPIC_PARAMETERS + coordinator.LIFECYCLE_PARAMETERS,
                       coordinator.EMPTY_DEFAULT),
            header=HEADER.format(node="coordinator", executable="spectral_allocator coordinator",
                                 table="spectral_allocator/nodes/coordinator_parameters.py")),
        "agent": dict(
            key="/**/explorer_agent", ranges=agent.RANGES,
            rows=list(agent.PARAMETERS + agent.TOPIC_PARAMETERS),
            header=HEADER.format(node="agent", executable="ppo_explorer agent",
                                 table="ppo_explorer/nodes/agent.py")
            + "\nThe node is explorer_agent, one per robot in the robot's namespace (/**/ matches any).",
            extra_comments=["robot_id is not set here: its default is the namespace's last part "
                            "(else 'robot1'), one per robot; set it with -p robot_id:=NAME"]),
        "world": dict(
            key="/**/world", ranges=world.RANGES, rows=typed(world.PARAMETERS, world.EMPTY_DEFAULT),
            header=HEADER.format(node="world", executable="ppo_explorer world",
                                 table="ppo_explorer/nodes/world.py")),
    }


def file_texts() -> dict[str, str]:
    """File name (``coordinator.yaml``) -> the text it must have."""
    return {f"{stem}.yaml": params_file_text(spec["key"], spec["header"], spec["rows"], spec["ranges"],
                                             extra_comments=spec.get("extra_comments", ()))
            for stem, spec in node_files().items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ppo_explorer.param_files",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=CONFIG, help=f"folder of the files (default {CONFIG})")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if a file differs from its table")
    args = parser.parse_args(argv)
    stale = []
    for name, text in file_texts().items():
        path = args.out / name
        current = path.read_text() if path.is_file() else None
        if current == text:
            continue
        stale.append(name)
        if not args.check:
            args.out.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f"wrote {path}")
    if args.check and stale:
        print(f"out of date with the parameter tables: {', '.join(stale)} (run python -m "
              "ppo_explorer.param_files)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
