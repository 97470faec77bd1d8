# The simulator file: what a study's simulator does differently from its defaults.
# Every setting has its one default, each documented, in the schema
# ros2_ws/src/dualarm_sim/dualarm_sim/settings.py (SimulatorSettings): the physics
# sub-step (substep_s, 2.5 ms), the realtime command gate (command_timeout_s,
# max_command_age_s) and the safe action (safe_action: hold | brake | zero, and its
# gains). List here only the values to change, e.g.
#     substep_s: 1.0e-3
#     safe_action: brake
# `dualarm study` / `dualarm up` read this file (--simulator FILE for another) and hand
# the settings to the headless runner and the simulator node alike (dualarm_study.spec);
# the launch file gives it to the simulator (simulator_file:=FILE). A value set at run
# time (`ros2 param set /simulator hold_kp_nm_rad 300.0`) is checked as at start-up;
# substep_s is read at start-up only.
simulator:
  ros__parameters: {}
