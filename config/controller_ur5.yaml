# Controller gains for six-joint arms (config/dualarm_ur5.yaml): the paper's values
# where they are one number, the mid-range of its per-joint ones otherwise.
controller:
  ros__parameters:
    law: proposed
    rate_hz: 100.0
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
    nussbaum_zeta_limit: 26.0
