# A 10 s tracking study for two UR5 arms (config/dualarm_ur5.yaml): friction on
# every joint and a 10 N push on the right tool from 5 s.
# Under `/**`: every node started with this file gets the timeline from ROS (the
# scenario node its schedule, the controller its reference, the simulator its
# start pose q_d(0)).
/**:
  ros__parameters:
    scenario:
      duration_s: 10.0
      reference:
        offset_deg: [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]
        amplitude_deg: [20.0, 20.0, 20.0, 20.0, 20.0, 20.0]
        frequency_hz: [0.1]
      defaults:
        friction:
          default: {viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}
      phases:
        nominal:
          t_start_s: 0.0
          t_end_s: 5.0
        push:
          t_start_s: 5.0
          t_end_s: 10.0
          wrench:
            right: {force_n: [0.0, 0.0, 10.0]}
