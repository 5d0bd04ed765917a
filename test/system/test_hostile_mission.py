"""A mission that meets a stranger's updated map, a stray robot's progress and a bogus allocation.

The launcher runs the team as separate processes; this test is a peer on the same DDS
domain. Once a third of the map is covered it publishes, from outside the team:

* an updated ``/map`` (one more obstacle, a map cell on a node robot1 has explored:
  the graph stays connected, node places shift, the map id changes);
* a ``/progress`` from ``robot9`` (not on the team) listing every node;
* an ``/allocation`` with epoch 2^53 for a team ``[ghost]``.

The mission must still complete with every victim found, on its own map: the team signs
its messages (the peer reads them; its own, unsigned, are refused), and with the launcher's
``signed_maps`` a map is taken only when the team's world vouched for it with a signed
digest (``spectral_allocator.ros.map_digest``). An update from the mission's own source
keeps the record: test/node/test_coordinator_integrity.py.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import rclpy
from helpers import small_floor
from nav_msgs.msg import OccupancyGrid
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from spectral_allocator.core.keyring import unsealed
from spectral_allocator.ros.conversions import occupancy_msg_from_grid
from spectral_allocator.ros.mission_messages import (
    decode_progress,
    parse_mission_status,
    progress_msg,
)
from spectral_allocator.ros.qos import ALLOCATION_QOS, MAP_QOS, MISSION_STATUS_QOS, STATUS_QOS

RESOLUTION = 0.2
RUN_TIMEOUT_S = 240


def _body(msg: String) -> String:
    """What a sealed team message says (the seal signs, it does not hide)."""
    return String(data=unsealed(msg.data))


def test_updated_map_stray_progress_and_bogus_allocation_lose_no_victim(tmp_path, small_map, domain_id):
    domain = domain_id
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    argv = [sys.executable, "-m", "ppo_explorer.mission", "--robots", "3", "--map", str(small_map),
            "--victims", "4", "--seed", "2", "--policy", "greedy", "--time-scale", "8",
            "--speed", "1.0", "--out", str(tmp_path / "out")]
    launcher = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = Node("hostile_peer", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        statuses, explored_by_robot1 = [], []
        node.create_subscription(String, "/mission_status",
                                 lambda m: statuses.append(parse_mission_status(_body(m))),
                                 MISSION_STATUS_QOS)

        def on_progress(msg):
            progress = decode_progress(_body(msg))
            if progress.robot == "robot1":
                # Version 2 progress carries what is new since the last message: gathered here.
                seen = explored_by_robot1[0] if explored_by_robot1 else []
                seen += [i for i in progress.explored if i not in seen]
                explored_by_robot1[:] = [seen, progress.node, progress.map_id]

        node.create_subscription(String, "/progress", on_progress, STATUS_QOS)
        map_pub = node.create_publisher(OccupancyGrid, "/map", MAP_QOS)
        progress_pub = node.create_publisher(String, "/progress", STATUS_QOS)
        allocation_pub = node.create_publisher(String, "/allocation", ALLOCATION_QOS)

        deadline = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < deadline and launcher.poll() is None:
            executor.spin_once(timeout_sec=0.1)
            if statuses and statuses[-1]["coverage"] >= 0.3 and explored_by_robot1 \
                    and len(explored_by_robot1[0]) > 4:
                break
        assert launcher.poll() is None, "the mission ended before the peer acted"
        status = statuses[-1]
        first_epoch, map_id = status["epoch"], status["map_id"]

        # 1. An updated map: one map cell of obstacle where robot1 has been, not where it is.
        from spectral_allocator.core.occupancy_graph import GraphRecipe
        from spectral_allocator.ros.conversions import team_graph_from_msg

        grid = small_floor()
        graph, _ = team_graph_from_msg(occupancy_msg_from_grid(grid, RESOLUTION), GraphRecipe())
        explored, here, _ = explored_by_robot1
        spot = next(i for i in explored[:-3] if i != here)
        x, y = graph.positions[graph.index_of(spot)]
        grid[int(y / RESOLUTION), int(x / RESOLUTION)] = 100
        map_pub.publish(occupancy_msg_from_grid(grid, RESOLUTION, frame_id="map"))
        # 2. A stray robot claims every node; 3. a bogus allocation for a ghost team.
        progress_pub.publish(progress_msg("robot9", 1, first_epoch, map_id, 1.0, 0, 0, True,
                                          list(graph.node_ids)))
        allocation_pub.publish(String(data=json.dumps({
            "schema": "spectral_allocator/allocation", "version": 1, "map_id": map_id,
            "epoch": 2 ** 53, "robots": [{"name": "ghost", "capacity": 1.0}],
            "regions": {"ghost": list(graph.node_ids)}})))
        while time.monotonic() < deadline and launcher.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        output = launcher.stdout.read()
        code = launcher.wait(timeout=30)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        rclpy.shutdown(context=context)
    assert code == 0, output[-4000:]
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["success"] and report["victims_found"] == report["victims_total"] == 4
    # The stranger's map was refused by the coordinator and every agent: the mission's map.
    final = statuses[-1]
    assert final["map_id"] == map_id and final["epoch"] >= first_epoch
    logs = tmp_path / "out" / "logs"
    for name in ("coordinator", "robot1", "robot2", "robot3"):
        assert "map refused (1 so far)" in (logs / f"{name}.log").read_text(), name
    assert final["epoch"] < 2 ** 53 and {r for r in final["robots"]} == {"robot1", "robot2", "robot3"}
    assert sorted(v["victim_id"] for v in final["victims"]) == [0, 1, 2, 3]
    assert np.isclose(final["coverage"], 1.0)
