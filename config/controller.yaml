# The graph's control rate, named once for every node (`/**`): the simulator steps at it,
# the controller's law integrates over 1 / rate_hz and it warns when the joint states it
# answers are not one period apart. The launch file hands this file to both as a
# parameter file; `dualarm up`, `dualarm study` and `dualarm sweep` read it here
# (dualarm_study.spec) and pass it on.
/**:
  ros__parameters:
    rate_hz: 100.0
# Controller node parameters. `gain_set` picks one of the sets below; each set holds
# every gain (its ssmc_tde and CTC gains too). Gains are per joint: one value for all,
# one per arm joint (n, repeated on each arm) or one per joint stacked arm1-then-arm2
# (K * n).
controller:
  ros__parameters:
    law: proposed                  # proposed | ssmc | ssmc_tde | ctc
    gain_set: tuned
    gains:
      # Tran, Dao & Ahn (2023), Table 1, as printed.
      paper:
        alpha: [1.0]
        sigma: [0.002]
        lambda: [9.5, 9.0, 8.0]
        k: [3.0, 1.4, 0.8]
        eta: [0.5]
        omega0_rad_s: 100.0
        ctc_kp: [100.0]
        ctc_kd: [20.0]
        # SSMC-TDE baseline (not in the paper's Table 1; the same values in both sets).
        # k: reaching gain inside M (1/s); eta: switching gain (N*m); phi: boundary
        # layer of sat(s / phi) (rad/s), so the switching term does not chatter.
        ssmc_tde:
          k: [10.0]
          eta: [0.5]
          phi: [0.05]
      # Our default. Differs from Table 1 only in omega0: at 100 Hz, omega0 = 100
      # puts omega0 * dt at 1 and the ESO then hurts tracking (paper.md: 3.0 deg vs
      # 1.7 deg worst-joint RMS in phase 1). 50 (omega0 * dt = 0.5), measured against
      # 30 (docs/sensors.md): paper study exact p2 0.36 vs 0.60 deg; under the issue-14
      # sensor model recovery 0.39 vs 0.67 s; sweeps 197 vs 198/200 exact, 114 vs 108
      # with sensors.
      tuned:
        alpha: [1.0]
        sigma: [0.002]
        lambda: [9.5, 9.0, 8.0]
        k: [3.0, 1.4, 0.8]
        eta: [0.5]
        omega0_rad_s: 50.0
        ctc_kp: [100.0]
        ctc_kd: [20.0]
        ssmc_tde:
          k: [10.0]
          eta: [0.5]
          phi: [0.05]
    # How the sliding-mode laws find the actuator direction (docs/direction-faults.md):
    #   robust: per-joint estimate b of the actuator gain (sign and efficiency) from
    #           the torque the measured motion implies; tau = sat(tau0 / b). At 100 Hz
    #           the literal law loses the arm after a reversal.
    #   paper:  the literal Nussbaum law tau = N(zeta) tau0, zeta' = sigma s tau0.
    direction_mode: robust
    # Everything above defines the study and is required: a missing value is an error
    # naming this file and the field. The mechanisms' tunables have their one default,
    # each documented, in code; list one here only to change it:
    #   direction:             the robust estimator (dualarm_controller/direction/config.py,
    #                          DirectionConfig), e.g. `direction: {step_nm: 1.5}`
    #   reentry:               taking the arms up again after a pause
    #                          (dualarm_controller/reentry.py, ReentryConfig)
    #   nussbaum_zeta_limit:   the Nussbaum gain's overflow guard
    #                          (dualarm_controller/nussbaum.py, ZETA_LIMIT)
