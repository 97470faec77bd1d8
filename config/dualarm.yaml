# The dual-arm description: which arms, where their bases stand, and the plant's
# deviations from the URDF the controller uses. Read by every node (`/**`).
# The robot defines the study: every field below is required (no default in code; a
# missing one is an error naming this file and the field), except the optional
# `sensors` block.
/**:
  ros__parameters:
    description:
      arm_names: [arm1, arm2]          # order fixes the stacking of every vector
      # Coupling graph of the cross-coupling error e_c = (I + alpha (L x I)) e.
      # complete | chain | ring (identical for two arms).
      coupling: complete
      gravity_m_s2: [0.0, 0.0, -9.81]
      # The URDF's joint limits on the plant: position limits are inelastic stops
      # (stop | ignore), velocity limits are held by the drive (clamp | ignore). Hits are
      # counted per joint (metrics.json joint_limit_hits, /study/events "joint_limit").
      joint_limits: {position: stop, velocity: clamp}
      # Sensors and drive delays (dualarm_sim/sensors.py, docs/sensors.md). Without this
      # block the controller gets the exact state without delay. A per-joint entry
      # overrides `default`; a field left out is ideal (0, plant, 0 delay). Example:
      # sensors:
      #   seed: 7                             # numpy Generator seed: same seed, same run
      #   default:
      #     encoder_counts_per_rev: 131072    # 17 bit; 0: not quantised
      #     position_noise_rad: 0.0
      #     velocity: difference              # or: plant (true dq + noise)
      #     velocity_noise_rad_s: 0.0
      #     measurement_delay_periods: 1
      #     actuation_delay_periods: 1        # zero torque until the first command lands
      #   arm1_joint2: {position_noise_rad: 1.0e-4}
      arm1:
        urdf: urdf/rrr_arm.urdf        # relative to the repository / share root
        joint_prefix: arm1_            # arm1_joint1, arm1_joint2, ...
        base_xyz_m: [0.0, -0.5, 0.0]   # in world
        base_rpy_rad: [0.0, 0.0, 0.0]
        tool_frame: tool0
        # Reflected actuator (rotor) inertia on every joint, known to the
        # controller's nominal model too (see shared/spec/paper.md).
        rotor_inertia_kgm2: 0.1
        # Plant only: link masses and rotational inertias x this factor.
        plant_mass_scale: 1.0
      arm2:
        urdf: urdf/rrr_arm.urdf
        joint_prefix: arm2_
        base_xyz_m: [0.0, 0.5, 0.0]
        base_rpy_rad: [0.0, 0.0, 0.0]
        tool_frame: tool0
        rotor_inertia_kgm2: 0.1
        plant_mass_scale: 1.2          # "each robot has a different modelling error"
