# The graph's control rate, named once for every node (`/**`): the simulator steps at it,
# the controller's law integrates over 1 / rate_hz and it warns when the joint states it
# answers are not one period apart. The launch file hands this file to both as a
# parameter file; `dualarm up`, `dualarm study` and `dualarm sweep` read it here
# (dualarm_study.spec) and pass it on.
/**:
  ros__parameters:
    rate_hz: 100.0
# Controller node parameters. `gain_set` picks one of the sets below.
# Gains are per joint: one value for all, one per arm joint (n, repeated on each
# arm) or one per joint stacked arm1-then-arm2 (K * n).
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
    # Above this |zeta| the Nussbaum gain exp(zeta^2) is declared overflowed
    # instead of returning inf (exp(26^2) ~ 1e293 is still finite).
    nussbaum_zeta_limit: 26.0
    # How the sliding-mode laws find the actuator direction (docs/direction-faults.md).
    #   robust: per-joint estimate b of the actuator gain (sign and efficiency) from
    #           the torque the measured motion implies; tau = sat(tau0 / b). Default:
    #           at 100 Hz the literal law loses the arm after a reversal.
    #   paper:  the literal Nussbaum law tau = N(zeta) tau0, zeta' = sigma s tau0.
    direction_mode: robust
    direction:
      # A sample opens an "event" when the unexplained torque jumps by more than
      # step_nm (N*m) and by more than step_gate x |dtau|: above the ~0.3 N*m
      # per-sample model noise and above what a +-50 % mass error explains.
      step_nm: 1.0
      step_gate: 0.5
      # Per-sample noise floor (N*m) of the event test: measured p99 of the
      # unexplained torque change in fault-free runs is 0.05-0.3 N*m.
      noise_nm: 0.3
      # "Gain change" must fit the event this many times better than "disturbance
      # step" (scale-independent hysteresis), and within event_samples samples.
      evidence_ratio: 4.0
      event_samples: 5
      # Relative change of b acted on; smaller changes are left to the ESO.
      update_threshold: 0.2
      # |b| is kept in [min_gain, max_gain]: the applied gain 1/b never exceeds 5.
      min_gain: 0.2
      max_gain: 2.0
      # After a change of b, s decays at >= reaching_rate_s (1/s) on that arm for
      # boost_time_s: the paper's K gives M_jj/K_j ~ 0.3 s, too slow for 0.6 s
      # recovery; 20/s was best of 20 and 40 in the sweep (40 rings at 100 Hz).
      reaching_rate_s: 20.0
      boost_time_s: 0.3
      # Slow magnitude tracking between events (sign kept): RLS memory (s) and
      # ridge (N*m^2) towards "no change" so that weak excitation moves nothing.
      rls_time_s: 0.1
      ridge_nm2: 1.0
      # The slow tracking may change the sign of b (a small-torque joint no event
      # sees) only with this much excitation (N*m^2, sum of dtau^2 in memory).
      flip_info_nm2: 5.0
      # Excitation probe: +-probe_nm (N*m) alternating each sample, added to tau0 on
      # a joint whose s kept its sign for probe_after samples (eta sign(s) does not
      # chatter there, so a weak actuator would be found only slowly). Moves the
      # joint by ~0.02 deg.
      probe_nm: 0.5
      probe_after: 3
      # A torque change of another joint of the arm counts as coupling_gate x
      # |dtau_k| of noise in the event test and lowers that sample's weight in the
      # slow tracking (mass errors make M_nom M_true^-1 non-diagonal: up to 0.16
      # between shoulder and elbow at mass x0.5); 0.12 delays simultaneous reversals.
      coupling_gate: 0.08
      # The largest tool force (N) that must never read as a reversal. A first event
      # sample whose unexplained torque exceeds what such a force could make at that
      # joint (x (1 + mass_gate) for a +-50 % mass error, plus coupling) is decided
      # at once; 0 disables. mass_gate: the mass error's share of a torque change.
      max_wrench_n: 30.0
      mass_gate: 0.7
      # A sign change of b must lie flip_z standard errors (from the samples' noise
      # and coupling variances) beyond 0.
      flip_z: 1.0
      # Sensor noise (the description's `sensors` block: noise levels, encoder counts,
      # differenced velocity) is Gaussian where the model's error is not: where it
      # dominates a joint's measured torque, a sign change needs sensor_flip_z standard
      # errors (and any change of b that much significance), and an event may take up
      # to sensor_event_samples samples, each saying less (docs/sensors.md).
      sensor_flip_z: 3.0
      sensor_event_samples: 12
      # A joint whose |s| (rad/s) exceeds this and grows opens an event even without a
      # step: under sensor noise a reversal need not show as one step above the noise.
      runaway_s_rad_s: 1.0
      # While an undecided event looks like a reversal, |applied gain| <= the cap,
      # and a joint whose gain 1/b exceeds caution_coast_gain (a weak actuator)
      # coasts for that sample: pushing a restored weak actuator 1/|b| times too
      # hard the wrong way is worse than no torque (coasting every joint instead
      # costs the paper's p3 0.6 deg when the force is removed).
      caution_max_gain: 1.0
      caution_coast_gain: 1.5
