# Controller node parameters. `gain_set` picks one of the sets below.
# Gains are per joint: one value for all, one per arm joint (n, repeated on each
# arm) or one per joint stacked arm1-then-arm2 (K * n).
controller:
  ros__parameters:
    law: proposed                  # proposed | ssmc | ctc
    rate_hz: 100.0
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
      # Our default. Differs from Table 1 only in omega0: at 100 Hz, omega0 = 100
      # puts omega0 * dt at 1 and the ESO then hurts tracking (paper.md: 3.0 deg vs
      # 1.7 deg worst-joint RMS in phase 1), while omega0 = 30 tracks to ~0.2 deg.
      tuned:
        alpha: [1.0]
        sigma: [0.002]
        lambda: [9.5, 9.0, 8.0]
        k: [3.0, 1.4, 0.8]
        eta: [0.5]
        omega0_rad_s: 30.0
        ctc_kp: [100.0]
        ctc_kd: [20.0]
    # Above this |zeta| the Nussbaum gain exp(zeta^2) is declared overflowed
    # instead of returning inf (exp(26^2) ~ 1e293 is still finite).
    nussbaum_zeta_limit: 26.0
