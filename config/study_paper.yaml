# The paper's 40 s study: reference, friction, and the fault timeline.
# Each phase states the complete fault state during it (nothing carries over
# except `defaults`); joints are named, gains default to 1 (healthy actuator).
# Under `/**`: every node started with this file gets the timeline from ROS (the
# scenario node its schedule, the controller its reference, the simulator its
# start pose q_d(0)).
/**:
  ros__parameters:
    scenario:
      duration_s: 40.0
      reference:                      # per arm joint, applied to every arm (deg, Hz)
        offset_deg: [90.0, 0.0, 0.0]
        amplitude_deg: [30.0, 30.0, 30.0]
        frequency_hz: [0.1, 0.1, 0.1]
      defaults:
        friction:
          default: {viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}
      phases:
        p1_nominal:
          t_start_s: 0.0
          t_end_s: 10.0
        p2_external_force:
          t_start_s: 10.0
          t_end_s: 20.0
          wrench:
            arm2: {force_n: [0.0, 0.0, 10.0]}
        p3_arm1_joint1_reversed:
          t_start_s: 20.0
          t_end_s: 30.0
          direction:
            arm1_joint1: -1.0
        p4_arm2_joint1_reversed:
          t_start_s: 30.0
          t_end_s: 40.0
          direction:
            arm2_joint1: -1.0
