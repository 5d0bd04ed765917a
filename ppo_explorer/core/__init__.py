"""The explorer's pure core: the exploration engine, the policy's feature contract, the
PPO policy, baselines, the agent's decision logic, the simulated world, instances, the
lower bound and the offline planner. numpy/torch only; nothing here imports rclpy."""
