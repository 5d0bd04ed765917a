<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypelevel="1"?>
<package format="3">
  <name>spectral_allocator</name>
  <version>0.1.0</version>
  <description>
    Search-and-rescue robot teams: spectral partitioning of a map graph into one region
    per robot (the `coordinator` node) and a PPO exploration policy that drives each
    robot through its region (the `agent` node of the `ppo_explorer` Python package,
    installed by this same package and registered under its own name in the ament index).
  </description>
  <maintainer email="spectral-allocator-maintainers@users.noreply.github.com">spectral_allocator maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every ROS package and Python module the code imports, as rosdep keys
       (test/unit/test_package_manifest.py parses the imports of both Python packages
       and of the tests and fails on one that is not listed here). Python versions are
       pinned in setup.py, which is what pip installs from. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- config_dir(): the installed params files (share/spectral_allocator/config) -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <!-- Debian package names; where rosdistro has no key for them, pip installs them
       from setup.py. -->
  <exec_depend>python3-pyamg</exec_depend>
  <exec_depend>python3-orjson</exec_depend>
  <!-- the mission messages' typed JSON: each declared once, decoded and validated in one
       pass (pip: msgspec). -->
  <exec_depend>python3-msgspec</exec_depend>
  <!-- mission.py with the record option: rosbag2 bags written without rosbag2 (pip: rosbags). -->
  <exec_depend>python3-rosbags</exec_depend>
  <!-- the offline planner's large-region paths (pip: fast-tsp). -->
  <exec_depend>python3-fast-tsp</exec_depend>
  <!-- the mission keyring: Ed25519 signatures of the team's messages (pip: cryptography). -->
  <exec_depend>python3-cryptography</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- The tests run the benchmarks' smoke mode, which compares with these peers. -->
  <test_depend>python3-sklearn</test_depend>
  <test_depend>python3-pymetis</test_depend>
  <!-- train.py with the tensorboard option is optional (setup.py's "tensorboard" extra); its test reads
       the event files back with tensorboard. -->
  <test_depend>python3-tensorboard</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
