"""The coordinator's views of the mission for agents and RViz, published off the critical path.

A collaborator of :class:`~spectral_allocator.nodes.coordinator.Coordinator` that owns
its publishers and timers and reads the mission from the core:

* ``coverage`` (std_msgs/String JSON, ``COVERAGE_QOS``, every ``coverage_period`` s): the
  team coverage digest (:func:`~spectral_allocator.ros.mission_messages.coverage_msg`):
  the explored and unreachable nodes of the whole team as two bitsets, and each
  robot's node, goal, done flag and state. Agents with ``peer_source: coverage`` take
  their teammates from it instead of from N-1 ``/progress`` streams (docs/SCALING.md).
* ``allocation_grid`` (nav_msgs/OccupancyGrid, ``OVERLAY_QOS``): the regions on the
  map's grid, one value per region (:mod:`spectral_allocator.core.overlays`); with
  ``allocation_markers`` it is published by a timer after each allocation, not in
  the callback that publishes the allocation (markers of a 10^5-node map take tenths
  of a second to build), at most every ``VIEWS_MIN_INTERVAL_S``.
* ``coverage_grid`` (nav_msgs/OccupancyGrid): explored / unreachable / open cells,
  with every ``COVERAGE_GRID_EVERY``-th digest while it has subscribers. Both grids
  are drawn at about the graph's cell size (``OVERLAY_CELLS_PER_NODE``). The grids
  need a graph built from an occupancy grid; a map graph given as JSON has none and
  gets the markers only.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

from nav_msgs.msg import OccupancyGrid
from visualization_msgs.msg import MarkerArray

from spectral_allocator.core.progress_stream import encode_nodes
from spectral_allocator.ros import topics
from spectral_allocator.ros.conversions import coverage_grid_msg, region_grid_msg, region_markers
from spectral_allocator.ros.mission_messages import coverage_msg

#: Wall seconds between a new allocation and its markers and region grid at least, and
#: between two publications of them at least (reallocations in between are coalesced:
#: 64 robots finishing in turn make an epoch every few seconds, and the markers of a
#: 10^5-node map take a tenth of a second to build).
VIEWS_DELAY_S = 0.1
VIEWS_MIN_INTERVAL_S = 2.0
#: ``coverage_grid`` goes out with every this many digests, and only while someone
#: subscribes: a map-sized grid each second would outweigh every other topic.
COVERAGE_GRID_EVERY = 5
#: Overlay cells per graph node at most: the overlays are drawn about at the graph's
#: cell size, not the map's (a 0.05 m map of a 10^5-node graph has 2 x 10^6 cells).
OVERLAY_CELLS_PER_NODE = 4


class Views:
    """The coverage digest and the RViz views (see the module docstring) of ``core``'s mission.

    ``node`` makes the publishers and timers; ``topic(name)`` gives a topic parameter.
    """

    def __init__(self, node, core, topic, coverage_period_s: float):
        self.core = core
        self._marker_pub = node.create_publisher(MarkerArray, topic("markers_topic"),
                                                 topics.ALLOCATION_MARKERS.profile)
        self._coverage_pub = node.signing.publisher(node, topics.COVERAGE, topic("coverage_topic"))
        self._region_grid_pub = node.create_publisher(OccupancyGrid, topic("region_grid_topic"),
                                                      topics.ALLOCATION_GRID.profile)
        self._coverage_grid_pub = node.create_publisher(
            OccupancyGrid, topic("coverage_grid_topic"), topics.COVERAGE_GRID.profile)
        self._coverage_seq = 0
        self._due: tuple | None = None       # (graph, labels, robots, markers or None)
        self._at = -math.inf                  # monotonic s of the last publication
        node.create_timer(coverage_period_s, self.publish_coverage)
        node.create_timer(VIEWS_DELAY_S, self.publish_views)

    def schedule(self, graph, labels, robots, markers=None) -> None:
        """Markers and region grid of this allocation, at the views timer's next tick."""
        self._due = (graph, labels.copy(), robots, markers)

    def publish_views(self) -> None:
        if self._due is None or not self.core.active:
            return
        if time.monotonic() - self._at < VIEWS_MIN_INTERVAL_S:
            return      # coalesced: the newest allocation's views go out at the next tick after
        due, self._due = self._due, None
        self._at = time.monotonic()
        graph, labels, robots, markers = due
        if markers is None:
            # Stamp 0: RViz draws the markers with the latest transform of their frame.
            markers = region_markers(graph, SimpleNamespace(labels=labels, robots=robots),
                                     graph.frame_id, stamp=None)
        self._marker_pub.publish(markers)
        if graph.layout is not None:
            self._region_grid_pub.publish(region_grid_msg(
                graph, labels, max_cells=OVERLAY_CELLS_PER_NODE * graph.num_nodes))

    def publish_coverage(self) -> None:
        tracker = self.core.tracker
        if tracker is None or not self.core.active:
            return
        self._coverage_seq += 1
        robots = {name: {"node": track.node, "goal": track.goal, "done": track.done_epoch == tracker.epoch,
                         "state": track.state} for name, track in tracker.robots.items()}
        self._coverage_pub.publish(coverage_msg(
            self.core.coordinator_id, self._coverage_seq, tracker.epoch, tracker.map_id, tracker.time_s,
            encode_nodes(tracker.explored), encode_nodes(tracker.given_up & ~tracker.explored), robots))
        graph = tracker.graph
        if (graph.layout is not None and self._coverage_seq % COVERAGE_GRID_EVERY == 1
                and self._coverage_grid_pub.get_subscription_count()):
            self._coverage_grid_pub.publish(coverage_grid_msg(
                graph, tracker.explored, tracker.unreachable,
                max_cells=OVERLAY_CELLS_PER_NODE * graph.num_nodes))


__all__ = ["COVERAGE_GRID_EVERY", "OVERLAY_CELLS_PER_NODE", "VIEWS_DELAY_S", "VIEWS_MIN_INTERVAL_S", "Views"]
