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
  <maintainer email="maintainers@example.com">spectral_allocator maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Python requirements (pinned versions) live in setup.py; these are rosdep keys. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
