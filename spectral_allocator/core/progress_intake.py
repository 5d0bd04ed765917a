"""A robot's progress message read against the mission, without ROS: what it claims.

:func:`read_progress` checks a decoded progress message (a ``Progress`` of
:mod:`spectral_allocator.ros.mission_messages`) against the mission's map, the robot's
last accepted message and what the robot can have reached (:mod:`.progress_checks`),
and returns what it newly claims as a :class:`ProgressClaim`. It changes nothing: the
tracker applies a claim, so a refused message changes nothing (its seq included).
Refusals are typed (:mod:`.mission_errors`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectral_allocator.core.coverage import Coverage
from spectral_allocator.core.mission_errors import Implausible, MissionRefusal, OffMap, Stale
from spectral_allocator.core.progress_checks import MotionLimits, MotionRef, motion_refusal
from spectral_allocator.core.progress_stream import decode_nodes
from spectral_allocator.core.roster import RobotTrack


@dataclass(frozen=True)
class ProgressClaim:
    """What one accepted progress message adds (node indices of the mission's graph)."""

    fresh: np.ndarray            # newly explored nodes (recovered ones of a snapshot included)
    fresh_given_up: np.ndarray   # nodes this robot newly gave up
    here: int | None             # the robot's node
    listed: int                  # explored nodes the message lists
    behind: bool                 # its stream lost a message since its last snapshot
    gap_ref: MotionRef | None    # where it was before the loss, while behind


def _indices(graph, progress) -> tuple[np.ndarray, np.ndarray]:
    """(explored, unreachable) node lists of ``progress`` as indices; ``OffMap`` for unknown ids."""
    lists = {}
    for field in ("explored", "unreachable"):
        try:
            lists[field] = np.array([graph.index_of(i) for i in getattr(progress, field)], dtype=np.int64)
        except (KeyError, TypeError) as error:
            raise OffMap(f"{field}: node {error} is not in the map") from None
    for field in ("node", "goal"):
        node = getattr(progress, field)
        if node is not None and not graph.has_node(node):
            raise OffMap(f"{field}: {node!r} is not in the map")
    return lists["explored"], lists["unreachable"]


def _snapshot(progress, coverage: Coverage, fresh, given_up) -> tuple[np.ndarray, np.ndarray]:
    """(recovered explored nodes, given-up nodes with the snapshot's) of a message's snapshot."""
    snapshot = progress.snapshot
    if snapshot is None:
        return np.empty(0, dtype=np.int64), given_up
    try:
        seen = {field: decode_nodes(getattr(snapshot, field), coverage.graph.num_nodes, f"snapshot.{field}")
                for field in ("explored", "unreachable")}
    except ValueError as error:
        raise MissionRefusal(str(error)) from None
    recovered = np.setdiff1d(np.flatnonzero(seen["explored"] & ~coverage.explored), fresh)
    return recovered, np.union1d(given_up, np.flatnonzero(seen["unreachable"]))


def read_progress(progress, track: RobotTrack, coverage: Coverage, *, map_id: str,
                  limits: MotionLimits | None, now_s: float | None) -> ProgressClaim:
    """What ``progress`` of the robot of ``track``, heard at wall ``now_s``, newly claims.

    Raises :class:`~.mission_errors.OffMap` for another map or an unknown node,
    :class:`~.mission_errors.Stale` for a seq not newer than the last,
    :class:`~.mission_errors.Implausible` for newly claimed nodes the robot cannot have
    reached (checked only with ``limits`` and ``now_s``).
    """
    name, graph = progress.robot, coverage.graph
    if progress.map_id != map_id:
        raise OffMap(f"map_id: {progress.map_id} is not the mission's map {map_id}")
    if progress.seq <= track.seq:
        raise Stale(f"seq: {progress.seq} not newer than {track.seq} (old or duplicate)")
    nodes, given_up = _indices(graph, progress)
    fresh = np.unique(nodes[~coverage.explored[nodes]]) if nodes.size else nodes
    here = None if progress.node is None else graph.index_of(progress.node)
    # A skipped seq, or a first message heard after others were sent (a restarted
    # coordinator): what came before arrives with the next snapshot.
    gap = progress.seq > track.seq + 1 and (track.seq >= 0 or progress.seq > 1)
    behind, gap_ref = track.behind or gap, track.gap_ref if track.behind else track.ref
    recovered, given_up = _snapshot(progress, coverage, fresh, given_up)
    fresh_given_up = coverage.give_ups.fresh(name, given_up)
    if limits is not None and now_s is not None:
        claimed = fresh if here is None else np.append(fresh, here)
        reason = motion_refusal(graph.positions[claimed], track.ref, progress.time_s, now_s, limits)
        if reason is None and recovered.size:
            # What the lost messages held was explored after the last message before
            # the loss: bounded from there, not from the newest message.
            reason = motion_refusal(graph.positions[recovered], gap_ref if behind else track.ref,
                                    progress.time_s, now_s, limits)
        if reason is not None:
            raise Implausible(f"progress of {name}: {reason}")
    fresh = np.union1d(fresh, recovered) if recovered.size else fresh
    if progress.snapshot is not None:
        behind, gap_ref = False, None
    return ProgressClaim(fresh, fresh_given_up, here, int(nodes.size), behind,
                         gap_ref if behind else None)


__all__ = ["ProgressClaim", "read_progress"]
