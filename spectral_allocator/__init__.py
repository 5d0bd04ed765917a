"""Spectral partitioning of map graphs and the ``coordinator`` ROS node that allocates regions to robots."""
