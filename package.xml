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
       (test/unit/test_package_manifest.py parses the imports of both Python packages, of
       the launch files and of the tests and fails on one that is not listed here). Every
       key below is one that rosdep resolves on Jazzy: test/data/rosdep_keys.txt holds the
       keys read from ros/rosdistro, and the test fails on a key missing from it. Python
       version ranges are in setup.py. -->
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
  <!-- Nav2's NavigateToPose status (the agent follows it, the world publishes it) -->
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <!-- the agent's pose_source tf (imported only then) -->
  <exec_depend>tf2_ros</exec_depend>
  <!-- launch/fleet.launch.py: ros2 launch spectral_allocator fleet.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- The agent loads a TorchScript policy: any torch >= 2.1, the robot computer's own
       build included (setup.py's range). -->
  <exec_depend>python3-torch</exec_depend>
  <!-- allocation.json written from numpy arrays (rosdep installs it with pip on Ubuntu). -->
  <exec_depend>python3-orjson</exec_depend>
  <!-- the mission keyring: Ed25519 signatures of the team's messages. -->
  <exec_depend>python3-cryptography</exec_depend>
  <!-- mission.py with the record option: rosbag2 bags written without rosbag2 (rosdep
       installs it with pip). -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- No rosdep key exists for these Python distributions, so they cannot be depends here
       (rosdep install fails on an unknown key): pip installs them, at setup.py's ranges
       (setup.py PIP_ONLY; docs/DEPLOYMENT.md, "Installing on a Jazzy machine").
       pip-only runtime: pyamg msgspec fast-tsp
       pip-only test: pymetis
  -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- The packaging tests: setup.py's requirements against requirements-lock.txt. -->
  <test_depend>python3-packaging</test_depend>
  <test_depend>python3-setuptools</test_depend>
  <!-- The tests run the benchmarks' smoke mode, which compares with these peers (and
       pymetis, pip-only). -->
  <test_depend>python3-sklearn</test_depend>
  <!-- train.py with the tensorboard option is optional (setup.py's "tensorboard" extra); its
       test reads the event files back with tensorboard (rosdep installs it with pip). -->
  <test_depend>python3-tensorboard-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
