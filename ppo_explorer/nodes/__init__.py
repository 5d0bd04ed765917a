"""ROS nodes of the explorer: the ``agent`` and ``world`` executables."""
