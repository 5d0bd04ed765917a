"""Victim positions from a detector that sees the same victim again and again, with noise:
a point within ``radius`` of one already taken is that victim (no ROS).

The first sighting of a victim is kept, later ones near it are dropped; two victims
closer than ``radius`` are taken for one, so the radius is a detector's noise, not a
room's size.
"""

from __future__ import annotations

import math

import numpy as np

#: Default merge radius (m): a person detector's position noise at a few metres.
DEFAULT_MERGE_RADIUS_M = 1.0


class PointMerger:
    """The points taken so far; :meth:`new` says whether a point is a victim not seen yet."""

    def __init__(self, radius: float = DEFAULT_MERGE_RADIUS_M):
        if not (math.isfinite(radius) and radius >= 0):
            raise ValueError(f"merge radius: {radius} must be a finite length >= 0 (m)")
        self.radius = float(radius)
        self.points = np.empty((0, 2))

    def new(self, x: float, y: float) -> bool:
        """Whether (``x``, ``y``) (m) lies farther than the radius from every point taken;
        if so it is taken."""
        if self.points.size and np.hypot(*(self.points - (x, y)).T).min() <= self.radius:
            return False
        self.points = np.vstack([self.points, (x, y)])
        return True
