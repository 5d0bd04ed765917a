"""ROS nodes of the allocator: the ``coordinator`` executable."""
