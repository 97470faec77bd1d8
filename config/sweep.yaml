# `dualarm sweep`: what each randomised direction-fault case draws (ROS 2 parameter
# format, node `sweep`). A case is a run of `duration_s` on the paper's reference with
# friction, maybe a plant mass error and a tool force (switched on before the faults),
# then two direction events: at t1 some joints get a gain from `fault_gains`; at t2
# they are restored, swapped for another set, or added to (cumulative). A "none" case
# has no direction fault at all (it checks for false switches).
# Lists named `*_choices` are drawn uniformly: repeat an entry to make it likelier.
# Two-number lists [low, high] are uniform ranges.
# Every value is required (none has a default in code). The simulator's settings are
# the study's: config/simulator.yaml.
sweep:
  ros__parameters:
    duration_s: 12.0
    description_file: config/dualarm.yaml
    controller_file: config/controller.yaml
    reference:                      # as in a scenario file (deg, Hz), every arm alike
      offset_deg: [90.0, 0.0, 0.0]
      amplitude_deg: [30.0, 30.0, 30.0]
      frequency_hz: [0.1, 0.1, 0.1]
    friction: {viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}
    # restore / swap / cumulative / none; "none" once in four: a quarter of the cases
    # have no direction fault.
    kind_choices: [restore, swap, cumulative, none]
    joint_count_choices: [1, 1, 1, 2, 3]        # joints hit by one event (1 to 3)
    fault_gain_choices: [-1.0, -1.0, -0.3, 0.3]  # reversed, weak reversed, weak
    first_fault_s: [3.0, 5.0]                    # t1
    second_fault_after_s: [2.5, 4.0]             # t2 - t1
    mass:
      probability: 0.5                           # share of cases with a mass error
      scale: [0.5, 1.5]                          # plant mass factor per arm (+-50 %)
    force:
      probability: 0.5                           # share of cases with a tool force
      magnitude_n: [5.0, 30.0]                   # random direction, on one arm's tool
      onset_s: [0.5, 2.5]
    goals:                                       # a case passes when all hold
      recovery_s: 0.6          # every event: all |e| back in the band (held 1 s) by then
      peak_deg: 5.0            # every event: max |e| below this
      saturation_s: 0.2        # longest run of a joint at its effort limit
      # The band is 1 deg, or the same case's run without direction faults (its own
      # worst error) plus this margin when a large force keeps even that out of 1 deg.
      band_margin_deg: 0.25
