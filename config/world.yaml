# Parameters of the world node (ppo_explorer world), every one at its default.
# Made by `python -m ppo_explorer.param_files` from the node's parameter table
# (ppo_explorer/nodes/world.py); edit a copy, or change the table and run that command again.
# Use: ros2 run ppo_explorer world --ros-args --params-file world.yaml [-p NAME:=VALUE ...]
/**/world:
  ros__parameters:
    # robot names (= namespaces)
    robots: ["robot1", "robot2", "robot3", "robot4"]
    # map_server YAML; '' = the shipped office map; 'floor_plan:W:H:SEED' = a generated W x H m floor plan
    map_file: ""
    # graph cell side (m), a multiple of the map resolution; 0 = chosen from the map: the largest cell keeping every traversable point within sensor_radius of a node (same rule, same value, on every node); range 0 .. 1e+09 (no upper limit)
    cell_size: 0.0
    # a map cell is traversable when it is at least this far (m) from every occupied or unknown cell (Nav2's inscribed radius); range 0 .. 1e+09 (no upper limit)
    robot_radius: 0.2
    # map images or generated plans with more cells are refused before they are decoded or made; range 1 .. 2147483647 (no upper limit)
    max_cells: 64000000
    # flattened x, y start positions (m); [] = spread, seeded
    starts: []
    # m/s per robot; [] = speed for all
    speeds: []
    # robot speed in m/s when speeds is []; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    speed: 0.5
    # number of hidden victims; range 0 .. 2147483647 (no upper limit)
    victims: 5
    # flattened x, y victim positions (m); [] = hide victims at random nodes (seeded)
    victim_positions: []
    # seed of the victims and of the default starts; range 0 .. 2147483647 (no upper limit)
    seed: 0
    # where hidden victims are likely: 'uniform' (every reachable node alike) or 'rooms' (a node in a room-like place, by the shape of the map, victim_room_weight times as likely as one in a corridor)
    victim_prior: "uniform"
    # victim_prior 'rooms': how many times as likely a victim is at a room node as at a corridor node; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    victim_room_weight: 5.0
    # victim detection radius around an explored node (m; not with unknown_map: victims are seen by the range sensor); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    sensor_radius: 1.0
    # a building nobody has mapped: /map is the team map the robots' range sensors fill (the true map is never published), a victim is seen within sensor_range in line of sight, robots drive through observed space, /world_truth's coverage is the observed share of the reachable free area
    unknown_map: false
    # range of each robot's 360-degree range sensor (m): its scans and, with unknown_map, what it observes; range 0.1 .. 30
    sensor_range: 4.0
    # unknown_map: the team map is published at most once per this (wall s), and only when it changed; range 0 .. 1e+09 (no upper limit)
    map_period: 1.0
    # each robot's scan rate (wall Hz); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    scan_rate_hz: 5.0
    # a node within this of a robot's pose is explored (m): the agents' goal_tolerance, so the world never counts less than they do; range 0 .. 1e+09 (no upper limit)
    explore_radius: 0.25
    # graph node ids no robot can enter (a fault: goals there are never reached); never a start
    blocked_nodes: []
    # simulated seconds per wall second (lockstep: at most); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    time_scale: 10.0
    # simulation timer rate (wall Hz); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    rate_hz: 50.0
    # 'lockstep': simulated time advances a step (time_scale / rate_hz s) only when every live agent has answered the newest poses on /lockstep, so results do not depend on the machine's load; 'wall': by the wall time elapsed times time_scale
    clock: "lockstep"
    # lockstep: a step waits at most this long (wall s) for the agents' answers, and an agent silent this long is not waited for; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    lockstep_timeout: 2.0
    # start the clock once every robot has sent a goal
    wait_for_goals: true
    # wait_for_goals: the clock starts anyway this long (wall s) after the first robot's goal (a robot that died before its first goal must not hold the team's clock); 0 = wait for every robot; range 0 .. 1e+09 (no upper limit)
    goal_wait_timeout: 20.0
    # frame of the map and the poses
    frame_id: "map"
    # nav_msgs/OccupancyGrid (published, latched)
    map_topic: "/map"
    # per-robot geometry_msgs/PoseStamped goal (subscribed)
    goal_topic: "goal_pose"
    # per-robot pose (published, of pose_type)
    pose_topic: "pose"
    # the poses as: 'pose_stamped' (geometry_msgs/PoseStamped, every tick), 'pose_with_covariance' (as AMCL's amcl_pose: at the start, then only after 0.25 m or 0.2 rad of motion) or 'odometry' (nav_msgs/Odometry in the map frame, every tick)
    pose_type: "pose_stamped"
    # per-robot action_msgs/GoalStatusArray of each goal taken, as Nav2's NavigateToPose server (published, latched); '' = none
    nav_status_topic: "navigate_to_pose/_action/status"
    # a goal the robot cannot reach is ABORTED this long (simulated s) after it was taken, as a planner that finds no path; range 0 .. 1e+09 (no upper limit)
    nav_abort_delay: 1.0
    # per-robot std_msgs/String JSON detections (published)
    detections_topic: "detections"
    # per-robot sensor_msgs/LaserScan range scan (published)
    scan_topic: "scan"
    # std_msgs/String JSON ground truth (published, latched)
    truth_topic: "/world_truth"
    # std_msgs/String JSON agents' answers to the lockstep clock (subscribed)
    lockstep_topic: "/lockstep"
    # folder of the mission keyring (keyring.json and this node's KEY_NAME.key, python -m spectral_allocator.keyring): team messages are signed and only the team's are believed; '' = unsigned, anyone on the ROS domain can forge them
    keyring: ""
    # this node's member name in the keyring; '' = the node's own (robot id, coordinator, world)
    key_name: ""
