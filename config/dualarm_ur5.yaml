# Two UR5 arms from example-robot-data facing each other 1 m apart: a check that
# nothing in the plant or the laws is tied to the paper's 3-DOF arm.
# Every field is required, as in config/dualarm.yaml.
/**:
  ros__parameters:
    description:
      arm_names: [left, right]
      coupling: complete
      gravity_m_s2: [0.0, 0.0, -9.81]
      # The URDF's joint limits on the plant: position limits are inelastic stops
      # (stop | ignore), velocity limits are held by the drive (clamp | ignore). Hits are
      # counted per joint (metrics.json joint_limit_hits, /study/events "joint_limit").
      joint_limits: {position: stop, velocity: clamp}
      left:
        urdf: example-robot-data:robots/ur_description/urdf/ur5_robot.urdf
        joint_prefix: left_
        base_xyz_m: [0.0, -0.5, 0.0]
        base_rpy_rad: [0.0, 0.0, 1.5708]
        tool_frame: tool0
        # UR gearboxes reflect a large rotor inertia; 0.1 kg*m^2 keeps the light
        # wrist joints within reach of a 100 Hz controller, as for the RRR arm.
        rotor_inertia_kgm2: 0.1
        plant_mass_scale: 1.0
      right:
        urdf: example-robot-data:robots/ur_description/urdf/ur5_robot.urdf
        joint_prefix: right_
        base_xyz_m: [0.0, 0.5, 0.0]
        base_rpy_rad: [0.0, 0.0, -1.5708]
        tool_frame: tool0
        rotor_inertia_kgm2: 0.1
        plant_mass_scale: 1.2
