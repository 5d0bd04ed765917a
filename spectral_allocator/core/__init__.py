"""The allocator's pure core: map graphs, generators, spectral partitioning, balance,
reallocation and the mission's bookkeeping. numpy/scipy only; nothing here imports rclpy."""
