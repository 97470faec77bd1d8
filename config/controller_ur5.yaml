# The graph's control rate, named once for every node (`/**`): the simulator steps at it,
# the controller's law integrates over 1 / rate_hz and it warns when the joint states it
# answers are not one period apart. The launch file hands this file to both as a
# parameter file; `dualarm up`, `dualarm study` and `dualarm sweep` read it here
# (dualarm_study.spec) and pass it on.
/**:
  ros__parameters:
    rate_hz: 100.0
# Controller gains for six-joint arms (config/dualarm_ur5.yaml): the paper's values
# where they are one number, the mid-range of its per-joint ones otherwise.
controller:
  ros__parameters:
    law: proposed
    gain_set: tuned
    gains:
      tuned:
        alpha: [1.0]
        sigma: [0.002]
        lambda: [9.0]
        k: [1.4]
        eta: [0.5]
        omega0_rad_s: 30.0
        ctc_kp: [100.0]
        ctc_kd: [20.0]
        ssmc_tde:                  # as in config/controller.yaml
          k: [10.0]
          eta: [0.5]
          phi: [0.05]
    direction_mode: robust
    # The mechanisms' tunables (direction, reentry, nussbaum_zeta_limit) keep their
    # defaults in code: config/controller.yaml says where.
