<?xml version="1.0"?>
<!--
  3-DOF RRR arm of Tran, Dao & Ahn (2023), as specified in shared/spec/paper.md.
  joint1: yaw (z) on a 0.30 m column; link1: 0.10 m hub, 2.0 kg
  joint2: shoulder pitch (y);          link2: 0.40 m, 1.5 kg (along x at q = 0)
  joint3: elbow pitch (y);             link3: 0.35 m, 1.0 kg (along x at q = 0)
  Links are solid cylinders of radius 0.03 m with the COM mid-link:
  axial inertia m r^2 / 2, transverse m (3 r^2 + L^2) / 12.
  Rotor (armature) inertia is not a URDF concept: config/dualarm.yaml sets it.
-->
<robot name="rrr_arm">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.023175" ixy="0" ixz="0" iyy="0.023175" iyz="0" izz="0.00135"/>
    </inertial>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
  </joint>

  <!-- hub: a vertical cylinder, axis along z -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00211667" ixy="0" ixz="0" iyy="0.00211667" iyz="0" izz="0.0009"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
  </joint>

  <!-- upper arm: cylinder along x -->
  <link name="link2">
    <inertial>
      <origin xyz="0.20 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.000675" ixy="0" ixz="0" iyy="0.0203375" iyz="0" izz="0.0203375"/>
    </inertial>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
  </joint>

  <!-- forearm: cylinder along x -->
  <link name="link3">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.0104333" iyz="0" izz="0.0104333"/>
    </inertial>
  </link>

  <joint name="tool0_fixed_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool0"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
