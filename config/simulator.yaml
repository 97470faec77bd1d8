# The simulator's command gate and safe action. These are the node's defaults
# (tests/graph/test_simulator_gate.py checks that they agree); to change them, edit a
# copy and start the node with `--ros-args --params-file FILE`, or set them at run
# time (`ros2 param set /simulator ...`): every value here is tunable.
simulator:
  ros__parameters:
    # realtime: without a valid command for this long (wall s), the safe action.
    command_timeout_s: 0.1
    # realtime: refuse a named command answering a state older than this (sim s):
    # a controller answering the latest state has an age of about its latency.
    # Never shorter than one control period. A stamp after the simulator's time is
    # refused too. Stamp 0 is the state at t = 0 and goes stale like any other.
    max_command_age_s: 0.05
    # What the drives do without a valid command:
    #   hold  - stop each joint on a ramp at hold_decel_rad_s2 from its velocity when
    #           the safe action engages, then hold where the ramp ends with a PD plus
    #           gravity compensation from the nominal model (dualarm_sim/safe_action.py)
    #   brake - damping only, tau = -safe_damping_nm_s_rad * dq (gravity pulls the arm down)
    #   zero  - no torque
    # The hold gains act once per period (rate_hz): the node refuses, at start-up and at
    # run time, a hold whose sampled loop on the lightest joint mode is unstable or
    # decays slower than 1/s (spectral radius >= 0.99 at 100 Hz); stability needs
    # hold_kp_nm_rad / rate_hz < 2 * hold_kd_nm_s_rad and hold_kd_nm_s_rad / rate_hz
    # < 2 * 0.11 kg*m^2 here. These defaults: radius 0.53 at 100 Hz, unstable at 20 Hz
    # and below.
    safe_action: hold
    hold_kp_nm_rad: 400.0        # N*m/rad; 1.7 N*m of model error leaves 0.25 deg
    hold_kd_nm_s_rad: 10.0       # N*m*s/rad
    hold_decel_rad_s2: 20.0      # rad/s^2; from 1 rad/s the arm stops 1.4 deg further
    safe_damping_nm_s_rad: 5.0   # N*m*s/rad (brake)
