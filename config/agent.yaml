# Parameters of the agent node (ppo_explorer agent), every one at its default.
# Made by `python -m ppo_explorer.param_files` from the node's parameter table
# (ppo_explorer/nodes/agent.py); edit a copy, or change the table and run that command again.
# Use: ros2 run ppo_explorer agent --ros-args --params-file agent.yaml [-p NAME:=VALUE ...]
# The node is explorer_agent, one per robot in the robot's namespace (/**/ matches any).
/**/explorer_agent:
  ros__parameters:
    # robot_id is not set here: its default is the namespace's last part (else 'robot1'), one per robot; set it with -p robot_id:=NAME
    # exported policy (.pt/.pt2); '' = the shipped policy (unknown_map: 'frontier'); 'greedy' = nearest unexplored node, 'planner' = follow the region's coverage tour, 'frontier' = the region's frontier node of best gain per cost (no policy file)
    policy_path: ""
    # hex SHA-256 the policy file must have; '' = no pin
    policy_sha256: ""
    # robot speed in m/s (the local model's features); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    speed: 0.5
    # a goal is reached within this distance (m); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    goal_tolerance: 0.25
    # a goal not reached within max(goal_timeout_min, this x path length / speed) s is given up and its node marked unreachable (factor >= 1); range 1 .. 1e+09 (no upper limit)
    goal_timeout_slack: 3.0
    # the least time a goal gets (s of the pose clock); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    goal_timeout_min: 20.0
    # graph cell side (m), a multiple of the map resolution; 0 = chosen from the map: the largest cell keeping every traversable point within sensor_radius of a node (same rule, same value, on every node); range 0 .. 1e+09 (no upper limit)
    cell_size: 0.0
    # a map cell is traversable when it is at least this far (m) from every occupied or unknown cell (Nav2's inscribed radius); range 0 .. 1e+09 (no upper limit)
    robot_radius: 0.2
    # victim detection radius (m): the default cell_size keeps every point of the map this close to a node (the world's sensor_radius); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    sensor_radius: 1.0
    # frame of the map, poses and goals
    frame_id: "map"
    # maps with more graph nodes are refused; range 1 .. 2147483647 (no upper limit)
    max_nodes: 2000000
    # occupancy grids with more cells (width x height) are refused before any array is made; range 1 .. 2147483647 (no upper limit)
    max_cells: 64000000
    # progress publishing period (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    progress_period: 0.25
    # a progress message carries the robot's whole explored and unreachable sets (bitsets) this often (wall s); the others carry what is new since the previous one; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    snapshot_period: 2.0
    # heartbeat period (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    heartbeat_period: 0.5
    # victim reports are resent this often until acknowledged (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    report_period: 1.0
    # an allocation from another coordinator_id than the one followed is taken only after this long without word from it (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    coordinator_timeout: 10.0
    # the fastest a teammate moves (m/s): its progress claiming nodes farther is refused; 0 = 4 x speed; range 0 .. 1e+09 (no upper limit)
    max_peer_speed: 0.0
    # the building is not known beforehand: /map is the team map growing as the robots see (-1 unknown); the agent keeps the last maps and works on its allocation's, its candidates that map's frontier nodes (needs cell_size > 0)
    unknown_map: false
    # the robots' range sensor range (m): a feature of a frontier policy (unknown_map), as the world's sensor_range; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    sensor_range: 4.0
    # where the teammates' explored nodes and positions come from: 'progress' (every teammate's /progress stream) or 'coverage' (the coordinator's digest only: one latched message per coverage_period instead of N-1 streams; docs/SCALING.md)
    peer_source: "progress"
    # take a detector's victims on victim_points_topic (an unsigned input: on only where a detector runs; the fleet command turns it on)
    victim_detector: false
    # victim_detector: a detected point within this of one already reported is the same victim (m; the detector's position noise); range 0 .. 1e+09 (no upper limit)
    victim_merge_radius: 1.0
    # where the robot's pose comes from: 'topic' (pose_topic, of pose_type) or 'tf' (frame_id -> base_frame looked up at 10 Hz; needs tf2_ros)
    pose_source: "topic"
    # pose_source 'tf': the robot's frame (in its namespace's tf tree)
    base_frame: "base_link"
    # answer the simulated world's lockstep clock: after deciding on each pose, publish its time and the goals sent on lockstep_topic (the mission launcher sets it with its lockstep clock; no use on real robots)
    lockstep: false
    # folder of the mission keyring (keyring.json and this node's KEY_NAME.key, python -m spectral_allocator.keyring): team messages are signed and only the team's are believed; '' = unsigned, anyone on the ROS domain can forge them
    keyring: ""
    # this node's member name in the keyring; '' = the node's own (robot id, coordinator, world)
    key_name: ""
    # take a /map only once the team's world has vouched for it with a signed digest on /map_digest (needs keyring; a map of anyone else is refused)
    signed_maps: false
    # std_msgs/String JSON allocation (subscribed, latched)
    allocation_topic: "/allocation"
    # nav_msgs/OccupancyGrid (subscribed, latched)
    map_topic: "/map"
    # std_msgs/String JSON map graph (subscribed, latched)
    map_graph_topic: "/map_graph"
    # this robot's pose in the map frame (subscribed; type: pose_type)
    pose_topic: "pose"
    # message type on pose_topic: 'pose_stamped' (geometry_msgs/PoseStamped; slam_toolbox's pose), 'pose_with_covariance' (geometry_msgs/PoseWithCovarianceStamped, AMCL's amcl_pose) or 'odometry' (nav_msgs/Odometry in the map frame, robot_localization's odometry/filtered)
    pose_type: "pose_stamped"
    # geometry_msgs/PoseStamped next goal (published)
    goal_topic: "goal_pose"
    # nav_msgs/Path route to the current goal, for RViz (published)
    plan_topic: "plan"
    # nav_msgs/Path coverage route followed: to the goal, then the tour's nodes still to do (published; not by greedy agents)
    tour_topic: "tour"
    # std_msgs/String JSON sensor detections (subscribed)
    detections_topic: "detections"
    # std_msgs/String JSON progress (published, subscribed)
    progress_topic: "/progress"
    # std_msgs/String JSON heartbeat (published)
    heartbeat_topic: "/heartbeat"
    # std_msgs/String JSON victim reports (published)
    reports_topic: "/victim_reports"
    # std_msgs/String JSON acknowledgements (subscribed)
    acks_topic: "/victim_acks"
    # std_msgs/String JSON mission status (subscribed, latched)
    status_topic: "/mission_status"
    # action_msgs/GoalStatusArray of Nav2's NavigateToPose server (subscribed): a goal it aborted or another client canceled is given up at once, one it succeeded is reached; '' = goal timeouts only
    nav_status_topic: "navigate_to_pose/_action/status"
    # geometry_msgs/PointStamped victims of a detector in the map frame (subscribed with victim_detector), reported as the world's detections are
    victim_points_topic: "victim_points"
    # std_msgs/String JSON answers to the world's lockstep clock (published with lockstep)
    lockstep_topic: "/lockstep"
    # std_msgs/String JSON team coverage digest (subscribed with peer_source 'coverage', latched)
    coverage_topic: "/coverage"
