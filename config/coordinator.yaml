# Parameters of the coordinator node (spectral_allocator coordinator), every one at its default.
# Made by `python -m ppo_explorer.param_files` from the node's parameter table
# (spectral_allocator/nodes/coordinator_parameters.py); edit a copy, or change the table and run that command again.
# Use: ros2 run spectral_allocator coordinator --ros-args --params-file coordinator.yaml [-p NAME:=VALUE ...]
/**/coordinator:
  ros__parameters:
    # robot names (their namespaces), unique
    robots: ["robot1", "robot2", "robot3"]
    # relative work rate per robot, > 0; [] means 1.0 each
    capacities: []
    # start positions as flattened x, y pairs in metres in the map frame; [] means none
    starts: []
    # each region must contain its robot's start (needs starts)
    start_in_region: false
    # graph cell side (m), a multiple of the map resolution; 0 = chosen from the map: the largest cell keeping every traversable point within sensor_radius of a node (same rule, same value, on every node); range 0 .. 1e+09 (no upper limit)
    cell_size: 0.0
    # a map cell is traversable when it is at least this far (m) from every occupied or unknown cell (Nav2's inscribed radius); range 0 .. 1e+09 (no upper limit)
    robot_radius: 0.2
    # victim detection radius (m): the default cell_size keeps every point of the map this close to a node (the world's sensor_radius); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    sensor_radius: 1.0
    # grid neighbourhood, 4 or 8; range 4 .. 8 step 4
    connectivity: 8
    # cells with occupancy >= this are walls (0..100); range 1 .. 100
    occupied_thresh: 65
    # cells with 0 <= occupancy <= this are free (< occupied_thresh); range 0 .. 99
    free_thresh: 25
    # how unknown and in-between cells count: occupied or free
    unknown_as: "occupied"
    # seed of the eigensolver and k-means: same seed, same allocation; range 0 .. 2147483647 (no upper limit)
    seed: 0
    # maps with more graph nodes are refused; range 1 .. 2147483647 (no upper limit)
    max_nodes: 2000000
    # occupancy grids with more cells (width x height) are refused before any array is made; range 1 .. 2147483647 (no upper limit)
    max_cells: 64000000
    # allowed relative deviation of a region's workload from its target, in (0, 1); range 1e-06 .. 0.999999 (that is > 0)
    balance_tolerance: 0.03
    # wall seconds the cut-aware refinement of a map's allocation may take (it keeps the best border found by then, connected and balanced); 0 = no refinement; range 0 .. 1e+09 (no upper limit)
    refine_budget: 2.0
    # seconds after a map's arrival by which its allocation is to be published: the refinement stops early enough to leave the messages their time (about 4 us a node), whatever refine_budget has left; graph, clustering and balance are not cut short; 0 = no deadline; range 0 .. 1e+09 (no upper limit)
    allocation_deadline: 2.5
    # what regions balance: nodes (workload proportional to capacities) or time (each robot's travel from its start into its region plus its tour, over its capacity taken as its relative speed; needs starts)
    balance_by: "nodes"
    # the building is not known beforehand: /map is the team map growing as the robots see (-1 unknown); each map taken is re-partitioned by its frontier work (needs cell_size > 0 and starts)
    unknown_map: false
    # unknown_map: at most one growing map re-partitioned per this many wall s; the newest map waiting is taken when due; range 0 .. 1e+09 (no upper limit)
    repartition_min_interval: 3.0
    # with starts []: a map that comes before every robot's first pose (/R/pose_topic) waits for them, at most start_pose_timeout, and the regions are matched to where the robots stand
    start_from_poses: true
    # start_from_poses: the longest a map waits for the robots' first poses (wall s); then robots without one get no start; range 0 .. 1e+09 (no upper limit)
    start_pose_timeout: 10.0
    # start_from_poses: what the robots' pose topics carry: 'pose_stamped', 'pose_with_covariance' (AMCL's amcl_pose) or 'odometry' (nav_msgs/Odometry in the map frame)
    pose_type: "pose_stamped"
    # start_from_poses: the frame the robots' poses must be in
    frame_id: "map"
    # re-partition the unexplored remainder when a robot finishes early
    reallocate: true
    # remainder: re-partition every unexplored node among the robots; donor: split the most loaded robot's remainder with the finished one
    reallocation_mode: "donor"
    # no reallocation when fewer nodes are unexplored (a re-partition of a few scattered nodes costs more travel than it saves); range 0 .. 2147483647 (no upper limit)
    reallocate_min_nodes: 20
    # reports without victim id closer than this (m) are one victim; range 0 .. 1e+09 (no upper limit)
    victim_merge_radius: 1.0
    # mission_status publishing period (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    status_period: 0.5
    # the team coverage digest (coverage) and coverage_grid are published this often (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    coverage_period: 1.0
    # a robot whose heartbeat is silent this long (wall s) is lost: its unexplored nodes go to the others (new epoch); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    heartbeat_timeout: 3.0
    # a robot of the allocation never heard this long (wall s) after the mission's first allocation is lost like a silent one; 0 = never; range 0 .. 1e+09 (no upper limit)
    join_timeout: 60.0
    # robot names whose progress, heartbeats and victim reports are accepted; [] = robots
    allowed_robots: []
    # directory of the mission store (SQLite, WAL): a restarted coordinator resumes the mission found there; '' = no persistence
    state_dir: ""
    # progress claiming nodes farther than max_robot_speed (m/s, simulated) x elapsed + progress_tolerance from the robot's last position is refused; range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    max_robot_speed: 2.0
    # simulated s per wall s at most: bounds the elapsed time of that check (a forged time_s cannot buy distance); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    max_time_scale: 100.0
    # slack (m) of the motion check: sensor footprint, cell size, pose noise; range 0 .. 1e+09 (no upper limit)
    progress_tolerance: 2.0
    # a robot that heartbeats but neither explores, moves nor finishes for this long (wall s) is stalled: its region goes to the others; 0 = never; range 0 .. 1e+09 (no upper limit)
    stall_timeout: 30.0
    # at most one reallocation per this many wall s; triggers meanwhile are coalesced into the next one; range 0 .. 1e+09 (no upper limit)
    reallocation_min_interval: 0.5
    # a standby coordinator takes over when the active one is silent this long (wall s); range 1e-06 .. 1e+09 (that is > 0, no upper limit)
    takeover_timeout: 3.0
    # a new coordinator publishes nothing for this long (wall s, at most takeover_timeout) while it listens for a running one; range 0 .. 1e+09 (no upper limit)
    listen_period: 1.0
    # this coordinator's id in allocations and mission_status; '' = the one in the store, else a random one (kept in the store)
    coordinator_id: ""
    # folder of the mission keyring (keyring.json and this node's KEY_NAME.key, python -m spectral_allocator.keyring): team messages are signed and only the team's are believed; '' = unsigned, anyone on the ROS domain can forge them
    keyring: ""
    # this node's member name in the keyring; '' = the node's own (robot id, coordinator, world)
    key_name: ""
    # take a /map only once the team's world has vouched for it with a signed digest on /map_digest (needs keyring; a map of anyone else is refused)
    signed_maps: false
    # nav_msgs/OccupancyGrid to allocate
    map_topic: "map"
    # std_msgs/String JSON map graph to allocate
    map_graph_topic: "map_graph"
    # std_msgs/String JSON allocation (published, latched)
    allocation_topic: "allocation"
    # visualization_msgs/MarkerArray (published, latched)
    markers_topic: "allocation_markers"
    # std_msgs/String JSON agent progress (subscribed)
    progress_topic: "progress"
    # std_msgs/String JSON agent heartbeats (subscribed)
    heartbeat_topic: "heartbeat"
    # std_msgs/String JSON victim reports (subscribed)
    reports_topic: "victim_reports"
    # std_msgs/String JSON acknowledgements (published)
    acks_topic: "victim_acks"
    # std_msgs/String JSON mission status (published, latched)
    status_topic: "mission_status"
    # visualization_msgs/MarkerArray victims (published)
    victim_markers_topic: "victim_markers"
    # std_msgs/String JSON team coverage digest (published, latched)
    coverage_topic: "coverage"
    # start_from_poses: each robot's pose, /R/pose_topic (subscribed while starts is [])
    pose_topic: "pose"
    # nav_msgs/OccupancyGrid regions overlay (published, latched)
    region_grid_topic: "allocation_grid"
    # nav_msgs/OccupancyGrid coverage overlay (published, latched)
    coverage_grid_topic: "coverage_grid"
    # configure and activate at start (false: wait for a lifecycle manager's change_state, e.g. nav2_lifecycle_manager or the mission launcher)
    autostart: true
