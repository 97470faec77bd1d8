<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dualarm_description</name>
  <version>0.1.0</version>
  <description>The dual-arm robot both sides know: description, Pinocchio model, drive datasheet, reference trajectory; URDFs and configuration.</description>
  <maintainer email="dev@dualarm.invalid">dualarm developers</maintainer>
  <license>Apache-2.0</license>

  <!-- What the package imports, as rosdep keys (tests/packaging checks both lists).
       pip-only dependencies (no rosdep key; versions pinned in the repository's
       requirements.txt, installed with pip, see README "ROS 2 Jazzy"): pin (Pinocchio 4,
       imported as pinocchio), example-robot-data (UR5 models). No middleware: the
       simulator and the controller both build on it. -->
  <exec_depend>dualarm_msgs_util</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
