"""Graph exploration engine, PPO exploration policy and the per-robot ``agent`` ROS node."""
