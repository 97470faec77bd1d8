<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dualarm_sim</name>
  <version>0.1.0</version>
  <description>Pinocchio dual-arm plant, simulator and scenario nodes.</description>
  <maintainer email="dev@dualarm.invalid">dualarm developers</maintainer>
  <license>Apache-2.0</license>

  <!-- What the package imports (code and launch files), as rosdep keys
       (tests/packaging checks both lists). pip-only dependencies (no rosdep key;
       versions pinned in the repository's requirements.txt, installed with pip, see
       README "ROS 2 Jazzy"): pin (Pinocchio 4, imported as pinocchio) -->
  <exec_depend>dualarm_msgs_util</exec_depend>
  <exec_depend>dualarm_description</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
